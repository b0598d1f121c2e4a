"""What a live server adds to a recording, for :mod:`ident.simulate` (docs/simulate.md).

Disturbances (``--disturb``), time dilation (``--tidi``) and their ground truth. The
simulator applies them; this module holds their specification, parsing, the warp
profile and the wall clock of a dilated server.

Disturbance kinds
-----------------
Each is placed at a server tick ``k`` inside a segment (at least ``max(2, ceil(2 tau))``
ticks away from any plan action and from the other disturbances of the entity):

``collision``
    An unlogged velocity kick at the tick boundary ``k``, right after the state at
    ``k`` was sampled: ``v += size * VMAX * e`` with ``e`` a random unit vector
    (default size 0.4). The ship then relaxes toward its command with the same tau.
``teleport``
    A position jump of ``size`` m (default 1e5) in a random direction at ``k``; the
    velocity is unchanged.
``gap``
    The samples of ticks ``k+1 .. k+G`` are not written, ``G = round(size / tick)``
    (default size 10 s); the motion goes on.
``warp``
    At ``k`` an ``align`` command (full speed along a random direction ``d``) is
    logged; on the first tick ``j`` at which the velocity along ``d`` is at least
    75 % of VMAX a ``warp`` command is logged and the ship warps for ``W`` ticks
    (``size``, default 20): velocity ``v_j (1 - s/T) + d * peak * sin^2(pi s / T)``,
    ``s`` s since ``j``, ``T = W * tick``, peak :data:`WARP_PEAK_AU_S` AU/s; it lands
    at rest ``~ peak * T / 2`` away, at tick ``j + W``. There the command in force
    before the warp is logged again (a program resumes by itself) and the flight
    goes on; the rest of the plan is shifted by ``j + W - k`` ticks.
``session_change``
    The ship docks (or jumps) at speed after the sample at ``k``; no samples for
    ``D = round(size / tick)`` ticks (default size 60 s); at ``k + D`` it is back,
    at rest, :data:`SESSION_JUMP_M` away in a random direction; the command in force
    before is logged again there and the rest of the plan is shifted by ``D`` ticks.

A specification string is comma-separated ``KIND[:COUNT[:SIZE]]``: ``COUNT`` per
ship (default 1; a non-integer count gives ``floor(COUNT)`` events plus one more with
probability ``COUNT - floor(COUNT)``), ``SIZE`` in the kind's unit above.

Time dilation
-------------
``FACTOR[:START:END]`` (EVE's TiDi factor, ``0 < FACTOR <= 1``; START, END in
simulation seconds, default the whole recording): each tick whose simulation start
time is in ``[START, END)`` still advances the simulation by one tick but takes
``tick / FACTOR`` of wall time (TiDi 0.3: a 1 s tick takes 3.33 s). Every message is
logged at wall-clock time; within a tick wall time runs linearly.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ident.errors import ConfigError

__all__ = [
    "AU_M",
    "KINDS",
    "Disturbance",
    "TidiClock",
    "TidiStretch",
    "TruthEvent",
    "parse_disturb",
    "parse_tidi",
    "warp_state",
]

#: One astronomical unit, m.
AU_M = 1.496e11
#: Peak warp speed, AU/s.
WARP_PEAK_AU_S = 3.0
#: A warp starts when the speed along the warp direction reaches this fraction of VMAX.
WARP_ALIGN_FRACTION = 0.75
#: Distance between where a ship leaves and where it comes back in a session change, m.
SESSION_JUMP_M = 1.0e7
#: Disturbance kinds and their default sizes (units in the module docstring).
KINDS: Mapping[str, float] = MappingProxyType(
    {"collision": 0.4, "warp": 20.0, "teleport": 1.0e5, "gap": 10.0, "session_change": 60.0}
)
UNITS: Mapping[str, str] = MappingProxyType(
    {"collision": "m/s", "warp": "m/s", "teleport": "m", "gap": "s", "session_change": "m"}
)


@dataclass(frozen=True, slots=True)
class Disturbance:
    """One kind of disturbance requested for a ship.

    Parameters
    ----------
    kind : {"collision", "warp", "teleport", "gap", "session_change"}
    count : float
        Events per ship (>= 0; see the module docstring for a non-integer count).
    size : float
        Size in the kind's unit: collision kick in VMAX, teleport m, gap s, warp
        ticks, session change s.
    """

    kind: str
    count: float = 1.0
    size: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"unknown disturbance {self.kind!r} (known: {', '.join(KINDS)})")
        if not (math.isfinite(self.count) and self.count >= 0):
            raise ConfigError(f"{self.kind}: count must be >= 0, got {self.count!r}")
        if self.size is not None and not (math.isfinite(self.size) and self.size > 0):
            raise ConfigError(f"{self.kind}: size must be positive, got {self.size!r}")

    @property
    def value(self) -> float:
        """The size, or the kind's default."""
        return KINDS[self.kind] if self.size is None else float(self.size)

    def draw_count(self, rng: np.random.Generator) -> int:
        """How many events one ship gets."""
        whole = math.floor(self.count)
        frac = self.count - whole
        return whole + int(frac > 0 and rng.random() < frac)


def parse_disturb(spec: str | Disturbance | Iterable[str | Disturbance]) -> tuple[Disturbance, ...]:
    """Parse ``"collision,warp:2,gap:1:30"`` (or a list of such items) into Disturbances.

    Raises
    ------
    ConfigError
        An unknown kind or a bad count or size (one line naming the item).
    """
    if isinstance(spec, Disturbance):
        return (spec,)
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out = []
    for item in items:
        if isinstance(item, Disturbance):
            out.append(item)
            continue
        text = str(item).strip()
        if not text:
            continue
        parts = text.split(":")
        if len(parts) > 3:
            raise ConfigError(f"disturbance {text!r}: expected KIND[:COUNT[:SIZE]]")
        try:
            numbers = [float(p) for p in parts[1:]]
        except ValueError:
            raise ConfigError(
                f"disturbance {text!r}: COUNT and SIZE must be numbers (KIND[:COUNT[:SIZE]])"
            ) from None
        out.append(Disturbance(parts[0].strip().lower(), *numbers))
    return tuple(out)


@dataclass(frozen=True, slots=True)
class TruthEvent:
    """An injected disturbance, as it was made.

    Attributes
    ----------
    kind : str
    t_start_s, t_end_s : float
        Log time, s from the log start (wall clock under time dilation): the kick or
        jump instant (both equal) for a collision or teleport; the last sample before
        and the first sample after a gap or session change; the warp command and the
        landing for a warp.
    size : float
        Kick speed (m/s) of a collision, peak speed (m/s) of a warp, jump (m) of a
        teleport or session change, missing time (s) of a gap.
    unit : str
    detail : Mapping
        Kind-specific extras (vectors, sample counts, simulation times).
    """

    kind: str
    t_start_s: float
    t_end_s: float
    size: float
    unit: str
    detail: Mapping = field(default_factory=dict, hash=False)

    def to_dict(self) -> dict:
        """JSON-safe dict."""
        return {
            "kind": self.kind,
            "t_start_s": self.t_start_s,
            "t_end_s": self.t_end_s,
            "size": self.size,
            "unit": self.unit,
            "detail": dict(self.detail),
        }


# --------------------------------------------------------------------------- warp


def warp_state(
    s: np.ndarray | float, v0: np.ndarray, x0: np.ndarray, d: np.ndarray, peak: float, T: float
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and position ``s`` seconds into a warp of ``T`` s (module docstring).

    Parameters
    ----------
    s : float or ndarray, shape (n,)
        Time since the warp started, s (0 <= s <= T).
    v0, x0 : ndarray, shape (3,)
        Velocity (m/s) and position (m) at the warp's start.
    d : ndarray, shape (3,)
        Unit warp direction.
    peak : float
        Peak warp speed, m/s.
    T : float
        Warp duration, s.

    Returns
    -------
    v, x : ndarray, shape (3,) or (n, 3)
    """
    s_arr = np.asarray(s, dtype=float)
    ss = s_arr[..., None]
    w = math.pi / T
    v = v0 * (1.0 - ss / T) + d * peak * np.sin(w * ss) ** 2
    x = (
        x0
        + v0 * (ss - ss**2 / (2.0 * T))
        + d * peak * (ss / 2.0 - np.sin(2.0 * w * ss) / (4.0 * w))
    )
    if s_arr.ndim == 0:
        return v[0] if v.ndim > 1 else v, x[0] if x.ndim > 1 else x
    return v, x


# --------------------------------------------------------------------------- time dilation


@dataclass(frozen=True, slots=True)
class TidiStretch:
    """A stretch of time dilation: ticks starting in ``[start_s, end_s)`` simulation s."""

    factor: float
    start_s: float = 0.0
    end_s: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(self.factor) and 0 < self.factor <= 1):
            raise ConfigError(
                f"time dilation factor must be in (0, 1] (EVE's TiDi: 0.3 = the clock at "
                f"30 %), got {self.factor!r}"
            )
        if not (self.start_s >= 0 and self.end_s > self.start_s) or math.isnan(self.end_s):
            raise ConfigError(
                f"time dilation stretch must have 0 <= START < END, got {self.start_s!r}:"
                f"{self.end_s!r}"
            )


def parse_tidi(spec: str | TidiStretch | Iterable[str | TidiStretch]) -> tuple[TidiStretch, ...]:
    """Parse ``"0.3"`` or ``"0.3:100:200"`` (or a list of them) into TidiStretches."""
    if isinstance(spec, TidiStretch):
        return (spec,)
    items = [spec] if isinstance(spec, str) else list(spec)
    out = []
    for item in items:
        if isinstance(item, TidiStretch):
            out.append(item)
            continue
        parts = str(item).strip().split(":")
        if len(parts) not in (1, 3):
            raise ConfigError(f"time dilation {item!r}: expected FACTOR or FACTOR:START:END")
        try:
            numbers = [float(p) for p in parts]
        except ValueError:
            raise ConfigError(
                f"time dilation {item!r}: FACTOR, START, END must be numbers"
            ) from None
        out.append(TidiStretch(*numbers))
    stretches = sorted(out, key=lambda s: s.start_s)
    for a, b in zip(stretches, stretches[1:], strict=False):
        if b.start_s < a.end_s:
            raise ConfigError(
                f"time dilation stretches overlap ({a.start_s:g}:{a.end_s:g} and "
                f"{b.start_s:g}:{b.end_s:g})"
            )
    return tuple(stretches)


class TidiClock:
    """Wall clock of a server whose ticks are dilated: simulation ns <-> log ns.

    Tick ``j`` (simulation ``[j, j+1) * tick_ns``) takes ``round(tick_ns / f_j)`` wall
    ns, ``f_j`` the factor of the stretch holding its start (1 outside all).
    """

    def __init__(self, stretches: Sequence[TidiStretch], tick_ns: int, n_ticks: int) -> None:
        self.stretches = tuple(stretches)
        self.tick_ns = tick_ns
        n = max(1, n_ticks)
        start_s = np.arange(n + 1) * (tick_ns / 1e9)
        factor = np.ones(n + 1)
        for s in self.stretches:
            factor[(start_s >= s.start_s - 1e-9) & (start_s < s.end_s - 1e-9)] = s.factor
        self.factor = factor
        dur = np.array([round(tick_ns / f) for f in factor], dtype=np.int64)
        self.knots_sim = np.arange(n + 2, dtype=np.int64) * tick_ns
        self.knots_wall = np.concatenate([[0], np.cumsum(dur)]).astype(np.int64)
        self.identity = not self.stretches

    def wall_ns(self, sim_ns: np.ndarray | int) -> np.ndarray:
        """Log (wall) ns from simulation ns (both from the log start)."""
        sim = np.asarray(sim_ns, dtype=np.int64)
        if self.identity:
            return sim
        j = np.clip(sim // self.tick_ns, 0, len(self.knots_sim) - 2)
        frac = sim - self.knots_sim[j]
        span = self.knots_wall[j + 1] - self.knots_wall[j]
        return self.knots_wall[j] + np.rint(frac * span / self.tick_ns).astype(np.int64)

    def sim_ns(self, wall_ns: np.ndarray) -> np.ndarray:
        """Simulation ns from log (wall) ns (the inverse of :meth:`wall_ns`)."""
        wall = np.asarray(wall_ns, dtype=np.int64)
        if self.identity:
            return wall
        j = np.clip(np.searchsorted(self.knots_wall, wall, side="right") - 1, 0,
                    len(self.knots_wall) - 2)  # fmt: skip
        span = self.knots_wall[j + 1] - self.knots_wall[j]
        frac = wall - self.knots_wall[j]
        return self.knots_sim[j] + np.rint(frac * self.tick_ns / span).astype(np.int64)

    def truth(self) -> list[dict]:
        """The dilated stretches with simulation and log times, s (for the truth file)."""
        out = []
        end_sim = self.knots_sim[-1] / 1e9
        for s in self.stretches:
            a = min(s.start_s, end_sim)
            b = min(s.end_s, end_sim)
            out.append(
                {
                    "kind": "time_dilation",
                    "factor": s.factor,
                    "tick_wall_s": round(self.tick_ns / s.factor) / 1e9,
                    "sim_start_s": a,
                    "sim_end_s": b,
                    "t_start_s": int(self.wall_ns(round(a * 1e9))) / 1e9,
                    "t_end_s": int(self.wall_ns(round(b * 1e9))) / 1e9,
                }
            )
        return out
