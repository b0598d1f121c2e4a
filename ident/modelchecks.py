"""modelchecks: the checks of the fitted model itself, for ships and tables alike.

``fit_percent`` (with :func:`fit_percent` and the autocorrelation of the residuals,
:func:`residual_acf`), ``whiteness`` (Ljung--Box over the moving axes) and
``model_order`` (first order against the screened second order by BIC). What each
decides and why: :mod:`ident.validate` and docs/checks.md; the ship-only checks are
:mod:`ident.shipchecks`. Every name is importable from :mod:`ident.validate`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ident import checkorder as co
from ident import checkrefit as cr
from ident import stats as st
from ident.checkmodel import _column_mean, _moving_axes
from ident.checkreport import Check
from ident.fit import Experiment, FitResult
from ident.thresholds import Thresholds

#: Per-lag bound of the residual autocorrelation figure (99 %).
_ACF_BOUND_Z = 2.58


def fit_percent(y: ArrayLike, yhat: ArrayLike) -> float:
    """MATLAB's fit, %: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    Parameters
    ----------
    y, yhat : array_like, shape (n,) or (n, k)
        Measured and model output (the mean is taken per column; pairs with a NaN
        are left out).

    Returns
    -------
    float
        100 for a perfect fit, 0 for a model no better than the mean, negative for
        worse; NaN when ``y`` does not vary.

    Examples
    --------
    >>> fit_percent([0.0, 1.0, 2.0], [0.0, 1.0, 2.5])
    64.64466094067262
    """
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    if y.ndim == 1:
        y, yhat = y[:, None], yhat.reshape(-1, 1)
    ok = np.isfinite(y) & np.isfinite(yhat)
    if not ok.any():
        return math.nan
    mean = _column_mean(y, ok)
    den = math.sqrt(float(np.sum(np.where(ok, y - mean, 0.0) ** 2)))
    num = math.sqrt(float(np.sum(np.where(ok, y - yhat, 0.0) ** 2)))
    return 100.0 * (1.0 - num / den) if den > 0 else math.nan


def residual_acf(residuals: ArrayLike, nlags: int = 25) -> tuple[NDArray, NDArray, Any]:
    """Residual autocorrelation for the figure, with its per-lag 99 % bounds.

    Parameters
    ----------
    residuals : array_like, shape (n,) or (n, k)
        Residuals in time order (NaN values are dropped, per column).
    nlags : int
        Largest lag.

    Returns
    -------
    lags : ndarray of int, shape (nlags,)
        1 .. nlags.
    acf : ndarray, shape (nlags,) or (nlags, k)
        ``r(k) = R(k) / R(0)`` (NaN at lags the data cannot reach).
    bound : float or ndarray, shape (k,)
        ``2.58 / sqrt(N)``: the 99 % band of white noise at one lag. For the figure
        only: as a pass/fail rule over 25 lags it fails 22 % of white traces (the
        verdict is the Ljung--Box test of :func:`validate_entity`).
    """
    r = np.asarray(residuals, dtype=float)
    one = r.ndim == 1
    cols = r[:, None] if one else r
    lags = np.arange(1, nlags + 1)
    acf = np.full((nlags, cols.shape[1]), np.nan)
    bound = np.full(cols.shape[1], np.nan)
    for j in range(cols.shape[1]):
        e = cols[:, j]
        e = e[np.isfinite(e)]
        acf[:, j] = st.acf(e, nlags)
        if e.size:
            bound[j] = _ACF_BOUND_Z / math.sqrt(e.size)
    if one:
        return lags, acf[:, 0], float(bound[0])
    return lags, acf, bound


def _check_fit_percent(er, ex: Experiment, fit: FitResult, th: Thresholds) -> Check:
    y, r = ex.y, fit.residuals
    ok = np.isfinite(y) & np.isfinite(r)
    rms = math.sqrt(float(np.sum(np.where(ok, r, 0.0) ** 2)) / max(int(ok.sum()), 1))
    units = f" {er.units}" if getattr(er, "units", "") else ""
    pct = fit_percent(y, y - r)
    if not math.isfinite(pct):
        return Check(
            "fit_percent",
            None,
            th.fit_percent_min,
            False,
            f"the output never changes: nothing to fit (residual RMS {rms:.4g}{units})",
        )
    per_seg = []
    sample_seg = getattr(er, "sample_segment", None)
    if sample_seg is not None and len(sample_seg) == y.shape[0]:
        from ident.checkmodel import segment_fits

        per_seg = segment_fits(ex.t, y, r, ok, np.asarray(sample_seg))
    passed = pct >= th.fit_percent_min and bool(fit.success)
    detail = f"fit {pct:.2f} % overall, residual RMS {rms:.4g}{units}"
    if not fit.success:
        detail += f"; the fit did not converge ({fit.message})"
    if per_seg:
        shown = ", ".join(
            f"t={t0:.4g}s " + (f"{p:.1f}" if p is not None else "flat")
            for _, t0, p, _ in per_seg[:12]
        )
        more = f" and {len(per_seg) - 12} more" if len(per_seg) > 12 else ""
        detail += f"; per segment: {shown}{more}"
    return Check(
        "fit_percent",
        pct,
        th.fit_percent_min,
        passed,
        detail,
        {
            "residual_rms": rms,
            "segments": tuple(
                {"segment": j, "t_start_s": t0, "fit_percent": p, "residual_rms": rr}
                for j, t0, p, rr in per_seg
            ),
        },
    )


def _check_whiteness(er, ex: Experiment, fit: FitResult, th: Thresholds) -> Check:
    name = "whiteness"
    sig = float(fit.sigma)
    if st.is_noise_free(sig, ex.y, th.rel_floor):
        return Check(name, 0.0, None, True, f"noise-free: residual RMS {sig:.3g} below the floor")
    axes = _moving_axes(ex, fit, th) or list(range(ex.k))
    q_total, dof, parts, n_min = 0.0, 0, [], None
    lags = th.whiteness_lags
    for a in axes:
        for s in range(ex.n_stretch):
            e = fit.residuals[ex.sample_stretch == s, a]
            e = e[np.isfinite(e)]
            if e.size < 2 * lags + 5:
                continue
            q = st.ljung_box(e, lags)
            q_total += q
            dof += lags
            parts.append((a, q, e.size))
            n_min = e.size if n_min is None else min(n_min, e.size)
    if dof == 0:
        return Check(
            name, None, None, None, f"too few residuals for {lags} lags (need {2 * lags + 5})"
        )
    crit = st.ljung_box_critical(th.whiteness_alpha, dof)
    p = st.ljung_box_pvalue(q_total, dof)
    axis_names = "xyz" if ex.k == 3 else [str(i) for i in range(ex.k)]
    each = ", ".join(f"{axis_names[a]} {q:.1f}" for a, q, _ in parts)
    detail = (
        f"Ljung-Box Q = {q_total:.1f} over lags 1..{lags} on {len(parts)} axis series "
        f"({each}); chi2({dof}) p = {p:.3g}, level {th.whiteness_alpha:g}"
    )
    passed = q_total <= crit
    if not passed:
        detail += ": residuals are correlated (the model misses structure in the data)"
    return Check(name, q_total, crit, passed, detail, {"p_value": p, "dof": dof})


#: The model-order screen: one start from the first-order fit, shaped like a second lag
#: in series (``tau2 = 0.2 tau1``, ``c = 1.2``), stopped after this many evaluations.
_SCREEN_START = (0.2, 1.2)
_SCREEN_NFEV = 30
#: The screen's Gauss--Newton prediction is trusted to pass an entity when it holds
#: at this many points (the start and the end of the first stage).
_SCREEN_GN_POINTS = 2
#: A screened BIC difference this far below the threshold decides "first order
#: suffices" without the full four-start search (which moved it by at most ~18 on the
#: simulated fleets, ``benchmarks/check_speed.py --model-order``); a screened
#: difference above the threshold decides "rejected" outright (the optimum can only
#: be better).
_SCREEN_MARGIN = 20.0


def _second_order_fit(ex: Experiment, first: FitResult, **kwargs) -> FitResult | str:
    from ident import fit as fit_module

    fso = getattr(fit_module, "fit_second_order", None)
    if fso is None:
        return "second-order fit not available"
    if ex.measured != "velocity":
        return f"second-order fit needs a velocity-like output ({ex.measured} measured)"
    return fso(ex, first, **kwargs)


def _check_model_order(
    er, ex: Experiment, fit: FitResult, th: Thresholds, shared: cr.FitModel | None = None
) -> Check:
    """First order against second order by BIC, screened from the first-order fit.

    The decision is ``BIC_1 - BIC_2 > model_order_bic``, i.e. the likelihood-ratio
    statistic ``N ln(SSE_1 / SSE_2)`` above ``model_order_bic + q ln N``. The screen
    (:func:`ident.checkorder.second_order_screen`) is least squares on the
    second-order model from one start seeded by the first-order fit, and stops as
    soon as the answer is decided:

    - rejected, once the BIC difference at a point it reached is above the
      threshold (any second-order parameter set bounds the optimal ``SSE_2`` from
      above);
    - passed, when even the undamped Gauss--Newton step's predicted sum of squares
      (the linearised model's optimum) leaves the difference :data:`_SCREEN_MARGIN`
      below the threshold, at the start and after the first stage
      (:data:`_SCREEN_GN_POINTS`) -- a one-step likelihood-ratio approximation;
    - otherwise after :data:`_SCREEN_NFEV` evaluations: passed when the reached
      difference is :data:`_SCREEN_MARGIN` below the threshold, and the full
      multi-start fit (:func:`ident.fit.fit_second_order`) decides in between.

    (A score test at the first-order fit is not usable here: under the null the
    second time constant is not identified -- Davies' problem -- and its direction
    coincides with the dead time's.)
    """
    name = "model_order"
    floor = st.noise_floor(ex.y, th.rel_floor)
    if st.is_noise_free(fit.sigma, ex.y, th.rel_floor):
        return Check(
            name,
            0.0,
            th.model_order_bic,
            True,
            "noise-free: the first-order model fits to within float precision",
        )
    if ex.measured != "velocity":
        msg = f"second-order fit needs a velocity-like output ({ex.measured} measured)"
        return Check(name, None, th.model_order_bic, None, msg)
    n = fit.n_obs
    sse_floor = n * floor**2
    aic1, bic1 = st.information_criteria(fit.sse, n, fit.n_params, sse_floor=sse_floor)

    def d_criteria(sse2: float, p2: int) -> tuple[float, float]:
        aic2, bic2 = st.information_criteria(sse2, n, p2, sse_floor=sse_floor)
        return bic1 - bic2, aic1 - aic2

    gn_worst = [-math.inf, math.nan]  # the largest Gauss--Newton prediction (BIC, AIC)
    seen: list[int] = []  # points the screen reached
    verdict: list[str] = []

    def decided(screen) -> bool:
        seen.append(screen.nfev)
        if d_criteria(screen.sse, screen.n_params)[0] > th.model_order_bic:
            verdict.append("rejected")
            return True
        if len(seen) <= _SCREEN_GN_POINTS:
            gn = d_criteria(screen.sse_gn, screen.n_params)
            if gn[0] > gn_worst[0]:
                gn_worst[:] = gn
            if len(seen) == _SCREEN_GN_POINTS and (
                gn_worst[0] <= th.model_order_bic - _SCREEN_MARGIN
            ):
                verdict.append("passed")
                return True
        return False

    second = co.second_order_screen(
        ex, fit, decided, start=_SCREEN_START, max_nfev=_SCREEN_NFEV, shared=shared
    )
    screened = math.isfinite(second.sse)
    d_bic, d_aic = d_criteria(second.sse, second.n_params) if screened else (math.nan, math.nan)
    how = f"screened from the first-order fit ({second.nfev} evaluations)"
    if verdict and verdict[-1] == "passed":
        how += (
            f"; the Gauss-Newton prediction leaves at most {gn_worst[0]:.2f}, "
            f"{_SCREEN_MARGIN:g} or more below the threshold"
        )
        d_bic_shown, d_aic = gn_worst
    elif verdict:
        how += "; at least this much: the optimum can only be better"
        d_bic_shown = d_bic
    else:
        d_bic_shown = d_bic
    taus, p2 = np.asarray(second.tau_s), second.n_params
    if not (verdict and verdict[-1] in ("passed", "rejected")) and (
        not screened or th.model_order_bic - _SCREEN_MARGIN < d_bic <= th.model_order_bic
    ):
        full = _second_order_fit(ex, fit)
        if isinstance(full, str):
            return Check(name, None, th.model_order_bic, None, full)
        if np.isfinite(full.sse) and (not screened or full.sse < second.sse):
            d_bic, d_aic = d_criteria(full.sse, full.n_params)
            taus, p2 = np.asarray(full.tau_s), full.n_params
            screened = True
        d_bic_shown = d_bic
        how = "full multi-start fit"
        if not full.success:
            how += f", which did not converge ({full.message})"
    if not screened:
        return Check(name, None, th.model_order_bic, None, "second-order fit failed")
    passed = d_bic_shown <= th.model_order_bic
    tau_txt = ", ".join(f"{t:.4g}" for t in taus)
    detail = (
        f"BIC(1st) - BIC(2nd) = {d_bic_shown:.2f}, AIC difference {d_aic:.2f} "
        f"(second order, {how}: tau {tau_txt} s, {p2} vs {fit.n_params} parameters)"
    )
    detail += (
        ": second order is decisively better, first order rejected"
        if not passed
        else ": first order suffices"
    )
    return Check(name, d_bic_shown, th.model_order_bic, passed, detail, {"delta_aic": d_aic})
