#!/usr/bin/env python3
"""Benchmark: memory and CPU split of a long ``ilc run`` (memory flat in the number of trials).

Workload: ``ilc run --scenario pd-type --trials K`` -- the paper's PD-type
closed-loop scenario (T = 3 s, h = 1 ms: 3000 steps a trial, the
ClosedLoop FMU, tolerance 1e-8), K = 2000 trials by default, with the
default trace selection (first and last trial) and, with ``--keep-traces``,
any other.  Each run is a child process that prints its peak RSS
(``getrusage(RUSAGE_SELF).ru_maxrss``), its CPU time (user + system of the
whole process, ``getrusage(RUSAGE_SELF)``: interpreter start-up and imports
included) and the CPU split measured by wrapping, in the child only, the
calls that do the work:

* simulation: ``TrialRunner.run_trial`` (FMU reset, set-up and the stepping
  loop of every trial);
* law updates: the ``update`` of the law the run builds (only that law's
  module is imported, as in the command itself);
* trace writing: ``TraceWriter.add`` / ``close`` (``save_traces`` of the
  package before streaming);
* the rest: per-trial metrics and divergence checks, start-up (interpreter,
  imports, FMU load), the metrics file.

The simulation share printed is simulation / the whole process's CPU.

It also prints the size of the trace file.  With ``--baseline REV`` the same
child runs the package as of git revision REV (``git archive``, the same
FMUs) in the same run, with ``--baseline-trials`` trials (a package that
keeps every trial's traces grows with them).

    python ci/bench_memory.py [--trials 2000] [--keep-traces first,last]
                              [--baseline REV] [--baseline-trials 200]
"""

import argparse
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r'''
import json, resource, sys, time
from pathlib import Path
args = json.loads(sys.argv[1])
spent = {"simulation": 0.0, "law updates": 0.0, "trace writing": 0.0}

def timed(owner, name, key):
    fn = getattr(owner, name)
    def wrapper(*a, **k):
        t0 = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            spent[key] += time.process_time() - t0
    setattr(owner, name, wrapper)

c0 = time.process_time()
from ilc.cli import main
import ilc.cli.commands as cmds
from ilc.master.runner import TrialRunner
timed(TrialRunner, "run_trial", "simulation")
if hasattr(cmds, "build_law"):
    real_build = cmds.build_law
    def build_law(problem):         # the law of the run: no other law's module is imported
        law = real_build(problem)
        timed(law, "update", "law updates")
        return law
    cmds.build_law = build_law
else:                               # a package without it: every registered law
    from ilc.laws.base import LAWS
    for cls in LAWS.values():
        if "update" in vars(cls):
            timed(cls, "update", "law updates")
try:
    from ilc.experiment import traces as tr
    timed(tr.TraceWriter, "add", "trace writing")
    timed(tr.TraceWriter, "close", "trace writing")
except ImportError:                 # the package before streaming: one save at the end
    import ilc.cli.commands as cmds
    timed(cmds, "save_traces", "trace writing")
argv = ["run", "--scenario", "pd-type", "--trials", str(args["trials"]), "--out", args["out"],
        "--quiet"] + args["extra"]
rc = main(argv)
usage = resource.getrusage(resource.RUSAGE_SELF)
files = {p.name: p.stat().st_size for p in Path(args["out"]).glob("traces.*")}
print(json.dumps({"rc": rc, "cpu": usage.ru_utime + usage.ru_stime, "spent": spent,
                  "files": files, "peak_rss_mb": usage.ru_maxrss / 1024}))
'''


def run_child(tree: Path, trials: int, out: Path, extra: list[str], env: dict) -> dict:
    arg = json.dumps({"trials": trials, "out": str(out), "extra": extra})
    proc = subprocess.run([sys.executable, "-c", CHILD, arg], cwd=tree,
                          env=dict(env, PYTHONPATH=str(tree)), capture_output=True, text=True)
    if proc.returncode != 0 or not proc.stdout.strip():
        sys.exit(f"ilc run failed in {tree}:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def extract(rev: str, into: Path) -> Path:
    """The checkout as of ``rev`` (``git archive``: read-only on the repository)."""
    data = subprocess.run(["git", "archive", "--format=tar", rev], cwd=ROOT,
                          capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(into, filter="data")
    return into


def show(name: str, trials: int, r: dict) -> None:
    cpu = r["cpu"]
    size = sum(r["files"].values()) / 2**20
    print(f"{name}: {trials} trials, exit status {r['rc']}")
    print(f"  peak RSS {r['peak_rss_mb']:8.1f} MB   trace file {size:8.1f} MB   "
          f"CPU {cpu:7.2f} s (whole process)")
    rest = cpu - sum(r["spent"].values())
    for key, v in list(r["spent"].items()) + [("the rest (metrics, checks, start-up)", rest)]:
        print(f"    {key:<38} {v:7.2f} s  {100 * v / cpu:5.1f} %")
    print(f"  simulation share {100 * r['spent']['simulation'] / cpu:.1f} % of the process's "
          f"CPU")


def measure(trials: int = 2000, extra=(), env=None, tree: Path = ROOT) -> dict:
    """One ``ilc run --scenario pd-type --trials TRIALS`` child: peak RSS, CPU, its split.

    Parameters
    ----------
    trials : int
    extra : sequence of str
        More ``ilc run`` options.
    env : dict, optional
        The child's environment (default: this one, with ``ILC_FMU_DIR`` set).
    tree : Path
        The checkout whose package runs.

    Returns
    -------
    dict
        ``rc``, ``cpu`` (s, whole process), ``spent`` (s per part), ``files``
        (trace file sizes) and ``peak_rss_mb``.
    """
    env = fmu_env() if env is None else env
    with tempfile.TemporaryDirectory(prefix="bench_memory_") as tmp:
        return run_child(tree, trials, Path(tmp) / "out", list(extra), env)


def fmu_env() -> dict:
    """This environment with ``ILC_FMU_DIR`` set (the build's FMUs unless it is set)."""
    env = dict(os.environ)
    if "ILC_FMU_DIR" not in env:
        sys.path.insert(0, str(ROOT))
        from ilc.fmi.build import fmu_path

        env["ILC_FMU_DIR"] = str(fmu_path("InertiaWheelPendulum").parent)
    return env


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--keep-traces", dest="keep_traces", default=None,
                    help="passed to ilc run (default: its own, first,last)")
    ap.add_argument("--format", default=None, help="passed to ilc run (npz or csv)")
    ap.add_argument("--baseline", metavar="REV", help="also run the package as of git REV")
    ap.add_argument("--baseline-trials", type=int, default=200)
    args = ap.parse_args()
    env = fmu_env()
    extra = [] if args.keep_traces is None else ["--keep-traces", args.keep_traces]
    if args.format:
        extra += ["--format", args.format]
    print(f"ilc run --scenario pd-type (T = 3 s, h = 1 ms, 3000 steps a trial), FMUs from "
          f"{env['ILC_FMU_DIR']}")
    with tempfile.TemporaryDirectory(prefix="bench_memory_") as tmp:
        tmp = Path(tmp)
        if args.baseline:
            tree = extract(args.baseline, tmp / "base")
            fmt = ["--format", args.format] if args.format else []
            r = run_child(tree, args.baseline_trials, tmp / "out_base", fmt, env)
            show(f"baseline {args.baseline}", args.baseline_trials, r)
        r = run_child(ROOT, args.trials, tmp / "out", extra, env)
        show(f"current (--keep-traces {args.keep_traces or 'default'})", args.trials, r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
