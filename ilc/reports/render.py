"""The one report renderer: a document of blocks written as Markdown and HTML.

Every report (``ilc reproduce``, ``ilc analyze``, later ones) builds a
:class:`Document` of headings, paragraphs, tables, code blocks, figures and
bullet lists, and :meth:`Document.write` renders it twice: ``report.md``
(figures linked) and ``report.html`` (figures embedded).  :func:`fmt` is
the one number formatter; numbers in prose are formatted by it from
measured values, never typed in.
"""

from __future__ import annotations

import base64
import functools
import html
import math
import re
import struct
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["fmt", "fmt_poles", "Document", "pyplot", "new_figure", "save_figure", "log_axis",
           "side_legend", "png_bytes", "FIGURE_DPI"]


def fmt(v: object, digits: int = 3) -> str:
    """A number for a report: ``digits`` significant digits (``g`` format).

    None prints as ``-``, strings unchanged, booleans as yes/no, non-finite
    values as ``inf``/``nan``.

    Parameters
    ----------
    v : float, int, bool, str or None
        The value (numpy scalars too).
    digits : int, optional
        Significant digits of a float; integers are printed in full.

    Returns
    -------
    str
    """
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return str(v)
    return f"{v:.{digits}g}"


def fmt_poles(poles, digits: int = 4) -> str:
    """Poles ``[[re, im], ...]`` or complex numbers, a conjugate pair written once as ``±``."""
    pairs = [[float(np.real(p)), float(np.imag(p))] if not isinstance(p, (list, tuple))
             else [float(p[0]), float(p[1])] for p in poles]
    out = []
    for real, im in pairs:
        if im < 0 and [real, -im] in pairs:
            continue
        out.append(fmt(real, digits) if im == 0
                   else f"{fmt(real, digits)} ± {fmt(abs(im), digits)}j")
    return ", ".join(out)


def _inline_html(text: str) -> str:
    """The inline Markdown the reports use (``code``, **bold**) as HTML, the rest escaped."""
    out = html.escape(text)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<b>\1</b>", out)


def pyplot():
    """matplotlib's pyplot on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: resolution of the report figures (dots per inch)
FIGURE_DPI = 90


def new_figure(width: float, height: float, margins: tuple[float, float, float, float],
               rows: int = 1, cols: int = 1, hspace: float = 0.35, wspace: float = 0.3,
               **subplot_kw):
    """A figure on its own Agg canvas (no pyplot) with a fixed layout.

    A fixed layout replaces ``tight_layout``, which costs a full extra draw
    per figure; the margins are in inches so that a label fits whatever the
    figure's size (``tests/test_report_figures.py`` checks nothing is clipped).
    The canvas writes PNGs with :func:`png_bytes`: the pixels of matplotlib's
    Agg canvas with one PNG row filter instead of PIL's trial of five.

    Parameters
    ----------
    width, height : float
        Figure size (inches).
    margins : (left, right, bottom, top)
        Space (inches) between the figure's edges and the axes grid.
    rows, cols : int
        Axes grid.
    hspace, wspace : float
        Space between the axes (fractions of an axes' height and width).
    **subplot_kw
        Passed to :meth:`~matplotlib.figure.Figure.subplots` (``sharex``, ...).

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : ndarray of Axes, shape (rows, cols), squeezed
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    _report_canvas()(fig)
    left, right, bottom, top = margins
    axes = fig.subplots(rows, cols, squeeze=False, **subplot_kw)
    fig.subplots_adjust(left=left / width, right=1.0 - right / width,
                        bottom=bottom / height, top=1.0 - top / height, hspace=hspace,
                        wspace=wspace)
    return fig, (axes[0, 0] if rows == cols == 1 else axes.squeeze())


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _power_of_ten(value: float, _pos=None) -> str:
    if value <= 0 or not math.isfinite(value):
        return ""
    exponent = math.log10(value)
    if abs(exponent - round(exponent)) > 1e-9:
        return ""
    return "10" + str(int(round(exponent))).translate(_SUPERSCRIPT)


def log_axis(ax, axis: str = "y", max_ticks: int = 8) -> None:
    """Log scale with labelled decades only and no minor ticks.

    Tick labels are Unicode powers of ten (``10⁻⁸``), not mathtext, and
    there are no minor ticks: both would cost more than drawing the data.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    axis : {"x", "y"}
    max_ticks : int, optional
        Most major ticks (whole decades are skipped to stay below it).
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullLocator

    target = ax.yaxis if axis == "y" else ax.xaxis
    (ax.set_yscale if axis == "y" else ax.set_xscale)("log")
    target.set_major_locator(LogLocator(base=10.0, numticks=max_ticks))
    target.set_minor_locator(NullLocator())
    target.set_major_formatter(FuncFormatter(_power_of_ten))


#: a side legend's geometry, in multiples of its font size (matplotlib's legend defaults:
#: border pad 0.4, handle length 2.0, handle-text pad 0.8, one row of text 1.16 plus the label
#: spacing 0.5)
_LEGEND_PAD, _LEGEND_HANDLE, _LEGEND_TEXT_PAD, _LEGEND_ROW = 0.4, 2.0, 0.8, 1.66


def side_legend(ax, x: float = 1.02, fontsize: float = 7.0) -> list:
    """The axes' labelled artists listed beside it: a sample of each line, then its label.

    What ``ax.legend(loc="upper left", bbox_to_anchor=(x, 1), frameon=False)``
    shows for lines, drawn as one short line and one text per entry at
    fixed offsets (in points) from the axes' top right: a matplotlib legend
    packs its entries again at every draw, which costs more than the rest of
    a report figure.  The entries are artists of ``ax`` (cleared with its
    lines and texts).  Axes with other labelled artists (patches, collections)
    get that matplotlib legend instead.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Its lines with a label (not starting with ``_``) are listed, in order.
    x : float, optional
        Left edge of the legend, in axes fractions.
    fontsize : float, optional
        Label size (points); the geometry scales with it.

    Returns
    -------
    list of Artist
        The samples and labels added (or the one legend).
    """
    from matplotlib.lines import Line2D
    from matplotlib.text import Text
    from matplotlib.transforms import Affine2D, ScaledTranslation

    handles, labels = ax.get_legend_handles_labels()
    if not all(isinstance(h, Line2D) for h in handles):
        return [ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(x, 1.0),
                          borderaxespad=0.0, fontsize=fontsize, frameon=False)]
    # points from the legend's corner -> display, whatever the dpi of the draw
    corner = (Affine2D().scale(1 / 72) + ax.figure.dpi_scale_trans
              + ScaledTranslation(x, 1.0, ax.transAxes))
    em = fontsize
    x0 = _LEGEND_PAD * em
    x1 = x0 + _LEGEND_HANDLE * em
    added = []
    for row, (handle, label) in enumerate(zip(handles, labels, strict=True)):
        y = -(_LEGEND_PAD + _LEGEND_ROW / 2 + _LEGEND_ROW * row) * em
        sample = Line2D([x0, (x0 + x1) / 2, x1], [y, y, y])
        sample.update_from(handle)          # colour, line style and width, marker
        sample.set(transform=corner, clip_on=False, clip_path=None, label="_legend",
                   markevery=[1])           # the marker once, in the middle
        text = Text(x1 + _LEGEND_TEXT_PAD * em, y, label, fontsize=fontsize, va="center",
                    ha="left", transform=corner, clip_on=False)
        for artist in (sample, text):
            ax.add_artist(artist)
            added.append(artist)
    return added


def png_bytes(rgba, dpi: float | None = None) -> bytes:
    """A PNG of an 8-bit RGBA image: RGB when every pixel is opaque, each row stored as
    its difference from the row above (PNG filter "Up"), compressed by zlib at level 3.

    PIL's encoder tries every PNG filter on every row, which costs more than the
    compression; plots of lines on a plain background compress well with one filter.

    Parameters
    ----------
    rgba : ndarray, shape (height, width, 4), uint8
        Rows top first.
    dpi : float, optional
        Written as the image's physical resolution (``pHYs``).

    Returns
    -------
    bytes
    """
    rgba = np.asarray(rgba)
    if rgba.dtype != np.uint8 or rgba.ndim != 3 or rgba.shape[2] != 4 or 0 in rgba.shape:
        raise ValueError(f"png_bytes needs a non-empty (height, width, 4) uint8 image, got "
                         f"{rgba.dtype} {rgba.shape}")
    height, width = rgba.shape[:2]
    opaque = bool(np.all(rgba[:, :, 3] == 255))
    rows = (rgba[:, :, :3] if opaque else rgba).reshape(height, -1)
    filtered = np.empty((height, rows.shape[1] + 1), np.uint8)
    filtered[:, 0] = 2                          # filter type "Up"
    filtered[0, 1:] = rows[0]                   # the row above the first is zeros
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])   # modulo 256, as PNG wants

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body)))

    out = [b"\x89PNG\r\n\x1a\n",
           chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2 if opaque else 6,
                                      0, 0, 0))]
    if dpi:
        per_metre = round(dpi / 0.0254)
        out.append(chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1)))
    out += [chunk(b"IDAT", zlib.compress(filtered.tobytes(), 3)), chunk(b"IEND", b"")]
    return b"".join(out)


@functools.cache
def _report_canvas():
    """The Agg canvas of the report figures: PNGs by :func:`png_bytes`."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    class ReportCanvas(FigureCanvasAgg):
        # savefig passes a third party's print method every option (dpi, facecolor, ...):
        # the figure already carries them when the method runs
        def print_png(self, filename_or_obj, **_options):
            FigureCanvasAgg.draw(self)
            data = png_bytes(np.asarray(self.buffer_rgba()), self.figure.dpi)
            if hasattr(filename_or_obj, "write"):
                filename_or_obj.write(data)
            else:
                Path(filename_or_obj).write_bytes(data)

    return ReportCanvas


def save_figure(fig, path, dpi: float = FIGURE_DPI) -> Path:
    """Write ``fig`` as PNG (:func:`png_bytes` for the report figures' own canvas).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
    dpi : float, optional

    Returns
    -------
    Path
    """
    import matplotlib

    path = Path(path)
    # unhinted glyphs draw faster, with no visible change at this resolution
    with matplotlib.rc_context({"text.hinting": "no_hinting"}):
        fig.savefig(path, dpi=dpi)
    return path


@dataclass
class _Block:
    kind: str
    text: str = ""
    level: int = 2
    header: list = field(default_factory=list)
    rows: list = field(default_factory=list)
    items: list = field(default_factory=list)


class Document:
    """A report: blocks appended in order, rendered to Markdown and HTML.

    Parameters
    ----------
    title : str
    """

    def __init__(self, title: str):
        self.title = title
        self.blocks: list[_Block] = []

    def heading(self, text: str, level: int = 2) -> Document:
        """A section heading.

        Parameters
        ----------
        text : str
        level : int, optional
            Heading level (1 is the title's).

        Returns
        -------
        Document
            This document (calls chain).
        """
        self.blocks.append(_Block("heading", text, level))
        return self

    def paragraph(self, text: str) -> Document:
        """One paragraph.

        Parameters
        ----------
        text : str
            Inline Markdown (``code``, **bold**).

        Returns
        -------
        Document
            This document (calls chain).
        """
        self.blocks.append(_Block("paragraph", text))
        return self

    def table(self, header: Sequence[str], rows: Iterable[Sequence[object]],
              caption: str | None = None) -> Document:
        """A table; cells are formatted with :func:`fmt` unless already strings.

        Parameters
        ----------
        header : sequence of str
            Column titles.
        rows : iterable of sequences
            One sequence of cells per row.
        caption : str, optional
            Printed above the table.

        Returns
        -------
        Document
            This document (calls chain).
        """
        self.blocks.append(_Block("table", caption or "", header=list(header),
                                  rows=[[fmt(c) for c in r] for r in rows]))
        return self

    def code(self, text: str) -> Document:
        """A preformatted code block.

        Parameters
        ----------
        text : str

        Returns
        -------
        Document
            This document (calls chain).
        """
        self.blocks.append(_Block("code", text))
        return self

    def figure(self, name: str, caption: str) -> Document:
        """A PNG in the output folder, by file name.

        Parameters
        ----------
        name : str
            File name of the PNG, relative to the folder given to :meth:`write`.
        caption : str
            Caption (and alternative text).

        Returns
        -------
        Document
            This document (calls chain).
        """
        self.blocks.append(_Block("figure", caption, items=[name]))
        return self

    def bullets(self, items: Iterable[str]) -> Document:
        """A bullet list.

        Parameters
        ----------
        items : iterable of str
            One entry per bullet (inline Markdown).

        Returns
        -------
        Document
            This document (calls chain).
        """
        self.blocks.append(_Block("bullets", items=list(items)))
        return self

    # ----------------------------------------------------------- rendering
    def markdown(self) -> str:
        """The document as Markdown (figures linked by file name)."""
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if b.kind == "heading":
                out += ["#" * b.level + " " + b.text, ""]
            elif b.kind == "paragraph":
                out += [b.text, ""]
            elif b.kind == "table":
                if b.text:
                    out += [f"**{b.text}**", ""]
                out.append("| " + " | ".join(h.replace("|", "\\|") for h in b.header) + " |")
                out.append("|" + "---|" * len(b.header))
                out += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |"
                        for r in b.rows]
                out.append("")
            elif b.kind == "code":
                out += ["```", b.text, "```", ""]
            elif b.kind == "figure":
                out += [f"![{b.text}]({b.items[0]})", "", f"*{b.text}*", ""]
            elif b.kind == "bullets":
                out += [f"- {i}" for i in b.items] + [""]
        return "\n".join(out)

    def html(self, folder: Path) -> str:
        """The document as one HTML page (figures embedded).

        Parameters
        ----------
        folder : Path
            The folder holding the figures' PNG files.

        Returns
        -------
        str
        """
        esc = html.escape
        body = [f"<h1>{esc(self.title)}</h1>"]
        for b in self.blocks:
            if b.kind == "heading":
                body.append(f"<h{b.level}>{esc(b.text)}</h{b.level}>")
            elif b.kind == "paragraph":
                body.append(f"<p>{_inline_html(b.text)}</p>")
            elif b.kind == "table":
                if b.text:
                    body.append(f"<p><b>{esc(b.text)}</b></p>")
                body.append("<table><thead><tr>" + "".join(f"<th>{esc(h)}</th>"
                                                            for h in b.header)
                            + "</tr></thead><tbody>")
                body += ["<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>"
                         for r in b.rows]
                body.append("</tbody></table>")
            elif b.kind == "code":
                body.append(f"<pre>{esc(b.text)}</pre>")
            elif b.kind == "figure":
                data = base64.b64encode((folder / b.items[0]).read_bytes()).decode()
                body.append(f'<figure><img alt="{esc(b.text)}" '
                            f'src="data:image/png;base64,{data}"/>'
                            f"<figcaption>{esc(b.text)}</figcaption></figure>")
            elif b.kind == "bullets":
                body += ["<ul>"] + [f"<li>{_inline_html(i)}</li>" for i in b.items] + ["</ul>"]
        style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}"
                 "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
                 "padding:.2em .6em;text-align:right}img{max-width:100%}"
                 "figcaption{font-style:italic;font-size:90%}pre{background:#f4f4f4;"
                 "padding:.5em}")
        return ("<!DOCTYPE html><html><head><meta charset='utf-8'>"
                f"<title>{esc(self.title)}</title><style>{style}</style></head>"
                "<body>" + "\n".join(body) + "</body></html>")

    def write(self, folder, stem: str = "report") -> tuple[Path, Path]:
        """Write ``<stem>.md`` and ``<stem>.html`` into ``folder``; return both paths."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        md, ht = folder / f"{stem}.md", folder / f"{stem}.html"
        md.write_text(self.markdown())
        ht.write_text(self.html(folder))
        return md, ht
