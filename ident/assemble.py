"""Results assembled once: stage outputs (experiment, fit, segments) to result objects.

The pipeline calls these after fitting; every :class:`~ident.results.EntityResult` and
:class:`~ident.results.ConfigurationResult` is built here, for ships with commands,
ships without (blind) and tables alike. A configuration's numbers are not copied:
it records which parameters of the fit are its tau and gain.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ident import segment as seg
from ident import stats
from ident.derive import derive_mass_inertia
from ident.experiment import Experiment
from ident.fit import FitResult, tau_estimate
from ident.results import ConfigurationResult, EntityResult, SegmentResult
from ident.stats import REL_NOISE_FLOOR

__all__ = [
    "REL_NOISE_FLOOR",
    "configuration_result",
    "empty_result",
    "entity_result",
    "mass_inertia",
    "noise_floor",
    "segment_results",
    "simple_segments",
]

#: Relative noise floor for noise-free data: differences below this fraction of the
#: signal's scale are not evidence (JSON round-trips and float arithmetic).


def noise_floor(y: NDArray) -> float:
    """Noise floor of data ``y`` (:func:`ident.stats.noise_floor`, defined once there)."""
    return stats.noise_floor(y)


def configuration_result(
    ex: Experiment,
    res: FitResult,
    floor: float,
    notes: list[str],
    *,
    modules: tuple[str, ...] = (),
    tau_group: int | None = 0,
    gain_group: int | None = 0,
    n_segments: int,
    n_samples: int,
    kind: str = "ship",
    label: str | None = None,
    source: seg.Configuration | None = None,
) -> ConfigurationResult:
    """One configuration's result: the tau decision and the explicit parameter indices."""
    status, bound, tau_index = "not_identified", None, None
    if tau_group is not None and tau_group < ex.n_tau and np.any(ex.tau_group == tau_group):
        est, more = tau_estimate(ex, res, tau_group, floor, label or "+".join(modules) or "hull")
        notes += more
        tau_index = res.tau_index[tau_group]
        if est.value is not None:
            status = "estimated"
        elif est.upper_bound is not None:
            status, bound = "upper_bound", est.upper_bound
    gain_index = None
    if gain_group is not None and gain_group < ex.n_gain and np.any(ex.gain_group == gain_group):
        gain_index = res.gain_index[gain_group]
    return ConfigurationResult(
        modules=modules,
        n_segments=n_segments,
        n_samples=n_samples,
        fit=res,
        group=tau_group,
        tau_index=tau_index,
        gain_index=gain_index,
        dead_time_index=res.shift_index[0] if kind == "table" and res.shift_index else None,
        tau_status=status,
        tau_upper_bound_s=bound,
        kind=kind,
        mass_addition_kg=source.mass_addition_kg if source else 0.0,
        thrust_n=source.thrust_n if source else 0.0,
        speed_factor=source.speed_factor if source else 0.0,
    )


def mass_inertia(res: FitResult, configs: Sequence[ConfigurationResult], declared_mass):
    """derive's inputs from the configurations, by their parameter indices."""

    def ref(c: ConfigurationResult, which: str):
        est = c.tau_s if which == "tau" else c.vmax_mps
        idx = c.tau_index if which == "tau" else c.gain_index
        if est is None or est.value is None or idx is None:
            return None
        return (est.value, idx)

    hull = next((c for c in configs if not c.modules), None)
    mods = [
        {
            "name": c.modules[0],
            "tau": ref(c, "tau"),
            "vmax": ref(c, "vmax"),
            "mass_addition_kg": c.mass_addition_kg,
            "thrust_n": c.thrust_n,
            "speed_factor": c.speed_factor,
        }
        for c in configs
        if len(c.modules) == 1 and ref(c, "tau") is not None
    ]
    return derive_mass_inertia(
        ref(hull, "tau") if hull else None,
        ref(hull, "vmax") if hull else None,
        mods,
        lambda idx: res.cov_array[np.ix_(idx, idx)],
        declared_mass,
    )


def simple_segments(
    ex: Experiment, res: FitResult, starts: NDArray, issued: NDArray | None, details: list[str]
) -> tuple[list[SegmentResult], NDArray]:
    """Segment results of a blind or table experiment (from its effective change times)."""
    sample_seg = seg.sample_segments(ex.t, starts)
    out = []
    for j in range(starts.size):
        idx = np.flatnonzero(sample_seg == j)
        end = float(starts[j + 1]) if j + 1 < starts.size else float(ex.t[-1])
        rms = float(np.sqrt(np.mean(res.residuals[idx] ** 2))) if idx.size else None
        out.append(
            SegmentResult(
                t_start_s=float(starts[j]),
                t_end_s=end,
                modules=(),
                n_samples=int(idx.size),
                rms_residual=rms,
                status=("ok" if idx.size else "no_samples") if res.success else "fit_failed",
                detail=details[j],
                t_issued_s=float(issued[j]) if issued is not None else None,
            )
        )
    return out, sample_seg


def entity_result(
    entity: str,
    configs: Sequence[ConfigurationResult],
    notes: Sequence[str],
    segments: Sequence[SegmentResult],
    res: FitResult | None,
    sample_seg: NDArray | None,
    *,
    mi=None,
    kind: str = "ship",
    attributes: dict | None = None,
    **more,
) -> EntityResult:
    """The one place an :class:`EntityResult` is assembled."""
    if sample_seg is not None:
        sample_seg = np.asarray(sample_seg)
        sample_seg.setflags(write=False)
    return EntityResult(
        entity=entity,
        kind=kind,
        configurations=tuple(configs),
        inertia_modifier=mi.inertia_modifier if mi else None,
        mass_kg=mi.mass_kg if mi else None,
        mass_kg_from_speed=mi.mass_kg_from_speed if mi else None,
        notes=tuple(notes),
        segments=tuple(segments),
        attributes=dict(attributes or {}),
        fit=res,
        sample_segment=sample_seg,
        **more,
    )


def empty_result(entity: str, why: str, attributes: dict) -> EntityResult:
    """An entity that could not be fitted, with the reason."""
    return entity_result(entity, (), (f"not fitted: {why}",), (), None, None, attributes=attributes)


def segment_results(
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
