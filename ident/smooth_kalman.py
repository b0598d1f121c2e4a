"""The smoother's model, its data and the filterpy path (the pipeline's smooth stage, part 1).

:mod:`ident.smooth` chains four parts: this one (the white-noise-jerk model, the
trace prepared for filtering, and the Kalman filter and RTS smoother over any
stretch, regular or not: run by filterpy, and the same recursions vectorised over the
axes, which method ``"auto"`` uses), :mod:`ident.smooth_steady` (the steady-state path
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
from dataclasses import dataclass, field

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
    if n % 2:
        return float(np.partition(x, h)[h])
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
        self.zt = np.ascontiguousarray(z.transpose(1, 2, 0))  # (k, m, n)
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
        np.less_equal(np.abs(steps - self.dt0), REGULAR_RTOL * self.dt0, out=self.regular[1:])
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
    mahal: NDArray  # (k, n) normalised squared innovation per axis
    logdet: NDArray  # (k, n) log det(2 pi S) per axis
    P_end: dict = field(default_factory=dict)  # last index of a piece -> (k, d, d) covariance
    pieces: list = field(default_factory=list)
    xs: NDArray | None = None  # (k, d, n) smoothed mean
    var_s: NDArray | None = None  # (k, d, n) smoothed variances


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

    ``nu`` (k, m, n); ``S`` (k, n, m, m) or, constant over the piece, (k, m, m).
    """
    const = S.ndim == 3
    sd = np.sqrt(np.diagonal(S, axis1=-2, axis2=-1))  # (k, m) or (k, n, m)
    zn = out.zn[:, :, lo:hi]
    np.divide(nu, sd[:, :, None] if const else sd.transpose(0, 2, 1), out=zn)
    if nu.shape[1] == 1:
        s00 = S[:, 0, 0, None] if const else S[:, :, 0, 0]
        np.square(zn[:, 0], out=out.mahal[:, lo:hi])
        out.logdet[:, lo:hi] = np.log(2.0 * np.pi * s00)
    else:
        Sinv = np.linalg.inv(S)
        sub = "kin,kij,kjn->kn" if const else "kin,knij,kjn->kn"
        out.mahal[:, lo:hi] = np.einsum(sub, nu, Sinv, nu)
        logdet = np.linalg.slogdet(2.0 * np.pi * S)[1]
        out.logdet[:, lo:hi] = logdet[:, None] if const else logdet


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
    fw.var_s[:, :, lo:hi] = np.diagonal(blocks, axis1=-2, axis2=-1).transpose(1, 2, 0)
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


# --------------------------------------------------------------------------- exact, vectorised


def _ex_forward(data: _Data, q: NDArray, piece: _Piece, prev, out: _Pass) -> None:
    """The Kalman filter of :func:`_fp_forward` (filterpy's), all axes at once.

    The same recursion as filterpy's ``batch_filter`` (predict ``F P F' + Q``, then at
    usable samples the update with the gain ``P H' S^-1`` and the Joseph form), on
    each axis's own block instead of the block-diagonal whole, vectorised over the
    axes: equal to :func:`_fp_forward` to rounding, at a small fraction of its cost.
    It is what method ``"auto"`` runs where the steady-state path does not apply
    (burn-ins, irregular steps, glitches); filterpy stays the reference.
    """
    if data.d == 2 and data.m == 1:
        _ex_forward_2(data, q, piece, prev, out)
        return
    lo, hi = piece.lo, piece.hi
    k, d, m = data.k, data.d, data.m
    L = hi - lo
    fresh = prev is None
    F, Q = _step_matrices(data, q, lo, hi, fresh)  # (L, k, d, d); F the same on every axis
    if fresh:
        x = data.first_state(lo)
        P = data.diffuse[:, :, None] * np.eye(d)
    else:
        x, P = prev[0].copy(), prev[1].copy()
    H = data.H  # the first m state components: np.eye(m, d)
    R = _rdiag(data)  # (k, m, m)
    usable = data.usable[lo:hi]
    z = data.z[lo:hi]  # (L, k, m)
    means = np.empty((L, k, d))
    covs = np.empty((L, k, d, d))
    xp = np.empty((L, k, d))
    covs_p = np.empty((L, k, d, d))
    eye = np.eye(d)
    Ft = np.swapaxes(F[:, 0], 1, 2)  # (L, d, d)
    use_list = usable.tolist()
    for i in range(L):
        Fi, FiT = F[i, 0], Ft[i]
        x = x @ FiT
        P = Fi @ P @ FiT + Q[i]
        xp[i] = x
        covs_p[i] = P
        if use_list[i]:
            PHT = P[:, :, :m]  # H picks the first m components
            S = PHT[:, :m, :] + R
            K = PHT / S if m == 1 else PHT @ np.linalg.inv(S)
            nu = z[i] - x[:, :m]
            x = x + (K @ nu[:, :, None])[:, :, 0]
            IKH = eye - K @ H
            P = IKH @ P @ np.swapaxes(IKH, 1, 2) + K @ R @ np.swapaxes(K, 1, 2)
        means[i] = x
        covs[i] = P
    out.xf[:, :, lo:hi] = means.transpose(1, 2, 0)
    out.P_end[hi - 1] = covs[-1].copy()
    nu = z - np.einsum("md,nkd->nkm", H, xp)
    nu[~usable] = np.nan
    S = np.einsum("md,nkde,le->knml", H, covs_p, H) + R[:, None]
    _innovation_terms(nu.transpose(1, 2, 0), S, out, lo, hi)
    piece.store = {"means": means, "covs": covs, "covs_p": covs_p, "F": F[:, 0]}


def _ex_backward(data: _Data, q: NDArray, piece: _Piece, nxt, fw: _Pass):
    """The RTS smoother of :func:`_fp_backward` (filterpy's), all axes at once.

    filterpy's ``rts_smoother`` recursion on each axis's block: the gains
    ``P F' (F P F' + Q)^-1`` of all steps in one batched inverse, then the means and
    covariances from the end back. Equal to :func:`_fp_backward` to rounding.
    """
    if "prior" in piece.store:
        return _ex_backward_2(data, q, piece, nxt, fw)
    lo, hi = piece.lo, piece.hi
    st = piece.store
    xs, Ps = st["means"].copy(), st["covs"].copy()
    Fs, Pp_fwd = st["F"], st["covs_p"]
    L = hi - lo
    if nxt is not None:
        F1, Q1 = _step_matrices(data, q, hi, hi + 1, False)
        Fn = np.concatenate([Fs[1:], F1[:, 0]])  # transition into sample i + 1
        Pp = np.concatenate([Pp_fwd[1:], (F1[0, 0] @ Ps[-1] @ F1[0, 0].T + Q1[0])[None]])
        x_next, P_next = nxt[0], nxt[1]
        steps = range(L - 1, -1, -1)
    else:
        Fn, Pp = Fs[1:], Pp_fwd[1:]
        x_next, P_next = xs[-1], Ps[-1]
        steps = range(L - 2, -1, -1)
    count = Pp.shape[0]
    if count:
        G = Ps[:count] @ np.swapaxes(Fn, 1, 2)[:, None] @ np.linalg.inv(Pp)  # (c, k, d, d)
        Gt = np.swapaxes(G, 2, 3)
        for i in steps:
            Gi = G[i]
            x_i = xs[i]
            xs[i] = x_i + (Gi @ (x_next - x_i @ Fn[i].T)[:, :, None])[:, :, 0]
            Ps[i] = Ps[i] + Gi @ (P_next - Pp[i]) @ Gt[i]
            x_next, P_next = xs[i], Ps[i]
    fw.xs[:, :, lo:hi] = xs.transpose(1, 2, 0)
    fw.var_s[:, :, lo:hi] = np.diagonal(Ps, axis1=-2, axis2=-1).transpose(1, 2, 0)
    return xs[0].copy(), Ps[0].copy()


def _ex_forward_2(data: _Data, q: NDArray, piece: _Piece, prev, out: _Pass) -> None:
    """:func:`_ex_forward` for a velocity state ``[v, a]`` and one measurement, in floats.

    The same recursion written out per axis on the covariance's three entries, the
    state's two, in Python floats (a few dozen operations a sample instead of a dozen
    array operations): the exact stretches are short (a burn-in of a few filter time
    constants), where per-operation overheads, not arithmetic, set the cost.
    """
    lo, hi = piece.lo, piece.hi
    k, L = data.k, hi - lo
    fresh = prev is None
    F, Q = _step_matrices(data, q, lo, hi, fresh)
    dts = F[:, 0, 0, 1].tolist()
    if fresh:
        x = data.first_state(lo)
        P = data.diffuse[:, :, None] * np.eye(2)
    else:
        x, P = prev
    use = data.usable[lo:hi].tolist()
    zs = data.zt[:, 0, lo:hi].tolist()
    r = data.r_var[:, 0].tolist()
    prior = np.empty((k, L, 5))  # x0, x1, p00, p01, p11 after the prediction
    post = np.empty((k, L, 5))  # ... after the update
    for a in range(k):
        Qa = Q[:, a].reshape(L, 4).tolist()
        za, ra = zs[a], r[a]
        x0, x1 = float(x[a, 0]), float(x[a, 1])
        p00, p01, p11 = float(P[a, 0, 0]), float(P[a, 0, 1]), float(P[a, 1, 1])
        pr, po = [], []
        for i in range(L):
            dt = dts[i]
            qi = Qa[i]
            x0 = x0 + dt * x1
            b = p01 + dt * p11
            p00 = p00 + dt * p01 + dt * b + qi[0]
            p01 = b + qi[1]
            p11 = p11 + qi[3]
            pr.append((x0, x1, p00, p01, p11))
            if use[i]:
                s = p00 + ra
                k0, k1 = p00 / s, p01 / s
                nu = za[i] - x0
                x0 = x0 + k0 * nu
                x1 = x1 + k1 * nu
                c = 1.0 - k0
                n01 = c * (p01 - k1 * p00) + k0 * k1 * ra
                p11 = p11 - 2.0 * k1 * p01 + k1 * k1 * (p00 + ra)
                p00 = c * c * p00 + k0 * k0 * ra
                p01 = n01
            po.append((x0, x1, p00, p01, p11))
        prior[a] = pr
        post[a] = po
    out.xf[:, :, lo:hi] = post[:, :, :2].transpose(0, 2, 1)
    out.P_end[hi - 1] = _sym2(post[:, -1, 2:])
    nu = data.zt[:, 0, lo:hi] - prior[:, :, 0]  # (k, L)
    nu[:, ~data.usable[lo:hi]] = np.nan
    S = (prior[:, :, 2] + data.r_var[:, :1])[:, :, None, None]  # (k, L, 1, 1)
    _innovation_terms(nu[:, None, :], S, out, lo, hi)
    piece.store = {"prior": prior, "post": post, "dts": dts}


def _sym2(p: NDArray) -> NDArray:
    """(..., 3) entries p00, p01, p11 -> (..., 2, 2) symmetric matrices."""
    out = np.empty((*p.shape[:-1], 2, 2))
    out[..., 0, 0] = p[..., 0]
    out[..., 0, 1] = out[..., 1, 0] = p[..., 1]
    out[..., 1, 1] = p[..., 2]
    return out


def _ex_backward_2(data: _Data, q: NDArray, piece: _Piece, nxt, fw: _Pass):
    """:func:`_ex_backward` for a velocity state ``[v, a]``, in Python floats."""
    lo, hi = piece.lo, piece.hi
    k, L = data.k, hi - lo
    st = piece.store
    prior, post, dts = st["prior"], st["post"], list(st["dts"])
    if nxt is not None:
        F1, Q1 = _step_matrices(data, q, hi, hi + 1, False)
        dts.append(float(F1[0, 0, 0, 1]))
    res = np.empty((k, L, 4))  # xs0, xs1, var0, var1
    first_P = np.empty((k, 2, 2))
    for a in range(k):
        pa, fa = prior[a].tolist(), post[a].tolist()
        if nxt is not None:
            dt = dts[L]
            _, _, f00, f01, f11 = fa[L - 1]
            b = f01 + dt * f11
            qn = Q1[0, a]
            pa.append((0.0, 0.0, f00 + dt * f01 + dt * b + qn[0, 0], b + qn[0, 1], f11 + qn[1, 1]))
            s0, s1 = float(nxt[0][a, 0]), float(nxt[0][a, 1])
            s00, s01, s11 = float(nxt[1][a, 0, 0]), float(nxt[1][a, 0, 1]), float(nxt[1][a, 1, 1])
            top = L - 1
        else:
            s0, s1, s00, s01, s11 = fa[L - 1]
            res[a, L - 1] = (s0, s1, s00, s11)
            top = L - 2
        for i in range(top, -1, -1):
            x0, x1, f00, f01, f11 = fa[i]
            dt = dts[i + 1]
            _, _, a00, a01, a11 = pa[i + 1]
            det = a00 * a11 - a01 * a01
            i00, i01, i11 = a11 / det, -a01 / det, a00 / det
            h0 = f00 + dt * f01  # P F' = [[h0, f01], [h1, f11]]
            h1 = f01 + dt * f11
            g00 = h0 * i00 + f01 * i01
            g01 = h0 * i01 + f01 * i11
            g10 = h1 * i00 + f11 * i01
            g11 = h1 * i01 + f11 * i11
            e0 = s0 - (x0 + dt * x1)
            e1 = s1 - x1
            s0 = x0 + g00 * e0 + g01 * e1
            s1 = x1 + g10 * e0 + g11 * e1
            d00, d01, d11 = s00 - a00, s01 - a01, s11 - a11
            t00 = g00 * d00 + g01 * d01
            t01 = g00 * d01 + g01 * d11
            t10 = g10 * d00 + g11 * d01
            t11 = g10 * d01 + g11 * d11
            s00 = f00 + t00 * g00 + t01 * g01
            s01 = f01 + t00 * g10 + t01 * g11
            s11 = f11 + t10 * g10 + t11 * g11
            res[a, i] = (s0, s1, s00, s11)
        first_P[a] = ((s00, s01), (s01, s11))
    fw.xs[:, :, lo:hi] = res[:, :, :2].transpose(0, 2, 1)
    fw.var_s[:, :, lo:hi] = res[:, :, 2:].transpose(0, 2, 1)
    return fw.xs[:, :, lo].copy(), first_P
