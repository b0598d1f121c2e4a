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
Cramér–Rao bound evaluated at the estimate; on the SPEC's benchmark case its 95 %
intervals hold the truth 95 % of the time (see ``benchmarks/``).

scipy.optimize is imported here and nowhere else.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import optimize, stats

from ident.model import piecewise_response

__all__ = [
    "Experiment",
    "FitResult",
    "fit_experiment",
    "fit_second_order",
    "model_output",
    "tau_profile_bounds",
]

_TAU_MIN = 1e-6


@dataclass(frozen=True, slots=True)
class Experiment:
    """A piecewise-constant experiment, ready to fit.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times, s, sorted within each stretch.
    y : ndarray, shape (n, k)
        Measured output: velocity (m/s) or position (m) per axis, or a process output.
    measured : {"velocity", "position"}
        What ``y`` is. Position fits carry an initial position per stretch.
    sample_stretch : ndarray of int, shape (n,)
        Stretch (continuous run of data with its own initial state) of each sample.
    change_times : ndarray, shape (m,)
        Nominal times the command changes, s (before any dead time). The first
        interval of each stretch starts at the stretch's first sample.
    interval_stretch : ndarray of int, shape (m,)
        Stretch of each interval; intervals of one stretch are contiguous.
    w : ndarray, shape (m, k)
        Command per interval without its gain (fraction times unit direction for a
        ship; input minus its initial value for a process).
    tau_group, gain_group : ndarray of int, shape (m,)
        Which time constant and which gain each interval uses.
    shift_group : ndarray of int, shape (m,)
        Which dead-time parameter shifts each interval's start (-1: none).
    shift_bounds : ndarray, shape (n_shift, 2)
        Bounds of each dead-time parameter, s.
    offset : bool
        If true, ``y = offset + state`` and the command is relative to the offset (a
        process gain around an operating point).
    free_initial : bool
        With ``offset``: the state's initial value is free too (a process not at rest
        when the log starts); otherwise it starts at zero. Without ``offset`` the
        initial state of each stretch is always free.
    """

    t: NDArray
    y: NDArray
    measured: str
    sample_stretch: NDArray
    change_times: NDArray
    interval_stretch: NDArray
    w: NDArray
    tau_group: NDArray
    gain_group: NDArray
    shift_group: NDArray
    shift_bounds: NDArray = field(default_factory=lambda: np.zeros((0, 2)))
    offset: bool = False
    free_initial: bool = False

    @property
    def n_tau(self) -> int:
        return int(self.tau_group.max()) + 1 if self.tau_group.size else 0

    @property
    def n_gain(self) -> int:
        return int(self.gain_group.max()) + 1 if self.gain_group.size else 0

    @property
    def n_shift(self) -> int:
        return int(self.shift_bounds.shape[0])

    @property
    def n_stretch(self) -> int:
        return int(self.interval_stretch.max()) + 1 if self.interval_stretch.size else 0

    @property
    def k(self) -> int:
        return int(self.y.shape[1])


@dataclass(frozen=True, slots=True)
class FitResult:
    """Outcome of one least-squares fit (a failed fit is data, not an exception).

    Attributes
    ----------
    tau_s, tau_stderr : ndarray, shape (n_tau,)
        Time constants and their standard errors, s.
    gain, gain_stderr : ndarray, shape (n_gain,)
        Gains (VMAX in m/s for a ship) and standard errors.
    shift_s, shift_stderr : ndarray, shape (n_shift,)
        Dead times, s.
    initial : ndarray
        Initial states (and offsets), in the data's units.
    yhat, residuals : ndarray, shape (n, k)
        Model output and ``y - yhat`` at the samples.
    sigma : float
        Residual standard deviation, ``sqrt(SSE / (N - p))``.
    n_obs, n_params : int
        Number of scalar residuals used and of free parameters.
    success : bool
    message : str
    cov : ndarray, shape (p, p)
        Parameter covariance (order: taus, gains, shifts, initial).
    """

    tau_s: NDArray
    tau_stderr: NDArray
    gain: NDArray
    gain_stderr: NDArray
    shift_s: NDArray
    shift_stderr: NDArray
    initial: NDArray
    yhat: NDArray
    residuals: NDArray
    sigma: float
    sse: float
    n_obs: int
    n_params: int
    success: bool
    message: str
    cov: NDArray
    nfev: int = 0

    @property
    def aic(self) -> float:
        """Akaike information criterion of the Gaussian likelihood."""
        n = self.n_obs
        return n * math.log(max(self.sse, 1e-300) / n) + 2 * self.n_params

    @property
    def bic(self) -> float:
        """Bayesian information criterion of the Gaussian likelihood."""
        n = self.n_obs
        return n * math.log(max(self.sse, 1e-300) / n) + self.n_params * math.log(n)


# --------------------------------------------------------------------------- the model


class _Layout:
    """Parameter vector layout: [tau..., gain..., shift..., initial...]."""

    def __init__(self, ex: Experiment) -> None:
        self.n_tau, self.n_gain, self.n_shift = ex.n_tau, ex.n_gain, ex.n_shift
        k = ex.k
        self.k = k
        if ex.offset:
            self.n_init = k * (1 + ex.n_stretch * ex.free_initial)
        else:
            per = 2 * k if ex.measured == "position" else k
            self.n_init = per * ex.n_stretch
        self.tau = slice(0, self.n_tau)
        self.gain = slice(self.n_tau, self.n_tau + self.n_gain)
        a = self.n_tau + self.n_gain
        self.shift = slice(a, a + self.n_shift)
        self.init = slice(a + self.n_shift, a + self.n_shift + self.n_init)
        self.p = a + self.n_shift + self.n_init


def _simulate(
    ex: Experiment, lay: _Layout, theta: NDArray, want_jac: bool
) -> tuple[NDArray, NDArray | None]:
    """Model output (n, k) and its Jacobian (n, k, p) at parameters ``theta``."""
    k, p = ex.k, lay.p
    tau = theta[lay.tau]
    gain = theta[lay.gain]
    shift = theta[lay.shift]
    init = theta[lay.init]
    n = ex.t.size
    yhat = np.empty((n, k))
    jac = np.zeros((n, k, p)) if want_jac else None
    pos = ex.measured == "position"
    for s in range(ex.n_stretch):
        iv = np.flatnonzero(ex.interval_stretch == s)
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size == 0:
            continue
        tg, gg, sg = ex.tau_group[iv], ex.gain_group[iv], ex.shift_group[iv]
        T = ex.change_times[iv].astype(float).copy()
        has_shift = sg >= 0
        T[has_shift] += shift[sg[has_shift]]
        T[0] = ex.t[samples[0]]
        # a dead time may push a change past the next one only if bounds allow it
        T = np.maximum.accumulate(T)
        W = ex.w[iv]
        U = W * gain[gg][:, None]
        if ex.offset:
            v0 = init[k * (1 + s) : k * (2 + s)] if ex.free_initial else np.zeros(k)
            x0 = None
        elif pos:
            base = s * 2 * k
            v0 = init[base : base + k]
            x0 = init[base + k : base + 2 * k]
        else:
            v0 = init[s * k : (s + 1) * k]
            x0 = None
        sens = None
        if want_jac:
            m = iv.size
            dU = np.zeros((m, k, p))
            dU[np.arange(m), :, lay.n_tau + gg] = W
            dTAU = np.zeros((m, p))
            dTAU[np.arange(m), tg] = 1.0
            dshift = np.zeros((m, p))
            rows = np.flatnonzero(has_shift)
            rows = rows[rows > 0]
            dshift[rows, lay.shift.start + sg[rows]] = 1.0
            Sv = np.zeros((k, p))
            Sx = np.zeros((k, p))
            if ex.offset and ex.free_initial:
                base = lay.init.start + k * (1 + s)
                Sv[np.arange(k), base + np.arange(k)] = 1.0
            if not ex.offset:
                if pos:
                    base = lay.init.start + s * 2 * k
                    Sv[np.arange(k), base + np.arange(k)] = 1.0
                    Sx[np.arange(k), base + k + np.arange(k)] = 1.0
                else:
                    base = lay.init.start + s * k
                    Sv[np.arange(k), base + np.arange(k)] = 1.0
            sens = {"u": dU, "tau": dTAU, "shift": dshift, "v0": Sv}
            if pos:
                sens["x0"] = Sx
        out = piecewise_response(ex.t[samples], T, U, tau[tg], v0, x0, sensitivities=sens)
        key = "x" if pos else "v"
        yhat[samples] = out[key]
        if want_jac:
            jac[samples] = out["d" + key]
    if ex.offset:
        yhat = yhat + init[None, :k]
        if want_jac:
            jac[:, np.arange(k), lay.init.start + np.arange(k)] = 1.0
    return yhat, jac


def _linear_solve(
    ex: Experiment, lay: _Layout, tau: NDArray, shift: NDArray, mask: NDArray
) -> tuple[NDArray, float]:
    """Best gains and initial states for fixed time constants and dead times.

    The model is linear in them, so its Jacobian with respect to them is the design
    matrix (the output at zero gains and zero initial state is zero).
    """
    theta = np.zeros(lay.p)
    theta[lay.tau] = tau
    theta[lay.shift] = shift
    yhat0, jac = _simulate(ex, lay, theta, want_jac=True)
    cols = np.r_[np.arange(lay.gain.start, lay.gain.stop), np.arange(lay.init.start, lay.init.stop)]
    A = jac[..., cols][mask]
    b = ex.y[mask] - yhat0[mask]
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
        return theta, math.inf
    try:
        beta, *_ = np.linalg.lstsq(A, b, rcond=None)
    except np.linalg.LinAlgError:
        return theta, math.inf
    r = b - A @ beta
    theta[cols] = beta
    return theta, float(r @ r)


def _initial_guess(ex: Experiment, lay: _Layout, mask: NDArray, tau_grid: NDArray) -> NDArray:
    """Grid search over one shared tau (and the dead times) with a linear solve each."""
    shift_grids = [np.linspace(lo, hi, 6) for lo, hi in ex.shift_bounds]
    best = (math.inf, None)
    shift0 = np.array([g[0] for g in shift_grids]) if shift_grids else np.zeros(0)
    for tau in tau_grid:
        theta, sse = _linear_solve(ex, lay, np.full(lay.n_tau, tau), shift0, mask)
        if sse < best[0] or best[1] is None:
            best = (sse, theta)
    theta = best[1]
    # refine the dead times one at a time on their grids
    for i, grid in enumerate(shift_grids):
        for value in grid:
            shift = theta[lay.shift].copy()
            shift[i] = value
            cand, sse = _linear_solve(ex, lay, theta[lay.tau], shift, mask)
            if sse < best[0]:
                best = (sse, cand)
                theta = cand
    return best[1]


def fit_experiment(
    ex: Experiment,
    *,
    tau_bounds: tuple[float, float] | None = None,
    robust: bool = False,
    tau_grid: NDArray | None = None,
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

    Returns
    -------
    FitResult
        ``success=False`` with a message when the optimiser fails; never raises for
        numerical trouble.
    """
    # overflow on hostile data makes a non-finite fit, reported as success=False
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        return _fit_experiment(ex, tau_bounds, robust, tau_grid)


def _fit_experiment(
    ex: Experiment,
    tau_bounds: tuple[float, float] | None,
    robust: bool,
    tau_grid: NDArray | None,
) -> FitResult:
    lay = _Layout(ex)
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

    lower = np.full(lay.p, -np.inf)
    upper = np.full(lay.p, np.inf)
    lower[lay.tau], upper[lay.tau] = lo_tau, hi_tau
    if lay.n_shift:
        lower[lay.shift] = ex.shift_bounds[:, 0]
        upper[lay.shift] = ex.shift_bounds[:, 1]
    theta0 = np.clip(theta0, lower, upper)
    # strictly inside the bounds for trf
    span = np.where(np.isfinite(upper - lower), upper - lower, 1.0)
    theta0 = np.where(theta0 <= lower, lower + 1e-9 * span, theta0)
    theta0 = np.where(theta0 >= upper, upper - 1e-9 * span, theta0)

    def fun(theta: NDArray) -> NDArray:
        yhat, _ = _simulate(ex, lay, theta, want_jac=False)
        return (yhat - ex.y)[mask]

    def jac(theta: NDArray) -> NDArray:
        _, J = _simulate(ex, lay, theta, want_jac=True)
        return J[mask]

    kwargs = dict(
        jac=jac,
        bounds=(lower, upper),
        x_scale="jac",
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
        max_nfev=500,
        method="trf",
    )
    try:
        sol = optimize.least_squares(fun, theta0, **kwargs)
        if robust:
            r = sol.fun
            scale = 1.4826 * float(np.median(np.abs(r - np.median(r)))) or 1.0
            sol = optimize.least_squares(fun, sol.x, loss="soft_l1", f_scale=scale, **kwargs)
        theta = sol.x
        success = bool(sol.success)
        message = str(sol.message)
        nfev = int(sol.nfev)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError) as exc:
        theta, success, message, nfev = theta0, False, f"optimiser failed: {exc}", 0

    yhat, J = _simulate(ex, lay, theta, want_jac=True)
    resid = ex.y - yhat
    r = resid[mask]
    sse = float(r @ r)
    dof = max(n_obs - lay.p, 1)
    sigma = math.sqrt(sse / dof)
    cov = _covariance(J[mask], sigma)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if not (np.all(np.isfinite(theta)) and math.isfinite(sse)):
        success, message = False, "non-finite parameters or residuals"
    return FitResult(
        tau_s=theta[lay.tau].copy(),
        tau_stderr=se[lay.tau].copy(),
        gain=theta[lay.gain].copy(),
        gain_stderr=se[lay.gain].copy(),
        shift_s=theta[lay.shift].copy(),
        shift_stderr=se[lay.shift].copy(),
        initial=theta[lay.init].copy(),
        yhat=yhat,
        residuals=resid,
        sigma=sigma,
        sse=sse,
        n_obs=n_obs,
        n_params=lay.p,
        success=success,
        message=message,
        cov=cov,
        nfev=nfev,
    )


def _covariance(J: NDArray, sigma: float) -> NDArray:
    """``sigma^2 (J^T J)^+``, or NaN where it cannot be computed.

    Non-finite entries are checked first: LAPACK's SVD can loop on them.
    """
    p = J.shape[1]
    with np.errstate(over="ignore", invalid="ignore"):
        info = J.T @ J
    if not (np.all(np.isfinite(info)) and math.isfinite(sigma)):
        return np.full((p, p), np.nan)
    try:
        return np.linalg.pinv(info) * sigma**2
    except np.linalg.LinAlgError:
        return np.full((p, p), np.nan)


def model_output(
    ex: Experiment,
    tau_s: NDArray,
    gain: NDArray,
    shift_s: NDArray,
    initial: NDArray,
) -> NDArray:
    """The model's output for an experiment at given parameters (no fitting).

    Used to predict new data with a fitted model. Parameter shapes follow
    :class:`FitResult`.
    """
    lay = _Layout(ex)
    theta = np.r_[tau_s, gain, shift_s, initial].astype(float)
    if theta.size != lay.p:
        raise ValueError(f"expected {lay.p} parameters, got {theta.size}")
    return _simulate(ex, lay, theta, want_jac=False)[0]


def tau_profile_bounds(
    ex: Experiment,
    result: FitResult,
    group: int,
    *,
    level: float = 0.95,
    sigma_floor: float = 0.0,
) -> tuple[float, float]:
    """Profile-likelihood interval of one time constant, s.

    The time constant ``group`` is moved from its estimate while gains and initial
    states are re-solved (dead times and other time constants held), until the sum of
    squares rises by ``chi2(level, 1) * s^2``. The lower end is 0 when even a vanishing
    time constant fits the data as well: the data then only bound tau from above.

    Returns
    -------
    (lower, upper) : float
        ``upper`` is ``inf`` when the data cannot bound tau from above.
    """
    lay = _Layout(ex)
    mask = np.isfinite(ex.y)
    s2 = max(result.sigma, sigma_floor) ** 2
    limit = result.sse + stats.chi2.ppf(level, 1) * s2
    taus = result.tau_s.copy()
    shifts = result.shift_s

    def sse_at(tau: float) -> float:
        tt = taus.copy()
        tt[group] = tau
        return _linear_solve(ex, lay, tt, shifts, mask)[1]

    tau_hat = taus[group]
    # lower end
    lower = 0.0
    if sse_at(_TAU_MIN) > limit:
        a, b = _TAU_MIN, tau_hat
        for _ in range(60):
            mid = math.sqrt(a * b)
            if sse_at(mid) > limit:
                a = mid
            else:
                b = mid
        lower = b
    # upper end
    duration = float(np.ptp(ex.t)) or 1.0
    a, b = tau_hat, max(2.0 * tau_hat, 1e-3)
    upper = math.inf
    while b < 1e4 * duration:
        if sse_at(b) > limit:
            for _ in range(60):
                mid = math.sqrt(a * b)
                if sse_at(mid) > limit:
                    b = mid
                else:
                    a = mid
            upper = b
            break
        a, b = b, b * 2.0
    return lower, upper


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
        ``tau_s`` holds ``[tau1..., tau2...]`` and ``gain`` the gains followed by the
        mixing weights ``c``; ``n_params``, ``sse``, ``aic`` and ``bic`` are comparable
        with the first-order fit's.
    """
    if ex.measured != "velocity":
        raise ValueError("second-order fits need a velocity-like output")
    first = first or fit_experiment(ex)
    lay = _Layout(ex)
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
        y1, J1 = _simulate(ex, lay, th1, want_jac=True)
        y2, J2 = _simulate(ex, lay, th2, want_jac=True)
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
    cov = _covariance(best.jac, sigma)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    tau_idx = np.r_[np.arange(lay.tau.start, lay.tau.stop), np.arange(p1, p1 + nt)]
    gain_idx = np.r_[np.arange(lay.gain.start, lay.gain.stop), np.arange(p1 + nt, p1 + 2 * nt)]
    init_idx = np.r_[np.arange(lay.init.start, lay.init.stop), np.arange(p1 + 2 * nt, p)]
    return FitResult(
        tau_s=theta[tau_idx],
        tau_stderr=se[tau_idx],
        gain=theta[gain_idx],
        gain_stderr=se[gain_idx],
        shift_s=theta[lay.shift],
        shift_stderr=se[lay.shift],
        initial=theta[init_idx],
        yhat=yhat,
        residuals=resid,
        sigma=sigma,
        sse=sse,
        n_obs=n_obs,
        n_params=p,
        success=bool(best.success),
        message=str(best.message),
        cov=cov,
        nfev=int(best.nfev),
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
    nan = np.full(p, np.nan)
    return FitResult(
        tau_s=nan[:0],
        tau_stderr=nan[:0],
        gain=nan[:0],
        gain_stderr=nan[:0],
        shift_s=nan[:0],
        shift_stderr=nan[:0],
        initial=nan[:0],
        yhat=np.full_like(ex.y, np.nan),
        residuals=np.full_like(ex.y, np.nan),
        sigma=math.nan,
        sse=math.inf,
        n_obs=n_obs,
        n_params=p,
        success=False,
        message=message,
        cov=np.full((p, p), np.nan),
    )
