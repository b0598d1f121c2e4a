"""fit: least squares of the first-order model to the raw measured samples.

The fit is joint over every segment and every axis that share a configuration: one
time constant and one gain (VMAX, or a process gain) per configuration, an initial
state per continuous stretch of data, and optionally a command-to-response dead
time. The model is simulated over the whole piecewise-constant command sequence
(:func:`ident.model.piecewise_response`), so per-tick commands (orbit, approach) are
fitted as easily as single steps, and its forward sensitivities give the analytic
Jacobian.

Standard errors come from the Jacobian at the solution scaled by the residual
variance, ``cov = s^2 (J^T J)^-1`` with ``s^2 = SSE / (N - p)``. This is the
Cramér–Rao bound evaluated at the estimate; on the benchmark case its 95 %
intervals hold the truth 95 % of the time (see ``benchmarks/``). The inverse is taken
through the SVD of the column-scaled Jacobian (:mod:`ident.covariance`): a parameter
the data do not determine gets an infinite variance, never the zero of a
pseudo-inverse. Where the residuals are not white (the pooled Ljung--Box test over
the residual series rejects at level 0.002, the whiteness check's level) and the data
are noisy, the standard errors are widened by an autocorrelation-consistent estimate
(``stderr_method``): a delete-one-segment jackknife when there are at least five
segment blocks, else the Newey--West HAC sandwich; ``benchmarks/hac_coverage.py``
compares them (Newey--West under-covers on long, strongly correlated responses).

The result is a :class:`~ident.fitresult.FitResult` (named parameters, ``predict``,
``summary``); the model over an experiment is :mod:`ident.response`; the
identifiability decision for each time constant (a value, only a bound, or
nothing) is :func:`tau_estimate`. ``Experiment`` and ``FitResult`` are importable
from here as before.

scipy.optimize is imported here, in :mod:`ident.fitchecks` (the checks' fits) and in
:mod:`ident.fitbounds` (its root finder).
"""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from ident import covariance as covmod
from ident import stats as st
from ident.errors import UsageError
from ident.experiment import Experiment
from ident.fitbounds import TAU_MIN as _TAU_MIN
from ident.fitbounds import tau_estimate, tau_profile_bounds
from ident.fitresult import FitResult, _idx, _ro
from ident.fitstart import (  # noqa: F401 - the starting point; names kept importable here
    _grid_argmin,
    _grid_sse,
    _initial_guess,
    _linear_columns,
    _linear_solve,
)
from ident.response import Layout, model_output, simulate_experiment

__all__ = [
    "SECOND_ORDER_STARTS",
    "STDERR_METHODS",
    "Experiment",
    "FitResult",
    "block_bootstrap_covariance",
    "fit_experiment",
    "fit_second_order",
    "model_output",
    "fit_unless_worse",
    "least_squares_from",
    "refine_errors",
    "tau_estimate",
    "tau_profile_bounds",
]


#: ``stderr`` choices of :func:`fit_experiment`.
STDERR_METHODS = ("auto", "jacobian", "newey_west", "segment_jackknife")

#: Fewest segment blocks for the segment jackknife (below: Newey--West).
MIN_JACKKNIFE_BLOCKS = 5
#: Most blocks the jackknife refits (neighbouring segments are merged beyond).
MAX_JACKKNIFE_BLOCKS = 20


def fit_experiment(
    ex: Experiment,
    *,
    tau_bounds: tuple[float, float] | None = None,
    robust: bool = False,
    tau_grid: NDArray | None = None,
    stderr: str = "auto",
) -> FitResult:
    """Fit the first-order model to an :class:`Experiment` by least squares.

    Parameters
    ----------
    ex : Experiment
    tau_bounds : (float, float), optional
        Bounds on every time constant, s. Default: ``(1e-6, 1e3 * duration)``.
    robust : bool
        Use a soft-L1 loss (outlier-resistant) scaled by a first plain fit's sigma.
    tau_grid : ndarray, optional
        Time constants tried for the starting point, s.
    stderr : {"auto", "jacobian", "newey_west"}
        Covariance of the estimates: ``s^2 (J^T J)^-1`` (white residuals), the
        Newey--West HAC sandwich (correlated residuals), or ``auto`` (default): the
        sandwich when the residuals of noisy data fail the Ljung--Box test
        (:func:`ident.covariance.residual_whiteness`), else the plain one.

    Returns
    -------
    FitResult
        ``success=False`` with a message when the optimiser fails; never raises for
        numerical trouble. ``stderr_method`` says which covariance was used.
    """
    if stderr not in STDERR_METHODS:
        raise UsageError(f"stderr must be one of {', '.join(STDERR_METHODS)}, got {stderr!r}")
    # overflow on hostile data makes a non-finite fit, reported as success=False
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        return _fit_experiment(ex, tau_bounds, robust, tau_grid, stderr)


def fit_unless_worse(
    ex: Experiment, bic_above: float, guess: NDArray | None = None
) -> FitResult | None:
    """:func:`fit_experiment` (plain errors), or None once it cannot beat ``bic_above``.

    For choosing between models by BIC: the fit runs as :func:`fit_experiment` runs it
    (same start, same iterates), but stops as soon as its BIC is certain to stay
    above ``bic_above`` (:func:`_cannot_beat`). A fit that completes is exactly the
    one :func:`fit_experiment` gives.

    Parameters
    ----------
    ex : Experiment
    bic_above : float
        The BIC to beat (a competing model's).
    guess : ndarray, optional
        Time constants then dead times (s) near this model's minimum, e.g. from the
        competing model's fit: a few Gauss--Newton steps from there (the linear
        parameters solved exactly at it) may show :func:`_cannot_beat` before the
        grid start and the full fit are paid for (:func:`_screen`). When they do not,
        the fit runs as without it.

    Returns
    -------
    FitResult or None
        None when stopped: the model's BIC stays above ``bic_above``.
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        if guess is not None and _screen(ex, np.asarray(guess, dtype=float), bic_above):
            return None
        return _fit_experiment(ex, None, False, None, "jacobian", bic_above=bic_above)


#: Most Gauss--Newton steps :func:`_screen` takes before leaving the choice to the fit.
SCREEN_STEPS = 6


def _screen(ex: Experiment, guess: NDArray, bic_above: float) -> bool:
    """Whether Gauss--Newton steps from ``guess`` reach a point where :func:`_cannot_beat`.

    ``guess``: the time constants then the dead times. The linear parameters are
    solved exactly there (:func:`ident.fitstart.linear_solve`); each step is the
    Gauss--Newton step within the bounds, halved until it lowers the sum of squares.
    False (the full fit decides) once a point could beat ``bic_above``, after
    :data:`SCREEN_STEPS` steps, or on any numerical trouble.
    """
    lay = Layout(ex)
    if guess.size != lay.n_tau + lay.n_shift or not math.isfinite(bic_above):
        return False
    mask = np.isfinite(ex.y)
    n_obs = int(mask.sum())
    if n_obs <= lay.p:
        return False
    duration = float(np.ptp(ex.t)) if ex.t.size else 1.0
    lower, upper, span = _bounds(ex, lay, _TAU_MIN, max(1e3 * duration, 1.0))
    inner_lo, inner_hi = lower + 1e-9 * span, upper - 1e-9 * span
    tau = np.clip(guess[: lay.n_tau], inner_lo[lay.tau], inner_hi[lay.tau])
    shift = np.clip(guess[lay.n_tau :], inner_lo[lay.shift], inner_hi[lay.shift])
    theta, _ = _linear_solve(ex, lay, tau, shift, mask)

    every = bool(mask.all())  # no missing sample: views, no gathered copies

    def residuals(theta: NDArray) -> tuple[NDArray, NDArray]:
        yhat, J = simulate_experiment(ex, lay, theta, want_jac=True)
        if every:
            return (yhat - ex.y).ravel(), J.reshape(-1, J.shape[-1])
        return (yhat - ex.y)[mask], J[mask]

    f, J = residuals(theta)
    sse = float(f @ f)
    for _ in range(SCREEN_STEPS):
        if not (math.isfinite(sse) and sse > 0 and np.all(np.isfinite(J))):
            return False
        if st.bic(sse, n_obs, lay.p) <= bic_above:
            return False  # this model could win: the fit decides
        # one QR (R only: Q is never formed) for the decrement |Q^T f|^2 and the step
        # -R^-1 Q^T f, with Q^T f = R^-T J^T f
        r = np.linalg.qr(J, mode="r")
        try:
            qtf = np.linalg.solve(r.T, J.T @ f)
            if _cannot_beat(f, J, n_obs, lay.p, bic_above, d=float(qtf @ qtf)):
                return True
            step = -np.linalg.solve(r, qtf)
        except np.linalg.LinAlgError:  # a rank-deficient J: the full fit decides
            return False
        if not np.all(np.isfinite(step)):
            return False
        for _ in range(8):  # halve the step until it lowers the sum of squares
            trial = np.clip(theta + step, inner_lo, inner_hi)
            f_new, J_new = residuals(trial)
            sse_new = float(f_new @ f_new)
            if sse_new < sse:
                break
            step = 0.5 * step
        else:
            return False
        theta, f, J, sse = trial, f_new, J_new, sse_new
    return False


#: Tolerances of the fit (``ftol``, ``xtol``, ``gtol`` of ``least_squares``).
FIT_TOL = 1e-15
#: :func:`fit_unless_worse` stops only once a Gauss--Newton step would lower the sum
#: of squares by less than this fraction of it (the quadratic model holds), and
#: bounds the minimum by ten times that decrement below the current sum.
STOP_DECREMENT = 1e-4
#: Whether ``least_squares`` takes a ``callback`` (scipy >= 1.16); without it,
#: :func:`fit_unless_worse` always completes and no fit ends on :func:`_settled`.
_HAS_CALLBACK = "callback" in inspect.signature(optimize.least_squares).parameters


def _cannot_beat(
    f: NDArray, J: NDArray, n_obs: int, p: int, bic_above: float, d: float | None = None
) -> bool:
    """Whether a fit at residuals ``f`` (Jacobian ``J``) must end with a BIC above ``bic_above``.

    Near a minimum the sum of squares falls by at most about the Gauss--Newton
    decrement ``d = |Q^T f|^2`` (``Q`` an orthonormal basis of ``J``'s columns); the
    fit is given up when ``d`` is below ``STOP_DECREMENT`` of the sum and even
    ``sse - 10 d`` (and ``sse (1 - 1e-3)``) gives a BIC above ``bic_above``. ``d``
    is computed from ``J`` unless given.
    """
    sse = float(f @ f)
    if not (math.isfinite(sse) and sse > 0 and math.isfinite(bic_above)):
        return False
    if not st.bic(sse * (1.0 - 1e-3), n_obs, p) > bic_above:
        return False
    if not np.all(np.isfinite(J)):
        return False
    if d is None:
        d = _gn_decrement(f, J)  # |Q^T f|^2 = |R^-T J^T f|^2 (Q never formed)
    if not math.isfinite(d):
        return False
    floor = sse - 10.0 * d
    return d < STOP_DECREMENT * sse and floor > 0 and st.bic(floor, n_obs, p) > bic_above


#: The fit ends at an accepted step once that step lowered the cost by less than
#: this fraction of it and a Gauss--Newton step from there would lower the sum of
#: squares by less than :data:`SETTLED_DECREMENT` of it: below its rounding, so trf
#: would only try steps it rejects, shrinking its radius to ``xtol``. On the seed
#: and 3600-sample fleets this saved 13 % of the simulations and moved the reported
#: estimates by at most 5e-10 relative, their standard errors by 8e-10 (issue 10;
#: 1e-16 moved them by 9e-9, 1e-20 saved 2 %).
SETTLED = 1e-8
SETTLED_DECREMENT = 1e-18


def _gn_decrement(f: NDArray, J: NDArray) -> float:
    """``|Q^T f|^2`` (``Q`` an orthonormal basis of ``J``'s columns): what a
    Gauss--Newton step from residuals ``f`` would take off the sum of squares."""
    r = np.linalg.qr(J, mode="r")
    try:
        return float(np.sum(np.linalg.solve(r.T, J.T @ f) ** 2))
    except np.linalg.LinAlgError:  # a rank-deficient J: the orthonormal basis itself
        q = np.linalg.qr(J)[0]
        return float(np.sum((q.T @ f) ** 2))


def _settled(f: NDArray, J: NDArray) -> bool:
    """Whether no step from residuals ``f`` (Jacobian ``J``) can lower the sum of squares
    by more than its rounding (:data:`SETTLED_DECREMENT`)."""
    sse = float(f @ f)
    if not (math.isfinite(sse) and sse > 0 and np.all(np.isfinite(J))):
        return False
    d = _gn_decrement(f, J)
    return math.isfinite(d) and d < SETTLED_DECREMENT * sse


def _bounds(
    ex: Experiment, lay: Layout, lo_tau: float, hi_tau: float
) -> tuple[NDArray, NDArray, NDArray]:
    """The fit's bounds on every parameter: time constants in ``[lo_tau, hi_tau]`` s,
    dead times in the experiment's ``shift_bounds``, the rest free; and each bound
    pair's span (1 where a side is open), for stepping strictly inside them."""
    lower = np.full(lay.p, -np.inf)
    upper = np.full(lay.p, np.inf)
    lower[lay.tau], upper[lay.tau] = lo_tau, hi_tau
    if lay.n_shift:
        lower[lay.shift] = ex.shift_bounds[:, 0]
        upper[lay.shift] = ex.shift_bounds[:, 1]
    span = np.where(np.isfinite(upper - lower), upper - lower, 1.0)
    return lower, upper, span


def _fit_experiment(
    ex: Experiment,
    tau_bounds: tuple[float, float] | None,
    robust: bool,
    tau_grid: NDArray | None,
    stderr: str = "auto",
    *,
    bic_above: float | None = None,
) -> FitResult | None:
    lay = Layout(ex)
    mask = np.isfinite(ex.y)
    n_obs = int(mask.sum())
    duration = float(np.ptp(ex.t)) if ex.t.size else 1.0
    dt = float(np.median(np.diff(ex.t))) if ex.t.size > 1 else 1.0
    dt = dt if dt > 0 else duration / max(ex.t.size, 1)
    lo_tau, hi_tau = tau_bounds or (_TAU_MIN, max(1e3 * duration, 1.0))
    if tau_grid is None:
        tau_grid = np.geomspace(max(dt / 20, lo_tau), max(duration, 2 * dt), 40)
        tau_grid = tau_grid[(tau_grid >= lo_tau) & (tau_grid <= hi_tau)]
    theta0 = _initial_guess(ex, lay, mask, tau_grid)

    lower, upper, span = _bounds(ex, lay, lo_tau, hi_tau)
    theta0 = np.clip(theta0, lower, upper)
    # strictly inside the bounds for trf
    theta0 = np.where(theta0 <= lower, lower + 1e-9 * span, theta0)
    theta0 = np.where(theta0 >= upper, upper - 1e-9 * span, theta0)

    every = bool(mask.all())  # no missing sample: the residuals need no gathering
    # the Jacobian handed to the optimiser: without missing samples a view of the
    # simulated one (no copy), except for a robust loss, which scales it in place
    view = every and not robust

    def rows(J: NDArray) -> NDArray:
        return J.reshape(-1, J.shape[-1]) if view else J[mask]

    # the residuals come with their Jacobian (the same output, bit for bit, as
    # without it): an accepted step asks for the Jacobian where it has just
    # evaluated the residuals, so that Jacobian is never simulated twice
    trial: list = []  # the latest residual evaluation: (theta, yhat, J)

    def fun(theta: NDArray) -> NDArray:
        yhat, J = simulate_experiment(ex, lay, theta, want_jac=True)
        trial[:] = [theta.copy(), yhat, J]
        return (yhat - ex.y).ravel() if every else (yhat - ex.y)[mask]

    last: list = []  # the latest Jacobian evaluation: (theta, yhat, J)

    def jac(theta: NDArray) -> NDArray:
        if trial and np.array_equal(trial[0], theta):
            last[:] = trial
        else:
            yhat, J = simulate_experiment(ex, lay, theta, want_jac=True)
            last[:] = [theta.copy(), yhat, J]
        return rows(last[2])

    kwargs = dict(
        jac=jac,
        bounds=(lower, upper),
        x_scale="jac",
        xtol=FIT_TOL,
        ftol=FIT_TOL,
        gtol=FIT_TOL,
        max_nfev=500,
        method="trf",
    )
    stopped = converged = False
    prev_cost = [math.inf]
    first = dict(kwargs)
    if _HAS_CALLBACK:

        def callback(intermediate_result: optimize.OptimizeResult) -> None:
            # (scipy passes the OptimizeResult only to a parameter of this name)
            nonlocal stopped, converged
            x, f = intermediate_result.x, intermediate_result.fun
            cost, prev_cost[0] = float(intermediate_result.cost), prev_cost[0]
            if last and np.array_equal(last[0], x):
                if bic_above is not None:
                    stopped = _cannot_beat(f, rows(last[2]), n_obs, lay.p, bic_above)
                if not stopped and prev_cost[0] - cost <= SETTLED * prev_cost[0]:
                    converged = _settled(f, rows(last[2]))
            prev_cost[0] = cost
            if stopped or converged:
                raise StopIteration

        first["callback"] = callback
    try:
        sol = optimize.least_squares(fun, theta0, **first)
        if stopped:
            return None
        if converged:  # stopped by the callback at the minimum: the fit converged
            sol.success = True
            sol.message = "a Gauss-Newton step would lower the sum of squares by its rounding"
        if robust:
            r = sol.fun
            scale = st.robust_scale(r) or 1.0
            sol = optimize.least_squares(fun, sol.x, loss="soft_l1", f_scale=scale, **kwargs)
        theta = sol.x
        success = bool(sol.success)
        message = str(sol.message)
        nfev = int(sol.nfev)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
        theta, success, message, nfev = theta0, False, f"optimiser failed: {exc}", 0

    if last and np.array_equal(last[0], theta):  # the optimiser's last Jacobian
        yhat, J = last[1], last[2]
    else:
        yhat, J = simulate_experiment(ex, lay, theta, want_jac=True)
    return fit_result(ex, lay, theta, yhat, J, mask, n_obs, success, message, nfev, stderr)


def fit_result(
    ex: Experiment,
    lay,
    theta: NDArray,
    yhat: NDArray,
    J: NDArray,
    mask: NDArray,
    n_obs: int,
    success: bool,
    message: str,
    nfev: int,
    stderr: str,
    *,
    plain_inverse: NDArray | None = None,
) -> FitResult:
    """The FitResult at ``theta``: residuals, sigma and the chosen covariance.

    ``plain_inverse``: ``(J^T J)^-1`` where the caller already has it (a refit's,
    from its p x p normal matrix), used for the plain covariance in place of the
    SVD of ``J``; a widened covariance is chosen as without it.
    """
    resid = ex.y - yhat
    r = resid[mask]
    sse = float(r @ r)
    dof = max(n_obs - lay.p, 1)
    sigma = math.sqrt(sse / dof)
    cov, method, bandwidth = _choose_covariance(ex, J[mask], r, mask, sigma, stderr, plain_inverse)
    if not (np.all(np.isfinite(theta)) and math.isfinite(sse)):
        success, message = False, "non-finite parameters or residuals"
    return FitResult(
        experiment=ex,
        x=_ro(theta),
        names=ex.parameter_names(),
        cov_array=_ro(cov),
        yhat=_ro(yhat),
        residuals=_ro(resid),
        sigma=sigma,
        sse=sse,
        n_obs=n_obs,
        n_params=lay.p,
        success=success,
        message=message,
        tau_index=_idx(lay.tau),
        gain_index=_idx(lay.gain),
        shift_index=_idx(lay.shift),
        initial_index=_idx(lay.init),
        nfev=nfev,
        stderr_method=method,
        hac_bandwidth=bandwidth,
    )


def refine_errors(res: FitResult, stderr: str = "auto") -> FitResult:
    """``res`` with its covariance chosen by ``stderr`` (the estimates kept).

    The covariance :func:`fit_experiment` would give at the same solution, without
    refitting: the fitter's choice of timing model fits each candidate with plain
    errors and widens only the winner's.

    Parameters
    ----------
    res : FitResult
        A first-order fit from :func:`fit_experiment`.
    stderr : {"auto", "jacobian", "newey_west", "segment_jackknife"}

    Returns
    -------
    FitResult
        ``res`` itself when the choice is the plain covariance it already holds.
    """
    if stderr not in STDERR_METHODS:
        raise UsageError(f"stderr must be one of {', '.join(STDERR_METHODS)}, got {stderr!r}")
    ex = res.experiment
    mask = np.isfinite(ex.y)
    r = np.asarray(res.residuals)[mask]
    if res.stderr_method == "jacobian" and _widening(ex, r, mask, res.sigma, stderr) is None:
        return res  # the plain covariance it holds (no Jacobian needed to decide)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        lay = Layout(ex)
        _, J = simulate_experiment(ex, lay, np.array(res.x, dtype=float), want_jac=True)
        cov, method, bandwidth = _choose_covariance(ex, J[mask], r, mask, res.sigma, stderr)
    return dataclasses.replace(
        res, cov_array=_ro(cov), stderr_method=method, hac_bandwidth=bandwidth
    )


def _series_groups(ex: Experiment, mask: NDArray) -> list[NDArray]:
    """Rows of ``r[mask]`` of each residual series (one axis of one stretch)."""
    k = ex.y.shape[1]
    series = ex.sample_stretch[:, None] * k + np.arange(k)[None, :]
    return covmod.residual_series(series, mask)


def _widening(
    ex: Experiment, r: NDArray, mask: NDArray, sigma: float, stderr: str
) -> list[NDArray] | None:
    """The residual series when ``stderr`` asks for a widened covariance, else None.

    Widened: ``newey_west`` or ``segment_jackknife`` asked for, or ``auto`` and the
    residuals fail the Ljung--Box test; never for noise-free data.
    """
    if stderr == "jacobian" or st.is_noise_free(sigma, ex.y[mask]):
        return None
    groups = _series_groups(ex, mask)
    if stderr != "auto" or covmod.residual_whiteness(r, groups)[2]:
        return groups
    return None


def _choose_covariance(
    ex: Experiment,
    J: NDArray,
    r: NDArray,
    mask: NDArray,
    sigma: float,
    stderr: str,
    plain_inverse: NDArray | None = None,
) -> tuple[NDArray, str, float | None]:
    """``(cov, stderr_method, bandwidth)`` per the ``stderr`` choice (the plain one
    ``sigma^2 plain_inverse`` when that is given and ``sigma`` finite)."""
    groups = _widening(ex, r, mask, sigma, stderr)
    if groups is not None:
        cov, bw = covmod.newey_west_covariance(J, r, groups)
        blocks = segment_blocks(ex)
        n_blocks = int(np.unique(blocks[np.any(mask, axis=1)]).size)
        if stderr == "segment_jackknife" or (stderr == "auto" and n_blocks >= MIN_JACKKNIFE_BLOCKS):
            jk = _segment_jackknife(ex, blocks, cov)
            if jk is not None:
                return jk, "segment_jackknife", None
        return cov, "newey_west", bw
    if plain_inverse is not None and math.isfinite(sigma):
        return plain_inverse * sigma**2, "jacobian", None
    return _covariance(J, sigma), "jacobian", None


def segment_blocks(ex: Experiment, max_blocks: int = MAX_JACKKNIFE_BLOCKS) -> NDArray:
    """Block of every sample for the segment jackknife: its command interval.

    Samples are numbered by the command interval in force (within their stretch, in
    time order); neighbouring intervals are merged into at most ``max_blocks``
    contiguous blocks of about equal sample counts (a per-tick command would
    otherwise make one block per tick).
    """
    n = ex.t.size
    key = np.zeros(n, dtype=float)
    for s in range(ex.n_stretch):
        iv = np.flatnonzero(ex.interval_stretch == s)
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size == 0:
            continue
        j = np.searchsorted(ex.change_times[iv], ex.t[samples], side="right") - 1
        key[samples] = s * (ex.change_times.size + 1) + np.clip(j, 0, None)
    _, seg_id = np.unique(key, return_inverse=True)
    n_seg = int(seg_id.max(initial=-1)) + 1
    if n_seg <= max_blocks:
        return seg_id
    # merge whole intervals into max_blocks groups by cumulative sample count
    counts = np.bincount(seg_id, minlength=n_seg)
    edges = np.cumsum(counts) / max(n, 1)
    group_of_seg = np.minimum((edges * max_blocks - 1e-9).astype(int), max_blocks - 1)
    return group_of_seg[seg_id]


def _segment_jackknife(ex: Experiment, blocks: NDArray, fallback: NDArray) -> NDArray | None:
    """Delete-one-block jackknife covariance over the segment blocks (None: too few).

    ``(m - 1) / m sum_j (theta_(j) - mean)(theta_(j) - mean)^T`` over the ``m`` refits
    that each leave one block's samples out (Kunsch 1989's block jackknife with the
    command segments as blocks). A parameter that some refit cannot determine (an
    initial state whose only samples were left out) keeps its row of ``fallback``.
    """
    ids = np.unique(blocks)
    if ids.size < 2:
        return None
    draws, ok = [], np.ones(fallback.shape[0], bool)
    for j in ids:
        y = np.array(ex.y, dtype=float)
        y[blocks == j] = np.nan
        if not np.any(np.isfinite(y)):
            return None
        fj = _fit_experiment(dataclasses.replace(ex, y=y), None, False, None, "jacobian")
        if not (fj.success and np.all(np.isfinite(fj.x))):
            return None
        ok &= np.isfinite(np.diag(fj.cov_array))
        draws.append(np.array(fj.x))
    th = np.array(draws)
    m = th.shape[0]
    d = th - th.mean(axis=0)
    cov = (m - 1) / m * (d.T @ d)
    bad = ~ok | ~np.isfinite(np.diag(fallback))
    cov[bad, :] = 0.0
    cov[:, bad] = 0.0
    cov[np.flatnonzero(bad), np.flatnonzero(bad)] = np.diag(fallback)[bad]
    return cov


def _covariance(J: NDArray, sigma: float) -> NDArray:
    """``sigma^2 (J^T J)^-1`` with infinite variance where the data determine nothing.

    See :func:`ident.covariance.jacobian_covariance` (non-finite entries are checked
    first: LAPACK's SVD can loop on them).
    """
    return covmod.jacobian_covariance(J, sigma)


def block_bootstrap_covariance(
    ex: Experiment,
    res: FitResult,
    *,
    n_boot: int = 200,
    block_len: int | None = None,
    seed: int = 0,
) -> NDArray:
    """Moving-block bootstrap covariance of a first-order fit's parameters.

    Each replicate adds to the fitted output residuals resampled in blocks of
    ``block_len`` consecutive samples within each residual series (one axis of one
    stretch, so blocks never cross a segment boundary where the state restarts) and
    refits from the estimate; the covariance of the replicates' parameters is the
    estimate. Cost: ``n_boot`` fits.

    Parameters
    ----------
    ex : Experiment
    res : FitResult
        The fit of ``ex``.
    n_boot : int
        Replicates.
    block_len : int, optional
        Block length, samples (default ``max(1, round(n^(1/3)))`` per series, the
        rate-optimal order for variance estimation, Hall, Horowitz and Jing 1995).
    seed : int
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    ndarray, shape (p, p)
    """
    rng = np.random.default_rng(seed)
    mask = np.isfinite(ex.y)
    groups = _series_groups(ex, mask)
    r = res.residuals[mask]
    base = res.yhat[mask]
    draws = []
    tau_grid = np.unique(res.tau_s[np.isfinite(res.tau_s)])
    for _ in range(n_boot):
        rb = np.empty_like(r)
        for g in groups:
            n = g.size
            b = block_len or max(1, int(round(n ** (1.0 / 3.0))))
            b = min(b, n)
            starts = rng.integers(0, n - b + 1, size=-(-n // b))
            idx = (starts[:, None] + np.arange(b)[None, :]).ravel()[:n]
            rb[g] = r[g][idx]
        y = np.array(ex.y, dtype=float)
        y[mask] = base + rb
        exb = dataclasses.replace(ex, y=y)
        fb = fit_experiment(exb, tau_grid=tau_grid if tau_grid.size else None, stderr="jacobian")
        if fb.success and np.all(np.isfinite(fb.x)):
            draws.append(np.array(fb.x))
    p = res.x.size
    if len(draws) < 2:
        return np.full((p, p), np.nan)
    return np.cov(np.array(draws), rowvar=False).reshape(p, p)


# the checks' fits (the second-order model, refits from a start), importable from here
from ident.fitchecks import (  # noqa: E402
    SECOND_ORDER_STARTS,
    fit_second_order,
    least_squares_from,
)
