"""The hardware section's measured checks that no test prints: model accuracy and contraction.

Prints, measured in this run:

1. how well the law's trial model (``SampledDelayedModel``) predicts the FMU's
   response to a small feedforward change (``hardware-noise-free`` on 0.2 s,
   actuator off, no mismatch; relative max error over the four states), with
   the controller's ``K_prev``, without it, and without the delay;
2. the FMU run's feedforward updates ``||u_{k+1} - u_k||`` per trial against
   the certified ``||T||_2`` of the FMU plant's map (``hardware-noise-free``,
   the scenario's own trial, 20 trials), from rest as the scenario runs and
   with the wheel pre-spun so that it never reverses (``--prespin``).

    python ci/hardware_checks.py [--prespin -300] [--trials 20]

Workload: two 0.2 s trials, one 3001-sample map (about 5 s of CPU), two
20-trial FMU runs of 3 s.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import ilc  # noqa: E402
from ilc.analysis import hardware as hw  # noqa: E402
from ilc.experiment.run import make_runner, run_experiment  # noqa: E402
from ilc.laws import Gain, SampledDelayedModel  # noqa: E402
from ilc.reports.hardware_study import (  # noqa: E402
    fmu_variation,
    hardware_loop,
    hardware_problem,
    law_parts,
    one_blas_thread,
)

MOTOR = 1


def model_accuracy() -> dict[str, float]:
    """Relative max error of the law's model against the FMU, per model variant."""
    p = ilc.scenario("hardware-noise-free").replace(horizon=0.2, mismatch={},
                                                    **{"hardware.actuator": False}).resolve()
    du = 1e-6 * np.sin(np.arange(p.t.size) * 0.3)
    with make_runner(p) as runner:
        u = np.zeros((p.t.size, 2))
        base = runner.run_trial(u, p.reference).y
        u[:, MOTOR] = du
        moved = runner.run_trial(u, p.reference).y
    measured = moved[1:] - base[1:]
    fb = p.feedback
    variants = {"with K_prev (as it runs)": (fb, 1), "without K_prev": (Gain(fb.K), 1),
                "without the delay": (fb, 0)}
    out = {}
    for name, (gain, delay) in variants.items():
        model = SampledDelayedModel(p.design, p.step, p.n_steps, gain, delay=delay)
        predicted = model.G.matvec(du).reshape(model.n, 4)
        out[name] = float(np.max(np.abs(measured - predicted)) / np.max(np.abs(predicted)))
    return out


def contraction(prespin: float | None, trials: int
                ) -> tuple[float, np.ndarray, np.ndarray, list[float]]:
    """``(||T||_2, update norms, their ratios per trial, max |theta1 error| per trial)``."""
    changes = {} if prespin is None else {"hardware.wheel_prespin": float(prespin)}
    p = hardware_problem("hardware-noise-free", None, trials=trials, **changes)
    loop = hardware_loop(p)
    Q, sweep = law_parts(p, loop)
    tmap = hw.trial_map(loop, fmu_variation(p), sweep, Q)
    k = tmap.acting()
    norm = hw.norm2(tmap.T[:k, :k])
    res = run_experiment(p, keep_traces="all")
    u = np.array([r.u_ff[:k, MOTOR] for r in res.records])
    du = np.linalg.norm(np.diff(u, axis=0), axis=1)
    return norm, du, du[1:] / du[:-1], [m.max_abs_error[0] for m in res.metrics]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prespin", type=float, default=-300.0,
                    help="wheel speed (rad/s) at the start of each trial of the second run")
    ap.add_argument("--trials", type=int, default=20)
    args = ap.parse_args(argv)
    if args.trials < 3:
        ap.error("--trials must be at least 3")
    t0 = time.process_time()
    print("1. SampledDelayedModel against the FMU (hardware-noise-free, 0.2 s, actuator off), "
          "relative max error:")
    for name, err in model_accuracy().items():
        print(f"   {name:<26} {err:.3g}")
    print(f"2. feedforward updates ||u_(k+1) - u_k|| per trial against ||T||_2 "
          f"(hardware-noise-free, 3 s, {args.trials} trials):")
    for label, spin in (("from rest", None), (f"wheel pre-spun to {args.prespin:g} rad/s",
                                              args.prespin)):
        norm, du, ratios, e1 = contraction(spin, args.trials)
        over = [f"{i + 2} ({du[i + 1] / du[0]:.1e} of the first update)"
                for i, r in enumerate(ratios) if r > norm]
        print(f"   {label}: ||T||_2 = {norm:.4f}")
        print(f"     ratios, trials 2..{args.trials}: "
              f"{', '.join(f'{r:.3g}' for r in ratios)}")
        print(f"     trials whose ratio exceeds ||T||_2: {', '.join(over) or 'none'}")
        print(f"     max |theta1 error|, trials 1..{args.trials}: "
              f"{', '.join(f'{v:.3g}' for v in e1)}")
    print(f"CPU {time.process_time() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    with one_blas_thread():
        sys.exit(main())
