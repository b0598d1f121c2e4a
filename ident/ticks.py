"""The simulated server's tick loop: fly one planned entity, then sample its states.

The engine under :func:`ident.simulate.simulate`. :func:`schedule_disturbances`
places an entity's disturbances on free ticks; :func:`run_entity` flies a
:class:`~ident.plan.PlannedEntity` tick by tick (:func:`ident.model.exact_update` or
:func:`ident.model.euler_update`, commands and module changes acting from the next
tick boundary, orbit and approach programs steering each tick, warps, session
changes, collisions, teleports and gaps injected) and logs its messages;
:func:`sample_states` gives the noise-free states a server (every tick) or a client
(``rate_hz``, between ticks from the exact solution) records. The rules are in the
``Ticks`` and ``States`` sections of :mod:`ident.simulate`. Times are integer ns of
simulation time from the log start (:func:`to_ns`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ident import model
from ident.disturb import (
    AU_M,
    SESSION_JUMP_M,
    WARP_ALIGN_FRACTION,
    WARP_PEAK_AU_S,
    Disturbance,
    TidiClock,
    warp_state,
)
from ident.errors import ConfigError
from ident.plan import ARRIVED_M, Action, PlannedEntity
from ident.ships import PropulsionModule
from ident.truth import EntityTruth, TruthSegment

__all__ = [
    "MESSAGE_RANK",
    "EntityRun",
    "run_entity",
    "sample_states",
    "schedule_disturbances",
    "to_ns",
]


def to_ns(t_s: float) -> int:
    return round(t_s * 1e9)


def _unit(d: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(d))
    return d / norm if norm > 0 else np.zeros(3)


def _orbit_direction(x: np.ndarray, action: Action) -> np.ndarray:
    """Tangent to the orbit circle, corrected toward it radially and out of plane."""
    n = _unit(np.asarray(action.normal, dtype=float))
    rel = x - np.asarray(action.centre, dtype=float)
    off = float(rel @ n)
    planar = rel - off * n
    rho = float(np.linalg.norm(planar))
    if rho <= 1e-9 * action.radius_m:
        seed_axis = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        r_hat = _unit(seed_axis - (seed_axis @ n) * n)
    else:
        r_hat = planar / rho
    t_hat = np.cross(n, r_hat)
    radius = action.radius_m
    return _unit(t_hat + (radius - rho) / radius * r_hat - off / radius * n)


@dataclass(slots=True)
class EntityRun:
    """Per-entity simulation output (internal).

    ``tick_v``/``tick_x`` are the states sampled at each tick; ``start_v``/``start_x``
    the states each tick starts from (different after a collision or teleport);
    ``warps`` maps a tick to its warp (start tick, v0, x0, direction, peak, T);
    ``hidden`` lists open simulation-ns intervals without samples.
    """

    tick_v: np.ndarray
    tick_x: np.ndarray
    tick_u: np.ndarray
    tick_tau: np.ndarray
    messages: list  # (ns, rank, seq, topic, kwargs)
    truth: EntityTruth
    start_v: np.ndarray | None = None
    start_x: np.ndarray | None = None
    warps: dict = field(default_factory=dict)
    hidden: list = field(default_factory=list)
    events: list = field(default_factory=list)  # (kind, sim_start_ns, sim_end_ns, size, detail)


MESSAGE_RANK = {"attributes": 0, "state": 1, "module": 2, "command": 3}


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    while True:
        e = rng.normal(size=3)
        norm = float(np.linalg.norm(e))
        if norm > 1e-6:
            return e / norm


def _effect_ticks(pe: PlannedEntity, end_ns: int, tick_ns: int) -> list[int]:
    ticks = []
    for action in pe.actions:
        issue_ns = to_ns(action.t_s)
        if issue_ns <= end_ns:
            eff = -(-issue_ns // tick_ns)
            ticks.append(eff)
            if action.kind in ("orbit", "approach"):
                ticks.append(eff + max(1, -(-to_ns(action.duration_s) // tick_ns)))
    return ticks


def schedule_disturbances(
    pe: PlannedEntity,
    wanted: Sequence[Disturbance],
    end_ns: int,
    tick_ns: int,
    rng: np.random.Generator,
) -> list[tuple[int, str, float]]:
    """Plan ticks of the entity's disturbances: (tick, kind, size), in tick order.

    A disturbance starts at least ``margin = max(2, ceil(2 tau / tick))`` ticks from
    any action's effect, from the ends, and from the other disturbances (a gap's
    dropped ticks may cover an action: it is bridged across the command change).
    """
    dt = tick_ns / 1e9
    n_plan = max(1, -(-end_ns // tick_ns))
    tau = pe.ship.configuration(None, pe.plates_kg)[0]
    margin = max(2, math.ceil(2 * tau / dt))
    inside = np.zeros(n_plan, bool)
    inside[margin : max(margin, n_plan - margin)] = True
    clear = inside.copy()  # away from actions
    for eff in _effect_ticks(pe, end_ns, tick_ns):
        clear[max(0, eff - margin) : eff + margin + 1] = False
    undisturbed = np.ones(n_plan, bool)
    chosen = []
    for d in wanted:
        for _ in range(d.draw_count(rng)):
            span = max(1, round(d.value / dt)) if d.kind == "gap" else 0
            ok = clear & undisturbed
            if span:  # the dropped ticks and a margin after them: inside, undisturbed
                ok &= np.array(
                    [
                        k + span + margin < n_plan
                        and (inside & undisturbed)[k : k + span + margin + 1].all()
                        for k in range(n_plan)
                    ]
                )
            candidates = np.flatnonzero(ok)
            if candidates.size == 0:
                raise ConfigError(
                    f"{pe.entity}: no room for another {d.kind} (each needs {margin} ticks "
                    f"clear of actions and other disturbances; lengthen the flight or ask fewer)"
                )
            k = int(candidates[rng.integers(candidates.size)])
            undisturbed[max(0, k - margin) : k + span + margin + 1] = False
            chosen.append((k, d.kind, d.value))
    return sorted(chosen)


def run_entity(
    pe: PlannedEntity,
    end_ns: int,
    tick_ns: int,
    scheme: str,
    scheduled: Sequence[tuple[int, str, float]] = (),
    rng: np.random.Generator | None = None,
) -> EntityRun:
    ship = pe.ship
    dt = tick_ns / 1e9
    n_plan = max(1, -(-end_ns // tick_ns))
    update = model.exact_update if scheme == "exact" else model.euler_update

    configs: dict[tuple[str, ...], tuple[float, float]] = {
        (): ship.configuration(None, pe.plates_kg)
    }
    modules: dict[str, PropulsionModule] = {}
    messages: list = []
    seq = 0

    def log(ns: int, kind: str, **kwargs) -> None:
        nonlocal seq
        seq += 1
        messages.append([ns, MESSAGE_RANK[kind], seq, kind, kwargs])

    if pe.declare:
        log(
            0,
            "attributes",
            type_name=pe.type_name or ship.name,
            mass_kg=ship.mass_kg,
            inertia_modifier=ship.inertia_modifier,
            max_velocity_mps=ship.max_velocity_mps,
        )

    # events by effective plan tick (issue order kept within a tick); logged up front
    # (so the message order is the plan's) and moved later by the ticks inserted before
    events: dict[int, list[Action]] = {}
    logged: list[tuple[list, int]] = []  # (message, effective plan tick)
    for action in pe.actions:
        issue_ns = to_ns(action.t_s)
        if issue_ns > end_ns:
            continue
        if action.kind == "command":
            log(issue_ns, "command", direction=action.direction, speed_fraction=action.fraction,
                mode=action.mode)  # fmt: skip
        elif action.kind == "stop":
            log(issue_ns, "command", direction=(0.0, 0.0, 0.0), speed_fraction=0.0, mode="stop")
        elif action.kind in ("module_on", "module_off"):
            m = action.module
            modules[m.name] = m
            configs.setdefault((m.name,), ship.configuration(m, pe.plates_kg))
            log(issue_ns, "module", module=m.name, active=action.kind == "module_on",
                mass_addition_kg=m.mass_addition_kg, thrust_n=m.thrust_n,
                speed_factor=m.speed_factor)  # fmt: skip
        pk = -(-issue_ns // tick_ns)
        if action.kind in ("command", "stop", "module_on", "module_off"):
            logged.append((messages[-1], pk))
        events.setdefault(pk, []).append(action)
    disturbances: dict[int, list[tuple[str, float]]] = {}
    for k, kind, size in scheduled:
        disturbances.setdefault(k, []).append((kind, size))

    V = [np.asarray(pe.velocity_mps, float)]
    X = [np.asarray(pe.position_m, float)]
    VS: list[np.ndarray] = []
    XS: list[np.ndarray] = []
    U: list[np.ndarray] = []
    TAU: list[float] = []
    config_index: list[tuple[str, ...]] = []
    flying: list[bool] = []  # False inside a warp or a session change
    warps: dict = {}
    hidden: list = []
    injected: list = []
    inserted: list[tuple[int, int]] = []  # (plan tick, ticks inserted before it)

    direction = np.zeros(3)
    fraction = 0.0
    mode: str | None = None
    active: tuple[str, ...] = ()
    program: Action | None = None
    program_end = 0
    offset = 0

    def step(v0, x0, u, tau, k_flying=True):
        VS.append(v0)
        XS.append(x0)
        U.append(u)
        TAU.append(tau)
        config_index.append(active)
        flying.append(k_flying)
        v1, x1 = update(v0, x0, u, dt, tau)
        V.append(v1)
        X.append(x1)

    def resume(k: int) -> None:
        if program is None:
            log(k * tick_ns, "command", direction=tuple(direction), speed_fraction=fraction,
                mode=mode)  # fmt: skip

    for p in range(n_plan):
        for kind, size in disturbances.get(p, ()):
            k = p + offset
            tau, vmax = configs[active]
            if kind == "warp":
                d = _random_unit(rng)
                log(k * tick_ns, "command", direction=tuple(d), speed_fraction=1.0, mode="align")
                while V[-1] @ d < WARP_ALIGN_FRACTION * vmax:
                    if len(V) - 1 - k > 10_000:  # pragma: no cover - VMAX > 0 always aligns
                        raise ConfigError(f"{pe.entity}: cannot align for warp")
                    step(V[-1], X[-1], vmax * d, tau)
                j = len(V) - 1
                log(j * tick_ns, "command", direction=tuple(d), speed_fraction=1.0, mode="warp")
                W = max(2, round(size))
                T = W * dt
                peak = WARP_PEAK_AU_S * AU_M
                v0, x0 = V[j], X[j]
                for i in range(W):
                    warps[j + i] = (j, v0, x0, d, peak, T)
                    VS.append(V[-1])
                    XS.append(X[-1])
                    U.append(np.full(3, np.nan))
                    TAU.append(tau)
                    config_index.append(active)
                    flying.append(False)
                    v1, x1 = warp_state((i + 1) * dt, v0, x0, d, peak, T)
                    V.append(v1)
                    X.append(x1)
                V[-1] = np.zeros(3)
                land = j + W
                injected.append(("warp", j * tick_ns, land * tick_ns, peak,
                                 {"align_start_s": k * dt, "direction": d.tolist(),
                                  "distance_m": float(np.linalg.norm(X[-1] - x0)),
                                  "ticks": W}))  # fmt: skip
                resume(land)
                offset += land - k
            elif kind == "session_change":
                D = max(2, round(size / dt))
                jump = _random_unit(rng) * SESSION_JUMP_M
                x_back = X[k] + jump
                speed = float(np.linalg.norm(V[k]))
                hidden.append((k * tick_ns, (k + D) * tick_ns))
                for _ in range(D):
                    VS.append(np.zeros(3))
                    XS.append(x_back)
                    U.append(np.zeros(3))
                    TAU.append(tau)
                    config_index.append(active)
                    flying.append(False)
                    V.append(np.zeros(3))
                    X.append(x_back)
                injected.append(("session_change", k * tick_ns, (k + D) * tick_ns,
                                 SESSION_JUMP_M, {"speed_before_mps": speed,
                                                  "jump": jump.tolist(), "missing_ticks": D - 1}))  # fmt: skip
                resume(k + D)
                offset += D
        if offset and (not inserted or inserted[-1][1] != offset):
            inserted.append((p, offset))
        k = p + offset
        for action in events.get(p, ()):
            if action.kind == "command":
                direction, fraction, program = (
                    _unit(np.asarray(action.direction, float)),
                    action.fraction,
                    None,
                )
                mode = action.mode
            elif action.kind == "stop":
                direction, fraction, program, mode = np.zeros(3), 0.0, None, "stop"
            elif action.kind == "module_on":
                active = (action.module.name,)
            elif action.kind == "module_off":
                active = ()
            else:
                program = action
                program_end = p + max(1, -(-to_ns(action.duration_s) // tick_ns))
        if program is not None and p < program_end:
            if program.kind == "orbit":
                direction = _orbit_direction(X[k], program)
            else:
                to_target = np.asarray(program.centre, float) - X[k]
                direction = (
                    _unit(to_target) if np.linalg.norm(to_target) > ARRIVED_M else np.zeros(3)
                )
            fraction = program.fraction
            mode = program.kind
            log(k * tick_ns, "command", direction=tuple(direction), speed_fraction=fraction,
                mode=program.kind)  # fmt: skip
        tau, vmax = configs[active]
        v0, x0 = V[k], X[k]
        for kind, size in disturbances.get(p, ()):
            if kind == "collision":
                kick = size * vmax * _random_unit(rng)
                v0 = v0 + kick
                injected.append(("collision", k * tick_ns, k * tick_ns, float(size * vmax),
                                 {"kick_mps": kick.tolist(), "fraction_of_vmax": size}))  # fmt: skip
            elif kind == "teleport":
                jump = size * _random_unit(rng)
                x0 = x0 + jump
                injected.append(("teleport", k * tick_ns, k * tick_ns, float(size),
                                 {"jump_m": jump.tolist()}))  # fmt: skip
            elif kind == "gap":
                G = max(1, round(size / dt))
                hidden.append((k * tick_ns, (k + G + 1) * tick_ns))
                injected.append(("gap", k * tick_ns, (k + G + 1) * tick_ns, (G + 1) * dt,
                                 {"missing_ticks": G}))  # fmt: skip
        step(v0, x0, fraction * vmax * direction, tau)

    # move the logged plan messages by the ticks inserted before their effect
    if inserted:
        for message, pk in logged:
            shift = 0
            for p, off in inserted:
                if p <= pk:
                    shift = off
            message[0] += shift * tick_ns

    n_ticks = len(TAU)
    Va, Xa, Ua, TAUa = np.array(V), np.array(X), np.array(U), np.array(TAU)
    VSa, XSa = np.array(VS), np.array(XS)
    # run-length segments of (u, tau, modules) over the flown ticks
    segments = []
    start = 0
    for k in range(1, n_ticks + 1):
        if (
            k == n_ticks
            or flying[k] != flying[start]
            or config_index[k] != config_index[start]
            or not np.array_equal(Ua[k], Ua[start], equal_nan=True)
        ):
            if flying[start]:
                tau, vmax = configs[config_index[start]]
                segments.append(
                    TruthSegment(
                        start * dt,
                        k * dt,
                        tuple(float(c) for c in Ua[start]),
                        tau,
                        vmax,
                        config_index[start],
                    )  # fmt: skip
                )
            start = k
    truth = EntityTruth(
        entity=pe.entity,
        ship_name=pe.type_name or ship.name,
        hull_mass_kg=ship.mass_kg,
        plates_kg=pe.plates_kg,
        mass_kg=ship.mass_kg + pe.plates_kg,
        inertia_modifier=ship.inertia_modifier,
        vmax_mps=ship.max_velocity_mps,
        configurations=MappingProxyType(configs),
        modules=MappingProxyType(modules),
        segments=tuple(segments),
        end_s=(end_ns + offset * tick_ns) / 1e9,
        declared=pe.declare,
    )
    return EntityRun(Va, Xa, Ua, TAUa, [tuple(m) for m in messages], truth, VSa, XSa, warps,
                hidden, injected)  # fmt: skip


def sample_states(
    run: EntityRun,
    end_ns: int,
    tick_ns: int,
    scheme: str,
    rate_hz: float | None,
    clock: TidiClock | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample times (log ns from start), noise-free velocity/position, simulation ns."""
    V, X, U, TAU = run.tick_v, run.tick_x, run.tick_u, run.tick_tau
    VS = run.tick_v[:-1] if run.start_v is None else run.start_v
    XS = run.tick_x[:-1] if run.start_x is None else run.start_x
    n_ticks = len(TAU)
    if rate_hz is None:
        ns = np.arange(n_ticks + 1, dtype=np.int64) * tick_ns
        keep = ns <= max(end_ns, 0)
        keep[0] = True
        keep &= ~_hidden(ns, run.hidden)
        ns = ns[keep]
        wall = ns if clock is None else clock.wall_ns(ns)
        return wall, V[keep], X[keep], ns
    end_wall = end_ns if clock is None else int(clock.wall_ns(end_ns))
    n = int(math.floor(end_wall * rate_hz / 1e9 + 1e-9)) + 1
    wall = np.array([round(j * 1e9 / rate_hz) for j in range(n)], dtype=np.int64)
    wall = wall[wall <= end_wall]
    ns = wall if clock is None else clock.sim_ns(wall)
    keep = ~_hidden(ns, run.hidden)
    wall, ns = wall[keep], ns[keep]
    t = ns / 1e9
    tick_t = np.arange(n_ticks + 1) * (tick_ns / 1e9)
    if scheme == "euler":
        v = np.column_stack([np.interp(t, tick_t, V[:, i]) for i in range(3)])
        x = np.column_stack([np.interp(t, tick_t, X[:, i]) for i in range(3)])
        return wall, v, x, ns
    k = np.minimum(ns // tick_ns, n_ticks - 1)
    v = np.empty((ns.size, 3))
    x = np.empty((ns.size, 3))
    bounds = np.searchsorted(k, np.arange(n_ticks + 1), side="left")
    for j in range(n_ticks):
        lo, hi = bounds[j], bounds[j + 1]
        if lo == hi:
            continue
        t0 = tick_t[j]
        if j in run.warps:
            j0, v0, x0, d, peak, T = run.warps[j]
            v[lo:hi], x[lo:hi] = warp_state(t[lo:hi] - tick_t[j0], v0, x0, d, peak, T)
            continue
        v[lo:hi] = model.step_velocity(t[lo:hi], t0, VS[j], U[j], TAU[j])
        x[lo:hi] = model.step_position(t[lo:hi], t0, XS[j], VS[j], U[j], TAU[j])
    on_tick = ns % tick_ns == 0
    v[on_tick] = V[ns[on_tick] // tick_ns]
    x[on_tick] = X[ns[on_tick] // tick_ns]
    return wall, v, x, ns


def _hidden(ns: np.ndarray, intervals: Sequence[tuple[int, int]]) -> np.ndarray:
    """Which simulation times fall strictly inside one of the open intervals."""
    out = np.zeros(ns.shape, bool)
    for lo, hi in intervals:
        out |= (ns > lo) & (ns < hi)
    return out
