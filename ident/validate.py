"""validate: check an identification against the first-order model (docs/checks.md).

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
    the first-order model. The second-order fit is screened: one start seeded from
    the first-order fit, a few evaluations; the full multi-start fit runs only when
    the screen lands within 20 of the threshold (``_check_model_order``; docs/checks.md, "How the refits are made").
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

Where things are
----------------
:mod:`ident.thresholds` holds the thresholds and their TOML configuration,
:mod:`ident.checkreport` the result objects and their output formats (text, JSON,
pandas, JUnit XML), :mod:`ident.checkmodel` the fitted model as the checks use it,
:mod:`ident.checkrefit` the refits that start at the fit, :mod:`ident.checkorder` the
model-order screen,
:mod:`ident.shipchecks` the ship-only checks, :mod:`ident.modelchecks` the model
checks (fit, whiteness, model order), and this module the entry points :func:`check`, :func:`validate_identification` and
:func:`validate_entity`; every public name is importable from here. The statistics
(Ljung--Box, information criteria, the noise floor) are :mod:`ident.stats`'.

Examples
--------
>>> from ident.validate import load_thresholds, validate_identification  # doctest: +SKIP
>>> report = validate_identification(ident.identify("flight.mcap"))     # doctest: +SKIP
>>> print(report.summary()); report.passed                                # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

from ident import checkrefit as cr
from ident.checkmodel import (  # noqa: F401  (re-exported for tests and reports)
    _column_mean,
    _config_group,
    _moving_axes,
    _stretch_response,
)
from ident.checkreport import Check, EntityValidation, FileValidation, ValidationReport
from ident.errors import InternalError
from ident.modelchecks import (  # noqa: F401  (the model checks, importable from here)
    _ACF_BOUND_Z,
    _check_fit_percent,
    _check_model_order,
    _check_whiteness,
    _second_order_fit,
    fit_percent,
    residual_acf,
)
from ident.shipchecks import (  # noqa: F401
    _check_align,
    _check_declared,
    _check_module_mass,
    _check_scheme,
    _check_symmetry,
    _rounding_tol,
)
from ident.thresholds import CHECK_NAMES, Thresholds, _coerce, load_thresholds

__all__ = [
    "CHECK_NAMES",
    "Check",
    "EntityValidation",
    "FileValidation",
    "Thresholds",
    "ValidationReport",
    "check",
    "entity_checks",
    "fit_percent",
    "load_thresholds",
    "residual_acf",
    "validate_entity",
    "validate_identification",
]

#: Checks that only make sense for a ship (not for a first-order-plus-dead-time table).
_SHIP_ONLY = (
    "symmetry",
    "module_mass_consistency",
    "declared_attributes",
    "integration_scheme",
    "align_time",
)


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

    Raises
    ------
    InternalError
        A check raised an exception: a bug in ident, not a verdict on the data
        (``ident check`` exits 3).
    """
    th = thresholds or Thresholds()
    er = entity_result
    ex, fit = getattr(er, "experiment", None), getattr(er, "fit", None)
    if ex is None or fit is None:
        why = "; ".join(getattr(er, "notes", ()) or ()) or "no fit"
        checks = [Check("fit_percent", None, th.fit_percent_min, False, f"not fitted: {why}")]
        checks += [Check(n, None, None, None, "not fitted") for n in CHECK_NAMES[1:]]
        return EntityValidation(er.entity, False, tuple(checks))
    ship = getattr(er, "kind", "ship") == "ship"
    # the fit's output and Jacobian at its optimum, where the refits start
    shared = cr.FitModel(ex, fit, split=ship)
    runs = [
        ("fit_percent", lambda: _check_fit_percent(er, ex, fit, th)),
        ("whiteness", lambda: _check_whiteness(er, ex, fit, th)),
        ("model_order", lambda: _check_model_order(er, ex, fit, th, shared)),
    ]
    if ship:
        runs += [
            ("symmetry", lambda: _check_symmetry(er, ex, fit, th, shared)),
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
        except Exception as exc:  # a bug in ident, not a verdict on the data
            raise InternalError(
                f"entity {er.entity!r}: check {name} crashed ({type(exc).__name__}: {exc}); "
                "this is a bug in ident, please report it"
            ) from exc
    passed = all(c.passed is not False for c in checks)
    return EntityValidation(er.entity, passed, tuple(checks))


def validate_identification(
    identification,
    thresholds: Thresholds | None = None,
    expect=None,
    *,
    jobs: int | None = 1,
    client=None,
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
    jobs : int or None
        Worker processes over the entities (:mod:`ident.parallel`); ``None``: the
        machine's cores; ``1``: in this process. The report is the same.
    client : distributed.Client, optional
        Run the checks as tasks on a Dask cluster (:mod:`ident.distributed`)
        instead; ``jobs`` is then unused. The report is the same.

    Returns
    -------
    ValidationReport
        ``passed`` when no check of any entity failed.
    """
    th = thresholds or Thresholds()
    catalogue = catalogue_index(expect)
    from ident.parallel import run_each

    items = []
    for f in identification.files:
        for er in f.entities:
            ship, miss = expected_ship(er, catalogue)
            items.append((er, th, ship, None, miss))
    if client is not None:
        from ident.distributed import run_each_on

        done = iter(run_each_on(client, _validate_job, items))
    else:
        done = iter(run_each(_validate_job, items, jobs=jobs))
    files = [
        FileValidation(f.path, tuple(next(done) for _ in f.entities)) for f in identification.files
    ]
    return ValidationReport(tuple(files), th)


def catalogue_index(expect) -> dict | None:
    """An expected catalogue (``--expect``) by case-folded ship name; None without one."""
    if expect is None:
        return None
    return {str(s.name).strip().casefold(): s for s in expect}


def expected_ship(er, catalogue: dict | None):
    """``(ship, miss)``: the catalogue entry matching the entity's declared type name,
    or None and why none matches (None, None without a catalogue)."""
    ship, miss = None, None
    if catalogue is not None and getattr(er, "kind", "ship") == "ship":
        type_name = (getattr(er, "attributes", {}) or {}).get("type_name")
        if not type_name:
            miss = "no type_name declared: cannot match the expected catalogue"
        else:
            ship = catalogue.get(str(type_name).strip().casefold())
            if ship is None:
                miss = f"type_name {type_name!r} is not in the expected catalogue"
    return ship, miss


def _validate_job(er, th, ship, states, miss) -> EntityValidation:
    """:func:`validate_entity` with positional arguments (for :mod:`ident.parallel`)."""
    return validate_entity(er, th, ship, states=states, catalogue_miss=miss)


def entity_checks(report: ValidationReport, entity: str, path: str | None = None):
    """The already-computed checks of one entity of ``report`` (nothing is re-run).

    Parameters
    ----------
    report : ValidationReport
        What :func:`check` or :func:`validate_identification` returned.
    entity : str
        The entity's name.
    path : str, optional
        Its file, where several files of the report hold an entity of that name.

    Returns
    -------
    EntityValidation

    Raises
    ------
    KeyError
        The report has no such entity (or several, without ``path``).
    """
    return report.entity(entity, path)


def check(
    source,
    thresholds: Thresholds | Mapping[str, float] | None = None,
    *,
    expect=None,
    config: str | os.PathLike | None = None,
    client=None,
    **identify_kwargs: Any,
) -> ValidationReport:
    """Validate logs or an identification against the first-order model (``ident check``).

    Parameters
    ----------
    source : path, sequence of paths, Identification or EntityResult
        MCAP logs or tables to identify first (with ``identify_kwargs``), or a
        result of :func:`ident.identify` / :func:`ident.pipeline.identify_entity`.
    thresholds : Thresholds or mapping, optional
        The thresholds, or ``{name: value}`` overriding the defaults (or the
        ``config`` file's values). Default: :class:`Thresholds()`, or ``config``.
    expect : sequence of ident.ships.Ship, or path, optional
        Expected ships by ``type_name`` (a list of ships, or a catalogue CSV), as
        ``--expect``.
    config : path, optional
        A TOML file with the thresholds (``pyproject.toml`` with
        ``[tool.ident.check]``, or plain ``name = value`` lines).
    client : distributed.Client or str, optional
        Fit (when ``source`` is paths) and check on a Dask cluster, as
        :func:`ident.identify`'s ``client``. The report is the same.
    **identify_kwargs
        Passed to :func:`ident.pipeline.identify` when ``source`` is a path
        (``entity``, ``timing``, ``time``/``input``/``output`` for tables, ...).

    Returns
    -------
    ValidationReport
        Immutable: ``passed``, ``summary()``, ``to_frame()`` (one row per entity and
        check: value, threshold, passed, detail), ``to_dict()``, ``to_junit()``, and
        ``entity(name)`` for one entity's checks.

    Raises
    ------
    IdentError
        Bad input (an unreadable log, an unknown threshold, ...), with a one-line
        message.
    InternalError
        A check crashed: a bug in ident.
    TypeError
        ``source`` or ``thresholds`` of the wrong type.

    Examples
    --------
    >>> result = check("logs/rifter_ab.mcap", {"z_max": 4.0})   # doctest: +SKIP
    >>> result.passed, result.to_frame().loc[(slice(None), "rifter-1", "whiteness"), "value"]
    ... # doctest: +SKIP
    """
    th = _thresholds_from(thresholds, config)
    if client is None:
        return _check(source, th, expect, None, identify_kwargs)
    from ident.distributed import resolve_client

    client, owned = resolve_client(client)
    try:
        return _check(source, th, expect, client, identify_kwargs)
    finally:
        if owned:
            client.close()


def _check(source, th, expect, client, identify_kwargs) -> ValidationReport:
    from ident.results import EntityResult, FileResult, Identification

    if identify_kwargs and isinstance(source, (Identification, FileResult, EntityResult)):
        raise TypeError(f"unexpected arguments for a result: {', '.join(identify_kwargs)}")
    if isinstance(source, Identification):
        ident_result = source
    elif isinstance(source, FileResult):  # e.g. what identify_table returned
        ident_result = Identification((source,))
    elif isinstance(source, EntityResult):
        ident_result = Identification((FileResult("", (source,)),))
    elif isinstance(source, (str, os.PathLike)) or (
        isinstance(source, Sequence)
        and source
        and all(isinstance(p, (str, os.PathLike)) for p in source)
    ):
        if client is not None:  # fit and check in one task per entity
            from ident.distributed import check_paths_on

            if isinstance(expect, (str, os.PathLike)):
                from ident import ships

                expect = ships.load_catalogue(expect)
            return check_paths_on(client, source, th, expect, **identify_kwargs)[1]
        from ident.pipeline import _identify

        if isinstance(expect, (str, os.PathLike)):
            from ident import ships

            expect = ships.load_catalogue(expect)
        return _identify(source, check=(th, expect), **identify_kwargs)[1]
    else:
        raise TypeError(
            "check() takes a path, a sequence of paths, an Identification or an "
            f"EntityResult, not {type(source).__name__}"
        )
    if isinstance(expect, (str, os.PathLike)):
        from ident import ships

        expect = ships.load_catalogue(expect)
    return validate_identification(ident_result, th, expect=expect, client=client)


def _thresholds_from(thresholds, config) -> Thresholds:
    if isinstance(thresholds, Thresholds):
        if config is not None:
            raise TypeError("give thresholds as a Thresholds or a config file, not both")
        return thresholds
    if thresholds is not None and not isinstance(thresholds, Mapping):
        raise TypeError(
            f"thresholds must be a Thresholds or a mapping, not {type(thresholds).__name__}"
        )
    base = load_thresholds(config) if config is not None else Thresholds()
    if not thresholds:
        return base
    values = base.to_dict()
    for name, value in thresholds.items():
        values[str(name).strip().replace("-", "_")] = _coerce(
            str(name), value, "check(thresholds=...)"
        )
    return Thresholds(**values)
