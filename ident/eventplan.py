"""Fitting around an entity's events (issue 9, SPEC section 2.1).

:func:`entity_events` runs :func:`ident.events.detect_events` (the smoother's
innovation test) on an entity's clean samples and :func:`plan_around` turns what it
finds into the fit's plan: samples to exclude (warps, outliers, repeats) and the
times a new stretch with a free initial state starts (a collision's kick, a session
change's return, a warp's landing; a teleport for position fits). Gaps are bridged
by the model, which is continuous in time. :func:`segments_with_events` names the
events in the segments they fall in; :func:`merge_events` merges events found
earlier in the pipeline (time dilation).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ident.clean import float_columns
from ident.errors import InsufficientDataError
from ident.events import EVENT_KINDS, Event, detect_events
from ident.experiment import Experiment
from ident.stats import noise_floor

if TYPE_CHECKING:  # the segment results it annotates (assembled later)
    from ident.results import SegmentResult

__all__ = [
    "EventPlan",
    "entity_events",
    "merge_events",
    "plan_around",
    "segments_with_events",
    "stretch_floor",
]


@dataclass(frozen=True, slots=True)
class EventPlan:
    """How a fit goes around an entity's events (:func:`plan_around`).

    Attributes
    ----------
    exclude : ndarray of bool, shape (n,)
        Samples left out of the fit (warps, outliers, repeated values).
    breaks : ndarray, shape (b,)
        Times a new stretch (free initial state) starts, s: after a collision's kick,
        a session change, a warp's landing (and a teleport, for position fits).
    notes : tuple of str
        One line per event: what it is and what the fit does about it.
    """

    exclude: NDArray
    breaks: NDArray
    notes: tuple[str, ...]


def plan_around(events: Sequence[Event], t: ArrayLike, measured: str) -> EventPlan:
    """The samples to exclude and the stretch breaks for a fit around ``events``.

    Parameters
    ----------
    events : sequence of Event
        From :func:`detect_events` (other kinds, e.g. ``time_dilation``, are noted
        only).
    t : array_like, shape (n,)
        The sample times the fit uses, s.
    measured : {"velocity", "position"}
        What is fitted: a teleport needs a free state only when position is.

    Notes
    -----
    A collision splits its segment (the state from the first kicked sample on is free;
    the command, tau and VMAX carry on); a session change likewise from the first
    sample after it, and a warp from its landing, its samples (from the warp
    command) excluded; outliers and repeated values are excluded; a plain gap is
    bridged by the model (which is continuous in time) and needs nothing.
    """
    t = np.asarray(t, dtype=float)
    exclude = np.zeros(t.size, dtype=bool)
    breaks: list[float] = []
    notes: list[str] = []
    for e in events:
        at = f"at t = {e.t_start_s:.6g} s"
        size = f"{e.size:.4g} {e.unit}" if math.isfinite(e.size) else ""
        if e.kind == "collision":
            breaks.append(e.t_start_s)
            notes.append(
                f"collision {at} (velocity kick {size}): the fit restarts there with a free "
                "velocity; the same tau and VMAX carry on"
            )
        elif e.kind == "session_change":
            breaks.append(e.t_end_s)
            notes.append(
                f"session change from t = {e.t_start_s:.6g} s to {e.t_end_s:.6g} s "
                f"(gone {size}): the fit restarts after it with a free state"
            )
        elif e.kind == "warp":
            inside = (t >= e.t_start_s) & (t < e.t_end_s)
            exclude |= inside
            breaks.append(e.t_end_s)
            notes.append(
                f"warp from t = {e.t_start_s:.6g} s to {e.t_end_s:.6g} s (top speed {size}): "
                f"{int(inside.sum())} sample(s) excluded, the fit restarts at the landing "
                "with a free state"
            )
        elif e.kind == "teleport":
            if measured == "position":
                breaks.append(e.t_start_s)
                notes.append(
                    f"teleport {at} (position jump {size}): the fit restarts there with a "
                    "free state"
                )
            else:
                notes.append(
                    f"teleport {at} (position jump {size}): the velocity fit is not affected"
                )
        elif e.kind in ("outlier", "duplicate"):
            hit = t == e.t_start_s
            exclude |= hit
            notes.append(
                f"{e.kind} {at}{f' ({size})' if size else ''}: {int(hit.sum())} sample(s) excluded"
            )
        elif e.kind == "gap":
            notes.append(
                f"gap from t = {e.t_start_s:.6g} s to {e.t_end_s:.6g} s ({size}): bridged by "
                "the model"
            )
        else:
            notes.append(f"{e.kind} {at}: {e.detail}")
    return EventPlan(exclude, np.asarray(sorted(set(breaks)), dtype=float), tuple(notes))


def stretch_floor(ex: Experiment) -> float:
    """Noise floor of the data, stretch by stretch (the largest).

    Stretches after a warp or a session change may lie far apart (positions): the
    spread across them is not the signal's.
    """
    if ex.n_stretch <= 1:
        return noise_floor(ex.y)
    return max(noise_floor(ex.y[ex.sample_stretch == k]) for k in range(ex.n_stretch))


def entity_events(
    entity: str,
    states: pd.DataFrame,
    t_all: NDArray,
    keep: NDArray,
    t: NDArray,
    measured: str,
    commands: pd.DataFrame,
    modules: pd.DataFrame,
    attributes: dict,
    notes: list[str],
) -> tuple[tuple[Event, ...], EventPlan]:
    """Events in the clean samples (the smoother's innovation test) and the plan around them.

    The notes get one line per event. Too few samples for the smoother: no events,
    and a note.
    """
    cols = {}
    both = float_columns(states, ("vx", "vy", "vz", "x", "y", "z"))[keep]
    for name, a in (("velocity", both[:, :3]), ("position", both[:, 3:])):
        if np.isfinite(a).any():
            cols[name] = np.where(np.isfinite(a), a, np.nan)
    vmax = attributes.get("max_velocity_mps")
    limit = None
    if isinstance(vmax, (int, float)) and math.isfinite(vmax) and vmax > 0:
        factor = 0.0
        if len(modules) and "speed_factor" in modules:
            col = modules["speed_factor"]
            if col.dtype.kind not in "fiub":  # not numeric already (the reader's floats)
                col = pd.to_numeric(col, errors="coerce")
            sf = col.to_numpy(dtype=float)
            sf = sf[np.isfinite(sf)]
            factor = float(sf.max()) if sf.size else 0.0
        limit = float(vmax) * (1.0 + max(factor, 0.0))
    # command and module times (a module change is a step in the command too)
    ct = np.concatenate(
        (
            commands["t_s"].to_numpy(dtype=float) if len(commands) else np.zeros(0),
            modules["t_s"].to_numpy(dtype=float) if len(modules) else np.zeros(0),
        )
    )
    modes = [""] * ct.size
    if len(commands) and "mode" in commands:
        modes[: len(commands)] = [str(m) if isinstance(m, str) else "" for m in commands["mode"]]
    order = np.argsort(ct, kind="stable")
    ct, modes = ct[order], [modes[i] for i in order]
    try:
        found = detect_events(t, command_t=ct, command_mode=modes, vmax_mps=limit, **cols)
    except InsufficientDataError as exc:
        notes.append(f"events not searched for: {exc}")
        found = ()
    plan = plan_around(found, t, measured)
    notes += list(plan.notes)
    return found, plan


#: What the fit does about each kind of event, for the segments it falls in.
_EVENT_ACTION = {
    "warp": "samples excluded, free state after the landing",
    "outlier": "sample excluded",
    "duplicate": "repeat excluded",
    "collision": "free state from the kick on",
    "session_change": "free state after it",
}


def segments_with_events(
    segments: Sequence[SegmentResult], events: Sequence[Event]
) -> list[SegmentResult]:
    """Each segment's detail names the events the fit goes around in it."""
    out = []
    for s in segments:
        said = []
        for e in events:
            if e.kind not in _EVENT_ACTION or e.t_start_s >= s.t_end_s:
                continue
            if e.t_end_s < s.t_start_s or (e.t_end_s == s.t_start_s and e.t_end_s > e.t_start_s):
                continue
            said.append(f"{e.kind} at t = {e.t_start_s:.6g} s: {_EVENT_ACTION[e.kind]}")
        if said and s.status != "no_command":
            detail = "; ".join(([s.detail] if s.detail and s.status != "no_samples" else []) + said)
            s = dataclasses.replace(s, detail=detail)
        out.append(s)
    return out


def merge_events(found: Sequence[Event], prior: Sequence[Event]) -> tuple[Event, ...]:
    """``found`` and ``prior`` events together, in time order (then kind)."""
    order = {k: j for j, k in enumerate(EVENT_KINDS)}
    both = list(found) + list(prior)
    both.sort(key=lambda e: (e.t_start_s, order.get(e.kind, len(order)), e.kind))
    return tuple(both)
