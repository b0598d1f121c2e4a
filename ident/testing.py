"""testing: assertions for hand-written tests of recorded flights and processes.

:func:`assert_first_order` runs ``ident check`` on a log (or on a result already
identified) and raises an :class:`AssertionError` that lists every failed check and
every expected value that is off, so a game-server test suite can write::

    from ident.testing import assert_first_order

    def test_rifter_flight(tmp_path):
        record_flight(tmp_path / "rifter.mcap")          # the server under test
        assert_first_order(tmp_path / "rifter.mcap", tau_s=2.294, vmax_mps=441)

The checks and thresholds are :mod:`ident.validate`'s; for whole folders of recordings
use the pytest plugin (``pytest --ident-logs DIR``, :mod:`ident.pytest_plugin`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = ["EXPECTED_VALUES", "assert_first_order"]

#: Expected values :func:`assert_first_order` compares, with their units.
EXPECTED_VALUES = {
    "tau_s": "s",
    "vmax_mps": "m/s",
    "gain": "output units per input unit",
    "dead_time_s": "s",
    "inertia_modifier": "s/Mkg",
    "mass_kg": "kg",
    "mass_kg_from_speed": "kg",
}
#: Per configuration (the others are per entity).
_PER_CONFIGURATION = ("tau_s", "vmax_mps", "gain")
#: Keywords passed on to :func:`ident.pipeline.identify`.
_IDENTIFY_KWARGS = (
    "time",
    "input",
    "output",
    "timing",
    "tick_s",
    "robust",
    "strict",
    "skip_corrupt",
)
_CONTROL = ("entity", "modules", "rtol", "checks", "ignore", "catalogue", "config")


def assert_first_order(log, **expect: Any):
    """Assert that a log follows the first-order model, optionally with given values.

    Runs :func:`ident.validate.check` on ``log`` (every check of every entity, or of
    one ``entity``) and compares the fitted values with the expected ones. Every
    failure is collected before raising, so one assertion lists them all.

    Parameters
    ----------
    log : path, sequence of paths, Identification or EntityResult
        An MCAP log (or a table, with ``time``/``input``/``output``), several files,
        or a result of :func:`ident.identify` (not identified again).
    **expect
        Keywords of four kinds (any other name is a TypeError):

        Expected values, each a number (compared within ``rtol`` of it) or a pair
        ``(value, tolerance)`` with an absolute tolerance in the value's unit:

        ``tau_s``
            time constant, s (of the ``modules`` configuration).
        ``vmax_mps``
            terminal velocity at full command, m/s (of the ``modules``
            configuration; ships).
        ``gain``
            process gain, output units per input unit (tables).
        ``dead_time_s``
            command-to-response dead time, s.
        ``inertia_modifier``
            EVE's inertia modifier, s per million kg.
        ``mass_kg``, ``mass_kg_from_speed``
            mass from the time constants and from the speeds, kg.

        Thresholds: any field of :class:`ident.thresholds.Thresholds` (``z_max=4``,
        ``fit_percent_min=90``, ...) overrides its default (or ``config``'s value).

        Control:

        ``entity`` : str
            Only this entity (default: every entity of the log must pass).
        ``modules`` : str or tuple of str
            Active modules of the configuration ``tau_s``/``vmax_mps``/``gain`` refer
            to (default ``()``, the bare hull; a table has one configuration).
        ``rtol`` : float
            Relative tolerance of expected values given as bare numbers (default
            0.01, 1 %).
        ``checks`` : iterable of str
            Checks that must pass (default: every check of
            :data:`ident.validate.CHECK_NAMES`); a check that does not apply to the
            entity (``passed`` None) never fails.
        ``ignore`` : iterable of str
            Checks whose failure is accepted (e.g. ``ignore=["whiteness"]``).
        ``catalogue`` : path or sequence of ident.ships.Ship
            Expected ships by ``type_name``, as ``ident check --expect``.
        ``config`` : path
            A thresholds TOML file, as ``ident check --config`` (unlike the CLI,
            ``./pyproject.toml`` is not read unless given here: a test does not depend
            on the directory it runs in).

        Identification (only when ``log`` is a path): ``time``, ``input``, ``output``
        (table columns), ``timing``, ``tick_s``, ``robust``, ``strict``,
        ``skip_corrupt``, as :func:`ident.pipeline.identify` takes them.

    Returns
    -------
    ident.validate.ValidationReport
        The report of the checks, for further assertions.

    Raises
    ------
    AssertionError
        A required check failed or an expected value is off (or not identifiable):
        one line per problem, with the entity, the check's value, threshold and
        detail, or the fitted and expected value with its tolerance.
    TypeError
        An unknown keyword, or identification keywords with a result.
    ident.errors.IdentError
        The log cannot be read, or a threshold is invalid.

    Notes
    -----
    An expected value ``x`` with tolerance ``tol`` (``rtol * |x|``, or the pair's
    second element) is met when the fitted value ``v`` satisfies
    ``|v - x| <= tol``; the fit's standard error is shown but not added, so the
    tolerance is exactly what the test states. Comparing with a declared value within
    its uncertainty is what the ``declared_attributes`` check does with the log's
    ``/ship/attributes``.

    Examples
    --------
    >>> from ident.testing import assert_first_order
    >>> assert_first_order("logs/rifter_ab.mcap", tau_s=2.294, vmax_mps=(441, 0.5))
    ... # doctest: +SKIP
    >>> assert_first_order("logs/euler_server.mcap")  # doctest: +SKIP
    Traceback (most recent call last):
    AssertionError: logs/euler_server.mcap does not follow the first-order model ...
      entity rifter-1: integration_scheme FAILED (value 9e+05, threshold 3.5): Euler ...
    """
    from ident.results import EntityResult, Identification
    from ident.thresholds import CHECK_NAMES, Thresholds
    from ident.validate import check

    threshold_names = set(Thresholds.__dataclass_fields__)
    known = set(EXPECTED_VALUES) | threshold_names | set(_CONTROL) | set(_IDENTIFY_KWARGS)
    unknown = sorted(set(expect) - known)
    if unknown:
        raise TypeError(
            f"assert_first_order() got unknown keyword(s) {', '.join(unknown)}; expected "
            f"values: {', '.join(EXPECTED_VALUES)}; thresholds: {', '.join(sorted(threshold_names))}; "
            f"control: {', '.join(_CONTROL)}; identification: {', '.join(_IDENTIFY_KWARGS)}"
        )
    values = {k: _expected(k, v) for k, v in expect.items() if k in EXPECTED_VALUES}
    thresholds = {k: v for k, v in expect.items() if k in threshold_names}
    id_kwargs = {k: v for k, v in expect.items() if k in _IDENTIFY_KWARGS}
    entity = expect.get("entity")
    modules = expect.get("modules", ())
    modules = (modules,) if isinstance(modules, str) else tuple(modules)
    rtol = float(expect.get("rtol", 0.01))
    required = _names(expect.get("checks"), CHECK_NAMES, "checks") or set(CHECK_NAMES)
    required -= _names(expect.get("ignore"), CHECK_NAMES, "ignore")

    if isinstance(log, (Identification, EntityResult)):
        if id_kwargs:
            raise TypeError(f"identification keywords with a result: {', '.join(id_kwargs)}")
        result = log
    else:
        from ident.pipeline import identify

        result = identify(log, entity=entity, **id_kwargs)
    report = check(
        result, thresholds or None, expect=expect.get("catalogue"), config=expect.get("config")
    )
    by_entity = _entity_results(result)
    problems: list[str] = []
    n_checked = 0
    for f in report.files:
        for ev in f.entities:
            if entity is not None and ev.entity != str(entity):
                continue
            n_checked += 1
            where = f"entity {ev.entity}" + (f" ({f.path})" if len(report.files) > 1 else "")
            for c in ev.checks:
                if c.passed is False and c.name in required:
                    problems.append(
                        f"{where}: {c.name} FAILED (value {_fmt(c.value)}, threshold "
                        f"{_fmt(c.threshold)}): {c.detail}"
                    )
            er = by_entity.get((f.path, ev.entity))
            if values and er is not None:
                problems += [f"{where}: {p}" for p in _compare(er, values, modules, rtol)]
    if entity is not None and n_checked == 0:
        problems.append(f"no entity {entity!r} in the log")
    elif n_checked == 0:
        problems.append("no entity to check in the log")
    if problems:
        name = _describe(log)
        raise AssertionError(
            f"{name} does not follow the first-order model as expected "
            f"({len(problems)} problem(s)):\n  " + "\n  ".join(problems)
        )
    return report


def _expected(name: str, spec: Any) -> tuple[float, float | None]:
    """``(value, absolute tolerance or None)`` from a number or a pair."""
    if isinstance(spec, (tuple, list)):
        if len(spec) != 2:
            raise TypeError(f"{name}: expected a number or a (value, tolerance) pair, got {spec!r}")
        value, tol = float(spec[0]), float(spec[1])
        if not tol >= 0:
            raise ValueError(f"{name}: tolerance must be >= 0, got {tol!r}")
        return value, tol
    if isinstance(spec, bool) or not isinstance(spec, (int, float)):
        raise TypeError(f"{name}: expected a number or a (value, tolerance) pair, got {spec!r}")
    return float(spec), None


def _names(given: Iterable[str] | None, known: Sequence[str], what: str) -> set[str]:
    if given is None:
        return set()
    names = {given} if isinstance(given, str) else set(given)
    bad = sorted(names - set(known))
    if bad:
        raise TypeError(f"{what}: unknown check(s) {', '.join(bad)} (known: {', '.join(known)})")
    return names


def _entity_results(result) -> dict:
    from ident.results import EntityResult

    if isinstance(result, EntityResult):
        return {("", result.entity): result}
    return {(f.path, e.entity): e for f in result.files for e in f.entities}


def _compare(er, values: dict, modules: tuple[str, ...], rtol: float) -> list[str]:
    """One line per expected value that the fit misses."""
    out = []
    configs = list(getattr(er, "configurations", ()) or ())
    if er.kind == "table" and len(configs) == 1:
        cfg = configs[0]
    else:
        cfg = next((c for c in configs if tuple(c.modules) == modules), None)
    cfg_name = ", ".join(modules) or "hull"
    for name, (x, tol) in values.items():
        unit = EXPECTED_VALUES[name]
        tol = rtol * abs(x) if tol is None else tol
        label = (
            f"{name} ({cfg_name})" if name in _PER_CONFIGURATION and er.kind != "table" else name
        )
        if name in _PER_CONFIGURATION:
            if cfg is None:
                have = ", ".join("+".join(c.modules) or "hull" for c in configs) or "none"
                out.append(f"{label}: no such configuration in the fit (fitted: {have})")
                continue
            est = getattr(cfg, name, None)
        elif name == "dead_time_s" and er.kind == "table" and cfg is not None:
            est = cfg.dead_time_s
        else:
            est = getattr(er, name, None)
        if est is None or est.value is None or not math.isfinite(est.value):
            bound = getattr(est, "upper_bound", None)
            why = f" (only bounded: < {bound:.6g})" if bound is not None else ""
            out.append(f"{label}: not identifiable from the log{why}, expected {x:.6g} {unit}")
            continue
        if abs(est.value - x) <= tol:
            continue
        se = f" ± {est.stderr:.2g}" if est.stderr is not None and math.isfinite(est.stderr) else ""
        out.append(
            f"{label}: fitted {est.value:.6g}{se} {unit}, expected {x:.6g} ± {tol:.3g} "
            f"(off by {est.value - x:+.4g})"
        )
    return out


def _describe(log) -> str:
    if isinstance(log, (str, os.PathLike)):
        return os.fspath(log)
    if isinstance(log, Sequence) and log and all(isinstance(p, (str, os.PathLike)) for p in log):
        return ", ".join(os.fspath(p) for p in log)
    return f"the {type(log).__name__}"


def _fmt(x) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.6g}"
