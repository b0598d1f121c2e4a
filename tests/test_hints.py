"""Every ``pip install`` hint ident prints names the distribution of pyproject.toml.

The distribution is ``ident-sysid`` while the package is ``ident``: a hint such as
``pip install 'ident[parquet]'`` installs someone else's project. The hints are read
from the source of ``ident/`` (every occurrence of ``pip install``) and from the
strings the readers raise with.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "ident"

#: ``pip install NAME`` or ``pip install 'NAME[EXTRA]'`` (NAME may be an f-string field).
_HINT = re.compile(r"pip install\s+'?(?P<name>[{}\w.-]+)(?:\[(?P<extra>[{}\w-]+)\])?")
_CALL = re.compile(r"install_hint\(\s*['\"](?P<extra>[\w-]+)['\"]\s*\)")


def _pyproject() -> dict:
    with open(ROOT / "pyproject.toml", "rb") as fh:
        return tomllib.load(fh)["project"]


def _requirement_names(project: dict) -> set[str]:
    """Names of every requirement of pyproject (core and extras), lower case."""
    reqs = list(project.get("dependencies", []))
    for extra in project.get("optional-dependencies", {}).values():
        reqs.extend(extra)
    return {re.match(r"[\w.-]+", r).group(0).lower() for r in reqs}


def _sources() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_distribution_constant_is_pyprojects_name():
    from ident._dist import DISTRIBUTION, install_hint
    from ident.mapping import DISTRIBUTION as mapping_distribution

    name = _pyproject()["name"]
    assert DISTRIBUTION == name
    assert mapping_distribution == name
    assert install_hint("parquet") == f"pip install '{name}[parquet]'"


def test_every_pip_install_hint_names_the_distribution_or_a_requirement():
    project = _pyproject()
    extras = set(project["optional-dependencies"])
    requirements = _requirement_names(project)
    found = 0
    for path in _sources():
        text = path.read_text(encoding="utf-8")
        for m in _HINT.finditer(text):
            found += 1
            name, extra = m.group("name"), m.group("extra")
            where = f"{path.relative_to(ROOT)}: {m.group(0)!r}"
            if name == "{DISTRIBUTION}":
                assert extra is not None, where
                continue
            if extra is not None:  # ident with an extra, written out
                assert name == project["name"], where
                assert extra in extras, where
            elif name != project["name"]:  # a third-party package pyproject requires
                assert name.lower() in requirements, where
        for m in _CALL.finditer(text):
            found += 1
            assert m.group("extra") in extras, f"{path.relative_to(ROOT)}: {m.group(0)!r}"
    # the parquet and ros hints, the tomli hint and the builder with its docstrings
    assert found >= 5


@pytest.mark.parametrize(
    ("module", "attribute", "extra"),
    [("ident.tables", "_PARQUET_HINT", "parquet"), ("ident.mapping", "_ROS_HINT", "ros")],
)
def test_raised_hints_name_the_distribution(module, attribute, extra):
    import importlib

    hint = getattr(importlib.import_module(module), attribute)
    name = _pyproject()["name"]
    assert f"pip install '{name}[{extra}]'" in hint
    assert extra in _pyproject()["optional-dependencies"]


def test_importing_the_hint_module_is_cheap():
    import subprocess

    code = "import ident._dist, sys; print(sorted({'numpy', 'pandas', 'scipy'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
