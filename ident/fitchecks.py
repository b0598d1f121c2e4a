"""fitchecks: the fits the checks make beside the first-order fit.

- :func:`fit_second_order`: the second-order model (two first-order modes, one mixing
  weight per time-constant group), the alternative the model-order check weighs the
  first-order fit against (:mod:`ident.checkorder`);
- :func:`least_squares_from`: bounded least squares from a start close to its
  optimum, e.g. a nested model's fit carried over (the symmetry and model-order
  refits of :mod:`ident.checkrefit` and :mod:`ident.checkorder`).

Both are importable from :mod:`ident.fit` as before.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from ident import covariance as covmod
from ident.errors import UsageError
from ident.experiment import Experiment
from ident.fitbounds import TAU_MIN as _TAU_MIN
from ident.fitresult import FitResult, _idx, _ro
from ident.response import Layout, simulate_experiment

__all__ = ["SECOND_ORDER_STARTS", "fit_second_order", "least_squares_from"]


#: Starting points ``(tau2 / tau1, c)`` of the second-order fit.
SECOND_ORDER_STARTS = ((0.2, 1.2), (0.2, 0.8), (0.05, 1.05), (3.0, 0.8))


def fit_second_order(
    ex: Experiment,
    first: FitResult | None = None,
    *,
    starts: Sequence[tuple[float, float]] = SECOND_ORDER_STARTS,
    max_nfev: int = 200,
) -> FitResult:
    """Fit a second-order model: two first-order modes with their own time constants.

    The output is ``c * m1 + (1 - c) * m2`` where ``m1`` and ``m2`` are first-order
    responses (:func:`ident.model.piecewise_response`) to the same command with time
    constants ``tau1`` and ``tau2``, one ``c`` per time-constant group. This is the
    general second-order transfer function with one zero; two lags in series are the
    case ``c = tau1 / (tau1 - tau2)``. It is the alternative the model-order check
    weighs the first-order model against.

    Parameters
    ----------
    ex : Experiment
        Velocity-like output only.
    first : FitResult, optional
        The first-order fit, the starting point.
    starts : sequence of (float, float), optional
        ``(tau2 / tau1, c)`` of each start from the first-order fit; the best is kept.
    max_nfev : int, optional
        Function evaluations allowed per start.

    Returns
    -------
    FitResult
        ``tau_s`` holds ``[tau1..., tau2...]``, ``gain`` the gains and ``mix`` the
        mixing weights ``c`` (parameters ``tau2_s[<group>]`` and ``mix[<group>]``);
        ``n_params``, ``sse``, ``aic`` and ``bic`` are comparable with the
        first-order fit's.
    """
    if ex.measured != "velocity":
        raise UsageError("second-order fits need a velocity-like output")
    if first is None:
        from ident.fit import fit_experiment

        first = fit_experiment(ex)
    lay = Layout(ex)
    nt, k = ex.n_tau, ex.k
    p1 = lay.p
    # theta = [first-order layout for mode 1 | tau2 (nt) | c (nt) | mode-2 initial states]
    n_init2 = 0 if (ex.offset and not ex.free_initial) else lay.n_init - (k if ex.offset else 0)
    p = p1 + 2 * nt + n_init2
    mask = np.isfinite(ex.y)
    n_obs = int(mask.sum())

    groups = _sample_group(ex)
    init2_cols = np.arange(n_init2) + lay.init.start + (k if ex.offset else 0)
    own2 = np.zeros(p1, dtype=bool)  # columns of mode 1 that mode 2 replaces
    own2[lay.tau] = True
    own2[init2_cols] = True
    cache: dict = {}

    def evaluate(theta: NDArray) -> tuple[NDArray, NDArray]:
        key = theta.tobytes()
        if key in cache:
            return cache[key]
        th1 = theta[:p1]
        th2 = th1.copy()
        th2[lay.tau] = theta[p1 : p1 + nt]
        th2[init2_cols] = theta[p1 + 2 * nt :]
        c = theta[p1 + nt : p1 + 2 * nt][groups][:, None]
        y1, J1 = simulate_experiment(ex, lay, th1, want_jac=True)
        y2, J2 = simulate_experiment(ex, lay, th2, want_jac=True)
        out = c * y1 + (1.0 - c) * y2
        J = np.zeros(out.shape + (p,))
        cc = c[..., None]
        J[..., :p1] = cc * J1 + (1.0 - cc) * J2 * ~own2
        J[..., p1 : p1 + nt] = (1.0 - cc) * J2[..., lay.tau]
        onehot = (groups[:, None] == np.arange(nt)[None, :]).astype(float)
        J[..., p1 + nt : p1 + 2 * nt] = (y1 - y2)[..., None] * onehot[:, None, :]
        J[..., p1 + 2 * nt :] = (1.0 - cc) * J2[..., init2_cols]
        cache.clear()
        cache[key] = (out, J)
        return out, J

    def model(theta: NDArray) -> NDArray:
        return evaluate(theta)[0]

    def fun(theta: NDArray) -> NDArray:
        return (model(theta) - ex.y)[mask]

    def jac(theta: NDArray) -> NDArray:
        return evaluate(theta)[1][mask]

    duration = float(np.ptp(ex.t)) or 1.0
    lower = np.full(p, -np.inf)
    upper = np.full(p, np.inf)
    for sl in (lay.tau, slice(p1, p1 + nt)):
        lower[sl], upper[sl] = _TAU_MIN, 1e3 * duration
    if lay.n_shift:
        lower[lay.shift] = ex.shift_bounds[:, 0]
        upper[lay.shift] = ex.shift_bounds[:, 1]
    theta1 = np.r_[first.tau_s, first.gain, first.shift_s, first.initial]
    init2 = theta1[lay.init.start + (k if ex.offset else 0) :][:n_init2]
    best = None
    for ratio, c in starts:
        theta0 = np.r_[theta1, first.tau_s * ratio, np.full(nt, c), init2]
        theta0 = np.clip(theta0, lower + 1e-9, upper - 1e-9)
        try:
            sol = optimize.least_squares(
                fun,
                theta0,
                jac=jac,
                bounds=(lower, upper),
                x_scale="jac",
                max_nfev=max_nfev,
                method="trf",
            )
        except (ValueError, np.linalg.LinAlgError, FloatingPointError):
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        return _failed(ex, p, n_obs, "second-order fit failed")
    theta = best.x
    yhat = model(theta)
    resid = ex.y - yhat
    r = resid[mask]
    sse = float(r @ r)
    sigma = math.sqrt(sse / max(n_obs - p, 1))
    cov = covmod.jacobian_covariance(best.jac, sigma)
    base = ex.parameter_names()
    names = (
        base
        + tuple(f"tau2_s[{ex.group_name('tau', g)}]" for g in range(nt))
        + tuple(f"mix[{ex.group_name('tau', g)}]" for g in range(nt))
        + tuple(
            n.replace("[", "_2[", 1)
            for n in base[lay.init.start + (k if ex.offset else 0) :][:n_init2]
        )
    )
    return FitResult(
        experiment=ex,
        x=_ro(theta),
        names=names,
        cov_array=_ro(cov),
        yhat=_ro(yhat),
        residuals=_ro(resid),
        sigma=sigma,
        sse=sse,
        n_obs=n_obs,
        n_params=p,
        success=bool(best.success),
        message=str(best.message),
        tau_index=_idx(lay.tau, slice(p1, p1 + nt)),
        gain_index=_idx(lay.gain),
        shift_index=_idx(lay.shift),
        initial_index=_idx(lay.init, slice(p1 + 2 * nt, p)),
        mix_index=_idx(slice(p1 + nt, p1 + 2 * nt)),
        nfev=int(best.nfev),
        order=2,
    )


def _sample_group(ex: Experiment) -> NDArray:
    """Time-constant group in force at each sample (per stretch, by change time)."""
    out = np.zeros(ex.t.size, dtype=int)
    for s in range(ex.n_stretch):
        iv = np.flatnonzero(ex.interval_stretch == s)
        samples = np.flatnonzero(ex.sample_stretch == s)
        j = np.searchsorted(ex.change_times[iv], ex.t[samples], side="right") - 1
        out[samples] = ex.tau_group[iv][np.clip(j, 0, iv.size - 1)]
    return out


def _failed(ex: Experiment, p: int, n_obs: int, message: str) -> FitResult:
    return FitResult(
        experiment=ex,
        x=_ro(np.zeros(0)),
        names=(),
        cov_array=_ro(np.zeros((0, 0))),
        yhat=_ro(np.full_like(ex.y, np.nan)),
        residuals=_ro(np.full_like(ex.y, np.nan)),
        sigma=math.nan,
        sse=math.inf,
        n_obs=n_obs,
        n_params=p,
        success=False,
        message=message,
        tau_index=(),
        gain_index=(),
        shift_index=(),
        initial_index=(),
        order=2,
    )


# --------------------------------------------------------------------------- refits


def least_squares_from(
    fun,
    jac,
    theta0: NDArray,
    lower: NDArray,
    upper: NDArray,
    *,
    max_nfev: int,
    xtol: float = 1e-10,
    ftol: float = 1e-12,
    unit: NDArray | None = None,
) -> optimize.OptimizeResult:
    """Bounded least squares started close to its optimum (a check's refit).

    ``scipy.optimize.least_squares`` (trust-region reflective, ``x_scale="jac"``, the
    analytic Jacobian) from ``theta0``, e.g. a nested model's fit carried over. It
    stops when a step lowers the cost by less than ``ftol`` of it or moves ``theta``
    by less than ``xtol`` of its norm, so a parameter the data barely inform does not
    keep it drifting; ``max_nfev`` caps the residual evaluations (the Jacobian
    evaluations, one per accepted step, come on top). With ``unit`` (e.g. each
    parameter's standard error at the start) the problem is solved in
    ``theta / unit``, so the step test counts a parameter in its own units: one the
    data barely inform (a huge unit) can move without holding the stop up, and a
    large, well-determined one (a position of kilometres) does not make the test
    coarse for the rest. The path is the same (``x_scale="jac"`` is invariant to it).

    Parameters
    ----------
    fun : callable
        ``fun(theta) -> residuals``, shape (m,).
    jac : callable
        ``jac(theta) -> J``, shape (m, p).
    theta0 : ndarray, shape (p,)
        Start (moved strictly inside the bounds).
    lower, upper : ndarray, shape (p,)
        Bounds (``-inf``/``inf``: none).
    max_nfev : int
        Most residual evaluations, the one at ``theta0`` included.
    xtol, ftol : float
        Relative step and cost-reduction tolerances.
    unit : ndarray, shape (p,), optional
        Positive, finite unit of each parameter for the step test (default: 1).

    Returns
    -------
    scipy.optimize.OptimizeResult
        As ``least_squares`` returns it (``x``, ``cost``, ``fun``, ``jac`` at ``x``,
        ``nfev``, ``njev``, ``status``: 0 when ``max_nfev`` stopped it), in
        ``theta``'s own units; on a
        numerical failure ``success=False``, ``x=theta0``, ``status=-1`` and the
        reason in ``message``.
    """
    theta0 = np.asarray(theta0, dtype=float)
    u = np.ones(theta0.size) if unit is None else np.asarray(unit, dtype=float)
    z0 = theta0 / u

    def theta_of(z: NDArray) -> NDArray:
        return theta0 if np.array_equal(z, z0) else z * u

    try:
        sol = optimize.least_squares(
            lambda z: fun(theta_of(z)),
            z0,
            jac=lambda z: jac(theta_of(z)) * u,
            bounds=(lower / u, upper / u),
            x_scale="jac",
            xtol=xtol,
            ftol=ftol,
            gtol=1e-15,
            max_nfev=max_nfev,
            method="trf",
        )
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
        return optimize.OptimizeResult(
            x=theta0,
            cost=math.inf,
            fun=None,
            jac=None,
            nfev=0,
            njev=0,
            status=-1,
            success=False,
            message=f"optimiser failed: {exc}",
        )
    sol.x, sol.jac = theta_of(sol.x), sol.jac / u
    return sol
