"""A game-server-like simulator of first-order ship motion (docs/simulate.md).

The simulator moves ships the way EVE's server does and writes what a recorder on
that server (or a client watching it) would log, as an ident log (docs/log-format.md).

Time
----
Times are seconds from the log start, ``t = 0``; in the file a time ``t`` is the
MCAP ``log_time`` ``start_ns + round(t * 1e9)`` with ``start_ns = 1_000_000_000``
by default (1 s after the epoch, so a reader must count from the first message,
not from zero). The first messages, at ``t = 0``, are the ship attributes.

Ticks
-----
The server ticks at ``t_k = k * tick_s`` (``tick_s`` rounded to whole ns). Each
tick applies :func:`ident.model.exact_update` (``scheme="exact"``, EVE's update)
or :func:`ident.model.euler_update` (``scheme="euler"``, a faulty server's) with
the command and configuration in force during that tick. A command issued at
``t_c`` is logged on ``/ship/command`` at ``t_c`` and acts from the first tick
boundary at or after it, tick ``ceil(t_c / tick_s)`` (computed on the integer-ns
grid, so a command exactly on a boundary acts from that boundary and a command
2.3 s in acts from t = 3). Propulsion-module activations and deactivations are
logged on ``/ship/module`` at their issue time and likewise act from the next
boundary, changing VMAX and tau (:func:`ident.model.propulsion_vmax`,
:func:`ident.model.propulsion_tau`). The commanded velocity is
``u = fraction * VMAX(configuration) * direction / |direction|``, so switching a
module on changes ``u`` without a new command.

States
------
Without ``rate_hz`` a state (velocity and position) is written at every tick,
``t_0 ... t_K``. With ``rate_hz`` (a client) states are written at ``j / rate_hz``:
between ticks from the exact continuous solution of the command in force during
that tick (:func:`ident.model.step_velocity`, :func:`ident.model.step_position`),
which for the exact scheme passes through the tick states; for the Euler scheme by
linear interpolation between tick states. Then, in this order: Gaussian noise per
axis (``noise_v`` m/s, ``noise_x`` m), quantisation to a step (``quantize_v`` m/s,
``quantize_x`` m), and dropping a fraction ``drop`` of the samples. Random draws
come from ``numpy.random.default_rng(seed)``, so a run is deterministic; with the
defaults the trace is noise-free and complete.

Armour plates (``plates_kg``) add to the flown mass while the declared
``/ship/attributes`` mass stays the bare hull's, which is how a log whose declared
attributes do not match its motion is made.

Modules
-------
The simulator is four modules, in the order a run goes through them:

- :mod:`ident.plan` -- the flight plan: the default scenario, plan files;
- :mod:`ident.ticks` -- the server's tick loop and the state sampling;
- :mod:`ident.truth` -- the ground truth a run returns;
- this module -- :func:`simulate`: noise, message order, rotated files, writing.

The public names of the first three are importable from here too.

Examples
--------
>>> import io
>>> from ident.write import LogWriter
>>> with LogWriter(io.BytesIO()) as log:
...     truth = simulate(log, "Rifter")
>>> rifter = truth["rifter-1"]
>>> round(rifter.tau_s, 4), [round(v, 2) for v in rifter.configurations[("1MN Afterburner II",)]]
(2.294, [3.37, 1010.89])
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import types
from collections.abc import Iterable, Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np

from ident.disturb import (
    UNITS,
    Disturbance,
    TidiClock,
    TidiStretch,
    TruthEvent,
    parse_disturb,
    parse_tidi,
)
from ident.errors import ConfigError
from ident.plan import ARRIVED_M as ARRIVED_M  # re-exported
from ident.plan import (
    SETTLE_TAUS,
    Action,
    Plan,
    PlannedEntity,
    _check_number,
    _tick_ns,
    default_plan,
    load_plan,
    parse_plan,
)
from ident.plan import Vec3 as Vec3  # re-exported
from ident.ships import SEED_FLEET, PropulsionModule, Ship
from ident.ticks import (
    MESSAGE_RANK,
    run_entity,
    sample_states,
    schedule_disturbances,
    to_ns,
)
from ident.truth import EntityTruth, SimulationTruth, TruthSegment, with_events
from ident.write import LogWriter

__all__ = [
    "Action",
    "EntityTruth",
    "Plan",
    "PlannedEntity",
    "SimulationTruth",
    "TruthSegment",
    "default_plan",
    "load_plan",
    "parse_plan",
    "simulate",
    "simulate_disturbed_fleet",
]

#: Default MCAP log_time of t = 0, ns.
START_NS = 1_000_000_000

_SCHEMES = ("exact", "euler")
_STATES = ("both", "velocity", "position")


def simulate(
    out: str | os.PathLike | LogWriter | None,
    ships: Ship | str | Iterable[Ship | str] | None = None,
    plan: Plan | Mapping | str | os.PathLike | None = None,
    *,
    catalogue: Iterable[Ship] = SEED_FLEET,
    tick_s: float = 1.0,
    scheme: str = "exact",
    rate_hz: float | None = None,
    noise_v: float = 0.0,
    noise_x: float = 0.0,
    states: str = "both",
    quantize_v: float = 0.0,
    quantize_x: float = 0.0,
    drop: float = 0.0,
    seed: int = 0,
    duration: float | None = None,
    plates_kg: float = 0.0,
    module_kind: str = "afterburner",
    start_ns: int = START_NS,
    compression: str = "zstd",
    disturb: str | Iterable | Mapping | None = None,
    tidi: str | TidiStretch | Iterable | None = None,
    tick_field: bool | None = None,
    rotate_s: float | None = None,
) -> SimulationTruth:
    """Simulate ships on a server and write the trace as an ident log.

    Parameters
    ----------
    out : str, PathLike, LogWriter or None
        Destination log (written atomically), an open :class:`~ident.write.LogWriter`
        to add to (left open), or None to write nothing.
    ships : Ship, str, or iterable of them, optional
        Ships flown through the default scenario (names looked up in ``catalogue``);
        a Rifter if neither ``ships`` nor ``plan`` is given.
    plan : Plan, dict, str or PathLike, optional
        A flight plan instead (a path is read with :func:`load_plan` against
        ``catalogue``); give ``ships`` or ``plan``, not both.
    catalogue : iterable of Ship
        Where ship names are looked up (default the seed's fleet).
    tick_s : float
        Server tick, s (rounded to whole ns).
    scheme : {"exact", "euler"}
        Per-tick update: EVE's exact exponential or a biased forward-Euler step.
    rate_hz : float, optional
        Client sample rate, Hz; default one state per tick.
    noise_v, noise_x : float
        Standard deviation of Gaussian noise per axis on velocity (m/s) and on
        position (m).
    states : {"both", "velocity", "position"}
        What each state message carries.
    quantize_v, quantize_x : float
        Quantisation step of the logged velocity (m/s) and position (m); 0: none.
    drop : float
        Fraction of state samples dropped at random, in [0, 1).
    seed : int
        Seed of ``numpy.random.default_rng``.
    duration : float, optional
        Time of the last state of every entity, s (default: per entity, from its
        scenario or plan).
    plates_kg : float
        Extra hull mass of every default-scenario ship, kg (use ``plates_kg`` per
        entity in a plan).
    module_kind : {"afterburner", "microwarpdrive"}
        Propulsion module of the default scenario.
    start_ns : int
        MCAP log_time of t = 0, ns.
    compression : {"zstd", "lz4", "none"}
        Chunk compression when ``out`` is a path.
    disturb : str, sequence of Disturbance, or Mapping, optional
        Disturbances of a live server (:mod:`ident.disturb`): a spec such as
        ``"collision,warp:2,gap:1:30"`` for every entity, or a mapping entity -> spec.
        Their draws come from their own stream (seeded by ``seed``), so the noise of
        a run does not change when disturbances are added. Each injected event is in
        the truth (:attr:`EntityTruth.events`).
    tidi : str, TidiStretch or sequence of them, optional
        Time dilation, ``"FACTOR[:START:END]"`` with EVE's factor ``0 < FACTOR <= 1``
        (0.3: a tick takes 1 / 0.3 = 3.33 s of wall time); START, END in simulation s.
        Messages are logged at wall-clock time; the stretches are in the truth.
    tick_field : bool, optional
        Write the server tick number ``tick`` on ``/ship/state`` (log format 1.1);
        default on for tick-rate logs. Not available with ``rate_hz``.
    rotate_s : float, optional
        Split the recording into files of this much log time each (like
        ``ros2 bag record --max-bag-duration``): ``out`` ``flight.mcap`` becomes
        ``flight_0.mcap``, ``flight_1.mcap``, ...; every file after the first starts
        with the attributes of each entity it holds, logged again at its start time.
        The files are in the truth (:attr:`SimulationTruth.files`).

    Returns
    -------
    SimulationTruth

    Raises
    ------
    CatalogueError
        Unknown ship, bad plan.
    ConfigError
        Bad option values.
    """
    if ships is not None and plan is not None:
        raise ConfigError("simulate takes ships or a plan, not both")
    if ships is None and plan is None:
        ships = "Rifter"
    tick_ns = _tick_ns(tick_s)
    if scheme not in _SCHEMES:
        raise ConfigError(f"scheme must be one of {', '.join(_SCHEMES)}, got {scheme!r}")
    if states not in _STATES:
        raise ConfigError(f"states must be one of {', '.join(_STATES)}, got {states!r}")
    if rate_hz is not None:
        _check_number("rate_hz", rate_hz)
        if rate_hz <= 0:
            raise ConfigError(f"rate_hz must be positive, got {rate_hz!r}")
    for name, value in (
        ("noise_v", noise_v),
        ("noise_x", noise_x),
        ("quantize_v", quantize_v),
        ("quantize_x", quantize_x),
    ):
        _check_number(name, value)
    _check_number("drop", drop, below=1.0)
    if duration is not None:
        _check_number("duration", duration)
        if duration <= 0:
            raise ConfigError(f"duration must be positive, got {duration!r}")
    if not isinstance(start_ns, int) or start_ns < 0:
        raise ConfigError(f"start_ns must be a non-negative integer, got {start_ns!r}")
    if tick_field is None:
        tick_field = rate_hz is None
    elif tick_field and rate_hz is not None:
        raise ConfigError("the tick field is for tick-rate logs; it cannot be used with rate_hz")
    if rotate_s is not None:
        _check_number("rotate_s", rotate_s)
        if to_ns(rotate_s) <= 0:
            raise ConfigError(f"rotate_s must be positive, got {rotate_s!r}")
    stretches = parse_tidi(tidi) if tidi is not None else ()
    catalogue = tuple(catalogue)

    if plan is None:
        plan = default_plan(
            ships, catalogue=catalogue, plates_kg=plates_kg, module_kind=module_kind, tick_s=tick_s
        )
    elif isinstance(plan, (str, os.PathLike)):
        plan = load_plan(plan, catalogue)
    elif isinstance(plan, Mapping):
        plan = parse_plan(dict(plan), catalogue)
    elif not isinstance(plan, Plan):
        raise ConfigError(f"plan must be a Plan, a dict or a path, got {type(plan).__name__}")

    rng = np.random.default_rng(seed)
    rng_disturb = np.random.default_rng([seed, 0x5EED])
    per_entity = _resolve_disturb(disturb, plan)
    runs = []
    for pe in plan.entities:
        end_s = duration if duration is not None else pe.duration_s or plan.duration_s
        if end_s is None:
            end_s = _settled_end(pe, tick_ns)
        end_ns = to_ns(end_s)
        wanted = per_entity.get(pe.entity, ())
        scheduled = (
            schedule_disturbances(pe, wanted, end_ns, tick_ns, rng_disturb) if wanted else ()
        )
        run = run_entity(pe, end_ns, tick_ns, scheme, scheduled, rng_disturb)
        runs.append((pe, to_ns(run.truth.end_s), run))
    clock = None
    if stretches:
        clock = TidiClock(stretches, tick_ns, max(len(r.tick_tau) for _, _, r in runs) + 1)

    def wall(ns: int) -> int:
        return ns if clock is None else int(clock.wall_ns(ns))

    all_messages: list = []
    truths: dict[str, EntityTruth] = {}
    for index, (pe, end_ns, run) in enumerate(runs):
        events = tuple(
            TruthEvent(kind, wall(a) / 1e9, wall(b) / 1e9, size, UNITS[kind],
                       MappingProxyType({**detail, "sim_start_s": a / 1e9, "sim_end_s": b / 1e9}))
            for kind, a, b, size, detail in run.events
        )  # fmt: skip
        truths[pe.entity] = with_events(run.truth, events, per_entity.get(pe.entity) is not None)
        ns, v, x, sim_ns = sample_states(run, end_ns, tick_ns, scheme, rate_hz, clock)
        if states != "position" and noise_v > 0:
            v = v + rng.normal(0.0, noise_v, v.shape)
        if states != "velocity" and noise_x > 0:
            x = x + rng.normal(0.0, noise_x, x.shape)
        if quantize_v > 0:
            v = np.round(v / quantize_v) * quantize_v
        if quantize_x > 0:
            x = np.round(x / quantize_x) * quantize_x
        keep = rng.random(ns.size) >= drop if drop > 0 else np.ones(ns.size, bool)
        ticks = (sim_ns // tick_ns)[keep].tolist() if tick_field else [None] * int(keep.sum())
        for ns_i, v_i, x_i, tick_i in zip(
            ns[keep].tolist(), v[keep].tolist(), x[keep].tolist(), ticks, strict=True
        ):
            state = {}
            if states != "position":
                state["velocity"] = v_i
            if states != "velocity":
                state["position"] = x_i
            if tick_i is not None:
                state["tick"] = tick_i
            run.messages.append((ns_i, MESSAGE_RANK["state"], 0, "state", state))
        for m in run.messages:
            t = m[0] if m[3] == "state" else wall(m[0])
            all_messages.append((t, m[1], index, m[2], pe.entity, m[3], m[4]))

    all_messages.sort(key=lambda m: m[:4])
    counts = {kind: 0 for kind in MESSAGE_RANK}
    for m in all_messages:
        counts[m[5]] += 1
    parts = _rotate(all_messages, to_ns(rotate_s)) if rotate_s is not None else None
    files: tuple = ()
    if parts is not None:
        names = _rotated_names(out, len(parts)) if isinstance(out, (str, os.PathLike)) else None
        files = tuple(
            MappingProxyType({
                "path": None if names is None else os.path.basename(names[i]),
                "t_start_s": lo / 1e9, "t_end_s": hi / 1e9, "n_messages": len(msgs),
            })
            for i, (lo, hi, msgs) in enumerate(parts)
        )  # fmt: skip
    truth = SimulationTruth(
        entities=MappingProxyType(truths),
        tick_s=tick_ns / 1e9,
        scheme=scheme,
        rate_hz=None if rate_hz is None else float(rate_hz),
        start_ns=start_ns,
        states=states,
        noise_v=float(noise_v),
        noise_x=float(noise_x),
        quantize_v=float(quantize_v),
        quantize_x=float(quantize_x),
        drop=float(drop),
        seed=seed,
        n_messages=MappingProxyType(counts),
        tick_field=bool(tick_field),
        tidi=tuple(MappingProxyType(s) for s in clock.truth()) if clock is not None else (),
        rotate_s=None if rotate_s is None else float(rotate_s),
        files=files,
    )
    if out is None:
        return truth
    if isinstance(out, LogWriter):
        if parts is not None:
            raise ConfigError("rotate_s needs an output path (files are named from it)")
        _write(out, all_messages, start_ns)
    elif parts is not None:
        _write_rotated(names, parts, start_ns, compression)
    else:
        with LogWriter(out, compression=compression) as writer:
            _write(writer, all_messages, start_ns)
    return truth


def simulate_disturbed_fleet(
    out: str | os.PathLike | LogWriter | None,
    n_ships: int = 40,
    fraction_disturbed: float = 0.75,
    kinds: Sequence[str] = ("collision", "warp", "gap", "teleport", "session_change"),
    noise: float = 1.0,
    seed: int = 0,
    *,
    catalogue: Iterable[Ship] = SEED_FLEET,
    **kwargs: Any,
) -> SimulationTruth:
    """A fleet from the catalogue where a given fraction of ships meets one event each.

    The acceptance fleet of real-server traces: ``n_ships`` ships, the catalogue's
    ships in turn (40 ships: the seed's 20 twice), each through the default scenario
    with 1 s ticks, Gaussian noise ``noise`` m/s on velocity and ``noise`` m on
    position; exactly ``round(fraction_disturbed * n_ships)`` ships, drawn at random,
    meet one disturbance each, the kinds dealt in turn (``kinds`` repeated) over a
    random order of those ships.

    Parameters
    ----------
    out : str, PathLike, LogWriter or None
        Where the log goes (as :func:`simulate`).
    n_ships : int
        Number of ships (>= 1).
    fraction_disturbed : float
        Fraction of ships with one event, in [0, 1].
    kinds : sequence of str
        Disturbance kinds dealt, each ``KIND[:COUNT[:SIZE]]`` (:mod:`ident.disturb`).
    noise : float
        Noise standard deviation, m/s on velocity and m on position.
    seed : int
        Seed of the choice of ships and of :func:`simulate`.
    catalogue : iterable of Ship
    **kwargs
        More :func:`simulate` options (``tidi``, ``rotate_s``, ``states``, ...).

    Returns
    -------
    SimulationTruth
        Every entity has ``events`` (empty for the clean ships).
    """
    catalogue = tuple(catalogue)
    if isinstance(n_ships, bool) or not isinstance(n_ships, int) or n_ships < 1:
        raise ConfigError(f"n_ships must be a positive integer, got {n_ships!r}")
    _check_number("fraction_disturbed", fraction_disturbed)
    if fraction_disturbed > 1:
        raise ConfigError(f"fraction_disturbed must be in [0, 1], got {fraction_disturbed!r}")
    kinds = [str(k) for k in ([kinds] if isinstance(kinds, str) else kinds)]
    for kind in kinds:
        parse_disturb(kind)
    if not kinds and fraction_disturbed > 0:
        raise ConfigError("no disturbance kinds to deal")
    _check_number("noise", noise)
    if not catalogue:
        raise ConfigError("an empty catalogue")
    plan = default_plan(
        [catalogue[i % len(catalogue)] for i in range(n_ships)], catalogue=catalogue
    )
    rng = np.random.default_rng([seed, 0xF1EE7])
    n_disturbed = round(fraction_disturbed * n_ships)
    chosen = rng.permutation(n_ships)[:n_disturbed]
    disturb = {plan.entities[int(j)].entity: kinds[i % len(kinds)] for i, j in enumerate(chosen)}
    kwargs.setdefault("noise_v", noise)
    kwargs.setdefault("noise_x", noise)
    return simulate(out, plan=plan, catalogue=catalogue, seed=seed, disturb=disturb, **kwargs)


def _resolve_disturb(disturb, plan: Plan) -> dict[str, tuple[Disturbance, ...]]:
    """Disturbances per entity from a spec for all of them or a mapping by entity."""
    if disturb is None:
        return {}
    if isinstance(disturb, Mapping):
        names = {pe.entity for pe in plan.entities}
        unknown = sorted(set(map(str, disturb)) - names)
        if unknown:
            raise ConfigError(f"disturb names unknown entities: {', '.join(unknown)}")
        given = {str(k): parse_disturb(v) for k, v in disturb.items()}
        return {pe.entity: given.get(pe.entity, ()) for pe in plan.entities}
    spec = parse_disturb(disturb)
    return {pe.entity: spec for pe in plan.entities}


def _rotate(messages: list, rotate_ns: int) -> list[tuple[int, int, list]]:
    """Split time-sorted messages into files of ``rotate_ns`` log time each.

    Every file after the first starts with the attributes of each entity it holds,
    logged again at the file's start time. Windows without messages make no file.
    """
    attributes = {m[4]: m for m in messages if m[5] == "attributes"}
    windows: dict[int, list] = {}
    for m in messages:
        windows.setdefault(m[0] // rotate_ns, []).append(m)
    parts = []
    for w in sorted(windows):
        msgs = windows[w]
        lo = w * rotate_ns
        if parts:
            present = []
            for m in msgs:
                if m[4] in attributes and m[4] not in present and m[5] != "attributes":
                    present.append(m[4])
            repeated = [(lo, *attributes[e][1:]) for e in present]
            msgs = sorted(repeated + [m for m in msgs if m[5] != "attributes" or m[0] > lo],
                          key=lambda m: m[:4])  # fmt: skip
        parts.append((lo, lo + rotate_ns, msgs))
    return parts


def _rotated_names(out: str | os.PathLike, n: int) -> list[str]:
    """``flight.mcap`` -> ``flight_0.mcap``, ``flight_1.mcap``, ..."""
    root, ext = os.path.splitext(os.fspath(out))
    return [f"{root}_{i}{ext or '.mcap'}" for i in range(n)]


def _write_rotated(names: list[str], parts: list, start_ns: int, compression: str) -> None:
    """Write every part, or (on an error) none of them."""
    done = []
    try:
        for name, (_, _, msgs) in zip(names, parts, strict=True):
            with LogWriter(name, compression=compression) as writer:
                _write(writer, msgs, start_ns)
            done.append(name)
    except BaseException:
        for name in done:
            with contextlib.suppress(OSError):
                os.unlink(name)
        raise


def _settled_end(pe: PlannedEntity, tick_ns: int) -> float:
    """Last action's effect plus SETTLE_TAUS time constants, in whole ticks, s."""
    dt = tick_ns / 1e9
    end_tick = 0
    active: PropulsionModule | None = None
    for action in pe.actions:
        eff = -(-to_ns(action.t_s) // tick_ns)
        if action.kind in ("orbit", "approach"):
            eff += -(-to_ns(action.duration_s) // tick_ns)
        end_tick = max(end_tick, eff)
        if action.kind == "module_on":
            active = action.module
        elif action.kind == "module_off":
            active = None
    taus = [pe.ship.configuration(None, pe.plates_kg)[0]]
    if active is not None:
        taus.append(pe.ship.configuration(active, pe.plates_kg)[0])
    return (end_tick + math.ceil(SETTLE_TAUS * max(taus) / dt)) * dt


def _write(writer: LogWriter, messages: list, start_ns: int) -> None:
    for ns, _rank, _index, _seq, entity, kind, kwargs in messages:
        t = start_ns + ns
        if kind == "state":
            writer.state(t, entity, **kwargs)
        elif kind == "command":
            writer.command(t, entity, **kwargs)
        elif kind == "module":
            writer.module(t, entity, **kwargs)
        else:
            writer.attributes(t, entity, **kwargs)


class _CallableModule(types.ModuleType):
    """This module, callable: ``ident.simulate(...)`` is :func:`simulate`.

    ``ident.simulate`` is both the simulator module (``from ident.simulate import
    simulate`` keeps working) and the public function of the API.
    """

    def __call__(self, *args, **kwargs):
        return simulate(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
