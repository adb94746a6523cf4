"""Benchmark of the ILC master; prints CPU-time figures and ratios measured in this one run.

Workload (every figure): the paper's PD closed-loop trial, scenario ``pd-type`` (the
ClosedLoop FMU with Kp = 80, Kd = 400 on both joints, gain rate 0, x0 = (0, 1, 3, 0)),
T = 3 s at h = 1 ms (3000 communication steps), FMU tolerance 1e-8, quadratic input
interpolation, the feedforward learned in trial 1 (the input of trial 2).  One trial =
reset and initialise the FMU, then 3000 steps of set inputs (values and derivative orders
1 and 2), fmi2DoStep, get outputs.

Paths, each timed the same number of times with ``time.process_time`` (CPU of this
process; the C programs time themselves with CLOCK_PROCESS_CPUTIME_ID), each path's N
trials back to back, best of N for all:

* ``native``: ``TrialRunner.run_trial`` with the native trial loop (``fmu/native``);
* ``python``: ``TrialRunner.run_trial`` with the Python loop;
* ``bare fmpy``: a loop over fmpy's ``FMU2Slave`` high-level API, the same calls;
* ``pure C``: ``ci/bench/master_loop.c`` (built here), the same FMI calls with no Python;
* ``C floor``: a specialised kernel without the FMI layer, when the tree has one
  (``ci/bench/floor_kernel.c``, same ``trial.bin`` interface as ``master_loop.c``);
* ``scipy peer``: the same ILC by ``ci/scipy_ilc_baseline.py``'s ``closed_loop_trial``
  (an independent numpy right-hand side of eq. 15, scipy Radau with the analytic
  Jacobian).  Equal accuracy is judged on the errors that are targets, verified: each
  side runs ``ILC_TRIALS`` trials of the current-cycle law from u = 0, and the
  feedforward of its last trial is re-simulated by the FMU at tolerance 1e-12 (as
  ``ilc reproduce`` verifies); the peer's tolerance is the loosest of a ladder whose
  verified position and velocity errors are both within ``EQUAL`` x the FMU run's (the
  in-run velocity error is the integrator's own fixed point, so it is not compared).
  Both ILC runs are timed best of N; the figure is CPU per trial.

With ``--commands`` it also times the two commands of issue 9 whose CPU must be
simulation or little: ``ilc reproduce`` with its defaults (3 scenarios x 20 trials, T =
3 s, h = 1 ms, verified at 1e-12, 12 figures, md + html) as a fresh process into a new
folder, best of 3 (``ci/bench_reports.py``), and ``ilc run --scenario pd-type --trials
2000`` (default traces) as a fresh process: its peak RSS and the share of its CPU spent in
``TrialRunner.run_trial`` (``ci/bench_memory.py``).

The native, Python and pure C outputs must agree bit for bit (printed).  No assertions:
this is a measurement.  Usage: ``python3 ci/bench_master.py [--repeat N] [--quick]
[--commands]``
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))
sys.path.insert(0, str(ROOT))

from ilc.experiment.run import build_law  # noqa: E402
from ilc.experiment.scenarios import scenario  # noqa: E402
from ilc.fmi import FMU, fmi_headers_dir  # noqa: E402
from ilc.master import TrialRunner  # noqa: E402
from ilc.master.native import library_path  # noqa: E402

WORKLOAD = ("paper's PD closed-loop trial (pd-type: ClosedLoop FMU, Kp=80, Kd=400, rate 0), "
            "T=3 s, h=1 ms (3000 steps), FMU tolerance 1e-8, quadratic interpolation, "
            "feedforward learned in trial 1; one trial = reset + initialise + 3000 steps")
PEER_LADDER = (1e-7, 1e-8, 1e-9, 1e-10, 1e-11)
#: trials of each ILC run in the peer comparison (the verified errors have converged by then)
ILC_TRIALS = 10
#: "equal accuracy": verified errors no larger than this factor times the FMU run's
EQUAL = 1.25


def workload():
    """The problem, its law and the feedforward learned in trial 1."""
    problem = scenario("pd-type").resolve()
    law = build_law(problem)
    with runner_for(problem, law, "python") as runner:
        first = runner.run_trial(np.zeros((problem.t.size, 2)), problem.reference)
    return problem, law, law.update(first)


def runner_for(problem, law, loop, tolerance=None):
    """The problem's runner (as ``make_runner`` builds it) with the given loop."""
    return TrialRunner(problem.fmu_path, problem.t, problem.x0,
                       parameters=problem.fmu_parameters, feedback=law.feedback,
                       placement=problem.placement, actuation=problem.actuation,
                       tolerance=problem.tolerance if tolerance is None else tolerance,
                       interpolation=problem.interpolation, loop=loop)


def bare_fmpy_trial(runner):
    """fmpy's high-level FMU2Slave API over the runner's FMU and its prepared inputs."""
    fmu = runner.instance.slave
    vr_in = list(runner.instance.vr(runner.in_names))
    vr_out = list(runner.instance.vr(runner.out_names))
    n_in = len(vr_in)
    values = runner.values.tolist()
    derivs = runner.derivs.tolist()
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
    fmu.setRealInputDerivatives(vr_d, order, derivs[0])
    out[0] = fmu.getReal(vr_out)
    for i in range(len(t) - 1):
        fmu.doStep(t[i], h)
        fmu.setReal(vr_in, values[i + 1])
        fmu.setRealInputDerivatives(vr_d, order, derivs[i + 1])
        out[i + 1] = fmu.getReal(vr_out)
    return out


def build_c(source, out_dir):
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None or not source.is_file():
        return None
    exe = Path(out_dir) / source.stem
    subprocess.run([cc, "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-O2", "-Wno-unused-function",
                    f"-I{fmi_headers_dir()}", f"-I{ROOT.parent / 'tests' / 'c'}", str(source),
                    "-ldl", "-lm", "-o", str(exe)], check=True)
    return exe


def write_trial(runner, path):
    """The runner's prepared trial (after one run_trial) as master_loop's trial.bin."""
    f = runner.instance
    n_der = runner._n_der
    par_vr = f.vr(runner.param_names)
    with open(path, "wb") as out:
        np.array([runner.n, runner._n_in, n_der, runner._n_out, len(par_vr)],
                 np.int64).tofile(out)
        np.array(f.vr(runner.in_names), np.uint32).tofile(out)
        np.array(list(runner._vr_der)[:n_der], np.uint32).tofile(out)
        np.array(list(runner._order)[:n_der], np.int32).tofile(out)
        np.array(f.vr(runner.out_names), np.uint32).tofile(out)
        np.array(par_vr, np.uint32).tofile(out)
        np.array([runner.h, runner.tolerance], np.float64).tofile(out)
        runner.t.astype(np.float64).tofile(out)
        np.array(list(runner._param_val), np.float64).tofile(out)
        runner.values.tofile(out)
        runner.derivs[:, :n_der].copy().tofile(out)


def c_trials(exe, fmu_file, trial_bin, out_bin, trials, work):
    """CPU seconds of each trial of a C program over the FMU, and its last outputs."""
    fmu = FMU(fmu_file, Path(work) / f"{exe.stem}_fmu")
    try:
        lib = Path(fmu.dir) / "binaries" / "linux64" / f"{fmu.md.coSimulation.modelIdentifier}.so"
        res = subprocess.run([str(exe), str(lib), fmu.md.guid,
                              (Path(fmu.dir) / "resources").as_uri(), str(trial_bin),
                              str(out_bin), str(trials)], check=True, capture_output=True,
                             text=True)
    finally:
        fmu.close()
    times = [float(line.split("=")[1]) for line in res.stdout.split()
             if line.startswith("trial_cpu_s=")]
    return times, np.fromfile(out_bin)


def cpu(fn):
    t0 = time.process_time()
    out = fn()
    return time.process_time() - t0, out


def peer_ilc(problem, law, rtol, trials=ILC_TRIALS):
    """The peer's ILC run: the feedforward of its last trial."""
    import scipy_ilc_baseline as peer

    K = law.feedback.K    # the peer takes the diagonal PD gains (pd-type has no cross terms)
    u = np.zeros((problem.t.size, 2))
    for _ in range(trials):
        last = u
        _, u, _ = peer.closed_loop_trial(problem.t, u, problem.reference, problem.x0,
                                         np.diag(K[:, :2]), np.diag(K[:, 2:]),
                                         law.feedback.rate, problem.fmu_parameters, rtol=rtol,
                                         method="Radau")
    return last


def fmu_ilc(runner, problem, law, trials=ILC_TRIALS):
    """The master's ILC run (the law's own update): the feedforward of its last trial."""
    u = np.zeros((problem.t.size, 2))
    for _ in range(trials):
        last = u
        u = law.update(runner.run_trial(u, problem.reference))
    return last


def verified(verifier, problem, u):
    """Max |error| on the positions and on the velocities of ``u`` re-simulated at 1e-12."""
    e = np.abs(verifier.run_trial(u, problem.reference).error)
    return float(e[:, :2].max()), float(e[:, 2:].max())


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=7, help="timed runs per path (best of N)")
    p.add_argument("--quick", action="store_true", help="3 timed runs per path")
    p.add_argument("--commands", action="store_true",
                   help="also time ilc reproduce and ilc run --trials 2000")
    a = p.parse_args(argv)
    repeat = 3 if a.quick else a.repeat
    problem, law, u = workload()
    ref, n = problem.reference, problem.t.size - 1
    print(f"workload: {WORKLOAD}")
    print(f"FMU: {problem.fmu_path}; native loop: {library_path()}")

    work = tempfile.mkdtemp(prefix="ilc-bench-master-")
    try:
        native = runner_for(problem, law, "native")
        python = runner_for(problem, law, "python")
        rec = {"native": native.run_trial(u, ref), "python": python.run_trial(u, ref)}
        trial_bin, out_bin = Path(work) / "trial.bin", Path(work) / "outputs.bin"
        write_trial(python, trial_bin)
        c_loop = build_c(ROOT / "bench" / "master_loop.c", work)
        floor = build_c(ROOT / "bench" / "floor_kernel.c", work)

        # the peer at equal accuracy on the verified errors
        verifier = runner_for(problem, law, "native", tolerance=1e-12)
        fmu_err = verified(verifier, problem, fmu_ilc(native, problem, law))
        ladder, peer_rtol = [], None
        for rtol in PEER_LADDER:      # loose to tight: stop at the first of equal accuracy
            ladder.append((rtol, verified(verifier, problem, peer_ilc(problem, law, rtol))))
            if all(p <= EQUAL * f for p, f in zip(ladder[-1][1], fmu_err, strict=True)):
                peer_rtol = rtol
                break
        verifier.close()
        timed_rtol = ladder[-1][0]

        # each path runs its N trials back to back, as the C program does (warm caches)
        paths = {"native": lambda: native.run_trial(u, ref),
                 "python": lambda: python.run_trial(u, ref),
                 "bare fmpy": lambda: bare_fmpy_trial(python)}
        times = {k: [cpu(fn)[0] for _ in range(repeat)] for k, fn in paths.items()}
        ilc_paths = {"FMU (native)": lambda: fmu_ilc(native, problem, law),
                     "scipy peer": lambda: peer_ilc(problem, law, timed_rtol)}
        ilc_times = {k: [cpu(fn)[0] for _ in range(repeat)] for k, fn in ilc_paths.items()}
        bare_out = bare_fmpy_trial(python)
        c_out = None
        if c_loop is not None:
            times["pure C"], c_out = c_trials(c_loop, problem.fmu_path, trial_bin, out_bin,
                                              repeat, work)
        if floor is not None:
            times["C floor"], _ = c_trials(floor, problem.fmu_path, trial_bin, out_bin, repeat,
                                           work)
        native.close()
        python.close()
    finally:
        shutil.rmtree(work, ignore_errors=True)

    y_n, y_p = rec["native"].y, rec["python"].y
    same_c = c_out is not None and np.array_equal(c_out.reshape(y_n.shape[0], -1)[:, :4], y_n)
    print("== outputs")
    print(f"  native == python bitwise: {y_n.tobytes() == y_p.tobytes()}; "
          f"native == pure C bitwise: "
          f"{c_out is not None and same_c}; "
          f"bare fmpy max |diff| {np.max(np.abs(bare_out[:, :4] - y_n)):.1e}")
    print(f"== CPU time per trial, best of {repeat} (time.process_time; C: its own CPU clock)")
    best = {k: min(v) for k, v in times.items()}
    print(f"  {'path':12s} {'ms/trial':>9s} {'us/step':>8s} {'trials/s/core':>14s} "
          f"{'/ native':>9s}")
    for k, s in best.items():
        print(f"  {k:12s} {1e3 * s:9.3f} {1e6 * s / n:8.3f} {1 / s:14.1f} "
              f"{s / best['native']:9.2f}")
    if "C floor" not in best:
        print("  C floor: no specialised kernel in this tree (ci/bench/floor_kernel.c)")
    print(f"== against the scipy peer: {ILC_TRIALS} ILC trials of the same law from u = 0, "
          f"verified errors (the last trial's feedforward re-simulated by the FMU at 1e-12)")
    print(f"  FMU at 1e-8: positions {fmu_err[0]:.2e} rad, velocities {fmu_err[1]:.2e} rad/s")
    for rtol, (ep, ev) in ladder:
        mark = "  <- equal accuracy" if rtol == peer_rtol else ""
        print(f"  scipy Radau rtol {rtol:g}: positions {ep:.2e} rad, velocities "
              f"{ev:.2e} rad/s{mark}")
    if peer_rtol is None:
        print(f"  no tolerance of the ladder reached {EQUAL} x the FMU's errors: timed the "
              f"tightest")
    ilc_best = {k: min(v) / ILC_TRIALS for k, v in ilc_times.items()}
    for k, s in ilc_best.items():
        print(f"  {k:12s} {1e3 * s:9.3f} ms/trial {1 / s:10.1f} trials/s/core")
    rate = 1 / best["native"]
    print("== targets")
    print(f"  native trials/s/core {rate:.0f} (target >= 600: "
          f"{'met' if rate >= 600 else 'NOT met'})")
    if "pure C" in best:
        r = best["native"] / best["pure C"]
        print(f"  native / pure C {r:.2f} (target <= 1.3: {'met' if r <= 1.3 else 'NOT met'})")
    r = ilc_best["scipy peer"] / ilc_best["FMU (native)"]
    print(f"  scipy peer (rtol {timed_rtol:g}) / FMU master, CPU per ILC trial {r:.1f} "
          f"(target >= 20: {'met' if r >= 20 else 'NOT met'})")
    print(f"  python / native {best['python'] / best['native']:.2f}; "
          f"bare fmpy / native {best['bare fmpy'] / best['native']:.2f}")
    print(f"  ({os.cpu_count()} logical CPUs; CPU time of one process, one core)")
    if a.commands:
        commands()


def commands():
    """The reproduce CPU and the simulation share of a 2000-trial run, as fresh processes."""
    import bench_memory
    import bench_reports

    print("== commands (fresh processes, CPU = user + system of the whole process)")
    runs = bench_reports.reproduce_cpu(3)
    print(f"  ilc reproduce (defaults: 3 scenarios x 20 trials, T = 3 s, h = 1 ms, verified "
          f"at 1e-12, 12 figures, md + html): best {min(runs):.2f} s of "
          f"{', '.join(f'{v:.2f}' for v in runs)} (target <= 2 s: "
          f"{'met' if min(runs) <= 2 else 'NOT met'})")
    r = bench_memory.measure(2000)
    share = r["spent"]["simulation"] / r["cpu"]
    print(f"  ilc run --scenario pd-type --trials 2000 (T = 3 s, h = 1 ms, default traces): "
          f"CPU {r['cpu']:.2f} s, of which simulation {r['spent']['simulation']:.2f} s "
          f"({100 * share:.1f} %); peak RSS {r['peak_rss_mb']:.1f} MB (target <= 300 MB: "
          f"{'met' if r['peak_rss_mb'] <= 300 else 'NOT met'})")


if __name__ == "__main__":
    main()
