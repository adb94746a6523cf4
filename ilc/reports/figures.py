"""The figures of one run (like the paper's Figs. 4-15).

Per scenario four figures: last-trial positions and velocities against
their references, and the max |Error 1, 2| and |Error 3, 4| per trial on a
log axis.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..experiment.metrics import error_history
from ..experiment.run import ExperimentResult
from ..plant.vocabulary import ERROR_NAMES, ERROR_UNITS, STATE_NAMES, Actuation
from .render import pyplot

__all__ = ["scenario_figures"]


def scenario_figures(result: ExperimentResult, out, prefix: str, title: str,
                     fig_numbers=None) -> list[tuple[str, str]]:
    """Write the four figures of one scenario; return their file names.

    Parameters
    ----------
    result : ExperimentResult
    out : Path
        Output folder.
    prefix : str
        File name prefix (the scenario key).
    title : str
    fig_numbers : sequence of 4 int, optional
        The paper's figure numbers, quoted in the captions.

    Returns
    -------
    list of (file name, caption)
    """
    plt = pyplot()
    out = Path(out)
    recs = result.records
    if not recs:
        return []
    last = recs[-1]
    k = last.trial
    fig_numbers = fig_numbers or (None,) * 4
    free_wheel = result.problem.actuation is Actuation.MOTOR
    files = []

    def cap(i, text):
        n = fig_numbers[i]
        return f"{text} (like the paper's Fig. {n})" if n else text

    for kind, cols, i in (("positions", (0, 1), 0), ("velocities", (2, 3), 1)):
        fig, axes = plt.subplots(2, 1, figsize=(7, 5.2), sharex=True)
        for ax, c in zip(axes, cols, strict=True):
            label = STATE_NAMES[c]
            ax.plot(last.t, last.y_ref[:, c], "r--", lw=1.6, label=f"{label} reference")
            ax.plot(last.t, last.y[:, c], "b", lw=0.9, label=f"{label}, trial {k}")
            ax.set_ylabel(f"{label} ({ERROR_UNITS[c]})")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
            if free_wheel and c % 2 == 1:
                ax.set_title("wheel free: its reference is the design model's, not tracked",
                             fontsize=8)
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(f"{title}: {kind}, trial {k}", fontsize=10)
        fig.tight_layout()
        name = f"{prefix}_{kind}.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        files.append((name, cap(i, f"{title}: {kind} of trial {k} against the references")))

    max_abs, _ = error_history(result.metrics)
    trials = np.arange(1, len(recs) + 1)
    for pair, i in (((0, 1), 2), ((2, 3), 3)):
        if free_wheel and pair == (0, 1):
            pair = (0,)
        if free_wheel and pair == (2, 3):
            pair = (2,)
        fig, ax = plt.subplots(figsize=(7, 3.6))
        for c in pair:
            ax.semilogy(trials, np.maximum(max_abs[:, c], 1e-300), "o-", ms=4,
                        label=f"max |{ERROR_NAMES[c]}|")
        thr = result.experiment.threshold
        ax.axhline(thr, color="0.5", ls=":", lw=1, label=f"{thr:g}")
        ax.set_xlabel("trial")
        ax.set_ylabel(f"max |error| ({ERROR_UNITS[pair[0]]})")
        ax.set_xticks(trials if len(trials) <= 25 else trials[::5])
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(title, fontsize=10)
        fig.tight_layout()
        which = "position" if pair[0] < 2 else "velocity"
        name = f"{prefix}_{which}_errors.png"
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        names = " and ".join(ERROR_NAMES[c] for c in pair)
        files.append((name, cap(i, f"{title}: max |{names}| per trial")))
    return files
