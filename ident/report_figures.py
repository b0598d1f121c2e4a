"""Figures of one entity, and the figure machinery the report shares.

Each figure is a :class:`matplotlib.figure.Figure` drawn with the Agg canvas and no
pyplot, so importing this module never changes a notebook's backend:

- :func:`fit_figure`: the measured velocity (or a table's output) with the fitted
  model, segment boundaries and module-active stretches marked, and the residuals
  below;
- :func:`acf_figure`: the residual autocorrelation over lags 1..25 with the per-lag
  99 % bounds ``±2.58/sqrt(N)`` (:func:`ident.validate.residual_acf`);
- :func:`entity_figures`: both, by key.

:func:`figure_png` (:mod:`ident.report_render`, re-exported here) renders a figure as
PNG bytes at ``DPI * PIXEL_RATIO``; a figure passed back as ``reuse`` is redrawn with
the next entity's data (its lines by ``set_data``, its static background and legends
drawn once). The fleet figure is in :mod:`ident.report_fleet`, the HTML report in
:mod:`ident.report` (which re-exports every public name here).
"""

from __future__ import annotations

import contextlib
import math
import re
from collections.abc import Sequence

import numpy as np
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.transforms import Bbox
from numpy.typing import NDArray

from ident import stats
from ident.report_render import DPI, PIXEL_RATIO, _label, _Layers, _new_figure, figure_png
from ident.results import EntityResult

__all__ = [
    "ACF_LAGS",
    "DPI",
    "MAX_BOUNDARIES",
    "MAX_DRAW_POINTS",
    "PIXEL_RATIO",
    "acf_figure",
    "entity_figures",
    "figure_png",
    "fit_figure",
]

#: Lags of the residual autocorrelation figure.
ACF_LAGS = 25
#: Above this many segments their boundaries are not drawn (an orbit commands every tick).
MAX_BOUNDARIES = 40
#: Most samples of one trace drawn in a figure (longer traces: a min/max envelope).
MAX_DRAW_POINTS = 3000

_AXIS_COLOURS = ("tab:blue", "tab:orange", "tab:green")
_MODULE_COLOUR = "#f6d7a7"
_IDLE_COLOUR = "#e6e6e6"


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
        # few tick labels: each is a text drawn glyph by glyph, most of a figure's time
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10]))
        ax.yaxis.set_major_locator(MaxNLocator(nbins=4, steps=[1, 2, 2.5, 5, 10]))


def _title(ax, text: str, fontsize: float) -> None:
    """A title at a fixed height above the axes (no tick-label measuring).

    Set in full once per size; a reused axes' title at the same size has its text
    replaced only (what ``set_title`` would set again is already so).
    """
    if getattr(ax, "_ident_title_size", None) == fontsize:
        ax.title.set_text(text)
        return
    ax.set_title(text, fontsize=fontsize, y=1.0, pad=5.0)
    ax._ident_title_size = fontsize


def _reuse(fig: Figure | None, layout: str, make, *, relim: bool = True) -> tuple[Figure, list]:
    """``fig`` emptied for redrawing when it was made for ``layout``, else ``make()``.

    Reusing a figure keeps its axes, ticks, text caches, :class:`_Layers` and the
    artists ``make`` listed in ``fig._ident_parts["keep"]`` (redrawn with new data by
    ``set_data``): most of the cost of a small figure. Every other data artist and
    the titles go (a legend stays until :func:`_legend` replaces it), and the data
    limits are reset so the next entity's autoscaling starts afresh (``relim``; else
    the caller sets them, :func:`_set_datalim`).
    """
    if fig is not None and getattr(fig, "_ident_layout", None) == layout:
        keep = {id(a) for a in getattr(fig, "_ident_parts", {}).get("keep", ())}
        for ax in fig.axes:
            for artist in [*ax.lines, *ax.collections, *ax.patches, *ax.texts]:
                if id(artist) not in keep:
                    artist.remove()
            ax.title.set_text("")
            if relim:
                ax.relim()
            ax.set_autoscale_on(True)
        return fig, list(fig.axes)
    fig = make()
    _fixed_layout(fig)
    fig._ident_layout = layout
    fig._ident_parts = getattr(fig, "_ident_parts", {})
    fig._ident_layers = _Layers(fig)
    return fig, list(fig.axes)


# --------------------------------------------------------------------------- per entity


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

    fig, (ax, axr) = _reuse(reuse, "ship_fit", _make_ship_fit, relim=False)
    parts = fig._ident_parts
    position = ex.measured == "position"
    if position:
        shown = _smoothed_velocity(t, y)
        model_v = _model_velocity(t, yhat, np.asarray(ex.sample_stretch))
        # the legend says what the points are (no second title line to draw)
        names = ("vx smoothed", "vy smoothed", "vz smoothed")
    else:
        shown, model_v = y, yhat
        names = ("vx", "vy", "vz") if y.shape[1] == 3 else ("speed",) * y.shape[1]
    moving = _moving(model_v)
    marker = 2.5 if t.size > 400 else 3.5
    handles = []
    for slot, (points, model) in enumerate(zip(parts["points"], parts["model"], strict=True)):
        j = moving[slot] if slot < len(moving) else None
        if j is None or shown is None:
            _set_line(points, None, None)
        else:
            k = _draw_index(shown[:, j])
            _set_line(points, t[k], shown[k, j], color=_AXIS_COLOURS[j % 3], ms=marker)
        if j is None:
            _set_line(model, None, None)
            continue
        k = _draw_index(model_v[:, j])
        _set_line(model, t[k], model_v[k, j])
        c = _AXIS_COLOURS[j % 3]
        handles.append(Line2D([], [], color=c, marker="o", ms=4, lw=0, label=names[j]))
    handles.append(Line2D([], [], color="k", lw=0.9, label="fitted model"))
    ax.set_ylabel("velocity [m/s]")
    _mark_segments([ax, axr], entity)
    for j, line in enumerate(parts["resid"]):
        ok = np.isfinite(resid[:, j]) if j < resid.shape[1] else np.zeros(0, bool)
        if ok.any():
            k = np.flatnonzero(ok)[_draw_index(resid[ok, j])]
            _set_line(line, t[k], resid[k, j], ms=marker)
        else:
            _set_line(line, None, None)
    _set_datalim(ax, [*parts["points"], *parts["model"]])
    _set_datalim(axr, parts["resid"], zero=True)
    for a in (ax, axr):
        a.autoscale()
    runit = "m" if position else "m/s"
    axr.set_ylabel(f"residual [{runit}]")
    axr.set_xlabel("time [s]")
    title = f"{_label(entity)}: {entity.measured}"
    hull = entity.configurations[0] if entity.configurations else None
    if hull is not None and hull.tau_s.value is not None:
        title += f"; tau {hull.tau_s.value:.4g} s"
        if hull.vmax_mps is not None and hull.vmax_mps.value is not None:
            title += f", VMAX {hull.vmax_mps.value:.4g} m/s"
    _title(ax, title, 10)
    _title(
        axr,
        f"residuals: rms {res.sigma:.3g} {runit}"
        + (" (noise-free data: rounding error)" if _noise_free(entity) else ""),
        9,
    )
    _legend(ax, handles, outside=True)
    return fig


def _make_ship_fit() -> Figure:
    """The ship fit figure with its lasting lines (``fig._ident_parts``).

    Per moving axis a line of points and one of the model (the points under every
    model line, as ``zorder`` orders them), per residual column a line of points,
    and the zero line last: each redrawn by :func:`_set_line`, hidden when unused.
    """
    fig = _new_figure(9.0, 5.0, right=1.9, hspace=0.3)
    ax, axr = fig.subplots(2, 1, sharex=True, height_ratios=(2.3, 1.0))
    points = [Line2D([], [], ls="none", marker=".", alpha=0.6) for _ in range(3)]
    model = [Line2D([], [], ls="-", lw=0.9, color="k", zorder=3) for _ in range(3)]
    resid = [
        Line2D([], [], ls="none", marker=".", color=_AXIS_COLOURS[j], alpha=0.7) for j in range(3)
    ]
    zero = Line2D([0, 1], [0, 0], color="k", lw=0.6, transform=axr.get_yaxis_transform())
    for line in [*points, *model]:
        ax.add_line(line)
    for line in [*resid, zero]:
        axr.add_line(line)
    fig._ident_parts = {
        "points": points,
        "model": model,
        "resid": resid,
        "keep": [*points, *model, *resid, zero],
    }
    return fig


def _set_datalim(ax, lines: Sequence[Line2D], *, zero: bool = False) -> None:
    """The axes' data limits: the finite points of the visible ``lines`` (and y = 0).

    What :meth:`~matplotlib.axes.Axes.relim` finds for these lines (the only ones
    that set limits), from their arrays at once instead of artist by artist.
    """
    xy = [
        np.column_stack([np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)])
        for ln in lines
        if ln.get_visible()
    ]
    ax.dataLim.set_points(Bbox.null().get_points())
    ax.ignore_existing_data_limits = True
    if xy:
        pts = np.concatenate(xy)
        ax.update_datalim(pts[np.isfinite(pts).all(axis=1)])
    if zero:
        ax.update_datalim([(0.0, 0.0)], updatex=False)


def _set_line(line: Line2D, x, y, **props) -> None:
    """A lasting line redrawn with new data (hidden when ``x`` is None)."""
    if x is None:
        line.set_data([], [])
        line.set_visible(False)
        return
    line.set_data(x, y)
    line.set(visible=True, **props)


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
    """Whether the entity's residuals are float rounding (:func:`ident.stats.is_noise_free`)."""
    ex, res = entity.experiment, entity.fit
    if ex is None or res is None:
        return False
    return stats.is_noise_free(res.sigma, ex.y)


def _legend(ax, extra: Sequence = (), *, outside: bool = False) -> None:
    """The axes' legend of ``extra`` and its labelled artists (kept if it has not changed).

    A legend is keyed by its content (:func:`_handle_key`): a reused figure keeps the
    legend, and :func:`_render` its pixels, while the next entity's is the same.
    """
    handles, _labels = ax.get_legend_handles_labels()
    handles = [*extra, *handles]
    old = ax.get_legend()
    key = (outside, *(_handle_key(h) for h in handles)) if handles else None
    if old is not None:
        if key is not None and getattr(old, "_ident_key", None) == key:
            return
        old.remove()
    if not handles:
        return
    if outside:
        leg = ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        leg = ax.legend(handles=handles, fontsize=8, loc="best", framealpha=0.85)
        key = None  # placed by the data: never the same pixels
    leg._ident_key = key


def _handle_key(h) -> tuple:
    """What a legend entry draws: its label and the look of its handle."""
    if isinstance(h, Line2D):
        return (
            "line",
            h.get_label(),
            str(h.get_color()),
            str(h.get_marker()),
            str(h.get_linestyle()),
            float(h.get_linewidth()),
            float(h.get_markersize()),
            h.get_alpha(),
        )
    face = np.asarray(h.get_facecolor(), dtype=float).round(6).ravel()
    return (type(h).__name__, h.get_label(), tuple(face.tolist()), h.get_alpha())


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

    The bounds (shaded; their value in the title) are per-lag 99 % limits for white
    residuals; the whiteness verdict is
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
        ax = fig.subplots()
        zero = ax.axhline(0.0, color="k", lw=0.6)
        # the bars of up to three axes, then the bounds' band (the legend's order)
        bars = [PolyCollection([], edgecolors="none", visible=False) for _ in range(3)]
        for coll in bars:
            ax.add_collection(coll, autolim=False)
        # the bound's value is in the title: the legend stays the same from entity
        # to entity (its pixels kept, :func:`_legend`)
        band = ax.axhspan(-1.0, 1.0, color="0.85", zorder=0, label="±2.58/√N")
        fig._ident_parts = {"bars": bars, "band": band, "keep": [zero, *bars, band]}
        return fig

    fig, (ax,) = _reuse(reuse, "acf", make, relim=False)
    parts = fig._ident_parts
    if acf.ndim == 1:
        acf = acf[:, None]
        names = ("residuals",)
    else:
        names = tuple(_axis_name(entity, a) for a in axes)
    width = 0.8 / acf.shape[1]
    corners = [np.zeros((1, 2))]  # the data limits: every bar, and 0
    for j, coll in enumerate(parts["bars"]):
        if j >= acf.shape[1] or not np.isfinite(acf[:, j]).any():
            coll.set_verts([])
            coll.set(visible=False, label=None)
            continue
        corners.append(
            _bars(
                coll,
                lags + (j - (acf.shape[1] - 1) / 2) * width,
                acf[:, j],
                width,
                color=_AXIS_COLOURS[axes[j] % 3] if acf.shape[1] > 1 else "tab:blue",
                label=names[j] if acf.shape[1] > 1 else None,
            )
        )
    b = float(np.max(bound)) if np.ndim(bound) else float(bound)
    parts["band"].set(y=-b, height=2.0 * b)
    ax.dataLim.set_points(Bbox.null().get_points())
    ax.ignore_existing_data_limits = True
    ax.update_datalim(np.concatenate(corners))
    ax.update_datalim([(0.0, -b), (0.0, b)], updatex=False)  # the band
    ax.autoscale()
    ax.set_xlim(0.3, float(np.max(lags)) + 0.7)
    ax.set_xlabel("lag [samples]")
    ax.set_ylabel("autocorrelation")
    title = f"{_label(entity)}: residual autocorrelation, 99 % bounds ±{b:.3g}"
    if _noise_free(entity):
        title += " (noise-free data: residuals are rounding error)"
    _title(ax, title, 10)
    _legend(ax, outside=True)
    return fig


def _bars(coll, x: NDArray, height: NDArray, width: float, *, color, label) -> NDArray:
    """Bars centred on ``x`` from 0 to ``height`` drawn by the PolyCollection ``coll``.

    Returns the bars' corners: the caller adds them to the data limits (once for
    all bars).
    """
    ok = np.isfinite(height)
    x, h = x[ok], height[ok]
    left, right = x - width / 2, x + width / 2
    zero = np.zeros_like(h)
    verts = np.stack(
        [np.c_[left, zero], np.c_[left, h], np.c_[right, h], np.c_[right, zero]], axis=1
    )
    coll.set_verts(verts)
    coll.set(facecolor=color, label=label, visible=True)
    return verts.reshape(-1, 2)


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
