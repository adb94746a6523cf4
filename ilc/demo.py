"""``ilc demo``: a short ILC run on the ClosedLoop FMU, with a plot.

Three trials of the paper's D-type closed-loop law (eq. 8, ``Kd = 400``)
over ``T = 3 s`` at 1 ms steps: the first trial is feedback only, the
next ones replay the torque the FMU applied in the previous trial.
"""

from pathlib import Path

import numpy as np

__all__ = ["run_demo"]


def run_demo(out, trials=3, horizon=3.0, step=1e-3):
    """Run the demo and write ``demo.png`` and ``demo.txt`` into ``out``.

    Returns
    -------
    ExperimentResult
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .experiment import run_experiment
    from .metrics import ERROR_NAMES
    from .scenarios import paper_experiment

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    exp = paper_experiment("d-type", trials=trials, horizon=horizon, step=step)
    lines = []

    def progress(rec):
        m = np.max(np.abs(rec.error), axis=0)
        line = f"trial {rec.trial}: " + "  ".join(f"{n} {v:.3e}" for n, v in zip(ERROR_NAMES, m))
        print(line, flush=True)
        lines.append(line)

    res = run_experiment(exp, progress=progress)
    if res.run.stopped:
        lines.append(f"stopped: {res.run.stopped}")
    recs = res.records
    fig, axs = plt.subplots(3, 1, figsize=(7, 8))
    axes = axs[:2]
    for j, ax in enumerate(axes):
        name = f"theta{j + 1}"
        ax.plot(recs[0].t, recs[0].y_ref[:, j], "r--", label=f"{name} reference")
        ax.plot(recs[0].t, recs[0].y[:, j], color="0.6", label=f"{name}, trial 1")
        ax.plot(recs[-1].t, recs[-1].y[:, j], "b", lw=0.8, label=f"{name}, trial {len(recs)}")
        ax.set_ylabel(f"{name} (rad)")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    from .metrics import error_history

    max_abs, _ = error_history(recs)
    trial = np.arange(1, len(recs) + 1)
    for j, name in enumerate(ERROR_NAMES):
        axs[2].semilogy(trial, max_abs[:, j], "o-", label=name)
    axs[2].set_xlabel("trial")
    axs[2].set_ylabel("max |error|")
    axs[2].set_xticks(trial)
    axs[2].legend(fontsize=8)
    axs[2].grid(True, which="both", alpha=0.3)
    fig.suptitle("D-type closed-loop ILC on the ClosedLoop FMU (fmpy)")
    fig.tight_layout()
    fig.savefig(out / "demo.png", dpi=110)
    plt.close(fig)
    (out / "demo.txt").write_text("\n".join(lines) + "\n")
    print(f"wrote {out / 'demo.png'}")
    return res


def add_parser(subparsers):
    p = subparsers.add_parser("demo", help="short ILC demo on the ClosedLoop FMU, with a plot")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--trials", type=int, default=3, help="number of trials (default 3)")
    p.set_defaults(func=_cmd)


def _cmd(args):
    if args.trials < 1:
        raise ValueError(f"--trials must be positive, got {args.trials}")
    res = run_demo(args.out, trials=args.trials)
    return 3 if res.run.stopped else 0
