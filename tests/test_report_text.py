"""Tests of ident.report_text: text at whole pixels, repeated texts' pixels pasted."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ident.report_text import TextCanvas


def _figure(texts, patch=None) -> Figure:
    """A 400x200-pixel figure with ``texts`` ``(x, y, string)`` in pixels (from bottom left).

    ``patch``: ``(x0, y0, x1, y1)`` pixels of a grey rectangle drawn under the texts.
    """
    fig = Figure(figsize=(4, 2), dpi=100)
    TextCanvas(fig)
    if patch is not None:
        from matplotlib.patches import Rectangle

        x0, y0, x1, y1 = patch
        fig.patches.append(
            Rectangle((x0, y0), x1 - x0, y1 - y0, transform=None, color="0.7", figure=fig)
        )
    for x, y, s in texts:
        fig.text(x, y, s, transform=None, fontsize=11)
    return fig


def _draw(fig: Figure, keep: bool = True) -> np.ndarray:
    renderer = fig.canvas.get_renderer()
    renderer.keep_texts = keep
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()


def test_a_text_is_drawn_at_a_whole_pixel():
    """The same text at x = 40.3 and at x = 240.0: the same pixels, 200 pixels apart."""
    fig = _figure([(40.3, 100.4, "0.25"), (240.0, 100.0, "0.25")])
    img = _draw(fig, keep=False)[:, :, 0]
    left, right = img[:, :200], img[:, 200:]
    assert (left < 255).any() and np.array_equal(left, right)


def test_pasted_texts_have_the_pixels_of_a_draw():
    """Repeated texts pasted on a plain background, drawn on any other: as drawn by matplotlib."""
    texts = [(10 + 37.37 * i, 20 + 13.61 * i, s) for i in range(10) for s in ("-0.5",)]
    texts += [(200 + 9.3 * i, 150.2, "0.1") for i in range(3)]  # overlapping: not plain
    # some on the grey patch, some across its edge (drawn, not pasted)
    fig = _figure(texts, patch=(150, 40, 260, 120))
    fast = _draw(fig)
    renderer = fig.canvas.get_renderer()
    assert renderer.pasted >= 3
    assert np.array_equal(fast, _draw(fig, keep=False))
    # a second draw pastes every plain one, the same pixels again
    before = renderer.pasted
    assert np.array_equal(_draw(fig), fast)
    assert renderer.pasted > before


def test_a_text_changed_in_colour_or_size_is_not_pasted():
    fig = _figure([(20 + 50 * i, 100, "12.5") for i in range(3)])
    _draw(fig)
    fig.texts[2].set_color("tab:red")
    fig.texts[1].set_fontsize(14)
    assert np.array_equal(_draw(fig), _draw(fig, keep=False))
    red = _draw(fig)[:, 120:200]
    assert ((red[..., 0] > red[..., 2] + 50) & (red[..., 0] > 150)).any()  # red ink drawn
