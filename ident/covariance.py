"""covariance: parameter covariance of a least-squares fit, honest about what is unknown.

:func:`jacobian_covariance`
    ``s^2 (J^T J)^-1`` through the SVD of the column-scaled Jacobian. A direction of
    parameter space the data do not determine (a singular value below the
    float-precision threshold) gets an infinite variance, never the zero a
    pseudo-inverse gives it, and every parameter that loads on such a direction is
    unidentified (infinite variance).
:func:`newey_west_covariance`
    The heteroskedasticity- and autocorrelation-consistent (HAC) sandwich of Newey and
    West (1987) with a Bartlett kernel and the Andrews (1991) AR(1) plug-in bandwidth,
    for residuals that are not white.
:func:`residual_whiteness`
    The Ljung--Box decision that picks between them.

Only numpy and :mod:`ident.stats`; no stage imports.

Notes
-----
**Rank criterion.** Let ``D = diag(||J_j||)`` (column norms) and ``J D^-1 = U S V^T``.
A singular value ``s_i <= RCOND * s_max`` with ``RCOND = sqrt(eps) ~ 1.5e-8`` is
indistinguishable from rounding: the analytic sensitivities are float64 recursions
whose errors along nearly cancelling directions are of order ``sqrt(eps)`` relative,
and the variance along such a direction, ``s^2 / s_i^2``, would exceed the
best-determined one by more than ``1 / eps`` -- no digit of it is reliable. Noise
enters the same way: the variance along a direction is ``s^2 / s_i^2``, so the
threshold in absolute terms is a standard error ``1 / RCOND`` times the smallest one.
Those directions are the null space; a parameter ``j`` with a loading
``|V_ji| > LOADING`` (``RCOND ** 0.5 ~ 1.2e-4``) on any of them, or whose column is
zero (it changes nothing), is unidentified: its variance is ``inf`` and its
covariances are 0. The others keep ``s^2 sum_{i identified} V_ji V_ki / s_i^2 /
(D_j D_k)``, which is exact when their loading on the null space is nil.

**Bandwidth.** Bartlett weights ``w_l = 1 - l / (L + 1)``, lags within each residual
series only (a series is one axis of one continuous stretch: its residuals are in
time order). ``L`` is Andrews' plug-in for the Bartlett kernel under an AR(1)
approximation, ``L = 1.1447 (alpha n)^(1/3)`` with ``alpha = 4 rho^2 / (1 - rho^2)^2``,
``rho`` the pooled lag-1 autocorrelation of the residuals (clipped to 0.97 so that a
near-unit root cannot ask for more lags than the data hold) and ``n`` the mean series
length; ``L`` is capped at ``n / 2``. It grows with the correlation: white residuals
get ``L ~ 0``, the TCLab heater's (``rho ~ 0.9``) tens of samples.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ident import stats as st

__all__ = [
    "LOADING",
    "RCOND",
    "WHITENESS_ALPHA",
    "WHITENESS_LAGS",
    "andrews_bandwidth",
    "jacobian_covariance",
    "newey_west_covariance",
    "residual_series",
    "residual_whiteness",
]

#: Relative singular-value threshold of the column-scaled Jacobian.
RCOND = math.sqrt(np.finfo(float).eps)
#: Loading on a null direction above which a parameter is unidentified.
LOADING = math.sqrt(RCOND)
#: Ljung--Box lags and level of the decision to widen the standard errors (the
#: whiteness check's defaults, :class:`ident.thresholds.Thresholds`).
WHITENESS_LAGS = 25
WHITENESS_ALPHA = 0.002
#: Largest lag-1 autocorrelation the bandwidth rule uses.
RHO_MAX = 0.97


def _scaled_svd(J: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray] | None:
    """``(D, s, Vt, null)`` of ``J D^-1``, or None when ``J`` is not finite."""
    if not np.all(np.isfinite(J)):
        return None
    D = np.sqrt(np.sum(J * J, axis=0))
    dead = ~(D > 0.0)
    Js = J / np.where(dead, 1.0, D)
    Js[:, dead] = 0.0
    p = J.shape[1]
    try:
        # a tall J: the singular values and right vectors of its triangular factor
        # (Householder QR, backward stable as the SVD, which would make one itself)
        # without forming the left vectors, which are never used: several times faster
        R = np.linalg.qr(Js, mode="r") if J.shape[0] > p else Js
        _, s, Vt = np.linalg.svd(R, full_matrices=False)
    except np.linalg.LinAlgError:
        return None
    if s.size < p:  # fewer residuals than parameters: the missing directions are null
        Vt_full = np.linalg.svd(np.vstack([Js, np.zeros((p - s.size, p))]))[2]
        s = np.r_[s, np.zeros(p - s.size)]
        Vt = Vt_full
    smax = float(s[0]) if s.size else 0.0
    null = s <= RCOND * smax if smax > 0 else np.ones(s.size, bool)
    return D, s, Vt, null


def unidentified(J: NDArray) -> NDArray:
    """Mask of the parameters the Jacobian ``J`` does not determine (see Notes)."""
    out = _scaled_svd(J)
    if out is None:
        return np.ones(J.shape[1], bool)
    D, _, Vt, null = out
    bad = ~(D > 0.0)
    if null.any():
        bad |= np.any(np.abs(Vt[null].T) > LOADING, axis=1)
    return bad


def _bread(J: NDArray) -> tuple[NDArray, NDArray] | None:
    """``(J^T J)^-1`` on the identified parameters (inf/0 for the others) and the mask."""
    out = _scaled_svd(J)
    if out is None:
        return None
    D, s, Vt, null = out
    bad = ~(D > 0.0)
    if null.any():
        bad |= np.any(np.abs(Vt[null].T) > LOADING, axis=1)
    keep = ~null
    Vk = Vt[keep].T / s[keep]
    inv = Vk @ Vk.T
    Dsafe = np.where(bad, 1.0, D)
    inv = inv / np.outer(Dsafe, Dsafe)
    inv[bad, :] = 0.0
    inv[:, bad] = 0.0
    inv[np.flatnonzero(bad), np.flatnonzero(bad)] = math.inf
    return inv, bad


def jacobian_covariance(J: NDArray, sigma: float) -> NDArray:
    """``sigma^2 (J^T J)^-1``: infinite variance where the data determine nothing.

    Parameters
    ----------
    J : ndarray, shape (n, p)
        Jacobian of the residuals at the solution.
    sigma : float
        Residual standard deviation, data units.

    Returns
    -------
    ndarray, shape (p, p)
        The covariance; an unidentified parameter (module Notes) has variance ``inf``
        and covariance 0 with the others; all NaN when ``J`` or ``sigma`` is not
        finite.
    """
    p = J.shape[1]
    if not math.isfinite(sigma):
        return np.full((p, p), np.nan)
    out = _bread(J)
    if out is None:
        return np.full((p, p), np.nan)
    inv, bad = out
    cov = inv * sigma**2
    cov[np.flatnonzero(bad), np.flatnonzero(bad)] = math.inf
    return cov


def residual_series(series: NDArray, mask: NDArray) -> list[NDArray]:
    """Row positions (into the masked residual vector) of each residual series.

    Parameters
    ----------
    series : ndarray of int, shape (n, k)
        Series id of every residual (e.g. ``stretch * k + axis``).
    mask : ndarray of bool, shape (n, k)
        Which residuals were fitted (the masked vector is ``r[mask]``, row-major).
    """
    ids = series[mask]
    order = np.argsort(ids, kind="stable")
    cuts = np.flatnonzero(np.diff(ids[order])) + 1
    return [g for g in np.split(order, cuts) if g.size]


def andrews_bandwidth(r: NDArray, groups: list[NDArray]) -> float:
    """Bartlett-kernel bandwidth ``L`` from the pooled lag-1 autocorrelation (Notes)."""
    num = den = 0.0
    n_tot = 0
    for g in groups:
        e = r[g] - r[g].mean()
        if e.size < 3:
            continue
        num += float(e[1:] @ e[:-1])
        den += float(e[:-1] @ e[:-1])
        n_tot += e.size
    if den <= 0 or not groups:
        return 0.0
    rho = min(max(num / den, -RHO_MAX), RHO_MAX)
    n = n_tot / max(sum(g.size >= 3 for g in groups), 1)
    alpha = 4.0 * rho**2 / (1.0 - rho**2) ** 2
    return float(min(1.1447 * (alpha * n) ** (1.0 / 3.0), n / 2.0))


def newey_west_covariance(
    J: NDArray, r: NDArray, groups: list[NDArray], bandwidth: float | None = None
) -> tuple[NDArray, float]:
    """HAC sandwich ``B (sum_l w_l (G_l + G_l^T)) B`` with ``B = (J^T J)^-1``.

    Parameters
    ----------
    J : ndarray, shape (n, p)
        Jacobian of the residuals.
    r : ndarray, shape (n,)
        Residuals.
    groups : list of ndarray of int
        Rows of each residual series in time order (:func:`residual_series`); lags
        never cross series.
    bandwidth : float, optional
        Bartlett bandwidth ``L`` in samples (default :func:`andrews_bandwidth`).

    Returns
    -------
    cov : ndarray, shape (p, p)
        Unidentified parameters keep variance ``inf`` (see :func:`jacobian_covariance`);
        the meat carries the small-sample factor ``n / (n - p)``.
    bandwidth : float
    """
    n, p = J.shape
    out = _bread(J)
    if out is None or not np.all(np.isfinite(r)):
        return np.full((p, p), np.nan), math.nan
    B, bad = out
    L = andrews_bandwidth(r, groups) if bandwidth is None else float(bandwidth)
    scores = J * r[:, None]
    meat = scores.T @ scores
    lmax = int(math.floor(L))
    for g in groups:
        sg = scores[g]
        for lag in range(1, min(lmax, sg.shape[0] - 1) + 1):
            w = 1.0 - lag / (L + 1.0)
            G = sg[lag:].T @ sg[:-lag]
            meat += w * (G + G.T)
    meat *= n / max(n - p, 1)
    Bf = np.where(np.isfinite(B), B, 0.0)
    cov = Bf @ meat @ Bf
    cov[np.flatnonzero(bad), np.flatnonzero(bad)] = math.inf
    return cov, L


def residual_whiteness(
    r: NDArray, groups: list[NDArray], *, lags: int = WHITENESS_LAGS, alpha: float = WHITENESS_ALPHA
) -> tuple[float, int, bool]:
    """Pooled Ljung--Box ``(Q, dof, rejects)`` over the residual series long enough.

    Series shorter than ``2 lags + 5`` are skipped; ``rejects`` is False when none is
    long enough.
    """
    q, dof = 0.0, 0
    for g in groups:
        e = r[g]
        if e.size < 2 * lags + 5 or not np.all(np.isfinite(e)):
            continue
        qi = st.ljung_box(e, lags)
        if not math.isfinite(qi):
            continue
        q += qi
        dof += lags
    if dof == 0:
        return 0.0, 0, False
    return q, dof, bool(q > st.ljung_box_critical(alpha, dof))
