"""Drawing and encoding the report's figures: fast for a figure redrawn per entity.

- :func:`figure_png`: a figure as PNG bytes at ``DPI * PIXEL_RATIO``, drawn by
  :func:`_render` and encoded by :func:`_encode_png` (imagecodecs' libpng where it is
  installed, else Pillow);
- :func:`_new_figure`: a figure on an Agg canvas with fixed margins at that dpi;
- :class:`_Layers`: what a figure redrawn for every entity
  (:func:`ident.report_figures._reuse`) keeps between renders: its static
  background and its legends' pixels.

Where the time of one ship's two figures goes (1440x800 and 1440x464 pixels): PNG
encoding and text (each glyph laid out and rendered by FreeType at every draw) are
most of it; what a reused figure keeps saves the drawing of what does not change.
Pillow's PNG writer chooses a filter per row by trying four of them (about 20 ms
of CPU per figure, whatever the zlib level); libpng with one filter (``up``) at
zlib level 1 writes the same pixels in about 6 ms, a few per cent larger.
matplotlib, Pillow and imagecodecs are imported on demand (this module's constants
cost no import), in the report modules only; Pillow and imagecodecs in this one only.
"""

from __future__ import annotations

import io
import zlib
from collections import OrderedDict
from typing import TYPE_CHECKING

import numpy as np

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
    """A figure on an Agg canvas with fixed margins in inches (fast: no layout engine).

    Its dpi is the one the report renders at, so saving it needs no second layout.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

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

    At the figure's own dpi (every figure of this module is made at the dpi the report
    renders at) it is drawn by :func:`_render` and encoded by :func:`_encode_png`:
    RGB when the figure is opaque (its alpha channel is all 255, a quarter of the
    bytes to filter and compress). At another dpi: ``savefig``. Text is drawn
    without FreeType's hinting (:data:`_RC`).
    """
    import matplotlib as mpl

    dpi = float(dpi or DPI * PIXEL_RATIO)
    with mpl.rc_context(_RC):
        if dpi != fig.dpi:
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": 1})
            return buf.getvalue()
        _render(fig)
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return _encode_png(rgba, dpi, opaque=fig.get_facecolor()[3] == 1.0)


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
#: libpng's filter for every row: ``up`` (PNG filter type 2; PNG_FILTER_UP is its flag).
_LIBPNG_FILTER_UP = 0x20


def _encode_png(rgba: np.ndarray, dpi: float, *, opaque: bool, pillow: bool = False) -> bytes:
    """PNG bytes of an ``(h, w, 4)`` uint8 image, RGB when ``opaque``, at zlib level 1.

    With imagecodecs (and not ``pillow``): libpng, every row filtered ``up``, and a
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
    pixels = np.ascontiguousarray(rgba[..., :3] if opaque else rgba)
    png = bytes(encode(pixels, level=1, filter=_LIBPNG_FILTER_UP))
    return _with_phys(png, dpi)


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


class _Layers:
    """What a reused figure keeps between renders (see :func:`_render`).

    ``static``: the artists that are the same for every entity (figure and axes
    backgrounds, axis labels), drawn once into ``background``; ``legends``: the
    pixels of each legend drawn before, by its content (:func:`_legend`).
    """

    __slots__ = ("background", "key", "legends", "static")

    def __init__(self, fig: Figure) -> None:
        self.static = [fig.patch]
        for ax in fig.axes:
            self.static += [ax.patch, ax.xaxis.label, ax.yaxis.label]
        self.background = None
        self.key: tuple | None = None
        self.legends: OrderedDict[tuple, object] = OrderedDict()


def _render(fig: Figure) -> None:
    """Draw ``fig`` into its Agg buffer, reusing what its :class:`_Layers` kept.

    The background (static artists) is drawn once and restored (a copy of the
    buffer) for each entity; a legend drawn before with the same content is not
    drawn again but its pixels restored. Both lie where nothing else draws (the
    backgrounds below everything, axis labels and legends in the margins), so the
    pixels are those of a full draw, bar the order of the overlaps of the axis labels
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
    else:
        canvas.restore_region(layers.background)
    hidden = [a for a in layers.static if a.get_visible()]
    pasted, fresh = [], []
    for ax in fig.axes:
        leg = ax.get_legend()
        lkey = getattr(leg, "_ident_key", None)
        if leg is None or lkey is None or not leg.get_visible():
            continue
        if lkey in layers.legends:
            layers.legends.move_to_end(lkey)
            pasted.append(layers.legends[lkey])
            hidden.append(leg)
        else:
            fresh.append((lkey, leg))
    for artist in hidden:
        artist.set_visible(False)
    try:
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
