"""The report figures' own rendering shortcuts give matplotlib's pixels (issue 9).

``ilc reproduce`` draws its twelve figures on a canvas that writes PNGs with one row
filter (:func:`ilc.reports.render.png_bytes`), and lists each axes' lines with
:func:`ilc.reports.render.side_legend` instead of a matplotlib legend.  The first must
not change a pixel; the legend must list every labelled line, in order, beside the
axes.
"""

import io

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.text import Text
from PIL import Image

from ilc.reports.figures import FigurePool
from ilc.reports.render import log_axis, new_figure, png_bytes, save_figure, side_legend


def _draw(fig):
    fig.suptitle("a title, θ₁ and 10⁻⁸", fontsize=9)
    ax = fig.axes[0]
    t = np.linspace(0.0, 3.0, 3001)
    ax.plot(t, np.exp(-t) * 1e-3 + 1e-9, "-", label="Error 1, trial 20")
    ax.plot(t[::300], np.exp(-t[::300]) * 1e-4 + 1e-9, "o--", ms=3, label="Error 2, in run")
    ax.axhline(1e-6, color="k", ls="-.", label="target: 1e-06 rad")
    ax.set_ylabel("max |position error| (rad)")
    ax.set_xlabel("t (s)")
    log_axis(ax)


def _pixels(fig, dpi=90):
    fig.set_dpi(dpi)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()


def test_png_bytes_decode_to_the_canvas_pixels(tmp_path):
    fig, _ = new_figure(4.0, 3.0, (0.9, 0.2, 0.5, 0.4))
    _draw(fig)
    path = save_figure(fig, tmp_path / "f.png", dpi=72)
    drawn = np.asarray(fig.canvas.buffer_rgba()).copy()     # what savefig drew
    with Image.open(path) as img:
        assert img.mode == "RGB" and img.size == (288, 216)
        assert img.info["dpi"] == pytest.approx((72, 72), abs=0.01)
        decoded = np.asarray(img)
    assert drawn.shape == (216, 288, 4) and np.array_equal(decoded, drawn[:, :, :3])
    rng = np.random.default_rng(0)
    rgba = rng.integers(0, 256, (17, 23, 4), dtype=np.uint8)   # some pixels transparent
    with Image.open(io.BytesIO(png_bytes(rgba))) as img:
        assert img.mode == "RGBA" and np.array_equal(np.asarray(img), rgba)
    opaque = rgba.copy()
    opaque[:, :, 3] = 255
    with Image.open(io.BytesIO(png_bytes(opaque, dpi=100))) as img:
        assert img.mode == "RGB" and np.array_equal(np.asarray(img), opaque[:, :, :3])
    for bad in (rgba / 255.0, rgba[:, :, :3], rgba[:0]):    # float, RGB, empty
        with pytest.raises(ValueError, match="png_bytes needs"):
            png_bytes(bad)


def test_report_canvas_draws_matplotlibs_pixels():
    """A figure on the report canvas has the pixels of the same figure on matplotlib's
    own Agg canvas (the canvas changes only how the PNG is written)."""
    fig, _ = new_figure(5.0, 3.0, (0.9, 1.8, 0.5, 0.45))
    _draw(fig)
    side_legend(fig.axes[0])
    first = _pixels(fig)
    stock = Figure(figsize=(5.0, 3.0))
    FigureCanvasAgg(stock)
    stock.subplots()
    stock.subplots_adjust(left=0.9 / 5, right=1 - 1.8 / 5, bottom=0.5 / 3, top=1 - 0.45 / 3)
    _draw(stock)
    side_legend(stock.axes[0])
    assert np.array_equal(first, _pixels(stock))


def test_side_legend_lists_every_labelled_line_beside_the_axes():
    fig, ax = new_figure(6.0, 3.0, (0.9, 2.2, 0.5, 0.4))
    _draw(fig)
    ax.plot([0, 1], [1e-5, 1e-4], label="_hidden")
    added = side_legend(ax)
    texts = [a for a in added if isinstance(a, Text)]
    assert [t.get_text() for t in texts] == ["Error 1, trial 20", "Error 2, in run",
                                            "target: 1e-06 rad"]
    samples = [a for a in added if not isinstance(a, Text)]
    assert [s.get_linestyle() for s in samples] == ["-", "--", "-."]
    assert samples[1].get_marker() == "o" and samples[0].get_color() == ax.lines[0].get_color()
    renderer = fig.canvas.get_renderer()
    axes_box = ax.get_window_extent(renderer)
    boxes = [t.get_window_extent(renderer) for t in texts]
    assert all(b.x0 > axes_box.x1 and b.x1 < fig.bbox.x1 for b in boxes)
    assert all(a.y0 > b.y1 for a, b in zip(boxes, boxes[1:], strict=False))  # top down
    assert boxes[0].y1 <= axes_box.y1 + 1
    # the axes' limits ignore the entries
    before = ax.get_ylim()
    ax.relim()
    ax.autoscale_view()
    assert ax.get_ylim() == pytest.approx(before)


def test_a_pooled_figure_is_cleared_of_its_legend():
    pool = FigurePool()
    fig, axes = pool.get("trials")
    for ax in axes:
        ax.plot([1, 2], [1e-3, 1e-4], label="a line")
        side_legend(ax)
    again, axes = pool.get("trials")
    assert again is fig
    assert all(not ax.lines and not ax.texts for ax in axes)


def test_side_legend_of_other_artists_is_a_matplotlib_legend():
    from matplotlib.legend import Legend

    fig, ax = new_figure(6.0, 3.0, (0.9, 2.2, 0.5, 0.4))
    ax.plot([0, 1], [0, 1], label="a line")
    ax.fill_between([0, 1], [0, 0], [1, 1], alpha=0.2, label="a band")
    (legend,) = side_legend(ax)
    assert isinstance(legend, Legend) and ax.get_legend() is legend
    assert [t.get_text() for t in legend.get_texts()] == ["a line", "a band"]
