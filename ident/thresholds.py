"""thresholds: the pass/fail thresholds of ``ident check`` and where they come from.

Defaults (documented on :class:`Thresholds`), a TOML file (``pyproject.toml``'s
``[tool.ident.check]`` table or a plain file of thresholds) and ``NAME=VALUE``
overrides (``--threshold``), merged by :func:`load_thresholds`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ident import stats as st
from ident.errors import ConfigError

__all__ = ["CHECK_NAMES", "Thresholds", "load_thresholds"]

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
        Number of lags of the Ljung--Box statistic (default 25, docs/checks.md).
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
    rel_floor: float = st.REL_NOISE_FLOOR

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
