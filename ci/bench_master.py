"""Benchmark of the ILC master; prints ratios measured in this one run.

1. The 60 trials of ``ilc reproduce`` (three paper scenarios x 20 trials,
   T = 3 s, h = 1 ms): time spent simulating (the stepping loops) against
   the 2 s target.
2. The master's cost per communication step against a bare fmpy
   set/step/get loop over the same ClosedLoop FMU and inputs (fmpy's
   high-level ``setReal`` / ``setRealInputDerivatives`` / ``doStep`` /
   ``getReal``), and the share of pure call overhead.
3. The master against the direct scipy ``solve_ivp`` peer of the same
   closed-loop ILC (``ci/scipy_ilc_baseline.py``) at equal accuracy.

Each timing is the best of a few repetitions (the machine is shared).
Usage: ``python3 ci/bench_master.py [--quick]``
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))
sys.path.insert(0, str(ROOT))

from ilc.experiment import PAPER_SCENARIOS, build_law, make_runner, paper_experiment, run_experiment  # noqa: E402
from ilc.master import run_ilc  # noqa: E402


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def bench_reproduce(repeat):
    """Simulation time of the 60 trials of reproduce (best of ``repeat``)."""
    rows = {}
    for key in PAPER_SCENARIOS:
        exp = paper_experiment(key)
        problem = exp.resolve()
        law = build_law(problem)
        y_ref = problem.reference
        with make_runner(problem, feedback=law.feedback) as runner:
            runs = []
            for _ in range(repeat):
                runs.append(run_ilc(runner, law, y_ref, exp.trials))
        r = min(runs, key=lambda x: x.step_time)
        rows[key] = (r.completed, r.step_time, r.wall_time,
                     float(np.max(np.abs(r.records[-1].error))))
    return rows


def bare_fmpy_trial(runner, with_derivatives):
    """fmpy high-level API loop over the runner's FMU and its prepared inputs."""
    fmu = runner.instance.slave
    vr_in = list(runner.instance.vr(runner.in_names))
    vr_out = list(runner.instance.vr(runner.out_names))
    n_in = len(vr_in)
    values = runner.values.tolist()
    d1 = runner.derivs[:, :n_in].tolist()
    d2 = runner.derivs[:, n_in:].tolist()
    vr_d, order = vr_in + vr_in, [1] * n_in + [2] * n_in
    params = dict(zip(runner.param_names, runner._param_val, strict=True))
    vr_p = list(runner.instance.vr(list(params)))
    t, h = runner._tl, runner.h
    out = np.empty((len(t), len(vr_out)))
    fmu.reset()
    fmu.setupExperiment(tolerance=runner.tolerance, startTime=0.0, stopTime=t[-1])
    fmu.setReal(vr_p, list(params.values()))
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal(vr_in, values[0])
    if with_derivatives:
        fmu.setRealInputDerivatives(vr_d, order, d1[0] + d2[0])
    out[0] = fmu.getReal(vr_out)
    for i in range(len(t) - 1):
        fmu.doStep(t[i], h)
        fmu.setReal(vr_in, values[i + 1])
        if with_derivatives:
            fmu.setRealInputDerivatives(vr_d, order, d1[i + 1] + d2[i + 1])
        out[i + 1] = fmu.getReal(vr_out)
    return out


def calls_only(runner):
    """The master's three per-step calls without fmi2DoStep (pure call overhead)."""
    f, c = runner.instance, runner.instance.c
    values, derivs, outputs = runner._V, runner._D, runner._O
    for j in range(1, runner.n + 1):
        f.setReal(c, runner._vr_in, runner._c_ni, values[j])
        f.setDer(c, runner._vr_der, runner._c_nd, runner._order, derivs[j])
        f.getReal(c, runner._vr_out, runner._c_no, outputs[j])


def bench_per_step(repeat):
    problem = paper_experiment("d-type").resolve()
    law = build_law(problem)
    t, y_ref = problem.t, problem.reference
    n = t.size - 1
    with make_runner(problem, feedback=law.feedback) as runner:
        u = np.zeros((t.size, 2))
        rec = runner.run_trial(u, y_ref)
        u = law.update(rec)                      # a realistic (learnt) input
        master, rec = best(lambda: runner.run_trial(u, y_ref), repeat)
        bare_d, out_d = best(lambda: bare_fmpy_trial(runner, True), repeat)
        bare_v, _ = best(lambda: bare_fmpy_trial(runner, False), repeat)
        overhead, _ = best(lambda: calls_only(runner), repeat)
        same = float(np.max(np.abs(out_d[:, :4] - rec.y)))
    us = 1e6 / n
    return {"master": master * us, "bare_with_derivatives": bare_d * us,
            "bare_values_only": bare_v * us, "master_call_overhead": overhead * us,
            "same_result": same}


def bench_scipy(repeat, trials):
    import scipy_ilc_baseline as peer

    rows = {}
    for key in ("d-type",):
        exp = paper_experiment(key, trials=trials)
        fmu_time, res = best(lambda exp=exp: run_experiment(exp), repeat)
        fmu_err = float(np.max(res.summary["final_max_abs"]))
        peers = []
        for method, rtol in (("Radau", 1e-8), ("Radau", 1e-9), ("BDF", 1e-9)):
            hist, wall, _ = peer.run(key, trials, rtol=rtol, method=method)
            peers.append((method, rtol, wall, float(np.max(hist[-1]))))
        rows[key] = (fmu_time, fmu_err, peers)
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer repetitions and trials")
    a = p.parse_args(argv)
    repeat = 1 if a.quick else 3

    print("== 1. ilc reproduce: 3 paper scenarios x 20 trials, T = 3 s, h = 1 ms")
    rows = bench_reproduce(repeat)
    total = sum(r[1] for r in rows.values())
    for key, (k, step_t, wall, err) in rows.items():
        print(f"  {key:10s} {k} trials  stepping {step_t:.3f} s  wall {wall:.3f} s  "
              f"last max|e| {err:.2e}")
    print(f"  simulation time of the 60 trials: {total:.3f} s  -> ratio to the 2 s target "
          f"{total / 2.0:.2f} ({'met' if total <= 2.0 else 'NOT met'})")

    print("== 2. cost per communication step (ClosedLoop FMU, D-type, 3000 steps)")
    s = bench_per_step(repeat)
    print(f"  master (lean ctypes loop)          {s['master']:6.2f} us/step")
    print(f"  bare fmpy set/setDer/step/get      {s['bare_with_derivatives']:6.2f} us/step")
    print(f"  bare fmpy set/step/get (no derivs) {s['bare_values_only']:6.2f} us/step")
    print(f"  master's call overhead alone       {s['master_call_overhead']:6.2f} us/step")
    print(f"  same outputs as the bare loop: max diff {s['same_result']:.1e}")
    r1 = s["master"] / s["bare_with_derivatives"]
    r2 = s["master"] / s["bare_values_only"]
    print(f"  ratio master / bare (same inputs)  {r1:.2f}  (target <= 1.5: "
          f"{'met' if r1 <= 1.5 else 'NOT met'})")
    print(f"  ratio master / bare values only    {r2:.2f}")

    trials = 5 if a.quick else 20
    print(f"== 3. against the scipy solve_ivp peer (d-type, {trials} trials)")
    for fmu_time, fmu_err, peers in bench_scipy(repeat if not a.quick else 1,
                                                 trials).values():
        print(f"  FMU master: {fmu_time:.3f} s, last max|e| {fmu_err:.2e}")
        for method, rtol, wall, err in peers:
            print(f"  scipy {method:5s} rtol {rtol:g}: {wall:.3f} s, last max|e| {err:.2e}"
                  f"  -> {wall / fmu_time:.1f}x slower")
        # equal accuracy: a last-trial error at most twice the master's
        equal = [w for m, r, w, e in peers if e <= 2.0 * fmu_err]
        if equal:
            ratio = min(equal) / fmu_time
            print(f"  fastest peer at equal accuracy (max|e| <= 2x the master's) is "
                  f"{ratio:.1f}x slower (target >= 10: {'met' if ratio >= 10 else 'NOT met'})")
        else:
            print("  no peer reached the master's accuracy")


if __name__ == "__main__":
    main()
