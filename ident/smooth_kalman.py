"""The smoother's model, its data and the filterpy path (the pipeline's smooth stage, part 1).

:mod:`ident.smooth` chains four parts: this one (the white-noise-jerk model, the
trace prepared for filtering, and the Kalman filter and RTS smoother over any
stretch, regular or not: filterpy's run on the data, and, which method ``"auto"``
uses, filterpy's gains applied to the data), :mod:`ident.smooth_steady` (the steady-state path
for regular stretches, chained state to state to this one), :mod:`ident.smooth_noise`
(measurement and process noise from the data) and :mod:`ident.smooth_glitches` (the
innovation test). filterpy is imported here only.

Notes
-----
The model per axis is a white-noise-jerk (Wiener-process acceleration) model. With
state ``[p, v, a]`` (position measured) or ``[v, a]`` (velocity only) and a step
``dt`` between samples::

    F = [[1, dt, dt^2/2],        Q = q [[dt^5/20, dt^4/8, dt^3/6],
         [0,  1, dt    ],               [dt^4/8,  dt^3/3, dt^2/2],
         [0,  0, 1     ]]               [dt^3/6,  dt^2/2, dt    ]]

(the lower-right 2 x 2 blocks for ``[v, a]``); ``q`` is the jerk's power spectral
density, m^2/s^5. Everything here is internal to the smoother.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from ident.errors import InvalidDataError

#: A normalised innovation beyond this many standard deviations is a glitch.
JUMP_SIGMA = 6.0
#: Steps within this relative tolerance of the median step count as regular.
REGULAR_RTOL = 1e-4


def _check_time(t: NDArray) -> None:
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise InvalidDataError(f"time at sample {bad[0]} is not finite ({t[bad[0]]})")
    step = np.diff(t)
    bad = np.flatnonzero(step <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        what = "repeats" if step[bad[0]] == 0.0 else "goes backwards"
        raise InvalidDataError(
            f"time {what} at sample {i}: t[{i - 1}] = {t[i - 1]!r} s, t[{i}] = {t[i]!r} s"
        )


# --------------------------------------------------------------------------- the model


def _transition(dt: NDArray, d: int) -> tuple[NDArray, NDArray]:
    """State transition ``F`` and unit-intensity process noise ``Q`` per step.

    ``dt`` has shape (n,); returns two arrays of shape (n, d, d). ``dt = 0`` gives
    ``F = I`` and ``Q = 0``.
    """
    dt = np.asarray(dt, dtype=float)
    n = dt.size
    F = np.zeros((n, d, d))
    idx = np.arange(d)
    F[:, idx, idx] = 1.0
    F[:, idx[:-1], idx[1:]] = dt[:, None]
    if d == 3:
        F[:, 0, 2] = 0.5 * dt**2
        c = np.array(
            [
                [1 / 20, 1 / 8, 1 / 6],
                [1 / 8, 1 / 3, 1 / 2],
                [1 / 6, 1 / 2, 1.0],
            ]
        )
        p = np.array([[5, 4, 3], [4, 3, 2], [3, 2, 1]])
    else:
        c = np.array([[1 / 3, 1 / 2], [1 / 2, 1.0]])
        p = np.array([[3, 2], [2, 1]])
    Q = c * dt[:, None, None] ** p
    return F, Q


def _blockdiag(blocks: NDArray) -> NDArray:
    """(..., k, r, c) per-axis blocks -> (..., k r, k c) block-diagonal matrices."""
    *lead, k, r, c = blocks.shape
    out = np.zeros((*lead, k, r, k, c))
    idx = np.arange(k)
    out[..., idx, :, idx, :] = np.moveaxis(blocks, -3, 0)
    return out.reshape(*lead, k * r, k * c)


def _diagblocks(big: NDArray, k: int) -> NDArray:
    """(..., k r, k r) -> its (..., k, r, r) diagonal blocks."""
    *lead, kr, _ = big.shape
    r = kr // k
    idx = np.arange(k)
    return np.moveaxis(big.reshape(*lead, k, r, k, r)[..., idx, :, idx, :], 0, -3)


# --------------------------------------------------------------------------- the data


def _median(x: NDArray) -> float:
    """``np.median`` of a 1-D float array without NaN, by one partition (same value)."""
    n = x.size
    h = n // 2
    if n == 1:
        return float(x[0])
    # regular steps repeat a few values: when the middle one is the value at h, counting
    # finds it without the partition (the same value)
    c = x[h]
    below = int(np.count_nonzero(x < c))
    if below <= h - 1 + n % 2 and h < below + int(np.count_nonzero(x == c)):
        return float(c) if n % 2 else float(0.5 * (c + c))
    if n % 2:
        # two order statistics, not one: numpy selects a single one by another
        # algorithm, 2-3 times slower on regular steps and on random data alike
        return float(np.partition(x, (h, h + 1))[h])
    part = np.partition(x, (h - 1, h))
    return float(0.5 * (part[h - 1] + part[h]))


def _quantile99(x: NDArray) -> NDArray:
    """``np.quantile(x, 0.99, axis=0)`` (linear method, no NaN) by one partition."""
    n = x.shape[0]
    v = 0.99 * (n - 1)
    lo = math.floor(v)
    hi = min(lo + 1, n - 1)
    g = v - lo
    part = np.partition(x, (lo, hi) if hi != lo else lo, axis=0)
    a, b = part[lo], part[hi]
    diff = b - a  # numpy's lerp, term for term
    return b - diff * (1.0 - g) if g >= 0.5 else a + diff * g


class _Data:
    """One trace prepared for filtering (internal; mutable glitch bookkeeping)."""

    def __init__(self, t: NDArray, z: NDArray, d: int, H: NDArray, r_var: NDArray, ref: NDArray):
        self.t = t
        self.n = t.size
        self.dt = np.empty(self.n)
        self.dt[:1] = np.nan
        np.subtract(t[1:], t[:-1], out=self.dt[1:])
        self.z = z  # (n, k, m), centred
        # (k, m, n): z's own memory when z is a view of that layout (as smooth() makes it)
        self.zt = np.ascontiguousarray(z.transpose(1, 2, 0))
        self.k = z.shape[1]
        self.m = z.shape[2]
        self.d = d
        self.H = H  # (m, d)
        self.r_var = r_var  # (k, m)
        self.ref = ref  # (k, m) added back to the measured state components
        self.ok = np.logical_and.reduce(np.isfinite(self.zt.reshape(-1, self.n)), axis=0)
        steps = self.dt[1:]
        self.dt0 = _median(steps) if steps.size else 1.0
        self.regular = np.zeros(self.n, dtype=bool)
        dev = steps - self.dt0
        np.less_equal(np.abs(dev, out=dev), REGULAR_RTOL * self.dt0, out=self.regular[1:])
        self.skip = np.zeros(self.n, dtype=bool)  # outliers: update skipped
        self.inflate: dict[int, NDArray] = {}  # jumps: (k, d) variances added to Q
        self.reset: set[int] = set()  # jumps that re-open the whole state
        self.cleared: set[int] = set()  # large innovations explained by a command change
        self._diffuse: NDArray | None = None
        # (q, r) of an axis -> its steady predicted covariance, where already known
        self.steady_hint: dict[tuple[float, ...], NDArray] = {}

    @property
    def usable(self) -> NDArray:
        return self.ok & ~self.skip

    @property
    def diffuse(self) -> NDArray:
        """Prior variances of a fresh start, (k, d): computed when a piece first needs them."""
        if self._diffuse is None:
            self._diffuse = self._diffuse_variances()
        return self._diffuse

    @diffuse.setter
    def diffuse(self, value: NDArray) -> None:
        self._diffuse = value

    def _diffuse_variances(self) -> NDArray:
        """Prior variances that let the first samples decide the state, (k, d).

        A rough scale is all a prior needs: the sizes are taken over at most about
        2,000 evenly spaced runs of consecutive usable samples.
        """
        k, d = self.k, self.d
        out = np.empty((k, d))
        o = np.flatnonzero(self.ok)
        step = max(1, (o.size - 1) // 2_000)

        def big(x: NDArray) -> NDArray:  # per-axis robust size of x (rows, k)
            if x.shape[0] == 0:
                return np.ones(k)
            return 10.0 * _quantile99(np.abs(x)) + 1e-9

        def rows(lag: int) -> tuple[NDArray, NDArray]:  # sample indices, lag ahead
            j = np.arange(0, max(o.size - lag, 0), step)
            return o[j], o[j + lag]

        zeroth = self.z[:, :, 0]  # state column 0 is the first measured quantity
        i0, _ = rows(0)
        out[:, 0] = (big(zeroth[i0] - zeroth[o[:1]]) + 100.0 * np.sqrt(self.r_var[:, 0])) ** 2
        a, b = rows(1)
        dt = (self.t[b] - self.t[a])[:, None]
        out[:, 1] = big((zeroth[b] - zeroth[a]) / dt) ** 2
        if d == 3:
            if self.m == 2:
                out[:, 2] = big((self.z[b, :, 1] - self.z[a, :, 1]) / dt) ** 2
            else:
                a, c = rows(2)
                b = o[np.searchsorted(o, a) + 1]
                dt1 = (self.t[b] - self.t[a])[:, None]
                dt2 = (self.t[c] - self.t[b])[:, None]
                rate1 = (zeroth[b] - zeroth[a]) / dt1
                rate2 = (zeroth[c] - zeroth[b]) / dt2
                out[:, 2] = big((rate2 - rate1) / dt2) ** 2
        return out

    def first_state(self, lo: int) -> NDArray:
        """Prior mean at the first usable sample from ``lo``: measured values, zero rates."""
        x = np.zeros((self.k, self.d))
        idx = np.flatnonzero(self.usable[lo:])
        if idx.size:
            z = self.z[lo + idx[0]]
            if self.d == 3:
                x[:, : self.m] = z
            else:
                x[:, 0] = z[:, 0]
        return x

    def poly_state(self, lo: int, hi: int) -> NDArray:
        """State one step before ``lo`` from a polynomial fit to the first samples."""
        deg = self.d - 1
        idx = lo + np.flatnonzero(self.usable[lo:hi])[: max(6 * self.d, 20)]
        if idx.size <= deg:
            return self.first_state(lo)
        tt = self.t[idx] - (self.t[lo] - self.dt0)
        z = self.z[idx, :, 0]  # (n, k)
        V = np.vander(tt, deg + 1, increasing=True)
        coef, *_ = np.linalg.lstsq(V, z, rcond=None)  # (deg+1, k)
        x = np.zeros((self.k, self.d))
        fact = [1.0, 1.0, 2.0]
        for j in range(self.d):
            x[:, j] = coef[j] * fact[j]
        return x


# --------------------------------------------------------------------------- passes


@dataclass
class _Pass:
    """Forward (and, after the backward pass, smoothed) results over the trace."""

    # arrays are axis-major and time-last, so that each axis's signals are contiguous
    xf: NDArray  # (k, d, n) filtered mean
    zn: NDArray  # (k, m, n) innovations over their standard deviations (NaN: no update)
    # (k, n) normalised squared innovation per axis; None with one measured quantity,
    # where it is zn squared (not stored: a trace-long array less to fill)
    mahal: NDArray | None
    # log det(2 pi S) per axis, piece by piece: (lo, hi, (k, 1) constant or (k, hi - lo))
    logdet: list = field(default_factory=list)
    P_end: dict = field(default_factory=dict)  # last index of a piece -> (k, d, d) covariance
    pieces: list = field(default_factory=list)
    # the steady-state path's working memory for both passes (its blocked recursions'
    # inputs and outputs), carved with the arrays above; None: none (allocated as needed)
    scratch: NDArray | None = None
    xs: NDArray | None = None  # (k, d, n) smoothed mean
    # smoothed variances piece by piece, ``(lo, hi, base, tail)``: the last ``p =
    # tail.shape[-1]`` samples of the piece have the variances ``tail`` (k, d, p), the
    # others ``base`` (k, d) (a steady stretch's are constant until near its end; None
    # when ``p = hi - lo``). :attr:`var_s` and :meth:`sd_column` expand them.
    var_parts: list = field(default_factory=list)

    @property
    def var_s(self) -> NDArray:
        """Smoothed variances, (k, d, n)."""
        k, d, n = self.xs.shape
        out = np.empty((k, d, n))
        for lo, hi, base, tail in self.var_parts:
            cut = hi - tail.shape[-1]
            if cut > lo:
                out[:, :, lo:cut] = base[:, :, None]
            out[:, :, cut:hi] = tail
        return out

    def sd_column(self, c: int) -> NDArray:
        """Smoothed standard deviations of state component ``c``, (n, k), time-major.

        ``sqrt(max(var, 0))``, element for element as on :attr:`var_s`, without it.
        """
        k, _, n = self.xs.shape
        out = np.empty((n, k))
        for lo, hi, base, tail in self.var_parts:
            cut = hi - tail.shape[-1]
            if cut > lo:
                out[lo:cut] = np.sqrt(np.maximum(base[:, c], 0.0))
            out[cut:hi] = np.sqrt(np.maximum(tail[:, c, :], 0.0)).T
        return out


@dataclass
class _Piece:
    kind: str  # "filterpy" | "steady"
    lo: int
    hi: int
    fresh: bool  # starts from the diffuse prior (or a polynomial fit): no chaining
    store: dict = field(default_factory=dict)


def _step_matrices(data: _Data, q: NDArray, lo: int, hi: int, fresh_first: bool):
    """Per-step (n, k, d, d) F and Q for samples lo..hi-1 (Q with jump inflation)."""
    dt = data.dt[lo:hi].copy()
    if fresh_first:
        dt[0] = 0.0
    F1, Q1 = _transition(dt, data.d)
    F = np.broadcast_to(F1[:, None], (hi - lo, data.k, data.d, data.d))
    Q = q[None, :, None, None] * Q1[:, None]
    for i, add in data.inflate.items():
        if lo <= i < hi and not (fresh_first and i == lo):
            Q[i - lo] += add[:, :, None] * np.eye(data.d)
    return F, Q


def _fp_forward(data: _Data, q: NDArray, piece: _Piece, prev, out: _Pass) -> None:
    lo, hi = piece.lo, piece.hi
    k, d, m = data.k, data.d, data.m
    fresh = prev is None
    F, Q = _step_matrices(data, q, lo, hi, fresh)
    Fbig = _blockdiag(F)
    Qbig = _blockdiag(Q)
    kf = KalmanFilter(dim_x=k * d, dim_z=k * m)
    if fresh:
        kf.x = data.first_state(lo).reshape(-1)
        kf.P = np.diag(data.diffuse.reshape(-1))
    else:
        kf.x = prev[0].reshape(-1).copy()
        kf.P = _blockdiag(prev[1])
    kf.H = _blockdiag(np.broadcast_to(data.H, (k, m, d)))
    kf.R = np.diag(data.r_var.reshape(-1))
    usable = data.usable[lo:hi]
    zflat = data.z[lo:hi].reshape(hi - lo, k * m)
    zs = [zflat[i] if usable[i] else None for i in range(hi - lo)]
    means, covs, means_p, covs_p = kf.batch_filter(zs, Fs=Fbig, Qs=Qbig)
    xp = means_p.reshape(hi - lo, k, d)
    Pp = _diagblocks(covs_p, k)
    out.xf[:, :, lo:hi] = means.reshape(hi - lo, k, d).transpose(1, 2, 0)
    out.P_end[hi - 1] = _diagblocks(covs[-1], k)
    H = data.H
    nu = data.z[lo:hi] - np.einsum("md,nkd->nkm", H, xp)
    nu[~usable] = np.nan
    S = np.einsum("md,nkde,le->knml", H, Pp, H) + _rdiag(data)[:, None]
    _innovation_terms(nu.transpose(1, 2, 0), S, out, lo, hi)
    piece.store = {"means": means, "covs": covs, "Fbig": Fbig, "Qbig": Qbig}


def _innovation_terms(nu: NDArray, S: NDArray, out: _Pass, lo: int, hi: int) -> None:
    """Store normalised innovations, Mahalanobis terms and log-determinants of a piece.

    ``nu`` (k, m, n), which may be ``out.zn[:, :, lo:hi]`` itself (overwritten);
    ``S`` (k, n, m, m) or, constant over the piece, (k, m, m).
    """
    const = S.ndim == 3
    sd = np.sqrt(np.diagonal(S, axis1=-2, axis2=-1))  # (k, m) or (k, n, m)
    zn = out.zn[:, :, lo:hi]
    if nu.shape[1] == 1:  # the squared zn are the Mahalanobis terms
        s00 = S[:, 0, 0, None] if const else S[:, :, 0, 0]
        out.logdet.append((lo, hi, np.log(2.0 * np.pi * s00)))
    else:  # before zn is written: nu may be its memory
        Sinv = np.linalg.inv(S)
        sub = "kin,kij,kjn->kn" if const else "kin,knij,kjn->kn"
        out.mahal[:, lo:hi] = np.einsum(sub, nu, Sinv, nu)
        logdet = np.linalg.slogdet(2.0 * np.pi * S)[1]
        out.logdet.append((lo, hi, logdet[:, None] if const else logdet))
    np.divide(nu, sd[:, :, None] if const else sd.transpose(0, 2, 1), out=zn)


def _rdiag(data: _Data) -> NDArray:
    return data.r_var[:, :, None] * np.eye(data.m)  # (k, m, m)


def _fp_backward(data: _Data, q: NDArray, piece: _Piece, nxt, fw: _Pass):
    lo, hi = piece.lo, piece.hi
    k, d = data.k, data.d
    st = piece.store
    Xs, Ps, Fs, Qs = st["means"], st["covs"], st["Fbig"], st["Qbig"]
    if nxt is not None:
        F, Q = _step_matrices(data, q, hi, hi + 1, False)
        Xs = np.vstack([Xs, nxt[0].reshape(1, -1)])
        Ps = np.concatenate([Ps, _blockdiag(nxt[1])[None]])
        Fs = np.concatenate([Fs, _blockdiag(F)])
        Qs = np.concatenate([Qs, _blockdiag(Q)])
    kf = KalmanFilter(dim_x=k * d, dim_z=k * data.m)
    xs, Pss, _, _ = kf.rts_smoother(Xs, Ps, Fs=Fs, Qs=Qs)
    xs, Pss = xs[: hi - lo], Pss[: hi - lo]
    fw.xs[:, :, lo:hi] = xs.reshape(hi - lo, k, d).transpose(1, 2, 0)
    blocks = _diagblocks(Pss, k)
    var = np.diagonal(blocks, axis1=-2, axis2=-1).transpose(1, 2, 0)
    fw.var_parts.append((lo, hi, None, np.ascontiguousarray(var)))
    return fw.xs[:, :, lo].copy(), blocks[0].copy()


def _counted(data: _Data) -> NDArray:
    """Samples whose innovations enter the log-likelihood (not the diffuse start)."""
    use = data.usable.copy()
    opens = [0, *sorted(data.reset)]
    for i0 in opens:
        idx = np.flatnonzero(use[i0:])[: data.d]
        use[i0 + idx] = False
    for i in data.inflate:
        use[i] = False
    return use


# --------------------------------------------------------------------------- exact, gains reused


@dataclass(frozen=True, slots=True)
class _Recursion:
    """filterpy's covariance recursion over one piece, all axes (block-diagonal state).

    What a Kalman filter computes without looking at the measurements: it depends on
    the steps, which samples are used, the noises and the prior covariance only.
    Shapes with ``L`` samples, ``D = k d`` states and ``M = k m`` measurements.
    """

    key: tuple[bytes, ...] | None  # what it was computed from (None: too long to keep)
    F: NDArray  # (L, D, D) transitions into each sample
    Q: NDArray  # (L, D, D) their process noise
    gain: NDArray  # (L, D, M) Kalman gains (zero where the update is skipped)
    A: NDArray  # (L, D, D) ``(I - K H) F``: the filtered mean is ``A x + K z``
    P_post: NDArray  # (L, D, D) filtered covariances
    S: NDArray  # (k, L, m, m) innovation covariances per axis, ``H P_prior H' + R``
    P_end: NDArray  # (k, d, d) filtered covariance at the last sample, per axis


#: Recursions by their inputs (the filter's, and the smoother's with the next piece's
#: covariance): a pattern of steps and noises seen again costs no filterpy run.
_RECURSIONS: dict[tuple[bytes, ...], tuple[object, int]] = {}
#: bytes the cache may hold (the oldest entries go first)
_RECURSIONS_BYTES = 16 * 2**20
#: pieces longer than this are not kept (their covariances take memory, k d squared a sample)
_RECURSION_KEEP = 4096


def _recalled(key: tuple[bytes, ...] | None):
    hit = None if key is None else _RECURSIONS.get(key)
    return None if hit is None else hit[0]


def _remember(key: tuple[bytes, ...] | None, value):
    if key is not None:
        if isinstance(value, _Recursion):
            arrays = [getattr(value, f.name) for f in fields(value)]
        else:
            arrays = value
        size = sum(a.nbytes for a in arrays if isinstance(a, np.ndarray))
        held = sum(s for _, s in _RECURSIONS.values())
        while _RECURSIONS and held + size > _RECURSIONS_BYTES:
            held -= _RECURSIONS.pop(next(iter(_RECURSIONS)))[1]  # the oldest
        _RECURSIONS[key] = (value, size)
    return value


def _kalman_filter(D: int, M: int) -> KalmanFilter:
    """A filterpy ``KalmanFilter`` of these sizes (one made per size, then reused)."""
    kf = _FILTERS.get((D, M))
    if kf is None:
        kf = _FILTERS[(D, M)] = KalmanFilter(dim_x=D, dim_z=M)
    return kf


_FILTERS: dict[tuple[int, int], KalmanFilter] = {}


def _key(*parts) -> tuple[bytes, ...]:
    return tuple(np.ascontiguousarray(p).tobytes() for p in parts)


def _filter_recursion(
    data: _Data, q: NDArray, lo: int, hi: int, P0: NDArray, fresh: bool
) -> _Recursion:
    """filterpy's ``KalmanFilter`` over samples ``lo..hi-1``: its gains and covariances.

    ``P0`` (k, d, d) is the prior covariance (``fresh``: the diffuse prior, and the
    first step only updates it). filterpy's ``predict`` and ``update`` run on zero
    measurements (the covariances and gains do not depend on their values); cached by
    the steps, the samples used, the noises and ``P0``.
    """
    k, d, m = data.k, data.d, data.m
    usable = data.usable[lo:hi]
    F, Q = _step_matrices(data, q, lo, hi, fresh)
    key = None
    if hi - lo <= _RECURSION_KEEP:
        key = _key(np.array([d, m, k, fresh]), F[:, 0], Q, usable, data.r_var, P0)
        hit = _recalled(key)
        if hit is not None:
            return hit
    Fbig, Qbig = _blockdiag(F), _blockdiag(Q)
    L, D, M = hi - lo, k * d, k * m
    kf = _kalman_filter(D, M)
    kf.x = np.zeros(D)
    kf.P = _blockdiag(P0)
    kf.H = _blockdiag(np.broadcast_to(data.H, (k, m, d)))
    kf.R = np.diag(data.r_var.reshape(-1))
    gain = np.zeros((L, D, M))
    P_prior = np.empty((L, D, D))
    P_post = np.empty((L, D, D))
    zero = np.zeros(M)
    for i, use in enumerate(usable.tolist()):
        kf.predict(F=Fbig[i], Q=Qbig[i])
        P_prior[i] = kf.P
        kf.update(zero if use else None)
        if use:
            gain[i] = kf.K
        P_post[i] = kf.P
    # H picks each axis's first m state components
    Pp = P_prior.reshape(L, k, d, k, d)[:, np.arange(k), :m, np.arange(k), :m]  # (k, L, m, m)
    hidx = (np.arange(k)[:, None] * d + np.arange(m)).reshape(-1)  # H F: these rows of F
    rec = _Recursion(
        key=key,
        F=Fbig,
        Q=Qbig,
        gain=gain,
        A=Fbig - gain @ Fbig[:, hidx, :],
        P_post=P_post,
        S=Pp + _rdiag(data)[:, None],
        P_end=_diagblocks(P_post[-1], k),
    )
    return _remember(key, rec)


def _ex_forward(data: _Data, q: NDArray, piece: _Piece, prev, out: _Pass) -> None:
    """The Kalman filter of :func:`_fp_forward` with filterpy's gains applied to the data.

    filterpy computes the gains and covariances (:func:`_filter_recursion`, cached);
    the measurements then pass through the same update, ``x_n = F_n x_(n-1) +
    K_n (z_n - H F_n x_(n-1)) = A_n x_(n-1) + K_n z_n``, one small matrix product a
    sample for all axes at once. Equal to :func:`_fp_forward` to rounding. It is what method ``"auto"`` runs
    where the steady-state path does not apply (burn-ins, irregular steps, glitches).
    """
    lo, hi = piece.lo, piece.hi
    k, d, m = data.k, data.d, data.m
    L = hi - lo
    if prev is None:
        x = data.first_state(lo).reshape(-1)
        P0 = data.diffuse[:, :, None] * np.eye(d)
        rec = _filter_recursion(data, q, lo, hi, P0, True)
    else:
        x = prev[0].reshape(-1)
        rec = _filter_recursion(data, q, lo, hi, prev[1], False)
    usable = data.usable[lo:hi]
    z = data.z[lo:hi]  # (L, k, m)
    # x_n = A_n x_(n-1) + K_n z_n (K_n = 0 where the update is skipped)
    Kz = np.einsum("lij,lj->li", rec.gain, np.where(usable[:, None, None], z, 0.0).reshape(L, -1))
    xf = np.empty((L + 1, k * d))  # row 0: the prior mean
    xf[0] = x
    A = rec.A
    for i in range(L):
        x = A[i] @ x + Kz[i]
        xf[i + 1] = x
    xp = np.einsum("lij,lj->li", rec.F, xf[:-1]).reshape(L, k, d)  # predictions
    xf = xf[1:]
    out.xf[:, :, lo:hi] = xf.reshape(L, k, d).transpose(1, 2, 0)
    out.P_end[hi - 1] = rec.P_end
    nu = z - xp[:, :, :m]
    nu[~usable] = np.nan
    _innovation_terms(nu.transpose(1, 2, 0), rec.S, out, lo, hi)
    piece.store = {"rec": rec, "xf": xf}


def _ex_backward(data: _Data, q: NDArray, piece: _Piece, nxt, fw: _Pass):
    """The RTS smoother of :func:`_fp_backward` with filterpy's smoother gains.

    filterpy's ``rts_smoother`` on the filter's covariances (and zero means) gives the
    smoother gains and smoothed covariances (cached with the next piece's covariance);
    the filtered means then pass through the same recursion, ``x_s[i] = x[i] +
    G_i (x_s[i+1] - F_(i+1) x[i])``, one small matrix product a sample. Equal to :func:`_fp_backward` to rounding.
    """
    lo, hi = piece.lo, piece.hi
    k, d = data.k, data.d
    L = hi - lo
    rec: _Recursion = piece.store["rec"]
    xs = piece.store["xf"].copy()  # (L, D)
    Fs, Qs, Ps = rec.F, rec.Q, rec.P_post
    if nxt is not None:
        F1, Q1 = _step_matrices(data, q, hi, hi + 1, False)
        F1, Q1 = _blockdiag(F1)[0], _blockdiag(Q1)[0]
        Fs = np.concatenate([Fs, F1[None]])
        Qs = np.concatenate([Qs, Q1[None]])
        Ps = np.concatenate([Ps, _blockdiag(nxt[1])[None]])
        xs = np.vstack([xs, nxt[0].reshape(1, -1)])
    key = None
    if rec.key is not None:
        key = (b"rts", *rec.key, *(() if nxt is None else _key(F1, Q1, nxt[1])))
    hit = _recalled(key)
    if hit is None:
        kf = _kalman_filter(k * d, k * data.m)
        _, Pss, G, _ = kf.rts_smoother(np.zeros((Ps.shape[0], k * d)), Ps, Fs=Fs, Qs=Qs)
        var = np.diagonal(Pss[:L], axis1=1, axis2=2).reshape(L, k, d)
        GF = G[:-1] @ Fs[1:]  # x_s[i] = x[i] - G_i F_(i+1) x[i] + G_i x_s[i+1]
        hit = _remember(key, (G[:-1], GF, var, _diagblocks(Pss[0], k)))
    G, GF, var, first_P = hit
    e = xs[:-1] - np.einsum("lij,lj->li", GF, xs[:-1])
    x = xs[-1]
    for i in range(xs.shape[0] - 2, -1, -1):
        x = G[i] @ x + e[i]
        xs[i] = x
    fw.xs[:, :, lo:hi] = xs[:L].reshape(L, k, d).transpose(1, 2, 0)
    fw.var_parts.append((lo, hi, None, np.ascontiguousarray(var.transpose(1, 2, 0))))
    return fw.xs[:, :, lo].copy(), first_P.copy()
