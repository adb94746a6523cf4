"""``ilc reproduce``: the paper's three scenarios, figures and Table 2.

Runs the D-type, PD-type and exponential-gain D-type closed-loop laws
(eq. 8-10, ``Kd = 400``, ``Kp = 80``, ``n = 0.8``) on the ClosedLoop FMU
for 20 trials of ``T = 3 s`` at 1 ms communication steps, shows progress,
and writes into the output folder the figures (like Figs. 4-15), the
metrics (JSON) and ``report.md`` / ``report.html`` with Table 2 beside
the paper's values.  With ``--extras`` it adds the paper's Step 1-3
algorithm as written and the single-motor pendulum, its LQR loop both
sampled in the master (``dlqr``) and continuous inside the ClosedLoop FMU
(``lqr``), with their gains, poles and errors per trial side by side.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

__all__ = ["reproduce", "verify_feedforward", "single_motor_loops"]

PAPER_FIGURES = {"d-type": (4, 5, 6, 7), "pd-type": (8, 9, 10, 11),
                 "exp-d-type": (12, 13, 14, 15)}


def _progress_printer(key, n_trials, stream):
    def progress(rec):
        m = np.max(np.abs(rec.error), axis=0)
        print(f"[{key}] trial {rec.trial:2d}/{n_trials}  max|E1..E4| = "
              + " ".join(f"{v:.2e}" for v in m), file=stream, flush=True)
    return progress


def verify_feedforward(exp, u_ff, tolerance=1e-12):
    """Re-simulate a learned feedforward at a tight tolerance.

    Runs one trial of ``exp`` with ``u_ff`` (its current-cycle feedback
    active, as during learning) at ``tolerance`` and returns its max
    |Error 1..4|: the accuracy of the learned input independent of the
    learning runs' integrator tolerance.
    """
    from .experiment import build_feedback, make_runner
    from .scenarios import disturbance_signal, reference

    tight = exp.replace(tolerance=tolerance)
    design = tight.design_parameters()
    t = tight.time_grid()
    d = disturbance_signal(tight, t)
    d = d(1) if callable(d) else d
    with make_runner(tight, design, build_feedback(tight, design)) as runner:
        rec = runner.run_trial(u_ff, reference(tight, t, design), d)
    return np.max(np.abs(rec.error), axis=0).tolist()


def reproduce(out="out/reproduce", trials=20, horizon=3.0, step=1e-3, keys=None,
              tolerance=None, verify=True, extras=False, stream=sys.stdout):
    """Run the paper scenarios and write figures, metrics and the report.

    Parameters
    ----------
    out : str or Path
    trials, horizon, step : int, float, float
    keys : sequence of str, optional
        Paper scenarios to run (default all three).
    tolerance : float, optional
        FMU integrator tolerance (default: the experiment's).
    verify : bool
        Re-simulate each last trial's feedforward at tolerance 1e-12.
    extras : bool
        Also run the Step 1-3 algorithm as written and the single-motor case
        (loop in the master and in the FMU).
    stream : file

    Returns
    -------
    dict
        ``{key: ExperimentResult}`` and the summary written to ``summary.json``
        under the key ``"_summary"``.
    """
    from .experiment import run_experiment
    from .metrics import ERROR_NAMES
    from .report import scenario_figures, table2_rows, write_report
    from .scenarios import (PAPER_SCENARIOS, PAPER_TABLE2, paper_experiment,
                            single_motor_experiment)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    keys = list(keys or PAPER_SCENARIOS)
    for k in keys:
        if k not in PAPER_SCENARIOS:
            raise ValueError(f"unknown paper scenario {k!r}; known: {', '.join(PAPER_SCENARIOS)}")
    changes = dict(trials=trials, horizon=horizon, step=step)
    if tolerance is not None:
        changes["tolerance"] = tolerance
    experiments = {k: (PAPER_SCENARIOS[k][0], paper_experiment(k, **changes)) for k in keys}
    if extras:
        experiments["paper-steps"] = (
            "Paper's Step 1-3 algorithm as written (over the PD-type feedback as stabiliser)",
            paper_experiment("pd-type", name="paper-steps",
                             law=dict(type="paper-steps", learn_Kp=80.0, learn_Kd=400.0),
                             **changes))
        sm = dict(changes)
        sm["trials"] = min(trials, 10)
        experiments["single-motor"] = (
            "Single motor: dlqr current-cycle loop in the master, FMU inertias 10 % off",
            single_motor_experiment("single-motor", **sm))
        experiments["single-motor-fmu"] = (
            "Single motor: continuous LQR current-cycle loop inside the ClosedLoop FMU, "
            "FMU inertias 10 % off",
            single_motor_experiment("single-motor-fmu", **sm))

    results, timings, verified, sections = {}, {}, {}, []
    total_sim = 0.0
    for key, (title, exp) in experiments.items():
        print(f"== {title}", file=stream, flush=True)
        t0 = time.perf_counter()
        res = run_experiment(exp, progress=_progress_printer(key, exp.trials, stream))
        wall = time.perf_counter() - t0
        results[key] = res
        timings[key] = {"trials": res.run.completed, "wall_s": wall,
                        "step_loop_s": res.run.step_time}
        if key in PAPER_SCENARIOS:
            total_sim += res.run.step_time
        if res.run.stopped:
            print(f"[{key}] stopped: {res.run.stopped}", file=stream, flush=True)
        if verify and res.records:
            verified[key] = verify_feedforward(exp, res.records[-1].u_ff)
        figs = scenario_figures(res, out, key, title, PAPER_FIGURES.get(key))
        s = res.summary
        text = (f"{exp.law.type} law, feedback {exp.law.feedback} in the "
                f"{'ClosedLoop FMU' if exp.placement == 'fmu' else 'master'}; "
                f"{res.run.completed} trials of {exp.horizon:g} s at h = {exp.step:g} s, "
                f"FMU tolerance {exp.tolerance:g}. "
                f"Last trial: max position error {_g(s.get('max_position'))} rad, "
                f"max velocity error {_g(s.get('max_velocity'))} rad/s; first below "
                f"{exp.threshold:g}: position at trial {s.get('first_position_below')}, "
                f"velocity at trial {s.get('first_velocity_below')}.")
        if res.run.stopped:
            text += f"\n\nStopped early: {res.run.stopped}"
        sections.append((title, text, figs))
        (out / f"{key}_metrics.json").write_text(json.dumps(
            {"config": exp.to_dict(), **res.metrics()}, indent=2))

    interp_rows = []
    if extras:
        print("== interpolation of the stored torque between nodes (d-type, 10 trials)",
              file=stream, flush=True)
        for order in (0, 1, 2):
            exp = paper_experiment("d-type", **dict(changes, trials=min(trials, 10),
                                                    interpolation=order))
            res = run_experiment(exp)
            m = res.summary.get("final_max_abs", [None] * 4)
            interp_rows.append((("hold", "linear", "quadratic")[order], res.run.completed,
                                *[_g(v) for v in m], res.run.stopped or "-"))
            print(f"[interpolation {order}] {res.run.completed} trials, last max|E1..E4| "
                  + " ".join(f"{v:.2e}" for v in m), file=stream, flush=True)

    paper_results = {k: results[k] for k in keys}
    rows = table2_rows(paper_results, PAPER_TABLE2)
    table2 = [(k, e, p, f, l, _g(verified.get(k, [None] * 4)[ERROR_NAMES.index(e)]))
              for k, e, p, f, l, _ in rows]
    conv_rows = []
    for key, res in results.items():
        s = res.summary
        exp = res.experiment
        conv_rows.append((key, res.run.completed, _g(s.get("max_position")),
                          _g(s.get("max_velocity")), s.get("first_position_below"),
                          s.get("first_velocity_below"),
                          "yes" if s.get("reached") else "no"))
    time_rows = [(k, v["trials"], _g(v["step_loop_s"]), _g(v["wall_s"]))
                 for k, v in timings.items()]
    loops = single_motor_loops({k: results[k] for k in ("single-motor", "single-motor-fmu")
                                if k in results})
    n_paper = sum(results[k].run.completed for k in keys)
    summary = {"paper_trials": n_paper, "paper_step_loop_s": total_sim,
               "timings": timings, "verified_max_abs": verified,
               "scenarios": {k: r.summary for k, r in results.items()},
               "stopped": {k: r.run.stopped for k, r in results.items() if r.run.stopped}}
    if loops:
        summary["single_motor_loops"] = loops
    (out / "summary.json").write_text(json.dumps(summary, indent=2))

    intro = (
        "Iterative learning control of the inertia wheel inverted pendulum, the paper's "
        "three closed-loop laws run as a C-source FMI 2.0 FMU stepped by fmpy (ILC master "
        "in Python). Fully actuated reading (the paper's): tau_pivot and tau_motor are both "
        "actuated by the 2x2 gains. The current-cycle term of Kd = 400 has a pole near "
        "-9.8e5 rad/s, so it runs continuously inside the ClosedLoop FMU; the input stored "
        "for the next trial is the applied torque the FMU reports (eq. 8 exactly), sent back "
        "as a quadratic input polynomial per step (fmi2SetRealInputDerivatives, orders 1-2)."
        f"\n\n{n_paper} trials of the paper scenarios took {total_sim:.2f} s in the "
        "stepping loops.")
    tables = [
        ("Table 2: max |error| of the paper (rad, rad/s) beside this run's first and last "
         "trial, and the last feedforward re-simulated at tolerance 1e-12",
         ["scenario", "error", "paper", "trial 1", f"trial {trials}", "verified 1e-12"],
         table2),
        (f"Convergence (first trial below {experiments[keys[0]][1].threshold:g}; "
         f"target {experiments[keys[0]][1].target[0]:g} rad and "
         f"{experiments[keys[0]][1].target[1]:g} rad/s)",
         ["scenario", "trials", "max position", "max velocity", "pos < thr at",
          "vel < thr at", "target met"], conv_rows),
        ("Timings (s)", ["scenario", "trials", "stepping loop", "wall"], time_rows),
    ]
    if loops:
        keys_sm = list(loops)
        tables.append((
            "Single-motor stabiliser, LQR on [theta1, omega1] of the design model "
            "(weights q on the states, r on the torque): tau_motor = Kp21 e1 + Kd21 e3; "
            "closed-loop pendulum poles (rad/s; the held loop's as log(z)/h) on the "
            "design model and on the FMU's mismatched one",
            ["scenario", "loop", "q", "r", "Kp21", "Kd21", "poles design",
             "poles FMU model"],
            [(k, v["loop"], ", ".join(f"{w:g}" for w in v["q"]), v["r"], f"{v['Kp21']:.5g}",
              f"{v['Kd21']:.4g}", _poles_text(v["poles_design"]),
              _poles_text(v["poles_fmu_model"])) for k, v in loops.items()]))
        n_rows = max(len(v["max_error1"]) for v in loops.values())
        tables.append((
            "Single motor, 10 % inertia mismatch: max |Error 1| (rad) and |Error 3| (rad/s) "
            "per trial, dlqr loop sampled in the master vs continuous LQR in the ClosedLoop "
            "FMU",
            ["trial"] + [f"{k} {e}" for e in ("Error 1", "Error 3") for k in keys_sm],
            [(i + 1, *[_g(_at(loops[k][f], i)) for f in ("max_error1", "max_error3")
                       for k in keys_sm]) for i in range(n_rows)]))
    if interp_rows:
        tables.append((
            "What limits the achievable error: the stored torque's interpolation between "
            "nodes (input polynomial order sent per step), d-type",
            ["interpolation", "trials", "Error 1", "Error 2", "Error 3", "Error 4", "stopped"],
            interp_rows))
    notes = [
        "Table 2's values are of the order of this run's first trial (feedback only), "
        "not of a converged trial; the continuous current-cycle laws converge to the "
        "interpolation floor within a few trials.",
        "The paper's text calls the exponential-gain law the best, although its Error 1 "
        "(14.8e-3) is the largest entry of Table 2.",
        "Eq. 15's second line misses a 1/I factor; the FMU uses the corrected equation "
        "derived from the Lagrangian eq. 14.",
        "Limit of the achievable error: between nodes the FMU sees the stored torque as "
        "the input polynomial. Measured during development (and again by 'ilc reproduce "
        "--extras'): a zero-order hold makes the current-cycle update diverge, linear "
        "interpolation stalls near 1.5e-6 rad (Error 2, scaling as h^2), the quadratic "
        "near 5e-9 rad; a cubic input polynomial (order 3) would lower it further.",
    ]
    write_report(out, sections, title="ILC of the inertia wheel inverted pendulum: "
                 "reproduction of the paper's scenarios", intro=intro, tables=tables,
                 notes=notes)
    print(f"wrote {out / 'report.html'} and {out / 'report.md'}", file=stream, flush=True)
    results["_summary"] = summary
    return results


def _g(v):
    return None if v is None else float(f"{v:.3g}")


def _at(values, i):
    return values[i] if i < len(values) else None


def _pole_pairs(poles):
    """Poles as JSON-ready ``[real, imag]`` pairs, sorted by real part."""
    return [[float(p.real), float(p.imag)] for p in sorted(np.asarray(poles, complex),
                                                           key=lambda p: (p.real, p.imag))]


def _poles_text(pairs):
    out = []
    for re, im in pairs:
        if im < 0 and [re, -im] in pairs:
            continue                      # the conjugate is written as +-
        out.append(f"{re:.4g}" if im == 0 else f"{re:.4g} ± {abs(im):.4g}j")
    return ", ".join(out)


def single_motor_loops(results):
    """The single-motor stabilisers of some runs: gains, poles and errors per trial.

    Parameters
    ----------
    results : dict
        ``{key: ExperimentResult}`` of single-motor experiments.

    Returns
    -------
    dict
        Per key: ``loop`` (how it is designed and where it runs), the LQR
        weights ``q``, ``r``, the gains ``Kp21``, ``Kd21``, ``poles_design``
        and ``poles_fmu_model`` (closed-loop pendulum poles as ``[real,
        imag]`` in rad/s; a loop held over the step as ``log(z) / h``),
        ``max_error1``, ``max_error3`` (per trial), and ``first_below`` (first
        trial with max |Error 1| below the threshold).
    """
    from .experiment import build_feedback
    from .scenarios import single_motor_poles

    out = {}
    for key, res in results.items():
        exp = res.experiment
        design = exp.design_parameters()
        gain = build_feedback(exp, design)
        step = exp.step if exp.placement == "master" else None
        e = [m["max_abs"] for m in res.per_trial]
        out[key] = {
            "loop": ("dlqr, sampled in the master" if step else
                     "continuous lqr, inside the ClosedLoop FMU"),
            "Kp21": float(gain.K[1, 0]), "Kd21": float(gain.K[1, 2]),
            "q": list(map(float, exp.law.lqr_q)), "r": float(exp.law.lqr_r),
            "poles_design": _pole_pairs(single_motor_poles(design, gain, step)),
            "poles_fmu_model": _pole_pairs(single_motor_poles(exp.fmu_parameters(design),
                                                              gain, step)),
            "max_error1": [v[0] for v in e], "max_error3": [v[2] for v in e],
            "first_below": res.summary.get("first_position_below")}
    return out


def add_parser(subparsers):
    p = subparsers.add_parser("reproduce", help="run the paper's three scenarios, write "
                              "figures and Table 2 in a report")
    p.add_argument("--out", default="out/reproduce", help="output folder")
    p.add_argument("--trials", type=int, default=20, help="trials per scenario (default 20)")
    p.add_argument("--horizon", type=float, default=3.0, help="trial length T in s")
    p.add_argument("--step", type=float, default=1e-3, help="communication step h in s")
    p.add_argument("--tolerance", type=float, default=None, help="FMU integrator tolerance")
    p.add_argument("--scenario", action="append", dest="keys",
                   help="run only this paper scenario (repeatable)")
    p.add_argument("--no-verify", action="store_true",
                   help="skip re-simulating the learned inputs at tolerance 1e-12")
    p.add_argument("--extras", action="store_true",
                   help="add the Step 1-3 algorithm as written and the single-motor case "
                   "(dlqr loop in the master, continuous LQR in the FMU)")
    p.set_defaults(func=_cmd)


def _cmd(args):
    res = reproduce(args.out, trials=args.trials, horizon=args.horizon, step=args.step,
                    keys=args.keys, tolerance=args.tolerance, verify=not args.no_verify,
                    extras=args.extras)
    stopped = res["_summary"]["stopped"]
    paper_stopped = {k: v for k, v in stopped.items() if k in
                     ("d-type", "pd-type", "exp-d-type")}
    return 3 if paper_stopped else 0
