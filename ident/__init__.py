"""ident: system identification for first-order motion.

read -> smooth -> segment -> fit -> derive -> validate -> report.

The public API (everything else is reachable through the stage modules, but may
change):

- :func:`identify` — fit logs (MCAP) or tables (CSV); returns an
  :class:`Identification`;
- :func:`identify_table` — fit a table's input and output columns (first order
  plus dead time); returns a :class:`FileResult`;
- :func:`check` — validate an identification against the first-order model and
  the declared attributes; returns a ``ValidationReport`` (``passed``,
  ``to_dict()``, ``to_junit()``);
- :func:`write_report` — the HTML report with figures;
- :func:`simulate` — simulated ship traces with known truth;
- the result types (:class:`Identification`, :class:`FileResult`,
  :class:`EntityResult`, :class:`ConfigurationResult`, :class:`SegmentResult`,
  :class:`FitResult`, :class:`Estimate`, :class:`Summary`) and the error tree
  (:class:`IdentError` and its subclasses, :class:`IdentWarning`).

Examples
--------
>>> import ident                                                   # doctest: +SKIP
>>> r = ident.identify("logs/rifter_ab.mcap")                      # doctest: +SKIP
>>> r.to_frame()[["tau_s", "tau_s_stderr", "vmax_mps"]]             # doctest: +SKIP
>>> ident.check(r).passed                                          # doctest: +SKIP
True
"""

from __future__ import annotations

__version__ = "0.1.0"

from ident.errors import (  # noqa: E402
    CatalogueError,
    ConfigError,
    CorruptLogError,
    DataLossWarning,
    EntityNotFoundError,
    IdentError,
    IdentWarning,
    InsufficientDataError,
    InternalError,
    InvalidDataError,
    LogReadError,
    OutputError,
    SchemaMismatchError,
    TopicNotFoundError,
    UsageError,
)

#: The public names imported on first use (``import ident`` stays cheap: the pytest
#: plugin and the CLI's usage errors need no numpy, scipy or pandas).
_LAZY = {
    "Estimate": "ident.estimate",
    "FitResult": "ident.fitresult",
    "identify": "ident.pipeline",
    "identify_table": "ident.pipeline",
    "ConfigurationResult": "ident.results",
    "EntityResult": "ident.results",
    "FileResult": "ident.results",
    "Identification": "ident.results",
    "SegmentResult": "ident.results",
    "Summary": "ident.summary",
    "check": "ident.validate",
}


def __getattr__(name: str):
    import importlib

    if name == "simulate":  # the module, callable as its own simulate() (ident/simulate.py)
        return importlib.import_module("ident.simulate")
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'ident' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "CatalogueError",
    "ConfigError",
    "ConfigurationResult",
    "CorruptLogError",
    "DataLossWarning",
    "EntityNotFoundError",
    "EntityResult",
    "Estimate",
    "FileResult",
    "FitResult",
    "IdentError",
    "IdentWarning",
    "Identification",
    "InsufficientDataError",
    "InternalError",
    "InvalidDataError",
    "LogReadError",
    "OutputError",
    "SchemaMismatchError",
    "SegmentResult",
    "Summary",
    "TopicNotFoundError",
    "UsageError",
    "__version__",
    "check",
    "identify",
    "identify_table",
    "simulate",
    "write_report",
]


def write_report(identification, validation_report=None, path="report.html", **kwargs):
    """Write the HTML report of an identification (figures, fits, checks).

    Parameters
    ----------
    identification : Identification
        What :func:`identify` returned.
    validation_report : ValidationReport, optional
        What :func:`check` returned.
    path : str or PathLike
        The HTML file, written whole or not at all.
    **kwargs
        ``png_dir``, ``title``, ``dpi``, ``progress``: see
        :func:`ident.report.write_report`.

    Returns
    -------
    pathlib.Path
        The file written.

    Raises
    ------
    OutputError
        When the report cannot be written.
    """
    from ident.report import write_report as _write_report  # matplotlib on demand

    return _write_report(identification, validation_report, path, **kwargs)
