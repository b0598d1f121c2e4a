"""Drawing and encoding the report's figures: fast for a figure redrawn per entity.

- :func:`figure_png`: a figure as PNG bytes at ``DPI * PIXEL_RATIO``, drawn by
  :func:`_render` and encoded by :func:`_encode_png` (imagecodecs' libpng where it is
  installed, else Pillow);
- :func:`_new_figure`: a figure on an Agg canvas with fixed margins at that dpi
  (:class:`ident.report_text.TextCanvas`: text at whole pixels, a repeated text's
  pixels pasted);
- :class:`_Layers`: what a figure redrawn for every entity
  (:func:`ident.report_figures._reuse`) keeps between renders: its static
  background and the pixels of its legends and x axes.
- :func:`_render_all`: the report's figures as PNGs, drawn in this process or over
  the worker pool of :mod:`ident.parallel` (the fleet figures as the first task,
  then chunks of entities), the same bytes either way.

Where the time of one ship's two figures goes (1440x800 and 1440x464 pixels): PNG
encoding and text (each glyph laid out and rendered by FreeType at every draw) are
most of it; what a reused figure keeps saves the drawing of what does not change, and
a repeated text (a tick label) is pasted, not drawn (:mod:`ident.report_text`).
Pillow's PNG writer chooses a filter per row by trying four of them (about 20 ms
of CPU per figure, whatever the zlib level); libpng with no filter (type 0: the
figures are mostly runs of one colour, which deflate finds unfiltered) at zlib level 1
writes the same pixels in about 6 ms, a few per cent larger (``up``, type 2, wrote
the seed fleet's figures a little slower and larger than no filter).
matplotlib, Pillow and imagecodecs are imported on demand (this module's constants
cost no import), in the report modules only; Pillow and imagecodecs in this one only.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import re
import zlib
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ident.results import FileResult, Identification

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ident.results import EntityResult

__all__ = ["DPI", "PIXEL_RATIO", "figure_png"]

#: Display resolution of the figures, CSS pixels per inch of figure size (modest: a
#: 20-ship fleet's report stays a few MB).
DPI = 80
#: Device pixels per CSS pixel of the PNGs: the image is drawn at ``DPI * PIXEL_RATIO``
#: and shown at ``DPI``, so it stays sharp on high-DPI ("retina") screens.
PIXEL_RATIO = 2


def _label(entity: EntityResult) -> str:
    """An entity's name as the figures and the report show it (with its type name)."""
    name = entity.attributes.get("type_name") if entity.attributes else None
    return f"{entity.entity} ({name})" if name and name != entity.entity else entity.entity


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
    """A figure on a :class:`~ident.report_text.TextCanvas` with fixed margins in inches.

    Fast: no layout engine, and repeated texts (tick labels) pasted, not drawn again.

    Its dpi is the one the report renders at, so saving it needs no second layout.
    """
    from matplotlib.figure import Figure

    from ident.report_text import TextCanvas

    fig = Figure(figsize=(width_in, height_in), dpi=DPI * PIXEL_RATIO)
    TextCanvas(fig)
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

    At the figure's own dpi (every figure of this module is made at the dpi the report
    renders at) it is drawn by :func:`_render` and encoded by :func:`_encode_png`:
    RGB when the figure is opaque (its alpha channel is all 255, a quarter of the
    bytes to filter and compress). At another dpi: ``savefig``. Text is drawn
    without FreeType's hinting (:data:`_RC`).
    """
    dpi = float(dpi or DPI * PIXEL_RATIO)
    with _drawing_rc():
        if dpi != fig.dpi:
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": 1})
            return buf.getvalue()
        _render(fig)
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return _encode_png(rgba, dpi, opaque=fig.get_facecolor()[3] == 1.0)


def _drawing_rc():
    """``rc_context(_RC)``, or nothing where the rcParams hold :data:`_RC` already.

    Entered once around a chunk of figures (:func:`_render_chunk`) rather than per
    figure: a context copies every rcParam (about 0.3 ms).
    """
    import matplotlib as mpl

    if all(mpl.rcParams[k] == v for k, v in _RC.items()):
        return contextlib.nullcontext()
    return mpl.rc_context(_RC)


def _png_writer():
    """imagecodecs' ``png_encode`` (libpng) if installed with its PNG codec, else None."""
    global _PNG_ENCODE
    if _PNG_ENCODE is None:
        try:
            import imagecodecs
        except ImportError:
            _PNG_ENCODE = False
        else:
            _PNG_ENCODE = imagecodecs.png_encode if imagecodecs.PNG.available else False
    return _PNG_ENCODE or None


#: imagecodecs' PNG encoder once looked for (False: not installed).
_PNG_ENCODE = None
#: libpng's filter for every row: none (PNG filter type 0; PNG_FILTER_NONE is its flag).
_LIBPNG_FILTER_NONE = 0x08


def _encode_png(rgba: np.ndarray, dpi: float, *, opaque: bool, pillow: bool = False) -> bytes:
    """PNG bytes of an ``(h, w, 4)`` uint8 image, RGB when ``opaque``, at zlib level 1.

    With imagecodecs (and not ``pillow``): libpng, no row filtered, and a
    ``pHYs`` chunk of ``dpi`` as Pillow writes one. Else Pillow (its filter chosen per
    row). Both are lossless: the same pixels, as decoded.
    """
    encode = None if pillow else _png_writer()
    if encode is None:
        from PIL import Image

        h, w = rgba.shape[:2]
        image = Image.frombuffer("RGBA", (w, h), rgba, "raw", "RGBA", 0, 1)
        if opaque:
            image = image.convert("RGB")
        buf = io.BytesIO()
        image.save(buf, format="png", compress_level=1, dpi=(dpi, dpi))
        return buf.getvalue()
    pixels = _rgb(rgba) if opaque else np.ascontiguousarray(rgba)
    png = bytes(encode(pixels, level=1, filter=_LIBPNG_FILTER_NONE))
    return _with_phys(png, dpi)


def _rgb(rgba: np.ndarray) -> np.ndarray:
    """The ``(h, w, 3)`` RGB bytes of an ``(h, w, 4)`` uint8 image, contiguous.

    Copied as one 3-byte item per pixel (a structured view of each pixel's first
    three bytes), not byte by byte: the same bytes as ``rgba[..., :3]``, about three
    times faster (a few ms of a 1440x800 figure).
    """
    h, w = rgba.shape[:2]
    rgba = np.ascontiguousarray(rgba)
    first3 = np.dtype({"names": ["rgb"], "formats": ["V3"], "offsets": [0], "itemsize": 4})
    packed = np.ascontiguousarray(rgba.view(first3)["rgb"])
    return packed.view(np.uint8).reshape(h, w, 3)


def _with_phys(png: bytes, dpi: float) -> bytes:
    """``png`` with a ``pHYs`` chunk (pixels per metre of ``dpi``) after its IHDR."""
    end = 8 + 8 + int.from_bytes(png[8:12], "big") + 4  # signature, IHDR chunk
    ppm = int(dpi / 0.0254 + 0.5).to_bytes(4, "big")
    body = b"pHYs" + ppm + ppm + b"\x01"  # unit: metre
    chunk = (9).to_bytes(4, "big") + body + zlib.crc32(body).to_bytes(4, "big")
    return png[:end] + chunk + png[end:]


#: rcParams the figures are drawn with: no FreeType hinting (the glyphs' outlines as
#: designed, which a 2x image needs no snapping of; loading hinted glyphs was a third
#: of the time spent on text).
_RC = {"text.hinting": "none"}
#: Legends whose pixels a reused figure keeps (by content), per figure.
_LEGEND_CACHE = 32
#: x axes whose pixels a reused figure keeps (by limits), per figure (a strip the
#: figure's width: about 0.5 MB each).
_XAXIS_CACHE = 8


class _Layers:
    """What a reused figure keeps between renders (see :func:`_render`).

    ``static``: the artists that are the same for every entity (figure and axes
    backgrounds, axis labels), drawn once into ``background``; ``legends``: the
    pixels of each legend drawn before, by its content (:func:`_legend`); ``xaxes``:
    the pixels of each x axis drawn before, by its limits (:func:`_xaxis_strips`).
    """

    __slots__ = ("background", "key", "legends", "static", "xaxes")

    def __init__(self, fig: Figure) -> None:
        self.static = [fig.patch]
        for ax in fig.axes:
            self.static += [ax.patch, ax.xaxis.label, ax.yaxis.label]
        self.background = None
        self.key: tuple | None = None
        self.legends: OrderedDict[tuple, object] = OrderedDict()
        self.xaxes: OrderedDict[tuple, object] = OrderedDict()


def _xaxis_strips(fig: Figure) -> list:
    """``[(key, axis, bbox), ...]``: each axes' x axis and the strip of pixels it draws in.

    The strip is the figure's width from the axes' bottom edge (two pixels into
    it) down to the next axes below, or the figure's bottom: where a bottom x axis
    draws its ticks and tick labels (and nothing else of the axes does). The key is
    what the axis's pixels depend on: its view limits and the axes' place (the
    locator and formatter are fixed, :func:`ident.report_figures._fixed_layout`).
    """
    from matplotlib.transforms import Bbox

    out = []
    boxes = [ax.bbox.frozen() for ax in fig.axes]
    for ax, box in zip(fig.axes, boxes, strict=True):
        axis = ax.xaxis
        if ax.xaxis.get_ticks_position() != "bottom" or not axis.get_visible():
            continue
        floor = max([b.y1 for b in boxes if b.y1 <= box.y0], default=fig.bbox.y0)
        strip = Bbox.from_extents(fig.bbox.x0, floor, fig.bbox.x1, min(box.y0 + 2, box.y1))
        key = (tuple(map(float, axis.get_view_interval())), tuple(box.bounds), ax.get_label())
        out.append((key, axis, strip))
    return out


def _render(fig: Figure) -> None:
    """Draw ``fig`` into its Agg buffer, reusing what its :class:`_Layers` kept.

    The background (static artists) is drawn once and restored (a copy of the
    buffer) for each entity; a legend drawn before with the same content is not
    drawn again but its pixels restored, and so is an x axis drawn before with the
    same limits (its ticks and tick labels: the x axis of the residual
    autocorrelation is the same for every entity, that of a fit figure for every
    entity of the same duration). They lie where nothing else draws (the
    backgrounds below everything, axis labels, x axes and legends in the margins), so
    the pixels are those of a full draw, bar the order of the overlaps of the axis labels
    with the backgrounds (the same either way). A figure without layers: a full draw.
    """
    from matplotlib.transforms import Bbox

    layers: _Layers | None = getattr(fig, "_ident_layers", None)
    canvas = fig.canvas
    if layers is None:
        canvas.draw()
        return
    renderer = canvas.get_renderer()
    key = (
        renderer.width,
        renderer.height,
        fig.dpi,
        tuple((a.get_visible(), getattr(a, "get_text", str)()) for a in layers.static),
    )
    if layers.key != key:
        renderer.clear()
        for artist in layers.static:
            if artist.get_visible():
                artist.draw(renderer)
        layers.background = canvas.copy_from_bbox(fig.bbox)
        layers.key = key
        layers.legends.clear()
        layers.xaxes.clear()
    else:
        canvas.restore_region(layers.background)
    hidden = [a for a in layers.static if a.get_visible()]
    pasted, fresh = [], []
    try:
        for artist in hidden:
            artist.set_visible(False)
        # an x axis drawn before with the same limits: its strip restored, not drawn
        # again; else drawn alone on the background and its strip kept. Either way its
        # pixels are under all the figure draws next (the strip holds nothing else).
        xaxes = _xaxis_strips(fig)
        for xkey, axis, strip in xaxes:
            if xkey in layers.xaxes:
                layers.xaxes.move_to_end(xkey)
            else:
                axis.draw(renderer)
                layers.xaxes[xkey] = canvas.copy_from_bbox(strip)
        for xkey, axis, _strip in xaxes:
            canvas.restore_region(layers.xaxes[xkey])
            axis.set_visible(False)
            hidden.append(axis)
        while len(layers.xaxes) > _XAXIS_CACHE:
            layers.xaxes.popitem(last=False)
        for ax in fig.axes:
            leg = ax.get_legend()
            lkey = getattr(leg, "_ident_key", None)
            if leg is None or lkey is None or not leg.get_visible():
                continue
            if lkey in layers.legends:
                layers.legends.move_to_end(lkey)
                pasted.append(layers.legends[lkey])
                leg.set_visible(False)
                hidden.append(leg)
            else:
                fresh.append((lkey, leg))
        fig.draw(renderer)
    finally:
        for artist in hidden:
            artist.set_visible(True)
    for region in pasted:
        canvas.restore_region(region)
    for lkey, leg in fresh:
        box = Bbox.intersection(leg.get_window_extent(renderer).padded(3), fig.bbox)
        if box is not None:
            layers.legends[lkey] = canvas.copy_from_bbox(box)
            while len(layers.legends) > _LEGEND_CACHE:
                layers.legends.popitem(last=False)


# --------------------------------------------------------------------------- the report's figures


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


#: Fewest entities per worker for the figures to be drawn in worker processes (each
#: worker imports matplotlib once, about half a second).
POOL_MIN_ENTITIES = 8
#: Chunks of entities per worker (a chunk is drawn into one figure per kind).
_CHUNKS_PER_WORKER = 4
#: This process's figures, one per kind, redrawn for every entity (see :func:`_render_chunk`).
_REUSE: dict[str, Figure] = {}


def _render_chunk(entries: Sequence[tuple[int, str, EntityResult]], dpi: float, bar=None) -> list:
    """``[(n, [_Rendered, ...]), ...]``: the figures of each entity, drawn here.

    One figure per kind is kept in this process and redrawn for every entity (and
    every chunk a worker draws): the fast path of :func:`ident.report_figures.figure_png`.
    ``bar``: a tqdm bar advanced per entity.
    """
    from ident.report_figures import entity_figures

    out = []
    with _drawing_rc():
        for n, path, e in entries:
            figs = entity_figures(e, reuse=_REUSE)
            prefix = f"{n:03d}_{_slug(Path(path).stem)}_{_slug(e.entity)}"
            rendered = [
                _render_one(f"{prefix}_{key}.png", f"{e.entity} {key}", fig, dpi)
                for key, fig in figs.items()
            ]
            out.append((n, rendered))
            _REUSE.update(figs)
            if bar is not None:
                bar.update(1)
    return out


def _render_fleet(identification: Identification, dpi: float) -> list[_Rendered]:
    """The fleet figures (:func:`ident.report_fleet.fleet_figures`), drawn here."""
    from ident.report_fleet import fleet_figures

    return [
        _render_one(f"{key}.png", key.replace("_", " "), fig, dpi)
        for key, fig in fleet_figures(identification).items()
    ]


def _render_task(kind: str, payload, dpi: float) -> list:
    """One task of the worker pool: ``"fleet"`` (an Identification) or ``"entities"``."""
    if kind == "fleet":
        return _render_fleet(payload, dpi)
    return _render_chunk(payload, dpi)


def _fleet_only(identification: Identification) -> Identification:
    """What the fleet figures read of an identification: no samples, fits or segments.

    Sent to a worker instead of the whole identification (a smaller pickle).
    """
    return Identification(
        files=tuple(
            FileResult(
                f.path,
                tuple(
                    dataclasses.replace(
                        e, fit=None, states=None, sample_segment=None, segments=(), events=()
                    )
                    for e in f.entities
                ),
            )
            for f in identification.files
        )
    )


class _ChunkProgress:
    """A tqdm bar over entities advanced by whole chunks (``update(1)`` per chunk)."""

    def __init__(self, bar, sizes: Sequence[int]) -> None:
        self.bar, self.sizes, self.done = bar, list(sizes), 0

    def update(self, _n: int = 1) -> None:
        if self.done < len(self.sizes):
            self.bar.update(self.sizes[self.done])
            self.done += 1


def _render_all(
    identification: Identification, dpi: int, progress: bool = False, jobs: int | None = 1
) -> tuple[list[_Rendered], dict[int, list[_Rendered]]]:
    """The fleet figures and each entity's, drawn here or over the worker pool.

    With the pool, its first task is the fleet figures (the longest), then chunks
    of entities (without their raw states, which no figure draws); this process
    only waits (it imports no matplotlib). The PNGs are the same either way.
    """
    from ident.parallel import resolve_jobs, run_each

    workers = resolve_jobs(jobs)
    entries = [(n, str(path), e) for n, (path, e) in enumerate(identification.entities())]
    pooled = workers > 1 and len(entries) >= POOL_MIN_ENTITIES * workers
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(entries), desc="report figures", unit="entity", leave=False)
    try:
        if not pooled:
            fleet = _render_fleet(identification, dpi)
            done = _render_chunk(entries, dpi, bar)
        else:
            k = min(len(entries), workers * _CHUNKS_PER_WORKER)
            chunks = [
                [(n, path, dataclasses.replace(e, states=None)) for n, path, e in
                 (entries[i] for i in c)]
                for c in np.array_split(np.arange(len(entries)), k)
            ]  # fmt: skip
            items = [("fleet", _fleet_only(identification), dpi)]
            items += [("entities", c, dpi) for c in chunks]
            tick = _ChunkProgress(bar, [0, *map(len, chunks)]) if bar is not None else None
            fleet, *parts = run_each(_render_task, items, jobs=workers, progress=tick)
            done = [r for part in parts for r in part]
    finally:
        if bar is not None:
            bar.close()
    return fleet, dict(done)
