"""Batch benchmark: parallel throughput, coordinator and store overhead, coordinator memory.

Prints figures measured in one run (ratios of the same run), not a timed test:

* throughput: 40 experiments of 10 trials (the paper's PD law, T = 3 s, 1 ms steps,
  Kd swept) with 1 and with 2 local Dask workers, wall time from the first submission to
  the last stored result (cluster start-up shown apart); target: 2 workers >= 1.8x one;
* overhead: the same 40 experiments back to back in this process through the master
  (``ilc.run_experiment`` on each resolved problem) against the batch in this process
  (``workers=0``: the same runs plus planning, resolving and the store), CPU time;
  target <= 5 %;
* memory: peak RSS of the coordinator (a fresh process each) for 100 and 1000 short
  experiments (2 trials of 0.05 s) on 2 workers; target: no growth.

Usage: ``python3 ci/bench_batch.py [--experiments 40] [--trials 10] [--skip-memory]``
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

import ilc  # noqa: E402
from ilc.batch import coordinator  # noqa: E402


def plan(n: int, trials: int, horizon: float = 3.0, name: str = "bench") -> ilc.Plan:
    kds = [100.0 + 300.0 * i / max(n - 1, 1) for i in range(n)]
    return ilc.Plan({"scenario": "pd-type", "trials": trials, "horizon": horizon},
                    grid={"law.Kd": kds}, name=name)


def throughput(n: int, trials: int, workers: int) -> tuple[float, float]:
    """(seconds from the first submission to the last stored result, set-up seconds).

    Set-up: starting the local cluster and setting its workers up (each extracts and
    instantiates the FMU once, through the batch's worker plugin).
    """
    timing = {}
    real = coordinator._run_dask

    def timed(*args):
        t0 = time.perf_counter()
        timing["startup"] = real(*args)
        timing["run"] = time.perf_counter() - t0 - timing["startup"]
        return timing["startup"]

    coordinator._run_dask = timed
    try:
        with tempfile.TemporaryDirectory() as tmp, \
                ilc.run_batch(plan(n, trials), out=tmp, workers=workers, quiet=True,
                              report=False) as store:
            assert store.counts()["done"] == n, store.counts()
    finally:
        coordinator._run_dask = real
    return timing["run"], timing["startup"]


def overhead(n: int, trials: int) -> tuple[float, float]:
    """(CPU s back to back through the master, CPU s of the in-process batch)."""
    p = plan(n, trials)
    t0 = time.process_time()
    for planned in p.expand():
        res = ilc.run_experiment(planned.experiment.resolve())
        assert res.run.stopped is None
    direct = time.process_time() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.process_time()
        with ilc.run_batch(p, out=tmp, workers=0, quiet=True, report=False) as store:
            assert store.counts()["done"] == n
        batch = time.process_time() - t0
    return direct, batch


def peak_rss_mb(n: int) -> float:
    """Peak RSS (MB) of a fresh coordinator process running ``n`` short experiments."""
    code = (
        "import json, resource, sys, tempfile\n"
        f"sys.path.insert(0, {str(ROOT)!r})\n"
        "import bench_batch as b, ilc\n"
        "with tempfile.TemporaryDirectory() as tmp:\n"
        f"    with ilc.run_batch(b.plan({n}, 2, horizon=0.05, name='rss'), out=tmp,\n"
        "                       workers=2, quiet=True, report=False) as s:\n"
        f"        assert s.counts()['done'] == {n}\n"
        "print(json.dumps(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=True, cwd=ROOT.parent, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    return json.loads(r.stdout.strip().splitlines()[-1]) / 1024.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiments", type=int, default=40)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--skip-memory", action="store_true")
    args = ap.parse_args(argv)
    n, k = args.experiments, args.trials
    print(f"batch benchmark on {os.cpu_count()} cores: {n} experiments x {k} trials "
          f"(pd-type, T = 3 s, h = 1 ms)")
    one, s1 = throughput(n, k, 1)
    two, s2 = throughput(n, k, 2)
    print(f"throughput  1 worker: {n / one:6.2f} exp/s ({one:.2f} s; set-up {s1:.2f} s)")
    print(f"            2 workers: {n / two:6.2f} exp/s ({two:.2f} s; set-up {s2:.2f} s)")
    print(f"            speed-up 2 vs 1 worker: {one / two:.2f}x (target >= 1.8x)")
    direct, batch = overhead(n, k)
    print(f"overhead    back to back through the master: {direct:.2f} s CPU; batch in "
          f"process: {batch:.2f} s CPU; overhead {100 * (batch - direct) / direct:+.1f} % "
          f"(target <= 5 %)")
    if not args.skip_memory:
        small, big = peak_rss_mb(100), peak_rss_mb(1000)
        print(f"memory      coordinator peak RSS: {small:.0f} MB (100 experiments), "
              f"{big:.0f} MB (1000 experiments): {big - small:+.0f} MB (target: no growth)")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"(peak RSS of this process {rss:.0f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
