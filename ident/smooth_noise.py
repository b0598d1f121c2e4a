"""Noise estimated from the data: measurement noise and process noise (smooth stage, part 3).

The measurement variance ``R`` comes from a robust estimate over high-order divided
differences (:func:`estimate_noise`); the process noise ``q`` maximises the filter's
log-likelihood (innovations form) given ``R``, per axis: a log-spaced grid over the
filter's bandwidth, then parabolic refinement (:func:`_search_q`). On regularly
sampled data the likelihood is the steady-state filter's (:func:`_steady_scores`:
one all-pole filter per bandwidth over the d-th differences); otherwise, and for
method ``"filterpy"``, the exact filter's.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

import numpy as np
from numpy.lib.stride_tricks import as_strided
from numpy.typing import ArrayLike, NDArray

from ident.errors import InsufficientDataError, InvalidDataError
from ident.smooth_kalman import (
    JUMP_SIGMA,
    _check_time,
    _counted,
    _Data,
    _Pass,
    _rdiag,
    _transition,
)
from ident.smooth_steady import (
    _allpole,
    _forward,
    _steady_covariance,
    _unit_steady,
)
from ident.stats import MAD_TO_SIGMA, noise_floor, robust_scale

__all__ = ["estimate_noise"]

# process-noise search: the filter's bandwidth b = (q dt^(2d-1) / R)^(1/(2d)), roughly
# the inverse of its memory in samples, is searched over these decades
_LOG10_BANDWIDTH = (-3.0, 2.0)
_GRID_STEP = 0.5  # decades between grid points
_PARABOLA_STEPS = 2  # refinements of the best grid point
# the capped normalised squared innovation in the search's log-likelihood
_SEARCH_CAP = JUMP_SIGMA**2
# at most this many samples go through filterpy per log-likelihood evaluation
_SEARCH_BUDGET = 4000
_SEARCH_WINDOW = 1000
# ... and a regular trace longer than this is searched over windows of the second length
_SEARCH_MAX = 50_000
_SEARCH_LONG_WINDOW = 10_000
# ... and the search's steady-state stretches start after at most this burn-in (the
# likelihood of slow filters is then a close approximation)
_SEARCH_BURN = 100
# ... and a trace shorter than this (plus the state's size) is searched in one batched
# pass over the samples (_batch_loglik), all process noises at once
_BATCH_BELOW = 200


# E[r^2 | |r| < c] / sigma^2 for a standard normal r: undoes the trimming's shrinkage
_TRIM_C = 3.0
_TRIM_CORR = 1.0 - 2.0 * _TRIM_C * math.exp(-0.5 * _TRIM_C**2) / math.sqrt(2.0 * math.pi) / (
    math.erf(_TRIM_C / math.sqrt(2.0))
)


def _difference_residuals(t: NDArray, z: NDArray, order: int) -> NDArray:
    """Divided differences of ``order``, scaled to unit noise gain, shape (k, n - order).

    Axis-major (one contiguous row per axis of ``z``, shape (n, k)): every pass runs
    along the samples.
    """
    m = t.size - order
    # w[j, s] = 1 / prod_{i != j} (t[s + j] - t[s + i]), divided in the order of i (a
    # division by the 1.0 put at i = j leaves it as it is): one pass per i, all j at once
    step = t.strides[0]  # win[j, s] = t[s + j], shape (order + 1, m)
    win = as_strided(t, shape=(order + 1, m), strides=(step, step), writeable=False)
    w = np.ones((order + 1, m))
    for i in range(order + 1):
        den = win - win[i]
        den[i] = 1.0
        w /= den
    if order < 7:  # the norm summed in order, as numpy's reduction of so few terms does
        norm = w[0] * w[0]
        for j in range(1, order + 1):
            norm += w[j] * w[j]
        np.sqrt(norm, out=norm)
    else:
        norm = np.linalg.norm(np.ascontiguousarray(w.T), axis=1)
    w /= norm
    zt = np.ascontiguousarray(z.T)  # (k, n)
    r = np.zeros((z.shape[1], m))
    for j in range(order + 1):
        r += w[j] * zt[:, j : j + m]
    return r


def _robust_std(r: NDArray) -> float:
    """Standard deviation of zero-mean ``r``: MAD, then two passes of a 3-sigma trim."""
    r = r[np.isfinite(r)]
    if r.size == 0:
        return math.nan
    s = robust_scale(r, center=False)
    for _ in range(2):
        if s <= 0.0:
            break
        kept = r[np.abs(r) < _TRIM_C * s]
        s = math.sqrt(float(np.mean(kept**2)) / _TRIM_CORR)
    return s


def _median_rows(x: NDArray) -> NDArray:
    """``np.median(x, axis=1)`` of ``x`` (k, m), from one partition (NaN rows: NaN)."""
    m = x.shape[1]
    h = m // 2
    kth = [h, m - 1] if m % 2 else [h - 1, h, m - 1]
    part = np.partition(x, kth, axis=1)
    # the mean of the middle two as np.median takes it: their sum, halved
    med = part[:, h] if m % 2 else (part[:, h - 1] + part[:, h]) / 2.0
    return np.where(np.isnan(part[:, -1]), np.nan, med)


def _robust_std_rows(r: NDArray) -> NDArray:
    """:func:`_robust_std` of each row of a finite ``r`` (k, m), all at once."""
    ra = np.abs(r)
    s = MAD_TO_SIGMA * _median_rows(ra)
    with np.errstate(over="ignore"):  # an absurd sample (1e308) squares to inf: trimmed below
        r2 = r * r
    for _ in range(2):
        live = s > 0.0
        if not live.any():
            break
        kept = ra < (_TRIM_C * s)[:, None]
        # summed in sample order (as a reduction over the samples of (m, k) columns
        # does: the estimate stays the same to the bit)
        total = np.cumsum(np.where(kept, r2, 0.0), axis=1)[:, -1]
        mean = total / np.maximum(np.count_nonzero(kept, axis=1), 1)
        s = np.where(live, np.sqrt(mean / _TRIM_CORR), s)
    return s


#: Within :func:`shared_estimates`: the estimates made so far, (t, z, (order, 1-D), result).
_SHARED: ContextVar[list | None] = ContextVar("ident_shared_noise_estimates", default=None)
_SHARED_MAX = 8


@contextmanager
def shared_estimates() -> Iterator[None]:
    """Within it, :func:`estimate_noise` on the same samples again returns the same result.

    One entity's event detection estimates the noise of the same columns in several
    places (the duplicate test, the smoother, the kick test); inside this context the
    divided differences are taken once per distinct input (samples compared bit for
    bit, so the result is what the estimate gives). Outside it nothing is kept.
    """
    token = _SHARED.set([])
    try:
        yield
    finally:
        _SHARED.reset(token)


def _same_bits(a: NDArray, b: NDArray) -> bool:
    return a.shape == b.shape and np.array_equal(
        np.ascontiguousarray(a).view(np.uint64), np.ascontiguousarray(b).view(np.uint64)
    )


def estimate_noise(t: ArrayLike, z: ArrayLike, *, order: int = 3) -> NDArray | float:
    """Measurement-noise standard deviation of a sampled smooth signal.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s, strictly increasing (irregular steps are fine).
    z : array_like, shape (n,) or (n, k)
        Measurements (any units; m for positions, m/s for velocities). Non-finite
        samples are left out.
    order : int, optional
        Order of the divided differences (>= 1). The signal's own ``order``-th
        derivative must be small against the noise over ``order`` steps: 3 suits
        velocities of first-order responses, 4 positions.

    Returns
    -------
    float or ndarray, shape (k,)
        Noise standard deviation in the units of ``z`` (a float for 1-D ``z``).

    Raises
    ------
    InvalidDataError
        Non-increasing times, or ``t`` and ``z`` of different lengths.
    InsufficientDataError
        Fewer than ``order + 2`` finite samples.

    Notes
    -----
    Each window of ``order + 1`` consecutive finite samples gives the divided
    difference ``sum_j w_j z_j`` with ``w_j = 1 / prod_{i != j} (t_j - t_i)``, which
    cancels every polynomial of degree below ``order``; scaled by ``1 / ||w||`` its
    noise part has the noise's variance. The scale of these residuals is taken
    robustly (median absolute deviation, then a 3-sigma trimmed second moment with its
    Gaussian correction), so command changes, outliers and jumps, which spoil a few
    windows, do not inflate it.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> t = np.arange(0.0, 60.0, 0.1)
    >>> v = 441.0 * (1.0 - np.exp(-t / 2.29)) + 5.0 * rng.standard_normal(t.size)
    >>> round(float(estimate_noise(t, v)), 1)  # the truth: 5 m/s
    5.1
    """
    t = np.asarray(t, dtype=float)
    z = np.asarray(z, dtype=float)
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    one_d = z.ndim == 1
    z2 = z[:, None] if one_d else z
    if t.ndim != 1 or z2.ndim != 2 or z2.shape[0] != t.size:
        raise InvalidDataError(
            f"time has shape {t.shape} and measurements {z.shape}: expected (n,) and (n,) or (n, k)"
        )
    shared = _SHARED.get()
    if shared is None:
        _check_time(t)
        return _estimate(t, z2, order, one_d)
    for st, sz, so, res in shared:  # (st passed the time check)
        if so == (order, one_d) and _same_bits(st, t) and _same_bits(sz, z2):
            return res if one_d else res.copy()
    _check_time(t)
    res = _estimate(t, z2, order, one_d)
    if len(shared) < _SHARED_MAX:
        shared.append((t.copy(), z2.copy(), (order, one_d), res if one_d else res.copy()))
    return res


def _estimate(t: NDArray, z2: NDArray, order: int, one_d: bool) -> NDArray | float:
    """:func:`estimate_noise` of checked inputs (``z2``: shape (n, k))."""
    out = np.empty(z2.shape[1])
    if z2.shape[0] >= order + 2 and np.isfinite(z2).all():  # every axis at once
        out[:] = _robust_std_rows(_difference_residuals(t, z2, order))
        return float(out[0]) if one_d else out
    for a in range(z2.shape[1]):
        keep = np.isfinite(z2[:, a])
        if keep.sum() < order + 2:
            raise InsufficientDataError(
                f"noise estimate needs at least {order + 2} finite samples, axis {a} has "
                f"{int(keep.sum())}"
            )
        r = _difference_residuals(t[keep], z2[keep, a : a + 1], order)
        out[a] = _robust_std(r[0])
    return float(out[0]) if one_d else out


def _loglik(data: _Data, fw: _Pass, cap: float | None) -> NDArray:
    """Log-likelihood of each axis: its counted samples' innovations, (k,)."""
    use = _counted(data)
    if fw.mahal is None:  # one measured quantity: the squared normalised innovations
        mahal = np.square(fw.zn[:, 0, use])
    else:
        mahal = fw.mahal[:, use]
    if cap is not None:
        np.minimum(mahal, cap, out=mahal)
    total = np.sum(mahal, axis=1)
    for lo, hi, logdet in fw.logdet:
        u = use[lo:hi]
        total += (
            logdet[:, 0] * np.count_nonzero(u) if logdet.shape[1] == 1 else logdet[:, u].sum(axis=1)
        )
    return -0.5 * total


def _bandwidth_to_q(data: _Data, log10_b: NDArray) -> NDArray:
    """Jerk PSD from the dimensionless bandwidth ``b = (q dt^(2d-1) / R)^(1/(2d))``."""
    d = data.d
    return 10.0 ** (2 * d * log10_b) * data.r_var[:, 0] / data.dt0 ** (2 * d - 1)


def _search_views(data: _Data) -> list[_Data]:
    """The data the process-noise search evaluates: all of it, or evenly spaced windows.

    Windows when filterpy would take more than :data:`_SEARCH_BUDGET` samples per
    evaluation (irregular data), or the trace exceeds :data:`_SEARCH_MAX` samples.
    """
    joined = data.usable & np.r_[False, data.usable[:-1]] & data.regular
    irregular = data.n - int(joined.sum())
    if irregular > _SEARCH_BUDGET // 2 and data.n > _SEARCH_BUDGET:
        count, length = _SEARCH_BUDGET // _SEARCH_WINDOW, _SEARCH_WINDOW
    elif data.n > _SEARCH_MAX:
        count, length = _SEARCH_MAX // _SEARCH_LONG_WINDOW, _SEARCH_LONG_WINDOW
    else:
        return [data]
    starts = np.linspace(0, data.n - length, count).astype(int)
    return [_window(data, int(s), int(s) + length) for s in starts]


def _window(data: _Data, lo: int, hi: int) -> _Data:
    w = object.__new__(_Data)
    w.t, w.n, w.dt = data.t[lo:hi], hi - lo, data.dt[lo:hi].copy()
    w.dt[0] = np.nan
    w.z, w.k, w.m, w.d, w.H = data.z[lo:hi], data.k, data.m, data.d, data.H
    w.zt = data.zt[:, :, lo:hi]
    w.r_var, w.ref, w.ok = data.r_var, data.ref, data.ok[lo:hi]
    w.dt0, w.regular = data.dt0, data.regular[lo:hi].copy()
    w.regular[0] = False
    w.skip = data.skip[lo:hi]
    w.inflate = {i - lo: v for i, v in data.inflate.items() if lo < i < hi}
    w.reset = {i - lo for i in data.reset if lo < i < hi}
    w.cleared = set()
    w.steady_hint = {}
    w.diffuse = data.diffuse
    return w


def _batch_loglik(data: _Data, q: NDArray, cap: float) -> NDArray:
    """Capped log-likelihoods of one fresh Kalman filter per row of ``q`` (g, k): (g, k).

    The filter filterpy's ``batch_filter`` runs from the diffuse prior over the whole
    trace (predict, then a Joseph-form update at usable samples), and the terms
    :func:`_loglik` sums, for all rows and axes at once (the axes are independent
    blocks of filterpy's state): the search's grid in one pass over the samples
    instead of one filterpy run per grid point. Equal to those runs to rounding.
    """
    g, k, d, m, n = q.shape[0], data.k, data.d, data.m, data.n
    dt = data.dt.copy()
    dt[0] = 0.0  # a fresh start: the first step only updates the prior
    F, Q1 = _transition(dt, d)  # (n, d, d)
    Qs = q[:, None, :, None, None] * Q1[None, :, None]  # (g, n, k, d, d)
    for i, add in data.inflate.items():  # as _step_matrices: jumps inflate Q
        if 0 < i < n:
            Qs[:, i] += add[:, :, None] * np.eye(d)
    H, R = data.H, _rdiag(data)  # (m, d), (k, m, m)
    x = np.broadcast_to(data.first_state(0), (g, k, d)).copy()
    P = np.broadcast_to(data.diffuse[:, :, None] * np.eye(d), (g, k, d, d)).copy()
    eye = np.eye(d)
    use, counted = data.usable, _counted(data)
    total = np.zeros((g, k))
    for i in range(n):
        Fi = F[i]  # (d, d)
        x = x @ Fi.T
        P = Fi @ P @ Fi.T + Qs[:, i]
        if not use[i]:
            continue
        nu = data.z[i] - x @ H.T  # (g, k, m)
        PHT = P @ H.T  # (g, k, d, m)
        S = H @ PHT + R
        SI = 1.0 / S if m == 1 else np.linalg.inv(S)
        if counted[i]:
            if m == 1:
                mahal = np.square(nu[..., 0] / np.sqrt(S[..., 0, 0]))
                logdet = np.log(2.0 * np.pi * S[..., 0, 0])
            else:
                mahal = np.einsum("gki,gkij,gkj->gk", nu, SI, nu)
                logdet = np.linalg.slogdet(2.0 * np.pi * S)[1]
            total -= 0.5 * (np.minimum(mahal, cap) + logdet)
        K = PHT @ SI
        x = x + np.einsum("gkdm,gkm->gkd", K, nu)
        IKH = eye - K @ H
        P = IKH @ P @ np.swapaxes(IKH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
    return total


def _steady_runs(data: _Data) -> list[NDArray] | None:
    """The d-th differences of the measurements over runs a steady filter can take.

    A run is a stretch of usable samples joined by regular steps and not re-opened by
    a jump; each gives ``np.diff(z, d)``, shape (k, length - d). None when these
    leave out more than half of the samples (an irregular trace), or for more than
    one measured quantity.
    """
    if data.m != 1:
        return None
    d, use = data.d, data.usable
    joined = use & data.regular
    joined[0] = False
    joined[1:] &= use[:-1]
    for i in (*data.inflate, *data.reset):
        if 0 <= i < data.n:
            joined[i] = False
    starts = np.flatnonzero(use & ~joined)
    ends = [*starts[1:].tolist(), data.n]
    runs, counted = [], 0
    z = data.zt[:, 0, :]  # (k, n)
    for a, b in zip(starts.tolist(), ends, strict=True):
        # a run ends at the first sample not joined to its predecessor
        cut = np.flatnonzero(~joined[a + 1 : b])
        stop = a + 1 + (int(cut[0]) if cut.size else b - a - 1)
        if stop - a > d:
            runs.append(np.diff(z[:, a:stop], d, axis=1))
            counted += stop - a - d
    if counted == 0 or counted < 0.5 * (int(use.sum()) - d):
        return None
    return runs


def _steady_scores(data: _Data, runs: list[NDArray], rows: list[NDArray], cap: float) -> list:
    """Capped log-likelihoods (k,) of the steady filter at each row of bandwidths.

    The steady filter's innovations of a scalar measurement are the all-pole filter
    ``1 / det(I - A z^-1)`` of the measurements' d-th differences (its innovation
    transfer function is ``det(zI - F) / det(zI - A)``, and ``det(zI - F) = (z - 1)^d``),
    started as if the first ``d`` samples of each run had been predicted exactly:
    one :func:`scipy.signal.lfilter` call per bandwidth over all axes and samples.
    """
    k, d = data.k, data.d
    flat = np.concatenate(rows)  # (rows x axes): row-major
    vals = flat.tolist()
    if not all(map(math.isfinite, vals)):  # (np.unique's order of NaN)
        return _steady_scores_general(data, runs, rows, cap)
    uniq_vals = sorted(set(vals))  # np.unique's values, in its order
    slot = {v: u for u, v in enumerate(uniq_vals)}
    inverse = [slot[v] for v in vals]
    den, s_unit = _unit_steady(d, np.array(uniq_vals))
    S = (s_unit[inverse].reshape(len(rows), k) * data.r_var[:, 0]).ravel()
    members: list[list[int]] = [[] for _ in uniq_vals]
    for f, u in enumerate(inverse):
        members[u].append(f)
    # a group of all the axes in order (a grid point shared by every axis) is a slice
    # filtered from the differences themselves
    groups = [np.array(sel) for sel in members]
    whole = [
        slice(sel[0], sel[0] + k)
        if len(sel) == k and sel[0] % k == 0 and sel[-1] == sel[0] + k - 1
        else None
        for sel in members
    ]
    return _steady_totals(runs, groups, whole, den, S, k, cap)


def _steady_scores_general(data: _Data, runs: list[NDArray], rows: list[NDArray], cap: float):
    """:func:`_steady_scores` of any rows (NaN too), grouped by :func:`numpy.unique`."""
    k, d = data.k, data.d
    flat = np.concatenate(rows)
    uniq, inverse = np.unique(flat, return_inverse=True)
    den, s_unit = _unit_steady(d, uniq)
    S = np.tile(data.r_var[:, 0], len(rows)) * s_unit[inverse]
    groups = [np.flatnonzero(inverse == u) for u in range(uniq.size)]
    whole = [
        slice(int(sel[0]), int(sel[0]) + k)
        if sel.size == k and np.array_equal(sel, sel[0] + np.arange(k)) and sel[0] % k == 0
        else None
        for sel in groups
    ]
    return _steady_totals(runs, groups, whole, den, S, k, cap)


def _steady_totals(
    runs: list[NDArray],
    groups: list[NDArray],
    whole: list[slice | None],
    den: NDArray,
    S: NDArray,
    k: int,
    cap: float,
) -> list:
    """:func:`_steady_scores`' sums: each group's rows of innovations, capped and summed.

    ``groups``: the flat (row x axis) entries of each distinct bandwidth (``whole``:
    their slice when they are one row's axes in order), ``den``: its filter, ``S``:
    the steady innovation variance of each entry.
    """
    total = np.zeros(S.size)
    log_term = np.log(2.0 * np.pi * S)
    S_col = S[:, None]
    for w in runs:
        nu = np.empty((S.size, w.shape[1]))
        for u, sel in enumerate(groups):
            if whole[u] is not None:
                nu[whole[u]] = _allpole(den[u], w)
            else:
                nu[sel] = _allpole(den[u], w[sel % k])
        # min(nu^2 / S, cap), in place (one buffer per run, not three)
        np.multiply(nu, nu, out=nu)
        np.divide(nu, S_col, out=nu)
        np.minimum(nu, cap, out=nu)
        total -= 0.5 * (np.sum(nu, axis=1) + w.shape[1] * log_term)
    return list(total.reshape(-1, k))


def _parabola_step(x: list[float], y: list[float]) -> float:
    """The next bandwidth of one axis: the vertex of the parabola through the best point.

    ``x``, ``y``: the bandwidths evaluated so far and their log-likelihoods (``-inf``
    where not finite). The parabola runs through the best point (the first of equal
    ones, the points ordered by bandwidth, stably) and its neighbours, its vertex
    clipped to them; at a bound of the search, the bound; where the parabola is
    degenerate, the best point.
    """
    pts = sorted(zip(x, y, strict=True), key=lambda p: p[0])
    j = max(range(len(pts)), key=lambda i: pts[i][1])
    if not 0 < j < len(pts) - 1:  # at a bound of the search: stay there
        return pts[j][0]
    (x0, y0), (x1, y1), (x2, y2) = pts[j - 1 : j + 2]
    den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
    if not (math.isfinite(den) and den != 0.0):
        return x1
    num = (x1 - x0) * (x1 - x0) * (y1 - y2) - (x1 - x2) * (x1 - x2) * (y1 - y0)
    return min(max(x1 - 0.5 * num / den, x0), x2)


def _search_q(data: _Data, method: str) -> NDArray:
    """Per-axis process noise maximising the (capped) log-likelihood."""
    k = data.k
    runs = _steady_runs(data) if method != "filterpy" else None
    views = _search_views(data) if runs is None else []
    # method auto on a short trace the steady-state search cannot take (irregular): the
    # exact filter over all of it, which _batch_loglik runs for many process noises at once
    batched = method == "auto" and all(v.n < v.d + 1 + _BATCH_BELOW for v in views)

    def scores(rows: list[NDArray]) -> list[NDArray]:
        if runs is not None:
            return _steady_scores(data, runs, rows, _SEARCH_CAP)
        qs = np.array([_bandwidth_to_q(data, r) for r in rows])  # (g, k)
        if batched:
            total = sum(_batch_loglik(v, qs, _SEARCH_CAP) for v in views)
            return list(total)
        out = []
        for q in qs:
            total = np.zeros(k)
            for v in views:
                fw = _forward(v, q, method, burn_cap=_SEARCH_BURN)
                total += _loglik(v, fw, _SEARCH_CAP)
            out.append(total)
        return out

    def score(log10_b: NDArray) -> NDArray:
        return scores([log10_b])[0]

    lo_b, hi_b = _LOG10_BANDWIDTH
    grid = np.arange(lo_b, hi_b + 1e-9, _GRID_STEP)
    xs = [np.full(k, g) for g in grid]
    ll = scores(xs)
    # then parabolic steps through the best point and its nearest evaluated neighbours,
    # per axis (a dozen points each: plain floats)
    for _ in range(_PARABOLA_STEPS):
        X = np.array(xs).T.tolist()  # (k, e)
        Y = np.where(np.isfinite(ll), np.array(ll), -np.inf).T.tolist()
        new = np.array([_parabola_step(x, y) for x, y in zip(X, Y, strict=True)])
        xs.append(new)
        ll.append(score(new))
    X, Y = np.array(xs), np.where(np.isfinite(ll), np.array(ll), -np.inf)
    best = X[np.argmax(Y, axis=0), np.arange(k)]
    q = _bandwidth_to_q(data, best)
    if runs is not None:  # the unit filters are cached: their covariances, scaled
        for a in range(k):
            r = float(data.r_var[a, 0])
            key = (float(q[a]), r)
            data.steady_hint[key] = _steady_covariance(data.d, float(best[a]), data.dt0, r)
    return q


def _noise_std(
    name: str, given: ArrayLike | None, t: NDArray, z: NDArray, order: int, keep: NDArray
) -> NDArray:
    """Measurement noise per axis of ``z``: ``given`` (checked), else estimated.

    ``keep``: the samples whose ``z`` is finite (the estimate's samples).
    """
    if given is not None:
        s = np.broadcast_to(np.asarray(given, dtype=float), (z.shape[1],)).copy()
        if not np.all(np.isfinite(s) & (s > 0)):
            raise InvalidDataError(f"{name} must be finite and > 0, got {given!r}")
        return s
    if not keep.all():
        t, z = t[keep], z[keep]
    order = min(order, t.size - 2)  # very short traces: what they allow
    s = np.atleast_1d(estimate_noise(t, z, order=order)).astype(float)
    # noise-free data: the noise floor (ident.stats, one definition) keeps the filter
    # well posed (one scale for all axes: an axis that never moves is as precise as
    # the others)
    return np.maximum(np.nan_to_num(s, nan=0.0), noise_floor(z))
