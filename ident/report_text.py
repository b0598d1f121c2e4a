"""Text of the report's figures drawn at whole pixels, and its pixels kept by content.

matplotlib's Agg renderer (3.11) lays out and rasterises every text glyph by glyph at
every draw (a layout per string, then FreeType per glyph): text was the largest part
of drawing a ship's figures, which hold some fifteen tick labels. The canvas of this
module (:class:`TextCanvas`, every report figure's) draws them with a renderer that

- places each text's origin on a whole device pixel (matplotlib up to 3.10 placed a
  text's bitmap so; 3.11 places glyphs to 1/64 pixel). The text moves by at most half
  a device pixel (a quarter of a CSS pixel at ``PIXEL_RATIO`` 2), its glyphs'
  antialiased edges rasterised there; nothing else of a figure changes;
- keeps the pixels of a text drawn a second time (a tick label seen before) with
  their offset from that whole-pixel origin, when they were drawn on a plain
  background (every pixel of their box and a 2-pixel margin one colour, as the figure's
  margins are): a later draw of the same text, with the same font, size, colour and
  rendering settings, on the same plain background, pastes them. The glyphs of a text
  at a whole-pixel origin do not depend on where it is, so the pasted pixels are those
  a draw would give.

Texts seen once (a title naming its entity) are drawn as usual, never copied; rotated,
clipped and mathtext texts are drawn as usual (at the whole-pixel origin too).
"""

from __future__ import annotations

from collections import OrderedDict

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg
from matplotlib.font_manager import findfont

__all__ = ["TextCanvas"]

#: Texts whose pixels a renderer keeps (least recently used dropped first).
_KEPT = 512
#: Texts seen once that a renderer remembers (a second sighting keeps the pixels).
_SEEN = 4096
#: Plain margin around a kept text's changed pixels, device pixels: its glyphs' faintest
#: edge pixels may not change a background, but lie within it.
_MARGIN = 2
#: rcParams that change how a text is rasterised (part of a kept text's key).
_TEXT_RC = ("text.hinting", "text.hinting_factor", "text.kerning_factor", "text.antialiased")


class _TextRenderer(RendererAgg):
    """An Agg renderer that draws text at whole pixels and keeps repeated texts' pixels.

    ``keep_texts``: False draws every text (at whole pixels), keeping and pasting none;
    ``pasted``: how many texts were pasted instead of drawn.
    """

    def __init__(self, width, height, dpi) -> None:
        super().__init__(width, height, dpi)
        self.keep_texts = True
        self.pasted = 0
        self._ident_kept: OrderedDict[tuple, tuple] = OrderedDict()
        self._ident_seen: OrderedDict[tuple, None] = OrderedDict()

    def draw_text(self, gc, x, y, s, prop, angle, ismath=False, mtext=None):
        # the origin on a whole pixel: the glyphs' pixels then do not depend on it
        x, y = float(round(x)), float(round(y))
        key = None
        if self.keep_texts and not ismath:
            key = _text_key(self, gc, s, prop, angle, mtext)
        if key is None:
            return super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)
        buf = np.asarray(self.buffer_rgba())
        ix, iy = int(x), int(y)
        if self._paste(buf, key, ix, iy):
            return None
        if key not in self._ident_seen:
            self._ident_seen[key] = None
            while len(self._ident_seen) > _SEEN:
                self._ident_seen.popitem(last=False)
            return super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)
        # seen before: drawn, and its pixels kept when its background was plain
        w, h, d = self.get_text_width_height_descent(s, prop, ismath=False)
        pad = _MARGIN + 2 + int(0.5 * prop.get_size_in_points() * self.dpi / 72.0)
        r0, r1 = max(iy - int(h - d) - pad, 0), min(iy + int(d) + pad + 1, buf.shape[0])
        c0, c1 = max(ix - pad, 0), min(ix + int(w) + pad + 1, buf.shape[1])
        if r1 <= r0 or c1 <= c0:
            return super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)
        before = buf[r0:r1, c0:c1].copy()
        super().draw_text(gc, x, y, s, prop, angle, ismath, mtext)
        self._keep(key, buf, before, r0, c0, ix, iy)
        return None

    def _paste(self, buf: np.ndarray, key: tuple, x: int, y: int) -> bool:
        """Paste the kept pixels of ``key`` at origin ``(x, y)`` if its background is plain."""
        kept = self._ident_kept.get(key)
        if kept is None:
            return False
        dy, dx, pixels, background = kept
        r, c = y + dy, x + dx
        h, w = pixels.shape[:2]
        if r < 0 or c < 0 or r + h > buf.shape[0] or c + w > buf.shape[1]:
            return False
        dest = buf[r : r + h, c : c + w]
        if not (dest.view(np.uint32) == background).all():
            return False
        dest[...] = pixels
        self._ident_kept.move_to_end(key)
        self.pasted += 1
        return True

    def _keep(self, key, buf, before, r0: int, c0: int, x: int, y: int) -> None:
        """Keep the pixels a text changed (and a margin), if they were on a plain background."""
        after = buf[r0 : r0 + before.shape[0], c0 : c0 + before.shape[1]]
        changed = (after.view(np.uint32) != before.view(np.uint32))[..., 0]
        rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
        if rows.size == 0:
            return
        a, b = rows[0] - _MARGIN, rows[-1] + 1 + _MARGIN
        c, d = cols[0] - _MARGIN, cols[-1] + 1 + _MARGIN
        if a < 0 or c < 0 or b > before.shape[0] or d > before.shape[1]:
            return  # the text reaches its box's edge (or the canvas's): not kept
        under = before[a:b, c:d].view(np.uint32)
        background = under[0, 0, 0]
        if not (under == background).all():
            return
        self._ident_kept[key] = (r0 + a - y, c0 + c - x, after[a:b, c:d].copy(), background)
        while len(self._ident_kept) > _KEPT:
            self._ident_kept.popitem(last=False)


def _text_key(renderer, gc, s: str, prop, angle: float, mtext) -> tuple | None:
    """What a text's pixels at a whole-pixel origin depend on; None: never kept.

    Rotated and clipped texts are not kept (their pixels depend on more than this).
    """
    if angle != 0 or gc.get_clip_rectangle() is not None or gc.get_clip_path()[0] is not None:
        return None
    features = getattr(mtext, "get_fontfeatures", lambda: None)() if mtext is not None else None
    language = getattr(mtext, "get_language", lambda: None)() if mtext is not None else None
    return (
        s,
        findfont(prop),
        tuple(prop.get_family()),
        prop.get_style(),
        prop.get_variant(),
        prop.get_weight(),
        prop.get_stretch(),
        prop.get_size_in_points(),
        renderer.dpi,
        tuple(gc.get_rgb()),
        gc.get_alpha(),
        gc.get_forced_alpha(),
        gc.get_antialiased(),
        None if features is None else tuple(features),
        None if language is None else str(language),
        tuple(mpl.rcParams[k] for k in _TEXT_RC),
    )


class TextCanvas(FigureCanvasAgg):
    """An Agg canvas whose renderer draws text at whole pixels and keeps repeated texts.

    See the module's docstring. Everything but text is drawn as by
    :class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`.
    """

    def get_renderer(self):
        w, h = self.get_width_height(physical=True)
        key = w, h, self.figure.dpi
        if self._lastKey != key:
            self.renderer = _TextRenderer(w, h, self.figure.dpi)
            self._lastKey = key
        return self.renderer
