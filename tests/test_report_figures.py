"""Every figure of both reports: nothing clipped, every axis labelled with its unit.

``ilc reproduce --extras`` and ``ilc analyze`` run on short trials; each figure is checked
as it is saved (``Figure.savefig`` wrapped, so the check does not depend on how a report
draws its figures): the saved PNG has a blank border (a clipped title or legend would
reach the edge), the tight bounding box of all artists and every visible text lies inside
the canvas, and every axes has a y label, and an x label where its tick labels show, that
ends with a unit in parentheses (a trial number is a count: no unit).
"""

import os
import re
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread
from matplotlib.text import Text

from ilc.reports.analysis import FIGURES, analyze
from ilc.reports.reproduce import reproduce

pytestmark = pytest.mark.fmu

#: the units a figure axis may carry (the last parenthesised group of its label)
UNITS = {"s", "ms", "rad", "rad/s", "N m", "1/s", "dimensionless"}
#: axes that count something (no unit)
COUNTS = re.compile(r"^trial( k| k\+1)?$")
_UNIT = re.compile(r"\(([^()]*)\)\s*$")
# a saved image's border this wide must be background: anything there was cut by the edge
BORDER_PX = 2


def _check(fig: Figure, path) -> list[str]:
    """What is wrong with one saved figure (empty when nothing is)."""
    problems = []
    img = imread(path)
    edge = np.concatenate([img[:BORDER_PX].reshape(-1, img.shape[2]),
                           img[-BORDER_PX:].reshape(-1, img.shape[2]),
                           img[:, :BORDER_PX].reshape(-1, img.shape[2]),
                           img[:, -BORDER_PX:].reshape(-1, img.shape[2])])
    if np.any(edge[:, :3] < 0.98):
        problems.append("drawing reaches the image's edge")
    renderer = fig.canvas.get_renderer()
    width, height = fig.get_size_inches()
    tight = fig.get_tightbbox(renderer)
    eps = 1e-3
    if tight.x0 < -eps or tight.y0 < -eps or tight.x1 > width + eps or tight.y1 > height + eps:
        problems.append(f"tight bounding box {tight.bounds} outside the {width}x{height} canvas")
    canvas = fig.bbox
    # tick labels are in the axes' tight boxes above; those outside the view are not drawn
    ticks = {id(label) for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)
             for tick in axis.get_major_ticks() + axis.get_minor_ticks()
             for label in (tick.label1, tick.label2)}
    for text in fig.findobj(Text):
        if id(text) in ticks or not (text.get_visible() and text.get_text().strip()):
            continue
        box = text.get_window_extent(renderer)
        if (box.x0 < canvas.x0 - 1 or box.y0 < canvas.y0 - 1 or box.x1 > canvas.x1 + 1
                or box.y1 > canvas.y1 + 1):
            problems.append(f"text {text.get_text()!r} clipped")
    for ax in fig.axes:
        labels = [("y", ax.get_ylabel())]
        if any(t.get_visible() and t.get_text() for t in ax.get_xticklabels()):
            labels.append(("x", ax.get_xlabel()))
        for which, label in labels:
            unit = _UNIT.search(label)
            if not label.strip():
                problems.append(f"axes {ax.get_title()!r}: no {which} label")
            elif COUNTS.match(label):
                continue
            elif unit is None or unit.group(1).strip("$ ") not in UNITS:
                problems.append(f"{which} label {label!r} names no unit")
    return problems


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("figures")


@pytest.fixture(scope="module")
def saved(report_dir, monkeypatch_module):
    """Both reports on short trials; ``{file name: problems}`` of every figure saved."""
    found = {}
    real = Figure.savefig

    def checked(self, fname, *args, **kwargs):
        out = real(self, fname, *args, **kwargs)
        found[str(fname).rsplit("/", 1)[-1]] = _check(self, fname)
        return out

    monkeypatch_module.setattr(Figure, "savefig", checked)
    base = report_dir
    with open(base / "log.txt", "w") as log:
        reproduce(base / "reproduce", trials=2, horizon=0.3, extras=True, stream=log)
    analyze(out=base / "analyze", trials=2, horizon=0.3)
    return found


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def test_every_figure_was_checked(saved):
    for name in FIGURES.values():
        assert name in saved
    for key in ("d-type", "pd-type", "exp-d-type", "single-motor", "single-motor-fmu"):
        for kind in ("trajectories", "errors", "error_time", "effort"):
            assert f"{key}_{kind}.png" in saved


def test_reports_say_what_the_numbers_mean(saved, report_dir):
    md = (report_dir / "reproduce" / "report.md").read_text()
    assert "That is an idealisation" in md and "fastest pole" in md
    # the dlqr loop needs the inter-sample feedforward; the hold run is measured (point 8)
    assert "a digital controller only in its feedback" in md
    assert "With the torque held over each step" in md
    # the quadratic floor against h, and no untested cubic (point 11)
    assert "does not scale as h^3" in md and "MAX_INPUT_DERIVATIVE_ORDER" in md
    analysis = (report_dir / "analyze" / "report.md").read_text()
    assert "That continuous loop is an idealisation" in analysis
    assert "digital controllers only in their feedback" in analysis
    assert "e_k\\|\\| positions (rad)" in analysis and "`floor`" in analysis


def test_nothing_clipped_and_every_axis_has_a_unit(saved):
    bad = {name: problems for name, problems in saved.items() if problems}
    assert not bad, "\n".join(f"{n}: {'; '.join(p)}" for n, p in bad.items())


@pytest.mark.parametrize("code", [
    "import ilc",
    "from ilc.cli.main import main; main(['run', '--scenario', 'pd-type', "
    "'--trials', '2', '--horizon', '0.2', '--out', {out!r}, '--quiet'])"])
def test_no_matplotlib_without_plotting(code, tmp_path):
    """matplotlib (and python-control, which imports it) only where plotting happens."""
    probe = (code.format(out=str(tmp_path / "run")) + "\nimport sys; "
             "print(sorted(m for m in ('matplotlib', 'control') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True,
                         text=True, env=dict(os.environ)).stdout.strip().splitlines()[-1]
    assert out == "[]"
