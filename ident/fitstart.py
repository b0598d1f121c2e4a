"""The starting point of the least-squares fit (:func:`ident.fit.fit_experiment`).

For fixed time constants and dead times the model is linear in the gains and the
initial states, so each candidate (tau, dead time) costs one linear solve
(:func:`ident.response.linear_design`, no sensitivities). The shared-tau grid is
searched coarse to fine in batches (:func:`_grid_argmin`), then each dead time on
its own grid; the start is the exact least-squares solution at the chosen point.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ident.experiment import Experiment
from ident.response import Layout, linear_design_columns

__all__ = ["initial_guess", "linear_solve"]


def _linear_solve(
    ex: Experiment, lay: Layout, tau: NDArray, shift: NDArray, mask: NDArray
) -> tuple[NDArray, float]:
    """Best gains and initial states for fixed time constants and dead times.

    The model is linear in them (its output at zero gains and zero initial state is
    zero), so they solve a linear least-squares problem with the design matrix of
    :func:`ident.response.linear_design` (taken column-major): no tau or dead-time
    sensitivities.
    """
    theta = np.zeros(lay.p)
    theta[lay.tau] = tau
    theta[lay.shift] = shift
    cols = _linear_columns(lay)
    design = linear_design_columns(
        ex, lay, np.asarray(tau, dtype=float)[None], np.asarray(shift)[None]
    )[0]
    # (N, q), the samples axis by axis (the row order changes only the rounding); with
    # no sample missing a view of the design (lstsq copies it as it would the gather)
    A = design.reshape(design.shape[0], -1)
    if mask.all():
        A, b = A.T, ex.y.T.ravel()
    else:
        A, b = A[:, mask.T.ravel()].T, ex.y.T[mask.T]
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
        return theta, math.inf
    try:
        beta, *_ = np.linalg.lstsq(A, b, rcond=None)
    except np.linalg.LinAlgError:
        return theta, math.inf
    r = b - A @ beta
    theta[cols] = beta
    return theta, float(r @ r)


def _linear_columns(lay: Layout) -> NDArray:
    """Indices of the gains and initial states in the parameter vector."""
    return lay.linear


def _grid_sse(ex: Experiment, lay: Layout, tau: NDArray, shift: NDArray, mask: NDArray) -> NDArray:
    """Residual sum of squares of the linear solve at each of ``G`` candidates.

    ``tau`` (G, n_tau) and ``shift`` (G, n_shift); ``inf`` where a candidate's design
    is not finite. The solves go through the column-scaled normal equations (a
    pseudo-inverse by eigendecomposition, batched), the residual itself computed
    explicitly: accurate enough to rank candidates, far cheaper than one ``lstsq``
    each.
    """
    A = linear_design_columns(ex, lay, tau, shift)  # (G, q, k, n)
    G, q = A.shape[:2]
    # the columns (G, q, N), samples axis by axis (the order of the sums only)
    if mask.all():
        A = A.reshape(G, q, -1)
        b = ex.y.T.ravel()
    else:
        A = A[:, :, mask.T]
        b = ex.y.T[mask.T]
    sse = np.full(G, math.inf)
    if not np.all(np.isfinite(b)):
        return sse
    if q == 0:
        sse[:] = float(b @ b)
        return sse
    # the Gram matrices and A^T b of every candidate at once (q is small); a
    # candidate's design is finite exactly when its columns' sums of squares are
    gram = np.matmul(A, A.transpose(0, 2, 1))
    c = np.matmul(A, b)
    ok = np.all(np.isfinite(np.diagonal(gram, axis1=1, axis2=2)), axis=1)
    if not ok.any():
        return sse
    if not ok.all():
        A, gram, c = A[ok], gram[ok], c[ok]
    norm = np.sqrt(np.diagonal(gram, axis1=1, axis2=2))  # column norms
    norm = np.where(norm == 0, 1.0, norm)
    w, V = np.linalg.eigh(gram / (norm[:, :, None] * norm[:, None, :]))
    keep = w > w[:, -1:] * 1e-13  # normal equations: rounding near eps * w_max
    inv = np.where(keep, 1.0 / np.where(keep, w, 1.0), 0.0)
    beta = np.einsum("gqr,gr->gq", V, inv * np.einsum("gqr,gq->gr", V, c / norm)) / norm
    # the residual itself, not b^T b - c^T beta
    r = np.einsum("gq,gqn->gn", beta, A)
    np.subtract(b, r, out=r)
    out = np.einsum("gn,gn->g", r, r)
    sse[ok] = out
    sse[~np.isfinite(sse)] = math.inf
    return sse


def _grid_argmin(sse_at, n: int) -> tuple[int, float]:
    """Index of the smallest of ``n`` grid values, searched coarse to fine.

    ``sse_at(indices)`` evaluates a batch. The grid is sampled every ``stride``
    points, then around the best so far with a stride a third as long, down to one:
    about 15 evaluations instead of 40, the same point as the full search whenever
    the values fall and rise once along the grid. Ties go to the lowest index.
    """
    values = np.full(n, np.nan)
    stride = max(1, math.ceil(n / 6))
    lo, hi = 0, n - 1
    while True:
        idx = np.arange(lo, hi + 1, stride)  # sorted, distinct; then hi if not in it
        if idx[-1] != hi:
            idx = np.append(idx, hi)
        idx = idx[np.isnan(values[idx])]
        if idx.size:
            values[idx] = sse_at(idx)
        done = np.flatnonzero(~np.isnan(values))
        best = int(done[np.argmin(values[done])])
        if stride == 1:
            return best, float(values[best])
        lo, hi = max(best - stride, 0), min(best + stride, n - 1)
        stride = max(1, math.ceil(stride / 3))


def _initial_guess(ex: Experiment, lay: Layout, mask: NDArray, tau_grid: NDArray) -> NDArray:
    """Search over one shared tau (and the dead times) with a linear solve each.

    The tau grid is searched coarse to fine (:func:`_grid_argmin`), each batch of
    candidates evaluated at once (:func:`_grid_sse`); the dead times are then refined
    one at a time on their grids, each move kept only when it lowers the sum of
    squares. The start is the exact linear solve at the best point.
    """
    shift_grids = [np.linspace(lo, hi, 6) for lo, hi in ex.shift_bounds]
    shift = np.array([g[0] for g in shift_grids]) if shift_grids else np.zeros(0)
    tau_grid = np.asarray(tau_grid, dtype=float)
    taus = np.repeat(tau_grid[:, None], lay.n_tau, axis=1)

    def tau_sse(idx: NDArray) -> NDArray:
        return _grid_sse(ex, lay, taus[idx], np.tile(shift, (idx.size, 1)), mask)

    i, best = _grid_argmin(tau_sse, tau_grid.size)
    tau = taus[i]
    # refine the dead times one at a time on their grids
    for s_i, grid in enumerate(shift_grids):
        cand = np.tile(shift, (grid.size, 1))
        cand[:, s_i] = grid
        sse = _grid_sse(ex, lay, np.tile(tau, (grid.size, 1)), cand, mask)
        j = int(np.argmin(sse))
        if sse[j] < best:
            best, shift = sse[j], cand[j]
    return _linear_solve(ex, lay, tau, shift, mask)[0]


#: Public names of the two entry points.
linear_solve = _linear_solve
initial_guess = _initial_guess
