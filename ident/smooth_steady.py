"""The steady-state path of the smoother and its chaining to filterpy (smooth stage, part 2).

On a regularly sampled stretch the Kalman filter's covariance converges within a few
filter time constants; from then on filter and smoother are linear time-invariant.
The Riccati equation is solved once (by structured doubling, which agrees with
:func:`scipy.linalg.solve_discrete_are` and is its fallback) and the forward filter
and the backward (Bryson-Frazier form of the RTS) smoother run as linear
time-invariant recursions over blocks of samples (matrix products and a scan over
the blocks, :func:`_run_blocks`), all axes at once. :func:`_plan` cuts a trace into
pieces: regular stretches, after a burn-in through the exact filter until the covariance has
converged, take this path; the rest goes through :mod:`ident.smooth_kalman`; the
pieces are chained state to state, so the result is the filterpy result to rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, signal

from ident.errors import InsufficientDataError
from ident.smooth_blocks import (
    _BLOCK,
    _block_operators,
    _horizon,
    _power_stack,
    _run_blocks,
    _scratch_size,
)
from ident.smooth_kalman import (
    _Data,
    _ex_backward,
    _ex_forward,
    _fp_backward,
    _fp_forward,
    _innovation_terms,
    _Pass,
    _Piece,
    _step_matrices,
    _transition,
)

# auto: a regular stretch takes the fast path when it holds at least this many samples
# beyond the covariance burn-in
_STEADY_MIN = 32
_RICCATI_TOL = 1e-12
_DOUBLING_STEPS = 60
_DOUBLING_TOL = 1e-14
#: doubling steps run before the first convergence test (a horizon of 2^4 samples)
_DOUBLING_QUIET = 4


@dataclass(frozen=True, slots=True)
class _Gains:
    """Steady-state filter and smoother of one axis at one step and noise level."""

    F: NDArray
    P_post: NDArray
    S: NDArray
    S_inv: NDArray
    A: NDArray  # (I - K H) F: x_post[k] = A x_post[k-1] + K z[k]
    K: NDArray  # (d, m) Kalman gain
    HF: NDArray
    rho: float  # spectral radius of A
    Lam_inf: NDArray  # steady adjoint information (Bryson-Frazier)
    Qm: NDArray  # F' H' S^-1 H F
    # what the smoother derives from these alone, kept once computed (see _steady_variances)
    memo: dict = field(default_factory=dict, compare=False, repr=False)


def _riccati(F: NDArray, H: NDArray, Q: NDArray, R: NDArray) -> NDArray:
    """Steady predicted covariance of the filter, one per axis: shapes (k, d, d).

    Solves ``P = F P F' - F P H' (H P H' + R)^-1 H P F' + Q`` for a stack of axes
    (``F`` (d, d), ``H`` (m, d), ``Q`` (k, d, d), ``R`` (k, m, m)) with the structured
    doubling algorithm, which converges quadratically; an axis on which it does not
    converge goes to :func:`scipy.linalg.solve_discrete_are`. (scipy's solver gives
    the same result, but spends milliseconds per 3 x 3 system in small triangular
    solves, and the process-noise search solves hundreds.)

    Notes
    -----
    With ``A = F'``, ``G = H' R^-1 H`` and ``X0 = Q`` the iteration is::

        W = (I + G X)^-1,   A <- A W A,   G <- G + A W G A',   X <- X + A' X W A

    (right-hand sides with the old values) and ``X`` converges to ``P``.
    """
    k, d = Q.shape[0], F.shape[0]
    A = np.broadcast_to(F.T, (k, d, d)).copy()
    G = H.T @ np.linalg.inv(R) @ H
    X = Q.copy()
    eye = np.eye(d)
    done = np.zeros(k, dtype=bool)
    for step in range(_DOUBLING_STEPS):
        W = np.linalg.inv(eye + G @ X)
        AW = A @ W
        At = A.transpose(0, 2, 1)
        change = At @ X @ W @ A
        X = X + change
        G = G + AW @ G @ At
        A = AW @ A
        if step < _DOUBLING_QUIET:  # horizon 2^step: no filter of interest has converged
            continue
        done = np.abs(change).max(axis=(1, 2)) <= _DOUBLING_TOL * np.abs(X).max(axis=(1, 2))
        if done.all():
            break
    for a in np.flatnonzero(~done | ~np.all(np.isfinite(X), axis=(1, 2))):
        X[a] = linalg.solve_discrete_are(F.T, H.T, Q[a], R[a])
    return 0.5 * (X + np.swapaxes(X, 1, 2))


def _unit_steady(d: int, log10_b: NDArray) -> tuple[NDArray, NDArray]:
    """Steady filters of one scalar measurement at unit step and unit noise, per bandwidth.

    For the model of ``d`` states with its first component measured, ``dt = 1``,
    ``R = 1`` and ``q = b^(2d)`` (``b = 10^log10_b``, the dimensionless bandwidth
    ``(q dt^(2d-1) / R)^(1/(2d))``): returns the characteristic polynomials of the
    steady closed loop ``A = (I - K H) F``, shape (g, d + 1) (descending powers, as
    :func:`scipy.signal.lfilter` takes them), and the steady innovation variances,
    shape (g,), in units of ``R``. Any step and noise scale to these: the filter's
    gains are invariant to the time and measurement units. Cached per bandwidth.
    """
    log10_b = np.asarray(log10_b, dtype=float)
    out_den = np.empty((log10_b.size, d + 1))
    out_s = np.empty(log10_b.size)
    todo = []
    for j, lb in enumerate(log10_b.tolist()):
        hit = _UNIT_CACHE.get((d, lb))
        if hit is None:
            todo.append(j)
        else:
            out_den[j], out_s[j] = hit[0], hit[1]
    if todo:
        lb = log10_b[todo]
        F, Q1 = _transition(np.ones(1), d)
        H = np.eye(1, d)
        Q = (10.0 ** (2 * d * lb))[:, None, None] * Q1[0]
        P = _riccati(F[0], H, Q, np.ones((lb.size, 1, 1)))
        S = P[:, 0, 0] + 1.0
        K = P[:, :, 0] / S[:, None]  # (g, d)
        A = (np.eye(d) - K[:, :, None] * H[0][None, None, :]) @ F[0]
        den = _charpoly(A)
        for i, j in enumerate(todo):
            out_den[j], out_s[j] = den[i], S[i]
            while len(_UNIT_CACHE) >= _UNIT_CACHE_SIZE:  # the oldest entry out
                del _UNIT_CACHE[next(iter(_UNIT_CACHE))]
            _UNIT_CACHE[(d, float(lb[i]))] = (den[i].copy(), float(S[i]), P[i].copy())
    return out_den, out_s


def _steady_covariance(d: int, log10_b: float, dt: float, r: float) -> NDArray:
    """Steady predicted covariance at step ``dt`` and noise ``r`` from the unit filter.

    ``P = r D P_unit D`` with ``D = diag(dt^-j)`` (the state in units of the noise
    and the step): the solution of :func:`_riccati` at
    ``q = b^(2d) r / dt^(2d - 1)``, from the cache :func:`_unit_steady` fills.
    """
    _unit_steady(d, np.array([log10_b]))
    P = _UNIT_CACHE[(d, float(log10_b))][2]
    scale = dt ** -np.arange(d)
    return r * (scale[:, None] * P * scale[None, :])


def _allpole(den: NDArray, w: NDArray) -> NDArray:
    """``w`` (rows, n) through ``1 / den(z^-1)`` from rest, along the last axis."""
    return signal.lfilter([1.0], den, w, axis=-1)


_UNIT_CACHE: dict[tuple[int, float], tuple[NDArray, float, NDArray]] = {}
#: entries of :data:`_UNIT_CACHE` (each a few hundred bytes); beyond it the oldest go
_UNIT_CACHE_SIZE = 4096


def _charpoly(A: NDArray) -> NDArray:
    """``det(zI - A)`` of a stack (g, d, d), d <= 3: (g, d + 1), descending powers."""
    d = A.shape[-1]
    tr = np.trace(A, axis1=1, axis2=2)
    out = np.empty((A.shape[0], d + 1))
    out[:, 0] = 1.0
    out[:, 1] = -tr
    if d == 2:
        out[:, 2] = np.linalg.det(A)
    elif d == 3:
        tr2 = np.trace(A @ A, axis1=1, axis2=2)
        out[:, 2] = 0.5 * (tr**2 - tr2)
        out[:, 3] = -np.linalg.det(A)
    elif d != 1:
        raise ValueError(f"state dimension {d} not supported")
    return out


def _all_gains(data: _Data, q: NDArray) -> list[_Gains]:
    """Steady-state gains of every axis at the median step.

    Axes with equal process and measurement noise share one :class:`_Gains` (the same
    object), which lets :func:`_ss_forward` and :func:`_ss_backward` filter them together.
    """
    d, m, H = data.d, data.m, data.H
    keys = [(float(q[a]), *map(float, data.r_var[a])) for a in range(data.k)]
    uniq = list(dict.fromkeys(keys))
    # the process-noise search leaves the covariances of what it chose (by scaling)
    hinted = [data.steady_hint.get(u) for u in uniq]
    hints = tuple(h if h is None else h.tobytes() for h in hinted)
    key = (d, m, H.tobytes(), float(data.dt0), tuple(keys), hints)
    hit = _GAINS_CACHE.get(key)
    if hit is not None:
        return list(hit)
    F, Q1 = _transition(np.array([data.dt0]), d)
    qu = np.array([u[0] for u in uniq])
    R = np.array([u[1:] for u in uniq])[:, :, None] * np.eye(m)
    todo = [j for j, h in enumerate(hinted) if h is None]
    P = np.empty((len(uniq), d, d))
    for j, h in enumerate(hinted):
        if h is not None:
            P[j] = h
    if todo:
        P[todo] = _riccati(F[0], H, qu[todo, None, None] * Q1[0], R[todo])
    made = _gains_stack(F[0], H, R, P)
    for g in made:  # shared through the cache: read-only
        for name in g.__slots__:
            v = getattr(g, name)
            for a in v if isinstance(v, tuple) else (v,):
                if isinstance(a, np.ndarray):
                    a.setflags(write=False)
    out = [made[uniq.index(u)] for u in keys]
    while len(_GAINS_CACHE) >= _GAINS_CACHE_SIZE:  # the oldest entry out
        del _GAINS_CACHE[next(iter(_GAINS_CACHE))]
    _GAINS_CACHE[key] = tuple(out)
    return out


#: :func:`_all_gains` by what it is computed from (the step, the noises, the hinted
#: covariances), so that smoothing again at the same noise levels (the glitch search's
#: passes and the final one, traces of one fleet under one setting) solves nothing again
_GAINS_CACHE: dict[tuple, tuple[_Gains, ...]] = {}
#: entries of :data:`_GAINS_CACHE` (each a few kilobytes); beyond it the oldest go
_GAINS_CACHE_SIZE = 64


def _gains_stack(F: NDArray, H: NDArray, R: NDArray, P: NDArray) -> list[_Gains]:
    """Steady filter and smoother gains from the steady predicted covariances, for a
    stack of noise levels at once: R (g, m, m) and P (g, d, d).

    ``Lam_inf`` solves ``Lam = A' Lam A + Qm`` as the d^2 x d^2 linear system (what
    scipy's ``solve_discrete_lyapunov`` solves for small systems, without its
    overheads)."""
    d = F.shape[0]
    S = H @ P @ H.T + R
    S_inv = np.linalg.inv(S)
    K = P @ H.T @ S_inv
    ikh = np.eye(d) - K @ H
    Kt = np.swapaxes(K, 1, 2)
    P_post = ikh @ P @ np.swapaxes(ikh, 1, 2) + K @ R @ Kt
    A = ikh @ F
    At = np.swapaxes(A, 1, 2)
    HF = H @ F
    Qm = HF.T @ S_inv @ HF
    g = P.shape[0]
    kron = np.eye(d * d) - np.einsum("gij,gkl->gikjl", At, At).reshape(g, d * d, d * d)
    Lam_inf = np.linalg.solve(kron, Qm.reshape(g, d * d, 1)).reshape(g, d, d)
    rho = np.max(np.abs(np.linalg.eigvals(A)), axis=1).tolist()
    return [
        _Gains(
            F=F,
            P_post=P_post[j],
            S=S[j],
            S_inv=S_inv[j],
            A=A[j],
            K=K[j],
            HF=HF,
            rho=float(rho[j]),
            Lam_inf=Lam_inf[j],
            Qm=Qm[j],
        )
        for j in range(g)
    ]


def _groups(gains: list[_Gains]) -> list[tuple[slice, _Gains]]:
    """Axis slices filtered together: all axes when they share their gains, else each."""
    if all(g is gains[0] for g in gains):
        return [(slice(0, len(gains)), gains[0])]
    return [(slice(a, a + 1), g) for a, g in enumerate(gains)]


def _plan(
    data: _Data, gains: list[_Gains] | None, method: str, burn_cap: int | None = None
) -> list[_Piece]:
    n = data.n
    if method == "filterpy":
        return [_Piece("filterpy", 0, n, True)]
    if gains is None:  # auto, too short for a steady stretch
        return [_Piece("exact", 0, n, True)]
    if method == "steady_state":
        cuts = sorted(i for i in data.inflate if 0 < i < n)
        bounds = [0, *cuts, n]
        return [
            _Piece("steady", a, b, True)
            for a, b in zip(bounds[:-1], bounds[1:], strict=True)
            if b > a
        ]
    rho = max(g.rho for g in gains)
    burn = data.d + (math.ceil(math.log(_RICCATI_TOL) / (2.0 * math.log(rho))) if rho > 0 else 1)
    if burn_cap is not None:
        burn = min(burn, burn_cap)
    clean = data.usable.copy()
    for i in data.inflate:
        clean[i] = False
    # runs [a, b): clean samples joined by regular steps
    joined = np.zeros(n, dtype=bool)  # clean after a clean sample (np.r_: ~10 us a call)
    np.logical_and(clean[1:], clean[:-1], out=joined[1:])
    joined &= data.regular
    starts = np.flatnonzero(clean & ~joined)
    breaks = np.append(np.flatnonzero(~joined), n)
    ends = breaks[np.searchsorted(breaks, starts, side="right")]
    pieces: list[_Piece] = []
    cursor = 0
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        if b - a >= burn + _STEADY_MIN:
            s = a + burn
            if s > cursor:
                pieces.append(_Piece("filterpy", cursor, s, cursor == 0))
            pieces.append(_Piece("steady", s, b, False))
            cursor = b
    if cursor < n:
        pieces.append(_Piece("filterpy", cursor, n, cursor == 0))
    for p in pieces:  # auto: the exact stretches apply filterpy's gains to the data
        if p.kind == "filterpy":
            p.kind = "exact"
    return pieces


#: bytes of a transparent huge page (x86-64 and arm64 Linux)
_HUGE_PAGE = 2 * 2**20
#: arrays of a pass take this many bytes or more: carved from whole huge pages
_HUGE_MIN = 2**20


def _carved(shapes: list[tuple[int, ...] | None]) -> list[NDArray | None]:
    """Uninitialised float arrays of these shapes (None: none), as :func:`numpy.empty`.

    Together ``_HUGE_MIN`` bytes or more, they are views of one block whose start is
    aligned to a huge page: numpy asks the kernel for transparent huge pages on blocks
    of 4 MiB and more, so a trace's first touch of them costs a few huge-page faults
    instead of one fault per 4 KiB page (where huge pages are off, the same arrays on
    small pages). The block lives as long as any of them.
    """
    sizes = [0 if s is None else math.prod(s) for s in shapes]
    total = sum(sizes)
    if total * 8 < _HUGE_MIN:
        return [None if s is None else np.empty(s) for s in shapes]
    span = -(-total * 8 // _HUGE_PAGE) * _HUGE_PAGE  # whole huge pages
    block = np.empty((max(span + _HUGE_PAGE, 4 * 2**20) + 64) // 8)
    at = (-block.ctypes.data % _HUGE_PAGE) // 8
    out: list[NDArray | None] = []
    for shape, size in zip(shapes, sizes, strict=True):
        out.append(None if shape is None else block[at : at + size].reshape(shape))
        at += size
    return out


def _forward(
    data: _Data,
    q: NDArray,
    method: str,
    *,
    gains: list[_Gains] | None = None,
    burn_cap: int | None = None,
) -> _Pass:
    n, k, d, m = data.n, data.k, data.d, data.m
    # (auto: a trace too short for a steady stretch after the shortest burn-in goes
    # through the exact filter whole, as its plan would say, without the gains)
    short = method == "auto" and n < d + 1 + _STEADY_MIN
    if gains is None and method != "filterpy" and not short:
        gains = _all_gains(data, q)
    pieces = _plan(data, gains, method, burn_cap)
    # every sample belongs to one piece, which writes these
    steady = any(p.kind == "steady" for p in pieces)
    xf, zn, mahal, scratch = _carved(
        [
            (k, d, n),
            (k, m, n),
            (k, n) if m > 1 else None,
            (_scratch_size(k, d, m, d, n),) if steady else None,
        ]
    )
    out = _Pass(xf=xf, zn=zn, mahal=mahal, pieces=pieces, scratch=scratch)
    for piece in pieces:
        prev = None
        if not piece.fresh:
            i = piece.lo - 1
            prev = (out.xf[:, :, i].copy(), out.P_end[i])
        if piece.kind == "filterpy":
            _fp_forward(data, q, piece, prev, out)
        elif piece.kind == "exact":
            _ex_forward(data, q, piece, prev, out)
        else:
            _ss_forward(data, gains, piece, prev, out, method == "steady_state")
    return out


def _fill_missing(data: _Data, lo: int, hi: int) -> NDArray:
    """Measurements on [lo, hi), (k, m, n), with unusable samples linearly interpolated."""
    use = data.usable[lo:hi]
    if use.all():
        return data.zt[:, :, lo:hi]
    z = data.z[lo:hi].copy()
    if not use.any():
        raise InsufficientDataError(f"no usable sample between samples {lo} and {hi - 1}")
    t = data.t[lo:hi]
    for a in range(data.k):
        for c in range(data.m):
            z[~use, a, c] = np.interp(t[~use], t[use], z[use, a, c])
    return np.ascontiguousarray(z.transpose(1, 2, 0))


def _ss_forward(
    data: _Data, gains: list[_Gains], piece: _Piece, prev, out: _Pass, fill: bool
) -> None:
    lo, hi = piece.lo, piece.hi
    z = _fill_missing(data, lo, hi) if fill else data.zt[:, :, lo:hi]
    x_init = data.poly_state(lo, hi) if prev is None else prev[0]
    # the innovations are written where their normalised values go (no array of their own)
    nu = out.zn[:, :, lo:hi]
    for ax, g in _groups(gains):
        x = out.xf[ax, :, lo:hi]  # (ka, d, n), written in place
        # x_post[i] = A x_post[i - 1] + K z[i] from x_post[lo - 1] = x_init
        _run_blocks(_operators(g, "forward"), z[ax], x_init[ax], x, scratch=out.scratch)
        # innovations: measured less predicted, nu[i] = z[i] - H F x[i - 1]
        e = nu[ax]
        np.matmul(g.HF, x[:, :, :-1], out=e[:, :, 1:])
        e[:, :, 0] = x_init[ax] @ g.HF.T
        np.subtract(z[ax], e, out=e)
    out.P_end[hi - 1] = np.stack([g.P_post for g in gains])
    unusable = ~data.usable[lo:hi]
    # the smoother reads the innovations back from the normalised ones, unless some
    # (of interpolated samples) are to be NaN there
    keep = nu.copy() if fill and unusable.any() else None
    piece.store = {"gains": gains, "nu": keep}
    if keep is not None:
        nu[:, :, unusable] = np.nan
    _innovation_terms(nu, np.stack([g.S for g in gains]), out, lo, hi)


def _operators(g: _Gains, which: str) -> tuple[NDArray, NDArray, NDArray, int]:
    """:func:`_block_operators` of the steady filter (``"forward"``: measurements to
    filtered means) or smoother (``"backward"``: innovations to ``x_s - x_post``;
    ``"backward_scaled"``: normalised innovations to the same), kept on the gains.

    The backward pass runs the adjoint ``lambda[i - 1] = A' lambda[i] + Bb nu[i]``
    (``Bb = -(H F)' S^-1``) from the end, and ``x_s[i] = x_post[i] - P_post lambda[i]``.
    """
    key = ("blocks", which)
    ops = g.memo.get(key)
    if ops is None:
        horizon = _horizon(g.A.shape[0], g.rho)
        if which == "forward":
            ops = _block_operators(g.A, g.K, g.A, g.K, _BLOCK, False, horizon)
        else:
            Bb = -g.HF.T @ g.S_inv
            if which == "backward_scaled":
                Bb = Bb * np.sqrt(np.diagonal(g.S))[None, :]
            D = np.zeros(Bb.shape)
            ops = _block_operators(g.A.T, Bb, -g.P_post, D, _BLOCK, True, horizon)
        g.memo[key] = ops
    return ops


def _decay_diagonals(A: NDArray, E0: NDArray, P: NDArray, n: int, tol: float) -> NDArray:
    """``diag(P (A')^p E0 A^p P)`` for ``p = 0, 1, ...`` while ``||(A')^p E0 A^p|| > tol``.

    The smoothed covariance of a steady stretch, counted back from its end, is
    ``P - P (Lam_inf + E_p) P`` with ``E_p = (A')^p E0 A^p`` (the adjoint recursion
    ``Lam <- A' Lam A + Qm`` minus its fixed point); this returns the correction
    rows, shape (p_stop, d), computed by stacked matrix powers instead of one step
    at a time (at most ``n`` rows).
    """
    d = A.shape[0]
    block = 128
    rows = []
    Ap = _power_stack(A, block)
    step = Ap[-1] @ A
    cur = np.eye(d)
    for lo in range(0, n, block):
        stack = Ap[: min(block, n - lo)] @ cur  # A^(lo + j)
        E = np.swapaxes(stack, 1, 2) @ E0 @ stack
        norms = np.sqrt(np.einsum("pij,pij->p", E, E))
        small = np.flatnonzero(norms <= tol)
        stop = int(small[0]) if small.size else stack.shape[0]
        rows.append(np.sum((P @ E[:stop]) * P.T, axis=2))  # diag(P E P)
        if small.size:
            break
        cur = step @ cur
    return np.concatenate(rows) if rows else np.zeros((0, d))


def _steady_variances(g: _Gains, n: int | None) -> tuple[NDArray, float, NDArray | None]:
    """A steady stretch's smoothed variances (d,), the tolerance of their decay, and
    (``n`` given) the corrections over the last samples of a stretch of ``n`` samples
    with zero adjoint at its end (:func:`_decay_diagonals`, rows from the end back).

    They depend on the gains (and ``n``) only, and are kept on the gains, the
    corrections for a few lengths.
    """
    memo = g.memo
    if "steady" not in memo:
        P = g.P_post
        tol = _RICCATI_TOL * float(np.linalg.norm(g.Lam_inf)) + 1e-300
        memo["steady"] = (np.diagonal(P - P @ g.Lam_inf @ P), tol)
    steady, tol = memo["steady"]
    if n is None:
        return steady, tol, None
    corr = memo.get(n)
    if corr is None:
        if len(memo) > 8:  # the oldest length out
            del memo[next(k for k in memo if isinstance(k, int))]
        P = g.P_post
        corr = memo[n] = _decay_diagonals(g.A, np.zeros_like(P) - g.Lam_inf, P, n, tol)
        corr.setflags(write=False)
    return steady, tol, corr


def _backward(data: _Data, q: NDArray, fw: _Pass) -> None:
    """Smooth in place: fills ``fw.xs`` and ``fw.var_parts``."""
    # the smoothed means overwrite the filtered ones piece by piece, last piece first
    # (each piece reads the filtered means of its own samples only)
    fw.xs = fw.xf
    fw.var_parts = []
    nxt = None  # (x_s, P_s) at the first sample of the following chained piece
    for pi in range(len(fw.pieces) - 1, -1, -1):
        piece = fw.pieces[pi]
        if piece.kind == "filterpy":
            first = _fp_backward(data, q, piece, nxt, fw)
        elif piece.kind == "exact":
            first = _ex_backward(data, q, piece, nxt, fw)
        else:
            first = _ss_backward(data, q, piece, nxt, fw)
        nxt = None if piece.fresh else first


def _ss_backward(data: _Data, q: NDArray, piece: _Piece, nxt, fw: _Pass):
    lo, hi = piece.lo, piece.hi
    n, k, d = hi - lo, data.k, data.d
    gains: list[_Gains] = piece.store["gains"]
    # the innovations (including those of interpolated samples), or None: they are the
    # normalised ones times their standard deviations
    nu = piece.store["nu"]
    scaled = nu is None
    if scaled:
        nu = fw.zn[:, :, lo:hi]
    first_P = np.empty((k, d, d))
    base = np.empty((k, d))  # steady smoothed variances per axis
    corrs: list[NDArray] = [np.zeros((0, d))] * k  # their corrections, from the end back
    lam = np.zeros((k, d))  # adjoint at the stretch's end: zero, or from the next piece
    Lam = np.zeros((k, d, d))
    if nxt is not None:
        F, Q = _step_matrices(data, q, hi, hi + 1, False)
        for a, g in enumerate(gains):
            # one RTS step from the next piece's smoothed state gives the adjoint at hi-1
            P_post, Fb, Qb = g.P_post, F[0, a], Q[0, a]
            xpost = fw.xf[a, :, hi - 1]
            Ppred = Fb @ P_post @ Fb.T + Qb
            G = P_post @ Fb.T @ np.linalg.inv(Ppred)
            xs_end = xpost + G @ (nxt[0][a] - Fb @ xpost)
            Ps_end = P_post + G @ (nxt[1][a] - Ppred) @ G.T
            Pinv = np.linalg.inv(P_post)
            lam[a] = -Pinv @ (xs_end - xpost)
            La = Pinv @ (P_post - Ps_end) @ Pinv
            Lam[a] = 0.5 * (La + La.T)
    for ax, g in _groups(gains):
        P_post = g.P_post
        # x_s = x_post - P_post lambda, the adjoint run back from lam at the end, in place
        y = fw.xs[ax, :, lo:hi]
        ops = _operators(g, "backward_scaled" if scaled else "backward")
        _run_blocks(ops, nu[ax], lam[ax], y, reverse=True, add=True, scratch=fw.scratch)
        # smoothed covariance: exact from the end until it reaches its steady value
        steady, tol, corr = _steady_variances(g, n if nxt is None else None)
        for a in range(ax.start, ax.stop):
            E0 = Lam[a] - g.Lam_inf
            if nxt is not None:  # the adjoint at the end from the next piece, per axis
                corr = _decay_diagonals(g.A, E0, P_post, n, tol)  # rows from the end back
            base[a] = steady
            corrs[a] = corr
            Lam_first = g.Lam_inf
            if corr.shape[0] == n:  # not converged over the stretch: its first sample exactly
                Apn = np.linalg.matrix_power(g.A, n - 1)
                Lam_first = g.Lam_inf + Apn.T @ E0 @ Apn
            first_P[a] = P_post - P_post @ Lam_first @ P_post
    # the variances: steady, less the corrections over the last samples
    p = max(c.shape[0] for c in corrs)
    tail = np.empty((k, d, p))
    tail[:] = base[:, :, None]
    for a, c in enumerate(corrs):
        if c.shape[0]:
            tail[a, :, p - c.shape[0] :] -= c[::-1].T
    fw.var_parts.append((lo, hi, base, tail))
    return fw.xs[:, :, lo].copy(), first_P
