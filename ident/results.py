"""Immutable results of an identification, with readable summaries and JSON.

``Identification`` (one run) > ``FileResult`` (one log) > ``EntityResult`` (one ship or
one process) > ``ConfigurationResult`` (one module state) and ``SegmentResult``.

Each estimate is held once: a configuration's tau and VMAX (or gain and dead time)
are read from its entity's :class:`~ident.fit.FitResult` through explicit parameter
indices (``tau_index``, ``gain_index``; ``group`` is the fit's time-constant group),
never copied. Printing never changes a result; ``to_dict()`` is JSON-safe; every
``repr`` is one line; ``summary()`` returns a :class:`~ident.summary.Summary` (a
string that renders as HTML in a notebook).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ident import model
from ident.derive import propagate
from ident.errors import UsageError
from ident.estimate import Estimate
from ident.experiment import Experiment
from ident.fit import FitResult
from ident.numeric import finite_or_none
from ident.summary import Section, Summary, Table

if TYPE_CHECKING:
    from ident.events import Event

__all__ = [
    "ConfigurationResult",
    "EntityResult",
    "FileResult",
    "Identification",
    "SegmentResult",
]


_num = finite_or_none

#: How the standard errors were computed, in words (``FitResult.stderr_method``).
_STDERR_WORDS = {
    "segment_jackknife": "widened for correlated residuals (Ljung-Box rejects whiteness): "
    "delete-one-segment jackknife",
    "newey_west": "widened for correlated residuals (Ljung-Box rejects whiteness): Newey-West HAC",
}

#: Entities shown by the repr of a file or a run (the rest are counted).
REPR_ENTITIES = 20


def _param(fit: FitResult | None, index: int | None) -> Estimate | None:
    """Estimate of parameter ``index`` of ``fit`` (None when there is none)."""
    if fit is None or index is None or index >= fit.x.size:
        return None
    var = float(fit.cov_array[index, index])
    value = float(fit.x[index])
    # a non-converged fit, or a parameter the data do not determine, has no value
    if not (fit.success and np.isfinite(var) and np.isfinite(value)):
        return Estimate(None)
    return Estimate(value, float(np.sqrt(max(var, 0.0))))


@dataclass(frozen=True, slots=True, repr=False)
class ConfigurationResult:
    """Fitted time constant and gain of one module configuration.

    The numbers are read from ``fit`` at the indices given (one copy of each).

    Attributes
    ----------
    modules : tuple of str
        Active modules (empty: bare hull).
    n_segments, n_samples : int
        Segments and samples of this configuration.
    fit : FitResult or None
        The entity's fit.
    group : int or None
        The fit's time-constant group of this configuration (the explicit mapping
        from fit groups to configurations).
    tau_index, gain_index, dead_time_index : int or None
        Positions of this configuration's tau, gain (VMAX for a ship) and dead time
        (tables) in ``fit.x``.
    tau_status : {"estimated", "upper_bound", "unbounded"}
        The identifiability decision for tau (:func:`ident.fit.tau_estimate`).
    tau_upper_bound_s : float or None
        With ``tau_status="upper_bound"``: the upper end of its profile interval, s.
    vmax_status : {"estimated", "lower_bound", "not_identified"}
        The decision for VMAX (:func:`ident.assemble.vmax_decision`): a terminal speed
        the response never approached is only a lower bound.
    vmax_lower_bound_mps : float or None
        With ``vmax_status="lower_bound"``: the fastest speed along the command the
        data reached, over the commanded fraction, m/s.
    kind : {"ship", "table"}
        A ship's gain is VMAX (m/s), a process's a gain K.
    mass_addition_kg, thrust_n, speed_factor : float
        What the active modules add (from the module events), kg, N, fraction.
    """

    modules: tuple[str, ...]
    n_segments: int
    n_samples: int
    fit: FitResult | None = field(default=None, compare=False)
    group: int | None = None
    tau_index: int | None = None
    gain_index: int | None = None
    dead_time_index: int | None = None
    tau_status: str = "estimated"
    tau_upper_bound_s: float | None = None
    vmax_status: str = "estimated"
    vmax_lower_bound_mps: float | None = None
    kind: str = "ship"
    mass_addition_kg: float = 0.0
    thrust_n: float = 0.0
    speed_factor: float = 0.0

    @property
    def name(self) -> str:
        """``"hull"`` or the active modules joined by ``+`` (as in the parameter names)."""
        return "+".join(self.modules) or "hull"

    @property
    def tau_s(self) -> Estimate:
        """Time constant, s (a bound, or n/a, when the data cannot support a value)."""
        if self.tau_status == "upper_bound":
            return Estimate(None, None, self.tau_upper_bound_s)
        if self.tau_status != "estimated":
            return Estimate(None)
        return _param(self.fit, self.tau_index) or Estimate(None)

    @property
    def vmax_mps(self) -> Estimate | None:
        """Terminal velocity at full command, m/s (ships; None for tables)."""
        if self.kind != "ship":
            return None
        if self.vmax_status == "lower_bound":
            return Estimate(None, lower_bound=self.vmax_lower_bound_mps)
        if self.vmax_status != "estimated":
            return Estimate(None)
        return _param(self.fit, self.gain_index) or Estimate(None)

    @property
    def gain(self) -> Estimate | None:
        """Process gain, output units per input unit (tables; None for ships)."""
        if self.kind == "ship":
            return None
        return _param(self.fit, self.gain_index) or Estimate(None)

    @property
    def dead_time_s(self) -> Estimate | None:
        """Continuous dead time, s (tables)."""
        return _param(self.fit, self.dead_time_index)

    @property
    def max_accel_mps2(self) -> Estimate | None:
        """``a_max = VMAX / tau`` from rest, m/s^2, its error through the covariance."""
        if self.kind != "ship" or self.tau_status != "estimated" or self.fit is None:
            return None
        if self.vmax_status != "estimated" or not self.fit.success:
            return None
        if self.tau_index is None or self.gain_index is None:
            return None
        idx = [self.tau_index, self.gain_index]
        x = self.fit.x[idx]
        cov = self.fit.cov_array[np.ix_(idx, idx)]
        if not (np.all(np.isfinite(x)) and x[0] > 0.0 and np.all(np.isfinite(cov))):
            return None
        v, se = propagate(lambda p: model.max_acceleration(p[1], p[0]), x, cov)
        return Estimate(v, se)

    def to_dict(self) -> dict:
        """JSON-safe dict of the estimates."""
        d: dict = {"modules": list(self.modules), "tau_s": self.tau_s.to_dict()}
        if self.kind == "ship":
            d["vmax_mps"] = self.vmax_mps.to_dict()
            acc = self.max_accel_mps2
            d["max_accel_mps2"] = acc.to_dict() if acc is not None else None
        else:
            d["gain"] = self.gain.to_dict()
            dead = self.dead_time_s
            if dead is not None:
                d["dead_time_s"] = dead.to_dict()
        d["n_segments"] = self.n_segments
        d["n_samples"] = self.n_samples
        if self.modules:
            d["mass_addition_kg"] = _num(self.mass_addition_kg)
            d["thrust_n"] = _num(self.thrust_n)
            d["speed_factor"] = _num(self.speed_factor)
        return d

    def __repr__(self) -> str:
        gain = self.vmax_mps if self.kind == "ship" else self.gain
        glabel = "VMAX" if self.kind == "ship" else "K"
        return (
            f"<ConfigurationResult {self.name}: tau {self.tau_s.short()} s, "
            f"{glabel} {gain.short() if gain else 'n/a'}, {self.n_segments} segments>"
        )


@dataclass(frozen=True, slots=True)
class SegmentResult:
    """One segment: what was commanded, how many samples, how well the model fits.

    ``status`` is ``ok``, ``no_excitation`` (already at the command: informs the
    level, not tau), ``bad_samples`` (some samples excluded, the rest fitted),
    ``no_samples``, ``no_command`` (before the first command: not modelled),
    ``bad_command`` (non-finite command: its samples not modelled) or ``fit_failed``.

    Attributes
    ----------
    t_start_s, t_end_s : float
        When the segment's command takes effect and when the next one does, s.
    modules : tuple of str
        Active modules.
    n_samples : int
        Samples fitted in the segment.
    rms_residual : float or None
        Residual RMS in the segment, data units.
    status, detail : str
    direction : tuple of float
        Unit commanded direction.
    speed_fraction : float or None
    mode : str
    t_issued_s : float or None
        When the command was logged, s.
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
        """JSON-safe dict."""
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


@dataclass(frozen=True, slots=True, repr=False)
class EntityResult:
    """Identification of one entity (a ship, or the output column of a table).

    Attributes
    ----------
    entity : str
    kind : {"ship", "table"}
    configurations : tuple of ConfigurationResult
        One per module state (the hull first).
    inertia_modifier : Estimate or None
        I, s per million kg.
    mass_kg, mass_kg_from_speed : Estimate or None
        Hull mass from the time constants and from the speeds, kg.
    notes : tuple of str
        Every choice, exclusion and gap, in words.
    segments : tuple of SegmentResult
    measured, units : str
        What was fitted and its unit.
    timing : str
        ``tick``, ``dead_time``, ``immediate`` or ``blind``.
    tick_s : float or None
        Server tick length, s.
    tick_delay_s : float or None
        With tick timing: the mean command-to-tick delay, s.
    dead_time_index : int or None
        With a fitted dead time: its position in ``fit.x``.
    attributes : dict
        Declared attributes (unusable numbers set to None, with a note).
    fit : FitResult or None
        The fit (residuals, model output, covariance, the experiment).
    sample_segment : ndarray of int or None
        Segment of each fitted sample.
    states : DataFrame or None
        The raw state samples.
    events : tuple of ident.events.Event
        What the recording holds that the model does not (collisions, warps, gaps,
        session changes, ...; :func:`ident.events.detect_events`), in time order.
    """

    entity: str
    kind: str
    configurations: tuple[ConfigurationResult, ...]
    inertia_modifier: Estimate | None
    mass_kg: Estimate | None
    mass_kg_from_speed: Estimate | None
    notes: tuple[str, ...]
    segments: tuple[SegmentResult, ...]
    measured: str = "velocity"
    units: str = "m/s"
    timing: str = ""
    tick_s: float | None = None
    tick_delay_s: float | None = None
    dead_time_index: int | None = None
    attributes: dict = field(default_factory=dict)
    fit: FitResult | None = field(default=None, compare=False)
    sample_segment: NDArray | None = field(default=None, compare=False)
    states: pd.DataFrame | None = field(default=None, compare=False)
    events: tuple[Event, ...] = ()

    @property
    def experiment(self) -> Experiment | None:
        """The fitted experiment (``fit.experiment``)."""
        return self.fit.experiment if self.fit is not None else None

    @property
    def dead_time_s(self) -> Estimate | None:
        """Command-to-response delay, s: fitted, or the mean delay to the next tick."""
        if self.tick_delay_s is not None:
            return Estimate(self.tick_delay_s, None)
        return _param(self.fit, self.dead_time_index)

    @property
    def passed_fit(self) -> bool:
        """Whether the entity was fitted and the optimiser converged."""
        return self.fit is not None and self.fit.success

    @property
    def hull(self) -> ConfigurationResult | None:
        """The bare-hull configuration (for a table: its only one)."""
        return next((c for c in self.configurations if not c.modules), None)

    def to_dict(self) -> dict:
        """JSON-safe dict."""
        dead = self.dead_time_s
        d = {
            "entity": self.entity,
            "configurations": [c.to_dict() for c in self.configurations],
            "inertia_modifier": self.inertia_modifier.to_dict() if self.inertia_modifier else None,
            "mass_kg": self.mass_kg.to_dict() if self.mass_kg else None,
            "mass_kg_from_speed": self.mass_kg_from_speed.to_dict()
            if self.mass_kg_from_speed
            else None,
            "dead_time_s": dead.to_dict() if dead else None,
            "timing": self.timing,
            "tick_s": self.tick_s,
            "measured": self.measured,
            "residual_rms": _num(self.fit.sigma) if self.fit is not None else None,
            "stderr_method": self.fit.stderr_method if self.fit is not None else None,
            "notes": list(self.notes),
            "segments": [s.to_dict() for s in self.segments],
            "events": [e.to_dict() for e in self.events],
        }
        if self.attributes:
            d["declared"] = {
                k: (_num(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v)
                for k, v in self.attributes.items()
                if v is not None
            }
        return d

    def rows(self, path: str = "") -> list[dict]:
        """One flat dict per configuration: every estimate and its standard error."""

        def put(row: dict, name: str, est: Estimate | None) -> None:
            row[name] = est.value if est is not None and est.value is not None else np.nan
            row[name + "_stderr"] = (
                est.stderr if est is not None and est.stderr is not None else np.nan
            )

        out = []
        for c in self.configurations:
            row: dict = {"file": path, "entity": self.entity, "configuration": c.name}
            tau = c.tau_s
            put(row, "tau_s", tau)
            row["tau_s_upper_bound"] = tau.upper_bound if tau.upper_bound is not None else np.nan
            put(row, "vmax_mps", c.vmax_mps)
            vm = c.vmax_mps
            row["vmax_mps_lower_bound"] = (
                vm.lower_bound if vm is not None and vm.lower_bound is not None else np.nan
            )
            put(row, "max_accel_mps2", c.max_accel_mps2)
            put(row, "gain", c.gain)
            put(row, "dead_time_s", c.dead_time_s if self.kind == "table" else self.dead_time_s)
            put(row, "inertia_modifier", self.inertia_modifier)
            put(row, "mass_kg", self.mass_kg)
            put(row, "mass_kg_from_speed", self.mass_kg_from_speed)
            row["n_segments"] = c.n_segments
            row["n_samples"] = c.n_samples
            row["timing"] = self.timing
            out.append(row)
        return out

    def to_frame(self) -> pd.DataFrame:
        """Estimates with standard errors, indexed by (file, entity, configuration)."""
        return _frame(self.rows())

    def summary(self) -> Summary:
        """Parameters with standard errors and units, fit statistics, numbered notes."""
        return self._section().summary()

    def _section(self) -> Section:
        title = f"entity {self.entity}  ({self.kind}, {self.measured} in {self.units})"
        lines = []
        if self.timing:
            t = f"timing: {self.timing}"
            if self.tick_s:
                t += f" (tick {self.tick_s:g} s)"
            lines.append(t)
        if self.kind == "table":
            header = ("configuration", "tau [s]", "gain", "segs", "samples")
        else:
            header = ("configuration", "tau [s]", "VMAX [m/s]", "a_max [m/s2]", "segs", "samples")
        rows = []
        for c in self.configurations:
            row = [c.name, format(c.tau_s, ".6g")]
            if self.kind == "table":
                row.append(format(c.gain, ".6g"))
            else:
                acc = c.max_accel_mps2
                row += [format(c.vmax_mps, ".6g"), format(acc, ".4g") if acc else "n/a"]
            row += [str(c.n_segments), str(c.n_samples)]
            rows.append(tuple(row))
        derived = []
        for label, est, unit in (
            ("dead time", self.dead_time_s, "s"),
            ("inertia modifier", self.inertia_modifier, "s/Mkg"),
            ("mass (from tau)", self.mass_kg, "kg"),
            ("mass (from speed)", self.mass_kg_from_speed, "kg"),
        ):
            if self.kind == "table" and label != "dead time":
                continue
            derived.append((label, format(est, ".6g") if est else "n/a", unit))
        if self.fit is not None:
            lines.append(
                f"residual rms {self.fit.sigma:.4g} {self.units} over {self.fit.n_obs} values"
            )
            if self.fit.stderr_method != "jacobian":
                lines.append(f"standard errors: {_STDERR_WORDS.get(self.fit.stderr_method, '')}")
        counts: dict[str, int] = {}
        for s in self.segments:
            counts[s.status] = counts.get(s.status, 0) + 1
        lines.append(
            f"segments: {len(self.segments)} ("
            + ", ".join(f"{v} {k}" for k, v in counts.items())
            + ")"
        )
        for e in self.events:
            size = f" {e.size:.4g} {e.unit}" if math.isfinite(e.size) else ""
            span = f"t = {e.t_start_s:.6g} s" + (
                f" to {e.t_end_s:.6g} s" if e.t_end_s != e.t_start_s else ""
            )
            lines.append(f"event: {span}  {e.kind}{size}")
        tables = (
            Table(header, tuple(rows)),
            Table(("derived", "estimate", "unit"), tuple(derived)),
        )
        return Section(title, tuple(lines), tables if rows or derived else (), self.notes)

    def plot(self, kind: str = "fit"):
        """A figure of the fit, drawn off-screen (no pyplot).

        Parameters
        ----------
        kind : {"fit", "acf"}
            ``fit``: the data with the fitted model and the residuals; ``acf``: the
            residual autocorrelation with its per-lag 99 % bounds.

        Returns
        -------
        matplotlib.figure.Figure or None
            None when the entity was not fitted.

        Raises
        ------
        UsageError
            An unknown ``kind``.
        """
        from ident import report  # matplotlib lives in report

        figures = {"fit": report.fit_figure, "acf": report.acf_figure}
        if kind not in figures:
            raise UsageError(f"plot: kind must be one of {', '.join(figures)}, got {kind!r}")
        return figures[kind](self)

    def __repr__(self) -> str:
        if not self.configurations:
            why = self.notes[0] if self.notes else "not fitted"
            return f"<EntityResult {self.entity}: {why[:80]}>"
        c = self.hull or self.configurations[0]
        if self.kind == "table":
            gain = f"K {c.gain.short() if c.gain else 'n/a'}"
        else:
            gain = f"VMAX {c.vmax_mps.short() if c.vmax_mps else 'n/a'} m/s"
        extra = (
            f", {len(self.configurations)} configurations" if len(self.configurations) > 1 else ""
        )
        ok = sum(s.status in ("ok", "no_excitation") for s in self.segments)
        return (
            f"<EntityResult {self.entity}: tau {c.tau_s.short()} s, {gain}{extra}, "
            f"{ok}/{len(self.segments)} segments fitted>"
        )


def _frame(rows: list[dict]) -> pd.DataFrame:
    cols = ["file", "entity", "configuration"]
    if not rows:
        return pd.DataFrame(
            columns=["tau_s", "tau_s_stderr"],
            index=pd.MultiIndex.from_tuples([], names=cols),
        )
    return pd.DataFrame(rows).set_index(cols)


def _repr_lines(pairs: list[tuple[str, EntityResult]], head: str) -> str:
    lines = [head]
    for i, (path, e) in enumerate(pairs[:REPR_ENTITIES]):
        if path is not None and (i == 0 or pairs[i - 1][0] != path):
            lines.append(f"  {path}")
        lines.append(f"    {e!r}")
    if len(pairs) > REPR_ENTITIES:
        lines.append(f"    ... and {len(pairs) - REPR_ENTITIES} more entities")
    return "\n".join(lines)


@dataclass(frozen=True, slots=True, repr=False)
class FileResult:
    """Identification of every entity of one file.

    Attributes
    ----------
    path : str
    entities : tuple of EntityResult
    warnings : tuple of str
        What the reader reported (a cut file, skipped chunks).
    files : tuple of str
        The files of one recording joined into this result (rotated files, in time
        order; ``path`` is then their names joined by ``+``); empty for one file.
    """

    path: str
    entities: tuple[EntityResult, ...]
    warnings: tuple[str, ...] = ()
    files: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """JSON-safe dict."""
        d = {"path": self.path, "entities": [e.to_dict() for e in self.entities]}
        if self.files:
            d["files"] = list(self.files)
        if self.warnings:
            d["warnings"] = list(self.warnings)
        return d

    def to_frame(self) -> pd.DataFrame:
        """Estimates with standard errors, indexed by (file, entity, configuration)."""
        return _frame([r for e in self.entities for r in e.rows(self.path)])

    def _section(self) -> Section:
        return Section(
            f"file {self.path}",
            tuple(f"warning: {w}" for w in self.warnings),
            children=tuple(e._section() for e in self.entities),
        )

    def summary(self) -> Summary:
        """Every entity's summary."""
        return self._section().summary()

    def __repr__(self) -> str:
        pairs = [(self.path, e) for e in self.entities]
        return _repr_lines(pairs, f"<FileResult {self.path}: {len(self.entities)} entities>")


@dataclass(frozen=True, slots=True, repr=False)
class Identification:
    """Result of :func:`ident.identify` over one or more files.

    Attributes
    ----------
    files : tuple of FileResult

    Examples
    --------
    >>> r = ident.identify("logs/rifter_ab.mcap")          # doctest: +SKIP
    >>> r                                                  # doctest: +SKIP
    <Identification: 1 file, 1 entity>
      logs/rifter_ab.mcap
        <EntityResult rifter-1: tau 2.294±0.021 s, VMAX 441.0±0.8 m/s, ...>
    >>> r.to_frame().loc[("logs/rifter_ab.mcap", "rifter-1", "hull"), "tau_s"]  # doctest: +SKIP
    """

    files: tuple[FileResult, ...]

    def to_dict(self) -> dict:
        """JSON-safe dict."""
        return {"files": [f.to_dict() for f in self.files]}

    def entities(self) -> list[tuple[str, EntityResult]]:
        """``(path, entity result)`` for every entity of every file."""
        return [(f.path, e) for f in self.files for e in f.entities]

    def summary(self) -> Summary:
        """Every file's and entity's summary (prints as text, renders as HTML)."""
        return Section("", children=tuple(f._section() for f in self.files)).summary()

    def to_frame(self) -> pd.DataFrame:
        """One row per file, entity and configuration, every estimate with its error.

        Columns: ``tau_s``, ``vmax_mps``, ``max_accel_mps2``, ``gain``, ``dead_time_s``,
        ``inertia_modifier``, ``mass_kg``, ``mass_kg_from_speed`` each with a
        ``_stderr`` column, ``tau_s_upper_bound``, ``n_segments``, ``n_samples``,
        ``timing``. The index is (file, entity, configuration), the hull named
        ``"hull"``.
        """
        return _frame([r for f in self.files for e in f.entities for r in e.rows(f.path)])

    def plot(self, module: str | None = None):
        """The fleet's speed against maximum acceleration (the seed's Figure I-4).

        Returns
        -------
        matplotlib.figure.Figure or None
        """
        from ident.report import fleet_figure  # matplotlib lives in report

        return fleet_figure(self, module)

    def __str__(self) -> str:
        return str(self.summary())

    def __repr__(self) -> str:
        n_e = sum(len(f.entities) for f in self.files)
        head = (
            f"<Identification: {len(self.files)} file{'s' if len(self.files) != 1 else ''}, "
            f"{n_e} entit{'ies' if n_e != 1 else 'y'}>"
        )
        return _repr_lines(self.entities(), head)

    def _repr_html_(self) -> str:
        return self.summary()._repr_html_()
