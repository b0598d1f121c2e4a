"""Simulation time of a tick-rate log whose server was under time dilation (docs/simulate.md).

Under load a server slows its clock: each tick still advances the simulation by one
tick (EVE: 1 s) but takes up to 10 s of wall time, and a recorder that logs wall-clock
times shows ticks spaced more than one tick apart. The physics runs in simulation
time, so an entity's tables are mapped to simulation seconds before they are fitted.

:func:`simulation_time` finds the time base of one entity from its state samples:

- exactly, from the ``tick`` column (log format 1.1: the server's tick number) where
  present: simulation time is ``tick * tick_s``;
- otherwise from the tick spacing: a tick-rate log's samples are whole ticks apart,
  so a sustained stretch of samples spaced more than the nominal tick, and not by
  whole ticks, is dilated; each interval advances the simulation by
  ``round(dt / local spacing)`` ticks, the local spacing being the running median.
  A stretch of only two such intervals (a log that ends, or a ship that leaves,
  just into the dilation) counts when no catch-up follows it (a late sample is
  followed by a short interval). A factor of exactly 1/2, 1/3, ... spaces the
  samples by whole ticks, as dropped samples do; where positions and velocities
  are logged, the moves between samples tell the two apart (one tick of motion per
  interval, or several); a ship at rest tells nothing, and such a stretch is left
  as dropped samples (the tick field tells).

The map from log to simulation time is piecewise linear through the samples (the
server's wall clock is linear within a tick), with slope 1 before the first and after
the last sample; simulation seconds count from the same origin as log seconds (the
first sample keeps its time). :meth:`TimeBase.to_simulation` maps an entity's state,
command and module tables; :meth:`TimeBase.events` names the dilated stretches
(``kind`` ``time_dilation``, log times, the factor: simulation s per log s).

This module is a pure function over an entity's tables; it sits between read and
smooth and imports neither.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from ident.clean import float_columns
from ident.events import Event

#: the state columns the motion check of whole-tick spacing reads
_KINEMATICS = ("x", "y", "z", "vx", "vy", "vz")
__all__ = ["DilatedStretch", "TimeBase", "simulation_time"]

#: an interval is dilated when it advances the simulation by less than this fraction
#: of its log time (2 % below real time: well above a recorder's timestamp jitter)
SLOW = 0.98
#: without the tick field, a stretch needs this many consecutive dilated intervals
#: (fewer are late or jittered samples, not a slowed server)
MIN_RUN = 3
#: running-median window of the sample spacing (intervals)
WINDOW = 5
#: a stretch shorter than MIN_RUN needs its intervals this much below real time
#: (5 %: beyond any plausible drift of a recorder's clock over a few samples)
SHORT_SLOW = 0.95


@dataclass(frozen=True, slots=True)
class DilatedStretch:
    """One stretch of time dilation.

    Attributes
    ----------
    t_start_s, t_end_s : float
        Its log (wall-clock) times, s.
    sim_start_s, sim_end_s : float
        Its simulation times, s.
    factor : float
        Simulation seconds per log second over it (EVE's TiDi factor, in (0, 1)).
    """

    t_start_s: float
    t_end_s: float
    sim_start_s: float
    sim_end_s: float
    factor: float


@dataclass(frozen=True, slots=True)
class TimeBase:
    """Log -> simulation time of one entity.

    Attributes
    ----------
    tick_s : float
        Nominal server tick, s.
    source : {"tick", "spacing"}
        From the ``tick`` field, or inferred from the sample spacing.
    wall_s, sim_s : ndarray, shape (n,)
        Knots of the piecewise-linear map: log seconds and simulation seconds.
    stretches : tuple of DilatedStretch
    """

    tick_s: float
    source: str
    wall_s: NDArray
    sim_s: NDArray
    stretches: tuple[DilatedStretch, ...]

    def to_sim(self, t_s: NDArray) -> NDArray:
        """Simulation seconds of log times ``t_s`` (slope 1 outside the knots)."""
        t = np.asarray(t_s, dtype=float)
        out = np.interp(t, self.wall_s, self.sim_s)
        before, after = t < self.wall_s[0], t > self.wall_s[-1]
        out[before] = self.sim_s[0] + (t[before] - self.wall_s[0])
        out[after] = self.sim_s[-1] + (t[after] - self.wall_s[-1])
        return out

    def to_simulation(self, *tables: pd.DataFrame) -> tuple[pd.DataFrame, ...]:
        """Each table with its ``t_s`` column in simulation seconds (copies)."""
        out = []
        for table in tables:
            table = table.copy()
            if len(table):
                table["t_s"] = self.to_sim(table["t_s"].to_numpy(dtype=float))
            out.append(table)
        return tuple(out)

    def events(self) -> list[Event]:
        """A ``time_dilation`` event per stretch (log times; ``size`` the factor, the
        simulation seconds per log second; ``detail`` the simulation times and the source)."""
        return [
            Event(
                kind="time_dilation",
                t_start_s=s.t_start_s,
                t_end_s=s.t_end_s,
                size=s.factor,
                unit="sim s per log s",
                detail=(
                    f"factor {s.factor:.4g}: simulation {s.sim_start_s:.6g} s to "
                    f"{s.sim_end_s:.6g} s (from the "
                    f"{'tick field' if self.source == 'tick' else 'tick spacing'})"
                ),
            )
            for s in self.stretches
        ]

    def note(self) -> str:
        """The note an entity result carries: where, how much, and what was fitted."""
        parts = ", ".join(
            f"{s.t_start_s:.6g}-{s.t_end_s:.6g} s factor {s.factor:.3g}" for s in self.stretches
        )
        how = "the tick field" if self.source == "tick" else "the tick spacing"
        return (
            f"time dilation (from {how}): {parts}; fitted in simulation seconds "
            f"(tick {self.tick_s:g} s), segment times are simulation times"
        )


def _nice(x: float) -> float:
    nice = float(f"{x:.3g}")
    return nice if abs(nice - x) <= 2e-3 * x else x


def _runs(mask: NDArray) -> list[tuple[int, int]]:
    """``[a, b)`` index ranges where ``mask`` is True."""
    padded = np.zeros(mask.size + 2, dtype=np.int8)
    padded[1:-1] = mask
    edges = np.diff(padded)
    starts, ends = np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()
    return list(zip(starts, ends, strict=True))


def simulation_time(states: pd.DataFrame, *, tick_s: float | None = None) -> TimeBase | None:
    """The time base of one entity, or None when its log shows no time dilation.

    Parameters
    ----------
    states : DataFrame
        The entity's ``/ship/state`` table: ``t_s`` (log s) and, where the log has
        it (format 1.1), ``tick`` (the server's tick number, NaN where absent).
    tick_s : float, optional
        The server tick, s (default: the smallest regular sample spacing, per tick).

    Returns
    -------
    TimeBase or None
        None when nothing is dilated (or the log is not tick-rate): fit log time.
    """
    if "tick" in states:
        t, tick = float_columns(states, ("t_s", "tick")).T
    else:
        t, tick = states["t_s"].to_numpy(dtype=float), None
    ok = np.isfinite(t)
    if tick is not None and np.isfinite(tick[ok]).sum() >= 3:
        good = ok & np.isfinite(tick)
        return _from_ticks(t[good], tick[good], tick_s)
    kin = None
    if all(c in states for c in _KINEMATICS):

        def kin() -> NDArray:
            # taken only for a run of whole multiples of a tick (rare)
            return float_columns(states, _KINEMATICS)[ok]

    return _from_spacing(t[ok], tick_s, kin)


def _monotone(w: NDArray, k: NDArray) -> tuple[NDArray, NDArray]:
    """Knots sorted by log time with strictly increasing log and tick values."""
    order = np.argsort(w, kind="stable")
    w, k = w[order], k[order]
    keep = np.append(True, (np.diff(w) > 0) & (np.diff(k) > 0))
    return w[keep], k[keep]


def _build(w: NDArray, k: NDArray, tick_s: float, dilated: NDArray, source: str, min_run: int):
    """The TimeBase of knots ``(w, k ticks)``, None without a dilated run."""
    sim = w[0] + (k - k[0]) * tick_s
    stretches = []
    for a, b in _runs(dilated):
        if b - a < min_run:
            continue
        dw, ds = w[b] - w[a], sim[b] - sim[a]
        stretches.append(
            DilatedStretch(float(w[a]), float(w[b]), float(sim[a]), float(sim[b]), float(ds / dw))
        )
    if not stretches:
        return None
    for arr in (w, sim):
        arr.setflags(write=False)
    return TimeBase(float(tick_s), source, w, sim, tuple(stretches))


def _from_ticks(w: NDArray, k: NDArray, tick_s: float | None) -> TimeBase | None:
    w, k = _monotone(w, k)
    if w.size < 3:
        return None
    dk, dw = np.diff(k), np.diff(w)
    if tick_s is None:
        tick_s = _nice(float(np.quantile(dw / dk, 0.1)))
    dilated = dk * tick_s < SLOW * dw
    return _build(w, k, tick_s, dilated, "tick", 1)


def _from_spacing(
    w: NDArray, tick_s: float | None, kin: Callable[[], NDArray] | None
) -> TimeBase | None:
    """The TimeBase from the sample spacing alone; ``kin()`` gives the samples'
    ``x, y, z, vx, vy, vz`` (rows of ``w``) when asked, None: not in the log."""
    order = np.argsort(w, kind="stable")
    w = w[order]
    dw = np.diff(w)
    pos = dw > 0
    if pos.sum() < 2 * MIN_RUN:
        return None
    first = np.append(True, pos)
    w = w[first]
    dw = dw[pos]
    nominal = tick_s if tick_s is not None else _nice(float(np.quantile(dw, 0.1)))
    r = dw / nominal
    # a tick-rate log: most intervals are whole ticks
    whole = np.abs(r - np.round(r)) <= 0.01 * np.maximum(np.round(r), 1)
    if whole.mean() < 0.5:
        return None
    local = running_median(dw, WINDOW)
    local = np.maximum(local, nominal)
    n = np.maximum(np.round(dw / local), 1.0)
    # a local spacing of whole ticks is dropped samples, not dilation (so a factor of
    # exactly 1/2, 1/3, ... needs the tick field)
    q = local / nominal
    dilated = (n * nominal < SLOW * dw) & (np.abs(q - np.round(q)) > 0.02 * np.round(q))
    # short runs are late or jittered samples: whole ticks there
    for a, b in _runs(dilated):
        if b - a < MIN_RUN:
            dilated[a:b] = False
    n = np.where(dilated, n, np.maximum(np.round(r), 1.0))
    for a, b in _short_stretches(dw, r, whole, dilated):
        dilated[a:b] = True
        n[a:b] = np.maximum(np.round(dw[a:b] / float(np.median(dw[a:b]))), 1.0)
    runs = _whole_runs(r, whole, dilated) if kin is not None else []
    if runs:
        moves = kin()[order][first]
        for a, b, m in runs:
            if _ticks_moved(moves[a : b + 1], dw[a:b], m) == 1:
                dilated[a:b] = True  # the ship moved m times less than the log time
                n[a:b] = np.round(r[a:b]) / m
    k = np.append(0.0, np.cumsum(n))
    return _build(w, k, nominal, dilated, "spacing", 1)


#: a sorting network of five values: nine compare-exchange pairs (it sorts every 0-1
#: input, hence every input)
_SORT5 = ((0, 1), (3, 4), (2, 4), (2, 3), (0, 3), (0, 2), (1, 4), (1, 3), (1, 2))


def running_median(x: NDArray, window: int) -> NDArray:
    """Median of each value's centred window of ``window`` (odd) values, as many as
    there are at the ends: what pandas' ``Series(x).rolling(window, center=True,
    min_periods=1).median()`` gives for finite ``x``, in the units of ``x``."""
    x = np.asarray(x, dtype=float)
    n, half = x.size, window // 2
    out = np.empty(n)
    if n >= window:  # the full windows: the middle of each sorted one
        rows = sliding_window_view(x, window)
        if window == 5:  # element-wise through the network, not a sort per window
            v = [rows[:, j] for j in range(5)]
            for a, b in _SORT5:
                v[a], v[b] = np.minimum(v[a], v[b]), np.maximum(v[a], v[b])
            out[half : n - half] = v[2]
        else:
            out[half : n - half] = np.sort(rows, axis=1)[:, half]
    # the windows cut short by an end (an even count: the mean of its two middles)
    for i in sorted({*range(min(half, n)), *range(max(n - half, 0), n)}):
        v = sorted(x[max(i - half, 0) : i + half + 1].tolist())
        m = len(v) // 2
        out[i] = v[m] if len(v) % 2 else (v[m - 1] + v[m]) / 2
    return out


def _short_stretches(
    dw: NDArray, r: NDArray, whole: NDArray, dilated: NDArray
) -> list[tuple[int, int]]:
    """Runs of 2 to ``MIN_RUN - 1`` dilated intervals the running median misses.

    A stretch that short (a ship that leaves, or a log that ends, a tick or two into
    the dilation) is told from late samples by what follows it: a late sample is
    followed by a short interval (the recorder catches up to the tick grid), a
    dilated stretch is not. So a run of intervals off the tick grid and longer than a
    tick (by :data:`SHORT_SLOW`), of one spacing (within 2 %), with no interval
    shorter than a tick in the :data:`WINDOW` intervals after it, is dilated (one tick
    per interval).
    """
    off = ~whole & (r * SHORT_SLOW > 1.0) & ~dilated
    out = []
    for a, b in _runs(off):
        if not 2 <= b - a < MIN_RUN or dw[a:b].max() > 1.02 * dw[a:b].min():
            continue
        if np.any(r[b : b + WINDOW] < SLOW):
            continue  # caught up: late samples
        out.append((a, b))
    return out


#: a whole-tick run is told apart when one hypothesis misfits the moves this many
#: times (in squares) more than the other: 5 times the distance
DECISIVE = 25.0


def _whole_runs(r: NDArray, whole: NDArray, dilated: NDArray) -> list[tuple[int, int, int]]:
    """Runs of intervals of whole numbers of ticks, at least 2, all multiples of the
    run's smallest ``m`` (``(a, b, m)``, intervals ``a .. b-1``), with at least
    :data:`MIN_RUN` intervals of ``m`` ticks; not already dilated."""
    m = np.where(whole & ~dilated, np.round(r), 0.0)
    out = []
    for a, b in _runs(m >= 2):
        base = float(m[a:b].min())
        if np.all(m[a:b] % base == 0) and int(np.sum(m[a:b] == base)) >= MIN_RUN:
            out.append((a, b, int(base)))
    return out


def _ticks_moved(kin: NDArray, ticks: NDArray, m: int) -> int | None:
    """Ticks per ``m`` the motion shows over a run of intervals of ``ticks`` ticks
    (multiples of ``m``): 1 (a dilated server, factor ``1/m``), ``m`` (dropped
    samples) or None (can't tell).

    ``kin``: positions and velocities (``x, y, z, vx, vy, vz``) at the run's samples;
    ``ticks``: each interval's length in nominal ticks, s per tick folded in. Each
    interval's move is compared with the trapezoid of its end velocities over
    ``ticks / m`` and over ``ticks``; one hypothesis must misfit :data:`DECISIVE`
    times less than the other (a ship at rest tells nothing).
    """
    dx = np.diff(kin[:, :3], axis=0)
    vbar = 0.5 * (kin[1:, 3:] + kin[:-1, 3:])
    ok = np.all(np.isfinite(dx), axis=1) & np.all(np.isfinite(vbar), axis=1)
    if int(ok.sum()) < MIN_RUN:
        return None
    dx, vbar, span = dx[ok], vbar[ok], ticks[ok][:, None]
    one = float(np.sum((dx - vbar * (span / m)) ** 2))
    many = float(np.sum((dx - vbar * span) ** 2))
    if DECISIVE * one < many:
        return 1
    if DECISIVE * many < one:
        return m
    return None
