"""checkorder: the model-order check's staged second-order fit (docs/checks.md).

:func:`second_order_screen` is least squares on the second-order model from the
first-order fit, run in stages that the model-order check
(:func:`ident.validate._check_model_order`) stops as soon as its answer is decided;
:class:`_Compressed` hands each stage the problem in ``p + 1`` rows. The residual
model, the Gauss--Newton algebra and the fit's shared output are
:mod:`ident.checkrefit`'s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ident import fit as fit_mod
from ident.checkrefit import FitModel, _Model, _normal_eig, gauss_newton
from ident.fit import Experiment, FitResult
from ident.response import Layout, simulate_experiment


class _NotCompressible(Exception):
    """A point whose normal matrix :class:`_Compressed` does not trust."""


class _Compressed:
    """A :class:`_Model`'s least-squares problem in ``p + 1`` rows at each point.

    At ``theta`` with residuals ``r`` (m) and Jacobian ``J`` (m x p) it answers the
    residuals ``f = [0, ..., 0, ||r||]`` and the Jacobian ``[R; b^T / ||r||]`` with
    ``b = J^T r`` and ``R^T R = J^T J - b b^T / ||r||^2`` (``J^T (I - P_r) J``, by
    Cholesky of its unit-diagonal scaling): the same sum of squares, gradient
    ``J^T r`` and Gauss--Newton matrix ``J^T J``, which is all that
    ``least_squares``' trust-region reflective step, scaling and tests use; its SVD
    is then of a (p + 1) x p matrix instead of the m x p one. The residuals need no
    Jacobian, so a trial point costs what it costs uncompressed.
    :class:`_NotCompressible` is raised where the Jacobian is asked for at a point
    where a column is zero or not finite, or the scaled matrix has a condition number
    above :data:`_NORMAL_COND` (its Cholesky factor is then accurate to about 1e-8,
    far from the rank decisions of the trust-region step); the caller then solves on
    the residuals themselves.
    """

    def __init__(self, model: _Model, gram=None) -> None:
        self.model = model
        self.gram = gram if gram is not None else (lambda theta, J: J.T @ J)

    def fun(self, theta: NDArray) -> NDArray:
        r = self.model.fun(theta)
        f = np.zeros(np.asarray(theta).size + 1)
        f[-1] = math.sqrt(float(r @ r))
        return f

    def jac(self, theta: NDArray) -> NDArray:
        J = self.model.jac(theta)
        r = self.model.fun(theta)
        rr = float(r @ r)
        if not (math.isfinite(rr) and rr > 0):
            raise _NotCompressible("zero or non-finite residuals")
        b = J.T @ r
        H = self.gram(theta, J) - np.outer(b, b) / rr
        eig = _normal_eig(H)
        if eig is None:
            raise _NotCompressible("ill-conditioned")
        d = eig[2]
        try:
            L = np.linalg.cholesky(H / np.outer(d, d))
        except np.linalg.LinAlgError as exc:
            raise _NotCompressible(str(exc)) from None
        return np.vstack([L.T * d[None, :], b[None, :] / math.sqrt(rr)])


class SecondOrderScreen:
    """Where the model-order screen stopped (:func:`second_order_screen`).

    Attributes
    ----------
    sse : float
        Sum of squares of the second-order model at the last accepted point (an upper
        bound on its optimum), in the output's units squared.
    sse_gn : float
        What one undamped Gauss--Newton step from there would leave by the linear
        model, ``min_x ||r - J x||^2 = sse - ||P_J r||^2`` (:func:`gauss_newton`).
    tau_s : ndarray
        ``[tau1..., tau2...]`` at that point, s.
    n_params : int
        Parameters of the second-order model (as :func:`ident.fit.fit_second_order`).
    nfev : int
        Model evaluations (each one simulates both modes).
    success : bool
    message : str
    """

    __slots__ = ("message", "n_params", "nfev", "sse", "sse_gn", "success", "tau_s")

    def __init__(self, sse, sse_gn, tau_s, n_params, nfev, success, message) -> None:
        self.sse, self.sse_gn, self.tau_s = sse, sse_gn, tau_s
        self.n_params, self.nfev, self.success, self.message = n_params, nfev, success, message


#: Residual evaluations of each stage of the screen (None: the rest of its budget); the
#: model-order check decides after each stage.
_SCREEN_STAGES = (2, None)


def second_order_screen(
    ex: Experiment,
    first: FitResult,
    stop,
    *,
    start: tuple[float, float] = (0.2, 1.2),
    max_nfev: int = 30,
    shared: FitModel | None = None,
) -> SecondOrderScreen:
    """Least squares of the second-order model from the first-order fit, in stages.

    The model and its parameters are :func:`ident.fit.fit_second_order`'s
    (``c m1 + (1 - c) m2``, one ``tau2`` and one ``c`` per time-constant group, a
    second set of initial states); the start is the first-order fit with
    ``tau2 = start[0] tau1`` and ``c = start[1]``. The optimiser is
    :func:`ident.fit.least_squares_from` (trial points simulated without
    sensitivities), run in stages of :data:`_SCREEN_STAGES` residual evaluations,
    each restarted where the last stopped; at the start and after each stage
    ``stop(screen)`` decides whether to go on (the model-order check stops as soon as
    the BIC difference is decided). The Gauss--Newton prediction ``sse_gn`` is the
    linear algebra of the Jacobian there.

    Parameters
    ----------
    ex : Experiment
        Velocity-like output.
    first : FitResult
        Its first-order fit.
    stop : callable
        ``stop(SecondOrderScreen) -> bool``, called at the start and after every
        stage.
    start : (float, float)
        ``(tau2 / tau1, c)`` of the start.
    max_nfev : int
        No stage starts once this many model evaluations were made (the last stage
        stops at it, plus the Jacobians of its accepted steps).
    shared : FitModel, optional
        The first-order fit's output and Jacobian (mode 1 at the start), when the
        caller holds them.

    Returns
    -------
    SecondOrderScreen
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
        return _second_order_screen(ex, first, stop, start, max_nfev, shared)


def _second_order_screen(ex, first, stop, start, max_nfev, shared) -> SecondOrderScreen:
    from ident.fitchecks import _sample_group

    lay = Layout(ex)
    nt, k, p1 = ex.n_tau, ex.k, lay.p
    n_init2 = 0 if (ex.offset and not ex.free_initial) else lay.n_init - (k if ex.offset else 0)
    p = p1 + 2 * nt + n_init2
    mask = np.isfinite(ex.y)
    groups = _sample_group(ex)
    init2_cols = np.arange(n_init2) + lay.init.start + (k if ex.offset else 0)
    own2 = np.zeros(p1, dtype=bool)  # columns of mode 1 that mode 2 replaces
    own2[lay.tau] = True
    own2[init2_cols] = True
    shared_cols = np.flatnonzero(~own2)  # columns both modes share
    onehot = (groups[:, None] == np.arange(nt)[None, :]).astype(float)
    theta1 = np.r_[first.tau_s, first.gain, first.shift_s, first.initial]

    def evaluate(theta: NDArray, jac: bool) -> tuple[NDArray, NDArray | None]:
        th1 = theta[:p1]
        th2 = th1.copy()
        th2[lay.tau] = theta[p1 : p1 + nt]
        th2[init2_cols] = theta[p1 + 2 * nt :]
        c = theta[p1 + nt : p1 + 2 * nt][groups][:, None]
        if shared is not None and np.array_equal(th1, theta1):  # mode 1 at the fit
            y1, J1 = shared.joint_output()
        else:
            y1, J1 = simulate_experiment(ex, lay, th1, want_jac=jac)
        y2, J2 = simulate_experiment(ex, lay, th2, want_jac=jac)
        out = c * y1 + (1.0 - c) * y2
        if not jac:
            return out, None
        # written in place, column block by column block (no (n, k, p) temporaries)
        J = np.empty(y1.shape + (p,))
        cc = c[..., None]
        c2 = 1.0 - cc
        np.multiply(cc, J1, out=J[..., :p1])
        J[..., shared_cols] += c2 * J2[..., shared_cols]  # mode 2's share of the rest
        np.multiply(c2, J2[..., lay.tau], out=J[..., p1 : p1 + nt])
        np.multiply((y1 - y2)[..., None], onehot[:, None, :], out=J[..., p1 + nt : p1 + 2 * nt])
        np.multiply(c2, J2[..., init2_cols], out=J[..., p1 + 2 * nt :])
        return out, J

    duration = float(np.ptp(ex.t)) or 1.0
    lower = np.full(p, -np.inf)
    upper = np.full(p, np.inf)
    for sl in (lay.tau, slice(p1, p1 + nt)):
        lower[sl], upper[sl] = 1e-6, 1e3 * duration
    if lay.n_shift:
        lower[lay.shift] = ex.shift_bounds[:, 0]
        upper[lay.shift] = ex.shift_bounds[:, 1]
    init2 = theta1[lay.init.start + (k if ex.offset else 0) :][:n_init2]
    ratio, c0 = start
    theta = np.r_[theta1, first.tau_s * ratio, np.full(nt, c0), init2]
    theta = np.clip(theta, lower + 1e-9, upper - 1e-9)

    def taus(th: NDArray) -> NDArray:
        return np.r_[th[lay.tau], th[p1 : p1 + nt]]

    model = _Model(evaluate, ex.y, mask)
    grams: dict[bytes, NDArray] = {}

    def gram(th: NDArray, J: NDArray) -> NDArray:
        """``J^T J`` at ``th`` (the screen and the compressed problem both ask)."""
        key = np.asarray(th, dtype=float).tobytes()
        G = grams.get(key)
        if G is None:
            if len(grams) >= 4:
                grams.pop(next(iter(grams)))
            G = grams[key] = J.T @ J
        return G

    def screen_at(th: NDArray, success: bool, message: str) -> SecondOrderScreen:
        J = model.jac(th)  # first: the residuals come with it (one simulation, not two)
        r = model.fun(th)
        sse = float(r @ r)
        if not (math.isfinite(sse) and np.all(np.isfinite(J))):
            return SecondOrderScreen(
                sse, math.nan, taus(th), p, model.count, False, "non-finite model"
            )
        # the undamped Gauss--Newton step's sum of squares
        sse_gn = gauss_newton(J, r, residual=True, G=gram(th, J))[1]
        if not math.isfinite(sse_gn):
            return SecondOrderScreen(
                sse, math.nan, taus(th), p, model.count, False, "Gauss-Newton step failed"
            )
        return SecondOrderScreen(sse, sse_gn, taus(th), p, model.count, success, message)

    screen = screen_at(theta, True, "screened")
    if not screen.success or stop(screen):
        return screen
    success, message = False, "stopped"
    for trials in _SCREEN_STAGES:
        remaining = max_nfev - model.count
        if remaining <= 0:
            break
        # restarted where the last stage stopped (memoised: no evaluation repeated);
        # on the problem compressed to its normal equations where that is exact
        # enough (_Compressed), else on the residuals themselves
        nfev = 1 + (remaining if trials is None else min(trials, remaining))
        try:
            small = _Compressed(model, gram)
            sol = fit_mod.least_squares_from(
                small.fun, small.jac, theta, lower, upper, max_nfev=nfev
            )
        except _NotCompressible:
            sol = fit_mod.least_squares_from(
                model.fun, model.jac, theta, lower, upper, max_nfev=nfev
            )
        if sol.status == -1:
            success, message = False, str(sol.message)
            break
        theta = sol.x
        screen = screen_at(theta, True, "screened")
        if not screen.success or stop(screen):
            return screen
        if sol.status != 0:  # converged before its budget ran out
            success, message = True, str(sol.message)
            break
    return SecondOrderScreen(screen.sse, math.nan, taus(theta), p, model.count, success, message)
