"""checkmodel: the fitted model as the checks see it, shared by every check.

The model response of one stretch at any times (with tau sensitivities), the
conditional standard errors of the time constants, z-statistics with a noise floor,
the axes that move, and the explicit mapping from the fit's parameter groups to the
entity's configurations. The refits that start at the fit are
:mod:`ident.checkrefit`'s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ident import stats as st
from ident.fit import Experiment, FitResult
from ident.model import piecewise_response
from ident.thresholds import Thresholds

#: A time constant is compared only where the data pin it to this relative precision
#: (the pipeline reports only a bound beyond it).
_TAU_IDENTIFIED = 0.3


def _stretch_response(
    ex: Experiment,
    fit: FitResult,
    s: int,
    t_eval: NDArray,
    *,
    want_x: bool = False,
    tau_sensitivity: bool = False,
) -> dict[str, NDArray]:
    """The fitted model of stretch ``s`` at times ``t_eval`` (sorted, from its start).

    Returns ``piecewise_response``'s dict: ``v`` (and ``x`` when asked, or when the
    experiment measures position), ``dv``/``dx`` the sensitivities to each time
    constant when asked. With an offset (a table) ``v`` includes it.
    """
    T, U, iv = _stretch_inputs(ex, fit, s)
    k = ex.k
    tg = ex.tau_group[iv]
    pos = ex.measured == "position"
    x0 = None
    if ex.offset:
        free = getattr(ex, "free_initial", False)
        v0 = fit.initial[k * (1 + s) : k * (2 + s)] if free else np.zeros(k)
    elif pos:
        base = s * 2 * k
        v0 = fit.initial[base : base + k]
        x0 = fit.initial[base + k : base + 2 * k]
    else:
        v0 = fit.initial[s * k : (s + 1) * k]
    if want_x and x0 is None:
        x0 = np.zeros(k)
    sens = None
    if tau_sensitivity:
        dtau = np.zeros((iv.size, ex.n_tau))
        dtau[np.arange(iv.size), tg] = 1.0
        sens = {"tau": dtau}
    out = piecewise_response(t_eval, T, U, fit.tau_s[tg], v0, x0, sensitivities=sens)
    if ex.offset:
        out["v"] = out["v"] + fit.initial[None, :k]
    out["T"] = T
    out["U"] = U
    out["iv"] = iv
    return out


def _stretch_inputs(ex: Experiment, fit: FitResult, s: int) -> tuple[NDArray, NDArray, NDArray]:
    """``(T, U, iv)`` of stretch ``s`` as :func:`_stretch_response` returns them.

    ``T`` the times the fitted model's commands act (each change moved by its fitted
    dead time, the first at the stretch's first sample), s; ``U`` the commanded
    terminal velocities (the fitted gains times the command directions); ``iv`` the
    stretch's intervals. No simulation.
    """
    iv = np.flatnonzero(ex.interval_stretch == s)
    samples = np.flatnonzero(ex.sample_stretch == s)
    T = ex.change_times[iv].astype(float).copy()
    sg = ex.shift_group[iv]
    has = sg >= 0
    T[has] += fit.shift_s[sg[has]]
    T[0] = ex.t[samples[0]]
    T = np.maximum.accumulate(T)
    U = ex.w[iv] * fit.gain[ex.gain_group[iv]][:, None]
    return T, U, iv


def _tau_information_se(ex: Experiment, fit: FitResult, sigma: float) -> NDArray:
    """Conditional standard error of each time constant, ``sigma / ||dyhat/dtau||``, s.

    A lower bound on the marginal one that does not depend on inverting the whole
    normal matrix: it guards against a pseudo-inverse that reports zero variance for
    a time constant the data do not inform.
    """
    info = np.zeros(ex.n_tau)
    key = "dx" if ex.measured == "position" else "dv"
    for s in range(ex.n_stretch):
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size == 0:
            continue
        out = _stretch_response(ex, fit, s, ex.t[samples], tau_sensitivity=True)
        d = out[key]
        ok = np.isfinite(ex.y[samples])
        d = np.where(ok[:, :, None], d, 0.0)
        info += np.einsum("nkp,nkp->p", d, d)
    with np.errstate(divide="ignore"):
        return np.where(info > 0, sigma / np.sqrt(info), np.inf)


def _column_mean(y: NDArray, ok: NDArray) -> NDArray:
    """Mean of each column over the ``ok`` entries (0 for a column without any)."""
    n = ok.sum(axis=0)
    return np.where(ok, y, 0.0).sum(axis=0) / np.maximum(n, 1)


def seed_taus(fit: FitResult) -> NDArray | None:
    """The fitted time constants, s: the starting grid of a check's refit.

    A refit of the same data with more time constants (accelerating against
    decelerating, one axis alone) starts where the first-order fit ended instead
    of searching the default 40-point grid; None when the fit has no usable tau.
    """
    taus = np.asarray(fit.tau_s, dtype=float)
    taus = taus[np.isfinite(taus) & (taus > 0)]
    return np.unique(taus) if taus.size else None


def _zstat(diff: float, se: float, floor: float) -> float:
    scale = math.hypot(se, floor)  # hypot: no overflow for huge values
    return abs(diff) / scale if scale > 0 else math.inf


def _sigma_eff(fit: FitResult, ex: Experiment, th: Thresholds) -> float:
    return max(float(fit.sigma), th.rel_floor * st.signal_scale(ex.y))


def _moving_axes(ex: Experiment, fit: FitResult, th: Thresholds) -> list[int]:
    """Axes along which the model moves by more than the noise."""
    sig = _sigma_eff(fit, ex, th)
    out = []
    for a in range(ex.k):
        col = fit.yhat[:, a]
        col = col[np.isfinite(col)]
        if col.size and np.ptp(col) > 3.0 * sig:
            out.append(a)
    return out


def _interval_directions(ex: Experiment, fit: FitResult) -> NDArray:
    """+1 for intervals where speed rises toward the command, -1 where it falls."""
    out = np.zeros(ex.change_times.size, dtype=int)
    for s in range(ex.n_stretch):
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size == 0:
            continue
        iv = np.flatnonzero(ex.interval_stretch == s)
        T = _stretch_inputs(ex, fit, s)[0]
        t_eval = np.maximum(T, ex.t[samples[0]])
        out_T = _stretch_response(ex, fit, s, t_eval, want_x=False)
        speed0 = np.linalg.norm(out_T["v"], axis=1)
        speed_u = np.linalg.norm(out_T["U"], axis=1)
        out[iv] = np.where(speed_u >= speed0, 1, -1)
    return out


def _relabel(groups: NDArray) -> tuple[NDArray, list]:
    keys = list(dict.fromkeys(map(tuple, groups)))
    index = {k: i for i, k in enumerate(keys)}
    return np.array([index[tuple(g)] for g in groups], dtype=int), keys


def _identified(tau: float, se_cov: float, se_info: float) -> tuple[bool, float]:
    se = max(se_cov if math.isfinite(se_cov) else math.inf, se_info)
    ok = math.isfinite(tau) and tau > 0 and math.isfinite(se) and se < _TAU_IDENTIFIED * tau
    return ok, se


def config_groups(er, ex: Experiment) -> dict[tuple[str, ...], int]:
    """The fit's parameter group of each configuration, keyed by its module set.

    Parameters
    ----------
    er : ident.results.EntityResult
    ex : Experiment
        The experiment that was fitted (``tau_group``/``gain_group`` index the
        timeline's configurations).

    Returns
    -------
    dict
        ``modules -> group`` for every configuration whose group the fit holds
        (some interval of ``ex`` uses it). Configurations are told apart by their
        module set (the segmenter makes one per set). An explicit ``group`` on a
        configuration result is used as given; otherwise the groups are numbered as
        :func:`ident.segment.command_timeline` numbers configurations -- the bare hull 0, then each module set
        in the order the segments first use it. When that numbering cannot be the
        fit's (more groups than module sets), only the hull is matched; the others
        are left out rather than guessed.
    """
    used = {int(g) for g in np.unique(ex.tau_group)} if ex.tau_group.size else set()
    out: dict[tuple[str, ...], int] = {}
    explicit = [(tuple(c.modules), getattr(c, "group", None)) for c in er.configurations or ()]
    if explicit and all(g is not None for _, g in explicit):
        return {m: int(g) for m, g in explicit if int(g) in used}
    order: list[tuple[str, ...]] = [()]
    for seg in getattr(er, "segments", ()) or ():
        key = tuple(sorted(seg.modules))
        if key not in order:
            order.append(key)
    if used and max(used) >= len(order):
        # more groups than module sets in the segments: the numbering cannot be the
        # fit's; only the hull (always configuration 0) is certain
        return {(): 0} if 0 in used else {}
    for g, key in enumerate(order):
        if g in used:
            out[key] = g
    return out


def _config_labels(er, ex: Experiment) -> dict[int, str]:
    """Tau-group index -> configuration label ("hull" or the module names)."""
    return {g: ", ".join(m) or "hull" for m, g in config_groups(er, ex).items()}


def _config_group(er, ex: Experiment, c) -> int | None:
    """The fit's parameter group of a ConfigurationResult (None: not in the fit)."""
    return config_groups(er, ex).get(tuple(sorted(c.modules)))


def segment_fits(
    t: NDArray, y: NDArray, r: NDArray, ok: NDArray, sample_seg: NDArray
) -> list[tuple[int, float, float | None, float]]:
    """Fit % and residual RMS of every segment, all segments in one pass.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times, s.
    y, r : ndarray, shape (n, k)
        Measured output and residuals (``y - yhat``), in the data's units.
    ok : ndarray of bool, shape (n, k)
        Pairs that count (both finite).
    sample_seg : ndarray of int, shape (n,)
        Segment of each sample (negative: none).

    Returns
    -------
    list of (int, float, float or None, float)
        ``(segment, t_start_s, fit %, residual RMS)`` of every segment with 3 or more
        pairs, in segment order: :func:`ident.validate.fit_percent` of its samples
        (None where its output does not vary) and the RMS of its residuals, by sums
        per segment instead of a pass over all samples for each.
    """
    used = sample_seg >= 0
    ids, first, inv = np.unique(sample_seg[used], return_index=True, return_inverse=True)
    if ids.size == 0:
        return []
    rows = np.flatnonzero(used)
    ys, rs, oks = y[rows], r[rows], ok[rows]
    m = ids.size

    def by_seg(v):  # per segment and column
        return np.stack([np.bincount(inv, v[:, c], m) for c in range(v.shape[1])], axis=1)

    n_ok = by_seg(oks.astype(float))
    mean = by_seg(np.where(oks, ys, 0.0)) / np.maximum(n_ok, 1)
    dev2 = np.where(oks, ys - mean[inv], 0.0) ** 2
    miss2 = np.where(oks, ys - (ys - rs), 0.0) ** 2  # y - yhat, as fit_percent takes it
    den = np.sqrt(np.bincount(inv, dev2.sum(axis=1), m))
    num = np.sqrt(np.bincount(inv, miss2.sum(axis=1), m))
    sse = np.bincount(inv, (np.where(oks, rs, 0.0) ** 2).sum(axis=1), m)
    count = n_ok.sum(axis=1)
    out = []
    for j in np.flatnonzero(count >= 3):
        pct = 100.0 * (1.0 - num[j] / den[j]) if den[j] > 0 else math.nan
        out.append(
            (
                int(ids[j]),
                float(t[rows[first[j]]]),
                float(pct) if math.isfinite(pct) else None,
                math.sqrt(float(sse[j]) / count[j]),
            )
        )
    return out
