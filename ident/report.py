"""report: figures and one self-contained HTML report of an identification and its checks.

Figures (each a :class:`matplotlib.figure.Figure`, drawn with the Agg canvas and no
pyplot, so importing this module never changes a notebook's backend):

- :func:`fit_figure`: per entity, the measured velocity (or a table's output) with
  the fitted model, segment boundaries and module-active stretches marked, and the
  residuals below;
- :func:`acf_figure`: per entity, the residual autocorrelation over lags 1..25
  with the per-lag 99 % bounds ``±2.58/sqrt(N)``;
- :func:`fleet_figure`: per fleet, VMAX against maximum acceleration, each ship a
  labelled point, in the manner of the seed's Figure I-4 (bare hulls) and, with
  ``module="afterburner"``, of its Figure I-5 (afterburner active).

:func:`write_report` writes one HTML file with every figure embedded as a base64
PNG drawn at twice its shown size, so it stays sharp on high-DPI screens (no
external links, scripts or style sheets): a summary table, the fleet
figures, then per entity its parameters, figures, checks and numbered notes. It
writes atomically (a temporary file renamed into place) and, with ``png_dir``, each
figure as a PNG file too (:func:`ident.atomic.write_atomic`).

The stage is five modules: :mod:`ident.report_figures` (the figures of one entity),
:mod:`ident.report_fleet` (the fleet figure), :mod:`ident.report_render` (drawing and
PNG encoding, fast for a figure redrawn per entity), :mod:`ident.report_text` (the
figures' canvas: text at whole pixels, a repeated text's pixels pasted) and this one
(the HTML assembly and writing), which re-exports every public name of the others
(imported, with matplotlib, on first use). matplotlib is imported in these five
modules and nowhere else in the package. With ``jobs``, the fleet figures and the entities' figures (in
chunks) are drawn over the worker pool of :mod:`ident.parallel` and this process
never imports matplotlib (the same PNGs as in one process).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import importlib
import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ident import model
from ident.atomic import write_atomic
from ident.errors import OutputError
from ident.report_render import DPI, _label, _render_all
from ident.report_render import PIXEL_RATIO as PIXEL_RATIO
from ident.report_render import POOL_MIN_ENTITIES as POOL_MIN_ENTITIES
from ident.results import EntityResult, Identification

if TYPE_CHECKING:
    from ident.report_render import _Rendered
    from ident.validate import EntityValidation, ValidationReport

#: The figure names re-exported from the modules that draw them, imported (with
#: matplotlib) on first use: a report whose figures are drawn in worker processes
#: never imports matplotlib here.
_DRAWING = {
    **dict.fromkeys(
        ("ACF_LAGS", "MAX_BOUNDARIES", "MAX_DRAW_POINTS", "acf_figure", "entity_figures",
         "fit_figure"),
        "ident.report_figures",
    ),
    "figure_png": "ident.report_render",
    **dict.fromkeys(("MAX_LABELS", "fleet_figure", "fleet_figures"), "ident.report_fleet"),
}  # fmt: skip

__all__ = sorted(["DPI", "PIXEL_RATIO", "render_report", "write_report", *_DRAWING])


def __getattr__(name: str):
    module = _DRAWING.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_DRAWING})


# --------------------------------------------------------------------------- HTML

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;
 margin:1.5em auto;max-width:1100px;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em;margin-bottom:.2em} h2{border-bottom:1px solid #ccc;margin-top:1.6em}
h3{margin-bottom:.3em} table{border-collapse:collapse;margin:.5em 0 1em;font-size:.88em}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:right;vertical-align:top;
 white-space:nowrap}
th{background:#f2f2f2} td.l,th.l{text-align:left;white-space:normal}
.pass{background:#e3f4e1;color:#1d5e1a} .fail{background:#fbe0df;color:#8a1c17;font-weight:600}
.na{color:#888} img{max-width:100%;height:auto;display:block;margin:.4em 0}
section.entity{border-top:2px solid #888;margin-top:2em;padding-top:.3em}
.verdict{display:inline-block;padding:.1em .6em;border-radius:.3em}
details{margin:.5em 0} summary{cursor:pointer;color:#345} .small{font-size:.85em;color:#555}
ol.notes li{margin:.15em 0}
"""


#: Column headings of the checks in the summary table (the full name is the tooltip).
_SHORT = {
    "fit_percent": "fit %",
    "whiteness": "white",
    "model_order": "order",
    "symmetry": "sym.",
    "module_mass_consistency": "module mass",
    "declared_attributes": "declared",
    "integration_scheme": "scheme",
    "align_time": "align",
}


def _esc(x: object) -> str:
    """HTML-escaped text in which a value ``a ± b`` never breaks across lines."""
    return html.escape(str(x), quote=True).replace(" ± ", "\u00a0±\u00a0")


def _num(x: object, spec: str = ".4g") -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float, np.floating, np.integer)):
        xf = float(x)
        if not math.isfinite(xf):
            return "–"
        return format(xf, spec)
    if isinstance(x, (list, tuple)):
        return ", ".join(_num(v, spec) for v in x)
    return str(x)


def _est(est, spec: str = ".4g") -> str:
    if est is None:
        return "–"
    if est.value is None:
        return f"&lt; {_num(est.upper_bound, spec)}" if est.upper_bound is not None else "n/a"
    s = _num(est.value, spec)
    if est.stderr is not None and math.isfinite(est.stderr):
        s += f"\u00a0±\u00a0{est.stderr:.2g}"  # non-breaking: a value never wraps
    return s


def _verdict(passed: object) -> tuple[str, str]:
    if passed is True:
        return "pass", "pass"
    if passed is False:
        return "fail", "FAIL"
    return "na", "n/a"


def _img(r: _Rendered) -> str:
    """An embedded PNG shown at its CSS size (its pixels are PIXEL_RATIO times more)."""
    data = base64.b64encode(r.png).decode("ascii")
    return (
        f'<img alt="{_esc(r.alt)}" width="{r.width}" height="{r.height}" '
        f'src="data:image/png;base64,{data}">'
    )


def _checks_of(
    validation_report: ValidationReport | None,
) -> dict[tuple[str, str], EntityValidation]:
    """Validation results by (file path, entity)."""
    out: dict[tuple[str, str], EntityValidation] = {}
    if validation_report is None:
        return out
    for f in getattr(validation_report, "files", ()) or ():
        path = str(getattr(f, "path", ""))
        for e in getattr(f, "entities", ()) or ():
            out[(path, str(getattr(e, "entity", "")))] = e
    return out


def _check_names(checked: Iterable[object]) -> list[str]:
    names: list[str] = []
    for e in checked:
        for c in getattr(e, "checks", ()) or ():
            if c.name not in names:
                names.append(c.name)
    return names


def _entity_passed(ev) -> object:
    if ev is None:
        return None
    passed = getattr(ev, "passed", None)
    if passed is not None:
        return passed
    verdicts = [c.passed for c in getattr(ev, "checks", ()) or ()]
    return not any(v is False for v in verdicts)


def _vmax_heading(identification: Identification) -> str:
    kinds = {e.kind for _p, e in identification.entities()}
    if kinds == {"table"}:
        return "gain K"
    return "VMAX [m/s] / gain K" if "table" in kinds else "VMAX [m/s]"


def _summary_row(e: EntityResult) -> list[str]:
    c = e.configurations[0] if e.configurations else None
    if c is None:
        return ["–"] * 5
    if e.kind == "table":
        gain = _est(c.gain) if c.gain is not None else "–"
        return [_est(c.tau_s), gain, "–", "–", "–"]
    return [
        _est(c.tau_s),
        _est(c.vmax_mps),
        _est(c.max_accel_mps2),
        _est(e.inertia_modifier),
        _est(e.mass_kg, ".5g"),
    ]


def _parameters_table(e: EntityResult) -> str:
    rows = []
    if e.kind == "table":
        head = ["configuration", "tau [s]", "gain K", "dead time [s]", "segments", "samples"]
        for c in e.configurations:
            rows.append(
                [
                    "(process)",
                    _est(c.tau_s),
                    _est(c.gain),
                    _est(c.dead_time_s),
                    str(c.n_segments),
                    str(c.n_samples),
                ]
            )
    else:
        head = [
            "modules",
            "tau [s]",
            "VMAX [m/s]",
            "a_max [m/s²]",
            "align [s]",
            "segments",
            "samples",
        ]
        for c in e.configurations:
            align = _num(model.align_time(c.tau_s.value)) if c.tau_s.value is not None else "–"
            rows.append(
                [
                    _esc(", ".join(c.modules) or "(hull)"),
                    _est(c.tau_s),
                    _est(c.vmax_mps),
                    _est(c.max_accel_mps2),
                    align,
                    str(c.n_segments),
                    str(c.n_samples),
                ]
            )
    out = ["<table><tr>" + "".join(f"<th>{_esc(h)}</th>" for h in head) + "</tr>"]
    for r in rows:
        out.append(
            "<tr><td class=l>" + r[0] + "</td>" + "".join(f"<td>{x}</td>" for x in r[1:]) + "</tr>"
        )
    out.append("</table>")
    extra = []
    if e.kind != "table":
        for label, est, unit, spec in (
            ("dead time", e.dead_time_s, "s", ".3g"),
            ("inertia modifier", e.inertia_modifier, "s/Mkg", ".4g"),
            ("mass (from tau)", e.mass_kg, "kg", ".5g"),
            ("mass (from speed)", e.mass_kg_from_speed, "kg", ".5g"),
        ):
            extra.append(
                f"<tr><th class=l>{label}</th><td>{_est(est, spec)}</td><td class=l>{unit}</td></tr>"
            )
    if e.fit is not None:
        extra.append(
            f"<tr><th class=l>residual rms</th><td>{_num(e.fit.sigma)}</td>"
            f"<td class=l>{_esc(e.units)} over {e.fit.n_obs} values</td></tr>"
        )
    if e.timing:
        t = e.timing + (f" (tick {e.tick_s:g} s)" if e.tick_s else "")
        extra.append(f"<tr><th class=l>timing</th><td class=l colspan=2>{_esc(t)}</td></tr>")
    declared = {k: v for k, v in (e.attributes or {}).items() if v is not None}
    if declared:
        text = ", ".join(f"{k} {_num(v, '.6g')}" for k, v in declared.items())
        extra.append(f"<tr><th class=l>declared</th><td class=l colspan=2>{_esc(text)}</td></tr>")
    if extra:
        out.append("<table>" + "".join(extra) + "</table>")
    return "\n".join(out)


def _checks_table(ev) -> str:
    checks = list(getattr(ev, "checks", ()) or ()) if ev is not None else []
    if not checks:
        return "<p class=na>no checks</p>"
    out = [
        "<table><tr><th class=l>check</th><th>value</th><th>threshold</th>"
        "<th>verdict</th><th class=l>detail</th></tr>"
    ]
    for c in checks:
        cls, word = _verdict(c.passed)
        out.append(
            f"<tr><td class=l>{_esc(c.name)}</td><td>{_esc(_num(c.value))}</td>"
            f"<td>{_esc(_num(c.threshold))}</td><td class={cls}>{word}</td>"
            f"<td class=l>{_esc(getattr(c, 'detail', '') or '')}</td></tr>"
        )
    out.append("</table>")
    return "\n".join(out)


def _events_table(e: EntityResult) -> str:
    """What the data showed besides first-order motion: kind, when, size, detail."""
    events = [ev.to_dict() if hasattr(ev, "to_dict") else dict(ev) for ev in e.events]
    if not events:
        return ""

    def when(x) -> str:
        return "" if x is None else f"{x:.6g}"

    def detail(d) -> str:
        if not isinstance(d, dict):
            return _esc(str(d))
        return _esc(", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                              for k, v in d.items()))  # fmt: skip

    rows = "".join(
        f"<tr><td class=l>{_esc(str(ev.get('kind', '')))}</td>"
        f"<td>{when(ev.get('t_start_s'))}</td><td>{when(ev.get('t_end_s'))}</td>"
        f"<td class=l>{detail(ev.get('detail'))}</td></tr>"
        for ev in events
    )
    return (
        f"<h4>Events ({len(events)})</h4><table><tr><th class=l>kind</th>"
        "<th>start [s]</th><th>end [s]</th><th class=l>detail</th></tr>" + rows + "</table>"
    )


def _segments_table(e: EntityResult) -> str:
    if not e.segments:
        return ""
    out = [
        f"<details><summary>{len(e.segments)} segments</summary><table><tr>"
        "<th>start [s]</th><th>end [s]</th><th class=l>command</th><th class=l>modules</th>"
        f"<th>samples</th><th>rms{f' [{_esc(e.units)}]' if e.units else ''}</th>"
        "<th class=l>status</th></tr>"
    ]
    for s in e.segments:
        if s.direction:
            still = not s.speed_fraction or not any(s.direction)
            cmd = (
                "stop"
                if still
                else f"{_num(s.speed_fraction, '.3g')} × ({_num(s.direction, '.3g')})"
            )
            if s.mode and not (still and s.mode == "stop"):
                cmd += f" ({s.mode})"
        else:
            cmd = s.detail if e.kind == "table" else ""
        status = s.status + (f": {s.detail}" if s.detail and s.status != "ok" else "")
        out.append(
            f"<tr><td>{_num(s.t_start_s, '.5g')}</td><td>{_num(s.t_end_s, '.5g')}</td>"
            f"<td class=l>{_esc(cmd)}</td><td class=l>{_esc(', '.join(s.modules))}</td>"
            f"<td>{s.n_samples}</td><td>{_num(s.rms_residual, '.3g')}</td>"
            f"<td class=l>{_esc(status)}</td></tr>"
        )
    out.append("</table></details>")
    return "\n".join(out)


def render_report(
    identification: Identification,
    validation_report: ValidationReport | None = None,
    *,
    title: str = "ident report",
    dpi: int = DPI,
    file_errors: Sequence[tuple[str, str]] = (),
    jobs: int | None = 1,
    _rendered: tuple | None = None,
) -> str:
    """The report as one self-contained HTML document (see :func:`write_report`)."""
    fleet, per_entity = _rendered or _render_all(identification, dpi, jobs=jobs)
    checked = _checks_of(validation_report)
    entities = identification.entities()
    evs = [checked.get((str(p), e.entity)) for p, e in entities]
    names = _check_names(ev for ev in evs if ev is not None)
    overall = getattr(validation_report, "passed", None) if validation_report is not None else None

    from ident import __version__

    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_esc(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_esc(title)}</h1>",
        f"<p class=small>ident {_esc(__version__)}, {now}; "
        f"{len(identification.files)} file(s), {len(entities)} entit{'y' if len(entities) == 1 else 'ies'}"
        "</p>",
    ]
    if overall is not None:
        cls, word = _verdict(bool(overall))
        n_pass = sum(1 for ev in evs if _entity_passed(ev) is True)
        parts.append(
            f"<p>verdict: <span class='verdict {cls}'>{word}</span> "
            f"({n_pass} of {len(entities)} entities pass every check)</p>"
        )
    parts.append("<ul class=small>")
    for f in identification.files:
        n = len(f.entities)
        parts.append(f"<li>{_esc(f.path)}: {n} entit{'y' if n == 1 else 'ies'}</li>")
        for w in f.warnings:
            parts.append(f"<li class=fail>warning: {_esc(w)}</li>")
    for path, message in file_errors:
        parts.append(f"<li class=fail>{_esc(path)}: not processed: {_esc(message)}</li>")
    parts.append("</ul>")

    # summary table
    multi_file = len(identification.files) > 1
    head = (["file"] if multi_file else []) + [
        "entity",
        "tau [s]",
        _vmax_heading(identification),
        "a_max [m/s²]",
        "I [s/Mkg]",
        "mass [kg]",
    ]
    parts.append("<h2>Summary</h2><table><tr>")
    parts.append("".join(f"<th class=l>{_esc(h)}</th>" for h in head[: 1 + multi_file]))
    parts.append("".join(f"<th>{_esc(h)}</th>" for h in head[1 + multi_file :]))
    parts.append("".join(f"<th title='{_esc(n)}'>{_esc(_SHORT.get(n, n))}</th>" for n in names))
    if names:
        parts.append("<th>verdict</th>")
    parts.append("</tr>")
    for n, ((path, e), ev) in enumerate(zip(entities, evs, strict=True)):
        row = "<tr>"
        if multi_file:
            row += f"<td class=l>{_esc(Path(path).name)}</td>"
        row += f"<td class=l><a href='#e{n}'>{_esc(_label(e))}</a></td>"
        row += "".join(f"<td>{x}</td>" for x in _summary_row(e))
        if names:
            by_name = {c.name: c for c in (getattr(ev, "checks", ()) or ())}
            for name in names:
                c = by_name.get(name)
                cls, word = _verdict(c.passed if c is not None else None)
                row += f"<td class={cls} title='{_esc(getattr(c, 'detail', '') or '')}'>{word}</td>"
            cls, word = _verdict(_entity_passed(ev))
            row += f"<td class={cls}>{word}</td>"
        parts.append(row + "</tr>")
    parts.append("</table>")

    if fleet:
        parts.append("<h2>Fleet</h2>")
        parts.append(
            "<p class=small>VMAX against maximum acceleration VMAX/τ, as in the seed "
            "article's Figures I-4 (hulls) and I-5 (afterburner active); filled: fitted, "
            "open: from the declared attributes; dashed: constant τ.</p>"
        )
        for r in fleet:
            parts.append(_img(r))

    parts.append("<h2>Entities</h2>")
    for n, ((path, e), ev) in enumerate(zip(entities, evs, strict=True)):
        cls, word = _verdict(_entity_passed(ev))
        badge = (
            f" <span class='verdict {cls}'>{word}</span>" if validation_report is not None else ""
        )
        parts.append(f"<section class=entity id='e{n}'>")
        parts.append(
            f"<h3>{_esc(_label(e))}{badge}</h3>"
            f"<p class=small>{_esc(path)} · {_esc(e.kind)}, {_esc(e.measured)}"
            + (f" in {_esc(e.units)}" if e.units else "")
            + "</p>"
        )
        parts.append(_parameters_table(e))
        parts.append(_events_table(e))
        figs = per_entity.get(n, [])
        if figs:
            for r in figs:
                parts.append(_img(r))
        else:
            parts.append("<p class=na>no figure: the entity was not fitted</p>")
        if validation_report is not None:
            parts.append("<h4>Checks</h4>" + _checks_table(ev))
        notes = list(e.notes) + [str(x) for x in (getattr(ev, "notes", ()) or ())]
        if notes:
            parts.append(
                "<h4>Notes</h4><ol class=notes>"
                + "".join(f"<li>{_esc(x)}</li>" for x in notes)
                + "</ol>"
            )
        parts.append(_segments_table(e))
        parts.append("</section>")
    parts.append("</body></html>\n")
    return "\n".join(parts)


def write_report(
    identification: Identification,
    validation_report: ValidationReport | None = None,
    path: str | os.PathLike = "report.html",
    png_dir: str | os.PathLike | None = None,
    *,
    title: str = "ident report",
    dpi: int = DPI,
    progress: bool = False,
    file_errors: Sequence[tuple[str, str]] = (),
    jobs: int | None = 1,
) -> Path:
    """Write the HTML report (and, with ``png_dir``, each figure as a PNG file).

    Parameters
    ----------
    identification : Identification
        What :func:`ident.identify` returned.
    validation_report : ValidationReport, optional
        What :func:`ident.validate.validate_identification` returned; its checks go
        into the summary table and each entity's section. Without it the report has
        the fits and figures only.
    path : str or PathLike
        The HTML file; written whole or not at all (a temporary file renamed into
        place).
    png_dir : str or PathLike, optional
        Also write every figure here as a PNG (the directory is created).
    title : str
    dpi : int
        Display resolution of the figures, CSS pixels per inch of figure size; each
        PNG has ``PIXEL_RATIO`` times as many pixels each way (sharp on high-DPI
        screens).
    progress : bool
        A progress bar (tqdm, on stderr) over the entities while their figures render.
    file_errors : sequence of (path, message)
        Files given but not processed (bad input), listed with the files.
    jobs : int or None
        Worker processes drawing the figures (:func:`ident.parallel.run_each`;
        ``None``: the machine's cores); at least :data:`POOL_MIN_ENTITIES` entities per
        worker, else this process draws them. The figures are the same either way.

    Returns
    -------
    Path
        The HTML file written.

    Raises
    ------
    OutputError
        The report or a PNG cannot be written (one line naming the file); nothing
        is left half-written.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():  # fail before the (slow) rendering
        raise OutputError(f"{path}: cannot write output (no directory {parent})")
    rendered = _render_all(identification, dpi, progress, jobs)
    text = render_report(
        identification,
        validation_report,
        title=title,
        dpi=dpi,
        file_errors=file_errors,
        _rendered=rendered,
    )
    if png_dir is not None:
        out = Path(png_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(
                f"{out}: cannot create the PNG directory ({exc.strerror or exc})"
            ) from exc
        fleet, per_entity = rendered
        for r in [*fleet, *(r for rs in per_entity.values() for r in rs)]:
            write_atomic(out / r.name, r.png)
    write_atomic(path, text.encode("utf-8"))
    return path
