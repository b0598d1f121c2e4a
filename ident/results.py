"""Immutable results of an identification, with readable summaries and JSON.

``Identification`` (one run) > ``FileResult`` (one log) > ``EntityResult`` (one ship or
one process) > ``ConfigurationResult`` (one module state) and ``SegmentResult``.
Printing never changes a result; ``to_dict()`` is JSON-safe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ident.derive import Estimate, finite_or_none
from ident.fit import Experiment, FitResult

__all__ = [
    "ConfigurationResult",
    "EntityResult",
    "FileResult",
    "Identification",
    "SegmentResult",
]


_num = finite_or_none


@dataclass(frozen=True, slots=True)
class ConfigurationResult:
    """Fitted time constant and gain of one module configuration.

    Attributes
    ----------
    modules : tuple of str
        Active modules (empty: bare hull).
    tau_s : Estimate
        Time constant, s.
    vmax_mps : Estimate or None
        Terminal velocity at full command, m/s (ships).
    gain : Estimate or None
        Process gain, output units per input unit (tables).
    dead_time_s : Estimate or None
        Continuous dead time, s (tables).
    n_segments, n_samples : int
    mass_addition_kg, thrust_n, speed_factor : float
        What the active modules add (from the module events).
    """

    modules: tuple[str, ...]
    tau_s: Estimate
    vmax_mps: Estimate | None
    n_segments: int
    n_samples: int
    gain: Estimate | None = None
    dead_time_s: Estimate | None = None
    mass_addition_kg: float = 0.0
    thrust_n: float = 0.0
    speed_factor: float = 0.0

    @property
    def max_accel_mps2(self) -> Estimate | None:
        """``VMAX / tau``, m/s^2, with first-order error propagation (no covariance)."""
        if self.vmax_mps is None or self.vmax_mps.value is None or self.tau_s.value is None:
            return None
        v, t = self.vmax_mps.value, self.tau_s.value
        if not t > 0.0:
            return None
        se = math.hypot((self.vmax_mps.stderr or 0.0) / t, v * (self.tau_s.stderr or 0.0) / t**2)
        return Estimate(v / t, se)

    def to_dict(self) -> dict:
        d: dict = {"modules": list(self.modules), "tau_s": self.tau_s.to_dict()}
        if self.vmax_mps is not None:
            d["vmax_mps"] = self.vmax_mps.to_dict()
            acc = self.max_accel_mps2
            d["max_accel_mps2"] = acc.to_dict() if acc is not None else None
        if self.gain is not None:
            d["gain"] = self.gain.to_dict()
        if self.dead_time_s is not None:
            d["dead_time_s"] = self.dead_time_s.to_dict()
        d["n_segments"] = self.n_segments
        d["n_samples"] = self.n_samples
        if self.modules:
            d["mass_addition_kg"] = _num(self.mass_addition_kg)
            d["thrust_n"] = _num(self.thrust_n)
            d["speed_factor"] = _num(self.speed_factor)
        return d


@dataclass(frozen=True, slots=True)
class SegmentResult:
    """One segment: what was commanded, how many samples, how well the model fits.

    ``status`` is ``ok``, ``no_excitation`` (already at the command: informs the
    level, not tau), ``bad_samples`` (some samples excluded, the rest fitted),
    ``no_samples``, ``no_command`` (before the first command: not modelled),
    ``bad_command`` (non-finite command: its samples not modelled) or ``fit_failed``.
    """

    t_start_s: float
    t_end_s: float
    modules: tuple[str, ...]
    n_samples: int
    rms_residual: float | None
    status: str
    detail: str = ""
    direction: tuple[float, ...] = ()
    speed_fraction: float | None = None
    mode: str = ""
    t_issued_s: float | None = None

    def to_dict(self) -> dict:
        d = {
            "t_start_s": _num(self.t_start_s),
            "t_end_s": _num(self.t_end_s),
            "modules": list(self.modules),
            "n_samples": self.n_samples,
            "rms_residual": _num(self.rms_residual),
            "status": self.status,
        }
        if self.detail:
            d["detail"] = self.detail
        if self.direction:
            d["direction"] = [_num(c) for c in self.direction]
        if self.speed_fraction is not None:
            d["speed_fraction"] = _num(self.speed_fraction)
        if self.mode:
            d["mode"] = self.mode
        if self.t_issued_s is not None:
            d["t_issued_s"] = _num(self.t_issued_s)
        return d


@dataclass(frozen=True, slots=True)
class EntityResult:
    """Identification of one entity (a ship, or the output column of a table).

    Besides the estimates it carries what later stages need: the experiment that
    was fitted, the fit itself (residuals, model output, covariance) and the
    sample-to-segment map. These are read-only by convention.
    """

    entity: str
    kind: str  # "ship" or "table"
    configurations: tuple[ConfigurationResult, ...]
    inertia_modifier: Estimate | None
    mass_kg: Estimate | None
    mass_kg_from_speed: Estimate | None
    dead_time_s: Estimate | None
    notes: tuple[str, ...]
    segments: tuple[SegmentResult, ...]
    measured: str = "velocity"
    units: str = "m/s"
    timing: str = ""
    tick_s: float | None = None
    attributes: dict = field(default_factory=dict)
    experiment: Experiment | None = None
    fit: FitResult | None = None
    sample_segment: NDArray | None = None
    states: pd.DataFrame | None = None

    @property
    def passed_fit(self) -> bool:
        return self.fit is not None and self.fit.success

    def to_dict(self) -> dict:
        d = {
            "entity": self.entity,
            "configurations": [c.to_dict() for c in self.configurations],
            "inertia_modifier": self.inertia_modifier.to_dict() if self.inertia_modifier else None,
            "mass_kg": self.mass_kg.to_dict() if self.mass_kg else None,
            "mass_kg_from_speed": self.mass_kg_from_speed.to_dict()
            if self.mass_kg_from_speed
            else None,
            "dead_time_s": self.dead_time_s.to_dict() if self.dead_time_s else None,
            "timing": self.timing,
            "tick_s": self.tick_s,
            "measured": self.measured,
            "residual_rms": _num(self.fit.sigma) if self.fit is not None else None,
            "notes": list(self.notes),
            "segments": [s.to_dict() for s in self.segments],
        }
        if self.attributes:
            d["declared"] = {
                k: (_num(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
                for k, v in self.attributes.items()
                if v is not None
            }
        return d

    def summary(self) -> str:
        lines = [f"entity {self.entity}  ({self.kind}, {self.measured} in {self.units})"]
        if self.timing:
            t = f"  timing: {self.timing}"
            if self.tick_s:
                t += f" (tick {self.tick_s:g} s)"
            lines.append(t)
        head = f"  {'modules':<28} {'tau [s]':>22} "
        head += (
            f"{'gain':>22}" if self.kind == "table" else f"{'VMAX [m/s]':>22} {'a_max [m/s2]':>16}"
        )
        head += f" {'segs':>5} {'samples':>8}"
        lines.append(head)
        for c in self.configurations:
            name = ", ".join(c.modules) or "(hull)"
            row = f"  {name:<28} {format(c.tau_s, '.6g'):>22} "
            if self.kind == "table":
                row += f"{format(c.gain, '.6g'):>22}"
            else:
                acc = c.max_accel_mps2
                row += f"{format(c.vmax_mps, '.6g'):>22} "
                row += f"{format(acc, '.4g') if acc else 'n/a':>16}"
            row += f" {c.n_segments:>5} {c.n_samples:>8}"
            lines.append(row)
        for label, est, unit in (
            ("dead time", self.dead_time_s, "s"),
            ("inertia modifier", self.inertia_modifier, "s/Mkg"),
            ("mass (from tau)", self.mass_kg, "kg"),
            ("mass (from speed)", self.mass_kg_from_speed, "kg"),
        ):
            if self.kind == "table" and label != "dead time":
                continue
            lines.append(f"  {label:<18} {format(est, '.6g') if est else 'n/a'} {unit}")
        if self.fit is not None:
            lines.append(
                f"  residual rms {self.fit.sigma:.4g} {self.units} over {self.fit.n_obs} values"
            )
        counts: dict[str, int] = {}
        for s in self.segments:
            counts[s.status] = counts.get(s.status, 0) + 1
        lines.append(
            f"  segments: {len(self.segments)} ("
            + ", ".join(f"{v} {k}" for k, v in counts.items())
            + ")"
        )
        for i, note in enumerate(self.notes, 1):
            lines.append(f"  [{i}] {note}")
        return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class FileResult:
    path: str
    entities: tuple[EntityResult, ...]
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        d = {"path": self.path, "entities": [e.to_dict() for e in self.entities]}
        if self.warnings:
            d["warnings"] = list(self.warnings)
        return d


@dataclass(frozen=True, slots=True)
class Identification:
    """Result of :func:`ident.identify` over one or more files."""

    files: tuple[FileResult, ...]

    def to_dict(self) -> dict:
        return {"files": [f.to_dict() for f in self.files]}

    def entities(self) -> list[tuple[str, EntityResult]]:
        return [(f.path, e) for f in self.files for e in f.entities]

    def summary(self) -> str:
        out = []
        for f in self.files:
            out.append(f"file {f.path}")
            for w in f.warnings:
                out.append(f"  warning: {w}")
            for e in f.entities:
                out.append(e.summary())
        return "\n".join(out)

    def to_frame(self) -> pd.DataFrame:
        """One row per file, entity and configuration."""
        rows = []
        for path, e in self.entities():
            for c in e.configurations:
                acc = c.max_accel_mps2
                rows.append(
                    {
                        "path": path,
                        "entity": e.entity,
                        "modules": ", ".join(c.modules),
                        "tau_s": c.tau_s.value,
                        "tau_s_stderr": c.tau_s.stderr,
                        "tau_s_upper_bound": c.tau_s.upper_bound,
                        "vmax_mps": c.vmax_mps.value if c.vmax_mps else np.nan,
                        "vmax_mps_stderr": c.vmax_mps.stderr if c.vmax_mps else np.nan,
                        "max_accel_mps2": acc.value if acc else np.nan,
                        "gain": c.gain.value if c.gain else np.nan,
                        "dead_time_s": c.dead_time_s.value if c.dead_time_s else np.nan,
                        "inertia_modifier": e.inertia_modifier.value
                        if e.inertia_modifier
                        else np.nan,
                        "mass_kg": e.mass_kg.value if e.mass_kg else np.nan,
                        "n_segments": c.n_segments,
                        "n_samples": c.n_samples,
                    }
                )
        return pd.DataFrame(rows)

    def __str__(self) -> str:
        return self.summary()

    def _repr_html_(self) -> str:
        return self.to_frame().to_html(index=False, float_format=lambda x: f"{x:.6g}")
