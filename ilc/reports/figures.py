"""The figures of one run (like the paper's Figs. 4-15, and what a reviewer needs beside them).

Per scenario four figures of two axes each:

- ``trajectories``: positions and velocities of the last trial against the
  references (the paper's figures; at errors of 1e-8 the curves overlap);
- ``errors``: max |error| per trial on a log axis, positions (rad) and
  velocities (rad/s) on their own axes, with the paper's Table 2 value, the
  channel's target and the first-below threshold drawn and labelled, and
  the last trial's feedforward re-simulated at a tight tolerance (verified)
  marked apart from the in-run values;
- ``error_time``: log |e(t)| of the first and the last trial;
- ``effort``: the applied torques of the first and last trial (the single
  motor: its torque and the wheel speed).

The figures have fixed layouts (margins in inches, no ``tight_layout``),
legends of plain lines and texts (:func:`~ilc.reports.render.side_legend`)
and are drawn on the reports' own Agg canvas without pyplot
(:func:`~ilc.reports.render.new_figure`): ``ilc reproduce`` spends its time
simulating, not laying out figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..experiment.metrics import error_history
from ..experiment.run import ExperimentResult
from ..plant.vocabulary import ERROR_NAMES, ERROR_UNITS, INPUT_NAMES, STATE_NAMES, Actuation
from .render import fmt, log_axis, new_figure, save_figure, side_legend

__all__ = ["scenario_figures", "FigurePool", "FIGURE_KINDS"]

#: file name suffixes of a scenario's figures, in the report's order
FIGURE_KINDS = ("trajectories", "errors", "error_time", "effort")
#: labels of the states, inputs and errors in the figures (Unicode: mathtext parsing would
#: cost more than the drawing)
STATE_LABELS = {"theta1": "θ₁", "theta2": "θ₂", "omega1": "ω₁", "omega2": "ω₂"}
INPUT_LABELS = {"tau_pivot": "τ₁ (pivot)", "tau_motor": "τ₂ (motor)"}
ERROR_LABELS = {name: f"Error {name[-1]} ({STATE_LABELS[STATE_NAMES[i]]})"
                for i, name in enumerate(ERROR_NAMES)}
_COLORS = ("C0", "C1", "C2", "C3")
# layouts (inches): a two-row trace figure and a one-axes figure with its legend on the right
_TRACE = dict(width=8.0, height=4.6, margins=(0.9, 1.75, 0.55, 0.45))
_TRIALS = dict(width=8.0, height=5.0, margins=(0.85, 2.75, 0.55, 0.45))


class FigurePool:
    """Figures reused from plot to plot, one per layout.

    Creating axes and their ticks costs more than drawing the data into
    them; a figure of the same layout is therefore cleared of its data and
    reused (ticks, and the text layouts cached by its renderer, carry over).
    One pool serves one report.
    """

    def __init__(self):
        self._figures: dict[str, tuple] = {}

    def get(self, layout: str):
        """The figure of ``layout`` (``"trace"``, ``"log-trace"``, ``"trials"``), cleared.

        Parameters
        ----------
        layout : str

        Returns
        -------
        fig, axes
        """
        if layout not in self._figures:
            self._figures[layout] = _LAYOUTS[layout]()
            return self._figures[layout]
        fig, axes = self._figures[layout]
        for ax in np.atleast_1d(axes):
            for artist in (*ax.lines, *ax.collections, *ax.texts):
                artist.remove()
            if ax.legend_ is not None:
                ax.legend_.remove()
            ax.set_title("")
            ax.relim()
            ax.autoscale_view()
        return fig, axes


def _two_rows(layout: dict, log: bool, xlabel: str, integer_x: bool = False):
    from matplotlib.ticker import MaxNLocator

    fig, axes = new_figure(rows=2, sharex=True, **layout)
    axes[-1].set_xlabel(xlabel)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        # fixed label positions: no search of the tick labels' extent at every draw
        axes_width = layout["width"] - layout["margins"][0] - layout["margins"][1]
        ax.yaxis.set_label_coords(-0.62 / axes_width, 0.5)
        if log:
            log_axis(ax, max_ticks=6)
        else:
            ax.yaxis.set_major_locator(MaxNLocator(nbins=5))
        if integer_x:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True, steps=[1, 2, 5, 10]))
    return fig, axes


_LAYOUTS = {"trace": lambda: _two_rows(_TRACE, False, "t (s)"),
            "log-trace": lambda: _two_rows(_TRACE, True, "t (s)"),
            "trials": lambda: _two_rows(_TRIALS, True, "trial", integer_x=True)}


def _short(title: str, limit: int = 80) -> str:
    """A title that fits the figure's width (the caption carries the whole of it)."""
    return title if len(title) <= limit else title[:limit - 1].rstrip(" ,:;") + "…"


def scenario_figures(result: ExperimentResult, out, prefix: str, title: str,
                     fig_numbers=None, verified=None, paper=None,
                     verify_tolerance: float | None = None,
                     pool: FigurePool | None = None) -> list[tuple[str, str]]:
    """Write the figures of one scenario; return their file names and captions.

    Parameters
    ----------
    result : ExperimentResult
    out : Path
        Output folder.
    prefix : str
        File name prefix (the scenario key).
    title : str
    fig_numbers : sequence of 4 int, optional
        The paper's figure numbers of positions, velocities, position and
        velocity errors, quoted in the captions.
    verified : sequence of 4 float, optional
        Max |Error 1..4| of the last feedforward re-simulated at
        ``verify_tolerance``: marked at the last trial.
    paper : sequence of 4 float, optional
        The paper's Table 2 values, drawn as horizontal lines.
    verify_tolerance : float, optional
        The tolerance of ``verified`` (for the legend).
    pool : FigurePool, optional
        Figures to reuse (one pool for all the scenarios of a report).

    Returns
    -------
    list of (file name, caption)
    """
    out = Path(out)
    pool = pool if pool is not None else FigurePool()
    recs = result.records
    if not recs:
        return []
    first, last = recs[0], recs[-1]
    numbers = fig_numbers or (None,) * 4
    free_wheel = result.problem.actuation is Actuation.MOTOR
    channels = list(result.problem.error_channels)
    rows = {"position": [c for c in channels if c < 2],
            "velocity": [c for c in channels if c >= 2]}
    head = _short(title)
    files = []

    def save(fig, kind, caption, pair=None):
        name = f"{prefix}_{kind}.png"
        save_figure(fig, out / name)
        like = [n for n in (numbers[i] for i in pair or ()) if n]
        files.append((name, caption + (f" (like the paper's Figs. {like[0]} and {like[1]})"
                                       if len(like) == 2 else "")))

    fig, axes = pool.get("trace")
    fig.suptitle(f"{head}\npositions and velocities, trial {last.trial}", fontsize=9)
    for ax, which in zip(axes, rows, strict=True):
        for c in rows[which]:
            label = STATE_LABELS[STATE_NAMES[c]]
            ax.plot(last.t, last.y_ref[:, c], "--", color=_COLORS[c], lw=1.8,
                    label=f"{label} reference")
            ax.plot(last.t, last.y[:, c], "-", color="k", lw=0.7,
                    label=f"{label}, trial {last.trial}")
        ax.set_ylabel(f"{which} ({ERROR_UNITS[rows[which][0]]})")
        side_legend(ax)
    if free_wheel:
        axes[0].set_title("the wheel is free (not tracked): the pendulum only", fontsize=7)
    save(fig, "trajectories", f"{title}: positions and velocities of trial {last.trial} "
         "(solid) against the references (dashed)", (0, 1))

    max_abs, _ = error_history(result.metrics)
    fig, axes = pool.get("trials")
    fig.suptitle(f"{head}\nmax |error| per trial", fontsize=9)
    for ax, which in zip(axes, rows, strict=True):
        _trial_axes(ax, result, max_abs, rows[which], which, verified, paper, verify_tolerance)
    exp = result.experiment
    save(fig, "errors", f"{title}: max |error| per trial, positions (rad) and velocities "
         f"(rad/s); targets {fmt(exp.target[0])} rad and {fmt(exp.target[1])} rad/s"
         + ("; the paper's Table 2 values dashed" if paper is not None else "")
         + ("; the last trial verified at tolerance "
            f"{fmt(verify_tolerance)} starred" if verified is not None else ""), (2, 3))

    fig, axes = pool.get("log-trace")
    fig.suptitle(f"{head}\n|error(t)| of trials {first.trial} and {last.trial}", fontsize=9)
    for ax, which in zip(axes, rows, strict=True):
        for c in rows[which]:
            for rec, style in ((first, ":"), (last, "-")):
                e = np.abs(rec.error[:, c])
                ax.plot(rec.t, np.where(e > 0, e, np.nan), style, color=_COLORS[c], lw=0.8,
                        label=f"Error {c + 1}, trial {rec.trial}")
        ax.set_ylabel(f"|{which} error| ({ERROR_UNITS[rows[which][0]]})")
        side_legend(ax)
    save(fig, "error_time", f"{title}: |error(t)| of the first (dotted) and last (solid) trial "
         "on a log axis (e(t0) = 0: the initial state is the reference's)")

    fig, axes = pool.get("trace")
    fig.suptitle(f"{head}\ncontrol effort, trials {first.trial} and {last.trial}", fontsize=9)
    if free_wheel:
        effort = (("tau", 1, f"{INPUT_LABELS['tau_motor']} (N m)"),
                  ("y", 3, f"wheel speed {STATE_LABELS['omega2']} (rad/s)"))
    else:
        effort = tuple(("tau", j, f"{INPUT_LABELS[n]} (N m)") for j, n in enumerate(INPUT_NAMES))
    hw = getattr(result.problem, "hardware", None)
    limits = {} if hw is None or not hw.enabled else {
        ("tau", 1): (hw.motor_torque_limit, "torque limit"),
        ("y", 3): (hw.wheel_speed_limit, "wheel speed limit")}
    for ax, (field, col, ylabel) in zip(axes, effort, strict=True):
        for rec, style in ((first, ":"), (last, "-")):
            ax.plot(rec.t, getattr(rec, field)[:, col], style, lw=0.9,
                    label=f"trial {rec.trial}")
        if (field, col) in limits:      # the rig's limits, which the run's guard enforces
            value, name = limits[field, col]
            for sign in (1.0, -1.0):
                ax.axhline(sign * value, color="0.35", lw=0.8, ls="--",
                           label=f"{name} ±{fmt(value)}" if sign > 0 else None)
        ax.set_ylabel(ylabel)
        side_legend(ax)
    save(fig, "effort", f"{title}: " + (
        "motor torque and wheel speed" if free_wheel else "applied torques (feedforward + "
        "feedback)") + " of the first (dotted) and last (solid) trial")
    return files


def _trial_axes(ax, result: ExperimentResult, max_abs, pair, which, verified, paper,
                verify_tolerance) -> None:
    """Max |error| per trial of one unit, with Table 2, the target and the verified value."""
    exp = result.experiment
    unit = ERROR_UNITS[pair[0]]
    trials = np.array([m.trial for m in result.metrics])
    for c in pair:
        ax.plot(trials, np.maximum(max_abs[:, c], 1e-300), "o-", ms=3.5, color=_COLORS[c],
                label=f"Error {c + 1}, in run (tol. {fmt(exp.tolerance)})")
        if verified is not None and verified[c] is not None:
            ax.plot([trials[-1]], [verified[c]], "*", ms=11, color=_COLORS[c], mec="k",
                    mew=0.6, label=f"Error {c + 1}, trial {trials[-1]} verified (tol. "
                    f"{fmt(verify_tolerance)})")
        if paper is not None:
            ax.axhline(paper[c], color=_COLORS[c], ls="--", lw=1.0,
                       label=f"Error {c + 1}, the paper's Table 2")
    target = exp.target[1 if which == "velocity" else 0]
    ax.axhline(target, color="k", ls="-.", lw=1.0, label=f"target: {fmt(target)} {unit}")
    ax.axhline(exp.threshold, color="0.5", ls=":", lw=1.0,
               label=f"threshold {fmt(exp.threshold)} (first below)")
    ax.set_ylabel(f"max |{which} error| ({unit})")
    side_legend(ax)
