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
figure as a PNG file too.

matplotlib is imported here and nowhere else in the package.
"""

from __future__ import annotations

import base64
import contextlib
import datetime as _dt
import html
import io
import math
import os
import re
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from numpy.typing import NDArray

from ident import model
from ident.errors import LogReadError
from ident.results import ConfigurationResult, EntityResult, Identification

if TYPE_CHECKING:
    from ident.validate import EntityValidation, ValidationReport

__all__ = [
    "DPI",
    "acf_figure",
    "entity_figures",
    "figure_png",
    "fit_figure",
    "fleet_figure",
    "fleet_figures",
    "render_report",
    "write_report",
]

#: Display resolution of the figures, CSS pixels per inch of figure size (modest: a
#: 20-ship fleet's report stays a few MB).
DPI = 80
#: Device pixels per CSS pixel of the PNGs: the image is drawn at ``DPI * PIXEL_RATIO``
#: and shown at ``DPI``, so it stays sharp on high-DPI ("retina") screens.
PIXEL_RATIO = 2
#: Lags of the residual autocorrelation figure.
ACF_LAGS = 25
#: Above this many segments their boundaries are not drawn (an orbit commands every tick).
MAX_BOUNDARIES = 40
#: Most samples of one trace drawn in a figure (longer traces: a min/max envelope).
MAX_DRAW_POINTS = 3000

_AXIS_COLOURS = ("tab:blue", "tab:orange", "tab:green")
_MODULE_COLOUR = "#f6d7a7"
_IDLE_COLOUR = "#e6e6e6"


def _new_figure(
    width_in: float,
    height_in: float,
    *,
    left: float = 0.9,
    right: float = 0.25,
    bottom: float = 0.5,
    top: float = 0.35,
    hspace: float = 0.45,
) -> Figure:
    """A figure on an Agg canvas with fixed margins in inches (fast: no layout engine).

    Its dpi is the one the report renders at, so saving it needs no second layout.
    """
    fig = Figure(figsize=(width_in, height_in), dpi=DPI * PIXEL_RATIO)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(
        left=left / width_in,
        right=1 - right / width_in,
        bottom=bottom / height_in,
        top=1 - top / height_in,
        hspace=hspace,
    )
    return fig


def figure_png(fig: Figure, dpi: float | None = None) -> bytes:
    """The figure as PNG bytes, at ``dpi`` (default ``DPI * PIXEL_RATIO``).

    zlib level 3: about two thirds of the default level's encoding time for ~10 %
    more bytes.
    """
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi or DPI * PIXEL_RATIO, pil_kwargs={"compress_level": 3})
    return buf.getvalue()


def _fixed_layout(fig: Figure) -> None:
    """Pin titles, axis labels and tick counts of a figure's axes (fixed margins).

    matplotlib otherwise measures every tick label at every draw to place the titles
    and axis labels, a good part of the drawing time of a small figure.
    """
    from matplotlib.ticker import MaxNLocator

    w_in, h_in = fig.get_size_inches()
    for ax in fig.axes:
        box = ax.get_position()
        ax.yaxis.set_label_coords(-0.62 / (box.width * w_in), 0.5)
        ax.xaxis.set_label_coords(0.5, -0.3 / (box.height * h_in))
        ax.xaxis.set_major_locator(MaxNLocator(nbins=8, steps=[1, 2, 2.5, 5, 10]))
        ax.yaxis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))


def _title(ax, text: str, fontsize: float) -> None:
    """A title at a fixed height above the axes (no tick-label measuring)."""
    ax.set_title(text, fontsize=fontsize, y=1.0, pad=5.0)


def _reuse(fig: Figure | None, layout: str, make) -> tuple[Figure, list]:
    """``fig`` emptied for redrawing when it was made for ``layout``, else ``make()``.

    Reusing a figure keeps its axes, ticks and text caches (most of the cost of a
    small figure); every data artist, title and legend goes, and the data limits are
    reset so the next entity's autoscaling starts afresh.
    """
    if fig is not None and getattr(fig, "_ident_layout", None) == layout:
        for ax in fig.axes:
            for artist in [*ax.lines, *ax.collections, *ax.patches, *ax.texts]:
                artist.remove()
            if ax.get_legend() is not None:
                ax.get_legend().remove()
            _title(ax, "", 10)
            ax.relim()
            ax.set_autoscale_on(True)
        return fig, list(fig.axes)
    fig = make()
    _fixed_layout(fig)
    fig._ident_layout = layout
    return fig, list(fig.axes)


# --------------------------------------------------------------------------- per entity


def _label(entity: EntityResult) -> str:
    name = entity.attributes.get("type_name") if entity.attributes else None
    return f"{entity.entity} ({name})" if name and name != entity.entity else entity.entity


def _table_roles(entity: EntityResult) -> tuple[str, str, float]:
    """Input name, output name and the input's initial value of a table entity."""
    for note in entity.notes:
        m = re.search(r"u0 = (\S+) \((.+) -> (.+)\)", note)
        if m:
            with contextlib.suppress(ValueError):
                return m.group(2), m.group(3), float(m.group(1))
    return "input", entity.entity, 0.0


def _model_velocity(t: NDArray, x_model: NDArray, stretch: NDArray) -> NDArray:
    """Velocity of the fitted position model (its time derivative, per stretch)."""
    v = np.full_like(x_model, np.nan)
    for s in np.unique(stretch):
        idx = np.flatnonzero(stretch == s)
        if idx.size >= 2:
            v[idx] = np.gradient(x_model[idx], t[idx], axis=0)
    return v


def _smoothed_velocity(t: NDArray, y: NDArray) -> NDArray | None:
    """The smoother's velocity for a position-only trace (for display only)."""
    from ident.errors import IdentError
    from ident.smooth import smooth

    try:
        return np.asarray(smooth(t, position=y).velocity, dtype=float)
    except (IdentError, ValueError, np.linalg.LinAlgError):
        return None


def _mark_segments(axes: Sequence, entity: EntityResult) -> None:
    """Shade module-active and not-modelled stretches; draw segment boundaries.

    Each kind of mark is one collection per axes (an orbit has a segment per tick):
    drawn over the full height, in axes coordinates vertically, without touching the
    data limits.
    """
    segs = [s for s in entity.segments if math.isfinite(s.t_start_s)]
    spans: dict[tuple[str, str], list[tuple[float, float]]] = {}
    bounds: list[float] = []
    for i, s in enumerate(segs):
        end = s.t_end_s if math.isfinite(s.t_end_s) and s.t_end_s > s.t_start_s else None
        if end is None and i + 1 < len(segs):
            end = segs[i + 1].t_start_s
        if s.modules and end is not None:
            spans.setdefault((_MODULE_COLOUR, " + ".join(s.modules)), []).append((s.t_start_s, end))
        elif s.status == "no_command" and end is not None:
            spans.setdefault((_IDLE_COLOUR, "no command yet"), []).append((s.t_start_s, end))
        if i > 0:
            bounds.append(s.t_start_s)
    draw_lines = len(segs) <= MAX_BOUNDARIES
    for ax in axes:
        where = ax.get_xaxis_transform()  # x in data, y in axes coordinates
        for (colour, label), xs in spans.items():
            verts = [[(x0, 0.0), (x0, 1.0), (x1, 1.0), (x1, 0.0)] for x0, x1 in xs]
            coll = PolyCollection(
                verts,
                facecolors=colour,
                edgecolors="none",
                transform=where,
                zorder=0,
                label=label if ax is axes[0] else None,
            )
            ax.add_collection(coll, autolim=False)
        if draw_lines and bounds:
            lines = LineCollection(
                [[(x, 0.0), (x, 1.0)] for x in bounds],
                colors="0.55",
                linewidths=0.7,
                linestyles=":",
                transform=where,
                zorder=1,
            )
            ax.add_collection(lines, autolim=False)


def fit_figure(entity: EntityResult, *, reuse: Figure | None = None) -> Figure | None:
    """Measured data with the fitted model, and the residuals, of one entity.

    Ships: each moving axis of the velocity (points: measured; lines: the model),
    segment boundaries dotted, module-active stretches shaded. For a position-only
    trace the velocity shown is the smoother's (points) and the model's derivative
    (lines), and the residuals are in position. Tables: the output with the model,
    the input, and the residuals.

    Parameters
    ----------
    entity : EntityResult
    reuse : Figure, optional
        A figure this function returned before: it is emptied and drawn into when its
        layout fits (faster than a new one; the figure returned before is then gone).

    Returns
    -------
    Figure or None
        None when the entity was not fitted.
    """
    ex, res = entity.experiment, entity.fit
    if ex is None or res is None or res.yhat is None:
        return None
    t = np.asarray(ex.t, dtype=float)
    y = np.asarray(ex.y, dtype=float)
    yhat = np.asarray(res.yhat, dtype=float)
    resid = np.asarray(res.residuals, dtype=float)
    if entity.kind == "table":
        return _table_figure(entity, t, y[:, 0], yhat[:, 0], resid[:, 0], reuse)

    def make() -> Figure:
        fig = _new_figure(9.0, 5.0, right=1.9, top=0.55, hspace=0.3)
        fig.subplots(2, 1, sharex=True, height_ratios=(2.3, 1.0))
        return fig

    fig, (ax, axr) = _reuse(reuse, "ship_fit", make)
    position = ex.measured == "position"
    if position:
        shown = _smoothed_velocity(t, y)
        model_v = _model_velocity(t, yhat, np.asarray(ex.sample_stretch))
        names = ("vx", "vy", "vz")
        how = "points: velocity smoothed from the measured positions"
    else:
        shown, model_v = y, yhat
        names = ("vx", "vy", "vz") if y.shape[1] == 3 else ("speed",) * y.shape[1]
        how = "points: measured"
    moving = _moving(model_v)
    marker = 2.5 if t.size > 400 else 3.5
    handles = []
    for j in moving:
        c = _AXIS_COLOURS[j % 3]
        if shown is not None:
            k = _draw_index(shown[:, j])
            ax.plot(t[k], shown[k, j], ".", ms=marker, color=c, alpha=0.6)
        k = _draw_index(model_v[:, j])
        ax.plot(t[k], model_v[k, j], "-", lw=0.9, color="k", zorder=3)
        handles.append(Line2D([], [], color=c, marker="o", ms=4, lw=0, label=names[j]))
    handles.append(Line2D([], [], color="k", lw=0.9, label="model"))
    ax.set_ylabel("velocity [m/s]")
    _mark_segments([ax, axr], entity)
    for j in range(resid.shape[1]):
        ok = np.isfinite(resid[:, j])
        if ok.any():
            k = np.flatnonzero(ok)[_draw_index(resid[ok, j])]
            axr.plot(t[k], resid[k, j], ".", ms=marker, color=_AXIS_COLOURS[j % 3], alpha=0.7)
    axr.axhline(0.0, color="k", lw=0.6)
    runit = "m" if position else "m/s"
    axr.set_ylabel(f"residual [{runit}]")
    axr.set_xlabel("time [s]")
    title = f"{_label(entity)}: {entity.measured}"
    hull = entity.configurations[0] if entity.configurations else None
    if hull is not None and hull.tau_s.value is not None:
        title += f"; tau {hull.tau_s.value:.4g} s"
        if hull.vmax_mps is not None and hull.vmax_mps.value is not None:
            title += f", VMAX {hull.vmax_mps.value:.4g} m/s"
    _title(ax, f"{title}\n({how}; black: fitted model)", 10)
    _title(
        axr,
        f"residuals: rms {res.sigma:.3g} {runit}"
        + (" (noise-free data: rounding error)" if _noise_free(entity) else ""),
        9,
    )
    _legend(ax, handles, outside=True)
    return fig


def _draw_index(y: NDArray, max_points: int | None = None) -> NDArray:
    """Indices of the samples of a trace to draw (for drawing only, never statistics).

    All of them up to ``max_points`` (default :data:`MAX_DRAW_POINTS`); beyond, the
    trace is cut into ``max_points // 3`` runs of consecutive samples and each run is
    drawn by its first sample, its minimum and its maximum: the drawn envelope and
    every extreme (an outlier) stay as they are, at a fixed cost per figure.
    """
    limit = MAX_DRAW_POINTS if max_points is None else max_points
    n = y.shape[0]
    if n <= limit:
        return np.arange(n)
    runs = max(limit // 3, 1)
    edges = np.linspace(0, n, runs + 1).astype(np.intp)
    keep = [edges[:-1]]
    filled = np.where(np.isfinite(y), y, np.nan)
    lo = np.full(runs, -1, dtype=np.intp)
    hi = np.full(runs, -1, dtype=np.intp)
    for r in range(runs):
        part = filled[edges[r] : edges[r + 1]]
        if np.isfinite(part).any():
            lo[r] = edges[r] + int(np.nanargmin(part))
            hi[r] = edges[r] + int(np.nanargmax(part))
    keep += [lo[lo >= 0], hi[hi >= 0]]
    return np.unique(np.concatenate(keep))


def _moving(yhat: NDArray) -> list[int]:
    """Axes along which the model moves by more than 2 % of the largest movement."""
    span = np.array([_span(yhat[:, j]) for j in range(yhat.shape[1])])
    top = float(span.max()) if span.size else 0.0
    return [j for j in range(span.size) if span[j] > 0.02 * top] or list(range(span.size))


def _axis_name(entity: EntityResult, axis: int) -> str:
    if entity.kind == "table":
        return "residuals"
    ex = entity.experiment
    if ex is not None and ex.k == 3:
        return ("vx", "vy", "vz")[axis] if ex.measured == "velocity" else ("x", "y", "z")[axis]
    return entity.measured


def _span(x: NDArray) -> float:
    x = x[np.isfinite(x)]
    return float(np.ptp(x)) if x.size else 0.0


def _noise_free(entity: EntityResult) -> bool:
    ex, res = entity.experiment, entity.fit
    if ex is None or res is None:
        return False
    y = np.asarray(ex.y, dtype=float)
    scale = float(np.sqrt(np.nanmean(y**2))) or 1.0
    return bool(res.sigma < 1e-9 * scale)


def _legend(ax, extra: Sequence = (), *, outside: bool = False) -> None:
    handles, _labels = ax.get_legend_handles_labels()
    handles = [*extra, *handles]
    if not handles:
        return
    if outside:
        ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        ax.legend(handles=handles, fontsize=8, loc="best", framealpha=0.85)


def _table_figure(
    entity: EntityResult,
    t: NDArray,
    y: NDArray,
    yhat: NDArray,
    resid: NDArray,
    reuse: Figure | None = None,
) -> Figure:
    ex = entity.experiment
    in_name, out_name, u0 = _table_roles(entity)

    def make() -> Figure:
        fig = _new_figure(9.0, 6.0, right=1.9, hspace=0.35)
        fig.subplots(3, 1, sharex=True, height_ratios=(2.2, 1.0, 1.0))
        return fig

    fig, (ax, axu, axr) = _reuse(reuse, "table_fit", make)
    k = _draw_index(y)
    ax.plot(t[k], y[k], ".", ms=3, color="tab:blue", alpha=0.6, label=f"{out_name} measured")
    k = _draw_index(yhat)
    ax.plot(t[k], yhat[k], "-", lw=1.4, color="tab:red", label=f"{out_name} model")
    ax.set_ylabel(out_name)
    T = np.asarray(ex.change_times, dtype=float)
    u = np.asarray(ex.w, dtype=float)[:, 0] + u0
    axu.step(np.r_[T, t[-1]], np.r_[u, u[-1]], where="post", color="k", lw=1.2)
    axu.set_ylabel(in_name)
    _mark_segments([ax, axu, axr], entity)
    k = _draw_index(resid)
    axr.plot(t[k], resid[k], ".", ms=3, color="tab:blue", alpha=0.7)
    axr.axhline(0.0, color="k", lw=0.6)
    axr.set_ylabel("residual")
    axr.set_xlabel("time [s]")
    c = entity.configurations[0]
    parts = []
    if c.gain is not None and c.gain.value is not None:
        parts.append(f"K {c.gain.value:.4g}")
    if c.tau_s.value is not None:
        parts.append(f"tau {c.tau_s.value:.4g} s")
    if c.dead_time_s is not None and c.dead_time_s.value is not None:
        parts.append(f"theta {c.dead_time_s.value:.3g} s")
    _title(
        ax,
        f"{out_name} against {in_name}: first order plus dead time ({', '.join(parts)})",
        11,
    )
    _title(axr, f"residuals: rms {entity.fit.sigma:.3g}", 9)
    _legend(ax, outside=True)
    return fig


def _residual_acf(residuals: NDArray, nlags: int) -> tuple[NDArray, NDArray, float]:
    from ident.validate import residual_acf

    return residual_acf(residuals, nlags=nlags)


def acf_figure(
    entity: EntityResult, nlags: int = ACF_LAGS, *, reuse: Figure | None = None
) -> Figure | None:
    """Residual autocorrelation over lags 1..``nlags`` with the ±2.58/sqrt(N) bounds.

    The bounds are per-lag 99 % limits for white residuals; the whiteness verdict is
    the Ljung-Box test over all lags (:mod:`ident.validate`), not a count of bars
    outside them. Each axis's bars are one collection (one artist, not one per lag).
    ``reuse``: as for :func:`fit_figure`.
    """
    res = entity.fit
    if res is None or res.residuals is None:
        return None
    resid = np.asarray(res.residuals, dtype=float)
    axes = _moving(np.asarray(res.yhat, dtype=float)) if resid.ndim == 2 else [0]
    if resid.ndim == 2:
        resid = resid[:, axes]
    lags, acf, bound = _residual_acf(resid, nlags)
    lags = np.asarray(lags)
    acf = np.asarray(acf, dtype=float)

    def make() -> Figure:
        fig = _new_figure(9.0, 2.9, right=1.9, top=0.4)
        fig.subplots()
        return fig

    fig, (ax,) = _reuse(reuse, "acf", make)
    if acf.ndim == 1:
        acf = acf[:, None]
        names = ("residuals",)
    else:
        names = tuple(_axis_name(entity, a) for a in axes)
    width = 0.8 / acf.shape[1]
    for j in range(acf.shape[1]):
        if not np.isfinite(acf[:, j]).any():
            continue
        _bars(
            ax,
            lags + (j - (acf.shape[1] - 1) / 2) * width,
            acf[:, j],
            width,
            color=_AXIS_COLOURS[axes[j] % 3] if acf.shape[1] > 1 else "tab:blue",
            label=names[j] if acf.shape[1] > 1 else None,
        )
    b = float(np.max(bound)) if np.ndim(bound) else float(bound)
    ax.axhspan(-b, b, color="0.85", zorder=0, label=f"±2.58/√N = ±{b:.3g}")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlim(0.3, float(np.max(lags)) + 0.7)
    ax.set_xlabel("lag [samples]")
    ax.set_ylabel("autocorrelation")
    title = f"{_label(entity)}: residual autocorrelation"
    if _noise_free(entity):
        title += " (noise-free data: residuals are rounding error)"
    _title(ax, title, 10)
    _legend(ax, outside=True)
    return fig


def _bars(ax, x: NDArray, height: NDArray, width: float, *, color, label) -> None:
    """Bars centred on ``x`` from 0 to ``height`` as one PolyCollection."""
    ok = np.isfinite(height)
    x, h = x[ok], height[ok]
    left, right = x - width / 2, x + width / 2
    zero = np.zeros_like(h)
    verts = np.stack(
        [np.c_[left, zero], np.c_[left, h], np.c_[right, h], np.c_[right, zero]], axis=1
    )
    coll = PolyCollection(verts, facecolors=color, edgecolors="none", label=label)
    ax.add_collection(coll)
    ax.update_datalim(np.r_[verts.reshape(-1, 2), [[0.0, 0.0]]])
    ax.autoscale_view()


def entity_figures(
    entity: EntityResult, *, reuse: dict[str, Figure] | None = None
) -> dict[str, Figure]:
    """The figures of one entity: ``{"fit": ..., "acf": ...}`` (empty if not fitted).

    ``reuse``: figures this function returned before, by key, to draw into (see
    :func:`fit_figure`).
    """
    reuse = reuse or {}
    out = {}
    for key, make in (("fit", fit_figure), ("acf", acf_figure)):
        fig = make(entity, reuse=reuse.get(key))
        if fig is not None:
            out[key] = fig
    return out


# --------------------------------------------------------------------------- fleet


@dataclass(frozen=True, slots=True)
class _Point:
    label: str
    a: float
    a_err: float
    v: float
    v_err: float
    mass_kg: float | None
    declared: tuple[float, float] | None  # (a_max, VMAX) from the declared attributes
    module: str = ""


def _pick_configuration(entity: EntityResult, module: str | None) -> ConfigurationResult | None:
    for c in entity.configurations:
        if module is None and not c.modules:
            return c
        if module is not None and len(c.modules) == 1 and module.lower() in c.modules[0].lower():
            return c
    return None


def _declared_point(entity: EntityResult, c: ConfigurationResult) -> tuple[float, float] | None:
    a = entity.attributes or {}
    m, i, v = a.get("mass_kg"), a.get("inertia_modifier"), a.get("max_velocity_mps")
    if not all(isinstance(x, (int, float)) and x > 0 for x in (m, i, v)):
        return None
    if c.modules:
        if not (c.mass_addition_kg > 0 and c.thrust_n > 0 and c.speed_factor > 0):
            return None
        tau = model.propulsion_tau(i, m, c.mass_addition_kg)
        v = model.propulsion_vmax(v, c.speed_factor, c.thrust_n, m, c.mass_addition_kg)
    else:
        tau = model.tau_from_inertia(i, m)
    return model.max_acceleration(v, tau), v


def _fleet_points(identification: Identification, module: str | None) -> list[_Point]:
    points = []
    for _path, e in identification.entities():
        if e.kind != "ship":
            continue
        c = _pick_configuration(e, module)
        if c is None or c.vmax_mps is None or c.vmax_mps.value is None:
            continue
        acc = c.max_accel_mps2
        if acc is None or acc.value is None:
            continue
        name = (e.attributes or {}).get("type_name") or e.entity
        mass = e.mass_kg.value if e.mass_kg is not None and e.mass_kg.value else None
        if mass is None:
            declared = (e.attributes or {}).get("mass_kg")
            mass = float(declared) if isinstance(declared, (int, float)) else None
        points.append(
            _Point(
                str(name),
                float(acc.value),
                float(acc.stderr or 0.0),
                float(c.vmax_mps.value),
                float(c.vmax_mps.stderr or 0.0),
                mass,
                _declared_point(e, c),
                " + ".join(c.modules),
            )
        )
    return points


def _mass_class(mass_kg: float | None) -> str:
    if mass_kg is None or not mass_kg > 0:
        return "mass unknown"
    return f"$M \\sim 10^{{{round(math.log10(mass_kg))}}}$ kg"


_LABEL_SPOTS = (
    (7, 0, "left", "center"),
    (-7, 0, "right", "center"),
    (0, 7, "center", "bottom"),
    (0, -7, "center", "top"),
    (6, 6, "left", "bottom"),
    (6, -6, "left", "top"),
    (-6, 6, "right", "bottom"),
    (-6, -6, "right", "top"),
    (14, 12, "left", "bottom"),
    (14, -12, "left", "top"),
    (-14, 12, "right", "bottom"),
    (-14, -12, "right", "top"),
    (0, 18, "center", "bottom"),
    (0, -18, "center", "top"),
)


def _place_labels(fig: Figure, ax, points: Sequence[_Point]) -> None:
    """Label each point at the first nearby spot that overlaps no other label or point.

    Labels set further out than the nearest ring get a thin leader line.
    """
    renderer = fig.canvas.get_renderer()
    inside = ax.get_window_extent(renderer)
    frame = (inside.x0, inside.y0, inside.x1, inside.y1)
    half = 6.0 * fig.dpi / 72.0
    centres = [ax.transData.transform((p.a, p.v)) for p in points]
    markers = [(x - half, y - half, x + half, y + half) for x, y in centres]
    # the open markers of the declared values are obstacles too (index -1: any label)
    obstacles = [
        (-1, (x - half, y - half, x + half, y + half))
        for x, y in (ax.transData.transform(p.declared) for p in points if p.declared)
    ]
    taken: list[tuple] = []
    # crowded points first: they have the fewest free spots
    crowd = [
        sum(1 for c in centres if abs(c[0] - x) < 60 and abs(c[1] - y) < 30) for x, y in centres
    ]
    for i in sorted(range(len(points)), key=lambda i: -crowd[i]):
        p = points[i]
        chosen = None
        for n, (dx, dy, ha, va) in enumerate(_LABEL_SPOTS):
            far = n >= 8
            txt = ax.annotate(
                p.label,
                (p.a, p.v),
                xytext=(dx, dy),
                textcoords="offset points",
                fontsize=7.5,
                ha=ha,
                va=va,
                arrowprops={
                    "arrowstyle": "-",
                    "color": "0.5",
                    "lw": 0.5,
                    "shrinkA": 0,
                    "shrinkB": 4,
                }
                if far
                else None,
            )
            bb = txt.get_window_extent(renderer)
            box = (bb.x0, bb.y0, bb.x1, bb.y1)
            within = (
                box[0] >= frame[0]
                and box[2] <= frame[2]
                and box[1] >= frame[1]
                and box[3] <= frame[3]
            )
            clash = (
                any(_overlap(box, o) for o in taken)
                or any(_overlap(box, m) for j, m in enumerate(markers) if j != i)
                or any(_overlap(box, m) for _, m in obstacles)
            )
            if within and not clash:
                chosen = box
                break
            txt.remove()
        if chosen is None:  # nowhere free: the first spot, overlapping
            txt = ax.annotate(
                p.label,
                (p.a, p.v),
                xytext=(7, 0),
                textcoords="offset points",
                fontsize=7.5,
                ha="left",
                va="center",
            )
            bb = txt.get_window_extent(renderer)
            chosen = (bb.x0, bb.y0, bb.x1, bb.y1)
        taken.append(chosen)


def _nice_log_ticks(axis, lo: float, hi: float) -> None:
    """Plain-number ticks (1, 2, 3, 5 ... times a power of ten) on a log axis."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    for mantissas in ((1, 1.5, 2, 3, 4, 5, 7), (1, 2, 3, 5), (1, 2, 5), (1,)):
        ticks = [
            m * 10.0**e
            for e in range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
            for m in mantissas
            if lo <= m * 10.0**e <= hi
        ]
        if len(ticks) <= 8:
            break
    axis.set_major_locator(FixedLocator(ticks))
    axis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x:g}"))
    axis.set_minor_formatter(NullFormatter())


def _overlap(a: tuple, b: tuple) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def fleet_figure(identification: Identification, module: str | None = None) -> Figure | None:
    """VMAX against maximum acceleration, each ship a labelled point.

    Parameters
    ----------
    identification : Identification
    module : str, optional
        None: the bare hulls (the seed's Figure I-4). A module name fragment, e.g.
        ``"afterburner"``: each ship's configuration with that module active (its
        Figure I-5).

    Returns
    -------
    Figure or None
        None when no ship has the configuration.

    Notes
    -----
    ``a_max = VMAX / tau``. Filled points are fitted (with their standard errors);
    open points, joined to them, are what the declared ``/ship/attributes`` give
    (``tau = I M / 1e6``, and for a module ``VMAX_mod``, ``tau_mod`` of
    :mod:`ident.model`). Dashed lines are constant time constants. Axes are
    logarithmic when the fleet spans more than a factor of 5.
    """
    points = _fleet_points(identification, module)
    if not points:
        return None
    fig = _new_figure(7.5, 5.8, top=0.55)
    ax = fig.subplots()
    a = np.array([p.a for p in points])
    v = np.array([p.v for p in points])
    decl = [p.declared for p in points if p.declared is not None]
    all_a = np.r_[a, [d[0] for d in decl]]
    all_v = np.r_[v, [d[1] for d in decl]]
    log = all_a.max() > 5 * all_a.min() or all_v.max() > 5 * all_v.min()
    if log:
        ax.set_xscale("log")
        ax.set_yscale("log")
    classes = sorted({_mass_class(p.mass_kg) for p in points})
    for n, cls in enumerate(classes):
        idx = [i for i, p in enumerate(points) if _mass_class(p.mass_kg) == cls]
        ax.errorbar(
            a[idx],
            v[idx],
            xerr=[points[i].a_err for i in idx],
            yerr=[points[i].v_err for i in idx],
            fmt="o",
            ms=6,
            color=f"C{n}",
            ecolor="0.3",
            elinewidth=0.8,
            capsize=2,
            label=f"fitted, {cls}",
            zorder=3,
        )
    shown_decl = False
    for p in points:
        if p.declared is None:
            continue
        da, dv = p.declared
        moved = abs(da - p.a) > 0.002 * p.a or abs(dv - p.v) > 0.002 * p.v
        ax.plot(
            [da],
            [dv],
            "o",
            mfc="none",
            mec="0.25",
            mew=1.0,
            ms=10,
            zorder=2,
            label="declared attributes" if not shown_decl else None,
        )
        shown_decl = True
        if moved:
            ax.plot([da, p.a], [dv, p.v], "-", color="0.5", lw=0.7, zorder=1)
    # margins, then constant-tau guide lines a = VMAX / tau
    lo_a, hi_a = all_a.min(), all_a.max()
    lo_v, hi_v = all_v.min(), all_v.max()
    if log:
        ax.set_xlim(lo_a / 1.5, hi_a * 1.5)
        ax.set_ylim(lo_v / 1.25, hi_v * 1.25)
    else:
        pad_a = 0.12 * (hi_a - lo_a or hi_a)
        pad_v = 0.12 * (hi_v - lo_v or hi_v)
        ax.set_xlim(max(lo_a - pad_a, 0.0), hi_a + pad_a)
        ax.set_ylim(max(lo_v - pad_v, 0.0), hi_v + pad_v)
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    taus = v / a
    for tau in _nice_taus(taus.min(), taus.max()):
        xs = np.geomspace(x0, x1, 50) if log else np.linspace(x0, x1, 50)
        ys = xs * tau
        ok = (ys >= y0) & (ys <= y1)
        if ok.sum() < 2:
            continue
        ax.plot(xs[ok], ys[ok], "--", color="0.7", lw=0.8, zorder=0)
        j = np.flatnonzero(ok)[-1]
        ax.annotate(
            f"τ = {tau:g} s",
            (xs[j], ys[j]),
            xytext=(-2, -2),
            textcoords="offset points",
            fontsize=7,
            color="0.45",
            ha="right",
            va="top",
        )
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    if log:
        _nice_log_ticks(ax.xaxis, x0, x1)
        _nice_log_ticks(ax.yaxis, y0, y1)
    ax.set_xlabel("maximum acceleration VMAX / τ [m/s²]")
    ax.set_ylabel("VMAX [m/s]")
    if module is None:
        what = "bare hulls"
    else:
        mods = list(dict.fromkeys(p.module for p in points))
        what = f"{mods[0]} active" if len(mods) == 1 else f"{module} active\n({', '.join(mods)})"
    ax.set_title(f"VMAX against maximum acceleration, {what}; {len(points)} ships", fontsize=10)
    ax.grid(True, which="major", color="0.92", lw=0.6)
    ax.legend(fontsize=7.5, loc="lower right", framealpha=0.9)
    _place_labels(fig, ax, points)
    return fig


def _nice_taus(lo: float, hi: float) -> list[float]:
    grid = [0.5, 1, 2, 3, 5, 10, 20, 30, 50, 100, 200, 500]
    inside = [g for g in grid if lo / 1.5 <= g <= hi * 1.5]
    return inside[:6] if inside else [round(float(np.sqrt(lo * hi)), 2)]


def _modules_present(identification: Identification) -> list[str]:
    kinds = []
    for _path, e in identification.entities():
        for c in e.configurations:
            if len(c.modules) != 1:
                continue
            name = c.modules[0].lower()
            for kind in ("afterburner", "microwarpdrive"):
                if kind in name and kind not in kinds:
                    kinds.append(kind)
    return kinds


def fleet_figures(identification: Identification) -> dict[str, Figure]:
    """The fleet figures of a run with at least two ships: hulls, then each module kind."""
    ships = [e for _p, e in identification.entities() if e.kind == "ship" and e.configurations]
    if len(ships) < 2:
        return {}
    out: dict[str, Figure] = {}
    fig = fleet_figure(identification)
    if fig is not None:
        out["fleet_hull"] = fig
    for kind in _modules_present(identification):
        fig = fleet_figure(identification, kind)
        if fig is not None:
            out[f"fleet_{kind}"] = fig
    return out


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


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "x"


@dataclass(frozen=True, slots=True)
class _Rendered:
    name: str  # PNG file name
    alt: str
    png: bytes
    width: int  # shown size, CSS pixels (the PNG has PIXEL_RATIO times as many)
    height: int


def _render_one(name: str, alt: str, fig: Figure, dpi: float) -> _Rendered:
    w_in, h_in = fig.get_size_inches()
    png = figure_png(fig, dpi * PIXEL_RATIO)
    return _Rendered(name, alt, png, round(w_in * dpi), round(h_in * dpi))


def _render_all(
    identification: Identification, dpi: int, progress: bool = False
) -> tuple[list[_Rendered], dict[int, list[_Rendered]]]:
    fleet = [
        _render_one(f"{key}.png", key.replace("_", " "), fig, dpi)
        for key, fig in fleet_figures(identification).items()
    ]
    per_entity: dict[int, list[_Rendered]] = {}
    entities: Iterable = enumerate(identification.entities())
    if progress:
        from tqdm import tqdm

        entities = tqdm(list(entities), desc="report figures", unit="entity", leave=False)
    reuse: dict[str, Figure] = {}  # one figure per kind, redrawn for every entity
    for n, (path, e) in entities:
        figs = entity_figures(e, reuse=reuse)
        prefix = f"{n:03d}_{_slug(Path(path).stem)}_{_slug(e.entity)}"
        per_entity[n] = [
            _render_one(f"{prefix}_{key}.png", f"{e.entity} {key}", fig, dpi)
            for key, fig in figs.items()
        ]
        reuse.update(figs)
    return fleet, per_entity


def render_report(
    identification: Identification,
    validation_report: ValidationReport | None = None,
    *,
    title: str = "ident report",
    dpi: int = DPI,
    file_errors: Sequence[tuple[str, str]] = (),
    _rendered: tuple | None = None,
) -> str:
    """The report as one self-contained HTML document (see :func:`write_report`)."""
    fleet, per_entity = _rendered or _render_all(identification, dpi)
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


def _write_atomic(path: Path, data: bytes) -> None:
    directory = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=directory)
    except OSError as exc:
        raise LogReadError(f"{path}: cannot write output ({exc.strerror or exc})") from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise LogReadError(f"{path}: cannot write output ({exc.strerror or exc})") from exc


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

    Returns
    -------
    Path
        The HTML file written.

    Raises
    ------
    LogReadError
        The report or a PNG cannot be written (one line naming the file).
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():  # fail before the (slow) rendering
        raise LogReadError(f"{path}: cannot write output (no directory {parent})")
    rendered = _render_all(identification, dpi, progress)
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
            raise LogReadError(
                f"{out}: cannot create the PNG directory ({exc.strerror or exc})"
            ) from exc
        fleet, per_entity = rendered
        for r in [*fleet, *(r for rs in per_entity.values() for r in rs)]:
            _write_atomic(out / r.name, r.png)
    _write_atomic(path, text.encode("utf-8"))
    return path
