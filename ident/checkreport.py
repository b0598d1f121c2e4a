"""checkreport: the results of ``ident check`` and their output formats.

:class:`Check` (one check of one entity), :class:`EntityValidation`,
:class:`FileValidation` and :class:`ValidationReport` (the whole run), with the
text summary, JSON-safe dicts, a pandas frame and JUnit XML.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from ident.derive import finite_or_none
from ident.thresholds import Thresholds

__all__ = ["Check", "EntityValidation", "FileValidation", "ValidationReport"]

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
    data: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", MappingProxyType(dict(self.data)))

    @property
    def verdict(self) -> str:
        """``pass``, ``FAIL`` or ``n/a``."""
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

    def __repr__(self) -> str:
        failed = [c.name for c in self.checks if c.passed is False]
        n_ok = sum(c.passed is True for c in self.checks)
        verdict = "passed" if self.passed else "FAILED " + ", ".join(failed)
        return f"<EntityValidation {self.entity}: {verdict} ({n_ok}/{len(self.checks)} pass)>"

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
        """True when no check of any entity of the file failed."""
        return all(e.passed for e in self.entities)

    def __repr__(self) -> str:
        n_bad = sum(not e.passed for e in self.entities)
        return f"<FileValidation {self.path}: {len(self.entities)} entities, {n_bad} failed>"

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

    def __repr__(self) -> str:
        ents = [e for f in self.files for e in f.entities]
        n_bad = sum(not e.passed for e in ents)
        n_checks = sum(c.passed is False for e in ents for c in e.checks)
        verdict = "passed" if self.passed else f"FAILED ({n_bad} entities, {n_checks} checks)"
        return f"<ValidationReport {len(self.files)} file(s), {len(ents)} entities: {verdict}>"

    def entity(self, entity: str, path: str | None = None) -> EntityValidation:
        """The checks of one entity, already computed (nothing is re-run).

        Parameters
        ----------
        entity : str
            The entity's name.
        path : str, optional
            Its file, where several files hold an entity of that name.

        Raises
        ------
        KeyError
            No such entity (in that file), or the name is ambiguous without ``path``.
        """
        found = [
            e
            for f in self.files
            if path is None or f.path == str(path)
            for e in f.entities
            if e.entity == entity
        ]
        if len(found) != 1:
            where = f" in {path}" if path is not None else ""
            why = "no entity" if not found else f"{len(found)} entities"
            raise KeyError(f"{why} {entity!r}{where} in the validation report")
        return found[0]

    def to_frame(self):
        """One row per file, entity and check.

        Returns
        -------
        pandas.DataFrame
            Indexed by (``file``, ``entity``, ``check``), with columns ``value``,
            ``threshold``, ``passed`` (True, False, or None where the check does not
            apply), ``verdict`` and ``detail``.
        """
        import pandas as pd

        rows = [
            (
                f.path,
                e.entity,
                c.name,
                _nan(c.value),
                _nan(c.threshold),
                c.passed,
                c.verdict,
                c.detail,
            )  # fmt: skip
            for f in self.files
            for e in f.entities
            for c in e.checks
        ]
        cols = ["file", "entity", "check", "value", "threshold", "passed", "verdict", "detail"]
        frame = pd.DataFrame(rows, columns=cols)
        frame["passed"] = frame["passed"].astype(object)
        return frame.set_index(["file", "entity", "check"])

    def _repr_html_(self) -> str:
        return self.to_frame().to_html(float_format=lambda x: f"{x:.6g}")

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


def _nan(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _fmt(x: float | None) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.6g}"
