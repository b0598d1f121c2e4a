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

import types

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
from ident.estimate import Estimate  # noqa: E402
from ident.fit import FitResult  # noqa: E402
from ident.pipeline import identify, identify_table  # noqa: E402
from ident.results import (  # noqa: E402
    ConfigurationResult,
    EntityResult,
    FileResult,
    Identification,
    SegmentResult,
)
from ident.summary import Summary  # noqa: E402
from ident.validate import check  # noqa: E402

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


class _CallableModule(types.ModuleType):
    """A module that can be called: ``ident.simulate(...)`` is ``ident.simulate.simulate(...)``.

    ``ident.simulate`` is both the simulator module (``from ident.simulate import
    simulate``, ``from ident import simulate; simulate.simulate(...)`` keep working)
    and the public function of the API.
    """

    def __call__(self, *args, **kwargs):
        return self.simulate(*args, **kwargs)


def _make_simulate():
    import sys

    import ident.simulate as module

    if not isinstance(module, _CallableModule):
        module.__class__ = _CallableModule
    return sys.modules["ident.simulate"]


#: ``simulate(out, ships=None, plan=None, **options)``: simulate ships on a server and
#: write the trace as an ident log; returns the truth (see :func:`ident.simulate.simulate`).
simulate = _make_simulate()
