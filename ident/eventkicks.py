"""Collisions from the first-order model itself: a one-tick jump no command explains.

Between two command changes a first-order response sampled at a regular step obeys,
on every axis ``a``, ``v[n+1] = k v[n] + c_a`` with the same ``k`` on all axes (EVE's
exact tick update: ``k = exp(-dt / tau)``, ``c_a = (1 - k) u_a``; an Euler update is
the same relation with ``k = 1 - dt / tau``). An unlogged velocity kick right after
sample ``n`` leaves a single residual ``k * kick`` at the step ``n -> n+1`` and none
after it; an outlier at ``n+1`` leaves two (``e`` and ``-k e``). :func:`first_order_kicks`
fits the relation per command stretch and names the single-step residuals far beyond
the noise. It complements the smoother's innovation test (:mod:`ident.smooth`), whose
local polynomial models cannot tell a kick from a command change while the dominant
axis is still relaxing fast at high signal-to-noise: there every shape fits poorly.

Only velocity traces with known command times are tested (an unlogged command is a
step in ``c_a``, which a kick test cannot tell from a kick); steps across a gap, an
irregular step, or a command change (with up to a step of dead time) are not used;
stretches under a moving-target command (approach, orbit, keep_range) are not used;
a stretch the relation does not describe (its residuals well beyond the noise) is
not used.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident.numeric import finite_rows, row_dots, row_max, row_norms
from ident.smooth import JUMP_SIGMA

__all__ = ["KICK_SIGMA", "Kick", "first_order_kicks"]

#: A step's residual beyond this many noise standard deviations (norm over the axes)
#: is a kick candidate.
KICK_SIGMA = 2.0 * JUMP_SIGMA
#: Fewest usable steps a command stretch needs for the relation to be fitted.
MIN_STEPS = 8
#: Command modes whose target velocity moves between commands: not tested.
MOVING_TARGET = frozenset({"approach", "orbit", "keep_range"})
#: A stretch whose robust residual scale exceeds this many times the noise's is not
#: first-order motion under a constant command: not tested.
MISFIT = 2.0
#: Regular steps: within this relative tolerance of the median step.
STEP_RTOL = 1e-4
_MAX_TRIM = 5


@dataclass(frozen=True, slots=True)
class Kick:
    """A velocity kick found by :func:`first_order_kicks`.

    Attributes
    ----------
    index : int
        The first kicked sample (index into the arrays given).
    size : float
        Size of the kick, m/s (the velocity change right after the sample before).
    sigma : float
        Its residual in noise standard deviations.
    k : float
        The stretch's per-step factor (``exp(-dt / tau)``).
    """

    index: int
    size: float
    sigma: float
    k: float


def _usable_steps(
    t: NDArray, finite: NDArray, command_t: NDArray, modes: Sequence[str], dt0: float
) -> tuple[NDArray, NDArray]:
    """Usable steps ``n -> n+1`` and the command stretch each belongs to."""
    dt = np.diff(t)
    ok = finite[:-1] & finite[1:] & (np.abs(dt - dt0) <= STEP_RTOL * dt0)
    # a command at tc takes effect in [tc, tc + dt0): a step with one in
    # (t_n - dt0, t_{n+1}] may mix two commands
    lo = np.searchsorted(command_t, t[:-1] - dt0 * (1.0 + 1e-9), side="right")
    hi = np.searchsorted(command_t, t[1:], side="right")
    ok &= lo == hi
    group = hi  # commands in force: those at or before t_n - dt0
    moving = np.array([False] + [m in MOVING_TARGET for m in modes], dtype=bool)
    ok &= ~moving[group]
    return ok, group


def _runs_of(g: NDArray) -> tuple[NDArray, NDArray]:
    """``np.unique(g, return_counts=True)``: one pass, no sort, where ``g`` is non-decreasing
    (sorted times and command times)."""
    if g.size == 0 or not bool(np.all(g[1:] >= g[:-1])):
        return np.unique(g, return_counts=True)
    first = _run_starts(g)
    return g[first], np.diff(np.append(first, g.size))


def _run_starts(g: NDArray) -> NDArray:
    """Indices where a run of equal values of ``g`` starts (``[0]`` when ``g`` is empty)."""
    change = np.empty(max(g.size, 1), dtype=bool)
    change[0] = True
    np.not_equal(g[1:], g[:-1], out=change[1:])
    return np.flatnonzero(change)


def _fit(x: NDArray, y: NDArray, use: NDArray) -> tuple[float, NDArray]:
    """Common ``k`` (clipped to [0, 1]) and per-axis ``c`` of ``y = k x + c`` over ``use``."""
    xu, yu = x[use], y[use]
    m = xu.shape[0]
    # np.mean and np.sum without their wrappers (the same reductions)
    xm, ym = np.add.reduce(xu, axis=0) / m, np.add.reduce(yu, axis=0) / m
    xc, yc = xu - xm, yu - ym
    den = float(np.add.reduce(xc**2, axis=None))
    k = float(np.add.reduce(xc * yc, axis=None)) / den if den > 0.0 else 0.0
    k = min(max(k, 0.0), 1.0)
    return k, ym - k * xm


#: The screen's allowance for rounding (:func:`_calm`), in multiples of its error bound.
_SCREEN_SAFETY = 1.0e3


def _calm(x: NDArray, y: NDArray, usable: NDArray, group: NDArray, gs: NDArray) -> NDArray:
    """Stretches ``gs`` whose first fit provably leaves every step within :data:`KICK_SIGMA`.

    The first fit of :func:`first_order_kicks` (all usable steps of a stretch) for all
    the stretches at once, by segment sums. Its scores differ from the per-stretch
    fit's only by rounding; a stretch whose highest score clears :data:`KICK_SIGMA` by
    more than :data:`_SCREEN_SAFETY` times a bound on that difference has no step
    trimmed there, so nothing to claim. Returns a mask over ``gs``.
    """
    if gs.size == 0:
        return np.zeros(0, dtype=bool)
    with np.errstate(all="ignore"):  # absurd values: not calm (the fits then say why)
        return _calm_stretches(x, y, usable, group, gs)


def _calm_stretches(x: NDArray, y: NDArray, usable: NDArray, group: NDArray, gs: NDArray):
    """:func:`_calm` of at least one stretch (floating-point errors left to the caller)."""
    at = np.searchsorted(gs, group)  # where each step's stretch is (or would be) in gs
    listed = at < gs.size
    listed[listed] = gs[at[listed]] == group[listed]
    idx = np.flatnonzero(usable & listed)
    seg = at[idx]  # stretch of each step, 0 .. len(gs) - 1
    starts = _run_starts(seg)
    m = np.diff(np.append(starts, idx.size)).astype(float)
    # np.take: the rows x[idx] are, gathered whole (indexing copies a short row at a time)
    X, Y = np.take(x, idx, axis=0), np.take(y, idx, axis=0)
    xm = np.add.reduceat(X, starts, axis=0) / m[:, None]
    ym = np.add.reduceat(Y, starts, axis=0) / m[:, None]
    xc, yc = X - np.take(xm, seg, axis=0), Y - np.take(ym, seg, axis=0)
    sxx = np.add.reduceat(row_dots(xc, xc), starts)
    sxy = np.add.reduceat(row_dots(xc, yc), starts)
    syy = np.add.reduceat(row_dots(yc, yc), starts)
    k_raw = np.where(sxx > 0.0, sxy / sxx, 0.0)
    k = np.clip(k_raw, 0.0, 1.0)
    c = ym - k[:, None] * xm
    r = Y - np.take(k, seg)[:, None] * X - np.take(c, seg, axis=0)
    score = np.sqrt(row_dots(r, r)) / np.take(np.sqrt(1.0 + k * k), seg)
    top = np.maximum.reduceat(score, starts)
    # rounding: the centred values are off by at most e (a sum of m terms of size at
    # most `size`, then a difference), the sums of products by ds, k by dk (clipping
    # does not widen it), c by dc; a step's score then by `bound`
    eps = np.finfo(float).eps
    size = np.maximum.reduceat(row_max(np.maximum(np.abs(X), np.abs(Y))), starts)
    e = (m + 2.0) * eps * size
    n3 = 3.0 * m
    ds = 2.0 * np.sqrt(n3) * e * (np.sqrt(sxx) + np.sqrt(syy)) + n3 * e * e
    ds += n3 * eps * (sxx + np.abs(sxy) + syy)
    dk = np.where(sxx > 2.0 * ds, (ds + np.abs(k_raw) * ds) / (sxx - ds), np.inf)
    dc = 2.0 * e + dk * size
    bound = math.sqrt(3.0) * (2.0 * dk * size + 3.0 * dc + 10.0 * eps * size)
    bound += 2.0 * dk * (top + 1.0)
    calm = top + _SCREEN_SAFETY * bound < KICK_SIGMA
    return calm & np.isfinite(top) & np.isfinite(bound)


def first_order_kicks(
    t: NDArray,
    vel: NDArray,
    noise: NDArray,
    command_t: NDArray,
    command_mode: Sequence[str],
) -> list[Kick]:
    """Velocity kicks: single-step jumps the first-order relation cannot make.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times, s, increasing.
    vel : ndarray, shape (n, k)
        Measured velocity, m/s (non-finite rows: missing).
    noise : ndarray, shape (k,)
        Velocity noise standard deviation per axis, m/s (> 0).
    command_t : ndarray, shape (c,)
        Command (and module change) times, s, sorted.
    command_mode : sequence of str, length c
        Their modes.

    Returns
    -------
    list of Kick
        In sample order; empty without commands or usable stretches.

    Notes
    -----
    Per command stretch of at least :data:`MIN_STEPS` usable steps, the relation is
    fitted by least squares on the noise-scaled velocities, the worst step dropped
    and the fit repeated while its residual exceeds :data:`KICK_SIGMA` (at most a
    few times). A dropped step ``n -> n+1`` is a kick when the steps before and after
    it are usable and within :data:`ident.smooth.JUMP_SIGMA` of the relation, and
    the step after is not what an outlier at ``n+1`` leaves (``-k`` times the
    residual) by more than :data:`ident.smooth.JUMP_SIGMA`.
    """
    n = t.size
    if command_t.size == 0 or n < MIN_STEPS + 1:
        return []
    finite = finite_rows(vel)
    dt0 = float(np.median(np.diff(t)))
    usable, group = _usable_steps(t, finite, command_t, command_mode, dt0)
    z = (vel if finite.all() else np.where(finite[:, None], vel, 0.0)) / noise[None, :]
    x, y = z[:-1], z[1:]
    # t and the command times are sorted, so the stretch of each step never decreases:
    # a stretch is one run of steps [lo, hi), and only its rows are looked at
    gs, count = _runs_of(group[usable])
    # a stretch of MIN_STEPS steps has none trimmed (the trim stops there): no claim
    gs = gs[count > MIN_STEPS]
    gs = gs[~_calm(x, y, usable, group, gs)]
    los = np.searchsorted(group, gs, side="left").tolist()
    his = np.searchsorted(group, gs, side="right").tolist()
    out = []
    for lo, hi in zip(los, his, strict=True):
        xs, ys, steps = x[lo:hi], y[lo:hi], usable[lo:hi]
        use = steps.copy()
        used, refit = int(np.count_nonzero(use)), True
        for _ in range(_MAX_TRIM):
            k, c = _fit(xs, ys, use)
            score = row_norms(ys - k * xs - c) / math.sqrt(1.0 + k * k)
            worst = int(np.argmax(np.where(use, score, -1.0)))
            if score[worst] <= KICK_SIGMA or used <= MIN_STEPS:
                refit = False  # the fit is over the steps still in use
                break
            use[worst] = False
            used -= 1
        if used == int(np.count_nonzero(steps)):
            continue  # no step dropped: nothing to claim
        if refit:
            k, c = _fit(xs, ys, use)
        r = (ys - k * xs - c) / math.sqrt(1.0 + k * k)
        score = row_norms(r)
        if float(score[use].max()) > KICK_SIGMA:
            continue  # more jumps than kicks: not first-order motion here
        dropped = np.flatnonzero(steps & ~use & (score > KICK_SIGMA))
        mad = float(np.median(np.abs(r[use] - np.median(r[use], axis=0))))
        if 1.4826 * mad > MISFIT:
            continue
        last = hi - lo - 1
        for s in dropped.tolist():
            # the steps either side (in this stretch) decide kick or outlier
            if s == 0 or s >= last or not (steps[s - 1] and steps[s + 1]):
                continue
            if score[s - 1] > JUMP_SIGMA or score[s + 1] > JUMP_SIGMA:
                continue
            if float(np.linalg.norm(r[s + 1] + k * r[s])) <= JUMP_SIGMA:
                continue  # what an outlier at s + 1 leaves
            if k <= 0.0:
                continue
            size = float(np.linalg.norm((ys[s] - k * xs[s] - c) * noise)) / k
            out.append(Kick(lo + s + 1, size, float(score[s]), k))
    return sorted(out, key=lambda q: q.index)
