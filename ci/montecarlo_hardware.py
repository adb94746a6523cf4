"""Monte Carlo over the uncertainty set: does the hardware law converge where certified?

For every plant of the set (Latin-hypercube samples and the 32 vertices of
+-20 % on m1, l1, i1, i2 and the gravity moment m̄l·g, ``ilc.analysis.hardware``)
and each hardware scenario's law (designed on the nominal model, as in the
scenario), this script

- computes the certificate of the per-trial map on that plant, ||T||_2 and
  (where that is not below 1, or with ``--rho``) rho(T), on the scenario's
  own trial by default (``ilc.analysis.hardware.trial_map``), without and
  with the unmodelled actuator lag (the FMU has no such lag: the lagged
  certificate is checked against the step-by-step linear simulation of the
  sampled loop instead);
- runs the scenario through the FMU with that plant (the ``mismatch`` table;
  m̄l·g through ``g``), measurement noise and the pendulum encoder's
  quantisation off so that convergence is not hidden by the floor, and
  measures the contraction of the feedforward updates ``||u_{k+1} - u_k||``
  (what ``T`` maps: ``du_k = T du_{k-1}``);
- prints one row per plant and lists every plant where prediction and run
  disagree.

A run "converges" when it completes its trials and its feedforward updates
shrink, measured per trial as ``(du_K / du_1)^(1/(K-1)) < 1``; "diverges"
otherwise (the guard stopped it, or the updates grew).  The certificate
predicts convergence when rho(T) < 1 (implied by ||T||_2 < 1, monotone in the
2-norm); the measured rate is printed beside the norm.

    python ci/montecarlo_hardware.py [--samples 100] [--horizon T] [--trials 30] [--rho]

Workload: per plant and scenario two maps of ``N + 1`` samples (``O(N^3)``:
about 5 s of CPU at the 3 s trial's 3001 samples), one FMU run and one
linear run of ``--trials`` trials.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ilc.analysis import hardware as hw  # noqa: E402
from ilc.experiment.run import run_experiment  # noqa: E402
from ilc.reports.hardware_study import (  # noqa: E402
    hardware_loop,
    hardware_problem,
    law_parts,
    one_blas_thread,
)

MOTOR = 1


def _mismatch(v: hw.PlantVariation) -> dict[str, float]:
    out = {k: v.scale(k) for k in ("m1", "l1", "i1", "i2")}
    out["g"] = v.scale("mgl")       # m̄l·g = (m1 l1 + m2 l2) g: g scales it alone
    return out


def _linear_run(loop, variation, Q, sweep, trials, acting):
    """Feedforward update sizes of the linear sampled simulation (zero reference, x0 = 0.01)."""
    ref = np.zeros((loop.n + 1, 4))

    def update(u, em):
        v = u + sweep.apply((em[1:] @ sweep.CW.T)[:, :, None])[:, 0]
        return v if Q is None else Q @ v

    us, _ = hw.simulate_trials(loop, variation, update, np.zeros(loop.n + 1),
                               np.array([0.01, 0.0, 0.0, 0.0]), ref, trials)
    return np.linalg.norm(np.diff(us[:, :acting], axis=0), axis=1)


def _certificate(loop, variation, sweep, Q, want_rho):
    """``(rho, ||T||_2, acting)``; rho is NaN where the norm certifies and it is not asked."""
    c_map = hw.trial_map(loop, variation, sweep, Q)
    k = c_map.acting()
    T = c_map.T[:k, :k]
    nrm = hw.norm2(T)
    rho = hw.spectral_radius(T) if want_rho or nrm >= 1.0 else float("nan")
    return rho, nrm, k


def _predicted(rho: float, norm: float) -> str:
    """What the certificate predicts: ``||T||_2 < 1`` or ``rho(T) < 1`` (NaN: not computed)."""
    return "converges" if norm < 1.0 or (not np.isnan(rho) and rho < 1.0) else "diverges"


def _rate(du) -> float:
    """Measured contraction per trial: ``(du_K / du_1)^(1 / (K - 1))``."""
    if len(du) < 2 or not np.all(np.isfinite(du)):
        return float("inf")
    if du[0] == 0.0:
        return 0.0
    return float((du[-1] / du[0]) ** (1.0 / (len(du) - 1)))


def _verdict(rate, completed, trials):
    return "converges" if completed == trials and rate < 1.0 else "diverges"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100, help="Latin-hypercube samples")
    ap.add_argument("--no-vertices", dest="vertices", action="store_false")
    ap.add_argument("--horizon", type=float, default=None,
                    help="trial length (s; default: the scenario's own)")
    ap.add_argument("--rho", action="store_true",
                    help="also rho(T) where ||T||_2 < 1 already certifies (dense eigenvalues)")
    ap.add_argument("--trials", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lag", type=float, default=hw.LAG_TIME_CONSTANT,
                    help="unmodelled actuator lag (s) of the linear check")
    ap.add_argument("--scenario", action="append",
                    help="hardware scenario (repeatable; default hardware, hardware-noise-free)")
    ap.add_argument("--quiet", action="store_true", help="only the summary")
    args = ap.parse_args(argv)
    if args.samples < 0 or args.trials < 3 or (args.horizon is not None and args.horizon <= 0):
        ap.error("need --samples >= 0, --trials >= 3 and --horizon > 0")
    keys = args.scenario or ["hardware", "hardware-noise-free"]
    plants = hw.uncertainty_set(args.samples, seed=args.seed, lag=0.0, vertices=args.vertices)
    plants[0] = hw.PlantVariation({}, 0.0, "nominal")
    length = "the scenario's own" if args.horizon is None else f"{args.horizon:g} s"
    print(f"uncertainty set: {len(plants)} plants (+-{hw.UNCERTAINTY * 100:g} % on "
          f"{', '.join(hw.UNCERTAIN_PARAMETERS)}); lag of the linear check {args.lag * 1e3:g} ms; "
          f"T = {length}, {args.trials} trials, exact sensors")
    summary = []
    for key in keys:
        t0 = time.process_time()
        base = hardware_problem(key, args.horizon, trials=args.trials)
        loop = hardware_loop(base)
        Q, sweep = law_parts(base, loop)
        # exact sensors: the pendulum encoder's step (~1e-4 rad) would hide the convergence
        no_noise = {"hardware.noise": [0.0] * 4, "hardware.counts_theta1": 0}
        print(f"\n== {key}: {base.experiment.law.type}, q_cutoff {base.law.q_cutoff}, "
              f"beta {base.law.options['beta']}, {base.n_steps + 1} samples, "
              f"K_prev {loop.K_prev:.4g}")
        if not args.quiet:
            print(f"{'plant':<36} {'rho':>7} {'||T||':>7} {'FMU rate':>9} {'FMU':>9} "
                  f"{'||T|| lag':>9} {'lin rate':>9} {'lin+lag':>9} {'max|e1| K':>10}")
        disagree, counts = [], {"converges": 0, "diverges": 0}
        worst = (0.0, "")
        for v in plants:
            rho, nrm, acting = _certificate(loop, v, sweep, Q, args.rho)
            lagged = hw.PlantVariation(dict(v.scales), args.lag, v.label)
            rho_lag, nrm_lag, _ = _certificate(loop, lagged, sweep, Q, args.rho)
            worst = max(worst, (nrm_lag, v.label))
            problem = hardware_problem(key, args.horizon, trials=args.trials,
                                       mismatch=_mismatch(v), **no_noise)
            res = run_experiment(problem, keep_traces="all")
            # the samples the certificate is about (a never-acting u(t_N) is left out)
            u = np.array([r.u_ff[:acting, MOTOR] for r in res.records])
            du = np.linalg.norm(np.diff(u, axis=0), axis=1) if len(u) > 1 else np.array([np.nan])
            fmu_rate = _rate(du)
            fmu = _verdict(fmu_rate, res.run.completed, args.trials)
            lin_rate = _rate(_linear_run(loop, lagged, Q, sweep, args.trials, acting))
            lin = _verdict(lin_rate, args.trials, args.trials)
            counts[fmu] += 1
            predicted = _predicted(rho, nrm)
            predicted_lag = _predicted(rho_lag, nrm_lag)
            if (fmu == "converges") != (predicted == "converges"):
                disagree.append(f"{v.label}: certificate rho {rho:.4g}, ||T|| {nrm:.4g} -> "
                                f"{predicted}, FMU run {fmu}")
            if (lin == "converges") != (predicted_lag == "converges"):
                disagree.append(f"{v.label} + lag: certificate rho {rho_lag:.4g}, ||T|| "
                                f"{nrm_lag:.4g} -> {predicted_lag}, linear run {lin}")
            if not args.quiet:
                last = res.metrics[-1].max_abs_error[0] if res.metrics else float("nan")
                print(f"{v.label:<36} {rho:7.4f} {nrm:7.4f} {fmu_rate:9.4f} {fmu:>9} "
                      f"{nrm_lag:9.4f} {lin_rate:9.4f} {lin:>9} {last:10.3g}", flush=True)
        cpu = time.process_time() - t0
        print(f"-- {key}: FMU runs {counts}; worst ||T|| with the lag {worst[0]:.4f} "
              f"({worst[1]}); disagreements: {len(disagree)}; CPU {cpu:.1f} s")
        for d in disagree:
            print("   ", d)
        summary.append((key, counts, len(disagree)))
    print("\nsummary:", "; ".join(f"{k}: {c['converges']}/{sum(c.values())} converge, "
                                   f"{d} disagreements" for k, c, d in summary))
    return 0


if __name__ == "__main__":
    with one_blas_thread():
        sys.exit(main())
