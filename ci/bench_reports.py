"""CPU time of ``ilc reproduce`` end to end, and where it goes (issue 9, item 3).

Workload: ``ilc reproduce`` with its defaults (the paper's three scenarios,
20 trials of T = 3 s at h = 1 ms, FMU tolerance 1e-8, each last feedforward
re-simulated at 1e-12, the figures and both reports), into a temporary
folder.

Prints
- the CPU time (user + system, ``resource.getrusage`` of the child) of
  ``python -m ilc.cli reproduce`` as a fresh process, best and median of
  ``--repeat`` runs; with ``--baseline REV`` the same for the package at git
  revision REV (extracted by ``git archive``, nothing in the checkout
  changes), run alternately in the same session, and the ratio;
- the phases of one in-process run by ``time.process_time``: imports, the
  FMU runs, the verification, importing matplotlib, drawing and writing the
  figures, the documents;
- which of matplotlib, scipy, python-control, dask, pandas ``import ilc`` and
  ``ilc run`` import (none).

Target: ``ilc reproduce`` <= 2 s CPU here.

    python ci/bench_reports.py [--repeat 3] [--baseline HEAD]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PHASES = r"""
import sys, time
t0 = time.process_time()
from ilc.cli.main import main as cli_main
import ilc.reports.reproduce as rep
import ilc.reports.render as render
spent = {"import ilc.cli": time.process_time() - t0}
def timed(name, fn):
    def wrapper(*a, **k):
        t = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            spent[name] = spent.get(name, 0.0) + time.process_time() - t
    return wrapper
rep.run_experiment = timed("FMU runs (60 trials)", rep.run_experiment)
rep.verify_feedforward = timed("verification at 1e-12 (3 runs)", rep.verify_feedforward)
rep.scenario_figures = timed("figures (12: drawing, PNG)", rep.scenario_figures)
render.Document.write = timed("documents (md, html)", render.Document.write)
t1 = time.process_time()
import matplotlib.figure, matplotlib.backends.backend_agg, matplotlib.ticker
spent["import matplotlib (the figures' first use)"] = time.process_time() - t1
t1 = time.process_time()
cli_main(["reproduce", "--out", sys.argv[1]])
spent["reproduce, total after the imports"] = time.process_time() - t1
for k, v in spent.items():
    print(f"PHASE {k}: {v:.3f}")
"""


def _cpu_of(cmd, env) -> float:
    """CPU seconds (user + system) of one child process running ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


# the package from a given tree: the editable install's finder would win over sys.path
PRELUDE = ("import sys; sys.meta_path[:] = [f for f in sys.meta_path "
           "if 'editable' not in type(f).__module__]; sys.path.insert(0, {tree!r}); ")


def _env() -> dict:
    """This environment with ``ILC_FMU_DIR`` set (the build's FMUs, ``$ILC_BUILD_DIR``
    respected, unless it is set)."""
    env = dict(os.environ)
    build = Path(env.get("ILC_BUILD_DIR", ROOT / "build"))
    env.setdefault("ILC_FMU_DIR", str(build / "fmus"))
    return env


def reproduce_cpu(repeat: int = 3, tree: Path = ROOT) -> list[float]:
    """CPU seconds of ``repeat`` fresh ``ilc reproduce`` processes (defaults, new folders).

    Parameters
    ----------
    repeat : int
    tree : Path
        The checkout whose package runs.

    Returns
    -------
    list of float
    """
    with tempfile.TemporaryDirectory(prefix="bench_reports_") as tmp:
        return [_cpu_of(_reproduce_cmd(tree, Path(tmp) / f"out-{i}"), _env())
                for i in range(repeat)]


def _reproduce_cmd(tree: Path, out: Path) -> list[str]:
    code = (PRELUDE.format(tree=str(tree)) + "from ilc.cli.main import main; "
            f"sys.exit(main(['reproduce', '--out', {str(out)!r}]))")
    return [sys.executable, "-c", code]


HEAVY = ("matplotlib", "scipy", "control", "dask", "pandas")


def _heavy_imports(env, code: str) -> str:
    """Which of :data:`HEAVY` a fresh interpreter has imported after ``code``."""
    probe = (code + "\nimport sys; print('HEAVY:' + ','.join(m for m in "
             f"{HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], env=env, check=True,
                         capture_output=True, text=True).stdout
    return out.strip().splitlines()[-1].removeprefix("HEAVY:")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", help="git revision to compare with (e.g. HEAD)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_reports_") as tmp:
        return _main(args, Path(tmp))


def _main(args, tmp: Path) -> int:
    trees = {"now": ROOT}
    if args.baseline:
        old = tmp / "baseline"
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline, "ilc",
                                  "fmu/spec"],
                                 check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
        trees[f"baseline {args.baseline}"] = old
    cpu: dict[str, list[float]] = {k: [] for k in trees}
    for i in range(args.repeat):   # alternate, so that load on the machine hits both alike
        for name, path in trees.items():
            out = tmp / f"out-{i}-{name.split()[0]}"
            cpu[name].append(_cpu_of(_reproduce_cmd(path, out), _env()))
    print("ilc reproduce (defaults: 3 scenarios x 20 trials, T = 3 s, h = 1 ms, verified at "
          "1e-12, figures, md + html), CPU s of a fresh process:")
    for name, values in cpu.items():
        print(f"  {name:>22}: best {min(values):.2f}  median {statistics.median(values):.2f}"
              f"  (runs: {', '.join(f'{v:.2f}' for v in values)})")
    if args.baseline:
        base = min(cpu[f"baseline {args.baseline}"])
        print(f"  ratio now / baseline (best): {min(cpu['now']) / base:.2f}")
    print("target: <= 2 s CPU")
    res = subprocess.run([sys.executable, "-c", PHASES, str(tmp / "phases")], env=_env(),
                         check=True, capture_output=True, text=True)
    print("phases of one in-process run (process_time, s):")
    for line in res.stdout.splitlines():
        if line.startswith("PHASE "):
            print("  " + line[6:])
    env = _env()
    print(f"import ilc imports (of {', '.join(HEAVY)}): "
          f"{_heavy_imports(env, 'import ilc') or 'none'}")
    run_code = ("from ilc.cli.main import main; "
                "main(['run', '--scenario', 'pd-type', '--trials', '2', '--horizon', '0.2', "
                f"'--out', {str(tmp / 'run')!r}, '--quiet'])")
    print(f"ilc run (pd-type) imports: {_heavy_imports(env, run_code) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
