"""``Summary``: a printable, notebook-renderable report (a low module).

Results' ``summary()`` methods return a :class:`Summary`: a ``str`` (the plain-text
report, so ``print``, ``in`` and ``+`` work as before) that also renders as HTML in a
notebook (``_repr_html_``), in the manner of statsmodels' ``Summary``. It is built
from a :class:`Section` (title, lines, tables, numbered notes, nested sections) and
holds text only: printing never changes a result.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

__all__ = ["Section", "Summary", "Table"]


@dataclass(frozen=True, slots=True)
class Table:
    """One table of a summary.

    Attributes
    ----------
    header : tuple of str
        Column titles (the first column is left-aligned, the others right).
    rows : tuple of tuple of str
        Cells, already formatted.
    title : str
        Optional caption.
    """

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    title: str = ""

    def as_text(self, indent: str = "  ") -> list[str]:
        """The table as aligned text lines."""
        cols = len(self.header)
        width = [len(h) for h in self.header]
        for r in self.rows:
            for i, c in enumerate(r[:cols]):
                width[i] = max(width[i], len(c))

        def line(cells: tuple[str, ...]) -> str:
            parts = [
                c.ljust(width[i]) if i == 0 else c.rjust(width[i])
                for i, c in enumerate(cells[:cols])
            ]
            return indent + "  ".join(parts).rstrip()

        out = [indent + self.title] if self.title else []
        out.append(line(self.header))
        out += [line(r) for r in self.rows]
        return out

    def as_html(self) -> str:
        """The table as an HTML ``<table>``."""
        e = html.escape
        cap = f"<caption>{e(self.title)}</caption>" if self.title else ""
        head = "".join(f"<th>{e(h)}</th>" for h in self.header)
        body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in self.rows)
        return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


@dataclass(frozen=True, slots=True)
class Section:
    """The structure of a report: what :class:`Summary` renders as text and HTML.

    Attributes
    ----------
    title : str
        First line.
    lines : tuple of str
        Free text lines after the title (timing, fit statistics).
    tables : tuple of Table
    notes : tuple of str
        Numbered notes ("tau at its bound", "mass not identifiable: ...").
    children : tuple of Section
        Nested sections (one per entity of a file, one per file of a run).
    """

    title: str
    lines: tuple[str, ...] = ()
    tables: tuple[Table, ...] = ()
    notes: tuple[str, ...] = ()
    children: tuple[Section, ...] = ()

    def as_text(self, indent: str = "") -> str:
        """Plain-text report."""
        out = [indent + self.title] if self.title else []
        out += [indent + "  " + ln for ln in self.lines]
        for t in self.tables:
            out += t.as_text(indent + "  ")
        out += [f"{indent}  [{i}] {n}" for i, n in enumerate(self.notes, 1)]
        out += [c.as_text(indent + "  " if self.title else indent) for c in self.children]
        return "\n".join(out)

    def summary(self) -> Summary:
        """The section as a :class:`Summary`."""
        return Summary(self)

    def as_html(self) -> str:
        """HTML rendering."""
        e = html.escape
        parts = [f"<div class='ident-summary'><b>{e(self.title)}</b>"]
        parts += [f"<div>{e(ln)}</div>" for ln in self.lines]
        parts += [t.as_html() for t in self.tables]
        if self.notes:
            parts.append("<ol>" + "".join(f"<li>{e(n)}</li>" for n in self.notes) + "</ol>")
        parts += [c.as_html() for c in self.children]
        parts.append("</div>")
        return "".join(parts)


class Summary(str):
    """A plain-text report (a ``str``) that renders as HTML in a notebook.

    Parameters
    ----------
    section : Section
        What to render.

    Examples
    --------
    >>> s = Summary(Section("fit", lines=("tau 2.29 s",)))
    >>> print(s)
    fit
      tau 2.29 s
    >>> s._repr_html_().startswith("<div")
    True
    """

    section: Section

    def __new__(cls, section: Section) -> Summary:
        obj = super().__new__(cls, section.as_text())
        obj.section = section
        return obj

    def __repr__(self) -> str:
        return str.__str__(self)

    def _repr_html_(self) -> str:
        return self.section.as_html()
