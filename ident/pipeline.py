"""The pipeline: read -> smooth -> segment -> fit -> derive (-> validate -> report).

:func:`identify` runs it over logs; :func:`identify_entity` over one entity's tables;
:func:`identify_table` over generic input/output data (first order plus dead time).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ident import segment as seg
from ident.derive import Estimate, derive_mass_inertia
from ident.errors import EntityNotFoundError, InsufficientDataError
from ident.fit import Experiment, FitResult, fit_experiment, model_output, tau_profile_bounds
from ident.logformat import STATE_TOPIC
from ident.results import (
    ConfigurationResult,
    EntityResult,
    FileResult,
    Identification,
    SegmentResult,
)

__all__ = [
    "fopdt_experiment",
    "identify",
    "identify_entity",
    "identify_log",
    "identify_table",
    "predict_table",
]

#: Relative noise floor for noise-free data: differences below this fraction of the
#: signal's scale are not evidence (JSON round-trips and float arithmetic).
REL_NOISE_FLOOR = 1e-6


# --------------------------------------------------------------------------- ships


def _state_arrays(states: pd.DataFrame) -> tuple[NDArray, NDArray, str, str]:
    t = states["t_s"].to_numpy(dtype=float)
    vel = states[["vx", "vy", "vz"]].to_numpy(dtype=float)
    pos = states[["x", "y", "z"]].to_numpy(dtype=float)
    has_v = np.isfinite(vel).any(axis=1)
    if has_v.any():
        return t, vel, "velocity", "m/s"
    return t, pos, "position", "m"


def _fit_candidates(
    t: NDArray,
    y: NDArray,
    measured: str,
    commands: pd.DataFrame,
    modules: pd.DataFrame,
    timing: str,
    tick_s: float | None,
    robust: bool,
) -> tuple[seg.Timeline, Experiment, NDArray, list[seg.Segment], FitResult, list[str]]:
    """Fit under each plausible timing model and keep the best by BIC."""
    notes: list[str] = []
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
        ex, used, segments = seg.build_experiment(t, y, measured, tl)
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
    return tl, ex, used, segments, res, notes


def _tau_estimate(
    ex: Experiment, res: FitResult, group: int, dt: float, floor: float, label: str
) -> tuple[Estimate, list[str]]:
    """The time constant of one configuration, or only a bound with a note."""
    tau, se = float(res.tau_s[group]), float(res.tau_stderr[group])
    notes: list[str] = []
    suspicious = (
        not math.isfinite(se) or tau < 3.0 * dt or se > 0.3 * tau or tau > 0.5 * float(np.ptp(ex.t))
    )
    if not suspicious:
        return Estimate(tau, se), notes
    lower, upper = tau_profile_bounds(ex, res, group, sigma_floor=floor)
    if lower <= 0.0 and math.isfinite(upper):
        notes.append(
            f"tau ({label}) far below the {dt:.3g} s sample interval: < {upper:.2g} s "
            "(the response completes between samples, so only an upper bound is supported)"
        )
        return Estimate(None, None, upper), notes
    if not math.isfinite(upper):
        notes.append(
            f"tau ({label}) cannot be bounded: the data show no settled response "
            "(longer segments or a step in the command needed)"
        )
        return Estimate(None), notes
    return Estimate(tau, se), notes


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
    """
    attributes, attr_notes = _declared(attributes)
    if len(states) == 0:
        raise InsufficientDataError(f"entity {entity!r}: no samples on {STATE_TOPIC}")
    t_all, y_all, measured, units = _state_arrays(states)
    keep, notes = seg.clean_samples(t_all, y_all)
    notes = attr_notes + notes
    t, y = t_all[keep], y_all[keep]
    if t.size < 3:
        raise InsufficientDataError(
            f"entity {entity!r}: {t.size} usable sample(s); at least 3 are needed"
        )
    commands, cmd_notes = _usable_commands(commands)
    notes += cmd_notes
    if len(commands) == 0:
        blind = _identify_blind(entity, t, y, measured, units, notes, attributes, t_all, keep)
        return dataclasses.replace(blind, states=states)

    tl, ex, used, segments, res, more = _fit_candidates(
        t, y, measured, commands, modules, timing, tick_s, robust
    )
    notes += more
    if not res.success:
        notes.append(f"fit did not converge: {res.message}")
    dt = float(np.median(np.diff(ex.t)))
    scale = float(np.sqrt(np.mean(ex.y**2))) or 1.0
    floor = REL_NOISE_FLOOR * scale

    # configurations
    configs: list[ConfigurationResult] = []
    seg_cfg = np.array([s.configuration for s in segments])
    n_tau = ex.n_tau
    tau_est: list[Estimate] = []
    for g in range(len(tl.configurations)):
        c = tl.configurations[g]
        label = ", ".join(c.modules) or "hull"
        if g >= n_tau or not np.any(ex.tau_group == g):
            tau_est.append(Estimate(None))
            continue
        est, tnotes = _tau_estimate(ex, res, g, dt, floor, label)
        notes += tnotes
        tau_est.append(est)
    sample_seg = _sample_segments(ex.t, segments)
    for g, c in enumerate(tl.configurations):
        in_cfg = seg_cfg == g
        if not in_cfg.any():
            continue
        n_samples = int(np.isin(sample_seg, np.flatnonzero(in_cfg)).sum())
        vmax = (
            Estimate(float(res.gain[g]), float(res.gain_stderr[g]))
            if g < ex.n_gain and np.any(ex.gain_group == g)
            else Estimate(None)
        )
        configs.append(
            ConfigurationResult(
                modules=c.modules,
                tau_s=tau_est[g],
                vmax_mps=vmax,
                n_segments=int(in_cfg.sum()),
                n_samples=n_samples,
                mass_addition_kg=c.mass_addition_kg,
                thrust_n=c.thrust_n,
                speed_factor=c.speed_factor,
            )
        )

    # dead time
    if tl.timing == "tick":
        delay = tl.t_effective_s - tl.t_issued_s
        dead = Estimate(float(np.mean(delay)) if delay.size else 0.0, None)
        notes.append(
            f"tick-based server: commands act at the next {tl.tick_s:g} s tick boundary "
            f"(mean delay {dead.value:.3g} s, up to one tick)"
        )
    elif tl.timing == "dead_time" and ex.n_shift:
        dead = Estimate(float(res.shift_s[0]), float(res.shift_stderr[0]))
    else:
        dead = None

    # derive
    p_tau = lambda g: g  # noqa: E731 - parameter index of tau of configuration g
    p_gain = lambda g: n_tau + g  # noqa: E731

    def cov_of(idx: list[int]) -> NDArray:
        return res.cov[np.ix_(idx, idx)]

    base = tl.configurations[0]
    assert base.modules == ()
    tau_base = (tau_est[0].value, p_tau(0)) if tau_est and tau_est[0].value is not None else None
    vmax_base = (
        (float(res.gain[0]), p_gain(0)) if ex.n_gain and np.any(ex.gain_group == 0) else None
    )
    mods = []
    for g, c in enumerate(tl.configurations):
        if len(c.modules) != 1 or tau_est[g].value is None:
            continue
        mods.append(
            {
                "name": c.modules[0],
                "tau": (tau_est[g].value, p_tau(g)),
                "vmax": (float(res.gain[g]), p_gain(g)) if np.any(ex.gain_group == g) else None,
                "mass_addition_kg": c.mass_addition_kg,
                "thrust_n": c.thrust_n,
                "speed_factor": c.speed_factor,
            }
        )
    mi = derive_mass_inertia(tau_base, vmax_base, mods, cov_of, attributes.get("mass_kg"))
    notes += list(mi.notes)

    seg_results = _segment_results(
        ex, res, segments, sample_seg, tl, t_all, keep, used, units, floor
    )
    return EntityResult(
        entity=entity,
        kind="ship",
        configurations=tuple(configs),
        inertia_modifier=mi.inertia_modifier,
        mass_kg=mi.mass_kg,
        mass_kg_from_speed=mi.mass_kg_from_speed,
        dead_time_s=dead,
        notes=tuple(notes),
        segments=tuple(seg_results),
        measured=measured,
        units=units,
        timing=tl.timing,
        tick_s=tl.tick_s,
        attributes=attributes,
        experiment=ex,
        fit=res,
        sample_segment=sample_seg,
        states=states,
    )


def _usable_commands(commands: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """Commands the model can follow; the others are marked (direction NaN) and noted.

    A speed fraction outside [0, 1] (SPEC section 4) or a non-finite direction or
    fraction cannot be modelled: the segment it starts is reported as
    ``bad_command`` and its samples are left out, never fitted silently.
    """
    if len(commands) == 0:
        return commands, []
    f = commands["speed_fraction"].to_numpy(dtype=float)
    d = commands[["dx", "dy", "dz"]].to_numpy(dtype=float)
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
        shown = ", ".join(f"{f[i]!r} at t={t[i]:.6g} s" for i in idx[:3])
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
    out.loc[bad, ["dx", "dy", "dz"]] = np.nan
    return out, notes


def _declared(attributes: dict | None) -> tuple[dict, list[str]]:
    """Declared attributes with unusable numbers set aside (and said so)."""
    out = dict(attributes or {})
    notes = []
    for key in ("mass_kg", "inertia_modifier", "max_velocity_mps"):
        value = out.get(key)
        if value is None:
            continue
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok and math.isfinite(float(value)) and float(value) > 0:
            out[key] = float(value)
            continue
        notes.append(f"declared {key} {value!r} is not a positive number: ignored")
        out[key] = None
    if out.get("type_name") is not None and not isinstance(out["type_name"], str):
        notes.append(f"declared type_name {out['type_name']!r} is not a string: ignored")
        out["type_name"] = None
    return out, notes


def _sample_segments(t: NDArray, segments: Sequence[seg.Segment]) -> NDArray:
    """Index of the segment each sample falls in (-1: before the first)."""
    starts = np.array([s.t_start_s for s in segments])
    return np.searchsorted(starts, t, side="right") - 1


def _segment_results(
    ex: Experiment,
    res: FitResult,
    segments: Sequence[seg.Segment],
    sample_seg: NDArray,
    tl: seg.Timeline,
    t_all: NDArray,
    keep: NDArray,
    used: NDArray,
    units: str,
    floor: float,
) -> list[SegmentResult]:
    out: list[SegmentResult] = []
    configs = tl.configurations
    # samples before the first command: reported, not modelled
    t_keep = t_all[keep]
    n_before = int((t_keep < segments[0].t_start_s).sum()) if segments else int(t_keep.size)
    if n_before:
        out.append(
            SegmentResult(
                t_start_s=float(t_keep[0]),
                t_end_s=float(segments[0].t_start_s) if segments else float(t_keep[-1]),
                modules=(),
                n_samples=n_before,
                rms_residual=None,
                status="no_command",
                detail="before the first command takes effect: no commanded velocity to model",
            )
        )
    excluded_t = t_all[~keep]
    sigma = max(res.sigma, floor)
    for j, s in enumerate(segments):
        idx = np.flatnonzero(sample_seg == j)
        n = idx.size
        last = j + 1 == len(segments)
        bad = int(((excluded_t >= s.t_start_s) & ((excluded_t < s.t_end_s) | last)).sum())
        rms = float(np.sqrt(np.nanmean(res.residuals[idx] ** 2))) if n else None
        status, detail = "ok", ""
        finite_cmd = np.all(np.isfinite(s.direction)) and math.isfinite(s.speed_fraction)
        if not finite_cmd:
            n = int(((t_keep >= s.t_start_s) & ((t_keep < s.t_end_s) | last)).sum())
            status = "bad_command"
            detail = (
                "the command has a non-finite direction or fraction: its samples are not "
                "modelled and the data after it are fitted with a fresh initial state"
            )
        elif not res.success:
            status, detail = "fit_failed", res.message
        elif n == 0:
            status = "no_samples"
            detail = (
                "superseded before any sample (acts for less than one sample interval)"
                if s.t_end_s - s.t_start_s < 1e-9 or j + 1 < len(segments)
                else "no samples after the command took effect"
            )
        elif bad:
            status = "bad_samples"
            detail = f"{bad} invalid sample(s) excluded, {n} fitted"
        else:
            g = s.configuration
            gain = res.gain[g] if g < res.gain.size else np.nan
            u = np.asarray(s.direction) * s.speed_fraction * gain
            if ex.measured == "velocity":
                start = res.yhat[idx[0]]
                if np.linalg.norm(u - start) < max(3.0 * sigma, floor):
                    status = "no_excitation"
                    detail = "already at the commanded velocity: informs VMAX, not tau"
        out.append(
            SegmentResult(
                t_start_s=s.t_start_s,
                t_end_s=s.t_end_s,
                modules=configs[s.configuration].modules,
                n_samples=int(n),
                rms_residual=rms,
                status=status,
                detail=detail,
                direction=s.direction,
                speed_fraction=s.speed_fraction,
                mode=s.mode,
                t_issued_s=s.t_issued_s,
            )
        )
    return out


def _identify_blind(
    entity: str,
    t: NDArray,
    y: NDArray,
    measured: str,
    units: str,
    notes: list[str],
    attributes: dict,
    t_all: NDArray,
    keep: NDArray,
) -> EntityResult:
    """No command topic: find the steps in the smoothed speed and fit 1-D responses."""
    from ident.smooth import smooth  # the smoother serves blind segmentation

    sm = smooth(t, **{measured: y})
    speed = np.linalg.norm(sm.velocity, axis=1)
    # rate of change of speed along the motion
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(speed[:, None] > 0, sm.velocity / speed[:, None], 0.0)
    accel = np.sum(sm.acceleration * unit, axis=1)
    accel_std = float(np.median(np.linalg.norm(sm.acceleration_std, axis=1)))
    windows = seg.blind_segments(t, speed, accel, accel_std=accel_std)
    notes = list(notes) + [
        "no /ship/command topic: segments found from steps in the smoothed speed; "
        "each segment's terminal speed is fitted on its own and VMAX is the highest of them"
    ]
    if measured == "velocity":
        s_obs = np.linalg.norm(y, axis=1)
    else:
        s_obs = speed
        notes.append("position-only trace without commands: the smoother's speed is fitted")
    if not windows:
        raise InsufficientDataError(
            f"entity {entity!r}: no /ship/command topic and no step found in the speed"
        )
    starts = np.array([w[0] for w in windows])
    m = starts.size + 1
    T = np.r_[t[0], starts]
    gaps = np.diff(T)
    dt = float(np.median(np.diff(t)))
    ex = Experiment(
        t=t,
        y=s_obs[:, None],
        measured="velocity",
        sample_stretch=np.zeros(t.size, dtype=int),
        change_times=T,
        interval_stretch=np.zeros(m, dtype=int),
        w=np.ones((m, 1)),
        tau_group=np.zeros(m, dtype=int),
        gain_group=np.arange(m),
        shift_group=np.r_[-1, np.arange(m - 1)],
        shift_bounds=np.column_stack(
            [np.full(m - 1, -2.0 * dt), np.maximum(0.25 * gaps[: m - 1], 2 * dt)]
        ),
    )
    res = fit_experiment(ex)
    scale = float(np.sqrt(np.mean(ex.y**2))) or 1.0
    tau, tnotes = _tau_estimate(ex, res, 0, dt, REL_NOISE_FLOOR * scale, "all segments")
    notes += tnotes
    # VMAX: the highest terminal speed among segments long enough to show it settle
    ends = np.r_[T[1:] if T.size > 1 else [], t[-1]]
    long_enough = (ends - T) >= 3.0 * float(res.tau_s[0])
    determined = res.gain_stderr <= 0.05 * np.abs(res.gain) + 1e-12
    good = np.flatnonzero(long_enough & determined)
    pool = good if good.size else np.arange(res.gain.size)
    top = int(pool[np.argmax(np.abs(res.gain[pool]))])
    cfg = ConfigurationResult(
        modules=(),
        tau_s=tau,
        vmax_mps=Estimate(float(abs(res.gain[top])), float(res.gain_stderr[top])),
        n_segments=m,
        n_samples=int(t.size),
    )
    mi = derive_mass_inertia(
        (tau.value, 0) if tau.value is not None else None,
        None,
        [],
        lambda idx: res.cov[np.ix_(idx, idx)],
        attributes.get("mass_kg"),
    )
    notes += list(mi.notes)
    T_eff = T + np.r_[0.0, res.shift_s]
    segments = [
        seg.Segment(
            t_start_s=float(T_eff[j]),
            t_end_s=float(T_eff[j + 1]) if j + 1 < m else float(t[-1]),
            t_issued_s=float(T_eff[j]),
            direction=(),
            speed_fraction=float("nan"),
            mode="",
            configuration=0,
        )
        for j in range(m)
    ]
    sample_seg = _sample_segments(t, segments)
    seg_results = []
    for j, s in enumerate(segments):
        idx = np.flatnonzero(sample_seg == j)
        rms = float(np.sqrt(np.mean(res.residuals[idx] ** 2))) if idx.size else None
        seg_results.append(
            SegmentResult(
                t_start_s=s.t_start_s,
                t_end_s=s.t_end_s,
                modules=(),
                n_samples=int(idx.size),
                rms_residual=rms,
                status="ok"
                if res.success and idx.size
                else ("no_samples" if res.success else "fit_failed"),
                detail=f"terminal speed {res.gain[j]:.6g} {units}",
            )
        )
    return EntityResult(
        entity=entity,
        kind="ship",
        configurations=(cfg,),
        inertia_modifier=mi.inertia_modifier,
        mass_kg=mi.mass_kg,
        mass_kg_from_speed=None,
        dead_time_s=None,
        notes=tuple(notes),
        segments=tuple(seg_results),
        measured="speed",
        units="m/s",
        timing="blind",
        attributes=attributes,
        experiment=ex,
        fit=res,
        sample_segment=sample_seg,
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
    """Identify every entity (or one) of an ident log."""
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
            if entity is not None or len(names) == 1:
                raise InsufficientDataError(f"{path}: {exc}") from exc
            r = _empty_result(name, str(exc), e.attributes)
        results.append(r)
    return FileResult(path=str(path), entities=tuple(results), warnings=tuple(log.warnings))


def _empty_result(entity: str, why: str, attributes: dict) -> EntityResult:
    return EntityResult(
        entity=entity,
        kind="ship",
        configurations=(),
        inertia_modifier=None,
        mass_kg=None,
        mass_kg_from_speed=None,
        dead_time_s=None,
        notes=(f"not fitted: {why}",),
        segments=(),
        attributes=dict(attributes or {}),
    )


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

    Returns
    -------
    Identification

    Examples
    --------
    >>> result = ident.identify("logs/rifter_ab.mcap")            # doctest: +SKIP
    >>> print(result.summary())                                   # doctest: +SKIP
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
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


def fopdt_experiment(
    t: NDArray, u: NDArray, y: NDArray, max_dead_time_s: float, *, at_rest: bool = True
) -> Experiment:
    """First order plus dead time: ``dy/dt = (K (u(t - theta) - u0) + y0 - y) / tau``.

    The input is held between samples (zero-order hold) and delayed by ``theta``. With
    ``at_rest`` the output starts at rest at ``y0``; otherwise its initial value is
    free too (a process still settling when the log starts).
    """
    u0 = float(u[0])
    change = np.r_[True, u[1:] != u[:-1]]
    T = t[change]
    W = (u[change] - u0)[:, None]
    m = T.size
    return Experiment(
        t=t,
        y=y[:, None],
        measured="velocity",
        sample_stretch=np.zeros(t.size, dtype=int),
        change_times=T,
        interval_stretch=np.zeros(m, dtype=int),
        w=W,
        tau_group=np.zeros(m, dtype=int),
        gain_group=np.zeros(m, dtype=int),
        shift_group=np.r_[-1, np.zeros(m - 1, dtype=int)],
        shift_bounds=np.array([[0.0, max_dead_time_s]]),
        offset=True,
        free_initial=not at_rest,
    )


def _starts_at_rest(t: NDArray, u: NDArray, y: NDArray) -> tuple[bool, float]:
    """Whether the output is at rest before the input first changes, and its drift.

    The drift is the change of a straight line fitted to the output over the samples
    before the first input change; it is significant when it exceeds three times its
    standard error and 5 % of the output's range.
    """
    first_change = int(np.argmax(u != u[0])) if np.any(u != u[0]) else u.size
    if first_change < 4:
        return True, 0.0
    tt, yy = t[:first_change], y[:first_change]
    A = np.column_stack([np.ones_like(tt), tt - tt[0]])
    coef, *_ = np.linalg.lstsq(A, yy, rcond=None)
    resid = yy - A @ coef
    dof = max(tt.size - 2, 1)
    s2 = float(resid @ resid) / dof
    se_slope = math.sqrt(s2 / max(float(np.sum((tt - tt.mean()) ** 2)), 1e-300))
    span = float(np.ptp(tt))
    drift = float(coef[1]) * span
    significant = abs(drift) > 3.0 * se_slope * span and abs(drift) > 0.05 * float(np.ptp(y))
    return not significant, drift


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

    Without ``input`` (an output-only table, e.g. a speed trace) the output is
    segmented blindly, as a log without commands is (:func:`identify_entity`).
    ``sep``/``decimal`` are passed to :func:`ident.read.read_table`.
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
    duration = float(np.ptp(t))
    if max_dead_time_s is None:
        max_dead_time_s = 0.25 * duration
    at_rest, drift = _starts_at_rest(t, u, y)
    ex = fopdt_experiment(t, u, y, max_dead_time_s, at_rest=at_rest)
    res = fit_experiment(ex, robust=robust)
    if not at_rest:
        notes.append(
            f"the output drifts by {drift:.4g} before the input first changes: it is not at "
            "rest when the log starts, so its initial value is fitted too"
        )
    dt = float(np.median(np.diff(t)))
    scale = float(np.sqrt(np.mean((y - y.mean()) ** 2))) or 1.0
    tau, tnotes = _tau_estimate(ex, res, 0, dt, REL_NOISE_FLOOR * scale, output)
    notes += tnotes
    if not res.success:
        notes.append(f"fit did not converge: {res.message}")
    dead = Estimate(float(res.shift_s[0]), float(res.shift_stderr[0]))
    if dead.value is not None and dead.value >= 0.999 * max_dead_time_s:
        notes.append(f"dead time at its bound {max_dead_time_s:.4g} s")
    gain = Estimate(float(res.gain[0]), float(res.gain_stderr[0]))
    cfg = ConfigurationResult(
        modules=(),
        tau_s=tau,
        vmax_mps=None,
        gain=gain,
        dead_time_s=dead,
        n_segments=int(ex.change_times.size),
        n_samples=int(t.size),
    )
    notes.append(
        f"first order plus dead time: y0 = {res.initial[0]:.6g}, u0 = {u[0]:.6g} "
        f"({input} -> {output})"
    )
    T_eff = ex.change_times + np.r_[0.0, np.full(ex.change_times.size - 1, res.shift_s[0])]
    sample_seg = _sample_segments(
        t, [seg.Segment(float(s), 0.0, float(s), (), 0.0, "", 0) for s in T_eff]
    )
    seg_results = []
    for j in range(T_eff.size):
        idx = np.flatnonzero(sample_seg == j)
        end = float(T_eff[j + 1]) if j + 1 < T_eff.size else float(t[-1])
        seg_results.append(
            SegmentResult(
                t_start_s=float(T_eff[j]),
                t_end_s=end,
                modules=(),
                n_samples=int(idx.size),
                rms_residual=float(np.sqrt(np.mean(res.residuals[idx] ** 2))) if idx.size else None,
                status=("ok" if idx.size else "no_samples") if res.success else "fit_failed",
                detail=f"input {ex.w[j, 0] + u[0]:.6g}",
                t_issued_s=float(ex.change_times[j]),
            )
        )
    entity = EntityResult(
        entity=str(output),
        kind="table",
        configurations=(cfg,),
        inertia_modifier=None,
        mass_kg=None,
        mass_kg_from_speed=None,
        dead_time_s=dead,
        notes=tuple(notes),
        segments=tuple(seg_results),
        measured="output",
        units=df.attrs["units"]["y"],
        timing="dead_time",
        experiment=ex,
        fit=res,
        sample_segment=sample_seg,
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
    sample is its rest level (the process is assumed at rest when that log starts).

    Returns
    -------
    DataFrame
        Columns ``t_s, u, y, yhat`` for the usable rows.
    """
    from ident.read import read_table

    if entity.kind != "table" or entity.fit is None:
        raise ValueError("predict_table needs the result of identify_table")
    df = read_table(path, time=time, input=input, output=output)
    t_all = df["t_s"].to_numpy(dtype=float)
    uy = df[["u", "y"]].to_numpy(dtype=float)
    keep, _ = seg.clean_samples(t_all, uy)
    t, u, y = t_all[keep], uy[keep, 0], uy[keep, 1]
    ex = fopdt_experiment(t, u, y, max_dead_time_s=float(np.ptp(t)), at_rest=True)
    fit = entity.fit
    yhat = model_output(ex, fit.tau_s, fit.gain, fit.shift_s, np.array([y[0]]))
    return pd.DataFrame({"t_s": t, "u": u, "y": y, "yhat": yhat[:, 0]})
