"""The innovation test: glitches in a trace (smooth stage, part 4).

A normalised innovation beyond :data:`JUMP_SIGMA` standard deviations is tested
against local least-squares models of the raw samples around it (a low-order
polynomial plus one shape): a command change (a first-order response starting at or
before the sample, any time constant from half a step up) is no glitch; a single
sample off the track is an outlier (its update is skipped); a step that persists is a
jump in the measured quantity and re-opens that state component (a teleport keeps
its velocity); a ramp from the sample (a velocity jump, in positions), a kick that
decays as a first-order response does (a collision), or anything the local models fit
poorly re-opens the whole state. Dropped and missing samples come from the time
steps and the non-finite samples (:func:`_structural_glitches`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ident.smooth_kalman import JUMP_SIGMA, _counted, _Data, _Pass
from ident.smooth_steady import _all_gains, _forward, _Gains

__all__ = ["GAP_FACTOR", "JUMP_SIGMA", "Glitch"]

#: A time step longer than this many median steps is reported as dropped samples.
GAP_FACTOR = 1.5
_MAX_PASSES = 8


@dataclass(frozen=True, slots=True)
class Glitch:
    """Something in the trace the kinematic model does not explain.

    Attributes
    ----------
    index : int
        Sample index (into the arrays given to :func:`smooth`) where it shows.
    t_s : float
        Time of that sample, s.
    kind : str
        ``"dropped_samples"`` (the step before this sample is more than
        :data:`GAP_FACTOR` median steps), ``"missing"`` (a run of non-finite samples
        from here; the filter only predicts over it), ``"outlier"`` (one sample more
        than :data:`JUMP_SIGMA` off the track, the samples after it back on it; its
        update is skipped) or ``"jump"`` (a step that persists: a teleport, a warp, a
        reset; the filter's state is re-opened there). A command change, however
        sharp, is not a glitch.
    detail : str
        One line for a person, with the sizes involved.
    shape : str
        For a jump, the local model that explained it: ``"step"`` (the measured
        quantity jumped and stayed: in positions a teleport), ``"ramp"`` (in
        positions, the velocity jumped and stayed), ``"kick"`` (the velocity jumped
        and relaxed back as a first-order response does: a collision) or
        ``"runaway"`` (no local model fits: a warp or a reset); ``"undecided"`` for
        an outlier with too few samples after it to tell it from a jump; else ``""``.
    size : float
        Size of the glitch in ``unit`` (NaN when not measured).
    unit : str
        ``"m"`` or ``"m/s"`` (``""`` with no size).
    """

    index: int
    t_s: float
    kind: str
    detail: str
    shape: str = ""
    size: float = math.nan
    unit: str = ""

    def to_dict(self) -> dict:
        return {"index": self.index, "t_s": self.t_s, "kind": self.kind, "detail": self.detail}


def _settle(gains: list[_Gains] | None, data: _Data) -> int:
    """Samples for a disturbance of the filter to fall to 1 % (at the median step)."""
    if gains is None:
        return 10 * data.d
    rho = max(g.rho for g in gains)
    if rho <= 0.0:
        return data.d + 1
    return int(min(max(math.ceil(math.log(0.01) / math.log(rho)) + data.d, data.d + 2), data.n))


def _detect(data: _Data, q: NDArray, method: str, glitches: dict[int, Glitch]) -> _Pass | None:
    """Find outliers and jumps from the innovations, pass after pass, marking ``data``.

    Returns the last forward pass when it is the filter of ``data`` as marked (what
    :func:`ident.smooth_steady._forward` would compute again), else None. A pass that
    finds only command changes ends the search: they do not change the filter.
    """
    gains = _all_gains(data, q)
    window = _settle(gains, data)
    for _ in range(_MAX_PASSES):
        fw = _forward(data, q, method, gains=gains if method != "filterpy" else None)
        zn = np.abs(fw.zn)
        zn = np.where(np.isfinite(zn), zn, 0.0)  # (k, m, n)
        score = np.max(zn, axis=(0, 1))
        score[~_counted(data)] = 0.0
        for i in (*glitches, *data.cleared):
            score[i] = 0.0
        cand = np.flatnonzero(score > JUMP_SIGMA)
        if cand.size == 0:
            return fw
        axes = np.argmax(np.max(zn[:, :, cand], axis=1), axis=0)
        # the candidates that provably are command changes (as the data stand now)
        change = _command_changes(data, cand, axes)
        allowed = -1
        found = False
        marked: list[int] = []  # this pass's glitches (an outlier's update is skipped)
        for j, i in enumerate(cand.tolist()):
            if i < allowed:
                continue
            if change[j] and not any(abs(i - m) <= _LOCAL_HALF + 1 for m in marked):
                data.cleared.add(i)  # what _classify finds: its samples are unchanged
                continue
            g = _classify(data, i, int(axes[j]), float(score[i]))
            if g is None:
                data.cleared.add(i)  # a change of command: the model's own business
            else:
                glitches[i] = g
                found = True
                marked.append(i)
                allowed = i + window  # the innovations after it are stale until re-run
        if not found:  # every candidate cleared: the next pass would find none
            return fw
    return None


# Local models around a candidate (in units of noise standard deviations): a step in the
# command shows as a first-order response starting at a knot (a kink in velocity, a bend
# in position) and is no glitch; a spike is an outlier; a step (or, in positions, a ramp
# from this sample) a jump.
_LOCAL_HALF = 4
_LOCAL_MARGIN = 9.0  # a glitch model must beat the kink by 3 sigma
_LOCAL_REL = 0.2  # ... and by a fifth of the command change's misfit
_LOCAL_MISFIT = 9.0  # a glitch model this poor (mean squared residual): a runaway


# a kick (collision) relaxes no faster than this, in samples
_KICK_MIN_TAU = 1.0
# time constants (in samples) of the command-change shapes tried, and a pure kink
_LOCAL_TAUS = 0.5 * 2.0 ** (np.arange(29) / 4.0)


def _responses(tau: NDArray, knots: NDArray, deg: int) -> NDArray:
    """Shapes of a first-order response to a command change at each knot, (B, n).

    For a change at ``c`` and ``x = tau - c`` samples after it: in velocity
    (``deg = 1``) ``tr (1 - exp(-x/tr))``, a kink that bends over, and the pure kink
    ``x``; in position (``deg = 2``) their integrals. Zero before the change.
    """
    x = np.maximum(tau[None, :] - knots[:, None], 0.0)[:, None, :]  # (c, 1, n)
    tr = _LOCAL_TAUS[None, :, None]
    bend = tr * -np.expm1(-x / tr)
    kink = x if deg == 1 else 0.5 * x**2
    shapes = np.concatenate([bend if deg == 1 else x - bend, kink], axis=1)
    return shapes.reshape(-1, tau.size)


def _fits(proj: tuple[NDArray, float], X: NDArray, y: NDArray, spike: NDArray | None = None):
    """Least squares of ``y`` (n,) on a base plus each column of ``X`` (n, B).

    ``proj`` is the base's orthonormal basis (n, p) and its squared norm
    (:func:`_base`). With ``spike`` (n,), that column too. Returns the residual sums
    of squares (B,) and the coefficients of the last column (``X``'s, or
    ``spike``'s), (B,). With the base projected out, each design leaves one (or a
    2 x 2) closed-form solve, all designs at once; a column in the span of the others
    gets a zero coefficient, as a ``1e-12`` ridge on the normal equations gives it.
    """
    return _solve(_prepare(proj, X, spike), y)


def _prepare(proj: tuple[NDArray, float], X: NDArray, spike: NDArray | None = None) -> tuple:
    """The part of :func:`_fits` that does not depend on ``y``."""
    Qb, tb = proj
    Xp = X - Qb @ (Qb.T @ X)
    xx = np.einsum("nb,nb->b", Xp, Xp)
    ridge = 1e-12 * (tb + np.einsum("nb,nb->b", X, X))
    if spike is None:
        return Qb, Xp, xx + ridge
    sp = spike - Qb @ (Qb.T @ spike)
    ridge = ridge + 1e-12 * float(spike @ spike)
    xs = sp @ Xp
    a11, a22 = xx + ridge, float(sp @ sp) + ridge
    return Qb, Xp, a11, sp, xs, a22, a11 * a22 - xs * xs


def _solve(prep: tuple, y: NDArray) -> tuple[NDArray, NDArray]:
    """:func:`_fits` from :func:`_prepare`'s designs."""
    Qb = prep[0]
    return _solve_projected(prep, y - Qb @ (Qb.T @ y))


def _solve_projected(prep: tuple, yp: NDArray) -> tuple[NDArray, NDArray]:
    """:func:`_solve` of ``yp``, the data with the design's base projected out."""
    Xp, a11 = prep[1:3]
    xy = yp @ Xp
    if len(prep) == 3:
        c = xy / a11
        r = yp[:, None] - Xp * c
        return np.einsum("nb,nb->b", r, r), c
    sp, xs, a22, det = prep[3:]
    sy = float(sp @ yp)
    c1 = (a22 * xy - xs * sy) / det
    c2 = (a11 * sy - xs * xy) / det
    r = yp[:, None] - Xp * c1 - sp[:, None] * c2
    return np.einsum("nb,nb->b", r, r), c2


def _designs(d: int, tau: NDArray) -> tuple:
    """The local models around a candidate, prepared once per sample pattern.

    ``tau``: the samples' times from the candidate's, in median steps (0 at the
    candidate). Returns the glitch models' names and the prepared designs of the
    glitch models, of the command changes and of the command changes plus an outlier.
    A regular trace has one pattern away from its ends and gaps: cached.
    """
    key = (d, tau.tobytes())
    hit = _DESIGNS.get(key)
    if hit is not None:
        return hit
    deg = d - 1
    base = np.vander(tau, deg + 1, increasing=True)
    at = (tau == 0.0).astype(float)
    later = tau >= 0.0
    names = ["outlier", "step"]
    cols = [at, later.astype(float)]
    if d == 3:
        names.append("ramp")
        cols.append(np.maximum(tau, 0.0))
    # a kick: the velocity jumps (half a step before this sample) and relaxes back
    # (faster than a sample: an outlier's business)
    after = np.where(later, tau + 0.5, 0.0)
    kick_j = np.flatnonzero(_LOCAL_TAUS >= _KICK_MIN_TAU)
    tr = _LOCAL_TAUS[kick_j]
    decay = np.where(later[:, None], np.exp(-after[:, None] / tr), 0.0)  # (n, kicks)
    kicks = decay if d == 2 else np.where(later[:, None], tr * (1.0 - decay), 0.0)
    names += [f"kick{j}" for j in kick_j.tolist()]
    X = np.concatenate([np.stack(cols, axis=1), kicks], axis=1)
    proj = _base(base)
    # a command change: a first-order response from a knot at or before this sample
    knots = np.unique(np.r_[tau[tau <= 0.0], 0.5 * (tau[1:] + tau[:-1])[tau[1:] <= 0.0]])
    shapes = _responses(tau, knots, deg).T  # (n, shapes)
    changes = _prepare(proj, shapes)
    # one bad sample on a curved track (a response under way): the command change's
    # shapes plus the outlier's column
    changes_spike = _prepare(proj, shapes, at)
    terms = _screen_terms(changes, changes_spike)
    out = (names, _prepare(proj, X), changes, changes_spike, terms)
    if len(_DESIGNS) < 512:
        _DESIGNS[key] = out
    return out


_DESIGNS: dict[tuple[int, bytes], tuple] = {}


#: The screen's allowance for rounding (:func:`_screen`), relative to the squared size
#: of the data times the designs' conditioning (its error is below 1e-14 of that).
_SCREEN_REL = 1e-9
#: ... and the worst conditioning of a 2 x 2 solve it takes (``b11 b22 / det``; the
#: designs have about 2), else no screen.
_SCREEN_COND = 100.0


def _screen_terms(changes: tuple, changes_spike: tuple) -> tuple | None:
    """The quadratic forms :func:`_screen` evaluates, per column; None if ill-conditioned.

    A ridge solve ``c = B^-1 g`` (``B = G + diag(r)``, ``G`` the Gram matrix of the
    columns, ``g`` their products with the data) leaves the residual sum of squares
    ``|y|^2 - g' K g`` with ``K = B^-1 (G + 2 diag(r)) B^-1``: returns ``K`` of the
    command changes (B = a11) and of them with the outlier's column (2 x 2), and the
    allowances for rounding of both, relative to ``|y|^2``.
    """
    _Qb, Xp, a11 = changes
    _, _, b11, sp, xs, b22, det = changes_spike
    cond = float(np.max(b11 * b22 / det))
    if not (math.isfinite(cond) and 0.0 < cond <= _SCREEN_COND):
        return None
    xx = np.einsum("nb,nb->b", Xp, Xp)
    k1 = (2.0 * a11 - xx) / (a11 * a11)
    r1, r2 = b11 - xx, b22 - float(sp @ sp)
    det2 = det * det
    k11 = b22 / det + (r1 * b22 * b22 + r2 * xs * xs) / det2
    k12 = -xs / det - (r1 * b22 * xs + r2 * xs * b11) / det2
    k22 = b11 / det + (r1 * xs * xs + r2 * b11 * b11) / det2
    # the solves' coefficients fit at most |y| (|c_j| |X_j| <= |y| sqrt(2 cond) each)
    pad_kink = _SCREEN_REL * 4.0
    pad_ko = _SCREEN_REL * (1.0 + math.sqrt(2.0 * cond)) ** 2 * cond
    return k1, k11, 2.0 * k12, k22, pad_kink, pad_ko


def _screen(terms: tuple, Xp: NDArray, sp: NDArray, yp: NDArray) -> tuple | None:
    """Bounds on the command changes' residual sums of squares, from the normal equations.

    ``yp``: the data with the local polynomial projected out. Returns ``(kink_lo,
    kink_hi, ko_lo)``: :func:`_solve` would give a smallest residual sum of squares
    of the command changes in ``[kink_lo, kink_hi]`` and, with the outlier's column,
    at least ``ko_lo`` (the forms of :func:`_screen_terms`, which equal the solves'
    results but for rounding). None when not finite.
    """
    k1, k11, k12x2, k22, pad_kink, pad_ko = terms
    with np.errstate(all="ignore"):
        yy = float(yp @ yp)
        xy = yp @ Xp
        sy = float(sp @ yp)
        x2 = xy * xy
        rss_kink = yy - float((x2 * k1).max())
        explained = x2 * k11
        explained += xy * (sy * k12x2)
        explained += (sy * sy) * k22
        ko = yy - float(explained.max())
    if not (math.isfinite(rss_kink) and math.isfinite(ko)):
        return None
    return rss_kink - pad_kink * yy, rss_kink + pad_kink * yy, ko - pad_ko * yy


#: The batched screen's own allowance for rounding (:func:`_command_changes`), relative
#: to the squared size of the data (its sums differ from :func:`_classify`'s by rounding).
_BATCH_REL = 1e-8


def _command_changes(data: _Data, cand: NDArray, axes: NDArray) -> NDArray:
    """Which candidates :func:`_classify` would provably find command changes (None).

    ``cand``: candidate samples (sorted), ``axes``: the axis tested at each. The
    candidates are screened together, per sample pattern around them (the usable
    samples :func:`_classify` takes, in median steps from the candidate): every glitch
    model's residual sum of squares (computed again, all candidates at once) must clear
    the command change's bar at the upper bound of its residual (:func:`_screen`'s
    forms), and the outlier test must fail at the bounds, each with :data:`_BATCH_REL`
    of the data's squared size to spare. The others (too few samples, a close call)
    are left to :func:`_classify`: False. Valid while ``data.skip`` stays as it is
    around a candidate.
    """
    out = np.zeros(cand.size, dtype=bool)
    n, t, dt0 = data.n, data.t, data.dt0
    usable = data.ok & ~data.skip
    lo, hi = cand - _LOCAL_HALF - 1, cand + _LOCAL_HALF + 1
    win = np.clip(cand[:, None] + np.arange(-_LOCAL_HALF - 1, _LOCAL_HALF + 1), 0, n - 1)
    full = (lo >= 0) & (hi <= n) & usable[win].all(axis=1)
    # the full windows' patterns at once, then those near the ends or a skipped sample
    tau_full = (t[win[full]] - t[cand[full], None]) / dt0  # as _classify computes them
    groups: dict[bytes, tuple[list[int], list[NDArray]]] = {}
    at_full, win_full = np.flatnonzero(full), win[full]
    if at_full.size:  # a regular trace: (nearly) all of them share the first's pattern
        bits = tau_full.view(np.uint64)
        first = np.all(bits == bits[0], axis=1)
        groups[tau_full[0].tobytes()] = (at_full[first].tolist(), list(win_full[first]))
        at_full, win_full, tau_full = at_full[~first], win_full[~first], tau_full[~first]
    for j, w, tau in zip(at_full.tolist(), win_full, tau_full, strict=True):
        rows, idxs = groups.setdefault(tau.tobytes(), ([], []))
        rows.append(j)
        idxs.append(w)
    for j in np.flatnonzero(~full).tolist():
        i, a = int(cand[j]), max(int(lo[j]), 0)
        idx = a + np.flatnonzero(usable[a : min(int(hi[j]), n)])
        if idx.size < data.d + 3 or idx[-1] <= i:
            continue  # too few samples (after it): _classify's to say
        rows, idxs = groups.setdefault(((t[idx] - t[i]) / dt0).tobytes(), ([], []))
        rows.append(j)
        idxs.append(idx)
    sd = np.sqrt(data.r_var[axes, 0])
    for rows, idxs in groups.values():
        sel = np.array(rows)
        idx = np.array(idxs)  # (c, p)
        tau = (t[idx[0]] - t[cand[sel[0]]]) / dt0
        _names, glitch_models, changes, changes_spike, terms = _designs(data.d, tau)
        if terms is None:
            continue
        k1, k11, k12x2, k22, pad_kink, pad_ko = terms
        Qb, Xg, ag = glitch_models[:3]
        Y = data.z[idx, axes[sel, None], 0] / sd[sel, None]
        with np.errstate(all="ignore"):
            YP = Y - (Y @ Qb) @ Qb.T
            yy = np.einsum("cp,cp->c", YP, YP)
            c = (YP @ Xg) / ag  # (c, B)
            r = YP[:, :, None] - Xg[None] * c[:, None, :]
            rss_min = np.einsum("cpb,cpb->cb", r, r).min(axis=1)
            xy = YP @ changes[1]
            sy = YP @ changes_spike[3]
            kink = yy - (xy * xy * k1).max(axis=1)
            explained = xy * xy * k11 + xy * (sy[:, None] * k12x2) + (sy * sy)[:, None] * k22
            ko = yy - explained.max(axis=1)
            kink_hi = kink + (pad_kink + _BATCH_REL) * yy
            ko_lo = ko - (pad_ko + _BATCH_REL) * yy
            bar = kink_hi - np.maximum(_LOCAL_MARGIN, _LOCAL_REL * kink_hi)
            pad = _SCREEN_REL * (np.abs(kink_hi) + _LOCAL_MARGIN) + _BATCH_REL * yy
            sure = (rss_min - _BATCH_REL * yy > bar + pad) & (ko_lo >= 0.25 * kink_hi)
            sure &= np.isfinite(yy) & (yy < 1e250) & np.isfinite(rss_min)
            sure &= np.isfinite(kink) & np.isfinite(ko) & (np.abs(Y).max(axis=1) < 1e125)
        out[sel] = sure
    return out


def _kink_bar(rss_kink: float) -> float:
    """What a glitch model's residual sum of squares must be within to beat a command
    change with residual ``rss_kink`` (non-decreasing in it)."""
    return rss_kink - max(_LOCAL_MARGIN, _LOCAL_REL * rss_kink)


def _base(base: NDArray) -> tuple[NDArray, float]:
    """Orthonormal basis of the local polynomial's columns and their squared norm."""
    return np.linalg.qr(base)[0], float(np.sum(base * base))


def _classify(data: _Data, i: int, a: int, sigma: float) -> Glitch | None:
    """Test a large innovation at sample ``i`` (axis ``a``) against a command change.

    Returns None for a command change, else the glitch (and marks ``data``).
    """
    t = data.t
    deg = data.d - 1  # local polynomial: linear in velocity, quadratic in position
    lo, hi = max(0, i - _LOCAL_HALF - 1), min(data.n, i + _LOCAL_HALF + 1)
    idx = lo + np.flatnonzero(data.ok[lo:hi] & ~data.skip[lo:hi])  # the usable ones
    unit = "m" if data.d == 3 else "m/s"
    what = "position" if data.d == 3 else "velocity"
    if idx.size < deg + 4 or idx[-1] <= i:  # (none after it)
        data.skip[i] = True
        return Glitch(
            i,
            float(t[i]),
            "outlier",
            f"{sigma:.3g} sigma off the track with too few samples after it to tell an outlier "
            "from a jump; update skipped",
            "undecided",
        )
    sd = math.sqrt(data.r_var[a, 0])
    tau = (t[idx] - t[i]) / data.dt0
    y = data.z[idx, a, 0] / sd
    names, glitch_models, changes, changes_spike, terms = _designs(data.d, tau)
    Qb = glitch_models[0]  # the local polynomial's basis, shared by all the designs
    yp = y - Qb @ (Qb.T @ y)
    rss, coef = _solve_projected(glitch_models, yp)
    # the command changes' solves only decide comparisons: where bounds on their
    # residuals decide them (most candidates, command changes), they are not run
    bounds = _screen(terms, changes[1], changes_spike[3], yp) if terms is not None else None
    rss_kink = None
    if bounds is None or bounds[2] < 0.25 * bounds[1]:  # the outlier test may pass
        rss_kink = float(np.min(_solve_projected(changes, yp)[0]))
        rss_ko, spike_ko = _solve_projected(changes_spike, yp)
        ko = int(np.argmin(rss_ko))
        dof = max(idx.size - deg - 3, 1)
        if (
            float(rss_ko[ko]) < 0.25 * rss_kink
            and float(rss_ko[ko]) / dof <= _LOCAL_MISFIT
            and abs(float(spike_ko[ko])) >= 2.0 * JUMP_SIGMA
        ):
            size = abs(float(spike_ko[ko])) * sd
            return _outlier(data, t, i, size, sigma, unit)
    b = int(np.argmin(rss))
    if names[b].startswith("kick") and rss[0] <= rss[b] + _LOCAL_MARGIN:
        b = 0  # a kick must explain the samples clearly better than a single bad sample
    best, rss_best = names[b], float(rss[b])
    size = abs(float(coef[b])) * sd
    kick_tau_s = math.nan
    if best.startswith("kick"):
        kick_tau_s = float(_LOCAL_TAUS[int(best[4:])]) * data.dt0
        if data.d == 2:  # the jump at the kick itself, from the value half a step later
            size *= math.exp(0.5 * data.dt0 / kick_tau_s)
        else:
            size /= data.dt0
        best = "kick"
    # a glitch model must explain the samples clearly better than a command change
    # (relatively so at high signal-to-noise, where no local shape is exact)
    if rss_kink is not None:
        change = rss_best > _kink_bar(rss_kink)
    else:  # the bar rises with rss_kink: decided at both its bounds, or solved
        pad = _SCREEN_REL * (abs(bounds[1]) + _LOCAL_MARGIN)
        if rss_best > _kink_bar(bounds[1]) + pad:
            change = True
        elif rss_best <= _kink_bar(bounds[0]) - pad:
            change = False
        else:
            change = rss_best > _kink_bar(float(np.min(_solve_projected(changes, yp)[0])))
    if change:
        return None
    runaway = rss_best / max(idx.size - deg - 2, 1) > _LOCAL_MISFIT
    others = np.delete(rss, b)
    clear = others.size and rss_best <= 0.25 * float(np.min(others))
    if best == "outlier" and (not runaway or clear):  # a clear outlier on a curved track
        return _outlier(data, t, i, size, sigma, unit)
    add = np.zeros((data.k, data.d))
    shape, size_unit = ("runaway" if runaway else best), unit
    if best == "kick" and not runaway:
        size_unit = "m/s"
        if data.d == 2:
            prev = idx[idx < i]
            dz = np.abs(data.z[i, :, 0] - data.z[prev[-1], :, 0]) if prev.size else size
            add[:, 0] = (10.0 * dz) ** 2 + 100.0 * data.r_var[:, 0]
        else:
            add[:] = data.diffuse
            data.reset.add(i)
        detail = (
            f"velocity kicked by {size:.4g} m/s ({sigma:.3g} sigma), relaxing back with a time "
            f"constant of about {kick_tau_s:.3g} s: a collision; the filter re-acquired the state"
        )
    elif best == "step" and not runaway:
        prev = idx[idx < i]
        dz = np.abs(data.z[i, :, 0] - data.z[prev[-1], :, 0]) if prev.size else size
        add[:, 0] = (10.0 * dz) ** 2 + 100.0 * data.r_var[:, 0]
        detail = (
            f"{what} jumped by {size:.4g} {unit} ({sigma:.3g} sigma) and stayed; the filter "
            f"re-acquired the {what}"
        )
    else:
        add[:] = data.diffuse
        data.reset.add(i)
        if best == "ramp" and not runaway:
            size, size_unit = size / data.dt0, "m/s"
            detail = (
                f"velocity jumped by {size:.4g} m/s at this sample "
                f"({sigma:.3g} sigma); the filter restarted"
            )
        else:
            detail = (
                f"ran away from the model at this sample ({sigma:.3g} sigma, {what} off by about "
                f"{size:.4g} {unit}): a warp or a reset; the filter restarted"
            )
    data.inflate[i] = add
    return Glitch(i, float(t[i]), "jump", detail, shape, size, size_unit)


def _structural_glitches(t: NDArray, ok: NDArray, dt0: float) -> list[Glitch]:
    out = []
    steps = np.diff(t)
    for i in np.flatnonzero(steps > GAP_FACTOR * dt0) + 1:
        gap = float(steps[i - 1])
        out.append(
            Glitch(
                int(i),
                float(t[i]),
                "dropped_samples",
                f"a gap of {gap:.4g} s before this sample, {gap / dt0:.3g} times the median "
                f"step {dt0:.4g} s (about {max(round(gap / dt0) - 1, 1)} samples missing)",
            )
        )
    bad = ~ok
    first = bad.copy()  # the first of each run of them
    first[1:] &= ~bad[:-1]
    starts = np.flatnonzero(first)
    for s in starts:
        e = s
        while e + 1 < t.size and bad[e + 1]:
            e += 1
        count = e - s + 1
        out.append(
            Glitch(
                int(s),
                float(t[s]),
                "missing",
                f"{count} sample{'s' if count > 1 else ''} not finite (to sample {e}); "
                "the filter predicted over them",
            )
        )
    return out


def _outlier(data, t: NDArray, i: int, size: float, sigma: float, unit: str) -> Glitch:
    """Sample ``i`` is off the track, the samples after it back on it: skip its update."""
    data.skip[i] = True
    return Glitch(
        i,
        float(t[i]),
        "outlier",
        f"off the track by {size:.4g} {unit} ({sigma:.3g} sigma), the samples after it back "
        "on it; update skipped",
        "",
        size,
        unit,
    )
