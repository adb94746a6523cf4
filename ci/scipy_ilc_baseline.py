"""Speed baseline: the same closed-loop ILC written directly with scipy ``solve_ivp``.

The paper's current-cycle laws (eq. 8-10) without an FMU: each trial
integrates the corrected eq. 15 under ``tau = u_ff(t) + exp(n t) (Kp e +
Kd de/dt)`` with a stiff solver (Radau or BDF with the analytic
Jacobian), ``u_ff`` being the stored node torques interpolated exactly
like the FMU master does (the quadratic through ``t_i, t_{i+1},
t_{i+2}`` on each step), and stores the applied node torques for the next
trial.  Only numpy/scipy: this is the peer the FMU master is compared with
in ``ci/bench_master.py``.

Usage::

    python3 ci/scipy_ilc_baseline.py [--scenario d-type] [--trials 20] [--rtol 1e-8]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ilc.experiment import PAPER_SCENARIOS, paper_experiment  # noqa: E402
from ilc.fmi.interpolation import input_polynomials  # noqa: E402
from ilc.plant.model import derived_constants  # noqa: E402


def closed_loop_trial(t, u_ff, y_ref, x0, Kp, Kd, rate, params=None, rtol=1e-8, atol=None,
                      method="Radau"):
    """One trial of the closed loop; returns (y at the nodes, applied torques, nfev)."""
    inertia, mgl, i2 = derived_constants(params)
    h = float(t[1] - t[0])
    n = t.size - 1
    sig = np.hstack([u_ff, y_ref])                      # 6 interpolated signals
    d1, d2 = input_polynomials(sig, h, order=2)
    kp = np.broadcast_to(np.asarray(Kp, float), (2,)).copy()
    kd = np.broadcast_to(np.asarray(Kd, float), (2,)).copy()

    def signals(tt):
        i = min(int(tt / h), n - 1)
        dt = tt - t[i]
        return sig[i] + d1[i] * dt + d2[i] * (0.5 * dt * dt)

    def torques(tt, x, s):
        w = np.exp(rate * tt)
        return s[:2] + w * (kp * (s[2:4] - x[:2]) + kd * (s[4:6] - x[2:]))

    def f(tt, x):
        s = signals(tt)
        tau = torques(tt, x, s)
        a1 = (tau[0] - tau[1] + mgl * np.sin(x[0])) / inertia
        return np.array([x[2], x[3], a1, tau[1] / i2 - a1])

    def jac(tt, x):
        w = np.exp(rate * tt)
        dtau = np.zeros((2, 4))
        dtau[0, 0], dtau[0, 2] = -w * kp[0], -w * kd[0]
        dtau[1, 1], dtau[1, 3] = -w * kp[1], -w * kd[1]
        da1 = (dtau[0] - dtau[1]) / inertia
        da1[0] += mgl * np.cos(x[0]) / inertia
        J = np.zeros((4, 4))
        J[0, 2] = J[1, 3] = 1.0
        J[2] = da1
        J[3] = dtau[1] / i2 - da1
        return J

    sol = solve_ivp(f, (t[0], t[-1]), x0, method=method, t_eval=t, jac=jac, rtol=rtol,
                    atol=rtol if atol is None else atol)
    if not sol.success:
        raise RuntimeError(sol.message)
    y = sol.y.T
    tau = np.array([torques(tt, x, sig[min(i, n)])
                    for i, (tt, x) in enumerate(zip(t, y, strict=True))])
    return y, tau, sol.nfev


def run(key="d-type", trials=20, horizon=3.0, step=1e-3, rtol=1e-8, method="Radau"):
    """The paper scenario ``key`` by scipy; returns (max |error| per trial, wall time)."""
    problem = paper_experiment(key, trials=trials, horizon=horizon, step=step).resolve()
    params = problem.design
    law = problem.law
    t, y_ref = problem.t, problem.reference
    u = np.zeros((t.size, 2))
    hist = []
    t0 = time.perf_counter()
    for _ in range(trials):
        y, tau, _ = closed_loop_trial(t, u, y_ref, y_ref[0], law.Kp, law.Kd, law.rate,
                                      params, rtol=rtol, method=method)
        hist.append(np.max(np.abs(y_ref - y), axis=0))
        u = tau
    return np.array(hist), time.perf_counter() - t0, u


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="d-type", choices=list(PAPER_SCENARIOS))
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--rtol", type=float, default=1e-8)
    p.add_argument("--method", default="Radau")
    a = p.parse_args(argv)
    hist, wall, _ = run(a.scenario, a.trials, rtol=a.rtol, method=a.method)
    for k, m in enumerate(hist, 1):
        print(f"trial {k:2d}: " + " ".join(f"{v:.2e}" for v in m))
    print(f"{a.scenario}: {a.trials} trials in {wall:.2f} s with scipy {a.method} "
          f"rtol={a.rtol:g}")


if __name__ == "__main__":
    main()
