"""The public API: exactly the documented names, each with a numpydoc docstring."""

from __future__ import annotations

import inspect

import pytest

import ident
from ident import errors

PUBLIC = {
    "__version__",
    # functions
    "identify",
    "identify_table",
    "check",
    "write_report",
    "simulate",
    # result types
    "Identification",
    "FileResult",
    "EntityResult",
    "ConfigurationResult",
    "SegmentResult",
    "FitResult",
    "Estimate",
    "Summary",
    # the error tree
    "IdentError",
    "LogReadError",
    "CorruptLogError",
    "OutputError",
    "TopicNotFoundError",
    "EntityNotFoundError",
    "SchemaMismatchError",
    "InvalidDataError",
    "InsufficientDataError",
    "CatalogueError",
    "ConfigError",
    "UsageError",
    "InternalError",
    "IdentWarning",
    "DataLossWarning",
}


def test_exported_members_are_exactly_the_public_api():
    assert set(ident.__all__) == PUBLIC
    assert len(ident.__all__) == len(PUBLIC)
    for name in ident.__all__:
        assert hasattr(ident, name), name


def test_the_error_tree_is_exported_whole():
    tree = {n for n in errors.__all__}
    assert tree <= set(ident.__all__)
    for name in tree:
        assert getattr(ident, name) is getattr(errors, name)


@pytest.mark.parametrize("name", sorted(PUBLIC - {"__version__"}))
def test_every_public_name_has_a_docstring(name):
    obj = getattr(ident, name)
    doc = inspect.getdoc(obj)
    assert doc and len(doc.strip()) > 20, name
    if inspect.isfunction(obj):
        assert "Parameters\n----------" in doc and "Returns\n-------" in doc, name


@pytest.mark.parametrize(
    "cls",
    [
        ident.Identification,
        ident.FileResult,
        ident.EntityResult,
        ident.ConfigurationResult,
        ident.FitResult,
    ],
)
def test_public_methods_are_documented(cls):
    for name, member in inspect.getmembers(cls):
        if name.startswith("_") or not (inspect.isfunction(member) or isinstance(member, property)):
            continue
        assert inspect.getdoc(member), f"{cls.__name__}.{name}"


def test_each_error_narrows_a_builtin():
    for name in errors.__all__:
        cls = getattr(errors, name)
        if issubclass(cls, errors.IdentError) and cls is not errors.IdentError:
            assert any(b in cls.__mro__ for b in (OSError, KeyError, ValueError, RuntimeError)), (
                name
            )
    assert issubclass(errors.OutputError, OSError)


def test_check_validates_paths_and_results(logs_dir):
    report = ident.check(logs_dir / "rifter_ab.mcap")
    assert report.passed is True
    assert "rifter-1" in report.to_junit()
    with pytest.raises(TypeError):
        ident.check(42)


def test_check_takes_a_table_result(data_dir):
    table = ident.identify_table(
        data_dir / "daisy" / "heating_system.csv", time="t", input="u", output="y"
    )
    report = ident.check(table)
    assert report.passed is False  # the heating system is not first order
    assert report.files[0].entities[0].check("whiteness").passed is False
