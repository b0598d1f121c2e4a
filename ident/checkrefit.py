"""checkrefit: the checks' refits, started at the first-order fit.

:class:`FitModel` holds the fit's output and Jacobian at its optimum (one simulation
per entity, shared by the checks that start there); :func:`refit_from` is the symmetry
check's refit (separate time constants per direction, or one axis alone), stopped by
a Gauss--Newton test where the data determine every parameter;
the model-order check's staged second-order fit is :mod:`ident.checkorder`'s.
:mod:`ident.checkmodel` is the model as the checks see it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from ident import fit as fit_mod
from ident.checkmodel import _interval_directions, _relabel
from ident.covariance import jacobian_covariance
from ident.fit import Experiment, FitResult
from ident.response import Layout, simulate_experiment

# --------------------------------------------------------------------------- shared


def direction_split(ex: Experiment, fit: FitResult):
    """The fit's model with separate time constants for accelerating and decelerating
    intervals (:func:`_interval_directions`), or None when no configuration has both.

    Returns
    -------
    (Experiment, list, ndarray) or None
        The experiment with the split ``tau_group``, the ``(group, direction)`` of
        each new time constant, and the first-order fit's parameters laid out for it
        (each direction at its configuration's tau).
    """
    direction = _interval_directions(ex, fit)
    new, keys = _relabel(np.column_stack([ex.tau_group, direction]))
    if len(keys) <= ex.n_tau:
        return None
    ex2 = dataclasses.replace(ex, tau_group=new)
    start = np.r_[fit.tau_s[[g for g, _ in keys]], fit.gain, fit.shift_s, fit.initial]
    return ex2, keys, start


class FitModel:
    """The first-order fit's output and Jacobian at its optimum, made once per entity.

    The model-order screen and the symmetry refits all start at the fit; this holds
    what they would each simulate there. The Jacobian of the direction split
    (:func:`direction_split`) is made first where it exists: its time-constant
    columns sum, per configuration, to the fit's own, and its other columns are the
    fit's, so one simulation gives both.

    Parameters
    ----------
    ex : Experiment
    fit : FitResult
        Its first-order fit.
    split : bool
        Whether the direction split is wanted (the symmetry check of a ship).
    """

    def __init__(self, ex: Experiment, fit: FitResult, *, split: bool = True) -> None:
        self.ex, self.fit, self._want_split = ex, fit, split
        self.theta = np.r_[fit.tau_s, fit.gain, fit.shift_s, fit.initial].astype(float)
        self._split: tuple | None | bool = False  # False: not made yet
        self._split_out: tuple[NDArray, NDArray] | None = None
        self._joint: tuple[NDArray, NDArray] | None = None

    def split(self):
        """:func:`direction_split` of the fit (made once)."""
        if self._split is False:
            self._split = direction_split(self.ex, self.fit) if self._want_split else None
        return self._split

    def split_output(self) -> tuple[NDArray, NDArray] | None:
        """Output (n, k) and Jacobian (n, k, p2) of the split model at its start."""
        sp = self.split()
        if sp is None:
            return None
        if self._split_out is None:
            ex2, _, start = sp
            with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
                self._split_out = simulate_experiment(ex2, Layout(ex2), start, want_jac=True)
        return self._split_out

    def joint_output(self) -> tuple[NDArray, NDArray]:
        """Output (n, k) and Jacobian (n, k, p) of the fit's model at ``theta``."""
        if self._joint is None:
            so = self.split_output()
            if so is None:
                with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
                    self._joint = simulate_experiment(
                        self.ex, Layout(self.ex), self.theta, want_jac=True
                    )
            else:
                y, J2 = so
                keys = self.split()[1]
                nt, nt2 = self.ex.n_tau, len(keys)
                J = np.empty(J2.shape[:2] + (J2.shape[2] - nt2 + nt,))
                J[..., :nt] = 0.0
                for i, (g, _) in enumerate(keys):
                    J[..., int(g)] += J2[..., i]
                J[..., nt:] = J2[..., nt2:]
                self._joint = (y, J)
        return self._joint

    def axis_output(self, a: int) -> tuple[NDArray, NDArray, NDArray]:
        """The fit's parameters of axis ``a`` alone, and the output and Jacobian there.

        Axis ``a``'s output depends on the time constants, gains and dead times and
        on its own initial states only, with the same derivatives as in the joint
        model: its columns of the joint Jacobian.
        """
        ex, lay = self.ex, Layout(self.ex)
        cols = np.r_[
            np.arange(lay.init.start), lay.init.start + a + ex.k * np.arange(lay.n_init // ex.k)
        ]
        y, J = self.joint_output()
        return self.theta[cols], y[:, [a]], J[:, [a]][:, :, cols]


# --------------------------------------------------------------------------- refits

#: Residual evaluations of a check's refit (it starts at the fit's optimum of a nested
#: model, so a handful suffice; the cap only guards hostile data).
_REFIT_MAX_NFEV = 30
#: The refit stops once a step lowers the sum of squares by less than this fraction,
#: or moves the parameters, each counted in its standard error at the start, by less
#: than ``_REFIT_XTOL`` of their norm in those units (:func:`_se_units`): a time
#: constant the data barely inform, which no comparison uses, has a huge unit and
#: does not keep the refit drifting. On the simulated fleets the taus compared land
#: within 1e-3 of their standard error of a fresh fit's.
_REFIT_FTOL = 1e-13
_REFIT_XTOL = 1e-10
#: ... or, where the data determine every parameter at the start, as soon as the
#: undamped Gauss--Newton step from an accepted point would move the parameters by
#: less than this in the Mahalanobis norm of their covariance (so no parameter, and no
#: difference of two, by more than this many of its standard errors):
#: :func:`_gn_step_se`.
_REFIT_GN_SE = 1e-4
#: A Gauss--Newton step below this many standard errors from the point the
#: Gauss--Newton start reached is taken on the linear model (:func:`_linear_finish`):
#: the next step would be of the order of its square.
_REFIT_LINEAR_SE = 1e-2


class _Converged(Exception):
    """A refit reached a point its Gauss--Newton test accepts (raised from ``jac``)."""

    def __init__(self, theta: NDArray) -> None:
        super().__init__("converged")
        self.theta = theta


class _Model:
    """Residuals and Jacobian of a model on ``ex``'s finite samples, memoised.

    ``evaluate(theta, jac)`` returns the full model output (and its Jacobian); the
    last few points are kept, so ``least_squares`` restarted at a point it reached
    (and the caller, at the solution) pay nothing again. ``count`` is the number of
    model evaluations actually made. ``seed=(theta, output, J)``: a point whose
    output and Jacobian the caller already holds. ``on_jac(theta, J, r)``, when set,
    is called after each Jacobian is handed out (least squares asks for one at its
    start and at every point it accepts). With ``eager`` every evaluation makes the
    Jacobian too (a refit from close to its optimum accepts nearly every trial point,
    and then asks for the Jacobian there: one simulation instead of two).
    """

    def __init__(self, evaluate, y: NDArray, mask: NDArray, seed=None) -> None:
        self._evaluate, self.mask = evaluate, mask
        self._all = bool(mask.all())
        self.yobs = y.reshape(-1) if self._all else y[mask]
        self._memo: dict[bytes, tuple[NDArray, NDArray | None]] = {}
        self.count = 0
        self.on_jac = None
        self.eager = False
        if seed is not None:
            theta, out, J = seed
            self._memo[np.asarray(theta, dtype=float).tobytes()] = (out, J)

    def output(self, theta: NDArray, jac: bool) -> tuple[NDArray, NDArray | None]:
        key = np.asarray(theta, dtype=float).tobytes()
        hit = self._memo.get(key)
        if hit is None or (jac and hit[1] is None):
            hit = self._evaluate(theta, jac or self.eager)
            self.count += 1
            if len(self._memo) >= 4:
                self._memo.pop(next(iter(self._memo)))
            self._memo[key] = hit
        return hit

    def _rows(self, a: NDArray) -> NDArray:
        """``a[mask]`` (a view when every sample is finite)."""
        return a.reshape((-1,) + a.shape[2:]) if self._all else a[self.mask]

    def fun(self, theta: NDArray) -> NDArray:
        return self._rows(self.output(theta, False)[0]) - self.yobs

    def jac(self, theta: NDArray) -> NDArray:
        J = self._rows(self.output(theta, True)[1])
        if self.on_jac is not None:
            self.on_jac(theta, J, self.fun(theta))
        return J


def gauss_newton(
    J: NDArray, r: NDArray, residual: bool = False, G: NDArray | None = None
) -> tuple[float, float]:
    """The undamped Gauss--Newton step from residuals ``r`` with Jacobian ``J``.

    The step ``x`` minimises ``||r - J x||`` (the linearised model's optimum), solved
    from the normal equations of the unit-norm columns (an all-zero column left
    out): ``J^T J`` is only p x p, so this costs a few passes over ``J`` where an SVD
    or QR of the tall ``J`` costs many times more.

    Returns
    -------
    reduction : float
        ``||P_J r||^2``, the sum of squares the step removes by the linear model.
    sse : float
        ``||r - J x||^2`` evaluated directly when ``residual`` (NaN otherwise): the
        sum of squares after the step. It is stationary in ``x``, so an error ``dx``
        of the solve changes it only by ``||J dx||^2``.
        Both NaN when ``J`` or ``r`` is not finite or the solve fails.
    G : ndarray, optional
        ``J^T J`` when the caller holds it.
    """
    solved = _gn_solve(J, r, G)
    if solved is None:
        return math.nan, math.nan
    step, reduction = solved
    if not residual:
        return reduction, math.nan
    res = r - J @ step
    return reduction, float(res @ res)


def _gn_solve(J: NDArray, r: NDArray, G: NDArray | None = None) -> tuple[NDArray, float] | None:
    """``(x, ||P_J r||^2)``: the ``x`` minimising ``||r - J x||`` (0 on an all-zero
    column) from the normal equations of the unit-norm columns, or None when ``J``
    or ``r`` is not finite or the solve fails (:func:`gauss_newton`). ``G``: ``J^T J``
    when the caller holds it."""
    G = J.T @ J if G is None else G
    b = J.T @ r
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(b))):
        return None
    d = np.sqrt(np.diag(G))
    live = d > 0
    dl = d[live]
    try:
        x = np.linalg.solve(G[np.ix_(live, live)] / np.outer(dl, dl), b[live] / dl)
    except np.linalg.LinAlgError:
        return None
    step = np.zeros(J.shape[1])
    step[live] = x / dl
    return step, float((b[live] / dl) @ x)


def _gn_step_se(J: NDArray, r: NDArray) -> float:
    """Length of the undamped Gauss--Newton step from residuals ``r``, in standard errors.

    ``sqrt(||P_J r||^2 / s^2)`` with ``s^2 = ||r||^2 / (m - p)`` (:func:`gauss_newton`):
    the step's norm in the metric of the covariance ``s^2 (J^T J)^-1``, which bounds
    every parameter's move (and any linear combination's) in its own standard error.
    ``inf`` when it cannot be computed.
    """
    m, p = J.shape
    sse = float(r @ r)
    if m <= p or not (math.isfinite(sse) and sse > 0):
        return math.inf
    reduction = gauss_newton(J, r)[0]
    return math.sqrt(max(reduction, 0.0) * (m - p) / sse) if math.isfinite(reduction) else math.inf


def refit_from(
    ex: Experiment, theta0: NDArray, start: tuple[NDArray, NDArray] | None = None
) -> tuple[FitResult, NDArray]:
    """Least squares of the first-order model on ``ex``, started at ``theta0``.

    The symmetry check's refits (accelerating against decelerating, one axis alone)
    are the fit's model with more time constants or fewer axes; their optimum is a
    short way from the first-order fit's, which ``theta0`` carries over.
    :func:`ident.fit.least_squares_from` from there (bounds as
    :func:`ident.fit.fit_experiment`'s, the model's analytic Jacobian) reaches the
    same optimum as a fresh :func:`~ident.fit.fit_experiment` without its
    starting-point search; the covariance is the fit's own choice
    (:func:`ident.fit._choose_covariance`, ``stderr="auto"``). Where the start's
    Jacobian determines every parameter, the optimiser starts one Gauss--Newton
    step on (:func:`_gauss_newton_start`) and stops at the first point it accepts
    from which the Gauss--Newton step is shorter than :data:`_REFIT_GN_SE` standard
    errors (:func:`_gn_step_se`); the optimiser's own tests stop it otherwise.

    Parameters
    ----------
    ex : Experiment
    theta0 : ndarray, shape (p,)
        Start, laid out as :class:`ident.response.Layout` says.
    start : (ndarray, ndarray), optional
        The model output (n, k) and Jacobian (n, k, p) at ``theta0``, when the caller
        holds them (e.g. from the fit it refits): not simulated again.

    Returns
    -------
    fit : FitResult
    tau_info : ndarray, shape (n_tau,)
        ``||dyhat/dtau||^2`` of each time constant at the solution (the information
        :func:`_tau_information_se` would recompute), in the output's units squared
        per s^2.
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        return _refit_from(ex, np.asarray(theta0, dtype=float), start)


def _refit_from(ex: Experiment, theta: NDArray, start) -> tuple[FitResult, NDArray]:
    lay = Layout(ex)
    mask = np.isfinite(ex.y)
    n_obs = int(mask.sum())
    duration = float(np.ptp(ex.t)) if ex.t.size else 1.0
    lower = np.full(lay.p, -np.inf)
    upper = np.full(lay.p, np.inf)
    lower[lay.tau], upper[lay.tau] = 1e-6, max(1e3 * duration, 1.0)
    if lay.n_shift:
        lower[lay.shift] = ex.shift_bounds[:, 0]
        upper[lay.shift] = ex.shift_bounds[:, 1]
    seed = None if start is None else (theta, start[0], start[1])
    model = _Model(lambda th, jac: simulate_experiment(ex, lay, th, want_jac=jac), ex.y, mask, seed)
    theta = np.clip(theta, lower, upper)
    J0 = model.jac(theta)
    G0 = J0.T @ J0
    unit, cap = _se_units(J0, theta, G0)
    if start is not None and not np.all(unit < cap):
        # a parameter the data barely inform: the optimiser's path along it is
        # sensitive to the last bit of the start's Jacobian, so it is simulated here
        # as without a start (the caller's may differ from it by rounding)
        model = _Model(lambda th, jac: simulate_experiment(ex, lay, th, want_jac=jac), ex.y, mask)
        J0 = model.jac(theta)
        G0 = J0.T @ J0
        unit, cap = _se_units(J0, theta, G0)

    def gauss_newton_test(th: NDArray, J: NDArray, r: NDArray) -> None:
        if _gn_step_se(J, r) <= _REFIT_GN_SE:
            raise _Converged(th)

    if np.all(unit < cap):  # every parameter determined: the test applies (at the
        model.on_jac = gauss_newton_test  # start too: least squares asks for its J)
        model.eager = True
        moved = _gauss_newton_start(model, theta, lower, upper, G0)
        if moved is not theta:
            done = _linear_finish(ex, lay, model, moved, lower, upper, mask, n_obs)
            if done is not None:
                return done
        theta = moved
    try:
        sol = fit_mod.least_squares_from(
            model.fun,
            model.jac,
            theta,
            lower,
            upper,
            max_nfev=_REFIT_MAX_NFEV,
            xtol=_REFIT_XTOL,
            ftol=_REFIT_FTOL,
            unit=unit,
        )
        theta = sol.x
        success, message = bool(sol.success), str(sol.message)
        if sol.status == 0:
            success, message = False, f"no convergence in {_REFIT_MAX_NFEV} evaluations"
    except _Converged as stop:
        theta = np.array(stop.theta, dtype=float)
        success = True
        message = f"the Gauss-Newton step is below {_REFIT_GN_SE:g} standard errors"
    model.on_jac = None
    yhat, Jfull = model.output(theta, True)  # memoised: the last accepted point
    fit = fit_mod.fit_result(
        ex, lay, theta, yhat, Jfull, mask, n_obs, success, message, model.count, "auto"
    )
    Jm = model._rows(Jfull)
    Jt = Jm[:, lay.tau]
    return fit, np.einsum("np,np->p", Jt, Jt)


def _linear_finish(ex, lay, model: _Model, theta: NDArray, lower, upper, mask, n_obs):
    """The refit's result one linearised Gauss--Newton step on from ``theta``, or None.

    ``theta`` is the point :func:`_gauss_newton_start` reached (simulated, with its
    Jacobian). When the undamped Gauss--Newton step from there is below
    :data:`_REFIT_GN_SE` standard errors, ``theta`` is the answer (the optimiser's
    own first test would stop there). When it is below :data:`_REFIT_LINEAR_SE` and
    stays strictly inside the bounds, the step is taken on the linear model: output
    ``yhat - J step`` and the Jacobian of ``theta``. Gauss--Newton from the nested
    model's optimum converges about quadratically (on the simulated fleets the first
    step is ~1 standard error, the second ~5e-4, the third ~3e-7), so the point is
    the optimum to far below the test's 1e-4 standard errors, and the output and
    Jacobian are the optimum's to the square of the step; no second simulation.
    None otherwise: the optimiser goes on from ``theta``.
    """
    r = model.fun(theta)
    yhat, Jfull = model.output(theta, True)
    J = model._rows(Jfull)
    m, p = J.shape
    sse = float(r @ r)
    G = J.T @ J
    solved = _gn_solve(J, r, G)
    if solved is None or m <= p or not (math.isfinite(sse) and sse > 0):
        return None
    step, reduction = solved
    gn_se = math.sqrt(max(reduction, 0.0) * (m - p) / sse)
    if gn_se <= _REFIT_GN_SE:
        message = f"the Gauss-Newton step is below {_REFIT_GN_SE:g} standard errors"
    elif gn_se <= _REFIT_LINEAR_SE:
        new = theta - step
        if not (np.all(np.isfinite(new)) and np.all(new > lower) and np.all(new < upper)):
            return None
        theta = new
        yhat = yhat - Jfull @ step
        message = (
            f"a linearised Gauss-Newton step of {gn_se:.2g} standard errors "
            f"(below {_REFIT_LINEAR_SE:g})"
        )
    else:
        return None
    fit = _refit_result(ex, lay, theta, yhat, Jfull, G, mask, n_obs, message, model.count)
    Jt = J[:, lay.tau]
    return fit, np.einsum("np,np->p", Jt, Jt)


def _refit_result(ex, lay, theta, yhat, Jfull, G, mask, n_obs, message, nfev) -> FitResult:
    """:func:`ident.fit.fit_result` of a refit that reached ``theta`` (success).

    The covariance is the fit's choice (``stderr="auto"``); where that is the plain
    ``sigma^2 (J^T J)^-1`` and the normal matrix of the unit-norm columns has a
    condition number below :data:`_NORMAL_COND` (the SVD would drop no direction,
    :func:`_normal_inverse`), it is inverted from the p x p normal matrix ``G`` (of
    the rows of ``Jfull`` with finite data) instead of the SVD of the tall ``J`` (the
    two agree to about 1e-8 relative at worst).
    """
    return fit_mod.fit_result(
        ex,
        lay,
        theta,
        yhat,
        Jfull,
        mask,
        n_obs,
        True,
        message,
        nfev,
        "auto",
        plain_inverse=_normal_inverse(G),
    )


def _gauss_newton_start(
    model: _Model, theta: NDArray, lower: NDArray, upper: NDArray, G: NDArray | None = None
) -> NDArray:
    """Where a refit whose parameters the data all determine starts: ``theta``, or the
    undamped Gauss--Newton step from it when that step is not already below
    :data:`_REFIT_GN_SE` standard errors, stays strictly inside the bounds and lowers
    the sum of squares.

    The step is the linear algebra of the Jacobian at ``theta``, which the caller
    holds (the fit's, carried over); from the nested model's optimum it lands
    about where the optimiser's first step would, and the refit's own test there
    usually stops it at once: one simulation (output and Jacobian, memoised for the
    optimiser) instead of a trust-region iteration or two.
    """
    r = model.fun(theta)
    J = model._rows(model.output(theta, True)[1])
    solved = _gn_solve(J, r, G)
    m, p = J.shape
    sse = float(r @ r)
    if solved is None or m <= p or not (math.isfinite(sse) and sse > 0):
        return theta
    step, reduction = solved
    if math.sqrt(max(reduction, 0.0) * (m - p) / sse) <= _REFIT_GN_SE:
        return theta  # converged at the start (the optimiser's first test says so)
    new = theta - step
    if not (np.all(np.isfinite(new)) and np.all(new > lower) and np.all(new < upper)):
        return theta
    r_new = model.fun(new)  # eager: with its Jacobian
    return new if float(r_new @ r_new) < sse else theta


def _se_units(J: NDArray, theta: NDArray, G: NDArray | None = None) -> tuple[NDArray, NDArray]:
    """Each parameter's standard error per unit residual sigma by ``J`` (a refit's
    step unit); at most ``1e14 max(|theta|, 1)`` (returned as the second array) where
    the data barely inform it. ``G``: ``J^T J`` when the caller holds it."""
    cap = 1e14 * np.maximum(np.abs(theta), 1.0)
    se = _normal_se(J, G)
    if se is None:  # ill-conditioned: the covariance's own rank decisions
        with np.errstate(invalid="ignore"):
            se = np.sqrt(np.diag(jacobian_covariance(J, 1.0)))
    return np.where(np.isfinite(se) & (se > 0), np.minimum(se, cap), cap), cap


#: Condition number (of the normal matrix of the unit-norm columns) up to which
#: :func:`_normal_se` answers: its singular values are then far above the rank
#: threshold of :func:`ident.covariance.jacobian_covariance` (1.5e-8 of the largest),
#: which would drop none, and the two agree to about 1e-8 relative.
_NORMAL_COND = 1e8


def _normal_se(J: NDArray, G: NDArray | None = None) -> NDArray | None:
    """``sqrt(diag((J^T J)^-1))`` from the p x p normal matrix, or None.

    None when a column is zero or not finite, or the normal matrix of the unit-norm
    columns has a condition number above :data:`_NORMAL_COND`: the SVD of the tall
    ``J`` decides then. ``G``: ``J^T J`` when the caller holds it.
    """
    eig = _normal_eig(J.T @ J if G is None else G)
    if eig is None:
        return None
    w, V, d = eig
    return np.sqrt(np.sum(V**2 / w, axis=1)) / d


def _normal_inverse(G: NDArray) -> NDArray | None:
    """``G^-1`` of a normal matrix ``G = J^T J``, or None (as :func:`_normal_se`)."""
    eig = _normal_eig(G)
    if eig is None:
        return None
    w, V, d = eig
    inv = (V / w) @ V.T / np.outer(d, d)
    return 0.5 * (inv + inv.T)


def _normal_eig(G: NDArray) -> tuple[NDArray, NDArray, NDArray] | None:
    """``(w, V, d)``: the eigen-decomposition ``V diag(w) V^T`` of ``G`` scaled to a
    unit diagonal by ``d = sqrt(diag(G))``, or None when a column is zero or not
    finite or the condition number is above :data:`_NORMAL_COND`."""
    d = np.sqrt(np.diag(G))
    if not (np.all(np.isfinite(G)) and np.all(d > 0)):
        return None
    try:
        w, V = np.linalg.eigh(G / np.outer(d, d))
    except np.linalg.LinAlgError:
        return None
    if not w[0] > w[-1] / _NORMAL_COND:
        return None
    return w, V, d


def info_se(info: NDArray, sigma: float) -> NDArray:
    """``sigma / sqrt(info)`` (inf where the data give no information), s."""
    with np.errstate(divide="ignore"):
        return np.where(info > 0, sigma / np.sqrt(np.where(info > 0, info, 1.0)), np.inf)
