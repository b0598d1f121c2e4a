"""stats: every statistical formula ident uses, defined once.

``information_criteria``, :func:`aic`, :func:`bic`
    Gaussian (profile) likelihood criteria from a residual sum of squares.
:func:`acf`, :func:`ljung_box`, :func:`ljung_box_pvalue`
    Residual autocorrelation and the Ljung--Box portmanteau test.
:data:`REL_NOISE_FLOOR`, :func:`signal_scale`, :func:`noise_floor`, :func:`is_noise_free`
    The one definition of "noise-free" data: a residual standard deviation at or
    below ``REL_NOISE_FLOOR`` (1e-6) times the signal's spread.
:func:`robust_scale`
    The normal-consistent median absolute deviation.

Every function is pure and takes numbers or numpy arrays; none imports another stage
of the pipeline, so any stage may use it.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats as _sps

__all__ = [
    "MAD_TO_SIGMA",
    "REL_NOISE_FLOOR",
    "acf",
    "aic",
    "bic",
    "information_criteria",
    "is_noise_free",
    "ljung_box",
    "ljung_box_critical",
    "ljung_box_pvalue",
    "noise_floor",
    "robust_scale",
    "signal_scale",
]

#: Relative noise floor: residuals at or below this fraction of the signal's spread
#: are float rounding (JSON round trips, arithmetic), not noise. Noise-free data are
#: recovered to this relative precision (the project's 1e-6 bar).
REL_NOISE_FLOOR = 1e-6

#: ``1 / Phi^-1(3/4)``: the median absolute deviation of a normal sample times this
#: is its standard deviation.
MAD_TO_SIGMA = 1.482602218505602


# --------------------------------------------------------------------------- information criteria


def _log_likelihood_term(sse: float, nobs: int, sse_floor: float) -> float:
    if nobs <= 0:
        raise ValueError(f"nobs must be >= 1, got {nobs}")
    return nobs * math.log(max(float(sse), float(sse_floor), 1e-300) / nobs)


def aic(sse: float, nobs: int, k: int, *, sse_floor: float = 0.0) -> float:
    """Akaike information criterion of a least-squares fit with Gaussian errors.

    Parameters
    ----------
    sse : float
        Residual sum of squares, in the squared data units (>= 0).
    nobs : int
        Number of scalar residuals (>= 1).
    k : int
        Number of free parameters.
    sse_floor : float, optional
        Lower bound applied to ``sse`` (e.g. ``nobs * noise_floor**2``), so that two
        noise-free fits compare by their parameter counts, not by float rounding.

    Returns
    -------
    float
        ``nobs ln(sse / nobs) + 2 k`` (the constant of the likelihood dropped).

    Examples
    --------
    >>> round(aic(4.0, 4, 2), 12)
    4.0
    """
    return _log_likelihood_term(sse, nobs, sse_floor) + 2.0 * k


def bic(sse: float, nobs: int, k: int, *, sse_floor: float = 0.0) -> float:
    """Bayesian (Schwarz) information criterion, ``nobs ln(sse / nobs) + k ln(nobs)``.

    Parameters are those of :func:`aic`.

    Examples
    --------
    >>> round(bic(4.0, 4, 2), 12) == round(2 * math.log(4), 12)
    True
    """
    return _log_likelihood_term(sse, nobs, sse_floor) + k * math.log(nobs)


def information_criteria(
    sse: float, nobs: int, k: int, *, sse_floor: float = 0.0
) -> tuple[float, float]:
    """``(aic, bic)`` of one fit; see :func:`aic` and :func:`bic`."""
    return aic(sse, nobs, k, sse_floor=sse_floor), bic(sse, nobs, k, sse_floor=sse_floor)


# --------------------------------------------------------------------------- autocorrelation


def acf(e: ArrayLike, nlags: int) -> NDArray:
    """Sample autocorrelation ``r(k) = R(k) / R(0)`` at lags 1..nlags.

    Parameters
    ----------
    e : array_like, shape (n,)
        A series in time order (finite values).
    nlags : int
        Largest lag.

    Returns
    -------
    ndarray, shape (nlags,)
        ``R(k) = sum_t (e_t - mean)(e_{t+k} - mean)``; NaN at lags the series cannot
        reach, and everywhere for a constant or too short series.
    """
    e = np.asarray(e, dtype=float)
    n = e.size
    out = np.full(nlags, np.nan)
    if n < 2:
        return out
    d = e - e.mean()
    r0 = float(d @ d)
    if r0 <= 0:
        return out
    m = min(nlags, n - 1)
    if m >= 1:
        # every lag in one pass: R(k) = sum_t d[t + k] d[t] of d padded with m zeros
        lagged = np.correlate(np.concatenate([d, np.zeros(m)]), d, "valid")
        out[:m] = lagged[1:] / r0
    return out


def ljung_box(e: ArrayLike, nlags: int) -> float:
    """Ljung--Box statistic ``Q = N (N + 2) sum_{k=1..h} r_k^2 / (N - k)``.

    Parameters
    ----------
    e : array_like, shape (N,)
        Residuals in time order (finite values), N > nlags.
    nlags : int
        Number of lags ``h``.

    Returns
    -------
    float
        Q; under white noise approximately chi-square with ``h`` degrees of freedom
        (minus the number of fitted ARMA coefficients, none here).

    Notes
    -----
    Ljung, G. M. and Box, G. E. P. (1978), "On a measure of lack of fit in time series
    models", Biometrika 65 (2): 297--303. Same statistic as statsmodels'
    ``acorr_ljungbox`` (``lb_stat``).
    """
    e = np.asarray(e, dtype=float)
    n = e.size
    if n <= nlags:
        raise ValueError(f"ljung_box needs more than {nlags} values, got {n}")
    r = acf(e, nlags)
    k = np.arange(1, nlags + 1)
    return float(n * (n + 2) * np.sum(r**2 / (n - k)))


def ljung_box_pvalue(q: float, dof: int) -> float:
    """Upper-tail chi-square probability of a Ljung--Box statistic ``q``."""
    return float(_sps.chi2.sf(q, dof))


def ljung_box_critical(alpha: float, dof: int) -> float:
    """The value of Q that white residuals exceed with probability ``alpha``.

    Every fit and refit asks it for the same few ``(alpha, dof)``; the quantile is
    kept (:func:`_chi2_isf`) instead of inverting the distribution each time.
    """
    return _chi2_isf(float(alpha), int(dof))


@functools.lru_cache(maxsize=256)
def _chi2_isf(alpha: float, dof: int) -> float:
    return float(_sps.chi2.isf(alpha, dof))


# --------------------------------------------------------------------------- noise floor


def signal_scale(y: ArrayLike) -> float:
    """Spread of the data: RMS about each column's mean, over the finite entries.

    Parameters
    ----------
    y : array_like, shape (n,) or (n, k)

    Returns
    -------
    float
        ``sqrt(sum (y - mean_col)^2 / N)``; for data that never change, their RMS
        about zero; 1.0 when that is zero too or nothing is finite (so that a relative
        floor is never zero). In the data's units.
    """
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.size and np.isfinite(np.sum(y)):  # every entry finite (the usual case):
        # the same sums as below, without the masks
        dev = y - y.sum(axis=0) / y.shape[0]
        s = float(np.sqrt(np.sum(dev**2) / y.size))
        if s == 0.0:
            s = float(np.sqrt(np.sum(y**2) / y.size))
        return s or 1.0
    finite = np.isfinite(y)
    if not finite.any():
        return 1.0
    n = finite.sum(axis=0)
    mean = np.where(finite, y, 0.0).sum(axis=0) / np.maximum(n, 1)
    dev = np.where(finite, y - mean, 0.0)
    s = float(np.sqrt(np.sum(dev**2) / finite.sum()))
    if s == 0.0:
        s = float(np.sqrt(np.sum(np.where(finite, y, 0.0) ** 2) / finite.sum()))
    return s or 1.0


def noise_floor(y: ArrayLike, rel: float = REL_NOISE_FLOOR) -> float:
    """Smallest meaningful residual standard deviation, ``rel * signal_scale(y)``."""
    return rel * signal_scale(y)


def is_noise_free(sigma: float, y: ArrayLike, rel: float = REL_NOISE_FLOOR) -> bool:
    """True when a residual standard deviation ``sigma`` is float rounding of ``y``.

    Parameters
    ----------
    sigma : float
        Residual standard deviation of a fit, in the data's units.
    y : array_like
        The fitted data.
    rel : float, optional
        Relative floor (default :data:`REL_NOISE_FLOOR`).

    Examples
    --------
    >>> is_noise_free(1e-9, [0.0, 100.0]), is_noise_free(1e-3, [0.0, 100.0])
    (True, False)
    """
    return bool(float(sigma) <= noise_floor(y, rel))


def robust_scale(x: ArrayLike, *, center: bool = True) -> float:
    """Normal-consistent median absolute deviation, ``1.4826 median |x - median(x)|``.

    Parameters
    ----------
    x : array_like
        Values (NaN ignored).
    center : bool, optional
        Subtract the median first (default); ``False`` for residuals known to have
        zero mean (``1.4826 median |x|``).

    Returns
    -------
    float
        The standard deviation of ``x`` if it is normal, insensitive to up to half the
        values being outliers; NaN for no finite values.

    Examples
    --------
    >>> robust_scale([1.0, 2.0, 3.0, 4.0, 100.0])
    1.482602218505602
    """
    x = np.asarray(x, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan
    d = x - np.median(x) if center else x
    return MAD_TO_SIGMA * float(np.median(np.abs(d)))
