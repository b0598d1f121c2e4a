"""The pipeline: read -> smooth -> segment -> fit -> derive (-> validate -> report).

This module only chains the stages and assembles their outputs into results:

- :func:`identify` runs it over logs (MCAP) or tables (CSV and the like);
- :func:`identify_entity` over one entity's tables;
- :func:`identify_log` and :func:`identify_logs` over logs and rotated recordings
  (entities in a process pool, each entity's checks in its fit's job for
  ``ident check``) live in :mod:`ident.logfit`, :func:`identify_table` (over a
  table's input and output columns, first order plus dead time) and
  :func:`predict_table` in :mod:`ident.tablefit`; all are re-exported here.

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
import inspect
import math
import os
from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ident import assemble as asm
from ident import eventplan as evp
from ident import segment as seg
from ident.assemble import empty_result
from ident.derive import declared_attributes
from ident.errors import ConfigError, InsufficientDataError
from ident.events import Event
from ident.experiment import Experiment
from ident.fit import FitResult, fit_experiment, fit_unless_worse, refine_errors
from ident.logformat import STATE_TOPIC
from ident.numeric import require_positive_finite
from ident.results import EntityResult, Identification
from ident.segment import fopdt_experiment
from ident.tablefit import identify_table, predict_table

__all__ = [
    "check_logs",
    "fopdt_experiment",
    "identify",
    "identify_entity",
    "identify_entity_log",
    "identify_log",
    "identify_logs",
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
    many = len(candidates) > 1
    best = None
    points = seg.change_points(commands, modules)  # the same for every timing model
    for kind, tk, phase in candidates:
        if best is not None and best[0] == -math.inf:
            break  # an exact fit: no other model can beat it
        tl = points.timeline(timing=kind, tick_s=tk, tick_phase_s=phase)
        ex, used, segments = seg.build_experiment(t, y, measured, tl, breaks=breaks)
        if ex is None:
            continue
        # plain errors while choosing: a losing timing model's structured residuals
        # must not cost an autocorrelation-consistent refit; once one model is
        # fitted, the next is given up as soon as it cannot beat it (first by a few
        # Gauss-Newton steps from the best fit's time constants, before its own start)
        if best is not None and not robust and math.isfinite(best[0]):
            res = fit_unless_worse(ex, best[0] - 1e-9 * abs(best[0]), _guess(ex, best))
            if res is None:
                continue
        else:
            res = fit_experiment(ex, robust=robust, stderr="jacobian" if many else "auto")
        if not np.isfinite(res.sse):
            continue
        score = res.bic if res.sse > 0 else -math.inf
        if best is None or score < best[0] - 1e-9 * abs(best[0]):
            best = (score, tl, ex, used, segments, res)
    if best is None:
        raise InsufficientDataError("no state samples after the first command")
    _, tl, ex, used, segments, res = best
    if many and res.success:  # the winner's errors, widened where needed (no refit)
        res = refine_errors(res)
    return tl, ex, used, segments, res


def _guess(ex: Experiment, best: tuple) -> NDArray:
    """Time constants and dead times near ``ex``'s minimum, from the best fit so far.

    Its time constants, and for each dead time the mean delay from command to
    effect of its timeline (zero when it has none): a start for
    :func:`ident.fit.fit_unless_worse`'s screen.
    """
    tl, res = best[1], best[5]
    delay = tl.t_effective_s - tl.t_issued_s
    mean = float(np.mean(delay)) if delay.size else 0.0
    return np.r_[res.tau_s, np.full(ex.n_shift, mean if math.isfinite(mean) else 0.0)]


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
    return _identify_entity(
        entity,
        states,
        commands,
        modules,
        attributes,
        timing=timing,
        tick_s=tick_s,
        robust=robust,
        prior_events=prior_events,
    )


def _identify_entity(
    entity: str,
    states: pd.DataFrame,
    commands: pd.DataFrame,
    modules: pd.DataFrame,
    attributes: dict | None,
    *,
    timing: str,
    tick_s: float | None,
    robust: bool,
    prior_events: Sequence[Event] = (),
) -> EntityResult:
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
    # samples per segment (-1: before the first start, counted in none)
    seg_samples = np.bincount(sample_seg + 1, minlength=len(segments) + 1)[1:]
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
            n_samples=int(seg_samples[seg_cfg == g].sum()),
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
    separate: bool = False,
    jobs: int | None = 1,
    client=None,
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
    separate : bool
        Identify each log on its own. By default logs given together whose entities
        continue across them (rotated files of one recording) are joined per entity
        (:func:`identify_logs`).
    jobs : int or None
        Worker processes over a log's entities (:mod:`ident.parallel`); ``None``: the
        machine's cores; ``1`` (the default): in this process. The result is the same.
        From a script, call it under ``if __name__ == "__main__":`` when ``jobs > 1``.
    client : distributed.Client or str, optional
        Run on a Dask cluster (a Client, or the scheduler's address): the files are
        read on the workers and each entity is a task (:mod:`ident.distributed`);
        ``jobs`` is then unused. The result is the same. Logs (MCAP) only.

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
    return _identify(
        paths,
        entity=entity,
        time=time,
        input=input,
        output=output,
        timing=timing,
        tick_s=tick_s,
        robust=robust,
        strict=strict,
        skip_corrupt=skip_corrupt,
        progress=progress,
        sep=sep,
        decimal=decimal,
        separate=separate,
        jobs=jobs,
        client=client,
    )[0]


def _identify(
    paths, *, check=None, keep_fits: bool = True, **kwargs
) -> tuple[Identification, object]:
    """:func:`identify` (``kwargs`` are its keywords), and with ``check``
    (thresholds, expected ships) the :class:`~ident.checkreport.ValidationReport` of
    what it identified: each log entity's checks run in its fit's job
    (:func:`ident.logfit.check_logs`; without ``keep_fits``, the log results are
    stubs, :func:`ident.logfit._check_logs`), a table's after its fit.
    Without ``check`` the report is None."""
    bound = inspect.signature(identify).bind(paths, **kwargs)  # TypeError as identify's
    bound.apply_defaults()
    kw = dict(bound.arguments)
    paths, client = kw.pop("paths"), kw.pop("client")
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    if not isinstance(paths, Sequence) or not all(isinstance(p, (str, os.PathLike)) for p in paths):
        raise TypeError(f"paths must be a path or a sequence of paths, got {paths!r:.80}")
    _check_options(kw["timing"], kw["tick_s"])
    from ident.parallel import resolve_jobs

    resolve_jobs(kw["jobs"])  # a bad value fails before any reading
    table = {k: kw.pop(k) for k in ("time", "input", "output", "sep", "decimal")}
    if client is not None and any(table[k] is not None for k in ("time", "input", "output")):
        raise ConfigError("client= (--scheduler) runs logs (MCAP), not tables")
    if table["time"] is None and table["input"] is None and table["output"] is None:
        report = None
        if client is not None:
            from ident.distributed import identify_logs_on, resolve_client

            kw.pop("jobs")
            client, owned = resolve_client(client)
            try:
                files, bad = identify_logs_on(client, paths, **kw)
            finally:
                if owned:
                    client.close()
        elif check is not None:
            files, bad, report = _check_logs(paths, *check, keep_fits=keep_fits, **kw)
        else:
            files, bad = identify_logs(paths, **kw)
        if bad:
            raise bad[0][2]
        return Identification(files=tuple(files)), report
    it = paths
    if kw["progress"] and len(paths) > 1:
        from tqdm import tqdm

        it = tqdm(paths, unit="file")
    files = [identify_table(p, robust=kw["robust"], **table) for p in it]
    result = Identification(files=tuple(files))
    if check is None:
        return result, None
    from ident.validate import validate_identification

    return result, validate_identification(result, check[0], expect=check[1])


#: Kept for callers of the former private name.
_empty_result = empty_result

# the logs' half of the pipeline, importable from here as before
from ident.logfit import (  # noqa: E402
    _check_logs,
    check_logs,
    identify_entity_log,
    identify_log,
    identify_logs,
)
