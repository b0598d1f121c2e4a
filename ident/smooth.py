"""Kalman smoothing of measured kinematics: the pipeline's second stage.

:func:`smooth` runs a Kalman filter and Rauch-Tung-Striebel smoother (filterpy) over a
kinematic model, each axis on its own with the same model, and returns a
:class:`Smoothed`: position (when measured), velocity and acceleration with their
standard deviations, the measurement noise and process noise it estimated from the
data, the filter's log-likelihood and the glitches it found (dropped samples, missing
samples, outliers, jumps such as teleports and warps). Its jobs are velocity from
position-only traces, glitch detection, noise estimates, smoothed curves for plots,
and blind segmentation (steps in the smoothed speed and acceleration). It is not the
fit: tau and VMAX are fitted to the raw samples by :mod:`ident.fit`.

:func:`estimate_noise` is the measurement-noise estimate on its own.

Notes
-----
The model per axis is a white-noise-jerk (Wiener-process acceleration) model. With
state ``[p, v, a]`` (position measured) or ``[v, a]`` (velocity only) and a step
``dt`` between samples::

    F = [[1, dt, dt^2/2],        Q = q [[dt^5/20, dt^4/8, dt^3/6],
         [0,  1, dt    ],               [dt^4/8,  dt^3/3, dt^2/2],
         [0,  0, 1     ]]               [dt^3/6,  dt^2/2, dt    ]]

(the lower-right 2 x 2 blocks for ``[v, a]``); ``q`` is the jerk's power spectral
density, m^2/s^5. A first-order response ``dv/dt = (u - v)/tau`` to a
piecewise-constant command has jumps in acceleration at command changes, which the
model absorbs as bursts of jerk; its smoothed acceleration is what blind segmentation
looks at.

Noise is estimated, not tuned. The measurement variance ``R`` comes from a robust
estimate over high-order divided differences (:func:`estimate_noise`); the process
noise ``q`` maximises the filter's log-likelihood given ``R``, per axis (a log-spaced
grid over the filter's bandwidth, then parabolic refinement).

Regularly sampled stretches take a steady-state fast path: the Riccati equation is
solved once (by structured doubling, which agrees with
:func:`scipy.linalg.solve_discrete_are` and is its fallback) and the forward filter
and the backward (Bryson-Frazier form of the RTS) smoother run as linear filters
(:func:`scipy.signal.lfilter`). Stretches of irregular steps, missing samples and
glitches, and a burn-in at the start of each regular stretch (until the filter's
covariance has converged), go through filterpy; the pieces are chained state to
state, so the result is the filterpy result to rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import ArrayLike, NDArray
from scipy import linalg, signal

from ident.errors import InsufficientDataError, InvalidDataError

__all__ = [
    "GAP_FACTOR",
    "JUMP_SIGMA",
    "MIN_SAMPLES",
    "Glitch",
    "Smoothed",
    "estimate_noise",
    "smooth",
]

#: Fewest finite samples :func:`smooth` accepts.
MIN_SAMPLES = 5
#: A normalised innovation beyond this many standard deviations is a glitch.
JUMP_SIGMA = 6.0
#: A time step longer than this many median steps is reported as dropped samples.
GAP_FACTOR = 1.5
#: Steps within this relative tolerance of the median step count as regular.
REGULAR_RTOL = 1e-4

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
# auto: a regular stretch takes the fast path when it holds at least this many samples
# beyond the covariance burn-in
_STEADY_MIN = 200
_MAX_PASSES = 8
_RICCATI_TOL = 1e-12
_DOUBLING_STEPS = 60
_DOUBLING_TOL = 1e-14


# --------------------------------------------------------------------------- results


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
    """

    index: int
    t_s: float
    kind: str
    detail: str

    def to_dict(self) -> dict:
        return {"index": self.index, "t_s": self.t_s, "kind": self.kind, "detail": self.detail}


def _frozen(a: NDArray | None) -> NDArray | None:
    if a is not None:
        a.setflags(write=False)
    return a


@dataclass(frozen=True, slots=True)
class Smoothed:
    """Smoothed kinematics of one trace (the result of :func:`smooth`).

    Arrays have one row per sample and one column per axis (``k``, usually 3); they
    are read-only. Units are the data's: m, m/s, m/s^2 for ships.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times, s.
    position, position_std : ndarray, shape (n, k), or None
        Smoothed position and its standard deviation, m (None when only velocity
        was measured).
    velocity, velocity_std : ndarray, shape (n, k)
        Smoothed velocity and its standard deviation, m/s.
    acceleration, acceleration_std : ndarray, shape (n, k)
        Smoothed acceleration and its standard deviation, m/s^2.
    speed : ndarray, shape (n,)
        Norm of the smoothed velocity, m/s.
    position_noise_std, velocity_noise_std : ndarray, shape (k,), or None
        Estimated measurement noise of each measured quantity, m and m/s.
    process_noise : ndarray, shape (k,)
        Estimated jerk power spectral density ``q`` per axis, m^2/s^5.
    log_likelihood : float
        Log-likelihood of the measurements under the model (innovations form,
        the first samples of each track, which only initialise it, left out).
    glitches : tuple of Glitch
        In sample order.
    method : str
        ``"filterpy"``, ``"steady_state"``, or ``"mixed"`` (regular stretches on the
        steady-state path, the rest through filterpy).
    measured : str
        ``"position"``, ``"velocity"`` or ``"position+velocity"``.
    """

    t: NDArray
    position: NDArray | None
    velocity: NDArray
    acceleration: NDArray
    position_std: NDArray | None
    velocity_std: NDArray
    acceleration_std: NDArray
    speed: NDArray
    position_noise_std: NDArray | None
    velocity_noise_std: NDArray | None
    process_noise: NDArray
    log_likelihood: float
    glitches: tuple[Glitch, ...]
    method: str
    measured: str

    def __post_init__(self) -> None:
        for name in (
            "t",
            "position",
            "velocity",
            "acceleration",
            "position_std",
            "velocity_std",
            "acceleration_std",
            "speed",
            "position_noise_std",
            "velocity_noise_std",
            "process_noise",
        ):
            _frozen(getattr(self, name))

    @property
    def measurement_std(self) -> NDArray:
        """Measurement noise of the primary measured quantity, shape (k,).

        Position noise (m) when position was measured, else velocity noise (m/s).
        """
        return self.position_noise_std if self.position is not None else self.velocity_noise_std

    def summary(self) -> str:
        """A short report: sizes, noise estimates, glitches."""
        n = self.t.size
        span = float(self.t[-1] - self.t[0]) if n else 0.0
        lines = [
            f"Smoothed {self.measured} trace: {n} samples over {span:.6g} s, "
            f"{self.velocity.shape[1]} axes, method {self.method}",
        ]
        if self.position_noise_std is not None:
            lines.append(f"  position noise std      {_fmt_axes(self.position_noise_std)} m")
        if self.velocity_noise_std is not None:
            lines.append(f"  velocity noise std      {_fmt_axes(self.velocity_noise_std)} m/s")
        lines.append(f"  jerk PSD q              {_fmt_axes(self.process_noise)} m^2/s^5")
        lines.append(f"  log-likelihood          {self.log_likelihood:.6g}")
        lines.append(f"  max smoothed speed      {float(np.max(self.speed)):.6g} m/s")
        if self.glitches:
            lines.append(f"  glitches ({len(self.glitches)}):")
            for i, g in enumerate(self.glitches[:20], 1):
                lines.append(
                    f"    {i}. [{g.kind}] sample {g.index} (t = {g.t_s:.6g} s): {g.detail}"
                )
            if len(self.glitches) > 20:
                lines.append(f"    ... and {len(self.glitches) - 20} more")
        else:
            lines.append("  no glitches")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.summary()

    def to_dict(self, *, arrays: bool = False) -> dict:
        """JSON-safe dict: noise estimates, log-likelihood, glitches (and the curves)."""

        def lst(a: NDArray | None) -> list | None:
            return None if a is None else np.where(np.isfinite(a), a, None).tolist()

        d: dict = {
            "measured": self.measured,
            "method": self.method,
            "n_samples": int(self.t.size),
            "position_noise_std": lst(self.position_noise_std),
            "velocity_noise_std": lst(self.velocity_noise_std),
            "process_noise": lst(self.process_noise),
            "log_likelihood": float(self.log_likelihood)
            if math.isfinite(self.log_likelihood)
            else None,
            "glitches": [g.to_dict() for g in self.glitches],
        }
        if arrays:
            for name in (
                "t",
                "position",
                "velocity",
                "acceleration",
                "position_std",
                "velocity_std",
                "acceleration_std",
                "speed",
            ):
                d[name] = lst(getattr(self, name))
        return d


def _fmt_axes(a: NDArray) -> str:
    return "[" + ", ".join(f"{float(x):.4g}" for x in np.atleast_1d(a)) + "]"


# --------------------------------------------------------------------------- noise


# E[r^2 | |r| < c] / sigma^2 for a standard normal r: undoes the trimming's shrinkage
_TRIM_C = 3.0
_TRIM_CORR = 1.0 - 2.0 * _TRIM_C * math.exp(-0.5 * _TRIM_C**2) / math.sqrt(2.0 * math.pi) / (
    math.erf(_TRIM_C / math.sqrt(2.0))
)


def _difference_residuals(t: NDArray, z: NDArray, order: int) -> NDArray:
    """Divided differences of ``order``, scaled to unit noise gain, shape (n - order, k)."""
    n = t.size
    m = n - order
    w = np.ones((m, order + 1))
    for j in range(order + 1):
        for i in range(order + 1):
            if i != j:
                w[:, j] /= t[j : j + m] - t[i : i + m]
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    r = np.zeros((m, z.shape[1]))
    for j in range(order + 1):
        r += w[:, j, None] * z[j : j + m]
    return r


def _robust_std(r: NDArray) -> float:
    """Standard deviation of zero-mean ``r``: MAD, then two passes of a 3-sigma trim."""
    r = r[np.isfinite(r)]
    if r.size == 0:
        return math.nan
    s = 1.482602218505602 * float(np.median(np.abs(r)))
    for _ in range(2):
        if s <= 0.0:
            break
        kept = r[np.abs(r) < _TRIM_C * s]
        s = math.sqrt(float(np.mean(kept**2)) / _TRIM_CORR)
    return s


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
    _check_time(t)
    out = np.empty(z2.shape[1])
    for a in range(z2.shape[1]):
        keep = np.isfinite(z2[:, a])
        if keep.sum() < order + 2:
            raise InsufficientDataError(
                f"noise estimate needs at least {order + 2} finite samples, axis {a} has "
                f"{int(keep.sum())}"
            )
        r = _difference_residuals(t[keep], z2[keep, a : a + 1], order)
        out[a] = _robust_std(r[:, 0])
    return float(out[0]) if one_d else out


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


@dataclass(frozen=True, slots=True)
class _Gains:
    """Steady-state filter and smoother of one axis at one step and noise level."""

    F: NDArray
    P_post: NDArray
    S: NDArray
    S_inv: NDArray
    A: NDArray  # (I - K H) F: x_post[k] = A x_post[k-1] + K z[k]
    HF: NDArray
    rho: float  # spectral radius of A
    fwd: tuple[NDArray, NDArray]  # (num (m, d, d+1), den): z -> x_post
    bwd: tuple[NDArray, NDArray]  # (num (m, d, d+1), den): reversed innovations -> x_s - x_post
    Lam_inf: NDArray  # steady adjoint information (Bryson-Frazier)
    Qm: NDArray  # F' H' S^-1 H F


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
    for _ in range(_DOUBLING_STEPS):
        W = np.linalg.inv(eye + G @ X)
        AW = A @ W
        At = np.swapaxes(A, 1, 2)
        X_new = X + At @ X @ W @ A
        G = G + AW @ G @ At
        A = AW @ A
        change = np.max(np.abs(X_new - X), axis=(1, 2))
        X = X_new
        done = change <= _DOUBLING_TOL * np.max(np.abs(X), axis=(1, 2))
        if done.all():
            break
    for a in np.flatnonzero(~done | ~np.all(np.isfinite(X), axis=(1, 2))):
        X[a] = linalg.solve_discrete_are(F.T, H.T, Q[a], R[a])
    return 0.5 * (X + np.swapaxes(X, 1, 2))


def _all_gains(data: _Data, q: NDArray) -> list[_Gains]:
    """Steady-state gains of every axis at the median step."""
    d, H = data.d, data.H
    F, Q1 = _transition(np.array([data.dt0]), d)
    R = data.r_var[:, :, None] * np.eye(data.m)
    P = _riccati(F[0], H, q[:, None, None] * Q1[0], R)
    return [_gains(F[0], H, R[a], P[a]) for a in range(data.k)]


def _gains(F: NDArray, H: NDArray, R: NDArray, P: NDArray) -> _Gains:
    """Steady filter and smoother from the steady predicted covariance ``P``."""
    d, m = F.shape[0], H.shape[0]
    S = H @ P @ H.T + R
    S_inv = np.linalg.inv(S)
    K = P @ H.T @ S_inv
    ikh = np.eye(d) - K @ H
    P_post = ikh @ P @ ikh.T + K @ R @ K.T
    A = ikh @ F
    HF = H @ F
    Qm = HF.T @ S_inv @ HF
    Lam_inf = linalg.solve_discrete_lyapunov(A.T, Qm)
    Bb = -HF.T @ S_inv  # lambda[k-1] = A' lambda[k] + Bb nu[k]
    fnum = np.empty((m, d, d + 1))
    bnum = np.empty((m, d, d + 1))
    for j in range(m):
        num, fden = signal.ss2tf(A, K, A, K, input=j)
        fnum[j] = num
        num, bden = signal.ss2tf(A.T, Bb, -P_post, np.zeros((d, m)), input=j)
        bnum[j] = num
    rho = float(np.max(np.abs(np.linalg.eigvals(A))))
    return _Gains(
        F=F,
        P_post=P_post,
        S=S,
        S_inv=S_inv,
        A=A,
        HF=HF,
        rho=rho,
        fwd=(fnum, fden),
        bwd=(bnum, bden),
        Lam_inf=Lam_inf,
        Qm=Qm,
    )


def _powers(A: NDArray, x0: NDArray, n: int, first: int) -> NDArray:
    """Rows ``A^(j + first) x0`` for ``j = 0, 1, ...`` until they vanish (at most n rows).

    The rows after the returned ones are zero to rounding.
    """
    d = A.shape[0]
    out = np.zeros((n, d))
    scale = float(np.linalg.norm(x0))
    if scale == 0.0 or n == 0:
        return out[:0]
    block = 64
    stack = np.empty((block, d, d))
    stack[0] = np.eye(d)
    for j in range(1, block):
        stack[j] = A @ stack[j - 1]
    step = A @ stack[-1]
    v = np.linalg.matrix_power(A, first) @ x0
    for lo in range(0, n, block):
        hi = min(lo + block, n)
        out[lo:hi] = stack[: hi - lo] @ v
        v = step @ v
        if float(np.linalg.norm(v)) < 1e-20 * scale:
            return out[:hi]
    return out


# --------------------------------------------------------------------------- the data


class _Data:
    """One trace prepared for filtering (internal; mutable glitch bookkeeping)."""

    def __init__(self, t: NDArray, z: NDArray, d: int, H: NDArray, r_var: NDArray, ref: NDArray):
        self.t = t
        self.n = t.size
        self.dt = np.r_[np.nan, np.diff(t)]
        self.z = z  # (n, k, m), centred
        self.zt = np.ascontiguousarray(z.transpose(1, 2, 0))  # (k, m, n)
        self.k = z.shape[1]
        self.m = z.shape[2]
        self.d = d
        self.H = H  # (m, d)
        self.r_var = r_var  # (k, m)
        self.ref = ref  # (k, m) added back to the measured state components
        self.ok = np.all(np.isfinite(z), axis=(1, 2))
        steps = self.dt[1:]
        self.dt0 = float(np.median(steps)) if steps.size else 1.0
        self.regular = np.r_[False, np.abs(steps - self.dt0) <= REGULAR_RTOL * self.dt0]
        self.skip = np.zeros(self.n, dtype=bool)  # outliers: update skipped
        self.inflate: dict[int, NDArray] = {}  # jumps: (k, d) variances added to Q
        self.reset: set[int] = set()  # jumps that re-open the whole state
        self.cleared: set[int] = set()  # large innovations explained by a command change
        self.diffuse = self._diffuse_variances()

    @property
    def usable(self) -> NDArray:
        return self.ok & ~self.skip

    def _diffuse_variances(self) -> NDArray:
        """Prior variances that let the first samples decide the state, (k, d)."""
        k, d = self.k, self.d
        out = np.empty((k, d))
        t = self.t[self.ok]
        z = self.z[self.ok]  # (n_ok, k, m)
        dt = np.diff(t)[:, None]

        def big(x: NDArray) -> NDArray:  # per-axis robust size of x (rows, k)
            if x.shape[0] == 0:
                return np.ones(k)
            x = x[:: max(1, x.shape[0] // 10_000)]  # a rough scale is all a prior needs
            return 10.0 * np.quantile(np.abs(x), 0.99, axis=0) + 1e-9

        zeroth = z[:, :, 0]  # state column 0 is the first measured quantity
        out[:, 0] = (big(zeroth - zeroth[:1]) + 100.0 * np.sqrt(self.r_var[:, 0])) ** 2
        rate = np.diff(zeroth, axis=0) / dt
        out[:, 1] = big(rate) ** 2
        if d == 3:
            if self.m == 2:
                rate = np.diff(z[:, :, 1], axis=0) / dt
                out[:, 2] = big(rate) ** 2
            else:
                out[:, 2] = big(np.diff(rate, axis=0) / dt[1:]) ** 2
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


def _plan(
    data: _Data, gains: list[_Gains] | None, method: str, burn_cap: int | None = None
) -> list[_Piece]:
    n = data.n
    if method == "filterpy" or gains is None:
        return [_Piece("filterpy", 0, n, True)]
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
    joined = clean & np.r_[False, clean[:-1]] & data.regular
    starts = np.flatnonzero(clean & ~joined)
    breaks = np.r_[np.flatnonzero(~joined), n]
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
    return pieces


def _forward(
    data: _Data,
    q: NDArray,
    method: str,
    *,
    gains: list[_Gains] | None = None,
    burn_cap: int | None = None,
) -> _Pass:
    n, k, d, m = data.n, data.k, data.d, data.m
    if gains is None and method != "filterpy":
        gains = _all_gains(data, q)
    pieces = _plan(data, gains, method, burn_cap)
    out = _Pass(
        xf=np.empty((k, d, n)),
        zn=np.full((k, m, n), np.nan),
        mahal=np.full((k, n), np.nan),
        logdet=np.full((k, n), np.nan),
        pieces=pieces,
    )
    for piece in pieces:
        prev = None
        if not piece.fresh:
            i = piece.lo - 1
            prev = (out.xf[:, :, i].copy(), out.P_end[i])
        if piece.kind == "filterpy":
            _fp_forward(data, q, piece, prev, out)
        else:
            _ss_forward(data, gains, piece, prev, out, method == "steady_state")
    return out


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
    out.zn[:, :, lo:hi] = nu / (sd[:, :, None] if const else sd.transpose(0, 2, 1))
    if nu.shape[1] == 1:
        s00 = S[:, 0, 0, None] if const else S[:, :, 0, 0]
        out.mahal[:, lo:hi] = nu[:, 0] ** 2 / s00
        out.logdet[:, lo:hi] = np.log(2.0 * np.pi * s00)
    else:
        Sinv = np.linalg.inv(S)
        sub = "kin,kij,kjn->kn" if const else "kin,knij,kjn->kn"
        out.mahal[:, lo:hi] = np.einsum(sub, nu, Sinv, nu)
        logdet = np.linalg.slogdet(2.0 * np.pi * S)[1]
        out.logdet[:, lo:hi] = logdet[:, None] if const else logdet


def _rdiag(data: _Data) -> NDArray:
    return data.r_var[:, :, None] * np.eye(data.m)  # (k, m, m)


def _fill_missing(data: _Data, lo: int, hi: int) -> NDArray:
    """Measurements on [lo, hi) with unusable samples linearly interpolated (k, m per row)."""
    z = data.z[lo:hi].copy()
    use = data.usable[lo:hi]
    if use.all():
        return z
    if not use.any():
        raise InsufficientDataError(f"no usable sample between samples {lo} and {hi - 1}")
    t = data.t[lo:hi]
    for a in range(data.k):
        for c in range(data.m):
            z[~use, a, c] = np.interp(t[~use], t[use], z[use, a, c])
    return z


def _ss_forward(
    data: _Data, gains: list[_Gains], piece: _Piece, prev, out: _Pass, fill: bool
) -> None:
    lo, hi = piece.lo, piece.hi
    n = hi - lo
    z = _fill_missing(data, lo, hi).transpose(1, 2, 0) if fill else data.zt[:, :, lo:hi]
    x_init = data.poly_state(lo, hi) if prev is None else prev[0]
    nu = np.empty((data.k, data.m, n))
    for a, g in enumerate(gains):
        x = _filter_bank(g.fwd, z[a])  # (d, n)
        h = _powers(g.A, x_init[a], n, first=1)
        x[:, : h.shape[0]] += h.T
        out.xf[a, :, lo:hi] = x
        nu[a, :, 0] = z[a, :, 0] - g.HF @ x_init[a]
        nu[a, :, 1:] = z[a, :, 1:] - _times(g.HF, x[:, :-1])
    out.P_end[hi - 1] = np.stack([g.P_post for g in gains])
    piece.store = {"gains": gains, "nu": nu}
    if fill:
        nu = nu.copy()
        nu[:, :, ~data.usable[lo:hi]] = np.nan
    _innovation_terms(nu, np.stack([g.S for g in gains]), out, lo, hi)


def _times(M: NDArray, x: NDArray) -> NDArray:
    """``M @ x`` for a small ``M`` (r, d) and long rows ``x`` (d, n), as vector sums."""
    out = np.zeros((M.shape[0], x.shape[1]))
    for r in range(M.shape[0]):
        for i in range(x.shape[0]):
            if M[r, i] != 0.0:
                out[r] += M[r, i] * x[i]
    return out


def _filter_bank(tf: tuple[NDArray, NDArray], u: NDArray) -> NDArray:
    """Outputs ``sum_j num[j, i](z) / den(z) u[j]`` for inputs ``u`` (m, n): (d, n).

    The all-pole part runs once per input (:func:`scipy.signal.lfilter`); the
    numerators, which share it, are short convolutions of its output.
    """
    num, den = tf
    m, n = u.shape
    out = np.empty((num.shape[1], n))
    for j in range(m):
        w = signal.lfilter([1.0], den, u[j])
        for i in range(num.shape[1]):
            if j:
                out[i] += np.convolve(w, num[j, i])[:n]
            else:
                out[i] = np.convolve(w, num[j, i])[:n]
    return out


def _backward(data: _Data, q: NDArray, fw: _Pass) -> None:
    """Smooth in place: fills ``fw.xs`` and ``fw.var_s``."""
    n, k, d = data.n, data.k, data.d
    fw.xs = np.empty((k, d, n))
    fw.var_s = np.empty((k, d, n))
    nxt = None  # (x_s, P_s) at the first sample of the following chained piece
    for pi in range(len(fw.pieces) - 1, -1, -1):
        piece = fw.pieces[pi]
        if piece.kind == "filterpy":
            first = _fp_backward(data, q, piece, nxt, fw)
        else:
            first = _ss_backward(data, q, piece, nxt, fw)
        nxt = None if piece.fresh else first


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


def _ss_backward(data: _Data, q: NDArray, piece: _Piece, nxt, fw: _Pass):
    lo, hi = piece.lo, piece.hi
    n, k, d = hi - lo, data.k, data.d
    gains: list[_Gains] = piece.store["gains"]
    nu = piece.store["nu"]  # including those of interpolated samples
    first_P = np.empty((k, d, d))
    if nxt is not None:
        F, Q = _step_matrices(data, q, hi, hi + 1, False)
    for a, g in enumerate(gains):
        P_post = g.P_post
        lam = np.zeros(d)
        Lam = np.zeros((d, d))
        if nxt is not None:
            # one RTS step from the next piece's smoothed state gives the adjoint at hi-1
            Fb, Qb = F[0, a], Q[0, a]
            xpost = fw.xf[a, :, hi - 1]
            Ppred = Fb @ P_post @ Fb.T + Qb
            G = P_post @ Fb.T @ np.linalg.inv(Ppred)
            xs_end = xpost + G @ (nxt[0][a] - Fb @ xpost)
            Ps_end = P_post + G @ (nxt[1][a] - Ppred) @ G.T
            Pinv = np.linalg.inv(P_post)
            lam = -Pinv @ (xs_end - xpost)
            Lam = Pinv @ (P_post - Ps_end) @ Pinv
            Lam = 0.5 * (Lam + Lam.T)
        y = _filter_bank(g.bwd, nu[a, :, ::-1])  # (d, n), reversed in time
        h = _powers(g.A.T, lam, n, first=0)
        y[:, : h.shape[0]] -= P_post @ h.T
        fw.xs[a, :, lo:hi] = fw.xf[a, :, lo:hi] + y[:, ::-1]
        # smoothed covariance: exact from the end until it reaches its steady value
        var = fw.var_s[a, :, lo:hi]
        tol = _RICCATI_TOL * float(np.linalg.norm(g.Lam_inf)) + 1e-300
        for j in range(n - 1, -1, -1):
            if float(np.linalg.norm(Lam - g.Lam_inf)) <= tol:
                Lam = g.Lam_inf
                var[:, : j + 1] = np.diagonal(P_post - P_post @ Lam @ P_post)[:, None]
                break
            var[:, j] = np.diagonal(P_post - P_post @ Lam @ P_post)
            if j:
                Lam = g.A.T @ Lam @ g.A + g.Qm
        first_P[a] = P_post - P_post @ Lam @ P_post
    return fw.xs[:, :, lo].copy(), first_P


# --------------------------------------------------------------------------- likelihood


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


def _loglik(data: _Data, fw: _Pass, cap: float | None) -> NDArray:
    mahal, logdet = fw.mahal, fw.logdet
    if cap is not None:
        mahal = np.minimum(mahal, cap)
    use = _counted(data)
    return -0.5 * np.sum((mahal + logdet)[:, use], axis=1)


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
    w.diffuse = data.diffuse
    return w


def _search_q(data: _Data, method: str) -> NDArray:
    """Per-axis process noise maximising the (capped) log-likelihood."""
    views = _search_views(data)
    k = data.k

    def score(log10_b: NDArray) -> NDArray:
        q = _bandwidth_to_q(data, log10_b)
        total = np.zeros(k)
        for v in views:
            fw = _forward(v, q, method, burn_cap=_SEARCH_BURN)
            total += _loglik(v, fw, _SEARCH_CAP)
        return total

    lo_b, hi_b = _LOG10_BANDWIDTH
    grid = np.arange(lo_b, hi_b + 1e-9, _GRID_STEP)
    xs = [np.full(k, g) for g in grid]
    ll = [score(x) for x in xs]
    # then parabolic steps through the best point and its nearest evaluated neighbours
    for _ in range(_PARABOLA_STEPS):
        X, Y = np.array(xs), np.where(np.isfinite(ll), np.array(ll), -np.inf)  # (e, k)
        new = np.empty(k)
        for a in range(k):
            order = np.argsort(X[:, a])
            x, y = X[order, a], Y[order, a]
            j = int(np.argmax(y))
            if j == 0 or j == x.size - 1:  # at a bound of the search: stay there
                new[a] = x[j]
                continue
            x0, x1, x2 = x[j - 1 : j + 2]
            y0, y1, y2 = y[j - 1 : j + 2]
            den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
            if not np.isfinite(den) or den == 0.0:
                new[a] = x1
                continue
            num = (x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)
            new[a] = float(np.clip(x1 - 0.5 * num / den, x0, x2))
        xs.append(new)
        ll.append(score(new))
    X, Y = np.array(xs), np.where(np.isfinite(ll), np.array(ll), -np.inf)
    return _bandwidth_to_q(data, X[np.argmax(Y, axis=0), np.arange(k)])


# --------------------------------------------------------------------------- glitches


def _settle(gains: list[_Gains] | None, data: _Data) -> int:
    """Samples for a disturbance of the filter to fall to 1 % (at the median step)."""
    if gains is None:
        return 10 * data.d
    rho = max(g.rho for g in gains)
    if rho <= 0.0:
        return data.d + 1
    return int(min(max(math.ceil(math.log(0.01) / math.log(rho)) + data.d, data.d + 2), data.n))


def _detect(data: _Data, q: NDArray, method: str, glitches: dict[int, Glitch]) -> None:
    """Find outliers and jumps from the innovations, pass after pass, marking ``data``."""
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
            return
        allowed = -1
        for i in cand.tolist():
            if i < allowed:
                continue
            axis = int(np.argmax(np.max(zn[:, :, i], axis=1)))
            g = _classify(data, i, axis, float(score[i]))
            if g is None:
                data.cleared.add(i)  # a change of command: the model's own business
            else:
                glitches[i] = g
                allowed = i + window  # the innovations after it are stale until re-run


# Local models around a candidate (in units of noise standard deviations): a step in the
# command shows as a first-order response starting at a knot (a kink in velocity, a bend
# in position) and is no glitch; a spike is an outlier; a step (or, in positions, a ramp
# from this sample) a jump.
_LOCAL_HALF = 4
_LOCAL_MARGIN = 9.0  # a glitch model must beat the kink by 3 sigma
_LOCAL_REL = 0.2  # ... and by a fifth of the command change's misfit
_LOCAL_MISFIT = 9.0  # a glitch model this poor (mean squared residual): a runaway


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


def _fits(X: NDArray, y: NDArray) -> tuple[NDArray, NDArray]:
    """Least squares of ``y`` on each design of the stack ``X`` (B, n, p): (rss, coef)."""
    G = np.einsum("bni,bnj->bij", X, X)
    G += 1e-12 * np.trace(G, axis1=1, axis2=2)[:, None, None] * np.eye(X.shape[2])
    coef = np.linalg.solve(G, np.einsum("bni,n->bi", X, y)[..., None])[..., 0]
    r = y - np.einsum("bni,bi->bn", X, coef)
    return np.sum(r**2, axis=1), coef


def _classify(data: _Data, i: int, a: int, sigma: float) -> Glitch | None:
    """Test a large innovation at sample ``i`` (axis ``a``) against a command change.

    Returns None for a command change, else the glitch (and marks ``data``).
    """
    t = data.t
    deg = data.d - 1  # local polynomial: linear in velocity, quadratic in position
    lo, hi = max(0, i - _LOCAL_HALF - 1), min(data.n, i + _LOCAL_HALF + 1)
    idx = lo + np.flatnonzero(data.usable[lo:hi])
    unit = "m" if data.d == 3 else "m/s"
    what = "position" if data.d == 3 else "velocity"
    if int(np.sum(idx > i)) == 0 or idx.size < deg + 4:
        data.skip[i] = True
        return Glitch(
            i,
            float(t[i]),
            "outlier",
            f"{sigma:.3g} sigma off the track with too few samples after it to tell an outlier "
            "from a jump; update skipped",
        )
    sd = math.sqrt(data.r_var[a, 0])
    tau = (t[idx] - t[i]) / data.dt0
    y = data.z[idx, a, 0] / sd
    base = np.vander(tau, deg + 1, increasing=True)
    extra = {"outlier": (idx == i).astype(float), "step": (idx >= i).astype(float)}
    if data.d == 3:
        extra["ramp"] = np.maximum(tau, 0.0)
    names = list(extra)
    X = np.stack([np.column_stack([base, extra[k]]) for k in names])
    rss, coef = _fits(X, y)
    # a command change: a first-order response from a knot at or before this sample
    knots = np.unique(np.r_[tau[tau <= 0.0], 0.5 * (tau[1:] + tau[:-1])[tau[1:] <= 0.0]])
    shapes = _responses(tau, knots, deg)
    Xk = np.concatenate(
        [np.broadcast_to(base, (shapes.shape[0], *base.shape)), shapes[:, :, None]], axis=2
    )
    rss_kink = float(np.min(_fits(Xk, y)[0]))
    b = int(np.argmin(rss))
    best, rss_best = names[b], float(rss[b])
    size = abs(float(coef[b, -1])) * sd
    # a glitch model must explain the samples clearly better than a command change
    # (relatively so at high signal-to-noise, where no local shape is exact)
    if rss_best > rss_kink - max(_LOCAL_MARGIN, _LOCAL_REL * rss_kink):
        return None
    runaway = rss_best / max(idx.size - deg - 2, 1) > _LOCAL_MISFIT
    if best == "outlier" and not runaway:
        data.skip[i] = True
        return Glitch(
            i,
            float(t[i]),
            "outlier",
            f"off the track by {size:.4g} {unit} ({sigma:.3g} sigma), the samples after it back "
            "on it; update skipped",
        )
    add = np.zeros((data.k, data.d))
    if best == "step" and not runaway:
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
            detail = (
                f"velocity jumped by {size * data.dt0**-1:.4g} m/s at this sample "
                f"({sigma:.3g} sigma); the filter restarted"
            )
        else:
            detail = (
                f"ran away from the model at this sample ({sigma:.3g} sigma, {what} off by about "
                f"{size:.4g} {unit}): a warp or a reset; the filter restarted"
            )
    data.inflate[i] = add
    return Glitch(i, float(t[i]), "jump", detail)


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
    starts = np.flatnonzero(bad & ~np.r_[False, bad[:-1]])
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


# --------------------------------------------------------------------------- smooth


def _as_columns(name: str, a: ArrayLike | None, n: int) -> NDArray | None:
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != n:
        raise InvalidDataError(
            f"{name} has shape {np.shape(a)}; expected ({n},) or ({n}, k) to match the time"
        )
    bad = np.argwhere(np.isinf(a))
    if bad.size:
        i, c = bad[0]
        raise InvalidDataError(f"{name} at sample {i}, axis {c} is infinite ({a[i, c]})")
    return a


def _noise_std(name: str, given: ArrayLike | None, t: NDArray, z: NDArray, order: int) -> NDArray:
    if given is not None:
        s = np.broadcast_to(np.asarray(given, dtype=float), (z.shape[1],)).copy()
        if not np.all(np.isfinite(s) & (s > 0)):
            raise InvalidDataError(f"{name} must be finite and > 0, got {given!r}")
        return s
    keep = np.all(np.isfinite(z), axis=1)
    order = min(order, int(keep.sum()) - 2)  # very short traces: what they allow
    s = np.atleast_1d(estimate_noise(t[keep], z[keep], order=order)).astype(float)
    # noise-free data: a floor relative to the data keeps the filter well posed
    # (one scale for all axes: an axis that never moves is as precise as the others)
    scale = float(np.nanmax(np.abs(z[keep] - z[keep][:1])) + np.nanmax(np.abs(z[keep])))
    return np.maximum(np.nan_to_num(s, nan=0.0), 1e-7 * scale + 1e-9)


def smooth(
    t: ArrayLike,
    *,
    velocity: ArrayLike | None = None,
    position: ArrayLike | None = None,
    method: Literal["auto", "filterpy", "steady_state"] = "auto",
    position_noise_std: ArrayLike | None = None,
    velocity_noise_std: ArrayLike | None = None,
    process_noise: ArrayLike | None = None,
    detect_glitches: bool = True,
) -> Smoothed:
    """Kalman filter and RTS smoother over a white-noise-jerk model, per axis.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, s, strictly increasing; steps may be irregular.
    velocity : array_like, shape (n,) or (n, k), optional
        Measured velocity, m/s (NaN rows: no measurement at that sample).
    position : array_like, shape (n,) or (n, k), optional
        Measured position, m. At least one of ``velocity`` and ``position``.
    method : {"auto", "filterpy", "steady_state"}, optional
        ``"filterpy"``: filterpy's ``batch_filter`` and ``rts_smoother`` over every
        sample. ``"steady_state"``: the steady-state filter and smoother for the
        whole trace, which must be regularly sampled (missing samples are
        interpolated; the first and last few filter time constants are
        approximate). ``"auto"`` (default): the steady-state path for regular
        stretches (after a burn-in, through filterpy, until the filter's covariance
        has converged; at least a couple of hundred samples beyond it), chained state
        to state to filterpy for the rest: equal to ``"filterpy"`` to rounding.
    position_noise_std, velocity_noise_std : float or array_like, shape (k,), optional
        Known measurement noise, m and m/s; by default estimated with
        :func:`estimate_noise` (orders 4 and 3).
    process_noise : float or array_like, shape (k,), optional
        Known jerk power spectral density, m^2/s^5; by default the value per axis that
        maximises the log-likelihood.
    detect_glitches : bool, optional
        Look for outliers and jumps in the innovations (default). Dropped and
        missing samples are always reported.

    Returns
    -------
    Smoothed

    Raises
    ------
    InvalidDataError
        Time not strictly increasing or not finite (the message names the sample),
        infinite measurements, mismatched shapes, or ``method="steady_state"`` on
        irregular steps.
    InsufficientDataError
        Fewer than :data:`MIN_SAMPLES` finite samples.

    Notes
    -----
    Per axis the state is ``[p, v, a]`` when position is measured and ``[v, a]``
    otherwise; the transition over a step ``dt`` is the white-noise-jerk model of the
    module notes, built from each step's own ``dt``. A non-finite sample gets a
    prediction and no update.

    An innovation beyond :data:`JUMP_SIGMA` standard deviations is tested against
    local least-squares models of the raw samples around it (a low-order polynomial
    plus one shape): a command change (a first-order response starting at or before
    the sample, any time constant from half a step up) is no glitch; a single sample
    off the track is an outlier (its update is skipped); a step that persists is a
    jump in the measured quantity and re-opens that state component (a teleport
    keeps its velocity); a ramp from the sample (a velocity jump, in positions) or
    anything the local models fit poorly re-opens the whole state. The process noise
    is re-estimated once glitches have been handled.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> t = np.arange(0.0, 30.0, 0.1)
    >>> x = 441.0 * (t - 2.29 * (1.0 - np.exp(-t / 2.29)))
    >>> sm = smooth(t, position=x + 3.0 * rng.standard_normal(t.size))
    >>> bool(abs(sm.velocity[150, 0] - 440.4) < 3.0)  # true speed at 15 s: 440.4 m/s
    True
    >>> sm.glitches
    ()
    """
    if method not in ("auto", "filterpy", "steady_state"):
        raise ValueError(f"method must be 'auto', 'filterpy' or 'steady_state', got {method!r}")
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise InvalidDataError(f"time has shape {t.shape}; expected (n,)")
    n = t.size
    pos = _as_columns("position", position, n)
    vel = _as_columns("velocity", velocity, n)
    if pos is None and vel is None:
        raise InvalidDataError("smooth needs velocity, position or both")
    if pos is not None and vel is not None and pos.shape != vel.shape:
        raise InvalidDataError(
            f"position has shape {pos.shape} and velocity {vel.shape}; they must match"
        )
    _check_time(t)
    cols = [c for c in (pos, vel) if c is not None]
    ok = np.all([np.all(np.isfinite(c), axis=1) for c in cols], axis=0)
    if int(ok.sum()) < MIN_SAMPLES:
        raise InsufficientDataError(
            f"smoothing needs at least {MIN_SAMPLES} finite samples, got {int(ok.sum())} of {n}"
        )

    if pos is not None:
        d = 3
        measured = "position" if vel is None else "position+velocity"
    else:
        d, measured = 2, "velocity"
    H = np.eye(len(cols), d)
    sp = (
        _noise_std("position_noise_std", position_noise_std, t, pos, 4) if pos is not None else None
    )
    sv = (
        _noise_std("velocity_noise_std", velocity_noise_std, t, vel, 3) if vel is not None else None
    )
    r_std = np.stack([s for s in (sp, sv) if s is not None], axis=1)  # (k, m)
    z = np.stack(cols, axis=2)  # (n, k, m)
    first = int(np.flatnonzero(ok)[0])
    ref = np.zeros((z.shape[1], z.shape[2]))
    ref[:, 0] = z[first, :, 0]
    zc = z - ref
    data = _Data(t, zc, d, H, r_std**2, ref)
    glitches: dict[int, Glitch] = {}

    if method == "steady_state":
        irregular = np.flatnonzero(~data.regular[1:]) + 1
        if irregular.size:
            i = int(irregular[0])
            raise InvalidDataError(
                f"method='steady_state' needs regular sampling: the step before sample {i} is "
                f"{data.dt[i]:.6g} s, the median step {data.dt0:.6g} s; use method='auto'"
            )

    if process_noise is not None:
        q = np.broadcast_to(np.asarray(process_noise, dtype=float), (data.k,)).copy()
        if not np.all(np.isfinite(q) & (q > 0)):
            raise InvalidDataError(f"process_noise must be finite and > 0, got {process_noise!r}")
        if detect_glitches:
            _detect(data, q, method, glitches)
    else:
        q = _search_q(data, method)
        if detect_glitches:
            _detect(data, q, method, glitches)
            if glitches:
                q = _search_q(data, method)
                _detect(data, q, method, glitches)

    fw = _forward(data, q, method)
    _backward(data, q, fw)
    loglik = float(np.sum(_loglik(data, fw, None)))
    kinds = {p.kind for p in fw.pieces}
    used = "mixed" if len(kinds) == 2 else ("filterpy" if "filterpy" in kinds else "steady_state")

    xs, sd = fw.xs, np.sqrt(np.maximum(fw.var_s, 0.0))  # (k, d, n)
    xs[:, : (data.m if d == 3 else 1), :] += ref[:, : (data.m if d == 3 else 1), None]

    def col(a: NDArray, c: int) -> NDArray:
        return np.ascontiguousarray(a[:, c, :].T)

    velocity_s = col(xs, d - 2)
    found = _structural_glitches(t, ok, data.dt0) + list(glitches.values())
    found.sort(key=lambda g: (g.index, g.kind))
    return Smoothed(
        t=t.copy(),
        position=col(xs, 0) if d == 3 else None,
        velocity=velocity_s,
        acceleration=col(xs, d - 1),
        position_std=col(sd, 0) if d == 3 else None,
        velocity_std=col(sd, d - 2),
        acceleration_std=col(sd, d - 1),
        speed=np.linalg.norm(velocity_s, axis=1),
        position_noise_std=sp,
        velocity_noise_std=sv,
        process_noise=q,
        log_likelihood=loglik,
        glitches=tuple(found),
        method=used,
        measured=measured,
    )
