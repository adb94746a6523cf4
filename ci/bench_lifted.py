#!/usr/bin/env python3
"""Benchmark: lifted-system norms at the paper's horizon, structured against dense.

T = 3 s at h = 1 ms (N = 3000 steps), learned output = the two velocities,
inputs = both torques: the lifted matrices are 6000 x 6000.  For the
paper's gains Kd = 400 (constant, and with the exponential weight
exp(0.8 t)) it computes ||P||, ||I - P L|| (previous cycle) and
||(I + P L)^-1|| (current cycle) twice in one run:

* structured: FFT block-Toeplitz / chunked substitution operators for a
  Lanczos bracket, then the finite-horizon bounded-real Riccati test
  (ilc.analysis.lifted.stack_norm) -- no N x N matrix is formed;
* dense: numpy.linalg.norm(M, 2) of the formed matrices (SVD).

It prints wall time and memory of each (tracemalloc peak of the numpy
allocations, measured in a second, traced run for the structured
computations; and the process' peak RSS) and the relative differences.

    python ci/bench_lifted.py [--n 3000] [--h 1e-3] [--skip-dense]
"""

import argparse
import resource
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ilc.analysis import lifted as lf  # noqa: E402
from ilc.plant import TABLE1, upright_model  # noqa: E402


def rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(fn, twice=True):
    """(value, wall time, peak MB of traced allocations).

    tracemalloc slows the many small numpy allocations of the structured
    recursions, so with ``twice`` the time comes from an untraced run and the
    memory from a second, traced one.
    """
    if twice:
        t0 = time.perf_counter()
        value = fn()
        dt = time.perf_counter() - t0
    tracemalloc.start()
    t0 = time.perf_counter()
    value2 = fn()
    dt2 = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    if not twice:
        value, dt = value2, dt2
    return value, dt, peak / 2**20


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=3000, help="steps N (default 3000)")
    ap.add_argument("--h", type=float, default=1e-3, help="step h (default 1e-3 s)")
    ap.add_argument("--skip-dense", action="store_true", help="structured only")
    args = ap.parse_args(argv)
    n, h = args.n, args.h
    params = dict(TABLE1)   # Table 1, read from fmu/spec
    sysd = lf.c2d(upright_model(params, outputs="velocities"), h)
    cases = {
        "Kd=400": np.broadcast_to(400.0 * np.eye(2), (n, 2, 2)),
        "exp(0.8t) Kd=400": np.exp(0.8 * h * np.arange(1, n + 1))[:, None, None]
        * 400.0 * np.eye(2),
    }
    print(f"lifted matrices {2 * n} x {2 * n} (N = {n}, h = {h:g} s, 2 channels)")
    print(f"{'norm':34s} {'structured':>14s} {'time s':>8s} {'MB':>7s}   "
          f"{'dense':>14s} {'time s':>8s} {'MB':>7s}   {'rel diff':>9s}")
    rows = []
    for label, gains in cases.items():
        const = label == "Kd=400"
        g, ng = (gains[0], n) if const else (gains, None)
        P = lf.BlockToeplitz.from_system(sysd, n)
        Lop = lf.BlockDiagonal(gains)
        items = [
            ("||P||", lambda P=P: lf.stack_norm(lf.StateSpaceStack.shift(sysd, n), P), "P"),
            ("||I - P L||", lambda g=g, ng=ng, P=P, Lop=Lop: lf.stack_norm(
                lf.StateSpaceStack.previous_cycle(sysd, g, ng),
                lf.identity(2 * n) - P @ Lop), "prev"),
            ("||(I + P L)^-1||", lambda g=g, ng=ng, gains=gains: lf.stack_norm(
                lf.StateSpaceStack.current_cycle(sysd, g, ng),
                lf.FeedbackInverse(sysd, gains)), "cur"),
        ]
        if not const:
            items = items[1:]   # ||P|| does not depend on the gain
        for name, fn, kind in items:
            s_val, s_t, s_mb = measure(fn)
            d_val = d_t = d_mb = float("nan")
            if not args.skip_dense:
                def dense(kind=kind, gains=gains):
                    Pd = lf.lifted_matrix(sysd, n)
                    if kind == "P":
                        return np.linalg.norm(Pd, 2)
                    PL = Pd.copy()
                    for j in range(n):   # P L with block-diagonal L, column block by block
                        PL[:, 2 * j:2 * j + 2] = Pd[:, 2 * j:2 * j + 2] @ gains[j]
                    del Pd
                    if kind == "prev":
                        PL *= -1.0
                        PL[np.diag_indices(2 * n)] += 1.0
                        return np.linalg.norm(PL, 2)
                    PL[np.diag_indices(2 * n)] += 1.0
                    return np.linalg.norm(np.linalg.inv(PL), 2)

                d_val, d_t, d_mb = measure(dense, twice=False)
            rel = abs(s_val - d_val) / abs(d_val) if np.isfinite(d_val) else float("nan")
            full = f"{name} [{label}]"
            rows.append((full, s_val, s_t, s_mb, d_val, d_t, d_mb, rel))
            print(f"{full:34s} {s_val:14.8g} {s_t:8.2f} {s_mb:7.1f}   {d_val:14.8g} {d_t:8.2f} "
                  f"{d_mb:7.1f}   {rel:9.2e}", flush=True)
    worst_t = max(r[2] for r in rows)
    worst_mb = max(r[3] for r in rows)
    print(f"structured: slowest norm {worst_t:.2f} s, all {len(rows)} norms "
          f"{sum(r[2] for r in rows):.2f} s, largest peak {worst_mb:.1f} MB "
          f"(numpy allocations); process peak RSS {rss_mb():.0f} MB")
    if not args.skip_dense:
        print(f"dense: all {len(rows)} norms {sum(r[5] for r in rows):.1f} s; "
              f"speed-up {sum(r[5] for r in rows) / sum(r[2] for r in rows):.0f}x")
    if not args.skip_dense:
        print(f"largest relative difference structured vs dense: {max(r[7] for r in rows):.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
