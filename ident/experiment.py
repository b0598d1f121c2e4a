"""``Experiment``: a piecewise-constant experiment, the fitter's input (a low module).

segment builds experiments (from commands, from the data alone, or from a table's
input column) and fit solves them; the type lives here, below both, so that
segment does not import fit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["AXES", "Experiment"]

#: Axis labels of a 3-axis output.
AXES = ("x", "y", "z")


@dataclass(frozen=True, slots=True)
class Experiment:
    """A piecewise-constant experiment, ready to fit.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times, s, sorted within each stretch.
    y : ndarray, shape (n, k)
        Measured output: velocity (m/s) or position (m) per axis, or a process output.
    measured : {"velocity", "position"}
        What ``y`` is. Position fits carry an initial position per stretch.
    sample_stretch : ndarray of int, shape (n,)
        Stretch (continuous run of data with its own initial state) of each sample.
    change_times : ndarray, shape (m,)
        Nominal times the command changes, s (before any dead time). The first
        interval of each stretch starts at the stretch's first sample.
    interval_stretch : ndarray of int, shape (m,)
        Stretch of each interval; intervals of one stretch are contiguous.
    w : ndarray, shape (m, k)
        Command per interval without its gain (fraction times unit direction for a
        ship; input minus its initial value for a process).
    tau_group, gain_group : ndarray of int, shape (m,)
        Which time constant and which gain each interval uses.
    shift_group : ndarray of int, shape (m,)
        Which dead-time parameter shifts each interval's start (-1: none).
    shift_bounds : ndarray, shape (n_shift, 2)
        Bounds of each dead-time parameter, s.
    offset : bool
        If true, ``y = offset + state`` and the command is relative to the offset (a
        process gain around an operating point).
    free_initial : bool
        With ``offset``: the state's initial value is free too (a process not at rest
        when the log starts); otherwise it starts at zero. Without ``offset`` the
        initial state of each stretch is always free.
    tau_names, gain_names : tuple of str
        Label of each time-constant and gain group (``"hull"``, ``"afterburner"``),
        used to name the parameters; default: the group numbers.
    gain_label : str
        Name of the gain parameters: ``"vmax_mps"`` for a ship, ``"gain"`` for a
        process.
    axis_names : tuple of str
        Label of each output column (default ``x, y, z`` for three, none for one).
    input_offset : float
        A process's input operating point ``u0`` (``w = u - u0``); 0 for a ship.

    Notes
    -----
    Parameter names (:meth:`parameter_names`), in the order of the parameter
    vector: ``tau_s[<group>]``, ``<gain_label>[<group>]``, ``dead_time_s`` (or
    ``dead_time_s[<i>]`` with several), then the initial states: ``v0[s<stretch>,<axis>]``
    (and ``x0[...]`` for position), or for a process ``offset[<axis>]`` and, when
    free, ``state0[s<stretch>,<axis>]``.
    """

    t: NDArray
    y: NDArray
    measured: str
    sample_stretch: NDArray
    change_times: NDArray
    interval_stretch: NDArray
    w: NDArray
    tau_group: NDArray
    gain_group: NDArray
    shift_group: NDArray
    shift_bounds: NDArray = field(default_factory=lambda: np.zeros((0, 2)))
    offset: bool = False
    free_initial: bool = False
    tau_names: tuple[str, ...] = ()
    gain_names: tuple[str, ...] = ()
    gain_label: str = "gain"
    axis_names: tuple[str, ...] = ()
    input_offset: float = 0.0

    @property
    def n_tau(self) -> int:
        return int(self.tau_group.max()) + 1 if self.tau_group.size else 0

    @property
    def n_gain(self) -> int:
        return int(self.gain_group.max()) + 1 if self.gain_group.size else 0

    @property
    def n_shift(self) -> int:
        return int(self.shift_bounds.shape[0])

    @property
    def n_stretch(self) -> int:
        return int(self.interval_stretch.max()) + 1 if self.interval_stretch.size else 0

    @property
    def k(self) -> int:
        return int(self.y.shape[1])

    def group_name(self, kind: str, group: int) -> str:
        """Label of time-constant (``kind="tau"``) or gain group ``group``."""
        names = self.tau_names if kind == "tau" else self.gain_names
        n = self.n_tau if kind == "tau" else self.n_gain
        return names[group] if len(names) == n and group < n else str(group)

    def _axes(self) -> tuple[str, ...]:
        if len(self.axis_names) == self.k:
            return self.axis_names
        return AXES if self.k == 3 else tuple(str(i) for i in range(self.k))

    def parameter_names(self) -> tuple[str, ...]:
        """Name of every fitted parameter, in the parameter vector's order."""
        out = [f"tau_s[{self.group_name('tau', g)}]" for g in range(self.n_tau)]
        out += [f"{self.gain_label}[{self.group_name('gain', g)}]" for g in range(self.n_gain)]
        if self.n_shift == 1:
            out.append("dead_time_s")
        else:
            out += [f"dead_time_s[{i}]" for i in range(self.n_shift)]
        axes = self._axes()

        def lab(prefix: str, s: int | None, a: str) -> str:
            inner = ",".join(x for x in ((f"s{s}" if s is not None else ""), a) if x)
            return f"{prefix}[{inner}]" if inner else prefix

        one = self.k == 1 and not self.axis_names
        ax = [""] if one else list(axes)
        if self.offset:
            out += [lab("offset", None, a) for a in ax]
            if self.free_initial:
                out += [lab("state0", s, a) for s in range(self.n_stretch) for a in ax]
        else:
            for s in range(self.n_stretch):
                out += [lab("v0", s, a) for a in ax]
                if self.measured == "position":
                    out += [lab("x0", s, a) for a in ax]
        return tuple(out)
