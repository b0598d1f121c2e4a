"""Identify recordings read by mapping (ROS 2, protobuf, JSON): FOPDT per entity and axis.

Each axis of each entity is fitted as a table is (:func:`ident.pipeline.identify_table`):
first order plus dead time with a gain K,

    dy/dt = (K (u(t - theta) - u0) + y0 - y) / tau,

except that the command's change times are the command messages' own times, not the
state sample after them, so the dead time is not biased by the state's sample
interval. A state mapped to a position is differentiated by the smoother
(:func:`ident.smooth.smooth`) first.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ident import assemble as asm
from ident import segment as seg
from ident.errors import InsufficientDataError
from ident.fit import fit_experiment
from ident.mapping import AxisData, read_mapped, resolve_preset
from ident.results import EntityResult, FileResult, Identification
from ident.stats import noise_floor

__all__ = ["identify_axis", "identify_mapped"]


def _units(label: str) -> str:
    head = label.split(".")[0]
    return {"linear": "m/s", "angular": "rad/s"}.get(head, "")


def _command_changes(ct: NDArray, cu: NDArray) -> tuple[NDArray, NDArray]:
    """Command messages reduced to the instants the value changes (finite values only)."""
    ok = np.isfinite(cu)
    ct, cu = ct[ok], cu[ok]
    change = np.r_[True, cu[1:] != cu[:-1]] if cu.size else np.zeros(0, bool)
    return ct[change], cu[change]


def identify_axis(
    data: AxisData, *, path: str = "", robust: bool = False, max_dead_time_s: float | None = None
) -> EntityResult:
    """Fit gain K, tau, dead time and the rest level to one entity's axis.

    Parameters
    ----------
    data : AxisData
        From :func:`ident.mapping.read_mapped`.
    path : str
        The recording, for messages.
    robust : bool
        Soft-L1 loss.
    max_dead_time_s : float, optional
        Upper bound of the dead time, s (default a quarter of the record).

    Returns
    -------
    EntityResult
        ``kind="table"``, named ``entity/axis``.

    Raises
    ------
    InsufficientDataError
        Fewer than 5 usable samples after the first command, or a command that never
        changes while there are samples.
    """
    name = data.name
    where = f"{path}: {name}" if path else name
    notes: list[str] = []
    ct, cu = _command_changes(np.asarray(data.command_t_s), np.asarray(data.command))
    if ct.size == 0:
        raise InsufficientDataError(f"{where}: no finite command on {data.axis.command_topic}")
    t_all, y_all = np.asarray(data.t_s), np.asarray(data.y)
    before = t_all < ct[0]
    if before.any():
        notes.append(
            f"{int(before.sum())} state sample(s) before the first command "
            f"(t < {ct[0]:.6g} s) not modelled"
        )
    t_all, y_all = t_all[~before], y_all[~before]
    keep, cnotes = seg.clean_samples(t_all, y_all[:, None])
    notes += cnotes
    t, y = t_all[keep], y_all[keep]
    if t.size < 5:
        raise InsufficientDataError(
            f"{where}: {t.size} usable state sample(s) after the first command; at least 5 "
            "are needed"
        )
    if data.axis.measured == "position":
        from ident.smooth import smooth

        sm = smooth(t, position=y[:, None])
        y = np.asarray(sm.velocity)[:, 0]
        notes.append(
            f"velocity differentiated from the position {data.state_field} by the smoother: "
            "its errors are correlated, so intervals are approximate"
        )
    idx = np.searchsorted(ct, t, side="right") - 1
    u = cu[idx]
    inside = (ct > t[0]) & (ct <= t[-1])
    if not inside.any():
        raise InsufficientDataError(
            f"{where}: command {data.command_field} never changes while there are samples: "
            "no excitation to fit a model to"
        )
    duration = float(np.ptp(t))
    if max_dead_time_s is None:
        max_dead_time_s = 0.25 * duration
    at_rest, drift = seg.starts_at_rest(t, u, y)
    skeleton = seg.fopdt_experiment(t, u, y, max_dead_time_s, at_rest=at_rest, name=name)
    u0 = float(u[0])
    T = np.r_[t[0], ct[inside]]
    W = (np.r_[u0, cu[inside]] - u0)[:, None]
    m = T.size
    ex = dataclasses.replace(
        skeleton,
        change_times=T,
        w=W,
        interval_stretch=np.zeros(m, dtype=int),
        tau_group=np.zeros(m, dtype=int),
        gain_group=np.zeros(m, dtype=int),
        shift_group=np.r_[-1, np.zeros(m - 1, dtype=int)],
    )
    res = fit_experiment(ex, robust=robust)
    if not at_rest:
        notes.append(
            f"the output drifts by {drift:.4g} before the command first changes: it is not at "
            "rest when the log starts, so its initial value is fitted too"
        )
    cfg = asm.configuration_result(
        ex,
        res,
        noise_floor(y),
        notes,
        n_segments=m,
        n_samples=int(t.size),
        kind="table",
        label=name,
    )
    if not res.success:
        notes.append(f"fit did not converge: {res.message}")
    dead = cfg.dead_time_s
    if dead is not None and dead.value is not None and dead.value >= 0.999 * max_dead_time_s:
        notes.append(f"dead time at its bound {max_dead_time_s:.4g} s")
    notes.append(
        f"first order plus dead time: y0 = {res.initial[0]:.6g}, u0 = {u0:.6g} "
        f"({data.axis.command_topic}:{data.command_field} -> "
        f"{data.axis.state_topic}:{data.state_field})"
    )
    T_eff = T + np.r_[0.0, np.full(m - 1, res.shift_s[0])]
    segments, sample_seg = asm.simple_segments(
        ex, res, T_eff, T, [f"command {W[j, 0] + u0:.6g}" for j in range(m)]
    )
    return asm.entity_result(
        name,
        [cfg],
        notes,
        segments,
        res,
        sample_seg,
        kind="table",
        measured="output",
        units=_units(data.axis.label),
        timing="dead_time",
        dead_time_index=res.shift_index[0],
    )


def identify_mapped(
    paths: str | os.PathLike | Sequence[str | os.PathLike],
    *,
    command: Sequence[str] | None = None,
    state: Sequence[str] | None = None,
    entity: Sequence[str] | str | None = None,
    time: str | None = None,
    preset: str | None = None,
    robust: bool = False,
    max_dead_time_s: float | None = None,
) -> Identification:
    """Identify any MCAP recording through a mapping: FOPDT per entity and axis.

    Parameters
    ----------
    paths : path or sequence of paths
        MCAP recordings (ROS 2 CDR, protobuf or JSON channels).
    command, state : sequence of str, optional
        ``TOPIC:FIELD`` per axis, paired in order (e.g. ``["/cmd_vel:linear.x",
        "/cmd_vel:angular.z"]`` and ``["/odom:twist.twist.linear.x",
        "/odom:twist.twist.angular.z"]``); they replace the preset's.
    entity : str or sequence of str, optional
        Field naming the robot in multi-robot logs (see :func:`ident.mapping.read_mapped`).
    time : {"log", "header"}, optional
        Time source (default the preset's, else ``"log"``).
    preset : str, optional
        A name from :data:`ident.mapping.PRESETS` (``"ros2-diff-drive"``, ...).
    robust : bool
        Soft-L1 loss.
    max_dead_time_s : float, optional
        Upper bound of the dead time, s.

    Returns
    -------
    Identification
        One :class:`~ident.results.FileResult` per path; one entity per robot and
        axis, named ``robot/axis`` (``linear.x`` for a single robot), each with gain
        K, tau and dead time.

    Examples
    --------
    >>> r = identify_mapped("run.mcap", preset="ros2-diff-drive")   # doctest: +SKIP
    >>> r.entities()                                                # doctest: +SKIP
    """
    commands, states, t = resolve_preset(preset, command, state, time)
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    files = []
    for p in paths:
        rec = read_mapped(p, command=commands, state=states, entity=entity, time=t)
        entities = tuple(
            identify_axis(a, path=rec.path, robust=robust, max_dead_time_s=max_dead_time_s)
            for a in rec.axes
        )
        files.append(FileResult(path=rec.path, entities=entities, warnings=rec.notes))
    return Identification(files=tuple(files))
