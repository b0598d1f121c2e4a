"""Linear time-invariant recursions run over blocks of samples (for the steady-state smoother).

The steady-state filter and smoother of :mod:`ident.smooth_steady` are recursions
``s[j+1] = M s[j] + B u[j]``, ``y[j] = C s[j] + D u[j]`` with constant matrices.
Run sample by sample they cost a Python step, or a :func:`scipy.signal.lfilter` call
per output through transfer functions (whose polynomial form also loses digits when
the poles are near 1); here a trace is cut into blocks of ``L`` samples and runs as
matrix products: each block's final state from its inputs, a scan over the blocks
for the state each starts in, and each output's samples from the block's inputs and
starting state. No third-party library is needed beyond numpy.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray

#: samples of a block of :func:`_run_blocks`: its products cost ``L + d`` multiply-adds
#: per sample and output, its scan ``log2(n / L)`` steps
_BLOCK = 16


def _horizon(d: int, rho: float) -> int:
    """Samples after which a free response of spectral radius ``rho`` is below ``1e-20``
    of its start (zero to rounding); a large number where it does not decay."""
    if rho <= 0.0:
        return d
    if rho >= 1.0:
        return 2**62
    return d + math.ceil(math.log(1e-20) / math.log(rho)) + 16


def _scratch_size(k: int, d: int, m: int, p: int, n: int, L: int = _BLOCK) -> int:
    """Floats of working memory :func:`_run_blocks` needs for ``k`` axes of ``d`` states,
    ``m`` inputs, ``p`` outputs and ``n`` samples in blocks of ``L``."""
    nb = -(-n // L)
    return k * ((m + p) * L + d) * nb


def _block_operators(
    M: NDArray, B: NDArray, C: NDArray, D: NDArray, L: int, reverse: bool, horizon: int
) -> tuple[NDArray, NDArray, NDArray, int]:
    """The recursion ``s[j+1] = M s[j] + B u[j]``, ``y[j] = C s[j] + D u[j]`` over a
    block of ``L`` samples, as matrices.

    ``M`` (d, d), ``B`` (d, m), ``C`` (p, d), ``D`` (p, m). Returns ``G`` (d, m L): the
    state a block ends in from its inputs (columns input by input, sample by sample);
    ``T`` (p, m L + d, L): each output's ``L`` samples from the block's inputs and the
    state it starts in; ``M^L``; and ``horizon``. ``reverse``: the recursion runs from
    a block's last sample to its first (``j`` counts back), the samples in time order.
    """
    d, m = B.shape
    p = C.shape[0]
    Mp = _power_stack(M, L + 1)  # M^0 .. M^L
    CM = C @ Mp[:L]  # (L, p, d): C M^j
    h = np.empty((L + 1, p, m))  # impulse responses D, C B, C M B, ..., then zero
    h[0] = D
    h[1:L] = CM[:-1] @ B
    h[L] = 0.0
    T = np.empty((p, m * L + d, L))
    # (p, m, i, j): the response at sample j to the input at sample i
    T[:, : m * L] = h[_lags(L, reverse)].transpose(2, 3, 0, 1).reshape(p, m * L, L)
    T[:, m * L :] = (CM[::-1] if reverse else CM).transpose(1, 2, 0)
    MB = Mp[:L] @ B  # (L, d, m): M^q B
    G = (MB if reverse else MB[::-1]).transpose(1, 2, 0).reshape(d, m * L)
    return G, T, Mp[L], horizon


@functools.lru_cache(maxsize=8)
def _lags(L: int, reverse: bool) -> NDArray:
    """(i, j) -> the lag ``j - i`` (``reverse``: ``i - j``) of an output at sample ``j``
    behind an input at sample ``i`` of a block, ``L`` where it does not depend on it."""
    lag = np.arange(L)[None, :] - np.arange(L)[:, None]
    if reverse:
        lag = -lag
    lag[lag < 0] = L
    lag.setflags(write=False)
    return lag


def _run_blocks(
    ops: tuple[NDArray, NDArray, NDArray, int],
    u: NDArray,
    s0: NDArray,
    out: NDArray,
    reverse: bool = False,
    add: bool = False,
    scratch: NDArray | None = None,
) -> None:
    """Outputs of the recursion of :func:`_block_operators` for inputs ``u`` (ka, m, n)
    from the states ``s0`` (ka, d), written into (``add``: added to) ``out`` (ka, p, n).

    Blocks of ``L`` samples: matrix products give each block's final state from its
    inputs, a scan over the blocks (Hillis-Steele, by powers of ``M^L``) the state each
    starts in, and one product per output its samples from both. The scan stops once
    its window spans the horizon (the states it leaves out are zero to rounding).
    ``reverse``: the recursion runs from the last sample to the first. ``scratch``:
    memory for the blocks' inputs and (``add``) outputs, at least
    :func:`_scratch_size` floats (None: allocated here).
    """
    G, T, ML, horizon = ops
    ka, m, n = u.shape
    p, w, L = T.shape
    nb = -(-n // L)
    r = n - (nb - 1) * L  # samples of the partial block (1..L): the first run, or the last
    # per block (the last axis): its inputs, then the state it starts in
    if scratch is None:
        scratch = np.empty(_scratch_size(ka, w - m * L, m, p, n, L))
    W = scratch[: ka * w * nb].reshape(ka, w, nb)
    for c in range(m):
        rows, src = W[:, c * L : (c + 1) * L], u[:, c]
        if reverse:  # blocks end at the last sample: the first is padded before its samples
            rows[:, : L - r, 0] = 0.0
            rows[:, L - r :, 0] = src[:, :r]
            rows[:, :, 1:] = src[:, r:].reshape(ka, nb - 1, L).transpose(0, 2, 1)
        else:
            rows[:, :, :-1] = src[:, : n - r].reshape(ka, nb - 1, L).transpose(0, 2, 1)
            rows[:, :r, -1] = src[:, n - r :]
            rows[:, r:, -1] = 0.0
    E = G @ W[:, : m * L]  # (ka, d, nb): the states blocks end in from their inputs alone
    X = W[:, m * L :]  # the states blocks start in: each from the block run before it
    shift, P = 1, ML
    if reverse:
        X[:, :, -1] = s0
        X[:, :, :-1] = E[:, :, 1:]
    else:
        X[:, :, 0] = s0
        X[:, :, 1:] = E[:, :, :-1]
    while shift < nb:
        if reverse:
            X[:, :, :-shift] += P @ X[:, :, shift:]
        else:
            X[:, :, shift:] += P @ X[:, :, :-shift]
        shift *= 2
        if shift * L >= horizon:
            break
        P = P @ P
    Wb = W.transpose(0, 2, 1)[:, None]  # (ka, 1, nb, w)
    if not add and not reverse and nb > 1:  # the whole blocks straight into out
        full = np.lib.stride_tricks.as_strided(
            out, (ka, p, nb - 1, L), (*out.strides[:2], L * out.strides[2], out.strides[2])
        )
        np.matmul(Wb[:, :, :-1], T, out=full)
        out[:, :, n - r :] = (Wb[:, :, -1:] @ T).reshape(ka, p, L)[:, :, :r]
        return
    y = scratch[ka * w * nb : ka * (w + p * L) * nb].reshape(ka, p, nb, L)
    np.matmul(Wb, T, out=y)
    y = y.reshape(ka, p, nb * L)
    y = y[:, :, L - r :] if reverse else y[:, :, :n]
    if add:
        out += y
    else:
        out[...] = y


def _power_stack(A: NDArray, count: int) -> NDArray:
    """``A^j`` for ``j = 0 .. count - 1``, shape (count, d, d), by doubling."""
    d = A.shape[0]
    out = np.empty((count, d, d))
    out[0] = np.eye(d)
    have, Ah = 1, A
    while have < count:
        take = min(have, count - have)
        out[have : have + take] = out[:take] @ Ah
        have += take
        Ah = Ah @ Ah
    return out
