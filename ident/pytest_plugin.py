"""pytest plugin: every recording of a folder becomes test items, one per entity and check.

Installed with ident (entry point ``pytest11``: ``ident.pytest_plugin``). A game-server
test suite that records scripted flights runs them through ``ident check`` as part of
its own pytest run::

    pytest --ident-logs flights/
    pytest --ident-logs flights/ --ident-expect ships.csv --ident-threshold z_max=4

or, in ``pyproject.toml``::

    [tool.pytest.ini_options]
    ident_logs = ["flights"]          # files or folders, relative to the ini file
    ident_expect = "ships.csv"        # optional: --expect
    ident_config = "ident.toml"       # optional: thresholds file (--config)
    ident_thresholds = ["z_max=4"]    # optional: NAME=VALUE overrides (--threshold)

Every ``*.mcap`` file under the given paths is identified and validated with
:func:`ident.validate.check` -- the same thresholds (defaults, ``--config`` or
``./pyproject.toml``'s ``[tool.ident.check]``, then ``NAME=VALUE`` overrides, as
:func:`ident.thresholds.load_thresholds` merges them) and the same ``--expect``
catalogue as ``ident check``. Each file is a collector, each entity a collector, each
check an item (``flights/a.mcap::rifter-1::integration_scheme``): a failed check fails
its item and shows the check's value, threshold and detail; a check that does not
apply to the entity is skipped with the reason. A file ident cannot read (not MCAP,
cut short under ``--strict``, no ship topic, ...) is one failing item, ``FILE::log``,
whose failure names the file and the problem.

Recordings outside the test paths are collected too (``pytest --ident-logs flights/``
with ``testpaths = ["tests"]``), unless the command line names what to run: a path
inside a recordings folder runs just that (``pytest flights/a.mcap --ident-logs
flights``), and with only the ini option any explicit path does (``pytest
tests/test_x.py`` does not run the recordings).

The checks run when the file is collected (once per file; their results are small),
so ``--collect-only`` runs them too. Without ``--ident-logs`` or ``ident_logs`` the
plugin only adds its options: it collects nothing, imports nothing of ident's
pipeline and changes nothing in the run.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

__all__ = [
    "IdentCheckFailed",
    "IdentCheckItem",
    "IdentEntity",
    "IdentLogError",
    "IdentLogFailure",
    "IdentLogFile",
]

_SUFFIX = ".mcap"


# --------------------------------------------------------------------------- options


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("ident", "ident: first-order model checks of recordings")
    group.addoption(
        "--ident-logs",
        action="append",
        default=None,
        metavar="PATH",
        help="collect every *.mcap recording under PATH (file or folder) as ident check "
        "items, one per entity and check (repeatable)",
    )
    group.addoption(
        "--ident-expect",
        default=None,
        metavar="CATALOGUE.csv",
        help="expected ships by type_name, as ident check --expect",
    )
    group.addoption(
        "--ident-threshold",
        action="append",
        default=None,
        metavar="NAME=VALUE",
        help="override a check threshold, as ident check --threshold (repeatable)",
    )
    group.addoption(
        "--ident-config",
        default=None,
        metavar="FILE",
        help="TOML file with the thresholds ([tool.ident.check]), as ident check --config",
    )
    parser.addini("ident_logs", "recordings (files or folders) to check", type="paths")
    parser.addini("ident_expect", "expected-ship catalogue (CSV), as --expect", default="")
    parser.addini("ident_config", "thresholds file (TOML), as --config", default="")
    parser.addini("ident_thresholds", "NAME=VALUE threshold overrides", type="linelist", default=[])


def pytest_configure(config: pytest.Config) -> None:
    logs = _log_paths(config)
    if not logs:
        return  # inert: nothing registered, nothing of ident imported
    config.pluginmanager.register(_IdentSession(config, logs), "ident-logs-session")


def _log_paths(config: pytest.Config) -> list[Path]:
    here = config.invocation_params.dir
    cli = config.getoption("ident_logs", None)
    if cli:
        return [Path(os.path.abspath(here / p)) for p in cli]
    return [Path(os.path.abspath(p)) for p in (config.getini("ident_logs") or [])]


def _ini_path(config: pytest.Config, value: str) -> Path:
    base = config.inipath.parent if config.inipath else config.rootpath
    return Path(os.path.abspath(base / value))


class _IdentSession:
    """The plugin's state once ``--ident-logs``/``ident_logs`` is given."""

    def __init__(self, config: pytest.Config, logs: list[Path]) -> None:
        from ident import ships
        from ident.errors import IdentError
        from ident.thresholds import load_thresholds

        here = config.invocation_params.dir
        missing = [str(p) for p in logs if not p.exists()]
        if missing:
            raise pytest.UsageError(f"--ident-logs: no such file or folder: {', '.join(missing)}")
        self.logs = logs
        cfg = config.getoption("ident_config")
        cfg_path = here / cfg if cfg else None
        if cfg_path is None and config.getini("ident_config"):
            cfg_path = _ini_path(config, config.getini("ident_config"))
        overrides = list(config.getini("ident_thresholds") or [])
        overrides += list(config.getoption("ident_threshold") or [])
        exp = config.getoption("ident_expect")
        exp_path = here / exp if exp else None
        if exp_path is None and config.getini("ident_expect"):
            exp_path = _ini_path(config, config.getini("ident_expect"))
        try:
            self.thresholds = load_thresholds(config=cfg_path, overrides=overrides)
            self.expect = ships.load_catalogue(exp_path) if exp_path is not None else None
        except IdentError as exc:
            raise pytest.UsageError(f"ident: {exc}") from None
        self.expect_path = exp_path
        # the recordings are collected even outside the test paths, unless the command
        # line names what to run: a path inside a recordings folder (run just that),
        # or, with the ini option only, anything (`pytest tests/test_x.py` stays quick)
        source = getattr(config, "args_source", None)
        explicit = source is not None and source == pytest.Config.ArgsSource.ARGS
        from_cli = bool(config.getoption("ident_logs", None))
        args = [Path(os.path.abspath(here / a.split("::")[0])) for a in config.args]
        for p in logs:
            covered = any(p == a or a in p.parents for a in args)
            inside = any(p in a.parents for a in args)
            if not covered and not inside and (from_cli or not explicit):
                config.args.append(str(p))

    def pytest_report_header(self, config: pytest.Config) -> str:
        changed = {
            k: v
            for k, v in self.thresholds.to_dict().items()
            if v != type(self.thresholds)().to_dict()[k]
        }
        th = ", ".join(f"{k}={v:g}" for k, v in changed.items()) or "defaults"
        exp = f", expect {self.expect_path}" if self.expect_path else ""
        return f"ident: checking recordings under {', '.join(map(str, self.logs))} (thresholds {th}{exp})"

    def pytest_collect_file(self, file_path: Path, parent: pytest.Collector):
        if file_path.suffix.lower() != _SUFFIX:
            return None
        if not any(file_path == p or p in file_path.parents for p in self.logs):
            return None
        return IdentLogFile.from_parent(parent, path=file_path, session_state=self)


# --------------------------------------------------------------------------- collectors


class IdentLogFile(pytest.File):
    """One recording: runs ``ident check`` on it, one child per entity."""

    def __init__(self, *, session_state: _IdentSession, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.state = session_state

    def collect(self):
        from ident.errors import IdentError, InternalError
        from ident.validate import check

        try:
            report = check(self.path, self.state.thresholds, expect=self.state.expect)
        except InternalError as exc:
            yield IdentLogError.from_parent(self, name="log", problem=f"internal error: {exc}")
            return
        except IdentError as exc:
            yield IdentLogError.from_parent(self, name="log", problem=str(exc))
            return
        except Exception as exc:  # a warning turned error, or a bug: one item, not a crash
            yield IdentLogError.from_parent(
                self, name="log", problem=f"{self.path}: {type(exc).__name__}: {exc}"
            )
            return
        entities = [e for f in report.files for e in f.entities]
        if not entities:
            yield IdentLogError.from_parent(
                self, name="log", problem=f"{self.path}: no entity to check"
            )
            return
        for ev in entities:
            yield IdentEntity.from_parent(self, name=str(ev.entity), validation=ev)


class IdentEntity(pytest.Collector):
    """One entity of a recording: one item per check."""

    def __init__(self, *, validation, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.validation = validation

    def collect(self):
        for c in self.validation.checks:
            yield IdentCheckItem.from_parent(self, name=c.name, check=c)


# --------------------------------------------------------------------------- items


class IdentCheckFailed(AssertionError):
    """A check of ``ident check`` failed (its :class:`ident.validate.Check` attached)."""

    def __init__(self, check) -> None:
        super().__init__(f"{check.name}: {check.detail}")
        self.check = check


class IdentCheckItem(pytest.Item):
    """One check of one entity: passes, fails with the check's detail, or is skipped."""

    def __init__(self, *, check, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.check = check
        self.user_properties.extend(
            [("value", _fmt(check.value)), ("threshold", _fmt(check.threshold))]
        )
        if check.passed is None:  # reported at the recording, not inside the plugin
            self.add_marker(pytest.mark.skip(reason=f"{check.name} does not apply: {check.detail}"))

    def runtest(self) -> None:
        c = self.check
        if c.passed is False:
            raise IdentCheckFailed(c)

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, IdentCheckFailed):
            c = excinfo.value.check
            return "\n".join(
                [
                    f"{c.name} FAILED for entity {self.parent.name!r}: {c.detail}",
                    f"  value:     {_fmt(c.value)}",
                    f"  threshold: {_fmt(c.threshold)}",
                    f"  file:      {_shown(self)}",
                ]
            )
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self):
        return self.path, 0, f"{self.path.name}::{self.parent.name}::{self.name}"


class IdentLogFailure(Exception):
    """A recording that ident cannot check (bad input)."""


class IdentLogError(pytest.Item):
    """The one failing item of a recording ident cannot read."""

    def __init__(self, *, problem: str, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.problem = problem

    def runtest(self) -> None:
        raise IdentLogFailure(self.problem)

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, IdentLogFailure):
            if str(self.path) in self.problem or _shown(self) in self.problem:
                return f"ident cannot check this recording: {self.problem}"
            return f"ident cannot check {_shown(self)}: {self.problem}"
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self):
        return self.path, 0, f"{self.path.name}::log"


def _shown(node: pytest.Node) -> str:
    """The node's file, relative to the rootdir where it can be."""
    try:
        return str(node.path.relative_to(node.config.rootpath))
    except ValueError:
        return str(node.path)


def _fmt(x) -> str:
    import math

    return "n/a" if x is None or not math.isfinite(x) else f"{x:.6g}"
