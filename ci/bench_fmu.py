"""Benchmark of the FMUs themselves; prints figures measured in this run.

For both FMUs, microseconds per 1 ms communication step (set the inputs and
their first and second derivatives, fmi2DoStep, get the four states):

* through fmpy's ``FMU2Slave`` (``setReal``, ``setRealInputDerivatives`` x 2,
  ``doStep``, ``getReal``);
* through a C loop calling the FMU's shared library directly
  (``ci/bench/bench_loop.c``, compiled here with gcc -O2);

and the co-simulation integrator's internal steps per communication step
(the FMU's ``integrator_steps`` counter), for the closed loop with the
paper's gains (Kp = 80, Kd = 400 on both joints) at gain_rate 0 and 0.8.

Workloads: plant from x0 = (0.3, 0, -0.5, 2) with tau_pivot = 0.01 cos t,
tau_motor = 0.02 sin 2t; closed loop from x0 = (0, 1, 3, 0) tracking
theta1_ref = sin 3t, theta2_ref = cos 3t.  Each figure is the best of a few
repetitions (the machine is shared).  No assertions: this is a measurement.

Usage: ``python3 ci/bench_fmu.py [--steps N] [--repeat R]``
"""

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from ilc.fmi import FMU, fmi_headers_dir, fmu_path  # noqa: E402
from ilc.plant import CLOSED_LOOP, INPUT_NAMES, PLANT, STATE_NAMES  # noqa: E402
from ilc.plant.vocabulary import CLOSED_LOOP_INPUTS, START_NAMES  # noqa: E402

H = 1e-3
CASES = [(PLANT, 0.0), (CLOSED_LOOP, 0.0), (CLOSED_LOOP, 0.8)]


def inputs(name, n):
    """Per step: (values, first derivatives, second derivatives)."""
    rows = []
    for k in range(n):
        t = k * H
        if name == PLANT:
            rows.append(([0.01 * math.cos(t), 0.02 * math.sin(2 * t)],
                         [-0.01 * math.sin(t), 0.04 * math.cos(2 * t)],
                         [-0.01 * math.cos(t), -0.08 * math.sin(2 * t)]))
        else:
            s, c = math.sin(3 * t), math.cos(3 * t)
            rows.append(([0, 0, s, c, 3 * c, -3 * s],
                         [0, 0, 3 * c, -3 * s, -9 * s, -9 * c],
                         [0, 0, -9 * s, -9 * c, -27 * c, 27 * s]))
    return rows


def fmpy_run(fmu, name, gain_rate, n):
    vr = fmu.vr
    in_names = INPUT_NAMES if name == PLANT else CLOSED_LOOP_INPUTS
    vin = [vr[k] for k in in_names]
    vout = [vr[k] for k in STATE_NAMES]
    o1, o2 = [1] * len(vin), [2] * len(vin)
    rows = inputs(name, n)
    params = dict(zip(START_NAMES, [0.3, 0.0, -0.5, 2.0] if name == PLANT
                      else [0.0, 1.0, 3.0, 0.0], strict=True))
    if name == CLOSED_LOOP:
        params.update(Kp1=80.0, Kp2=80.0, Kd1=400.0, Kd2=400.0, gain_rate=gain_rate)
    s = fmu.slave(params, instance_name="bench")
    t0 = time.perf_counter()
    y = None
    for k in range(n):
        v, d1, d2 = rows[k]
        s.setReal(vin, v)
        s.setRealInputDerivatives(vin, o1, d1)
        s.setRealInputDerivatives(vin, o2, d2)
        s.doStep(k * H, H)
        y = s.getReal(vout)
    elapsed = time.perf_counter() - t0
    counter = fmu.steps_counter()
    steps = s.getInteger([counter])[0] if counter is not None else None
    s.freeInstance()
    return 1e6 * elapsed / n, None if steps is None else steps / n, y[0]


def build_c_loop(out_dir):
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    exe = Path(out_dir) / "bench_loop"
    subprocess.run([cc, "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-O2", "-Wall",
                    f"-I{fmi_headers_dir()}", f"-I{ROOT.parent / 'tests' / 'c'}",
                    str(ROOT / "bench" / "bench_loop.c"), "-ldl", "-lm", "-o", str(exe)],
                   check=True)
    return exe


def c_run(exe, folder, md, gain_rate, n):
    args = [f"{v.name}={v.valueReference}" for v in md.modelVariables if v.type == "Real"]
    args += [f"int:{v.name}={v.valueReference}" for v in md.modelVariables if v.type == "Integer"]
    lib = Path(folder) / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    resources = (Path(folder) / "resources").as_uri()
    r = subprocess.run([str(exe), str(lib), md.guid, resources, str(n),
                        repr(gain_rate), *args], capture_output=True, text=True, check=True)
    fields = dict(kv.split("=") for kv in r.stdout.split())
    return (float(fields["us_per_step"]), float(fields["internal_steps_per_step"]),
            float(fields["theta1_end"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000,
                    help="communication steps per run (default 3000 = 3 s)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions; the best is reported")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        fmus = {name: FMU(fmu_path(name), Path(tmp) / name) for name in (PLANT, CLOSED_LOOP)}
        folders = {name: f.dir for name, f in fmus.items()}
        mds = {name: f.md for name, f in fmus.items()}
        exe = build_c_loop(tmp)

        print(f"FMU benchmark: {args.steps} communication steps of {H * 1e3:g} ms, "
              f"best of {args.repeat}")
        header = (f"{'model':<44}{'fmpy us/step':>14}{'C us/step':>12}{'fmpy/C':>8}"
                  f"{'internal/step':>15}")
        print(header)
        print("-" * len(header))
        for name, rate in CASES:
            label = name if name == PLANT else f"{name} (rate {rate:g})"
            py = min(fmpy_run(fmus[name], name, rate, args.steps)
                     for _ in range(args.repeat))
            c = (min(c_run(exe, folders[name], mds[name], rate, args.steps)
                     for _ in range(args.repeat)) if exe else None)
            if c and abs(c[2] - py[2]) > 1e-12 * max(1.0, abs(py[2])):
                print(f"  warning: fmpy and C runs end at different theta1 ({py[2]!r} vs {c[2]!r})")
            internal = py[1] if py[1] is not None else float("nan")
            c_us = f"{c[0]:12.2f}" if c else f"{'n/a':>12}"
            ratio = f"{py[0] / c[0]:8.1f}" if c else f"{'':>8}"
            print(f"{label:<44}{py[0]:14.2f}{c_us}{ratio}{internal:15.2f}")
        print("(internal/step: accepted integrator steps per communication step, "
              "from the FMU's integrator_steps counter)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
