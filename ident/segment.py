"""segment: cut a log into stretches of constant command and module state.

A segment is a stretch of constant command (direction, fraction) and constant
module state. Segments come from ``/ship/command`` and ``/ship/module`` where the
log has them; without a command topic they come from the data alone (steps in the
smoothed speed, see :func:`blind_segments`).

When a command takes effect depends on the server: a tick-based server (EVE's
1 s ticks) applies a command at the next tick boundary; another system may react
after a continuous dead time. :func:`command_timeline` builds the change times for
either timing model, and :func:`build_experiment` turns them, with the samples,
into the :class:`ident.experiment.Experiment` the fitter solves.

Three kinds of experiment are built here, side by side:

- from the command and module topics: :func:`command_timeline` and
  :func:`build_experiment` (commands cleaned first by :func:`usable_commands`);
- from the data alone (no command topic): :func:`blind_experiment`, from steps in
  the smoothed speed (:func:`blind_segments`);
- from a table's input column (first order plus dead time):
  :func:`fopdt_experiment`, with :func:`starts_at_rest` deciding whether the output
  is at rest when the table starts.

Samples are cleaned first (:func:`clean_samples`): non-finite values, duplicate
timestamps and time going backwards are excluded and noted by sample index, never
dropped silently.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ident.clean import (
    MAX_ABS_VALUE,
    clean_samples,
    float_columns,
    sample_segments,
    state_arrays,
    usable_commands,
)
from ident.errors import InsufficientDataError
from ident.experiment import Experiment
from ident.numeric import finite_rows

__all__ = [
    "MAX_ABS_VALUE",
    "BlindPlan",
    "Configuration",
    "Segment",
    "Timeline",
    "blind_experiment",
    "blind_segments",
    "ChangePoints",
    "build_experiment",
    "change_points",
    "clean_samples",
    "command_timeline",
    "detect_tick",
    "float_columns",
    "fopdt_experiment",
    "quantise_to_tick",
    "sample_segments",
    "starts_at_rest",
    "state_arrays",
    "usable_commands",
]


@dataclass(frozen=True, slots=True)
class Configuration:
    """One module state: the set of active modules and what they add.

    Attributes
    ----------
    modules : tuple of str
        Names of the active modules, sorted (empty: the bare hull).
    mass_addition_kg, thrust_n : float
        Sums over the active modules, kg and N.
    speed_factor : float
        Speed factor of the active module (a fraction); with several active, the sum.
    """

    modules: tuple[str, ...]
    mass_addition_kg: float = 0.0
    thrust_n: float = 0.0
    speed_factor: float = 0.0


@dataclass(frozen=True, slots=True)
class Segment:
    """A stretch of constant command and module state.

    Attributes
    ----------
    t_start_s, t_end_s : float
        When the command takes effect and when the next one does (or the data end), s.
    t_issued_s : float
        When the command was issued (logged), s.
    direction : tuple of float
        Unit commanded direction (zeros: stop).
    speed_fraction : float
        Commanded fraction of VMAX.
    mode : str
        The command's mode ("" if none given).
    configuration : int
        Index into the timeline's configurations.
    """

    t_start_s: float
    t_end_s: float
    t_issued_s: float
    direction: tuple[float, float, float]
    speed_fraction: float
    mode: str
    configuration: int


@dataclass(frozen=True, slots=True)
class Timeline:
    """Change points of an entity's command and module state.

    Attributes
    ----------
    t_issued_s : ndarray, shape (m,)
        Times the changes were issued, s.
    t_effective_s : ndarray, shape (m,)
        Times they take effect under the timing model, s (before any fitted dead
        time).
    w : ndarray, shape (m, 3)
        Fraction times unit direction in force from each change.
    configuration : ndarray of int, shape (m,)
        Module configuration in force from each change.
    configurations : tuple of Configuration
    modes : tuple of str
    timing : {"tick", "dead_time", "immediate"}
    tick_s : float or None
    """

    t_issued_s: NDArray
    t_effective_s: NDArray
    w: NDArray
    configuration: NDArray
    configurations: tuple[Configuration, ...]
    modes: tuple[str, ...]
    timing: str
    tick_s: float | None
    tick_phase_s: float = 0.0


# --------------------------------------------------------------------------- timing


def detect_tick(t: NDArray, *, rel_tol: float = 1e-6) -> tuple[float | None, float]:
    """Tick length and phase of tick-sampled data, or ``(None, 0)``.

    Samples are tick-based when every sample time lies on one regular grid (gaps of
    whole ticks allowed, for dropped samples).
    """
    t = t[np.isfinite(t)]
    if t.size < 3:
        return None, 0.0
    d = np.diff(t)
    d = d[d > 0]
    if d.size == 0:
        return None, 0.0
    tick = float(np.median(d))
    # round to a 'nice' value when it is one (1.0 s rather than 0.9999999998)
    nice = float(f"{tick:.6g}")
    tick = nice if abs(nice - tick) <= 1e-9 * tick else tick
    phase = float(t[0] % tick)
    k = (t - t[0]) / tick
    if np.max(np.abs(k - np.round(k))) > max(rel_tol * np.max(np.abs(k)), 1e-6):
        return None, 0.0
    return tick, phase


def quantise_to_tick(t_s: NDArray, tick_s: float, phase_s: float = 0.0) -> NDArray:
    """First tick boundary at or after each time (a command acts from the next tick)."""
    k = np.ceil((np.asarray(t_s, dtype=float) - phase_s) / tick_s - 1e-9)
    return phase_s + k * tick_s


def command_timeline(
    commands: pd.DataFrame,
    modules: pd.DataFrame,
    *,
    timing: str,
    tick_s: float | None = None,
    tick_phase_s: float = 0.0,
) -> Timeline:
    """Change points of the command and module state, under a timing model.

    Parameters
    ----------
    commands : DataFrame
        Columns ``t_s, dx, dy, dz, speed_fraction`` (and optional ``mode``); the
        direction is a unit vector or zero.
    modules : DataFrame
        Columns ``t_s, module, active, mass_addition_kg, thrust_n, speed_factor``.
    timing : {"tick", "dead_time", "immediate"}
        ``tick``: a change acts from the next tick boundary; otherwise from when it
        was issued (a fitted dead time may then shift it).
    """
    return change_points(commands, modules).timeline(
        timing=timing, tick_s=tick_s, tick_phase_s=tick_phase_s
    )


@dataclass(frozen=True, slots=True)
class ChangePoints:
    """The command and module changes as issued, before any timing model.

    What :func:`command_timeline` computes once for every timing model it is asked
    for (:meth:`timeline`).
    """

    t_issued_s: NDArray
    w: NDArray
    configuration: NDArray
    configurations: tuple[Configuration, ...]
    modes: tuple[str, ...]

    def timeline(
        self, *, timing: str, tick_s: float | None = None, tick_phase_s: float = 0.0
    ) -> Timeline:
        """The :class:`Timeline` under a timing model (see :func:`command_timeline`)."""
        t_issued = self.t_issued_s
        if timing == "tick":
            if tick_s is None:
                raise ValueError("tick timing needs tick_s")
            t_eff = quantise_to_tick(t_issued, tick_s, tick_phase_s)
        else:
            t_eff = t_issued.copy()
        # several changes acting at the same instant: the last one wins
        if t_eff.size:
            last = np.append(t_eff[1:] != t_eff[:-1], True)
        else:
            last = np.zeros(0, dtype=bool)
        return Timeline(
            t_issued_s=t_issued[last],
            t_effective_s=t_eff[last],
            w=self.w[last],
            configuration=self.configuration[last],
            configurations=self.configurations,
            modes=tuple(m for m, keep in zip(self.modes, last, strict=True) if keep),
            timing=timing,
            tick_s=tick_s,
            tick_phase_s=tick_phase_s,
        )


def change_points(commands: pd.DataFrame, modules: pd.DataFrame) -> ChangePoints:
    """The changes of :func:`command_timeline` as issued (no timing model yet).

    Commands and module changes in time order (a command before a module change at
    the same time, each in table order); from the first command on, each is a change
    of the commanded ``w`` (fraction times direction), the module configuration and
    the mode.
    """
    n_cmd = len(commands)
    cmd_t = commands["t_s"].to_numpy(dtype=float) if n_cmd else np.zeros(0)
    n_mod = len(modules)
    mod_t = modules["t_s"].to_numpy(dtype=float) if n_mod else np.zeros(0)
    # events in time order: commands (kind 0) before module changes (kind 1) at the
    # same time, each in table order (what a stable sort by (t, kind, index) gives)
    ev_t = np.concatenate((cmd_t, mod_t))  # (np.r_ costs ~10 us a call)
    ev_kind = np.concatenate((np.zeros(n_cmd, dtype=np.int8), np.ones(n_mod, dtype=np.int8)))
    order = np.lexsort((ev_kind, ev_t))  # ties keep the index order
    is_cmd = order < n_cmd
    first = int(np.argmax(is_cmd)) if n_cmd else order.size  # first command's event
    if n_cmd:
        d = np.column_stack([commands[c].to_numpy(dtype=float) for c in ("dx", "dy", "dz")])
        f = commands["speed_fraction"].to_numpy(dtype=float)
        modes_in = (
            [str(m or "") for m in commands["mode"].tolist()]
            if "mode" in commands.columns
            else [""] * n_cmd
        )
    # the module configuration of each event from the first command on, numbered in
    # order of first appearance there (the bare hull first)
    active: dict[str, tuple[float, float, float]] = {}
    configs: dict[tuple[str, ...], int] = {}
    config_list: list[Configuration] = []

    def config_index() -> int:
        key = tuple(sorted(active))
        if key not in configs:
            configs[key] = len(config_list)
            config_list.append(
                Configuration(
                    modules=key,
                    mass_addition_kg=sum(active[m][0] for m in key),
                    thrust_n=sum(active[m][1] for m in key),
                    speed_factor=sum(active[m][2] for m in key),
                )
            )
        return configs[key]

    config_index()  # the bare hull is configuration 0
    cfg_of_event = np.zeros(order.size, dtype=int)
    if n_mod:
        names = [str(m) for m in modules["module"].tolist()]
        on = [bool(v) for v in modules["active"].tolist()]
        mass = modules["mass_addition_kg"].to_numpy(dtype=float).tolist()
        thrust = modules["thrust_n"].to_numpy(dtype=float).tolist()
        factor = modules["speed_factor"].to_numpy(dtype=float).tolist()
        # between module changes the configuration holds: one stretch of events each
        start = 0
        for e in [*np.flatnonzero(~is_cmd).tolist(), order.size]:
            if e > first and e > start:
                cfg_of_event[max(start, first) : e] = config_index()
            if e == order.size:
                break
            i = int(order[e]) - n_cmd
            if on[i]:
                active[names[i]] = (mass[i], thrust[i], factor[i])
            else:
                active.pop(names[i], None)
            start = e
    # from the first command on, every event is a change; the command in force at
    # each is the latest command event at or before it
    keep = np.arange(order.size) >= first
    cmd_rank = np.cumsum(is_cmd) - 1  # index into the command events in order
    cmd_rows = order[is_cmd]
    if n_cmd:
        in_force = cmd_rows[cmd_rank[keep]]
        with np.errstate(invalid="ignore", over="ignore"):
            w = d[in_force] * f[in_force][:, None]
        modes = [modes_in[i] for i in in_force.tolist()]
    else:
        w, modes = np.zeros((0, 3)), []
    return ChangePoints(
        t_issued_s=ev_t[order][keep],
        w=np.asarray(w, dtype=float).reshape(-1, 3),
        configuration=cfg_of_event[keep],
        configurations=tuple(config_list),
        modes=tuple(modes),
    )


def build_experiment(
    t: NDArray,
    y: NDArray,
    measured: str,
    timeline: Timeline,
    *,
    max_dead_time_s: float | None = None,
    breaks: NDArray | Sequence[float] = (),
) -> tuple[Experiment | None, NDArray, list[Segment]]:
    """The fitter's experiment for samples ``(t, y)`` under a timeline.

    Samples before the first change takes effect have no known command and are not
    fitted (never as if the command were zero: a log that starts mid-flight has no
    known command before its first one). The data form one continuous stretch
    (velocity is continuous; a gap in the samples is bridged exactly by the model),
    except that a command that cannot be modelled (non-finite values) leaves its
    samples out and starts a new stretch, with a fresh initial state, after it, and
    that each time in ``breaks`` (s; a collision's kick, a session change's return,
    a warp's landing) starts a new stretch: the state there is free, the command,
    tau and VMAX carry on.

    Returns
    -------
    experiment : Experiment or None
        None when no sample falls after the first change.
    used : ndarray of bool, shape (n,)
        Which samples the experiment holds.
    segments : list of Segment
        One per change, in time order.
    """
    T = timeline.t_effective_s
    m = T.size
    segments: list[Segment] = []
    t_end_data = float(t[-1]) if t.size else 0.0
    starts, issued = T.tolist(), timeline.t_issued_s.tolist()
    configuration = timeline.configuration.tolist()
    with np.errstate(invalid="ignore", over="ignore"):
        for j in range(m):
            end = starts[j + 1] if j + 1 < m else max(t_end_data, starts[j])
            d = timeline.w[j]
            f = math.sqrt(float(np.dot(d, d)))  # np.linalg.norm of a vector
            unit = tuple((d / f if f > 0 and math.isfinite(f) else d).tolist())
            segments.append(
                Segment(
                    t_start_s=starts[j],
                    t_end_s=end,
                    t_issued_s=issued[j],
                    direction=unit,
                    speed_fraction=f,
                    mode=timeline.modes[j],
                    configuration=configuration[j],
                )
            )
    if m == 0:
        return None, np.zeros(t.size, dtype=bool), segments
    # a break inside an interval splits it: the same command from the break on, in a
    # new stretch (free initial state)
    W, cfg_iv = timeline.w, timeline.configuration
    brk = np.zeros(m, dtype=bool)
    for b in sorted({float(b) for b in np.asarray(breaks, dtype=float).reshape(-1)}):
        j = int(np.searchsorted(T, b, side="right")) - 1
        if j < 0:
            continue  # before the first command: not modelled anyway
        if T[j] == b:
            brk[j] = True
            continue
        T = np.insert(T, j + 1, b)
        W = np.insert(W, j + 1, W[j], axis=0)
        cfg_iv = np.insert(cfg_iv, j + 1, cfg_iv[j])
        brk = np.insert(brk, j + 1, True)
    m = T.size
    # a command that cannot be modelled (non-finite direction or fraction) breaks the
    # data: its samples are left out and the state after it starts a new stretch
    iv_ok = finite_rows(W)
    j_of = np.searchsorted(T, t, side="right") - 1
    j_in = np.clip(j_of, 0, m - 1)  # j_of where used
    used = (j_of >= 0) & iv_ok[j_in]
    stretch_of_iv = np.cumsum(~iv_ok) + np.cumsum(brk)  # bumps at every break
    t_list, y_list, ss_list = [], [], []
    T_list, w_list, cfg_list, is_list, first_list = [], [], [], [], []
    n_stretch = 0
    for sid in np.unique(stretch_of_iv[iv_ok]):
        ivs = np.flatnonzero(iv_ok & (stretch_of_iv == sid))
        in_ivs = np.zeros(m, dtype=bool)
        in_ivs[ivs] = True
        samples = np.flatnonzero(used & in_ivs[j_in])  # np.isin(j_of, ivs), a lookup
        if samples.size < 2:
            used[samples] = False
            continue
        ts = t[samples[0]]
        ends = np.append(T[1:], np.inf)[ivs]
        ivs = ivs[ends > ts]  # drop intervals that ended before the stretch's first sample
        t_list.append(t[samples])
        y_list.append(np.take(y, samples, axis=0))  # y[samples], whole rows at a time
        ss_list.append(np.full(samples.size, n_stretch))
        T_list.append(T[ivs])
        w_list.append(W[ivs])
        cfg_list.append(cfg_iv[ivs])
        is_list.append(np.full(ivs.size, n_stretch))
        first_list.append(np.append(True, np.zeros(ivs.size - 1, dtype=bool)))
        n_stretch += 1
    if n_stretch == 0:
        return None, used, segments
    tu = np.concatenate(t_list)
    first = np.concatenate(first_list)
    n_iv = first.size
    shift_group = np.full(n_iv, -1)
    bounds = np.zeros((0, 2))
    if timeline.timing == "dead_time":
        shift_group[~first] = 0
        gaps = np.diff(timeline.t_effective_s)
        hi = max_dead_time_s
        if hi is None:
            hi = 0.5 * float(np.min(gaps)) if gaps.size else 1.0
            hi = min(hi, 0.25 * float(np.ptp(tu)))
        bounds = np.array([[0.0, max(hi, 1e-6)]])
    cfg = np.concatenate(cfg_list)
    ex = Experiment(
        t=tu,
        y=np.concatenate(y_list),
        measured=measured,
        sample_stretch=np.concatenate(ss_list),
        change_times=np.concatenate(T_list),
        interval_stretch=np.concatenate(is_list),
        w=np.concatenate(w_list),
        tau_group=cfg,
        gain_group=cfg,
        shift_group=shift_group,
        shift_bounds=bounds,
        tau_names=tuple(_config_label(c) for c in timeline.configurations[: int(cfg.max()) + 1]),
        gain_names=tuple(_config_label(c) for c in timeline.configurations[: int(cfg.max()) + 1]),
        gain_label="vmax_mps",
    )
    return ex, used, segments


def _config_label(c: Configuration) -> str:
    return "+".join(c.modules) or "hull"


# --------------------------------------------------------------------------- blind


def blind_segments(
    t: NDArray, speed: NDArray, acceleration: NDArray, *, accel_std: float
) -> list[tuple[float, float]]:
    """Response windows found from the smoothed speed alone.

    A response starts where the smoothed acceleration leaves its quiet band (a step
    in the command) and runs until the next one starts. Returns ``(t_start, t_end)``
    pairs, s.

    Parameters
    ----------
    t : ndarray, shape (n,)
    speed, acceleration : ndarray, shape (n,)
        Smoothed speed (m/s) and its rate (m/s^2).
    accel_std : float
        Standard deviation of the smoothed acceleration when nothing happens, m/s^2.
    """
    if t.size < 4:
        return []
    a = np.abs(acceleration)
    peak = float(np.max(a))
    thresh = max(5.0 * accel_std, 0.05 * peak)
    active = a > thresh
    if not active.any():
        return []
    # a response starts where the acceleration rises out of its quiet band ...
    starts = list(np.flatnonzero(active & ~np.r_[False, active[:-1]]))
    # ... or reverses strongly while active (a new command before the last settled)
    sign = np.sign(acceleration)
    strong = a > 0.3 * peak
    flips = np.flatnonzero(strong[1:] & active[:-1] & (sign[1:] != sign[:-1])) + 1
    starts = sorted(set(starts) | set(flips.tolist()))
    # merge starts closer than a few samples (noise around the threshold)
    merged: list[int] = []
    for s in starts:
        if merged and s - merged[-1] < 4:
            continue
        merged.append(int(s))
    windows = []
    for i, s in enumerate(merged):
        j = s
        prev = merged[i - 1] if i else -1
        while j - 1 > prev and a[j - 1] > 0.5 * thresh:
            j -= 1
        t0 = float(t[max(j - 1, 0)])
        t1 = float(t[merged[i + 1] - 1]) if i + 1 < len(merged) else float(t[-1])
        if t1 > t0:
            windows.append((t0, t1))
    return windows


@dataclass(frozen=True, slots=True)
class BlindPlan:
    """A blind experiment: segments found from the smoothed speed alone.

    Attributes
    ----------
    experiment : Experiment
        One-axis speed experiment: one tau, one terminal speed per segment, a dead
        time per change (the found step times are approximate).
    notes : tuple of str
        How the segments were found and what is fitted.
    """

    experiment: Experiment
    notes: tuple[str, ...]


def blind_experiment(entity: str, t: NDArray, y: NDArray, measured: str) -> BlindPlan:
    """Experiment for an entity without commands: steps found in the smoothed speed.

    Parameters
    ----------
    entity : str
        For messages.
    t : ndarray, shape (n,)
        Clean sample times, s.
    y : ndarray, shape (n, 3)
        Velocity (m/s) or position (m).
    measured : {"velocity", "position"}

    Raises
    ------
    InsufficientDataError
        When the speed shows no step.
    """
    from ident.smooth import smooth  # the smoother serves blind segmentation

    sm = smooth(t, **{measured: y})
    speed = np.linalg.norm(sm.velocity, axis=1)
    # rate of change of speed along the motion
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(speed[:, None] > 0, sm.velocity / speed[:, None], 0.0)
    accel = np.sum(sm.acceleration * unit, axis=1)
    accel_std = float(np.median(np.linalg.norm(sm.acceleration_std, axis=1)))
    windows = blind_segments(t, speed, accel, accel_std=accel_std)
    notes = [
        "no /ship/command topic: segments found from steps in the smoothed speed; "
        "each segment's terminal speed is fitted on its own and VMAX is the highest of them"
    ]
    if measured == "velocity":
        s_obs = np.linalg.norm(y, axis=1)
    else:
        s_obs = speed
        notes.append("position-only trace without commands: the smoother's speed is fitted")
    if not windows:
        raise InsufficientDataError(
            f"entity {entity!r}: no /ship/command topic and no step found in the speed"
        )
    starts = np.array([w[0] for w in windows])
    m = starts.size + 1
    T = np.r_[t[0], starts]
    gaps = np.diff(T)
    dt = float(np.median(np.diff(t)))
    ex = Experiment(
        t=t,
        y=s_obs[:, None],
        measured="velocity",
        sample_stretch=np.zeros(t.size, dtype=int),
        change_times=T,
        interval_stretch=np.zeros(m, dtype=int),
        w=np.ones((m, 1)),
        tau_group=np.zeros(m, dtype=int),
        gain_group=np.arange(m),
        shift_group=np.r_[-1, np.arange(m - 1)],
        shift_bounds=np.column_stack(
            [np.full(m - 1, -2.0 * dt), np.maximum(0.25 * gaps[: m - 1], 2 * dt)]
        ),
        tau_names=("hull",),
        gain_names=tuple(f"seg{j}" for j in range(m)),
        gain_label="speed_mps",
        axis_names=("speed",),
    )
    return BlindPlan(ex, tuple(notes))


# --------------------------------------------------------------------------- tables


def fopdt_experiment(
    t: NDArray,
    u: NDArray,
    y: NDArray,
    max_dead_time_s: float,
    *,
    at_rest: bool = True,
    name: str = "y",
) -> Experiment:
    """First order plus dead time: ``dy/dt = (K (u(t - theta) - u0) + y0 - y) / tau``.

    The input is held between samples (zero-order hold) and delayed by ``theta``. With
    ``at_rest`` the output starts at rest at ``y0``; otherwise its initial value is
    free too (a process still settling when the log starts). ``name`` (the output
    column) labels the parameters: ``tau_s[name]``, ``gain[name]``, ``dead_time_s``,
    ``offset[name]``.
    """
    u0 = float(u[0])
    change = np.r_[True, u[1:] != u[:-1]]
    T = t[change]
    W = (u[change] - u0)[:, None]
    m = T.size
    return Experiment(
        t=t,
        y=y[:, None],
        measured="velocity",
        sample_stretch=np.zeros(t.size, dtype=int),
        change_times=T,
        interval_stretch=np.zeros(m, dtype=int),
        w=W,
        tau_group=np.zeros(m, dtype=int),
        gain_group=np.zeros(m, dtype=int),
        shift_group=np.r_[-1, np.zeros(m - 1, dtype=int)],
        shift_bounds=np.array([[0.0, max_dead_time_s]]),
        offset=True,
        free_initial=not at_rest,
        tau_names=(name,),
        gain_names=(name,),
        gain_label="gain",
        axis_names=(name,),
        input_offset=u0,
    )


def starts_at_rest(t: NDArray, u: NDArray, y: NDArray) -> tuple[bool, float]:
    """Whether the output is at rest before the input first changes, and its drift.

    The drift is the change of a straight line fitted to the output over the samples
    before the first input change; it is significant when it exceeds three times its
    standard error and 5 % of the output's range.
    """
    first_change = int(np.argmax(u != u[0])) if np.any(u != u[0]) else u.size
    if first_change < 4:
        return True, 0.0
    tt, yy = t[:first_change], y[:first_change]
    A = np.column_stack([np.ones_like(tt), tt - tt[0]])
    coef, *_ = np.linalg.lstsq(A, yy, rcond=None)
    resid = yy - A @ coef
    dof = max(tt.size - 2, 1)
    s2 = float(resid @ resid) / dof
    se_slope = math.sqrt(s2 / max(float(np.sum((tt - tt.mean()) ** 2)), 1e-300))
    span = float(np.ptp(tt))
    drift = float(coef[1]) * span
    significant = abs(drift) > 3.0 * se_slope * span and abs(drift) > 0.05 * float(np.ptp(y))
    return not significant, drift
