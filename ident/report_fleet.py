"""The fleet figure: VMAX against maximum acceleration, each ship a labelled point.

:func:`fleet_figure` draws one fleet configuration in the manner of the seed's Figure
I-4 (bare hulls) and, with ``module="afterburner"``, of its Figure I-5 (afterburner
active); :func:`fleet_figures` draws the hulls and each module kind present. Every
EVE relation comes from :mod:`ident.model`. Re-exported by :mod:`ident.report`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from ident import model
from ident.report_render import _new_figure
from ident.results import ConfigurationResult, EntityResult, Identification

__all__ = ["MAX_LABELS", "fleet_figure", "fleet_figures"]

#: Most ships labelled in one fleet figure; a larger fleet has its most isolated
#: points labelled (the title says how many): more labels cannot be read.
MAX_LABELS = 60


@dataclass(frozen=True, slots=True)
class _Point:
    label: str
    a: float
    a_err: float
    v: float
    v_err: float
    tau_s: float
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
        if acc is None or acc.value is None or c.tau_s.value is None:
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
                float(c.tau_s.value),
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


def _crowding(centres: NDArray) -> NDArray:
    """Number of points within 60 x 30 display pixels of each point, itself included.

    A k-d tree in the Chebyshev metric (the vertical scaled by 2): O(n log n).
    """
    from scipy.spatial import cKDTree  # on demand: a fleet figure only

    if centres.shape[0] == 0:
        return np.zeros(0, dtype=np.intp)
    scaled = centres * np.array([1.0, 2.0])
    tree = cKDTree(scaled)
    radius = np.nextafter(60.0, 0.0)  # strictly closer than 60 px (30 px vertically)
    return np.asarray(tree.query_ball_point(scaled, radius, p=np.inf, return_length=True))


def _hits(box: NDArray, boxes: NDArray) -> NDArray:
    """Which of ``boxes`` (shape (n, 4): x0, y0, x1, y1) overlap ``box``."""
    return (
        (boxes[:, 0] < box[2])
        & (box[0] < boxes[:, 2])
        & (boxes[:, 1] < box[3])
        & (box[1] < boxes[:, 3])
    )


def _spot_box(
    centre: NDArray, size: tuple[float, float], spot: tuple, points_px: float, far: bool
) -> NDArray:
    """Display box of a label of ``size`` (w, h pixels) set at ``spot`` from ``centre``.

    Far spots (with a leader line) also cover the line's end, 4 points short of the
    point (``shrinkB``), as the annotation's own extent does.
    """
    dx, dy, ha, va = spot
    w, h = size
    x = centre[0] + dx * points_px
    y = centre[1] + dy * points_px
    x0 = x if ha == "left" else x - w if ha == "right" else x - w / 2
    y0 = y - h / 2 if va == "center" else y if va == "bottom" else y - h
    box = np.array([x0, y0, x0 + w, y0 + h])
    if far:  # the leader line
        mid = np.array([x0 + w / 2, y0 + h / 2])
        d = mid - centre
        end = centre + d / (np.hypot(*d) or 1.0) * 4.0 * points_px
        box = np.r_[np.minimum(box[:2], end), np.maximum(box[2:], end)]
    return box


def _place_labels(fig: Figure, ax, points: Sequence[_Point]) -> int:
    """Label each point at the first nearby spot that overlaps no other label or point.

    Labels set further out than the nearest ring get a thin leader line. At most
    :data:`MAX_LABELS` points are labelled, the least crowded ones; each label's size
    is measured once and its candidate spots are boxes computed from it, checked
    against the other boxes with array operations: O(n log n) for n points with
    the cap.

    Returns
    -------
    int
        The number of points labelled.
    """
    if not points:
        return 0
    renderer = fig.canvas.get_renderer()
    inside = ax.get_window_extent(renderer)
    frame = (inside.x0, inside.y0, inside.x1, inside.y1)
    px = fig.dpi / 72.0  # display pixels per point
    half = 6.0 * px
    centres = np.array([ax.transData.transform((p.a, p.v)) for p in points], dtype=float)
    markers = np.c_[centres - half, centres + half]
    # the open markers of the declared values are obstacles too (next to any label)
    declared = [ax.transData.transform(p.declared) for p in points if p.declared]
    obstacles = (
        np.c_[np.array(declared) - half, np.array(declared) + half]
        if declared
        else np.zeros((0, 4))
    )
    crowd = _crowding(centres)
    order = range(len(points))
    if len(points) > MAX_LABELS:  # the most isolated points: their labels can be read
        order = sorted(order, key=lambda i: crowd[i])[:MAX_LABELS]
    taken = np.zeros((0, 4))
    # crowded points first: they have the fewest free spots
    for i in sorted(order, key=lambda i: -crowd[i]):
        p = points[i]
        first = _LABEL_SPOTS[0]
        txt = ax.annotate(
            p.label,
            (p.a, p.v),
            xytext=first[:2],
            textcoords="offset points",
            fontsize=7.5,
            ha=first[2],
            va=first[3],
        )
        bb = txt.get_window_extent(renderer)
        size = (bb.width, bb.height)
        others = np.delete(markers, i, axis=0)
        chosen, box = 0, None
        for n, spot in enumerate(_LABEL_SPOTS):
            b = _spot_box(centres[i], size, spot, px, n >= _FIRST_FAR)
            within = b[0] >= frame[0] and b[2] <= frame[2] and b[1] >= frame[1] and b[3] <= frame[3]
            if (
                within
                and not _hits(b, taken).any()
                and not _hits(b, others).any()
                and not _hits(b, obstacles).any()
            ):
                chosen, box = n, b
                break
        if box is None:  # nowhere free: the first spot, overlapping
            box = _spot_box(centres[i], size, first, px, False)
        elif chosen > 0:
            txt.remove()
            dx, dy, ha, va = _LABEL_SPOTS[chosen]
            ax.annotate(
                p.label,
                (p.a, p.v),
                xytext=(dx, dy),
                textcoords="offset points",
                fontsize=7.5,
                ha=ha,
                va=va,
                arrowprops=_LEADER if chosen >= _FIRST_FAR else None,
            )
        taken = np.vstack([taken, box])
    return len(order)


#: Spots from this index on are further out and get a leader line.
_FIRST_FAR = 8
_LEADER = {"arrowstyle": "-", "color": "0.5", "lw": 0.5, "shrinkA": 0, "shrinkB": 4}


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
    # the declared points as one line of markers, and the joins to the fitted points
    # that moved as one line broken by NaN (two artists, not two per ship)
    joins = []
    for p in points:
        if p.declared is None:
            continue
        da, dv = p.declared
        if abs(da - p.a) > 0.002 * p.a or abs(dv - p.v) > 0.002 * p.v:
            joins.append([(da, dv), (p.a, p.v), (np.nan, np.nan)])
    if decl:
        ax.plot(
            [d[0] for d in decl],
            [d[1] for d in decl],
            "o",
            mfc="none",
            mec="0.25",
            mew=1.0,
            ms=10,
            zorder=2,
            label="declared attributes",
        )
    if joins:
        xy = np.concatenate(joins)
        ax.plot(xy[:, 0], xy[:, 1], "-", color="0.5", lw=0.7, zorder=1)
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
    taus = [p.tau_s for p in points]
    for tau in _nice_taus(min(taus), max(taus)):
        xs = np.geomspace(x0, x1, 50) if log else np.linspace(x0, x1, 50)
        ys = xs * tau  # the VMAX at which model.max_acceleration(VMAX, tau) == xs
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
    title = f"VMAX against maximum acceleration, {what}; {len(points)} ships"
    # y given: not placed by measuring every tick label at each draw (nothing of the
    # axes is above it, where matplotlib's placement would put it: the same place)
    ax.set_title(title, fontsize=10, y=1.0)
    ax.grid(True, which="major", color="0.92", lw=0.6)
    ax.legend(fontsize=7.5, loc="lower right", framealpha=0.9)
    labelled = _place_labels(fig, ax, points)
    if labelled < len(points):
        ax.set_title(f"{title} ({labelled} most isolated labelled)", fontsize=10, y=1.0)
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
