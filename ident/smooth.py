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

The stage is five modules under this one, in the order the data flows:
:mod:`ident.smooth_kalman` (the model, the prepared trace, filterpy's Kalman filter and
RTS smoother: filterpy is imported there only), :mod:`ident.smooth_steady` (the
steady-state path: Riccati equation once, then linear recursions both ways, run over
blocks of samples by :mod:`ident.smooth_blocks`),
:mod:`ident.smooth_noise` (noise from the data: divided differences, innovations
likelihood) and :mod:`ident.smooth_glitches` (the innovation test and the glitch
classifier). :mod:`ident.events` names an entity's events on top of :func:`smooth`.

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
grid over the filter's bandwidth, then parabolic refinement). Methods ``"auto"`` and
``"steady_state"`` score each bandwidth by the steady-state filter's innovations (an
all-pole filter of the measurements' d-th differences, one
:func:`scipy.signal.lfilter` call per bandwidth); ``"filterpy"`` by filterpy runs.

Regularly sampled stretches take a steady-state fast path: the Riccati equation is
solved once (by structured doubling, which agrees with
:func:`scipy.linalg.solve_discrete_are` and is its fallback) and the forward filter
and the backward (Bryson-Frazier form of the RTS) smoother run as linear recursions
over blocks of samples (:mod:`ident.smooth_blocks`: matrix products per block, a scan
over the blocks; the state-space form keeps the digits a transfer function's
polynomials lose when the poles are near 1). Stretches of irregular steps, missing samples and
glitches, and a burn-in at the start of each regular stretch (until the filter's
covariance has converged), go through the exact filter and smoother: filterpy
computes their gains and covariances (which depend on the steps, the samples used and
the noises, not on the measurements; cached), and the measurements of all axes pass
through the resulting linear recursion (:func:`ident.smooth_kalman._ex_forward`,
tested equal to filterpy to rounding); the pieces are chained state to state, so the
result is the filterpy result to rounding. ``method="filterpy"`` runs filterpy itself
over the whole trace (the reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ident.errors import InsufficientDataError, InvalidDataError
from ident.numeric import finite_rows, row_norms
from ident.smooth_glitches import GAP_FACTOR, Glitch, _detect, _structural_glitches
from ident.smooth_kalman import (  # noqa: F401  (internal names kept importable from here)
    JUMP_SIGMA,
    REGULAR_RTOL,
    _check_time,
    _Data,
    _transition,
)
from ident.smooth_noise import (
    _loglik,
    _noise_std,
    _search_q,
    estimate_noise,
)
from ident.smooth_steady import _backward, _forward, _riccati  # noqa: F401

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
        ``"filterpy"``, ``"steady_state"``, ``"mixed"`` (regular stretches on the
        steady-state path, the rest through the exact filter, with filterpy's gains)
        or ``"exact"`` (no stretch long and regular enough for the
        steady-state path: all of it through the exact filter).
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


# --------------------------------------------------------------------------- smooth


def _shaped(name: str, a: ArrayLike | None, n: int) -> NDArray | None:
    """``a`` as float columns, shape (n, k), or an error naming ``name``'s shape."""
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != n:
        raise InvalidDataError(
            f"{name} has shape {np.shape(a)}; expected ({n},) or ({n}, k) to match the time"
        )
    return a


def _as_columns(name: str, a: ArrayLike | None, n: int) -> NDArray | None:
    a = _shaped(name, a, n)
    if a is None:
        return None
    inf = np.isinf(a)
    if inf.any():
        i, c = np.argwhere(inf)[0]
        raise InvalidDataError(f"{name} at sample {i}, axis {c} is infinite ({a[i, c]})")
    return a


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
        stretches (after a burn-in, through the exact filter, until the filter's covariance
        has converged; a few dozen samples beyond it), chained state to state to the
        exact filter (filterpy's gains applied to the data) for the rest:
        equal to ``"filterpy"`` to rounding.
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
    fin = [finite_rows(c) for c in cols]  # each measured quantity's finite samples
    ok = fin[0] & fin[-1]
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
        _noise_std("position_noise_std", position_noise_std, t, pos, 4, fin[0])
        if pos is not None
        else None
    )
    sv = (
        _noise_std("velocity_noise_std", velocity_noise_std, t, vel, 3, fin[-1])
        if vel is not None
        else None
    )
    r_std = np.stack([s for s in (sp, sv) if s is not None], axis=1)  # (k, m)
    first = int(np.flatnonzero(ok)[0])
    ref = np.zeros((cols[0].shape[1], len(cols)))
    ref[:, 0] = cols[0][first]
    # the centred measurements, stored axis-major and time-last (the layout the filters
    # read; one array, no copy in _Data), seen as (n, k, m)
    zt = np.empty((ref.shape[0], len(cols), n))
    for c, col in enumerate(cols):
        np.subtract(col.T, ref[:, c, None], out=zt[:, c])
    data = _Data(t, zt.transpose(2, 0, 1), d, H, r_std**2, ref)
    glitches: dict[int, Glitch] = {}

    if method == "steady_state":
        irregular = np.flatnonzero(~data.regular[1:]) + 1
        if irregular.size:
            i = int(irregular[0])
            raise InvalidDataError(
                f"method='steady_state' needs regular sampling: the step before sample {i} is "
                f"{data.dt[i]:.6g} s, the median step {data.dt0:.6g} s; use method='auto'"
            )

    fw = None  # the glitch search's last forward pass, when still the filter of the data
    if process_noise is not None:
        q = np.broadcast_to(np.asarray(process_noise, dtype=float), (data.k,)).copy()
        if not np.all(np.isfinite(q) & (q > 0)):
            raise InvalidDataError(f"process_noise must be finite and > 0, got {process_noise!r}")
        if detect_glitches:
            fw = _detect(data, q, method, glitches)
    else:
        q = _search_q(data, method)
        if detect_glitches:
            fw = _detect(data, q, method, glitches)
            if glitches:
                q = _search_q(data, method)
                fw = _detect(data, q, method, glitches)

    if fw is None:
        fw = _forward(data, q, method)
    _backward(data, q, fw)
    loglik = float(np.sum(_loglik(data, fw, None)))
    kinds = {p.kind for p in fw.pieces}
    if kinds == {"steady"}:
        used = "steady_state"
    elif "steady" in kinds:
        used = "mixed"
    else:
        used = kinds.pop()  # "filterpy" or "exact"

    xs = fw.xs  # (k, d, n)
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
        position_std=fw.sd_column(0) if d == 3 else None,
        velocity_std=fw.sd_column(d - 2),
        acceleration_std=fw.sd_column(d - 1),
        speed=row_norms(velocity_s),
        position_noise_std=sp,
        velocity_noise_std=sv,
        process_noise=q,
        log_likelihood=loglik,
        glitches=tuple(found),
        method=used,
        measured=measured,
    )
