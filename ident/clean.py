"""clean: the samples and commands a segmentation can use, and a note for each fault.

The first step of the segment stage (:mod:`ident.segment` re-exports these names):
non-finite values, duplicate timestamps and time going backwards are excluded and
noted by sample index; commands the model cannot follow (a fraction outside
[0, 1], a non-finite direction, two different commands at one instant) are marked
and noted. Nothing is dropped silently.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ident.numeric import finite_rows

__all__ = [
    "MAX_ABS_VALUE",
    "clean_samples",
    "float_columns",
    "sample_segments",
    "state_arrays",
    "usable_commands",
]

#: the state columns :func:`state_arrays` reads: time, velocity, position
_STATE_COLUMNS = ("t_s", "vx", "vy", "vz", "x", "y", "z")


def float_columns(frame: pd.DataFrame, names: Sequence[str]) -> NDArray:
    """The named columns of a table as floats, one column of the array each.

    The values of ``frame[c].to_numpy(dtype=float)`` for each name ``c``, without a
    column-by-column walk through pandas: a table whose columns are all numeric (a
    state table) is converted once as a whole; another (a string column) column by
    column.

    Parameters
    ----------
    frame : DataFrame
    names : sequence of str
        Column names (KeyError for one the table lacks).

    Returns
    -------
    ndarray, shape (len(frame), len(names))
        A new array (its own, writable), in the columns' units.
    """
    if not frame.columns.is_unique:
        return frame[list(names)].to_numpy(dtype=float)
    at = [frame.columns.get_loc(c) for c in names]
    try:
        whole = frame.to_numpy(dtype=float)
    except (TypeError, ValueError):  # a column that is not numeric
        return np.column_stack([frame[c].to_numpy(dtype=float) for c in names])
    return whole[:, at]


def state_arrays(states: pd.DataFrame) -> tuple[NDArray, NDArray, str, str]:
    """Times, measured output, what it is and its unit, from a state table.

    Velocity is fitted where any sample has it; otherwise position.

    Returns
    -------
    t : ndarray, shape (n,)
        s.
    y : ndarray, shape (n, 3)
        Velocity (m/s) or position (m).
    measured : {"velocity", "position"}
    units : {"m/s", "m"}
    """
    cols = float_columns(states, _STATE_COLUMNS)
    t, vel, pos = cols[:, 0], cols[:, 1:4], cols[:, 4:7]
    if np.isfinite(vel).any(axis=1).any():
        return t, vel, "velocity", "m/s"
    return t, pos, "position", "m"


def sample_segments(t: NDArray, starts: NDArray) -> NDArray:
    """Index of the segment each time falls in (-1: before the first start)."""
    return np.searchsorted(np.asarray(starts, dtype=float), t, side="right") - 1


#: Largest magnitude accepted for a sample, in SI units (m or m/s): 1e15 m is about
#: 7000 AU, beyond any solar system; larger values are corruption, not data.
MAX_ABS_VALUE = 1e15


def clean_samples(t: NDArray, y: NDArray) -> tuple[NDArray, list[str]]:
    """Mask of samples fit to use, and a note for each fault found.

    Non-finite values, repeated timestamps (all but the first kept) and timestamps
    that go backwards are excluded and reported by sample index; nothing is dropped
    without a note.
    """
    n = t.size
    keep = np.ones(n, dtype=bool)
    notes: list[str] = []
    bad = ~(finite_rows(y) & np.isfinite(t))
    if bad.any():
        idx = np.flatnonzero(bad)
        notes.append(
            f"{idx.size} sample(s) with NaN or infinite values excluded ({_ranges(idx, t)})"
        )
        keep &= ~bad
    tt = np.where(np.isfinite(t), t, -np.inf)
    running = np.maximum.accumulate(tt)
    back = np.zeros(n, dtype=bool)
    back[1:] = tt[1:] < running[:-1]
    if back.any():
        idx = np.flatnonzero(back)
        notes.append(f"{idx.size} sample(s) with time going backwards excluded ({_ranges(idx, t)})")
        keep &= ~back
    dup = np.zeros(n, dtype=bool)
    dup[1:] = (tt[1:] == running[:-1]) & ~back[1:]
    if dup.any():
        idx = np.flatnonzero(dup)
        notes.append(f"{idx.size} sample(s) with duplicate timestamps excluded ({_ranges(idx, t)})")
        keep &= ~dup
    return keep, notes


def _ranges(idx: NDArray, t: NDArray, limit: int = 3) -> str:
    """'samples 4-6 (t=0.4-0.6 s), 19 (t=1.9 s)' for a sorted index array."""
    if idx.size == 0:
        return ""
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.r_[idx[0], idx[breaks + 1]]
    ends = np.r_[idx[breaks], idx[-1]]
    parts = []
    for a, b in zip(starts[:limit], ends[:limit], strict=False):
        ta, tb = t[a], t[b]
        if a == b:
            parts.append(f"sample {a} (t={ta:.6g} s)")
        else:
            parts.append(f"samples {a}-{b} (t={ta:.6g}-{tb:.6g} s)")
    more = len(starts) - limit
    return ", ".join(parts) + (f" and {more} more range(s)" if more > 0 else "")


def usable_commands(commands: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """Commands the model can follow; the others are marked (direction NaN) and noted.

    A speed fraction outside [0, 1] (docs/log-format.md) or a non-finite direction or
    fraction cannot be modelled: the segment it starts is reported as
    ``bad_command`` and its samples are left out, never fitted silently.
    """
    if len(commands) == 0:
        return commands, []
    f = commands["speed_fraction"].to_numpy(dtype=float)
    # column by column: a list of names would build a frame first
    d = np.column_stack([commands[c].to_numpy(dtype=float) for c in ("dx", "dy", "dz")])
    t = commands["t_s"].to_numpy(dtype=float)
    bad_f = ~np.isfinite(f) | (f < 0.0) | (f > 1.0)
    bad_d = ~np.all(np.isfinite(d), axis=1)
    # commands issued at the same instant with different content: which one held is
    # ambiguous (log order across chunks is not guaranteed), so none is modelled
    key = np.column_stack([d, f])
    same_t = np.zeros(t.size, dtype=bool)
    order = np.argsort(t, kind="stable")
    ts, ks = t[order], key[order]
    clash = (ts[1:] == ts[:-1]) & ~np.all(
        (ks[1:] == ks[:-1]) | (np.isnan(ks[1:]) & np.isnan(ks[:-1])), axis=1
    )
    same_t[order[1:][clash]] = True
    same_t[order[:-1][clash]] = True
    bad = bad_f | bad_d | same_t
    if not bad.any():
        return commands, []
    notes = []
    if same_t.any():
        idx = np.flatnonzero(same_t)
        shown = ", ".join(f"t={v:.6g} s" for v in np.unique(t[idx])[:3])
        notes.append(
            f"{idx.size} commands issued at the same time with different content ({shown}): "
            "which one held is ambiguous, so their segments are not modelled"
        )
    if (bad_f & ~same_t).any():
        idx = np.flatnonzero(bad_f & ~same_t)
        shown = ", ".join(f"{float(f[i])!r} at t={t[i]:.6g} s" for i in idx[:3])
        notes.append(
            f"{idx.size} command(s) with speed_fraction outside [0, 1] ({shown}"
            + (" ..." if idx.size > 3 else "")
            + "): their segments are not modelled"
        )
    if (bad_d & ~bad_f & ~same_t).any():
        idx = np.flatnonzero(bad_d & ~bad_f & ~same_t)
        notes.append(
            f"{idx.size} command(s) with a non-finite direction (first at t={t[idx[0]]:.6g} s): "
            "their segments are not modelled"
        )
    out = commands.copy()
    for j, c in enumerate(("dx", "dy", "dz")):
        out[c] = np.where(bad, np.nan, d[:, j])
    return out, notes
