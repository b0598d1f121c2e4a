"""The pipeline: read -> smooth -> segment -> fit -> derive (-> validate -> report).

This module only chains the stages and assembles their outputs into results:

- :func:`identify` runs it over logs (MCAP) or tables (CSV and the like);
- :func:`identify_log` over one log, :func:`identify_entity` over one entity's
  tables, :func:`identify_table` over a table's input and output columns (first
  order plus dead time), :func:`predict_table` predicts another table with a fit.

Cleaning (samples, commands), the experiments (command-driven, blind, table) and the
identifiability decision live in their stage modules (:mod:`ident.segment`,
:mod:`ident.fit`); this module calls them in order.

Faults
------
An entity that cannot be fitted (too few samples, no excitation) is an entry of its
file's result, with the reason in its notes, whatever the number of entities. A file
none of whose (selected) entities can be fitted raises
:class:`~ident.errors.InsufficientDataError`: there is nothing to report.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ident import assemble as asm
from ident import eventplan as evp
from ident import segment as seg
from ident.assemble import empty_result
from ident.derive import declared_attributes
from ident.errors import ConfigError, EntityNotFoundError, InsufficientDataError, UsageError
from ident.events import Event
from ident.experiment import Experiment
from ident.fit import FitResult, fit_experiment
from ident.logformat import STATE_TOPIC
from ident.numeric import require_positive_finite
from ident.results import (
    EntityResult,
    FileResult,
    Identification,
)
from ident.segment import fopdt_experiment

__all__ = [
    "fopdt_experiment",
    "identify",
    "identify_entity",
    "identify_log",
    "identify_table",
    "predict_table",
]

# --------------------------------------------------------------------------- ships

_NO_BREAKS = np.zeros(0)


def _fit_candidates(
    t: NDArray,
    y: NDArray,
    measured: str,
    commands: pd.DataFrame,
    modules: pd.DataFrame,
    timing: str,
    tick_s: float | None,
    robust: bool,
    breaks: NDArray = _NO_BREAKS,
) -> tuple[seg.Timeline, Experiment, NDArray, list[seg.Segment], FitResult]:
    """Fit under each plausible timing model and keep the best by BIC."""
    det_tick, det_phase = seg.detect_tick(t)
    candidates: list[tuple[str, float | None, float]] = []
    if timing in ("auto", "tick"):
        if tick_s is not None:
            candidates.append(("tick", tick_s, det_phase if det_tick == tick_s else 0.0))
        else:
            if det_tick is not None:
                candidates.append(("tick", det_tick, det_phase))
            if det_tick != 1.0 and (timing == "tick" or np.ptp(t) > 4.0):
                # a client-rate trace of a server with EVE's 1 s ticks, counted from
                # the log start
                candidates.append(("tick", 1.0, 0.0))
    if timing in ("auto", "dead_time"):
        candidates.append(("dead_time", None, 0.0))
    if timing == "immediate":
        candidates.append(("immediate", None, 0.0))
    best = None
    for kind, tk, phase in candidates:
        tl = seg.command_timeline(commands, modules, timing=kind, tick_s=tk, tick_phase_s=phase)
        ex, used, segments = seg.build_experiment(t, y, measured, tl, breaks=breaks)
        if ex is None:
            continue
        res = fit_experiment(ex, robust=robust)
        if not np.isfinite(res.sse):
            continue
        score = res.bic if res.sse > 0 else -math.inf
        if best is None or score < best[0] - 1e-9 * abs(best[0]):
            best = (score, tl, ex, used, segments, res)
    if best is None:
        raise InsufficientDataError("no state samples after the first command")
    _, tl, ex, used, segments, res = best
    return tl, ex, used, segments, res


def identify_entity(
    entity: str,
    states: pd.DataFrame,
    commands: pd.DataFrame,
    modules: pd.DataFrame,
    attributes: dict | None = None,
    *,
    timing: str = "auto",
    tick_s: float | None = None,
    robust: bool = False,
    prior_events: Sequence[Event] = (),
) -> EntityResult:
    """Identify one entity from its state, command and module tables.

    Parameters
    ----------
    entity : str
    states : DataFrame
        ``t_s, vx, vy, vz, x, y, z`` (NaN where absent).
    commands, modules : DataFrame
        As :class:`ident.read.EntityLog` holds them.
    attributes : dict, optional
        Declared ``type_name``, ``mass_kg``, ``inertia_modifier``, ``max_velocity_mps``.
    timing : {"auto", "tick", "dead_time", "immediate"}
        When a command takes effect. ``auto`` tries the tick model (the sample grid,
        or EVE's 1 s tick for client-rate data) and a fitted dead time, keeping the
        better by BIC.
    tick_s : float, optional
        Force the server tick length, s.
    robust : bool
        Soft-L1 loss, for outliers.
    prior_events : sequence of Event
        Events found earlier in the pipeline (e.g. ``time_dilation`` from the
        reader), merged into the result's ``events``.

    Returns
    -------
    EntityResult
        With ``events``: what :func:`ident.events.detect_events` (the smoother's
        innovation test) finds in the states, and ``prior_events``, in time order.

    Raises
    ------
    InsufficientDataError
        Fewer than 3 usable samples, or (without commands) no step in the speed.

    Notes
    -----
    The fit goes around the events (:func:`ident.events.plan_around`): a collision,
    a session change and a warp's landing start a new stretch with a free initial
    state (the same tau and VMAX carry on); warp and outlier samples are excluded;
    gaps are bridged by the model. Each is noted.
    """
    _check_options(timing, tick_s)
    attributes, notes = declared_attributes(attributes)
    if len(states) == 0:
        raise InsufficientDataError(f"entity {entity!r}: no samples on {STATE_TOPIC}")
    t_all, y_all, measured, units = seg.state_arrays(states)
    keep, more = seg.clean_samples(t_all, y_all)
    notes += more
    t, y = t_all[keep], y_all[keep]
    if t.size < 3:
        raise InsufficientDataError(
            f"entity {entity!r}: {t.size} usable sample(s); at least 3 are needed"
        )
    commands, more = seg.usable_commands(commands)
    notes += more
    events, plan = evp.entity_events(
        entity, states, t_all, keep, t, measured, commands, modules, attributes, notes
    )
    events = evp.merge_events(events, prior_events)
    if plan.exclude.any():
        keep = keep.copy()
        keep[np.flatnonzero(keep)[plan.exclude]] = False
        t, y = t_all[keep], y_all[keep]
    if len(commands) == 0:
        if plan.breaks.size:
            notes.append(
                f"{plan.breaks.size} event(s) would start a free state, but a fit without "
                "commands is one stretch: segments found blindly run across them"
            )
        r = _identify_blind(entity, t, y, measured, notes, attributes, states)
        return dataclasses.replace(r, events=events)

    tl, ex, used, segments, res = _fit_candidates(
        t, y, measured, commands, modules, timing, tick_s, robust, plan.breaks
    )
    if not res.success:
        notes.append(f"fit did not converge: {res.message}")
    floor = evp.stretch_floor(ex)
    seg_cfg = np.array([s.configuration for s in segments])
    sample_seg = seg.sample_segments(ex.t, np.array([s.t_start_s for s in segments]))
    configs = [
        asm.configuration_result(
            ex,
            res,
            floor,
            notes,
            modules=c.modules,
            tau_group=g,
            gain_group=g,
            n_segments=int((seg_cfg == g).sum()),
            n_samples=int(np.isin(sample_seg, np.flatnonzero(seg_cfg == g)).sum()),
            source=c,
        )
        for g, c in enumerate(tl.configurations)
        if (seg_cfg == g).any()
    ]
    tick_delay, dead_index = None, None
    if tl.timing == "tick":
        delay = tl.t_effective_s - tl.t_issued_s
        tick_delay = float(np.mean(delay)) if delay.size else 0.0
        notes.append(
            f"tick-based server: commands act at the next {tl.tick_s:g} s tick boundary "
            f"(mean delay {tick_delay:.3g} s, up to one tick)"
        )
    elif tl.timing == "dead_time" and ex.n_shift:
        dead_index = res.shift_index[0]
    mi = asm.mass_inertia(res, configs, attributes.get("mass_kg"))
    notes += list(mi.notes)
    seg_results = asm.segment_results(
        ex, res, segments, sample_seg, tl, t_all, keep, used, units, floor
    )
    seg_results = evp.segments_with_events(seg_results, events)
    return asm.entity_result(
        entity,
        configs,
        notes,
        seg_results,
        res,
        sample_seg,
        mi=mi,
        measured=measured,
        units=units,
        timing=tl.timing,
        tick_s=tl.tick_s,
        tick_delay_s=tick_delay,
        dead_time_index=dead_index,
        attributes=attributes,
        states=states,
        events=events,
    )


def _identify_blind(
    entity: str,
    t: NDArray,
    y: NDArray,
    measured: str,
    notes: list[str],
    attributes: dict,
    states: pd.DataFrame,
) -> EntityResult:
    """No command topic: segment from the data alone (segment), fit 1-D responses."""
    plan = seg.blind_experiment(entity, t, y, measured)
    notes = list(notes) + list(plan.notes)
    ex = plan.experiment
    res = fit_experiment(ex)
    T = ex.change_times
    m = T.size
    # VMAX: the highest terminal speed among segments long enough to show it settle
    ends = np.r_[T[1:] if T.size > 1 else [], t[-1]]
    long_enough = (ends - T) >= 3.0 * float(res.tau_s[0])
    gain, gain_se = res.gain, res.gain_stderr
    determined = gain_se <= 0.05 * np.abs(gain) + 1e-12
    good = np.flatnonzero(long_enough & determined)
    pool = good if good.size else np.arange(gain.size)
    top = int(pool[np.argmax(np.abs(gain[pool]))])
    cfg = asm.configuration_result(
        ex,
        res,
        asm.noise_floor(ex.y),
        notes,
        gain_group=top,
        n_segments=m,
        n_samples=int(t.size),
        label="all segments",
    )
    mi = asm.mass_inertia(res, [cfg], attributes.get("mass_kg"))
    notes += list(mi.notes)
    T_eff = T + np.r_[0.0, res.shift_s]
    seg_results, sample_seg = asm.simple_segments(
        ex, res, T_eff, None, [f"terminal speed {g:.6g} m/s" for g in gain]
    )
    return asm.entity_result(
        entity,
        [cfg],
        notes,
        seg_results,
        res,
        sample_seg,
        mi=mi,
        measured="speed",
        units="m/s",
        timing="blind",
        attributes=attributes,
        states=states,
    )


# --------------------------------------------------------------------------- logs


def identify_log(
    path: str | os.PathLike,
    *,
    entity: str | None = None,
    timing: str = "auto",
    tick_s: float | None = None,
    robust: bool = False,
    strict: bool = False,
    skip_corrupt: bool = False,
    progress: bool = False,
) -> FileResult:
    """Identify every entity (or one) of an ident log.

    Parameters
    ----------
    path : str or PathLike
        An ident log (MCAP).
    entity : str, optional
        Only this entity.
    timing, tick_s, robust
        As :func:`identify_entity`.
    strict, skip_corrupt : bool
        As :func:`ident.read.read_log`.
    progress : bool
        A progress bar over the entities (tqdm).

    Returns
    -------
    FileResult
        An entity that cannot be fitted is an entry with ``not fitted: <why>``.

    Raises
    ------
    InsufficientDataError
        When none of the selected entities can be fitted.
    EntityNotFoundError, TopicNotFoundError, LogReadError
        Bad input.
    """
    from ident.read import read_log, require_topic

    log = read_log(path, strict=strict, skip_corrupt=skip_corrupt)
    require_topic(log, STATE_TOPIC)
    names = list(log.entities)
    if entity is not None:
        if entity not in log.entities:
            shown = ", ".join(names[:10]) + (" ..." if len(names) > 10 else "")
            raise EntityNotFoundError(f"{path}: no entity {entity!r} (entities: {shown})")
        names = [entity]
    results = []
    failures: list[str] = []
    it: Iterable[str] = names
    if progress:
        from tqdm import tqdm

        it = tqdm(names, desc=os.path.basename(str(path)), unit="entity", leave=False)
    for name in it:
        e = log.entities[name]
        try:
            r = identify_entity(
                name,
                e.states,
                e.commands,
                e.modules,
                e.attributes,
                timing=timing,
                tick_s=tick_s,
                robust=robust,
            )
        except InsufficientDataError as exc:
            failures.append(str(exc))
            r = asm.empty_result(name, str(exc), e.attributes)
        results.append(r)
    if names and len(failures) == len(names):
        more = f" (and {len(failures) - 1} more entities)" if len(failures) > 1 else ""
        raise InsufficientDataError(f"{path}: {failures[0]}{more}")
    return FileResult(path=str(path), entities=tuple(results), warnings=tuple(log.warnings))


TIMINGS = ("auto", "tick", "dead_time", "immediate")


def _check_options(timing: str, tick_s: float | None) -> None:
    """Reject unusable ``timing`` / ``tick_s`` with a ConfigError naming the value."""
    if timing not in TIMINGS:
        raise ConfigError(f"timing must be one of {', '.join(TIMINGS)}, got {timing!r}")
    if tick_s is not None:
        require_positive_finite(tick_s, "tick_s", ConfigError)


def identify(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    entity: str | None = None,
    time: str | None = None,
    input: str | None = None,  # noqa: A002 - the column's role
    output: str | None = None,
    timing: str = "auto",
    tick_s: float | None = None,
    robust: bool = False,
    strict: bool = False,
    skip_corrupt: bool = False,
    progress: bool = False,
    sep: str | None = None,
    decimal: str | None = None,
) -> Identification:
    """Identify first-order models from logs (MCAP) or tables (CSV and the like).

    Parameters
    ----------
    paths : path or sequence of paths
        ``.mcap`` logs, or tables when ``time``/``input``/``output`` are given.
    entity : str, optional
        Only this entity.
    time, input, output : str, optional
        Column names of a table: fit ``output`` against ``input`` (FOPDT).
    timing : {"auto", "tick", "dead_time", "immediate"}
        When a command takes effect (see :func:`identify_entity`).
    tick_s : float, optional
        Force the server tick length, s (> 0).
    robust : bool
        Soft-L1 loss, for outliers.
    strict, skip_corrupt : bool
        As :func:`ident.read.read_log`: fail on any damage, or skip corrupt chunks.
    progress : bool
        Progress bars (tqdm, on stderr).

    Returns
    -------
    Identification

    Raises
    ------
    TypeError
        ``paths`` is not a path or a sequence of paths.
    ConfigError
        An unknown ``timing`` or a ``tick_s`` that is not a positive number.
    IdentError
        Bad input in a file (:mod:`ident.errors`).

    Examples
    --------
    >>> result = ident.identify("logs/rifter_ab.mcap")            # doctest: +SKIP
    >>> print(result.summary())                                   # doctest: +SKIP
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    if not isinstance(paths, Sequence) or not all(isinstance(p, (str, os.PathLike)) for p in paths):
        raise TypeError(f"paths must be a path or a sequence of paths, got {paths!r:.80}")
    _check_options(timing, tick_s)
    files = []
    it = paths
    if progress and len(paths) > 1:
        from tqdm import tqdm

        it = tqdm(paths, unit="file")
    for p in it:
        if time is not None or input is not None or output is not None:
            files.append(
                identify_table(
                    p,
                    time=time,
                    input=input,
                    output=output,
                    robust=robust,
                    sep=sep,
                    decimal=decimal,
                )
            )
        else:
            files.append(
                identify_log(
                    p,
                    entity=entity,
                    timing=timing,
                    tick_s=tick_s,
                    robust=robust,
                    strict=strict,
                    skip_corrupt=skip_corrupt,
                    progress=progress,
                )
            )
    return Identification(files=tuple(files))


# --------------------------------------------------------------------------- tables


def identify_table(
    path: str | os.PathLike,
    *,
    time: str | None,
    input: str | None,  # noqa: A002
    output: str | None,
    robust: bool = False,
    max_dead_time_s: float | None = None,
    sep: str | None = None,
    decimal: str | None = None,
) -> FileResult:
    """Fit gain K, tau, dead time theta and the initial offset to a table's columns.

    Parameters
    ----------
    path : str or PathLike
        A table pandas reads (CSV, ...).
    time, input, output : str
        Column names: time (s), input u (optional), output y.
    robust : bool
        Soft-L1 loss, for outliers.
    max_dead_time_s : float, optional
        Upper bound of the dead time, s (default a quarter of the record).
    sep, decimal : str, optional
        Column separator and decimal mark (default: detected).

    Returns
    -------
    FileResult
        One entity, named after the output column.

    Raises
    ------
    ConfigError
        A column name is missing.
    InsufficientDataError
        Fewer than 5 usable rows, or an input that never changes.

    Notes
    -----
    The model is ``dy/dt = (K (u(t - theta) - u0) + y0 - y) / tau``
    (:func:`ident.segment.fopdt_experiment`). Without ``input`` (an output-only
    table, e.g. a speed trace) the output is segmented blindly, as a log without
    commands is (:func:`identify_entity`). ``sep``/``decimal`` are passed to
    :func:`ident.read.read_table`.
    """
    from ident.read import read_table
    from ident.tables import output_only_tables, require_columns

    require_columns(path, time=time, output=output, sep=sep, decimal=decimal)
    df = read_table(path, time=time, input=input, output=output, sep=sep, decimal=decimal)
    if input is None:
        e = identify_entity(str(output), *output_only_tables(df))
        e = dataclasses.replace(
            e,
            notes=tuple(df.attrs["notes"]) + e.notes,
            units=df.attrs["units"]["y"] or e.units,
        )
        return FileResult(path=str(path), entities=(e,))
    t_all = df["t_s"].to_numpy(dtype=float)
    uy = df[["u", "y"]].to_numpy(dtype=float)
    keep, notes = seg.clean_samples(t_all, uy)
    notes = list(df.attrs["notes"]) + list(notes)
    t, u, y = t_all[keep], uy[keep, 0], uy[keep, 1]
    if t.size < 5:
        raise InsufficientDataError(f"{path}: {t.size} usable row(s); at least 5 are needed")
    if np.all(u == u[0]):
        raise InsufficientDataError(
            f"{path}: input column {input!r} never changes: no excitation to fit a model to"
        )
    if max_dead_time_s is None:
        max_dead_time_s = 0.25 * float(np.ptp(t))
    at_rest, drift = seg.starts_at_rest(t, u, y)
    ex = fopdt_experiment(t, u, y, max_dead_time_s, at_rest=at_rest, name=str(output))
    res = fit_experiment(ex, robust=robust)
    if not at_rest:
        notes.append(
            f"the output drifts by {drift:.4g} before the input first changes: it is not at "
            "rest when the log starts, so its initial value is fitted too"
        )
    cfg = asm.configuration_result(
        ex,
        res,
        asm.noise_floor(y),
        notes,
        n_segments=int(ex.change_times.size),
        n_samples=int(t.size),
        kind="table",
        label=str(output),
    )
    if not res.success:
        notes.append(f"fit did not converge: {res.message}")
    dead = cfg.dead_time_s
    if dead is not None and dead.value >= 0.999 * max_dead_time_s:
        notes.append(f"dead time at its bound {max_dead_time_s:.4g} s")
    notes.append(
        f"first order plus dead time: y0 = {res.initial[0]:.6g}, u0 = {u[0]:.6g} "
        f"({input} -> {output})"
    )
    shift = float(res.shift_s[0])
    T_eff = ex.change_times + np.r_[0.0, np.full(ex.change_times.size - 1, shift)]
    seg_results, sample_seg = asm.simple_segments(
        ex, res, T_eff, ex.change_times, [f"input {w + u[0]:.6g}" for w in ex.w[:, 0]]
    )
    entity = asm.entity_result(
        str(output),
        [cfg],
        notes,
        seg_results,
        res,
        sample_seg,
        kind="table",
        measured="output",
        units=df.attrs["units"]["y"],
        timing="dead_time",
        dead_time_index=res.shift_index[0],
    )
    return FileResult(path=str(path), entities=(entity,))


def predict_table(
    entity: EntityResult,
    path: str | os.PathLike,
    *,
    time: str,
    input: str,  # noqa: A002
    output: str,
) -> pd.DataFrame:
    """Predict another table's output with a fitted first-order-plus-dead-time model.

    The model keeps its gain, time constant and dead time; the new data's first output
    sample is its rest level and its first input its operating point (the process is
    assumed at rest when that log starts).

    Parameters
    ----------
    entity : EntityResult
        A result of :func:`identify_table`.
    path : str or PathLike
        The table to predict.
    time, input, output : str
        Its column names.

    Returns
    -------
    DataFrame
        Columns ``t_s, u, y, yhat`` for the usable rows.

    Raises
    ------
    TypeError
        ``entity`` is not an EntityResult.
    UsageError
        ``entity`` is not a fitted table result.
    """
    from ident.read import read_table

    if not isinstance(entity, EntityResult):
        raise TypeError(f"predict_table needs an EntityResult, got {type(entity).__name__}")
    if entity.kind != "table" or entity.fit is None:
        raise UsageError(
            f"predict_table needs the result of identify_table (entity {entity.entity!r} "
            f"is a {entity.kind}{'' if entity.fit is not None else ', not fitted'})"
        )
    df = read_table(path, time=time, input=input, output=output)
    t_all = df["t_s"].to_numpy(dtype=float)
    uy = df[["u", "y"]].to_numpy(dtype=float)
    keep, _ = seg.clean_samples(t_all, uy)
    t, u, y = t_all[keep], uy[keep, 0], uy[keep, 1]
    if t.size == 0:
        raise InsufficientDataError(f"{path}: no usable row to predict")
    commands = pd.DataFrame({"t_s": t, "u": u})
    yhat = entity.fit.predict(t, commands, initial=[y[0]], input_offset=float(u[0]))
    return pd.DataFrame({"t_s": t, "u": u, "y": y, "yhat": yhat[:, 0]})


#: Kept for callers of the former private name.
_empty_result = empty_result
