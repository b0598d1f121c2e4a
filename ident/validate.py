"""validate: check an identification against the first-order model (docs/checks.md).

Every entity faces the same eight checks; each gives a :class:`Check` with a value, a
threshold and a verdict (``passed`` True, False, or None where the check does not
apply, with the reason in ``detail``):

``fit_percent``
    MATLAB's fit, ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``, overall (per segment in
    the detail) and the residual RMS in the data's units.
``whiteness``
    Ljung--Box ``Q = N (N + 2) sum_k r_k^2 / (N - k)`` over lags 1..25 of the residuals
    of each axis that moves, summed over the axes, against chi-square with
    ``25 * axes`` degrees of freedom.
``model_order``
    First order against second order (two time constants per configuration,
    :func:`ident.fit.fit_second_order`, which includes two lags in series) by BIC, AIC
    in the detail; a decisively better second order (``BIC_1 - BIC_2 > 10``) rejects
    the first-order model. The second-order fit is screened: one start seeded from
    the first-order fit, a few evaluations; the full multi-start fit runs only when
    the screen lands within 20 of the threshold (``_check_model_order``; docs/checks.md, "How the refits are made").
``symmetry``
    tau from accelerating intervals against tau from decelerating ones (a refit with
    separate time constants, z-test with their covariance), and tau from each moving
    axis alone (a refit per axis; one chi-square homogeneity test per configuration,
    reported as the equivalent two-sided z).
``module_mass_consistency``
    The two mass estimates of a propulsion-module segment -- from the time constants
    and from the terminal speeds -- agree, i.e. ``tau_mod / tau_base = (M + M_mod) / M``
    with ``M`` from the speeds.
``declared_attributes``
    Fitted tau, VMAX (every configuration), inertia modifier and mass against the
    ``/ship/attributes`` declaration and/or an expected catalogue entry.
``integration_scheme``
    On tick-based traces: the exact-exponential tick update against forward Euler,
    named ``exact``, ``euler`` or ``unknown``. On velocity samples at ticks both are
    geometric sequences (Euler with tau is exact with ``-dt / ln(1 - dt/tau)``), so
    the evidence is the positions where the log has them (the measured increments
    against ``u dt - (u - v)(1 - k) tau`` and ``v dt``), else the declared tau
    (``k = exp(-dt/tau)`` against ``1 - dt/tau``, against the fitted ``k``).
``align_time``
    ``ln 4 * tau`` and the whole-tick align time; where a segment starts from rest at
    full speed, the data must reach 75 % of VMAX where the fitted model does.

Thresholds and false alarms
---------------------------
An entity faces all the checks at once, and several checks make more than one
comparison, so each comparison's level is set so that good data fails *any* check at
most 2 % of the time (``benchmarks/false_alarms.py`` measures it over simulated
fleets). Every comparison of two estimates is a z-test on their standard errors,
``|a - b| / sqrt(se_a^2 + se_b^2 - 2 cov_ab)`` against :attr:`Thresholds.z_max`
(3.5: two-sided 4.7e-4 per comparison, about 0.5 % over the ~10 comparisons of a
typical entity), with a relative floor (:attr:`Thresholds.rel_floor`, 1e-6 of the
compared values) in the denominator so that noise-free data, whose standard errors
vanish, are not failed by float rounding. The whiteness test runs at level 0.2 %.
Measured over 2 x 200 simulated ships (seeds 0 and 1 of the benchmark: every seed
hull, exact ticks or a 2 Hz client, noise up to 3 % of VMAX, afterburner or
microwarpdrive): 1 of 200 each time, 0.5 %.
The BIC margin of 10 ("very strong evidence" on Kass and Raftery's scale) makes the
model-order test's false-alarm rate far below that: for nested models with ``q``
extra parameters it needs a likelihood-ratio statistic above ``10 + q ln N``.

The per-lag bounds ``±2.58 / sqrt(N)`` (:func:`residual_acf`) are for the
autocorrelation figure only: used as a pass/fail rule over 25 lags they would fail
22 % of good traces.

Where things are
----------------
:mod:`ident.thresholds` holds the thresholds and their TOML configuration,
:mod:`ident.checkreport` the result objects and their output formats (text, JSON,
pandas, JUnit XML), :mod:`ident.checkmodel` the fitted model as the checks use it,
:mod:`ident.checkrefit` the refits that start at the fit, :mod:`ident.checkorder` the
model-order screen,
:mod:`ident.shipchecks` the ship-only checks, and this module the model checks and
the entry points :func:`check`, :func:`validate_identification` and
:func:`validate_entity`; every public name is importable from here. The statistics
(Ljung--Box, information criteria, the noise floor) are :mod:`ident.stats`'.

Examples
--------
>>> from ident.validate import load_thresholds, validate_identification  # doctest: +SKIP
>>> report = validate_identification(ident.identify("flight.mcap"))     # doctest: +SKIP
>>> print(report.summary()); report.passed                                # doctest: +SKIP
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ident import checkorder as co
from ident import checkrefit as cr
from ident import stats as st
from ident.checkmodel import (  # noqa: F401  (re-exported for tests and reports)
    _column_mean,
    _config_group,
    _moving_axes,
    _stretch_response,
)
from ident.checkreport import Check, EntityValidation, FileValidation, ValidationReport
from ident.errors import InternalError
from ident.fit import Experiment, FitResult
from ident.shipchecks import (  # noqa: F401
    _check_align,
    _check_declared,
    _check_module_mass,
    _check_scheme,
    _check_symmetry,
    _rounding_tol,
)
from ident.thresholds import CHECK_NAMES, Thresholds, _coerce, load_thresholds

__all__ = [
    "CHECK_NAMES",
    "Check",
    "EntityValidation",
    "FileValidation",
    "Thresholds",
    "ValidationReport",
    "check",
    "entity_checks",
    "fit_percent",
    "load_thresholds",
    "residual_acf",
    "validate_entity",
    "validate_identification",
]

#: Checks that only make sense for a ship (not for a first-order-plus-dead-time table).
_SHIP_ONLY = (
    "symmetry",
    "module_mass_consistency",
    "declared_attributes",
    "integration_scheme",
    "align_time",
)

#: Per-lag bound of the residual autocorrelation figure (99 %).
_ACF_BOUND_Z = 2.58


# --------------------------------------------------------------------------- checks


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


# --------------------------------------------------------------------------- entry points


def validate_entity(
    entity_result,
    thresholds: Thresholds | None = None,
    expected_ship=None,
    *,
    states=None,
    catalogue_miss: str | None = None,
) -> EntityValidation:
    """Run every check of :data:`CHECK_NAMES` on one identified entity.

    Parameters
    ----------
    entity_result : ident.results.EntityResult
        An entity from :func:`ident.pipeline.identify_entity` or :func:`identify`.
    thresholds : Thresholds, optional
        Default: :class:`Thresholds()`.
    expected_ship : ident.ships.Ship, optional
        A catalogue entry to check the fit against (besides the declared attributes).
    states : DataFrame, optional
        The entity's raw state table (``t_s, x, y, z``), for the positions the
        integration-scheme check uses on velocity fits; by default
        ``entity_result.states`` when the result carries it.
    catalogue_miss : str, optional
        Why the entity could not be matched to the expected catalogue (fails
        ``declared_attributes`` with that detail).

    Returns
    -------
    EntityValidation

    Raises
    ------
    InternalError
        A check raised an exception: a bug in ident, not a verdict on the data
        (``ident check`` exits 3).
    """
    th = thresholds or Thresholds()
    er = entity_result
    ex, fit = getattr(er, "experiment", None), getattr(er, "fit", None)
    if ex is None or fit is None:
        why = "; ".join(getattr(er, "notes", ()) or ()) or "no fit"
        checks = [Check("fit_percent", None, th.fit_percent_min, False, f"not fitted: {why}")]
        checks += [Check(n, None, None, None, "not fitted") for n in CHECK_NAMES[1:]]
        return EntityValidation(er.entity, False, tuple(checks))
    ship = getattr(er, "kind", "ship") == "ship"
    # the fit's output and Jacobian at its optimum, where the refits start
    shared = cr.FitModel(ex, fit, split=ship)
    runs = [
        ("fit_percent", lambda: _check_fit_percent(er, ex, fit, th)),
        ("whiteness", lambda: _check_whiteness(er, ex, fit, th)),
        ("model_order", lambda: _check_model_order(er, ex, fit, th, shared)),
    ]
    if ship:
        runs += [
            ("symmetry", lambda: _check_symmetry(er, ex, fit, th, shared)),
            ("module_mass_consistency", lambda: _check_module_mass(er, ex, fit, th)),
            (
                "declared_attributes",
                lambda: _check_declared(er, ex, fit, th, expected_ship, catalogue_miss),
            ),
            (
                "integration_scheme",
                lambda: _check_scheme(er, ex, fit, th, expected_ship, states),
            ),
            ("align_time", lambda: _check_align(er, ex, fit, th, expected_ship)),
        ]
    else:
        runs += [
            (n, lambda n=n: Check(n, None, None, None, f"ship-only check ({er.kind} data)"))
            for n in _SHIP_ONLY
        ]
    checks = []
    for name, run in runs:
        try:
            checks.append(run())
        except Exception as exc:  # a bug in ident, not a verdict on the data
            raise InternalError(
                f"entity {er.entity!r}: check {name} crashed ({type(exc).__name__}: {exc}); "
                "this is a bug in ident, please report it"
            ) from exc
    passed = all(c.passed is not False for c in checks)
    return EntityValidation(er.entity, passed, tuple(checks))


def validate_identification(
    identification,
    thresholds: Thresholds | None = None,
    expect=None,
    *,
    jobs: int | None = 1,
    client=None,
) -> ValidationReport:
    """Validate every entity of every file of an identification.

    Parameters
    ----------
    identification : ident.results.Identification
    thresholds : Thresholds, optional
        Default :class:`Thresholds()` (use :func:`load_thresholds` for the
        project's configuration).
    expect : sequence of ident.ships.Ship, optional
        An expected catalogue (``--expect``): each ship entity is matched by its
        declared ``type_name`` (case-insensitive) and checked against that entry; an
        entity without a type name, or with one the catalogue lacks, fails
        ``declared_attributes``.
    jobs : int or None
        Worker processes over the entities (:mod:`ident.parallel`); ``None``: the
        machine's cores; ``1``: in this process. The report is the same.
    client : distributed.Client, optional
        Run the checks as tasks on a Dask cluster (:mod:`ident.distributed`)
        instead; ``jobs`` is then unused. The report is the same.

    Returns
    -------
    ValidationReport
        ``passed`` when no check of any entity failed.
    """
    th = thresholds or Thresholds()
    catalogue = catalogue_index(expect)
    from ident.parallel import run_each

    items = []
    for f in identification.files:
        for er in f.entities:
            ship, miss = expected_ship(er, catalogue)
            items.append((er, th, ship, None, miss))
    if client is not None:
        from ident.distributed import run_each_on

        done = iter(run_each_on(client, _validate_job, items))
    else:
        done = iter(run_each(_validate_job, items, jobs=jobs))
    files = [
        FileValidation(f.path, tuple(next(done) for _ in f.entities)) for f in identification.files
    ]
    return ValidationReport(tuple(files), th)


def catalogue_index(expect) -> dict | None:
    """An expected catalogue (``--expect``) by case-folded ship name; None without one."""
    if expect is None:
        return None
    return {str(s.name).strip().casefold(): s for s in expect}


def expected_ship(er, catalogue: dict | None):
    """``(ship, miss)``: the catalogue entry matching the entity's declared type name,
    or None and why none matches (None, None without a catalogue)."""
    ship, miss = None, None
    if catalogue is not None and getattr(er, "kind", "ship") == "ship":
        type_name = (getattr(er, "attributes", {}) or {}).get("type_name")
        if not type_name:
            miss = "no type_name declared: cannot match the expected catalogue"
        else:
            ship = catalogue.get(str(type_name).strip().casefold())
            if ship is None:
                miss = f"type_name {type_name!r} is not in the expected catalogue"
    return ship, miss


def _validate_job(er, th, ship, states, miss) -> EntityValidation:
    """:func:`validate_entity` with positional arguments (for :mod:`ident.parallel`)."""
    return validate_entity(er, th, ship, states=states, catalogue_miss=miss)


def entity_checks(report: ValidationReport, entity: str, path: str | None = None):
    """The already-computed checks of one entity of ``report`` (nothing is re-run).

    Parameters
    ----------
    report : ValidationReport
        What :func:`check` or :func:`validate_identification` returned.
    entity : str
        The entity's name.
    path : str, optional
        Its file, where several files of the report hold an entity of that name.

    Returns
    -------
    EntityValidation

    Raises
    ------
    KeyError
        The report has no such entity (or several, without ``path``).
    """
    return report.entity(entity, path)


def check(
    source,
    thresholds: Thresholds | Mapping[str, float] | None = None,
    *,
    expect=None,
    config: str | os.PathLike | None = None,
    client=None,
    **identify_kwargs: Any,
) -> ValidationReport:
    """Validate logs or an identification against the first-order model (``ident check``).

    Parameters
    ----------
    source : path, sequence of paths, Identification or EntityResult
        MCAP logs or tables to identify first (with ``identify_kwargs``), or a
        result of :func:`ident.identify` / :func:`ident.pipeline.identify_entity`.
    thresholds : Thresholds or mapping, optional
        The thresholds, or ``{name: value}`` overriding the defaults (or the
        ``config`` file's values). Default: :class:`Thresholds()`, or ``config``.
    expect : sequence of ident.ships.Ship, or path, optional
        Expected ships by ``type_name`` (a list of ships, or a catalogue CSV), as
        ``--expect``.
    config : path, optional
        A TOML file with the thresholds (``pyproject.toml`` with
        ``[tool.ident.check]``, or plain ``name = value`` lines).
    client : distributed.Client or str, optional
        Fit (when ``source`` is paths) and check on a Dask cluster, as
        :func:`ident.identify`'s ``client``. The report is the same.
    **identify_kwargs
        Passed to :func:`ident.pipeline.identify` when ``source`` is a path
        (``entity``, ``timing``, ``time``/``input``/``output`` for tables, ...).

    Returns
    -------
    ValidationReport
        Immutable: ``passed``, ``summary()``, ``to_frame()`` (one row per entity and
        check: value, threshold, passed, detail), ``to_dict()``, ``to_junit()``, and
        ``entity(name)`` for one entity's checks.

    Raises
    ------
    IdentError
        Bad input (an unreadable log, an unknown threshold, ...), with a one-line
        message.
    InternalError
        A check crashed: a bug in ident.
    TypeError
        ``source`` or ``thresholds`` of the wrong type.

    Examples
    --------
    >>> result = check("logs/rifter_ab.mcap", {"z_max": 4.0})   # doctest: +SKIP
    >>> result.passed, result.to_frame().loc[(slice(None), "rifter-1", "whiteness"), "value"]
    ... # doctest: +SKIP
    """
    th = _thresholds_from(thresholds, config)
    if client is None:
        return _check(source, th, expect, None, identify_kwargs)
    from ident.distributed import resolve_client

    client, owned = resolve_client(client)
    try:
        return _check(source, th, expect, client, identify_kwargs)
    finally:
        if owned:
            client.close()


def _check(source, th, expect, client, identify_kwargs) -> ValidationReport:
    from ident.results import EntityResult, FileResult, Identification

    if identify_kwargs and isinstance(source, (Identification, FileResult, EntityResult)):
        raise TypeError(f"unexpected arguments for a result: {', '.join(identify_kwargs)}")
    if isinstance(source, Identification):
        ident_result = source
    elif isinstance(source, FileResult):  # e.g. what identify_table returned
        ident_result = Identification((source,))
    elif isinstance(source, EntityResult):
        ident_result = Identification((FileResult("", (source,)),))
    elif isinstance(source, (str, os.PathLike)) or (
        isinstance(source, Sequence)
        and source
        and all(isinstance(p, (str, os.PathLike)) for p in source)
    ):
        if client is not None:  # fit and check in one task per entity
            from ident.distributed import check_paths_on

            if isinstance(expect, (str, os.PathLike)):
                from ident import ships

                expect = ships.load_catalogue(expect)
            return check_paths_on(client, source, th, expect, **identify_kwargs)[1]
        from ident.pipeline import _identify

        if isinstance(expect, (str, os.PathLike)):
            from ident import ships

            expect = ships.load_catalogue(expect)
        return _identify(source, check=(th, expect), **identify_kwargs)[1]
    else:
        raise TypeError(
            "check() takes a path, a sequence of paths, an Identification or an "
            f"EntityResult, not {type(source).__name__}"
        )
    if isinstance(expect, (str, os.PathLike)):
        from ident import ships

        expect = ships.load_catalogue(expect)
    return validate_identification(ident_result, th, expect=expect, client=client)


def _thresholds_from(thresholds, config) -> Thresholds:
    if isinstance(thresholds, Thresholds):
        if config is not None:
            raise TypeError("give thresholds as a Thresholds or a config file, not both")
        return thresholds
    if thresholds is not None and not isinstance(thresholds, Mapping):
        raise TypeError(
            f"thresholds must be a Thresholds or a mapping, not {type(thresholds).__name__}"
        )
    base = load_thresholds(config) if config is not None else Thresholds()
    if not thresholds:
        return base
    values = base.to_dict()
    for name, value in thresholds.items():
        values[str(name).strip().replace("-", "_")] = _coerce(
            str(name), value, "check(thresholds=...)"
        )
    return Thresholds(**values)
