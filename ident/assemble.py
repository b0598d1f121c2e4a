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
    vmax_status, vmax_bound = "estimated", None
    if gain_group is not None and gain_group < ex.n_gain and np.any(ex.gain_group == gain_group):
        gain_index = res.gain_index[gain_group]
        if kind == "ship":
            vmax_status, vmax_bound, more = vmax_decision(
                ex, res, gain_group, status, label or "+".join(modules) or "hull"
            )
            notes += more
    if not res.success and not any(n.startswith("the fit did not converge") for n in notes):
        notes.append(f"the fit did not converge ({res.message}): no value is reported from it")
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
        vmax_status=vmax_status,
        vmax_lower_bound_mps=vmax_bound,
        kind=kind,
        mass_addition_kg=source.mass_addition_kg if source else 0.0,
        thrust_n=source.thrust_n if source else 0.0,
        speed_factor=source.speed_factor if source else 0.0,
    )


#: A terminal speed counts as approached when some segment commanding it lasts at
#: least this many fitted time constants (the response then covers 95 % of the way).
APPROACH_TAUS = 3.0


def vmax_decision(
    ex: Experiment, res: FitResult, gain_group: int, tau_status: str, label: str
) -> tuple[str, float | None, list[str]]:
    """Whether the data support VMAX as a value, only a lower bound, or nothing.

    Rule: VMAX is estimated when some run of consecutive segments of its
    configuration with a non-zero command (per-tick orbit commands are one run) lasts
    at least :data:`APPROACH_TAUS` fitted time constants (or tau is
    only bounded above: the response completes between samples). Otherwise the
    response never approached its terminal speed, the fitted VMAX is an
    extrapolation, and the data support only ``VMAX >= max(v . d) / f``: the fastest
    speed along the commanded direction reached in the configuration's segments,
    divided by the commanded fraction (a first-order response from below never
    overshoots its terminal value). A gain the fit cannot determine at all (no
    commanded motion) is not identified.

    Returns
    -------
    status : {"estimated", "lower_bound", "not_identified"}
    lower_bound : float or None
        m/s, with ``status="lower_bound"``.
    notes : list of str
    """
    iv = np.flatnonzero(ex.gain_group == gain_group)
    mag = np.linalg.norm(np.atleast_2d(ex.w[iv]), axis=1) if iv.size else np.zeros(0)
    moving = iv[mag > 0]
    if moving.size == 0:
        return (
            "not_identified",
            None,
            [
                f"VMAX ({label}) not identified: no segment of this configuration commands "
                "motion (only stops), so the data carry no information on the terminal speed"
            ],
        )
    gi = res.gain_index[gain_group] if gain_group < len(res.gain_index) else None
    if gi is not None and not np.isfinite(res.cov_array[gi, gi]):
        return (
            "not_identified",
            None,
            [
                f"VMAX ({label}) not identified: the data do not determine it (a direction "
                "of the fit's parameters with no information)"
            ],
        )
    if tau_status == "upper_bound":
        return "estimated", None, []
    taus = res.tau_s
    ends = np.empty(ex.change_times.size)
    for s in range(ex.n_stretch):
        ivs = np.flatnonzero(ex.interval_stretch == s)
        samples = ex.t[ex.sample_stretch == s]
        last = float(samples.max()) if samples.size else -math.inf
        ends[ivs[:-1]] = ex.change_times[ivs[1:]]
        if ivs.size:
            ends[ivs[-1]] = last
    # longest run of consecutive moving commands of this configuration (per-tick
    # orbit or approach commands are one run), in fitted time constants
    best = 0.0
    is_moving = np.zeros(ex.change_times.size, bool)
    is_moving[moving] = True
    for s in range(ex.n_stretch):
        run = 0.0
        for i in np.flatnonzero(ex.interval_stretch == s):
            if not is_moving[i]:
                run = 0.0
                continue
            g = int(ex.tau_group[i])
            tau = float(taus[g]) if g < taus.size else math.nan
            if tau_status == "estimated" and math.isfinite(tau) and tau > 0:
                run += (ends[i] - ex.change_times[i]) / tau
                best = max(best, run)
    if best >= APPROACH_TAUS:
        return "estimated", None, []
    # the fastest speed reached along the command, over the commanded fraction
    bound = 0.0
    for i in moving:
        s = ex.interval_stretch[i]
        inside = (ex.sample_stretch == s) & (ex.t >= ex.change_times[i]) & (ex.t <= ends[i])
        y = ex.y[inside]
        if ex.measured != "velocity" or y.size == 0:
            continue
        w = np.atleast_1d(ex.w[i])
        along = (y @ w) / float(w @ w)  # speed along the command over the fraction
        along = along[np.isfinite(along)]
        if along.size:
            bound = max(bound, float(along.max()))
    if bound <= 0.0:
        return (
            "not_identified",
            None,
            [
                f"VMAX ({label}) not identified: the response never approached its terminal "
                "speed and never moved along the command"
            ],
        )
    return (
        "lower_bound",
        bound,
        [
            f"VMAX ({label}) > {bound:.4g} m/s only: the response never approached its terminal "
            f"speed (no segment lasts {APPROACH_TAUS:g} time constants), so the fitted value is "
            "an extrapolation the data cannot support"
        ],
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
    notes = list(notes)
    if res is not None and res.stderr_method != "jacobian":
        how = (
            "a delete-one-segment jackknife"
            if res.stderr_method == "segment_jackknife"
            else f"Newey-West (Bartlett, bandwidth {res.hac_bandwidth or 0:.3g} samples)"
        )
        notes.append(
            "residuals are correlated (Ljung-Box rejects whiteness): standard errors "
            f"widened by {how}"
        )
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
    gains = res.gain
    # the samples of each segment in index order (a stable sort: as flatnonzero gives
    # them), and the squared residuals with NaN as 0 beside their counts (nanmean's
    # own sum and count, once for all segments)
    order = np.argsort(sample_seg, kind="stable")
    edges = np.searchsorted(sample_seg[order], np.arange(len(segments) + 1))
    r2 = np.asarray(res.residuals, dtype=float) ** 2
    missing = np.isnan(r2)
    r2[missing] = 0.0
    for j, s in enumerate(segments):
        idx = order[edges[j] : edges[j + 1]]
        n = idx.size
        last = j + 1 == len(segments)
        bad = int(((excluded_t >= s.t_start_s) & ((excluded_t < s.t_end_s) | last)).sum())
        rms = None
        if n:
            count = int(idx.size * r2.shape[1] - missing[idx].sum())
            rms = math.sqrt(float(np.sum(r2[idx]) / count)) if count else math.nan
        status, detail = "ok", ""
        finite_cmd = all(map(math.isfinite, s.direction)) and math.isfinite(s.speed_fraction)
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
            gain = gains[g] if g < gains.size else np.nan
            u = np.asarray(s.direction) * s.speed_fraction * gain
            if ex.measured == "velocity":
                start = res.yhat[idx[0]]
                # at the command within the noise, or within float rounding of it
                at = max(3.0 * sigma, floor, REL_NOISE_FLOOR * float(np.linalg.norm(u)))
                if np.linalg.norm(u - start) < at:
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
