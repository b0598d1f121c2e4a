"""validate: check an identification against the first-order model (SPEC section 6).

Every entity faces the same eight checks; each gives a :class:`Check` with a value, a
threshold and a verdict (``passed`` True, False, or None where the check does not
apply, with the reason in ``detail``):

``fit_percent``
    MATLAB's fit, ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``, overall (per segment in
    the detail) and the residual RMS in the data's units.
``whiteness``
    Ljung--Box ``Q = N (N + 2) sum_k r_k^2 / (N - k)`` over lags 1..25 of the residuals
    of each axis that moves, summed over the axes, against chi-square with
    ``25 * axes`` degrees of freedom.
``model_order``
    First order against second order (two time constants per configuration,
    :func:`ident.fit.fit_second_order`, which includes two lags in series) by BIC, AIC
    in the detail; a decisively better second order (``BIC_1 - BIC_2 > 10``) rejects
    the first-order model.
``symmetry``
    tau from accelerating intervals against tau from decelerating ones (a refit with
    separate time constants, z-test with their covariance), and tau from each moving
    axis alone (a refit per axis; one chi-square homogeneity test per configuration,
    reported as the equivalent two-sided z).
``module_mass_consistency``
    The two mass estimates of a propulsion-module segment -- from the time constants
    and from the terminal speeds -- agree, i.e. ``tau_mod / tau_base = (M + M_mod) / M``
    with ``M`` from the speeds.
``declared_attributes``
    Fitted tau, VMAX (every configuration), inertia modifier and mass against the
    ``/ship/attributes`` declaration and/or an expected catalogue entry.
``integration_scheme``
    On tick-based traces: the exact-exponential tick update against forward Euler,
    named ``exact``, ``euler`` or ``unknown``. On velocity samples at ticks both are
    geometric sequences (Euler with tau is exact with ``-dt / ln(1 - dt/tau)``), so
    the evidence is the positions where the log has them (the measured increments
    against ``u dt - (u - v)(1 - k) tau`` and ``v dt``), else the declared tau
    (``k = exp(-dt/tau)`` against ``1 - dt/tau``, against the fitted ``k``).
``align_time``
    ``ln 4 * tau`` and the whole-tick align time; where a segment starts from rest at
    full speed, the data must reach 75 % of VMAX where the fitted model does.

Thresholds and false alarms
---------------------------
An entity faces all the checks at once, and several checks make more than one
comparison, so each comparison's level is set so that good data fails *any* check at
most 2 % of the time (``benchmarks/false_alarms.py`` measures it over simulated
fleets). Every comparison of two estimates is a z-test on their standard errors,
``|a - b| / sqrt(se_a^2 + se_b^2 - 2 cov_ab)`` against :attr:`Thresholds.z_max`
(3.5: two-sided 4.7e-4 per comparison, about 0.5 % over the ~10 comparisons of a
typical entity), with a relative floor (:attr:`Thresholds.rel_floor`, 1e-6 of the
compared values) in the denominator so that noise-free data, whose standard errors
vanish, are not failed by float rounding. The whiteness test runs at level 0.2 %.
Measured over 2 x 200 simulated ships (seeds 0 and 1 of the benchmark: every seed
hull, exact ticks or a 2 Hz client, noise up to 3 % of VMAX, afterburner or
microwarpdrive): 1 of 200 each time, 0.5 %.
The BIC margin of 10 ("very strong evidence" on Kass and Raftery's scale) makes the
model-order test's false-alarm rate far below that: for nested models with ``q``
extra parameters it needs a likelihood-ratio statistic above ``10 + q ln N``.

The per-lag bounds ``±2.58 / sqrt(N)`` (:func:`residual_acf`) are for the
autocorrelation figure only: used as a pass/fail rule over 25 lags they would fail
22 % of good traces.

Examples
--------
>>> from ident.validate import load_thresholds, validate_identification  # doctest: +SKIP
>>> report = validate_identification(ident.identify("flight.mcap"))     # doctest: +SKIP
>>> print(report.summary()); report.passed                                # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from ident import model
from ident.derive import finite_or_none, propagate
from ident.errors import ConfigError
from ident.fit import Experiment, FitResult, fit_experiment
from ident.model import piecewise_response

__all__ = [
    "CHECK_NAMES",
    "Check",
    "EntityValidation",
    "FileValidation",
    "Thresholds",
    "ValidationReport",
    "fit_percent",
    "load_thresholds",
    "residual_acf",
    "validate_entity",
    "validate_identification",
]

#: The checks, in the order they are run and reported.
CHECK_NAMES = (
    "fit_percent",
    "whiteness",
    "model_order",
    "symmetry",
    "module_mass_consistency",
    "declared_attributes",
    "integration_scheme",
    "align_time",
)

#: Checks that only make sense for a ship (not for a first-order-plus-dead-time table).
_SHIP_ONLY = (
    "symmetry",
    "module_mass_consistency",
    "declared_attributes",
    "integration_scheme",
    "align_time",
)

#: A time constant is compared only where the data pin it to this relative precision
#: (the pipeline reports only a bound beyond it).
_TAU_IDENTIFIED = 0.3

#: Per-lag bound of the residual autocorrelation figure (99 %).
_ACF_BOUND_Z = 2.58


# --------------------------------------------------------------------------- thresholds


@dataclass(frozen=True, slots=True)
class Thresholds:
    """Pass/fail thresholds of the checks (set per run, or in ``[tool.ident.check]``).

    Parameters
    ----------
    fit_percent_min : float
        Lowest acceptable overall fit, % (default 50). For the true model the fit is
        ``100 (1 - sigma / std(y))``: it measures the signal-to-noise ratio as much as
        the model, so it is a floor for gross failures (a wrong model, a wrong timing,
        a trace that does not move) rather than the test of the model's form, which
        whiteness and model order are. 50 % passes any trace whose noise is below half
        the spread of the signal; the simulated fleet of the false-alarm benchmark
        (velocity noise up to 3 % of VMAX) fits at 90 % or better.
    whiteness_lags : int
        Number of lags of the Ljung--Box statistic (default 25, SPEC section 6).
    whiteness_alpha : float
        Level of the Ljung--Box test (default 0.002): white residuals fail it 0.2 %
        of the time.
    model_order_bic : float
        BIC margin by which a second-order model must beat the first-order one to
        reject it (default 10, "very strong" evidence).
    z_max : float
        Largest accepted |z| of any comparison of two estimates (default 3.5,
        two-sided 4.7e-4 per comparison).
    declared_rel_tol : float
        Relative difference from a declared or catalogue value that is accepted
        before the z-test counts (default 0.005: declared values are often rounded,
        e.g. an inertia modifier printed as 2.15). A value given with fewer digits is
        allowed half a unit of its last digit if that is more.
    scheme_tol : float
        Tolerance on the weight of the exact update, 1 exact and 0 Euler (default
        0.1): model errors of the velocity fit feed the position prediction, and the
        two schemes are a whole unit apart.
    rel_floor : float
        Relative floor of every standard error and of the residual noise (default
        1e-6 of the compared values or of the signal's spread): below it, data count
        as noise-free and differences as float rounding.
    """

    fit_percent_min: float = 50.0
    whiteness_lags: int = 25
    whiteness_alpha: float = 0.002
    model_order_bic: float = 10.0
    z_max: float = 3.5
    declared_rel_tol: float = 0.005
    scheme_tol: float = 0.1
    rel_floor: float = 1e-6

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            err = _threshold_error(f.name, value)
            if err:
                raise ConfigError(f"threshold {f.name}: {err}")

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def _threshold_error(name: str, value: Any) -> str | None:
    """Why ``value`` is not a valid value of threshold ``name`` (None when it is)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"expected a number, got {value!r}"
    if not math.isfinite(value):
        return f"expected a finite number, got {value!r}"
    if name == "whiteness_lags":
        if int(value) != value or value < 1:
            return f"expected a whole number >= 1, got {value!r}"
    elif name == "whiteness_alpha":
        if not 0.0 < value < 1.0:
            return f"expected a level in (0, 1), got {value!r}"
    elif name == "fit_percent_min":
        if value > 100.0:
            return f"expected at most 100 (%), got {value!r}"
    elif name in ("z_max", "model_order_bic"):
        if value <= 0:
            return f"expected a positive number, got {value!r}"
    elif value < 0:
        return f"expected a number >= 0, got {value!r}"
    return None


_FIELDS = {f.name: f for f in dataclasses.fields(Thresholds)}


def _coerce(name: str, value: Any, where: str) -> float | int:
    key = name.strip().replace("-", "_")
    if key not in _FIELDS:
        raise ConfigError(f"{where}: unknown threshold {name!r} (known: {', '.join(_FIELDS)})")
    if isinstance(value, str):
        text = value.strip()
        try:
            value = float(text)
        except ValueError:
            raise ConfigError(f"{where}: threshold {key} = {text!r} is not a number") from None
    err = _threshold_error(key, value)
    if err:
        raise ConfigError(f"{where}: threshold {key}: {err}")
    return int(value) if key == "whiteness_lags" else float(value)


def _toml_loads(text: str, where: str) -> dict:
    try:
        import tomllib as toml  # Python 3.11+
    except ModuleNotFoundError:  # pragma: no cover - Python 3.10
        try:
            import tomli as toml
        except ModuleNotFoundError:
            raise ConfigError(
                f"{where}: reading TOML on Python 3.10 needs the 'tomli' package "
                "(pip install tomli), or pass thresholds with --threshold NAME=VALUE"
            ) from None
    try:
        return toml.loads(text)
    except toml.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from exc


def _read_config(path: Path, *, explicit: bool) -> dict:
    where = os.fspath(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read the configuration: {exc}") from exc
    if not explicit and "ident" not in text:
        return {}  # a pyproject.toml without our table: no need to parse it
    data = _toml_loads(text, where)
    if "tool" in data or "project" in data or "build-system" in data:
        table = data.get("tool", {}).get("ident", {}).get("check")
        if table is None:
            if explicit:
                raise ConfigError(f"{where}: no [tool.ident.check] table")
            return {}
        where = f"{where} [tool.ident.check]"
    else:
        table = data
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: [tool.ident.check] must be a table")
    return {name.strip().replace("-", "_"): _coerce(name, v, where) for name, v in table.items()}


def load_thresholds(
    config: str | os.PathLike | None = None, overrides: Iterable[str] = ()
) -> Thresholds:
    """Thresholds from the defaults, a configuration file and ``NAME=VALUE`` overrides.

    Parameters
    ----------
    config : path, optional
        A TOML file: a ``pyproject.toml`` with a ``[tool.ident.check]`` table, or a
        plain file whose top-level keys are thresholds. Without it,
        ``./pyproject.toml`` is read when it exists and has that table.
    overrides : iterable of str
        ``NAME=VALUE`` pairs (``--threshold``), applied last; dashes in a name may
        stand for underscores.

    Returns
    -------
    Thresholds

    Raises
    ------
    ConfigError
        One line naming the file or option: an unknown threshold, a value that is not
        a number or is out of range, unreadable or invalid TOML.

    Examples
    --------
    >>> load_thresholds(overrides=["z_max=4", "fit-percent-min=80"]).z_max
    4.0
    """
    values: dict[str, float | int] = {}
    if config is not None:
        values.update(_read_config(Path(config), explicit=True))
    else:
        local = Path("pyproject.toml")
        if local.is_file():
            values.update(_read_config(local, explicit=False))
    for item in overrides:
        name, sep, raw = str(item).partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"--threshold {item!r}: expected NAME=VALUE")
        key = name.strip().replace("-", "_")
        values[key] = _coerce(name, raw, f"--threshold {item}")
    return Thresholds(**values)


# --------------------------------------------------------------------------- results


_num = finite_or_none


@dataclass(frozen=True, slots=True)
class Check:
    """One check of one entity.

    Attributes
    ----------
    name : str
        One of :data:`CHECK_NAMES`.
    value : float or None
        What was measured (the check's detail says in what units).
    threshold : float or None
        What it is compared with.
    passed : bool or None
        None where the check does not apply to this entity (``detail`` says why).
    detail : str
        One line: the numbers behind the verdict.
    data : Mapping
        Further numbers for reports (per segment, per axis); not in :meth:`to_dict`.
    """

    name: str
    value: float | None
    threshold: float | None
    passed: bool | None
    detail: str
    data: Mapping[str, Any] = field(default_factory=dict, compare=False)

    @property
    def verdict(self) -> str:
        return "n/a" if self.passed is None else ("pass" if self.passed else "FAIL")

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "value": _num(self.value),
            "threshold": _num(self.threshold),
            "passed": self.passed,
            "detail": self.detail,
        }


@dataclass(frozen=True, slots=True)
class EntityValidation:
    """The checks of one entity; ``passed`` unless a check failed (None does not fail)."""

    entity: str
    passed: bool
    checks: tuple[Check, ...]

    def check(self, name: str) -> Check:
        """The check called ``name``."""
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def to_dict(self) -> dict:
        return {
            "entity": self.entity,
            "passed": self.passed,
            "checks": [c.to_dict() for c in self.checks],
        }

    def summary(self) -> str:
        lines = [f"  entity {self.entity}: {'passed' if self.passed else 'FAILED'}"]
        for c in self.checks:
            value = "" if c.value is None or not math.isfinite(c.value) else f"{c.value:.4g}"
            thr = (
                ""
                if c.threshold is None or not math.isfinite(c.threshold)
                else f"{c.threshold:.4g}"
            )
            lines.append(f"    {c.name:<24} {value:>10} {thr:>10}  {c.verdict:<4}  {c.detail}")
        return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class FileValidation:
    """The validations of every entity of one file."""

    path: str
    entities: tuple[EntityValidation, ...]

    @property
    def passed(self) -> bool:
        return all(e.passed for e in self.entities)

    def to_dict(self) -> dict:
        return {"path": self.path, "entities": [e.to_dict() for e in self.entities]}


@dataclass(frozen=True, slots=True)
class ValidationReport:
    """Result of :func:`validate_identification`: per file, per entity, per check."""

    files: tuple[FileValidation, ...]
    thresholds: Thresholds = field(default_factory=Thresholds)

    @property
    def passed(self) -> bool:
        """True when no check of any entity failed."""
        return all(f.passed for f in self.files)

    def to_dict(self) -> dict:
        """``{"passed", "files": [{"path", "entities": [{"entity", "passed", "checks"}]}]}``."""
        return {"passed": self.passed, "files": [f.to_dict() for f in self.files]}

    def summary(self) -> str:
        """Per entity each check with value, threshold and verdict, then the verdict."""
        out = []
        n_ent = n_failed = n_checks = 0
        for f in self.files:
            out.append(f"file {f.path}")
            out.append(f"    {'check':<24} {'value':>10} {'threshold':>10}  verdict")
            for e in f.entities:
                out.append(e.summary())
                n_ent += 1
                n_failed += not e.passed
                n_checks += sum(c.passed is False for c in e.checks)
        if self.passed:
            out.append(f"ident check: passed ({n_ent} entities)")
        else:
            out.append(
                f"ident check: FAILED ({n_failed} of {n_ent} entities, {n_checks} failed check(s))"
            )
        return "\n".join(out)

    def __str__(self) -> str:
        return self.summary()

    def to_junit(self) -> str:
        """JUnit XML: a testsuite per file, a testcase per entity and check.

        ``classname`` is the entity, ``name`` the check; a failed check carries a
        ``<failure message=... type=...>`` and a check that does not apply a
        ``<skipped message=...>``, as GitHub Actions, GitLab and Jenkins read them.
        """
        root = ET.Element("testsuites", name="ident check")
        totals = [0, 0, 0]
        for f in self.files:
            suite = ET.SubElement(root, "testsuite", name=f.path)
            counts = [0, 0, 0]
            for e in f.entities:
                for c in e.checks:
                    case = ET.SubElement(
                        suite, "testcase", classname=e.entity, name=c.name, time="0"
                    )
                    counts[0] += 1
                    text = (
                        f"{c.name}: value {_fmt(c.value)}, threshold {_fmt(c.threshold)}: "
                        f"{c.detail}"
                    )
                    if c.passed is False:
                        counts[1] += 1
                        fail = ET.SubElement(
                            case, "failure", message=c.detail, type=f"ident.check.{c.name}"
                        )
                        fail.text = text
                    elif c.passed is None:
                        counts[2] += 1
                        ET.SubElement(case, "skipped", message=c.detail)
                    else:
                        ET.SubElement(case, "system-out").text = text
            _set_counts(suite, counts)
            totals = [a + b for a, b in zip(totals, counts, strict=True)]
        _set_counts(root, totals)
        ET.indent(root)
        # ASCII with character references: valid UTF-8 whatever encoding writes the file
        body = ET.tostring(root, encoding="us-ascii", xml_declaration=False).decode("ascii")
        return '<?xml version="1.0" encoding="UTF-8"?>\n' + body + "\n"


def _set_counts(elem: ET.Element, counts: Sequence[int]) -> None:
    elem.set("tests", str(counts[0]))
    elem.set("failures", str(counts[1]))
    elem.set("errors", "0")
    elem.set("skipped", str(counts[2]))
    elem.set("time", "0")


def _fmt(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.6g}"


# --------------------------------------------------------------------------- model helpers


def _stretch_response(
    ex: Experiment,
    fit: FitResult,
    s: int,
    t_eval: NDArray,
    *,
    want_x: bool = False,
    tau_sensitivity: bool = False,
) -> dict[str, NDArray]:
    """The fitted model of stretch ``s`` at times ``t_eval`` (sorted, from its start).

    Returns ``piecewise_response``'s dict: ``v`` (and ``x`` when asked, or when the
    experiment measures position), ``dv``/``dx`` the sensitivities to each time
    constant when asked. With an offset (a table) ``v`` includes it.
    """
    iv = np.flatnonzero(ex.interval_stretch == s)
    samples = np.flatnonzero(ex.sample_stretch == s)
    k = ex.k
    T = ex.change_times[iv].astype(float).copy()
    sg = ex.shift_group[iv]
    has = sg >= 0
    T[has] += fit.shift_s[sg[has]]
    T[0] = ex.t[samples[0]]
    T = np.maximum.accumulate(T)
    U = ex.w[iv] * fit.gain[ex.gain_group[iv]][:, None]
    tg = ex.tau_group[iv]
    pos = ex.measured == "position"
    x0 = None
    if ex.offset:
        free = getattr(ex, "free_initial", False)
        v0 = fit.initial[k * (1 + s) : k * (2 + s)] if free else np.zeros(k)
    elif pos:
        base = s * 2 * k
        v0 = fit.initial[base : base + k]
        x0 = fit.initial[base + k : base + 2 * k]
    else:
        v0 = fit.initial[s * k : (s + 1) * k]
    if want_x and x0 is None:
        x0 = np.zeros(k)
    sens = None
    if tau_sensitivity:
        dtau = np.zeros((iv.size, ex.n_tau))
        dtau[np.arange(iv.size), tg] = 1.0
        sens = {"tau": dtau}
    out = piecewise_response(t_eval, T, U, fit.tau_s[tg], v0, x0, sensitivities=sens)
    if ex.offset:
        out["v"] = out["v"] + fit.initial[None, :k]
    out["T"] = T
    out["U"] = U
    out["iv"] = iv
    return out


def _tau_information_se(ex: Experiment, fit: FitResult, sigma: float) -> NDArray:
    """Conditional standard error of each time constant, ``sigma / ||dyhat/dtau||``, s.

    A lower bound on the marginal one that does not depend on inverting the whole
    normal matrix: it guards against a pseudo-inverse that reports zero variance for
    a time constant the data do not inform.
    """
    info = np.zeros(ex.n_tau)
    key = "dx" if ex.measured == "position" else "dv"
    for s in range(ex.n_stretch):
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size == 0:
            continue
        out = _stretch_response(ex, fit, s, ex.t[samples], tau_sensitivity=True)
        d = out[key]
        ok = np.isfinite(ex.y[samples])
        d = np.where(ok[:, :, None], d, 0.0)
        info += np.einsum("nkp,nkp->p", d, d)
    with np.errstate(divide="ignore"):
        return np.where(info > 0, sigma / np.sqrt(info), np.inf)


def _column_mean(y: NDArray, ok: NDArray) -> NDArray:
    """Mean of each column over the ``ok`` entries (0 for a column without any)."""
    n = ok.sum(axis=0)
    return np.where(ok, y, 0.0).sum(axis=0) / np.maximum(n, 1)


def _scale(y: NDArray) -> float:
    """Spread of the data (RMS about the mean of each axis), for relative floors."""
    finite = np.isfinite(y)
    if not finite.any():
        return 1.0
    dev = np.where(finite, y - _column_mean(y, finite), 0.0)
    s = float(np.sqrt(np.sum(dev**2) / finite.sum()))
    if s == 0.0:
        s = float(np.sqrt(np.sum(np.where(finite, y, 0.0) ** 2) / finite.sum()))
    return s or 1.0


def _zstat(diff: float, se: float, floor: float) -> float:
    scale = math.hypot(se, floor)  # hypot: no overflow for huge values
    return abs(diff) / scale if scale > 0 else math.inf


def _sigma_eff(fit: FitResult, ex: Experiment, th: Thresholds) -> float:
    return max(float(fit.sigma), th.rel_floor * _scale(ex.y))


def _moving_axes(ex: Experiment, fit: FitResult, th: Thresholds) -> list[int]:
    """Axes along which the model moves by more than the noise."""
    sig = _sigma_eff(fit, ex, th)
    out = []
    for a in range(ex.k):
        col = fit.yhat[:, a]
        col = col[np.isfinite(col)]
        if col.size and np.ptp(col) > 3.0 * sig:
            out.append(a)
    return out


# --------------------------------------------------------------------------- checks


def fit_percent(y: ArrayLike, yhat: ArrayLike) -> float:
    """MATLAB's fit, %: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    Parameters
    ----------
    y, yhat : array_like, shape (n,) or (n, k)
        Measured and model output (the mean is taken per column; pairs with a NaN
        are left out).

    Returns
    -------
    float
        100 for a perfect fit, 0 for a model no better than the mean, negative for
        worse; NaN when ``y`` does not vary.

    Examples
    --------
    >>> fit_percent([0.0, 1.0, 2.0], [0.0, 1.0, 2.5])
    64.64466094067262
    """
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    if y.ndim == 1:
        y, yhat = y[:, None], yhat.reshape(-1, 1)
    ok = np.isfinite(y) & np.isfinite(yhat)
    if not ok.any():
        return math.nan
    mean = _column_mean(y, ok)
    den = math.sqrt(float(np.sum(np.where(ok, y - mean, 0.0) ** 2)))
    num = math.sqrt(float(np.sum(np.where(ok, y - yhat, 0.0) ** 2)))
    return 100.0 * (1.0 - num / den) if den > 0 else math.nan


def residual_acf(residuals: ArrayLike, nlags: int = 25) -> tuple[NDArray, NDArray, Any]:
    """Residual autocorrelation for the figure, with its per-lag 99 % bounds.

    Parameters
    ----------
    residuals : array_like, shape (n,) or (n, k)
        Residuals in time order (NaN values are dropped, per column).
    nlags : int
        Largest lag.

    Returns
    -------
    lags : ndarray of int, shape (nlags,)
        1 .. nlags.
    acf : ndarray, shape (nlags,) or (nlags, k)
        ``r(k) = R(k) / R(0)`` (NaN at lags the data cannot reach).
    bound : float or ndarray, shape (k,)
        ``2.58 / sqrt(N)``: the 99 % band of white noise at one lag. For the figure
        only: as a pass/fail rule over 25 lags it fails 22 % of white traces (the
        verdict is the Ljung--Box test of :func:`validate_entity`).
    """
    r = np.asarray(residuals, dtype=float)
    one = r.ndim == 1
    cols = r[:, None] if one else r
    lags = np.arange(1, nlags + 1)
    acf = np.full((nlags, cols.shape[1]), np.nan)
    bound = np.full(cols.shape[1], np.nan)
    for j in range(cols.shape[1]):
        e = cols[:, j]
        e = e[np.isfinite(e)]
        acf[:, j] = _acf(e, nlags)
        if e.size:
            bound[j] = _ACF_BOUND_Z / math.sqrt(e.size)
    if one:
        return lags, acf[:, 0], float(bound[0])
    return lags, acf, bound


def _acf(e: NDArray, nlags: int) -> NDArray:
    n = e.size
    out = np.full(nlags, np.nan)
    if n < 2:
        return out
    d = e - e.mean()
    r0 = float(d @ d)
    if r0 <= 0:
        return out
    for k in range(1, min(nlags, n - 1) + 1):
        out[k - 1] = float(d[:-k] @ d[k:]) / r0
    return out


def _ljung_box(e: NDArray, nlags: int) -> float:
    n = e.size
    r = _acf(e, nlags)
    k = np.arange(1, nlags + 1)
    return float(n * (n + 2) * np.sum(r**2 / (n - k)))


def _check_fit_percent(er, ex: Experiment, fit: FitResult, th: Thresholds) -> Check:
    y, r = ex.y, fit.residuals
    ok = np.isfinite(y) & np.isfinite(r)
    rms = math.sqrt(float(np.sum(np.where(ok, r, 0.0) ** 2)) / max(int(ok.sum()), 1))
    units = f" {er.units}" if getattr(er, "units", "") else ""
    pct = fit_percent(y, y - r)
    if not math.isfinite(pct):
        return Check(
            "fit_percent",
            None,
            th.fit_percent_min,
            False,
            f"the output never changes: nothing to fit (residual RMS {rms:.4g}{units})",
        )
    per_seg = []
    sample_seg = getattr(er, "sample_segment", None)
    if sample_seg is not None and len(sample_seg) == y.shape[0]:
        for j in np.unique(sample_seg[sample_seg >= 0]):
            idx = np.flatnonzero(sample_seg == j)
            oks = ok[idx]
            if oks.sum() < 3:
                continue
            seg_pct = fit_percent(y[idx], y[idx] - r[idx])
            seg_rms = math.sqrt(float(np.sum(np.where(oks, r[idx], 0.0) ** 2)) / oks.sum())
            per_seg.append(
                (int(j), float(ex.t[idx[0]]), seg_pct if math.isfinite(seg_pct) else None, seg_rms)
            )
    passed = pct >= th.fit_percent_min and bool(fit.success)
    detail = f"fit {pct:.2f} % overall, residual RMS {rms:.4g}{units}"
    if not fit.success:
        detail += f"; the fit did not converge ({fit.message})"
    if per_seg:
        shown = ", ".join(
            f"t={t0:.4g}s " + (f"{p:.1f}" if p is not None else "flat")
            for _, t0, p, _ in per_seg[:12]
        )
        more = f" and {len(per_seg) - 12} more" if len(per_seg) > 12 else ""
        detail += f"; per segment: {shown}{more}"
    return Check(
        "fit_percent",
        pct,
        th.fit_percent_min,
        passed,
        detail,
        {
            "residual_rms": rms,
            "segments": tuple(
                {"segment": j, "t_start_s": t0, "fit_percent": p, "residual_rms": rr}
                for j, t0, p, rr in per_seg
            ),
        },
    )


def _check_whiteness(er, ex: Experiment, fit: FitResult, th: Thresholds) -> Check:
    name = "whiteness"
    sig = float(fit.sigma)
    floor = th.rel_floor * _scale(ex.y)
    if sig <= floor:
        return Check(name, 0.0, None, True, f"noise-free: residual RMS {sig:.3g} below the floor")
    axes = _moving_axes(ex, fit, th) or list(range(ex.k))
    q_total, dof, parts, n_min = 0.0, 0, [], None
    lags = th.whiteness_lags
    for a in axes:
        for s in range(ex.n_stretch):
            e = fit.residuals[ex.sample_stretch == s, a]
            e = e[np.isfinite(e)]
            if e.size < 2 * lags + 5:
                continue
            q = _ljung_box(e, lags)
            q_total += q
            dof += lags
            parts.append((a, q, e.size))
            n_min = e.size if n_min is None else min(n_min, e.size)
    if dof == 0:
        return Check(
            name, None, None, None, f"too few residuals for {lags} lags (need {2 * lags + 5})"
        )
    crit = float(stats.chi2.isf(th.whiteness_alpha, dof))
    p = float(stats.chi2.sf(q_total, dof))
    axis_names = "xyz" if ex.k == 3 else [str(i) for i in range(ex.k)]
    each = ", ".join(f"{axis_names[a]} {q:.1f}" for a, q, _ in parts)
    detail = (
        f"Ljung-Box Q = {q_total:.1f} over lags 1..{lags} on {len(parts)} axis series "
        f"({each}); chi2({dof}) p = {p:.3g}, level {th.whiteness_alpha:g}"
    )
    passed = q_total <= crit
    if not passed:
        detail += ": residuals are correlated (the model misses structure in the data)"
    return Check(name, q_total, crit, passed, detail, {"p_value": p, "dof": dof})


def _second_order_fit(ex: Experiment, first: FitResult) -> FitResult | str:
    from ident import fit as fit_module

    fso = getattr(fit_module, "fit_second_order", None)
    if fso is None:
        return "second-order fit not available"
    if ex.measured != "velocity":
        return f"second-order fit needs a velocity-like output ({ex.measured} measured)"
    return fso(ex, first)


def _check_model_order(er, ex: Experiment, fit: FitResult, th: Thresholds) -> Check:
    name = "model_order"
    floor = th.rel_floor * _scale(ex.y)
    if fit.sigma <= floor:
        return Check(
            name,
            0.0,
            th.model_order_bic,
            True,
            "noise-free: the first-order model fits to within float precision",
        )
    second = _second_order_fit(ex, fit)
    if isinstance(second, str):
        return Check(name, None, th.model_order_bic, None, second)
    if not np.isfinite(second.sse):
        return Check(name, None, th.model_order_bic, None, "second-order fit failed")
    n = fit.n_obs
    sse_floor = n * floor**2

    def crit(f: FitResult, penalty: float) -> float:
        return n * math.log(max(f.sse, sse_floor, 1e-300) / n) + f.n_params * penalty

    bic1, bic2 = crit(fit, math.log(n)), crit(second, math.log(n))
    aic1, aic2 = crit(fit, 2.0), crit(second, 2.0)
    d_bic, d_aic = bic1 - bic2, aic1 - aic2
    passed = d_bic <= th.model_order_bic
    taus = ", ".join(f"{t:.4g}" for t in np.asarray(second.tau_s))
    detail = (
        f"BIC(1st) - BIC(2nd) = {d_bic:.2f}, AIC difference {d_aic:.2f} "
        f"(second order: tau {taus} s, {second.n_params} vs {fit.n_params} parameters)"
    )
    if not second.success:
        detail += f"; second-order fit did not converge ({second.message})"
    detail += (
        ": second order is decisively better, first order rejected"
        if not passed
        else ": first order suffices"
    )
    return Check(name, d_bic, th.model_order_bic, passed, detail, {"delta_aic": d_aic})


def _interval_directions(ex: Experiment, fit: FitResult) -> NDArray:
    """+1 for intervals where speed rises toward the command, -1 where it falls."""
    out = np.zeros(ex.change_times.size, dtype=int)
    for s in range(ex.n_stretch):
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size == 0:
            continue
        iv = np.flatnonzero(ex.interval_stretch == s)
        first = _stretch_response(ex, fit, s, ex.t[samples[:1]])
        T = first["T"]
        t_eval = np.maximum(T, ex.t[samples[0]])
        out_T = _stretch_response(ex, fit, s, t_eval, want_x=False)
        speed0 = np.linalg.norm(out_T["v"], axis=1)
        speed_u = np.linalg.norm(out_T["U"], axis=1)
        out[iv] = np.where(speed_u >= speed0, 1, -1)
    return out


def _relabel(groups: NDArray) -> tuple[NDArray, list]:
    keys = list(dict.fromkeys(map(tuple, groups)))
    index = {k: i for i, k in enumerate(keys)}
    return np.array([index[tuple(g)] for g in groups], dtype=int), keys


def _identified(tau: float, se_cov: float, se_info: float) -> tuple[bool, float]:
    se = max(se_cov if math.isfinite(se_cov) else math.inf, se_info)
    ok = math.isfinite(tau) and tau > 0 and math.isfinite(se) and se < _TAU_IDENTIFIED * tau
    return ok, se


def _check_symmetry(er, ex: Experiment, fit: FitResult, th: Thresholds) -> Check:
    name = "symmetry"
    labels = _config_labels(er, ex)
    comparisons: list[tuple[str, float, float, float]] = []  # label, a, b, z
    parts: list[str] = []

    # accelerating against decelerating intervals, per configuration
    direction = _interval_directions(ex, fit)
    new, keys = _relabel(np.column_stack([ex.tau_group, direction]))
    if len(keys) > ex.n_tau:
        ex2 = dataclasses.replace(ex, tau_group=new)
        f2 = fit_experiment(ex2)
        sig = _sigma_eff(f2, ex2, th)
        se_info = _tau_information_se(ex2, f2, sig)
        se_cov = np.sqrt(np.clip(np.diag(f2.cov_array)[: ex2.n_tau], 0, None))
        by_cfg: dict[int, dict[int, int]] = {}
        for i, (g, d) in enumerate(keys):
            by_cfg.setdefault(int(g), {})[int(d)] = i
        for g, dd in by_cfg.items():
            if 1 not in dd or -1 not in dd:
                continue
            ia, idd = dd[1], dd[-1]
            ta, td = float(f2.tau_s[ia]), float(f2.tau_s[idd])
            ok_a, se_a = _identified(ta, se_cov[ia], se_info[ia])
            ok_d, se_d = _identified(td, se_cov[idd], se_info[idd])
            if not (ok_a and ok_d):
                continue
            var = se_a**2 + se_d**2 - 2.0 * float(f2.cov_array[ia, idd])
            var = max(var, 0.25 * (se_a**2 + se_d**2))
            z = _zstat(ta - td, math.sqrt(var), th.rel_floor * max(ta, td))
            comparisons.append((f"{labels.get(g, g)} accel/decel", ta, td, z))
            parts.append(
                f"{labels.get(g, g)}: accelerating {ta:.4g} ± {se_a:.2g} s, "
                f"decelerating {td:.4g} ± {se_d:.2g} s (z = {z:.2f})"
            )

    # each axis alone
    axes = _moving_axes(ex, fit, th) if ex.k > 1 else []
    if len(axes) > 1:
        per_axis: dict[int, list[tuple[int, float, float]]] = {}
        for a in axes:
            exa = dataclasses.replace(ex, y=ex.y[:, [a]], w=ex.w[:, [a]])
            fa = fit_experiment(exa)
            sig = _sigma_eff(fa, exa, th)
            se_info = _tau_information_se(exa, fa, sig)
            se_cov = np.sqrt(np.clip(np.diag(fa.cov_array)[: exa.n_tau], 0, None))
            for g in range(exa.n_tau):
                if not np.any(exa.tau_group == g):
                    continue
                t_g = float(fa.tau_s[g])
                ok, se = _identified(t_g, se_cov[g], se_info[g])
                if ok:
                    per_axis.setdefault(g, []).append((a, t_g, se))
        axis_names = "xyz"
        for g, lst in per_axis.items():
            if len(lst) < 2:
                continue
            parts.append(
                f"{labels.get(g, g)} per axis: "
                + ", ".join(f"{axis_names[a]} {t:.4g} ± {se:.2g} s" for a, t, se in lst)
            )
            # homogeneity of the axes' estimates: one chi-square test per configuration
            taus = np.array([t for _, t, _ in lst])
            var = np.array([se**2 + (th.rel_floor * t) ** 2 for _, t, se in lst])
            mean = float(np.sum(taus / var) / np.sum(1.0 / var))
            q = float(np.sum((taus - mean) ** 2 / var))
            p = float(stats.chi2.sf(q, len(lst) - 1))
            z = float(stats.norm.isf(p / 2.0)) if p > 0 else math.inf
            lo, hi = int(np.argmin(taus)), int(np.argmax(taus))
            pair = f"{axis_names[lst[hi][0]]}/{axis_names[lst[lo][0]]}"
            comparisons.append((f"{labels.get(g, g)} {pair}", taus[hi], taus[lo], z))
            parts[-1] += f" (chi2({len(lst) - 1}) = {q:.2f}, p = {p:.2g}, z = {z:.2f})"
    if not comparisons:
        return Check(
            name,
            None,
            th.z_max,
            None,
            "nothing to compare: no configuration has both accelerating and decelerating "
            "steps, or more than one moving axis, that pin tau",
        )
    worst = max(comparisons, key=lambda c: c[3])
    passed = worst[3] <= th.z_max
    detail = "; ".join(parts)
    if not passed:
        detail = f"tau differs ({worst[0]}: {worst[1]:.4g} vs {worst[2]:.4g} s): " + detail
    return Check(name, worst[3], th.z_max, passed, detail)


def _config_labels(er, ex: Experiment) -> dict[int, str]:
    """Tau-group index -> configuration label ("hull" or the module names)."""
    out: dict[int, str] = {}
    for c in getattr(er, "configurations", ()) or ():
        g = _config_group(er, ex, c)
        if g is not None:
            out[g] = ", ".join(c.modules) or "hull"
    return out


def _config_group(er, ex: Experiment, c) -> int | None:
    """The fit's parameter group of a ConfigurationResult."""
    g = getattr(c, "group", None)
    if g is not None:
        return int(g)
    fit = er.fit
    if fit is None:
        return None
    if not c.modules and np.any(ex.tau_group == 0):
        return 0
    vm = c.vmax_mps.value if c.vmax_mps is not None else None
    for g in range(ex.n_gain):
        if vm is not None and float(fit.gain[g]) == vm:
            return g
    tv = c.tau_s.value
    for g in range(ex.n_tau):
        if tv is not None and float(fit.tau_s[g]) == tv:
            return g
    return None


def _check_module_mass(er, ex: Experiment, fit: FitResult, th: Thresholds) -> Check:
    name = "module_mass_consistency"
    configs = list(getattr(er, "configurations", ()) or ())
    hull = next((c for c in configs if not c.modules), None)
    mods = [
        c
        for c in configs
        if len(c.modules) == 1 and c.mass_addition_kg > 0 and c.thrust_n > 0 and c.speed_factor > 0
    ]
    if hull is None or not mods:
        return Check(name, None, th.z_max, None, "no propulsion-module segment (with the hull's)")
    gb = _config_group(er, ex, hull)
    parts, zs = [], []
    n_tau = ex.n_tau
    for c in mods:
        gm = _config_group(er, ex, c)
        if gb is None or gm is None:
            continue
        idx = [gb, gm, n_tau + gb, n_tau + gm]
        x = np.array([fit.tau_s[gb], fit.tau_s[gm], fit.gain[gb], fit.gain[gm]], dtype=float)
        cov = fit.cov_array[np.ix_(idx, idx)]
        m_mod, g, force = c.mass_addition_kg, c.speed_factor, c.thrust_n
        if not np.all(np.isfinite(x)) or x[0] <= 0 or x[2] <= 0:
            continue

        def q_tau(p):  # M_mod / M from the time constants: tau_mod / tau_base - 1
            return p[1] / p[0] - 1.0

        def q_speed(p, m_mod=m_mod, g=g, force=force):  # M_mod / M from the speeds
            s = p[3] / p[2] - 1.0
            return m_mod * s / (g * force - m_mod * s)

        diff, se = propagate(lambda p: q_tau(p) - q_speed(p), x, cov)
        qt, qs = q_tau(x), q_speed(x)
        z = _zstat(diff, se, th.rel_floor * max(abs(qt), abs(qs), 1e-12))
        if not math.isfinite(z):
            continue
        zs.append(z)
        label = c.modules[0]
        mt = er.mass_kg
        ms = er.mass_kg_from_speed
        m_tau = m_mod / qt if qt > 0 else math.inf
        m_speed = m_mod / qs if qs > 0 else math.inf
        _, se_ratio = propagate(lambda p: p[1] / p[0], x, cov)
        _, se_pred = propagate(lambda p: 1.0 + q_speed(p), x, cov)
        txt = (
            f"{label}: M from taus {m_tau:.5g} kg, from speeds {m_speed:.5g} kg; "
            f"tau_mod/tau_base {x[1] / x[0]:.5g} ± {se_ratio:.2g} against "
            f"(M + M_mod)/M {1.0 + qs:.5g} ± {se_pred:.2g} (z = {z:.2f})"
        )
        if mt is not None and ms is not None and mt.value is not None and ms.value is not None:
            txt += f" [derive: {mt.value:.5g} ± {mt.stderr or 0:.2g} and {ms.value:.5g} ± {ms.stderr or 0:.2g} kg]"
        parts.append(txt)
    if not zs:
        return Check(name, None, th.z_max, None, "module configuration not identified in the fit")
    worst = max(zs)
    passed = worst <= th.z_max
    detail = "; ".join(parts)
    if not passed:
        detail = "the two mass estimates disagree: " + detail
    return Check(name, worst, th.z_max, passed, detail)


def _rounding_tol(value: float) -> float:
    """Relative half-unit of the last decimal of a value's shortest representation.

    ``2.15`` may stand for anything in [2.145, 2.155): 0.23 %. Whole numbers count
    to the unit (their trailing zeros are ambiguous; :attr:`Thresholds.declared_rel_tol`
    covers a mass rounded to thousands of kg).
    """
    if not (value and math.isfinite(value)):
        return 0.0
    text = repr(float(abs(value))).lower()
    mant, _, exp = text.partition("e")
    decimals = len(mant.partition(".")[2].rstrip("0")) - (int(exp) if exp else 0)
    unit = 10.0 ** (-max(decimals, 0))
    return 0.5 * unit / abs(value)


def _expected_sources(er, expected_ship) -> tuple[list[tuple[str, dict]], list[str]]:
    """(label, {mass_kg, inertia_modifier, max_velocity_mps}) to compare with, and notes.

    A declared value that is not a positive finite number is left out, with a note.
    """
    out, notes = [], []
    attrs = dict(getattr(er, "attributes", {}) or {})
    declared = {}
    for k in ("mass_kg", "inertia_modifier", "max_velocity_mps"):
        v = attrs.get(k)
        if v is None:
            continue
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0:
            declared[k] = float(v)
        else:
            notes.append(f"declared {k} {v!r} is not a positive number: ignored")
    if declared:
        out.append(("declared", declared))
    if expected_ship is not None:
        out.append(
            (
                f"catalogue {expected_ship.name}",
                {
                    "mass_kg": expected_ship.mass_kg,
                    "inertia_modifier": expected_ship.inertia_modifier,
                    "max_velocity_mps": expected_ship.max_velocity_mps,
                },
            )
        )
    return out, notes


def _check_declared(
    er, ex, fit, th: Thresholds, expected_ship, catalogue_miss: str | None
) -> Check:
    name = "declared_attributes"
    if catalogue_miss:
        return Check(name, None, th.z_max, False, catalogue_miss)
    sources, bad_values = _expected_sources(er, expected_ship)
    if sources and getattr(er, "timing", "") == "blind":
        return Check(
            name,
            None,
            th.z_max,
            None,
            "no command topic: which segments are full-speed hull ones is unknown, so the "
            "fitted values cannot be set against the declaration",
        )
    if not sources:
        why = "; ".join(bad_values) or "no declared attributes (/ship/attributes)"
        return Check(name, None, th.z_max, None, why)
    rows: list[tuple[str, float, float, float, float, float]] = []  # label, fit, se, decl, tol, z
    notes: list[str] = list(bad_values)

    def compare(label: str, est_value, est_se, decl: float, tol_rel: float) -> None:
        if est_value is None or not math.isfinite(est_value):
            notes.append(f"{label}: not identified")
            return
        se = est_se if est_se is not None and math.isfinite(est_se) else math.inf
        if not math.isfinite(decl):
            rows.append((label, float(est_value), se, decl, math.inf, math.inf))
            return
        tol = max(th.declared_rel_tol, tol_rel) * abs(decl)
        excess = max(abs(est_value - decl) - tol, 0.0)
        z = _zstat(excess, se, th.rel_floor * abs(decl)) if excess > 0 else 0.0
        rows.append((label, float(est_value), se, decl, tol, z))

    configs = list(getattr(er, "configurations", ()) or ())
    mass_from_data = er.mass_kg is not None and er.mass_kg.value is not None
    for src, vals in sources:
        m, i_mod, vmax = (vals.get(k) for k in ("mass_kg", "inertia_modifier", "max_velocity_mps"))
        for c in configs:
            lab = ", ".join(c.modules) or "hull"
            m_mod = c.mass_addition_kg if c.modules else 0.0
            if m is not None and i_mod is not None:
                tau_decl = model.tau_from_inertia(i_mod, m + m_mod)
                compare(
                    f"{src} tau ({lab})",
                    c.tau_s.value,
                    c.tau_s.stderr,
                    tau_decl,
                    _rounding_tol(i_mod) + _rounding_tol(m),
                )
            if vmax is not None and c.vmax_mps is not None:
                if not c.modules:
                    v_decl, tol = vmax, _rounding_tol(vmax)
                elif m is not None and len(c.modules) == 1 and c.thrust_n > 0:
                    v_decl = model.propulsion_vmax(vmax, c.speed_factor, c.thrust_n, m, m_mod)
                    tol = _rounding_tol(vmax) + _rounding_tol(m)
                else:
                    continue
                compare(f"{src} VMAX ({lab})", c.vmax_mps.value, c.vmax_mps.stderr, v_decl, tol)
        # inertia and mass: only where the data give the mass themselves
        declared_mass_used = (
            mass_from_data
            and er.mass_kg.stderr == 0.0
            and er.mass_kg.value == sources[0][1].get("mass_kg")
        )
        if mass_from_data and not declared_mass_used:
            if m is not None:
                compare(f"{src} mass", er.mass_kg.value, er.mass_kg.stderr, m, _rounding_tol(m))
            if i_mod is not None and er.inertia_modifier is not None:
                compare(
                    f"{src} inertia modifier",
                    er.inertia_modifier.value,
                    er.inertia_modifier.stderr,
                    i_mod,
                    _rounding_tol(i_mod),
                )
        elif src == sources[0][0]:
            notes.append("mass and inertia not identified from the log (tau gives only I * M)")
    if not rows:
        return Check(name, None, th.z_max, None, "; ".join(notes) or "nothing to compare")
    worst = max(rows, key=lambda r: r[5])
    passed = worst[5] <= th.z_max
    shown = [f"{lab} {v:.5g} ± {se:.2g} vs {d:.5g} (z = {z:.2f})" for lab, v, se, d, _, z in rows]
    detail = "; ".join(shown + notes)
    if not passed:
        bad = [r for r in rows if r[5] > th.z_max]
        detail = (
            "fitted values disagree with the declaration: "
            + ", ".join(f"{r[0]} {r[1]:.5g} vs {r[3]:.5g}" for r in bad)
            + "; "
            + detail
        )
    return Check(name, worst[5], th.z_max, passed, detail)


def _positions_for(er, ex: Experiment, states) -> NDArray | None:
    """Measured positions at the experiment's sample times, shape (n, 3), or None."""
    if ex.measured == "position":
        return ex.y
    if states is None:
        states = getattr(er, "states", None)
    if states is None:
        return None
    try:
        t = np.asarray(states["t_s"], dtype=float)
        xyz = np.column_stack([np.asarray(states[c], dtype=float) for c in ("x", "y", "z")])
    except (KeyError, TypeError, ValueError):
        return None
    order = np.argsort(t, kind="stable")
    t, xyz = t[order], xyz[order]
    idx = np.searchsorted(t, ex.t)
    idx = np.clip(idx, 0, max(t.size - 1, 0))
    if t.size == 0:
        return None
    match = np.abs(t[idx] - ex.t) <= 1e-9 * np.maximum(1.0, np.abs(ex.t))
    out = np.full((ex.t.size, 3), np.nan)
    out[match] = xyz[idx[match]]
    if np.isfinite(out).all(axis=1).sum() < 5:
        return None
    return out[:, : ex.k] if ex.k <= 3 else None


def _scheme_from_positions(
    ex: Experiment, fit: FitResult, xm: NDArray, tick: float
) -> tuple[float, float, int] | None:
    """Weight ``a`` of the exact update in the position increments, its s.e., and N.

    Each measured increment between consecutive samples is regressed as
    ``dx = dx_euler + a (dx_exact - dx_euler)``: ``dx_exact`` from the fitted model's
    continuous position (what the exact update gives at ticks), ``dx_euler`` from
    ``x[n+1] = x[n] + v[n] dt`` on the fitted tick velocities (linear between ticks).
    Position noise makes the increments MA(1); the variance of ``a`` accounts for it.
    """
    ys, ds = [], []
    for s in range(ex.n_stretch):
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size < 3:
            continue
        t = ex.t[samples]
        first = _stretch_response(ex, fit, s, t[:1])
        T = first["T"]
        phase = float(np.median(np.mod(T[1:], tick))) if T.size > 1 else float(t[0] % tick)
        k0 = math.ceil((t[0] - phase) / tick - 1e-9)
        k1 = math.floor((t[-1] - phase) / tick + 1e-9)
        if k1 - k0 < 2:
            continue
        ticks = phase + tick * np.arange(k0, k1 + 1)
        allt = np.union1d(t, ticks)
        out = _stretch_response(ex, fit, s, allt, want_x=True)
        v_all, x_all = out["v"], out["x"]
        at_tick = np.searchsorted(allt, ticks)
        at_samp = np.searchsorted(allt, t)
        v_tick = v_all[at_tick]
        x_e = np.vstack([np.zeros((1, ex.k)), np.cumsum(v_tick[:-1] * tick, axis=0)])
        x_e = x_e + x_all[at_tick[0]]
        use = t >= ticks[0] - 1e-12
        use &= t <= ticks[-1] + 1e-12
        x_euler = np.column_stack([np.interp(t, ticks, x_e[:, a]) for a in range(ex.k)])
        x_exact = x_all[at_samp]
        meas = xm[samples]
        ok = use[:, None] & np.isfinite(meas)
        dm = np.diff(meas, axis=0)
        de = np.diff(x_euler, axis=0)
        dd = np.diff(x_exact, axis=0) - de
        okd = ok[1:] & ok[:-1]
        ys.append(np.where(okd, dm - de, np.nan))
        ds.append(np.where(okd, dd, np.nan))
    if not ys:
        return None
    y = np.vstack(ys)
    d = np.vstack(ds)
    good = np.isfinite(y) & np.isfinite(d)
    y0, d0 = np.where(good, y, 0.0), np.where(good, d, 0.0)
    sdd = float(np.sum(d0**2))
    if sdd <= 0:
        return None
    a = float(np.sum(d0 * y0)) / sdd
    r = np.where(good, y0 - a * d0, 0.0)
    # HAC variance with the MA(1) lag (position noise differenced), clipped at a floor
    v0 = float(np.sum((d0 * r) ** 2))
    v1 = float(np.sum(d0[1:] * r[1:] * d0[:-1] * r[:-1]))
    var = max(v0 + 2.0 * v1, 0.25 * v0)
    return a, math.sqrt(var) / sdd, int(good.sum())


def _check_scheme(er, ex, fit, th: Thresholds, expected_ship, states) -> Check:
    name = "integration_scheme"
    timing = getattr(er, "timing", "")
    tick = getattr(er, "tick_s", None)
    if timing != "tick" or not tick:
        return Check(
            name, None, th.z_max, None, f"not a tick-based trace (timing: {timing or 'n/a'})"
        )
    parts: list[str] = []
    verdicts: list[tuple[str, float]] = []  # scheme, z of the exact hypothesis

    xm = _positions_for(er, ex, states)
    if xm is not None:
        res = _scheme_from_positions(ex, fit, xm, float(tick))
        if res is not None:
            a, se, n = res
            se_eff = math.sqrt(se**2 + th.rel_floor**2)
            z_exact = max(abs(a - 1.0) - th.scheme_tol, 0.0) / se_eff
            z_euler = max(abs(a) - th.scheme_tol, 0.0) / se_eff
            scheme = _name_scheme(z_exact, z_euler, th.z_max)
            parts.append(
                f"positions: exact-update weight {a:.4f} ± {se:.2g} over {n} increments "
                f"(1 = exact, 0 = Euler) -> {scheme}"
            )
            verdicts.append((scheme, z_exact))
    if not verdicts:
        tau_ref = _reference_tau(er, expected_ship)
        hull = next((c for c in er.configurations if not c.modules), None)
        if tau_ref is not None and hull is not None and hull.tau_s.value is not None:
            tau_ref, src, tol_rel = tau_ref
            dt = float(tick)
            tau, se_tau = hull.tau_s.value, hull.tau_s.stderr or 0.0
            k_fit = math.exp(-dt / tau)
            se_k = k_fit * dt / tau**2 * se_tau
            k_exact = math.exp(-dt / tau_ref)
            k_euler = 1.0 - dt / tau_ref
            tol_k = k_exact * dt / tau_ref * max(th.declared_rel_tol, tol_rel)
            floor = th.rel_floor * k_exact
            z_exact = _zstat(max(abs(k_fit - k_exact) - tol_k, 0.0), se_k, floor)
            z_euler = _zstat(max(abs(k_fit - k_euler) - tol_k, 0.0), se_k, floor)
            scheme = _name_scheme(z_exact, z_euler, th.z_max)
            parts.append(
                f"per-tick factor {k_fit:.4f} ± {se_k:.2g} against {src} tau {tau_ref:.4g} s: "
                f"exact {k_exact:.4f}, Euler {k_euler:.4f} -> {scheme}"
            )
            if scheme == "unknown":
                scheme = "undetermined"
                parts.append(
                    "the fitted tau matches neither update with that tau "
                    "(see declared_attributes): positions are needed to name the scheme"
                )
            verdicts.append((scheme, z_exact))
    if not verdicts:
        return Check(
            name,
            None,
            th.z_max,
            None,
            "velocity-only tick samples without a declared tau: exact and Euler updates "
            "both give geometric sequences (positions or the declared attributes tell "
            "them apart)",
        )
    scheme, z = verdicts[0]
    if scheme == "undetermined":
        return Check(name, z, th.z_max, None, "scheme undetermined; " + "; ".join(parts))
    passed = scheme == "exact"
    head = {
        "exact": "exact exponential update",
        "euler": "Euler update detected (a biased per-tick step, not the exact solution)",
        "unknown": "unknown update: neither the exact nor the Euler step",
    }[scheme]
    return Check(name, z, th.z_max, passed, f"{head}; " + "; ".join(parts), {"scheme": scheme})


def _name_scheme(z_exact: float, z_euler: float, z_max: float) -> str:
    exact_ok, euler_ok = z_exact <= z_max, z_euler <= z_max
    if exact_ok and euler_ok:
        return "undetermined"
    if exact_ok:
        return "exact"
    if euler_ok:
        return "euler"
    return "unknown"


def _reference_tau(er, expected_ship) -> tuple[float, str, float] | None:
    attrs = dict(getattr(er, "attributes", {}) or {})
    m, i_mod = attrs.get("mass_kg"), attrs.get("inertia_modifier")
    if all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0
        for x in (m, i_mod)
    ):
        return model.tau_from_inertia(i_mod, m), "declared", _rounding_tol(i_mod) + _rounding_tol(m)
    if expected_ship is not None:
        s = expected_ship
        return (
            s.tau_s,
            f"catalogue {s.name}",
            _rounding_tol(s.inertia_modifier) + _rounding_tol(s.mass_kg),
        )
    return None


def _check_align(er, ex: Experiment, fit: FitResult, th: Thresholds, expected_ship) -> Check:
    name = "align_time"
    if getattr(er, "timing", "") == "blind":
        return Check(name, None, None, None, "no command topic: full-speed segments unknown")
    if ex.measured == "position":
        return Check(name, None, None, None, "position-only trace: speed is not measured")
    tick = getattr(er, "tick_s", None) if getattr(er, "timing", "") == "tick" else None
    sig = _sigma_eff(fit, ex, th)
    results = []
    for s in range(ex.n_stretch):
        samples = np.flatnonzero(ex.sample_stretch == s)
        if samples.size < 3:
            continue
        t = ex.t[samples]
        out = _stretch_response(ex, fit, s, t)
        T, U, iv = out["T"], out["U"], out["iv"]
        start = _stretch_response(ex, fit, s, np.maximum(T, t[0]))["v"]
        speed_model = np.linalg.norm(out["v"], axis=1)
        speed_meas = np.linalg.norm(ex.y[samples], axis=1)
        for j in range(T.size):
            frac = float(np.linalg.norm(ex.w[iv[j]]))
            u = float(np.linalg.norm(U[j]))
            if frac < 1.0 - 1e-9 or u <= 0:
                continue
            if np.linalg.norm(start[j]) > max(0.01 * u, th.z_max * sig):
                continue  # not from rest
            tau = float(fit.tau_s[ex.tau_group[iv[j]]])
            end = T[j + 1] if j + 1 < T.size else np.inf
            predicted = model.align_time(tau)
            pred = predicted if tick is None else model.align_time_ticks(tau, tick) * tick
            inside = np.flatnonzero((t >= T[j] - 1e-9) & (t < end - 1e-9))
            if inside.size < 3 or t[inside[-1]] - T[j] < pred:
                continue
            level = model.ALIGN_FRACTION * u
            over_m = inside[speed_model[inside] >= level * (1 - 1e-12)]
            over_d = inside[np.isfinite(speed_meas[inside]) & (speed_meas[inside] >= level)]
            if over_m.size == 0:
                continue
            i_pred = int(over_m[0])
            i_obs = int(over_d[0]) if over_d.size else int(inside[-1])
            lo, hi = sorted((i_pred, i_obs))
            gap = np.abs(speed_meas[lo:hi] - level)
            ok = bool(np.all(gap <= th.z_max * sig)) if hi > lo else True
            results.append(
                (float(T[j]), tau, predicted, pred, t[i_obs] - T[j], t[i_pred] - T[j], ok)
            )
    if not results:
        return Check(
            name, None, None, None, "no segment starts from rest at full speed and lasts to 75 %"
        )
    bad = [r for r in results if not r[6]]
    shown = bad[0] if bad else results[0]
    t0, tau, predicted, _, obs, model_cross, _ = shown
    ticks = ""
    if tick is not None:
        n_pred = model.align_time_ticks(tau, tick)
        ticks = f", warp at tick {n_pred} ({n_pred * tick:g} s after the command acts)"
        ref = _reference_tau(er, expected_ship)
        if ref is not None:
            ticks += f" (the {ref[1]} tau {ref[0]:.4g} s gives tick {model.align_time_ticks(ref[0], tick)})"
    detail = (
        f"from rest at t={t0:.4g} s: ln 4 * tau = {predicted:.4g} s{ticks}; the data reach "
        f"75 % of VMAX at the sample {obs:.4g} s in, the fitted model at {model_cross:.4g} s"
    )
    if not bad and obs != model_cross:
        detail += " (the samples between are within the noise of 75 %)"
    if len(results) > 1:
        detail += f"; {len(results)} such segments, {len(results) - len(bad)} consistent"
    if bad:
        detail = "the data reach 75 % of VMAX away from the predicted time: " + detail
    return Check(name, obs, model_cross, not bad, detail)


# --------------------------------------------------------------------------- entry points


def validate_entity(
    entity_result,
    thresholds: Thresholds | None = None,
    expected_ship=None,
    *,
    states=None,
    catalogue_miss: str | None = None,
) -> EntityValidation:
    """Run every check of :data:`CHECK_NAMES` on one identified entity.

    Parameters
    ----------
    entity_result : ident.results.EntityResult
        An entity from :func:`ident.pipeline.identify_entity` or :func:`identify`.
    thresholds : Thresholds, optional
        Default: :class:`Thresholds()`.
    expected_ship : ident.ships.Ship, optional
        A catalogue entry to check the fit against (besides the declared attributes).
    states : DataFrame, optional
        The entity's raw state table (``t_s, x, y, z``), for the positions the
        integration-scheme check uses on velocity fits; by default
        ``entity_result.states`` when the result carries it.
    catalogue_miss : str, optional
        Why the entity could not be matched to the expected catalogue (fails
        ``declared_attributes`` with that detail).

    Returns
    -------
    EntityValidation
    """
    th = thresholds or Thresholds()
    er = entity_result
    ex, fit = getattr(er, "experiment", None), getattr(er, "fit", None)
    if ex is None or fit is None:
        why = "; ".join(getattr(er, "notes", ()) or ()) or "no fit"
        checks = [Check("fit_percent", None, th.fit_percent_min, False, f"not fitted: {why}")]
        checks += [Check(n, None, None, None, "not fitted") for n in CHECK_NAMES[1:]]
        return EntityValidation(er.entity, False, tuple(checks))
    runs = [
        ("fit_percent", lambda: _check_fit_percent(er, ex, fit, th)),
        ("whiteness", lambda: _check_whiteness(er, ex, fit, th)),
        ("model_order", lambda: _check_model_order(er, ex, fit, th)),
    ]
    if getattr(er, "kind", "ship") == "ship":
        runs += [
            ("symmetry", lambda: _check_symmetry(er, ex, fit, th)),
            ("module_mass_consistency", lambda: _check_module_mass(er, ex, fit, th)),
            (
                "declared_attributes",
                lambda: _check_declared(er, ex, fit, th, expected_ship, catalogue_miss),
            ),
            (
                "integration_scheme",
                lambda: _check_scheme(er, ex, fit, th, expected_ship, states),
            ),
            ("align_time", lambda: _check_align(er, ex, fit, th, expected_ship)),
        ]
    else:
        runs += [
            (n, lambda n=n: Check(n, None, None, None, f"ship-only check ({er.kind} data)"))
            for n in _SHIP_ONLY
        ]
    checks = []
    for name, run in runs:
        try:
            checks.append(run())
        except Exception as exc:  # a bug in a check must not hide the others' verdicts
            checks.append(
                Check(
                    name,
                    None,
                    None,
                    False,
                    f"internal error in the check ({type(exc).__name__}: {exc}); please report it",
                )
            )
    passed = all(c.passed is not False for c in checks)
    return EntityValidation(er.entity, passed, tuple(checks))


def validate_identification(
    identification, thresholds: Thresholds | None = None, expect=None
) -> ValidationReport:
    """Validate every entity of every file of an identification.

    Parameters
    ----------
    identification : ident.results.Identification
    thresholds : Thresholds, optional
        Default :class:`Thresholds()` (use :func:`load_thresholds` for the
        project's configuration).
    expect : sequence of ident.ships.Ship, optional
        An expected catalogue (``--expect``): each ship entity is matched by its
        declared ``type_name`` (case-insensitive) and checked against that entry; an
        entity without a type name, or with one the catalogue lacks, fails
        ``declared_attributes``.

    Returns
    -------
    ValidationReport
        ``passed`` when no check of any entity failed.
    """
    th = thresholds or Thresholds()
    catalogue = None
    if expect is not None:
        catalogue = {str(s.name).strip().casefold(): s for s in expect}
    files = []
    for f in identification.files:
        ents = []
        for er in f.entities:
            ship, miss = None, None
            if catalogue is not None and getattr(er, "kind", "ship") == "ship":
                type_name = (getattr(er, "attributes", {}) or {}).get("type_name")
                if not type_name:
                    miss = "no type_name declared: cannot match the expected catalogue"
                else:
                    ship = catalogue.get(str(type_name).strip().casefold())
                    if ship is None:
                        miss = f"type_name {type_name!r} is not in the expected catalogue"
            ents.append(validate_entity(er, th, ship, catalogue_miss=miss))
        files.append(FileValidation(f.path, tuple(ents)))
    return ValidationReport(tuple(files), th)
