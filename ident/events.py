"""Events in one entity's recording: what a live server does that the model does not.

:func:`detect_events` takes one entity's columns (times, velocity and/or position,
optionally its commands' times and modes) and returns the events it finds as
immutable :class:`Event` records, in time order. It is the smooth stage's verdict
on a trace, built on :func:`ident.smooth.smooth` (the Kalman smoother's innovation
test, with the noise estimated from the data); it reads nothing later in the
pipeline. Kinds (docs/simulate.md):

``duplicate``
    A sample repeated: the same time stamp again, or (on noisy data) exactly the
    same values at the next time stamp. The repeat is left out of the other tests.
``gap``
    Missing samples: a step longer than :data:`GAP_FACTOR` median steps, or a run
    of non-finite samples. A plain gap is bridged by the model.
``session_change``
    The entity gone and back: a gap longer than ``session_gap_s``, or a gap across
    which the position moved further than any speed seen around it allows.
``warp``
    Speeds far beyond anything the configuration can reach (above
    :data:`WARP_FACTOR` times ``vmax_mps`` when given, else above
    :data:`WARP_SPEED_MPS`), or from a command with mode ``warp`` to the landing.
``teleport``
    The position jumped and stayed (position measured), with no gap.
``collision``
    The velocity jumped, far beyond the noise, with no command to explain it: a kick
    that relaxes back (or, in positions, a velocity jump). Where the command times
    are known, the first-order relation between consecutive velocity samples
    (:mod:`ident.eventkicks`) also finds the kicks the smoother's local models miss.
``outlier``
    A single sample off the track, the samples after it back on it.

The trace is cut at warps and session changes and each piece is smoothed on its
own, so a warp's landing is not also reported as a jump.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ident.errors import InsufficientDataError, InvalidDataError
from ident.eventkicks import first_order_kicks
from ident.numeric import all_rows, finite_rows, row_norms
from ident.smooth import (
    GAP_FACTOR,
    JUMP_SIGMA,
    MIN_SAMPLES,
    Glitch,
    _shaped,
    estimate_noise,
    smooth,
)
from ident.smooth_noise import shared_estimates

__all__ = [
    "EVENT_KINDS",
    "GAP_FACTOR",
    "SESSION_GAP_S",
    "WARP_FACTOR",
    "WARP_SPEED_MPS",
    "Event",
    "detect_events",
]

#: The kinds of :class:`Event`, in the order a report lists them.
EVENT_KINDS = ("warp", "session_change", "teleport", "collision", "outlier", "gap", "duplicate")
#: Speeds above this many times the configuration's VMAX are a warp.
WARP_FACTOR = 2.0
#: Without a VMAX, speeds above this are a warp, m/s (no ship outside warp comes near).
WARP_SPEED_MPS = 1.0e5
#: A gap longer than this is a session change (the entity left and came back), s.
SESSION_GAP_S = 30.0


@dataclass(frozen=True, slots=True)
class Event:
    """One event in an entity's recording (see :mod:`ident.events` for the kinds).

    Attributes
    ----------
    kind : str
        One of :data:`EVENT_KINDS`.
    t_start_s, t_end_s : float
        Where it is, s (the trace's own times). For a gap or a session change, the
        last sample before it and the first after it; for a warp, from its first
        sample (or the warp command) to the first sample after the landing; for a
        single-sample event both are that sample's time.
    size : float
        How big, in ``unit``: the velocity kick (m/s), the position jump (m), the
        outlier's distance from the track, the gap's length (s), the highest speed
        of a warp (m/s); NaN when not measured.
    unit : str
        Unit of ``size``.
    detail : str
        One line for a person.
    """

    kind: str
    t_start_s: float
    t_end_s: float
    size: float
    unit: str
    detail: str

    def to_dict(self) -> dict:
        """JSON-safe dict: ``kind``, ``t_start_s``, ``t_end_s``, ``detail``, ``size``, ``unit``."""
        return {
            "kind": self.kind,
            "t_start_s": self.t_start_s,
            "t_end_s": self.t_end_s,
            "detail": self.detail,
            "size": self.size if math.isfinite(self.size) else None,
            "unit": self.unit,
        }


def _duplicates(
    t: NDArray, cols: list[NDArray], noisy: bool, ok: NDArray
) -> tuple[NDArray, list[Event]]:
    """Samples to keep, and the duplicate events (repeats of the sample before).

    ``ok``: the samples whose columns are all finite.
    """
    same_t = np.concatenate(([False], np.diff(t) == 0.0))
    same_v = np.zeros(t.size, dtype=bool)
    if noisy:
        same_v[1:] = all_rows(cols[0][1:] == cols[0][:-1])
        for c in cols[1:]:
            same_v[1:] &= all_rows(c[1:] == c[:-1])
        same_v &= ok
    dup = same_t | same_v
    events = []
    for i in np.flatnonzero(dup).tolist():
        equal = all(np.array_equal(c[i], c[i - 1], equal_nan=True) for c in cols)
        what = (
            ("the same time stamp and values" if equal else "the same time stamp, other values")
            if same_t[i]
            else "the same values at the next time stamp"
        )
        events.append(
            Event(
                "duplicate",
                float(t[i]),
                float(t[i]),
                float(t[i] - t[i - 1]),
                "s",
                f"sample {i} repeats sample {i - 1} ({what}); left out",
            )
        )
    return ~dup, events


#: A velocity jump up to this many median sample steps after a command is its response.
COMMAND_RESPONSE_STEPS = 2.0


def _after_command(t_s: float, command_t: NDArray, dt0: float) -> bool:
    """Whether ``t_s`` is within :data:`COMMAND_RESPONSE_STEPS` steps after a command."""
    j = int(np.searchsorted(command_t, t_s, side="left")) - 1
    return j >= 0 and t_s - float(command_t[j]) <= COMMAND_RESPONSE_STEPS * dt0 * (1 + 1e-9)


def _noisy(t: NDArray, cols: list[NDArray]) -> bool:
    """Whether exactly repeated values are impossible: no value repeats by itself.

    On noisy (unquantised) data no component repeats exactly from one sample to the
    next; on noise-free or quantised data components repeat (an axis at rest, a ship
    at rest), and a repeated sample is motion, not a duplicate. Noisy when under 1 %
    of the consecutive component pairs of distinct times repeat alone (the other
    components of the sample changed) and under 5 % of the samples repeat whole.
    """
    step = np.diff(t) > 0.0
    if not step.any():
        return False
    same = np.concatenate([c[1:] == c[:-1] for c in cols], axis=1)[step]
    whole = all_rows(same)
    partial = same[~whole]
    if partial.size == 0 or float(whole.mean()) >= 0.05:
        return False
    return float(partial.mean()) < 0.01


def _speeds(t: NDArray, vel: NDArray | None, pos: NDArray | None) -> NDArray:
    """Speed at each sample, m/s: measured, else from the position step into it.

    Absurd values (1e308 m/s) give an infinite speed, which the warp test names.
    """
    if vel is not None:
        with np.errstate(over="ignore", invalid="ignore"):
            return row_norms(vel)
    s = np.zeros(t.size)
    steps = np.diff(t)
    with np.errstate(over="ignore", invalid="ignore"):
        s[1:] = row_norms(np.diff(pos, axis=0)) / steps
    # a move across a gap is judged as a session change, not as a speed
    s[1:][steps > GAP_FACTOR * float(np.median(steps))] = np.nan
    s[0] = s[1] if t.size > 1 else 0.0
    return s


def _runs(mask: NDArray) -> list[tuple[int, int]]:
    """[start, end) index runs where ``mask`` holds."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    on, off = np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()
    return list(zip(on, off, strict=True))


def _warps(
    t: NDArray,
    speed: NDArray,
    limit: float,
    warp_t: NDArray,
    next_t: NDArray,
    one_step_jumps: bool = False,
) -> tuple[NDArray, list[Event]]:
    """Samples inside warps (excluded), and the warp events.

    With ``one_step_jumps`` (speeds from position steps) a single fast step is left
    to the jump test: a teleport, not a warp.
    """
    fast = np.nan_to_num(speed, nan=0.0) > limit
    inside = np.zeros(t.size, dtype=bool)
    events = []
    runs = _runs(fast)
    used = set()
    for tc, tn in zip(warp_t.tolist(), next_t.tolist(), strict=True):
        # from the warp command to the end of the first run of warp speeds after it
        run = next((r for r in runs if t[r[0]] >= tc and t[r[0]] < tn), None)
        a = int(np.searchsorted(t, tc, side="left"))
        if run is not None:
            used.add(run)
            b = run[1]
        else:
            b = int(np.searchsorted(t, tn, side="left"))
        if b <= a:
            continue
        inside[a:b] = True
        peak = float(np.nanmax(speed[a:b]))
        events.append(
            Event(
                "warp",
                float(tc),
                float(t[b]) if b < t.size else float(t[-1]),
                peak,
                "m/s",
                f"a command with mode warp, {b - a} samples excluded to the landing "
                f"(top speed {peak:.4g} m/s)",
            )
        )
    for a, b in runs:
        if (a, b) in used:
            continue
        if one_step_jumps and b - a == 1 and b < t.size:
            continue  # one fast step between positions: a jump (teleport), not a warp
        inside[a:b] = True
        peak = float(np.max(speed[a:b]))
        events.append(
            Event(
                "warp",
                float(t[a]),
                float(t[b]) if b < t.size else float(t[-1]),
                peak,
                "m/s",
                f"{b - a} samples at speeds up to {peak:.4g} m/s, beyond the {limit:.4g} m/s "
                "no configuration reaches; excluded",
            )
        )
    return inside, events


def _noise_level(t: NDArray, col: NDArray | None, order: int, keep: NDArray | None) -> float:
    """Largest noise level of ``col``'s axes over its samples ``keep`` (None: all finite)."""
    if col is None:
        return 0.0
    if keep is not None:
        t, col = t[keep], col[keep]
    if t.size < order + 2:
        return 0.0
    return float(np.max(np.atleast_1d(estimate_noise(t, col, order=order))))


def detect_events(
    t: ArrayLike,
    *,
    velocity: ArrayLike | None = None,
    position: ArrayLike | None = None,
    command_t: ArrayLike | None = None,
    command_mode: Sequence[str] | None = None,
    vmax_mps: float | None = None,
    session_gap_s: float = SESSION_GAP_S,
) -> tuple[Event, ...]:
    """Events in one entity's trace: collisions, warps, teleports, gaps, session changes, ...

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s, non-decreasing (a repeated time is a duplicate).
    velocity : array_like, shape (n,) or (n, k), optional
        Measured velocity, m/s (NaN rows: missing samples).
    position : array_like, shape (n,) or (n, k), optional
        Measured position, m. At least one of ``velocity`` and ``position``.
    command_t : array_like, shape (c,), optional
        Times of the entity's commands (and module changes), s (sorted). A velocity
        jump within :data:`COMMAND_RESPONSE_STEPS` median steps after one is its
        response, not a collision.
    command_mode : sequence of str, length c, optional
        Their modes (``"warp"`` marks a warp; other modes are not used).
    vmax_mps : float, optional
        The highest speed any of the entity's configurations can reach, m/s (with
        its propulsion modules). Speeds beyond :data:`WARP_FACTOR` times it are a
        warp; without it, speeds beyond :data:`WARP_SPEED_MPS`.
    session_gap_s : float, optional
        A gap longer than this is a session change, s (default :data:`SESSION_GAP_S`).

    Returns
    -------
    tuple of Event
        Sorted by ``t_start_s`` (then kind); empty for a clean trace.

    Raises
    ------
    InvalidDataError
        Time not finite or going backwards, mismatched shapes, infinite values,
        ``command_mode`` without ``command_t`` or of another length.
    InsufficientDataError
        Fewer than :data:`ident.smooth.MIN_SAMPLES` usable samples in the whole trace.

    Notes
    -----
    Duplicates are removed first; warps are found from the speeds (and the warp
    commands) and excluded; the trace is cut at warps and at session changes; each
    remaining piece of at least :data:`ident.smooth.MIN_SAMPLES` samples goes
    through :func:`ident.smooth.smooth`, whose innovation test (normalised
    innovations beyond :data:`ident.smooth.JUMP_SIGMA`, noise estimated from the
    data) gives the outliers, teleports (position steps) and collisions (velocity
    kicks and jumps), and whose time steps give the gaps. With velocity measured and
    command times given, :func:`ident.eventkicks.first_order_kicks` names the
    single-step kicks the smoother found nothing at. A command change, however
    sharp, is not an event.

    Examples
    --------
    >>> from ident.model import step_velocity
    >>> rng = np.random.default_rng(0)
    >>> t = np.arange(0.0, 120.0)
    >>> v = step_velocity(t, 0.0, 0.0, 441.0, 2.29) + rng.standard_normal(t.size)
    >>> v[60:] += 180.0 * np.exp(-(t[60:] - 59.5) / 2.29)  # a collision at 59.5 s
    >>> [(e.kind, e.t_start_s) for e in detect_events(t, velocity=v)]
    [('collision', 60.0)]
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise InvalidDataError(f"time has shape {t.shape}; expected (n,)")
    n = t.size
    vel = _shaped("velocity", velocity, n)
    pos = _shaped("position", position, n)
    if vel is None and pos is None:
        raise InvalidDataError("detect_events needs velocity, position or both")
    cols = [c for c in (pos, vel) if c is not None]
    for name, c in (("position", pos), ("velocity", vel)):
        if c is not None and np.isinf(c).any():
            i, a = np.argwhere(np.isinf(c))[0]
            raise InvalidDataError(f"{name} at sample {i}, axis {a} is infinite ({c[i, a]})")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise InvalidDataError(f"time at sample {bad[0]} is not finite ({t[bad[0]]})")
    back = np.flatnonzero(np.diff(t) < 0.0)
    if back.size:
        i = int(back[0]) + 1
        raise InvalidDataError(
            f"time goes backwards at sample {i}: t[{i - 1}] = {t[i - 1]!r} s, t[{i}] = {t[i]!r} s"
        )
    if command_mode is not None and command_t is None:
        raise InvalidDataError("command_mode needs command_t")
    ct = np.asarray(command_t if command_t is not None else [], dtype=float).reshape(-1)
    modes = list(command_mode) if command_mode is not None else [""] * ct.size
    if len(modes) != ct.size:
        raise InvalidDataError(f"{ct.size} command times but {len(modes)} command modes")

    with shared_estimates():  # the noise of the same columns is estimated once
        return _events(t, vel, pos, cols, ct, modes, vmax_mps, session_gap_s)


def _events(
    t: NDArray,
    vel: NDArray | None,
    pos: NDArray | None,
    cols: list[NDArray],
    ct: NDArray,
    modes: list[str],
    vmax_mps: float | None,
    session_gap_s: float,
) -> tuple[Event, ...]:
    """:func:`detect_events` of checked columns (``cols``: the measured ones)."""
    # duplicates (exactly repeated values are impossible on noisy data only)
    pos_ok = finite_rows(pos) if pos is not None else None  # each column's finite samples
    vel_ok = finite_rows(vel) if vel is not None else None
    ok = vel_ok if pos_ok is None else pos_ok if vel_ok is None else pos_ok & vel_ok
    if int(ok.sum()) < MIN_SAMPLES:
        raise InsufficientDataError(
            f"event detection needs at least {MIN_SAMPLES} finite samples, got {int(ok.sum())}"
        )
    distinct = np.concatenate(([True], np.diff(t) > 0.0))
    tt = t[distinct & ok]
    pos_tt = pos[distinct & ok] if pos is not None else None
    vel_level = _noise_level(tt, vel[distinct & ok] if vel is not None else None, 3, None)

    @functools.cache
    def pos_level() -> float:
        """The position's noise level (0.0 without positions)."""
        return _noise_level(tt, pos_tt, 4, None)

    @functools.cache
    def noise() -> float:
        """The larger noise level (position's first), taken when a gap asks for it."""
        return max(pos_level(), vel_level)

    # noise > 0 is the velocity's when the position's level is not NaN (a NaN first
    # would win). The level itself, not only its divided differences: the jump test
    # below takes it on the same samples (shared_estimates then returns it) whenever
    # a position step beats the distance the speeds allow, as noise alone makes one
    if pos_tt is not None and vel_level > 0.0 and not math.isnan(pos_level()):
        has_noise = True
    else:
        has_noise = noise() > 0.0
    keep, events = _duplicates(t, cols, has_noise and _noisy(t, cols), ok)
    pos_fin = pos_ok[keep] if pos_ok is not None else None
    t, vel, pos = t[keep], None if vel is None else vel[keep], None if pos is None else pos[keep]
    ok = ok[keep]
    idx = np.flatnonzero(keep)  # original sample of each kept one (for messages)

    @functools.cache
    def pos_noise() -> float:
        """Position noise of the kept samples, taken when a step may be a jump."""
        return _noise_level(t, pos, 4, pos_fin) if pos is not None and vel is not None else 0.0

    # warps: from the speeds and the warp commands
    speed = _speeds(t, vel, pos)
    limit = WARP_FACTOR * float(vmax_mps) if vmax_mps is not None else WARP_SPEED_MPS
    warp = np.array([m == "warp" for m in modes], dtype=bool)
    next_t = np.concatenate((ct[1:], [np.inf])) if ct.size else ct
    in_warp, warp_events = _warps(
        t, speed, limit, ct[warp], next_t[warp], one_step_jumps=vel is None
    )
    events += warp_events

    # cut points: warps, and gaps that are session changes
    steps = np.diff(t)
    dt0 = float(np.median(steps)) if steps.size else 1.0
    starts = [0] if not in_warp[0] else []
    for _a, b in _runs(in_warp):
        if b < t.size:
            starts.append(b)
    for i in np.flatnonzero(steps > GAP_FACTOR * dt0) + 1:
        if in_warp[i] or in_warp[i - 1]:
            continue
        gap = float(steps[i - 1])
        jump = reach = math.nan
        if pos is not None and np.all(np.isfinite(pos[[i - 1, i]])):
            lo, hi = max(0, i - 5), min(t.size, i + 5)
            fastest = float(np.nanmax(speed[lo:hi])) if vel is not None else math.nan
            if not math.isfinite(fastest):  # position only: speeds on either side
                s_near = np.r_[speed[max(1, i - 4) : i], speed[i + 1 : hi]]
                fastest = float(np.max(s_near)) if s_near.size else 0.0
            jump = float(np.linalg.norm(pos[i] - pos[i - 1]))
            reach = 1.5 * fastest * gap + JUMP_SIGMA * math.sqrt(2.0) * noise()
        if gap > session_gap_s or (math.isfinite(jump) and jump > reach):
            moved = f", moved {jump:.4g} m" if math.isfinite(jump) else ""
            events.append(
                Event(
                    "session_change",
                    float(t[i - 1]),
                    float(t[i]),
                    gap,
                    "s",
                    f"gone for {gap:.4g} s after sample {idx[i - 1]}{moved}; the trace restarts "
                    f"at sample {idx[i]}",
                )
            )
            starts.append(int(i))
    starts = sorted(set(starts))

    # each piece through the smoother's innovation test
    for a, b_next in zip(starts, [*starts[1:], t.size], strict=True):
        # the piece ends at its first sample inside a warp
        inside = np.flatnonzero(in_warp[a:b_next])
        b = a + int(inside[0]) if inside.size else b_next
        piece = slice(a, b)
        finite = ok[piece]
        if int(finite.sum()) < MIN_SAMPLES:
            continue
        # velocity measured: the smoother runs on it (a kick shows there, not in the
        # integrated positions) and the positions are checked against it for jumps
        if vel is not None:
            sm = smooth(t[piece], velocity=vel[piece])
        else:
            sm = smooth(t[piece], position=pos[piece])
        events += [
            _event(
                g,
                t[piece],
                idx[a:b],
                finite,
                pos[piece] if pos is not None and vel is None else None,
                speed[piece],
            )
            for g in sm.glitches
            if g.shape != "undecided"  # too few samples after it to say what it is
        ]
        if vel is not None and pos is not None:
            events += _position_jumps(
                t[piece], vel[piece], pos[piece], finite, idx[a:b], dt0, pos_noise
            )
        if vel is not None:
            seen = {g.index for g in sm.glitches if g.kind in ("outlier", "jump")}
            events += _kick_events(t[piece], vel[piece], finite, idx[a:b], ct, modes, seen)
    # a velocity jump right after a command (or module) change is its response, not a
    # collision: the first samples after it show it
    if ct.size:
        events = [
            e
            for e in events
            if not (e.kind == "collision" and _after_command(e.t_start_s, ct, dt0))
        ]
    # a duplicate left out leaves a hole of one sample: not also a gap
    dup_t = [e.t_start_s for e in events if e.kind == "duplicate"]
    events = [
        e
        for e in events
        if not (
            e.kind == "gap"
            and e.size <= 2.0 * dt0 * (1.0 + 1e-6)
            and any(e.t_start_s < d < e.t_end_s or d == e.t_end_s for d in dup_t)
        )
    ]
    order = {k: j for j, k in enumerate(EVENT_KINDS)}
    events.sort(key=lambda e: (e.t_start_s, order[e.kind]))
    return tuple(events)


def _kick_events(
    t: NDArray,
    vel: NDArray,
    finite: NDArray,
    idx: NDArray,
    ct: NDArray,
    modes: Sequence[str],
    seen: set[int],
) -> list[Event]:
    """Collisions the first-order relation finds (:mod:`ident.eventkicks`) in a piece
    where the smoother found nothing at or next to the kicked sample (``seen``: its
    glitches' samples)."""
    if not ct.size or int(finite.sum()) < MIN_SAMPLES:
        return []
    v = vel[finite]
    noise = np.atleast_1d(estimate_noise(t[finite], v, order=3)).astype(float)
    scale = float(np.max(np.abs(v))) if v.size else 0.0
    noise = np.maximum(noise, 1e-6 * max(scale, 1.0))
    out = []
    for q in first_order_kicks(t, vel, noise, ct, modes):
        if seen & {q.index - 1, q.index, q.index + 1}:
            continue
        out.append(
            Event(
                "collision",
                float(t[q.index]),
                float(t[q.index]),
                q.size,
                "m/s",
                f"sample {idx[q.index]}: velocity kicked by {q.size:.4g} m/s ({q.sigma:.3g} "
                f"sigma) between two samples, then relaxing as before (factor {q.k:.3g} per "
                "step): a collision",
            )
        )
    return out


def _position_jumps(
    t: NDArray,
    vel: NDArray,
    pos: NDArray,
    ok: NDArray,
    idx: NDArray,
    dt0: float,
    noise: Callable[[], float],
) -> list[Event]:
    """Teleports: position steps the measured velocities cannot make (no gap between).

    Each step is compared with the trapezoid of the velocities at its ends; a step off
    by more than 1.5 times the distance the fastest speed around it covers (plus the
    position noise, ``noise()``, >= 0 or NaN: taken only when a step is off by more
    than that distance alone) is a jump. ``ok``: the samples whose velocity and position
    are finite.
    """
    if t.size < 2:
        return []
    steps = np.diff(t)
    dpos = np.diff(pos, axis=0)
    off = row_norms(dpos - 0.5 * (vel[1:] + vel[:-1]) * steps[:, None])
    # the fastest usable speed over samples i-4 .. i+1 of each step's end sample i
    speed = np.where(ok, row_norms(vel), -np.inf)
    padded = np.concatenate((np.full(4, -np.inf), speed, [-np.inf]))
    fastest = np.maximum(padded[1:-5], padded[2:-4])  # windows of 6 from the second
    for j in range(3, 7):
        np.maximum(fastest, padded[j : padded.size - 6 + j], out=fastest)
    usable = ok[1:] & ok[:-1] & (steps <= GAP_FACTOR * dt0)
    travel = 1.5 * fastest * steps
    with np.errstate(invalid="ignore"):
        if not (usable & (off > travel)).any():
            return []  # the noise only raises the reach
    reach = travel + JUMP_SIGMA * math.sqrt(2.0) * noise()
    with np.errstate(invalid="ignore"):
        jumps = np.flatnonzero(usable & (off > reach)) + 1
    out = []
    for i in jumps:
        jump = float(np.linalg.norm(dpos[i - 1]))
        out.append(
            Event(
                "teleport",
                float(t[i]),
                float(t[i]),
                jump,
                "m",
                f"sample {idx[i]}: the position jumped {jump:.4g} m, {off[i - 1]:.4g} m more "
                "than the measured velocities move it",
            )
        )
    return out


def _event(
    g: Glitch, t: NDArray, idx: NDArray, finite: NDArray, pos: NDArray | None, speed: NDArray
) -> Event:
    """An event from one of the smoother's glitches over a piece.

    ``t``, ``idx``, ``finite``, ``pos``, ``speed``: the piece's times, original sample
    numbers, finite mask, positions (or None) and speeds.
    """
    i = g.index
    if g.kind == "dropped_samples":
        gap = float(t[i] - t[i - 1])
        return Event("gap", float(t[i - 1]), float(t[i]), gap, "s", g.detail)
    if g.kind == "missing":
        e = i
        while e + 1 < t.size and not finite[e + 1]:
            e += 1
        t0, t1 = float(t[max(i - 1, 0)]), float(t[min(e + 1, t.size - 1)])
        return Event("gap", t0, t1, t1 - t0, "s", g.detail)
    if g.kind == "outlier":
        return Event("outlier", float(t[i]), float(t[i]), g.size, g.unit, g.detail)
    kind, size, unit = "collision", g.size, g.unit
    if pos is not None and i > 0 and finite[i - 1]:
        # a position step no speed around it can make is a teleport, whatever the shape
        jump = float(np.linalg.norm(pos[i] - pos[i - 1]))
        # the steps before it and the one after (a kick keeps the speed up after it;
        # after a jump the steps are back to normal)
        near = np.r_[speed[max(i - 4, 1) : i], speed[i + 1 : i + 2]]
        near = near[np.isfinite(near)]
        reach = 1.5 * (float(np.max(near)) if near.size else 0.0) * float(t[i] - t[i - 1])
        if (g.shape == "step" and g.unit == "m") or jump > 2.0 * reach:
            kind, size, unit = "teleport", jump, "m"
    return Event(kind, float(t[i]), float(t[i]), size, unit, f"sample {idx[i]}: {g.detail}")
