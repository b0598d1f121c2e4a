"""The first-order model over an :class:`~ident.experiment.Experiment`.

:func:`simulate_experiment` gives the model output at the experiment's samples, and
its Jacobian, for a parameter vector laid out as :class:`Layout` says
(``[tau..., gain..., shift..., initial...]``, the order of
:meth:`~ident.experiment.Experiment.parameter_names`); the fitter and the fit
result both use it. The response itself is :func:`ident.model.piecewise_response`.
:func:`linear_design` gives, for many candidate time constants and dead times at
once, the design matrix of the parameters the output is linear in (gains, initial
states): the fitter's starting point and its profile likelihood need only that, not
the full Jacobian.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ident.errors import UsageError
from ident.experiment import Experiment
from ident.model import _affine_scan, _propagate, _transfer_blocks, piecewise_response

__all__ = [
    "Layout",
    "linear_design",
    "linear_design_columns",
    "model_output",
    "simulate_experiment",
]


class Layout:
    """Parameter vector layout: [tau..., gain..., shift..., initial...]."""

    def __init__(self, ex: Experiment) -> None:
        self.n_tau, self.n_gain, self.n_shift = ex.n_tau, ex.n_gain, ex.n_shift
        k = ex.k
        self.k = k
        if ex.offset:
            self.n_init = k * (1 + ex.n_stretch * ex.free_initial)
        else:
            per = 2 * k if ex.measured == "position" else k
            self.n_init = per * ex.n_stretch
        self.tau = slice(0, self.n_tau)
        self.gain = slice(self.n_tau, self.n_tau + self.n_gain)
        a = self.n_tau + self.n_gain
        self.shift = slice(a, a + self.n_shift)
        self.init = slice(a + self.n_shift, a + self.n_shift + self.n_init)
        self.p = a + self.n_shift + self.n_init
        #: indices of the parameters the output is linear in: gains, initial states
        self.linear = np.concatenate(
            (np.arange(self.gain.start, self.gain.stop), np.arange(*self.init.indices(self.p)))
        )


def simulate_experiment(
    ex: Experiment, lay: Layout, theta: NDArray, want_jac: bool
) -> tuple[NDArray, NDArray | None]:
    """Model output (n, k) and its Jacobian (n, k, p) at parameters ``theta``."""
    k, p = ex.k, lay.p
    tau = theta[lay.tau]
    gain = theta[lay.gain]
    shift = theta[lay.shift]
    init = theta[lay.init]
    n = ex.t.size
    parts = _sim_parts(ex, lay)
    whole = len(parts) == 1 and parts[0][1].size == n  # one stretch, every sample
    yhat = None if whole else np.empty((n, k))
    jac = np.zeros((n, k, p)) if want_jac and not whole else None
    pos = ex.measured == "position"
    for s, samples, ts, tg, gg, sg, has_shift, T0, W in parts:
        T = T0.copy()
        T[has_shift] += shift[sg[has_shift]]
        T[0] = ts[0]
        # a dead time may push a change past the next one only if bounds allow it
        T = np.maximum.accumulate(T)
        U = W * gain[gg][:, None]
        if ex.offset:
            v0 = init[k * (1 + s) : k * (2 + s)] if ex.free_initial else np.zeros(k)
            x0 = None
        elif pos:
            base = s * 2 * k
            v0 = init[base : base + k]
            x0 = init[base + k : base + 2 * k]
        else:
            v0 = init[s * k : (s + 1) * k]
            x0 = None
        sens = _sensitivity_seeds(ex, lay, s) if want_jac else None
        out = piecewise_response(ts, T, U, tau[tg], v0, x0, sensitivities=sens)
        key = "x" if pos else "v"
        if whole:
            yhat, jac = out[key], out.get("d" + key)
            continue
        yhat[samples] = out[key]
        if want_jac:
            jac[samples] = out["d" + key]
    if ex.offset:
        yhat = yhat + init[None, :k]
        if want_jac:
            jac[:, np.arange(k), lay.init.start + np.arange(k)] = 1.0
    return yhat, jac


def _sim_parts(ex: Experiment, lay: Layout) -> list[tuple]:
    """Per stretch, the parts of :func:`simulate_experiment` no parameter changes.

    Kept on ``lay`` (one layout serves one experiment through a fit).
    """
    cached = getattr(lay, "_sim_parts", None)
    if cached is not None and cached[0] is ex:
        return cached[1]
    parts = []
    for s in range(ex.n_stretch):
        iv = np.flatnonzero(ex.interval_stretch == s)
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size == 0:
            continue
        tg, gg, sg = ex.tau_group[iv], ex.gain_group[iv], ex.shift_group[iv]
        T0 = ex.change_times[iv].astype(float)
        parts.append((s, samples, ex.t[samples], tg, gg, sg, sg >= 0, T0, ex.w[iv]))
    lay._sim_parts = (ex, parts)
    lay._sens_seeds = {}
    return parts


def _sensitivity_seeds(ex: Experiment, lay: Layout, s: int) -> dict[str, NDArray]:
    """The forward-sensitivity seeds of stretch ``s`` (they do not depend on theta)."""
    seeds = lay._sens_seeds.get(s)
    if seeds is not None:
        return seeds
    k, p = ex.k, lay.p
    pos = ex.measured == "position"
    iv = np.flatnonzero(ex.interval_stretch == s)
    tg, gg, sg = ex.tau_group[iv], ex.gain_group[iv], ex.shift_group[iv]
    has_shift = sg >= 0
    W = ex.w[iv]
    m = iv.size
    dU = np.zeros((m, k, p))
    dU[np.arange(m), :, lay.n_tau + gg] = W
    dTAU = np.zeros((m, p))
    dTAU[np.arange(m), tg] = 1.0
    dshift = np.zeros((m, p))
    rows = np.flatnonzero(has_shift)
    rows = rows[rows > 0]
    dshift[rows, lay.shift.start + sg[rows]] = 1.0
    Sv = np.zeros((k, p))
    Sx = np.zeros((k, p))
    if ex.offset and ex.free_initial:
        base = lay.init.start + k * (1 + s)
        Sv[np.arange(k), base + np.arange(k)] = 1.0
    if not ex.offset:
        if pos:
            base = lay.init.start + s * 2 * k
            Sv[np.arange(k), base + np.arange(k)] = 1.0
            Sx[np.arange(k), base + k + np.arange(k)] = 1.0
        else:
            base = lay.init.start + s * k
            Sv[np.arange(k), base + np.arange(k)] = 1.0
    seeds = {"u": dU, "tau": dTAU, "shift": dshift, "v0": Sv}
    if pos:
        seeds["x0"] = Sx
    for arr in seeds.values():
        arr.setflags(write=False)
    lay._sens_seeds[s] = seeds
    return seeds


def linear_design(ex: Experiment, lay: Layout, tau: NDArray, shift: NDArray) -> NDArray:
    """Design matrices of the linear parameters for several candidate tau and dead times.

    For fixed time constants and dead times the model output is linear in the gains
    and initial states (and is zero when they are zero), so it is ``A @ beta`` with
    ``beta = theta[[gain..., initial...]]``. This evaluates ``A`` for ``G`` candidates
    at once, without the tau and dead-time sensitivities that
    :func:`simulate_experiment` propagates for the full Jacobian: the state at each
    command change follows the exact per-interval update of
    :func:`ident.model.piecewise_response`, vectorised over candidates and samples.

    Parameters
    ----------
    ex : Experiment
    lay : Layout
    tau : ndarray, shape (G, n_tau)
        Time constants per candidate, s (> 0).
    shift : ndarray, shape (G, n_shift)
        Dead times per candidate, s.

    Returns
    -------
    ndarray, shape (G, n, k, q)
        ``q = n_gain + n_init``: the columns of the gains then the initial states.
    """
    return np.ascontiguousarray(linear_design_columns(ex, lay, tau, shift).transpose(0, 3, 2, 1))


def linear_design_columns(ex: Experiment, lay: Layout, tau: NDArray, shift: NDArray) -> NDArray:
    """:func:`linear_design` column-major: shape (G, q, k, n), samples along the last axis.

    The layout the candidates' normal equations want (each column contiguous);
    ``linear_design(...)`` is this array transposed to (G, n, k, q).
    """
    tau = np.atleast_2d(np.asarray(tau, dtype=float))
    shift = np.asarray(shift, dtype=float).reshape(tau.shape[0], -1)
    G, k = tau.shape[0], ex.k
    ng = lay.n_gain
    q = ng + lay.n_init
    n = ex.t.size
    pos = ex.measured == "position"
    parts = _design_parts(ex, lay)
    whole = len(parts) == 1 and parts[0][0].size == n  # one stretch, every sample
    A = None if whole else np.zeros((G, q, k, n))
    ax = np.arange(k)
    for samples, ts, tg, sg, has_shift, T0, dU, Sv, Sx in parts:
        m = T0.size
        T = np.repeat(T0[None, :], G, axis=0)
        T[:, has_shift] += shift[:, sg[has_shift]]
        T[:, 0] = ts[0]
        T = np.maximum.accumulate(T, axis=1)
        TAU = tau[:, tg]  # (G, m)
        seeded = np.argwhere(Sv[:, ng:] != 0)
        if not pos and np.all(Sv[seeded[:, 0], ng + seeded[:, 1]] == 1.0):
            out = _velocity_design(G, m, k, q, ng, ts, T, TAU, dU, Sv, seeded)
        else:
            out = _general_design(G, m, k, q, ts, T, TAU, dU, Sv, Sx, pos).transpose(0, 3, 2, 1)
        if whole:
            A = out
        else:
            A[..., samples] = out
    if ex.offset:
        A[:, ng + ax, ax, :] = 1.0
    return A


def _sample_interval(G: int, m: int, ts: NDArray, T: NDArray) -> NDArray:
    """Interval of each sample per candidate, (G, ns) (a sample at a change time
    belongs to the new interval: ``searchsorted(side="right")``)."""
    if G * ts.size * m <= 200_000:  # all candidates at once
        return np.count_nonzero(T[:, None, 1:] <= ts[None, :, None], axis=2)
    J = np.empty((G, ts.size), dtype=np.intp)
    for g in range(G):
        J[g] = np.searchsorted(T[g, 1:], ts, side="right")
    return J


def _velocity_design(G, m, k, q, ng, ts, T, TAU, dU, Sv, seeded) -> NDArray:
    """:func:`linear_design_columns` of one stretch of a velocity output, (G, q, k, ns).

    The same numbers as :func:`_general_design`, computed only where they are not
    zero: the gain columns through the exact update, and each initial state's
    column, which is its free decay (the product of the interval factors) on its own
    axis, the same for every axis.
    """
    w = k * ng
    Vg = np.empty((G, m, w))
    Vg[:, 0] = Sv[:, :ng].reshape(w)
    dUg = np.ascontiguousarray(dU[:, :, :ng]).reshape(m, w)
    phi = np.ones((G, m))
    if m > 1:
        E = np.exp(-np.diff(T, axis=1) / TAU[:, :-1])
        # Vg[j+1] = e_j Vg[j] + (1 - e_j) dU_j, every interval and candidate at once
        b = (1.0 - E)[:, :, None] * dUg[None, :-1]
        if G == 1:
            _propagate(_transfer_blocks(E), Vg, b)
        else:
            _affine_scan(E, Vg, b)
        phi[:, 1:] = np.multiply.accumulate(E, axis=1)
    ns = ts.size
    # the gain columns, U + (V - U) e, column-major (G, w, ns): the per-sample factor
    # runs along the long axis
    DT = (Vg - dUg[None]).transpose(0, 2, 1)  # (G, w, m)
    UT = dUg.T
    if G == 1 or np.all(T[1:] == T[0]):  # no dead time: one interval index for all
        # interval j holds the samples from the first at or after T_j
        edges = np.searchsorted(ts, T[0], side="left")
        edges[0] = 0
        counts = np.empty(m, dtype=np.intp)
        np.subtract(edges[1:], edges[:-1], out=counts[:-1])
        counts[-1] = ns - edges[-1]
        h = ts[None, :] - np.repeat(T, counts, axis=1)
        e = np.exp(-h / np.repeat(TAU, counts, axis=1))
        gains = np.repeat(DT, counts, axis=2)
        gains *= e[:, None, :]
        gains += np.repeat(UT, counts, axis=1)[None]
        decay = np.repeat(phi, counts, axis=1)
    else:
        J = _sample_interval(G, m, ts, T)
        flat = (np.arange(G)[:, None] * m + J).ravel()  # (candidate, interval) of each sample
        h = ts[None, :] - np.take(T, flat).reshape(G, ns)
        e = np.exp(-h / np.take(TAU, flat).reshape(G, ns))
        gains = np.take_along_axis(DT, J[:, None, :], axis=2)
        gains *= e[:, None, :]
        gains += np.take(UT, J, axis=1).transpose(1, 0, 2)
        decay = np.take(phi, flat).reshape(G, ns)
    decay *= e
    out = np.zeros((G, q, k, ns))
    out[:, :ng] = gains.reshape(G, k, ng, ns).transpose(0, 2, 1, 3)
    for a, c in seeded.tolist():
        out[:, ng + c, a] = decay
    return out


def _general_design(G, m, k, q, ts, T, TAU, dU, Sv, Sx, pos) -> NDArray:
    """:func:`linear_design` of one stretch, (G, ns, k, q), every column propagated."""
    # states at the (shifted) change times: the exact update across each interval
    V = np.empty((G, m, k, q))
    V[:, 0] = Sv
    if pos:
        X = np.empty((G, m, k, q))
        X[:, 0] = Sx
    if m > 1:
        span = np.diff(T, axis=1)  # (G, m - 1)
        E = np.exp(-span / TAU[:, :-1])
        for j in range(m - 1):
            dvu = V[:, j] - dU[j]
            e = E[:, j, None, None]
            V[:, j + 1] = dU[j] + dvu * e
            if pos:
                X[:, j + 1] = (
                    X[:, j]
                    + dU[j] * span[:, j, None, None]
                    + dvu * (TAU[:, j] * (1.0 - E[:, j]))[:, None, None]
                )
    J = _sample_interval(G, m, ts, T)
    rows = np.arange(G)[:, None]
    h = ts[None, :] - T[rows, J]  # (G, ns)
    tj = TAU[rows, J]
    e = np.exp(-h / tj)[..., None, None]
    Vj = V[rows, J]
    Uj = dU[J]
    if pos:
        return X[rows, J] + Uj * h[..., None, None] + (Vj - Uj) * (tj[..., None, None] * (1.0 - e))
    return Uj + (Vj - Uj) * e


def _design_parts(ex: Experiment, lay: Layout) -> list[tuple]:
    """Per stretch, what :func:`linear_design` needs that no parameter changes.

    Kept on ``lay`` (one layout serves one experiment through a fit or a profile).
    """
    cached = getattr(lay, "_design_parts", None)
    if cached is not None and cached[0] is ex:
        return cached[1]
    k, ng = ex.k, lay.n_gain
    q = ng + lay.n_init
    pos = ex.measured == "position"
    ax = np.arange(k)
    parts = []
    for s in range(ex.n_stretch):
        iv = np.flatnonzero(ex.interval_stretch == s)
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size == 0:
            continue
        m = iv.size
        tg, gg, sg = ex.tau_group[iv], ex.gain_group[iv], ex.shift_group[iv]
        dU = np.zeros((m, k, q))
        dU[np.arange(m), :, gg] = ex.w[iv]
        Sv = np.zeros((k, q))
        Sx = np.zeros((k, q))
        if ex.offset:
            if ex.free_initial:
                Sv[ax, ng + k * (1 + s) + ax] = 1.0
        elif pos:
            Sv[ax, ng + s * 2 * k + ax] = 1.0
            Sx[ax, ng + s * 2 * k + k + ax] = 1.0
        else:
            Sv[ax, ng + s * k + ax] = 1.0
        T0 = ex.change_times[iv].astype(float)
        parts.append((samples, ex.t[samples], tg, sg, sg >= 0, T0, dU, Sv, Sx))
    lay._design_parts = (ex, parts)
    return parts


def model_output(
    ex: Experiment,
    tau_s: NDArray,
    gain: NDArray,
    shift_s: NDArray,
    initial: NDArray,
) -> NDArray:
    """The model's output for an experiment at given parameters (no fitting).

    Used to predict new data with a fitted model. Parameter shapes follow
    :class:`FitResult`.
    """
    lay = Layout(ex)
    theta = np.r_[tau_s, gain, shift_s, initial].astype(float)
    if theta.size != lay.p:
        raise UsageError(f"model_output: expected {lay.p} parameters, got {theta.size}")
    return simulate_experiment(ex, lay, theta, want_jac=False)[0]
