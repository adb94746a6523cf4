"""``ilc reproduce``: the paper's three scenarios, figures and Table 2.

Runs the D-type, PD-type and exponential-gain D-type closed-loop laws
(eq. 8-10, ``Kd = 400``, ``Kp = 80``, ``n = 0.8``) on the ClosedLoop FMU
for 20 trials of ``T = 3 s`` at 1 ms communication steps, shows progress,
and writes into the output folder the figures (like Figs. 4-15), the
metrics (JSON) and ``report.md`` / ``report.html`` with Table 2 beside
the paper's values.  With ``extras`` it adds the paper's Step 1-3
algorithm as written and the single-motor pendulum, its LQR loop both
sampled in the master (``dlqr``) and continuous inside the ClosedLoop FMU
(``lqr``), with their gains, poles and errors per trial side by side, and
the interpolation study.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..analysis.sampled import critical_step
from ..errors import ConfigurationError
from ..experiment.config import Experiment
from ..experiment.design import single_motor_poles
from ..experiment.run import ExperimentResult, run_experiment, verify_feedforward
from ..experiment.scenarios import (
    PAPER_SCENARIOS,
    PAPER_TABLE2,
    hardware_experiment,
    paper_experiment,
    single_motor_experiment,
)
from ..fmi.access3 import open_cosimulation
from ..plant.model import jacobian
from ..plant.vocabulary import ERROR_NAMES
from .figures import FigurePool, scenario_figures
from .progress import trial_printer
from .render import Document, fmt, fmt_poles

__all__ = ["reproduce", "single_motor_loops", "PAPER_FIGURES", "Reproduction"]

PAPER_FIGURES = {"d-type": (4, 5, 6, 7), "pd-type": (8, 9, 10, 11),
                 "exp-d-type": (12, 13, 14, 15)}
VERIFY_TOLERANCE = 1e-12
#: the single-motor loop with a held torque runs this many times the other runs' trials: its
#: error first falls, then grows
HOLD_TRIALS_FACTOR = 4
#: the interpolation study's steps (s) for the quadratic, and a tighter FMU tolerance at the
#: smallest one (is the floor the integrator's?)
FLOOR_STEPS = (2e-3, 1e-3, 5e-4)
FLOOR_TIGHT_TOLERANCE = 1e-10
INTERPOLATION_NAMES = ("hold", "linear", "quadratic")


@dataclass
class Reproduction:
    """What :func:`reproduce` ran and measured.

    Attributes
    ----------
    results : dict
        ``{key: ExperimentResult}``, the paper scenarios first.
    titles : dict
        ``{key: title}``.
    verified : dict
        ``{key: max |Error 1..4|}`` of each last feedforward re-simulated at
        tolerance 1e-12.
    timings : dict
        ``{key: {"trials", "wall_s", "step_loop_s"}}``.
    interpolation : list
        Rows of the interpolation study (``extras``).
    summary : dict
        What ``summary.json`` holds.
    """

    results: dict = field(default_factory=dict)
    titles: dict = field(default_factory=dict)
    verified: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    interpolation: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)

    def __getitem__(self, key: str) -> ExperimentResult:
        return self.results[key]


def _experiments(keys, changes, extras) -> dict[str, tuple[str, Experiment]]:
    experiments = {k: (PAPER_SCENARIOS[k][0], paper_experiment(k, **changes)) for k in keys}
    if not extras:
        return experiments
    experiments["paper-steps"] = (
        "Paper's Step 1-3 algorithm as written (over the PD-type feedback as stabiliser)",
        paper_experiment("pd-type", name="paper-steps",
                         law=dict(type="paper-steps", learn_Kp=80.0, learn_Kd=400.0),
                         **changes))
    sm = dict(changes, trials=min(changes["trials"], 10))
    experiments["single-motor"] = (
        "Single motor: dlqr current-cycle loop sampled in the master, stored torque sent as a "
        "quadratic between samples, FMU inertias 10 % off",
        single_motor_experiment("single-motor", **sm))
    experiments["single-motor-hold"] = (
        "Single motor: the same dlqr loop with the stored torque held over each step (a "
        "digital controller's output), FMU inertias 10 % off",
        single_motor_experiment("single-motor", **dict(
            sm, name="single-motor-hold", interpolation=0,
            trials=HOLD_TRIALS_FACTOR * sm["trials"])))
    experiments["single-motor-fmu"] = (
        "Single motor: continuous LQR current-cycle loop inside the ClosedLoop FMU, "
        "FMU inertias 10 % off", single_motor_experiment("single-motor-fmu", **sm))
    experiments["hardware"] = (
        "Single motor as hardware: dlqr sampled at 1 kHz with a hold and a one-sample delay, "
        "encoders and measurement noise, torque limit and friction in the FMU, held "
        "feedforward", hardware_experiment("hardware", **changes))
    return experiments


def _section_text(res: ExperimentResult, verified=None) -> str:
    """One scenario's run in words; the verified errors are the result, the in-run ones
    are labelled as such."""
    exp, s = res.experiment, res.summary
    text = (f"{exp.law.type} law, feedback {exp.law.feedback} in the "
            f"{'ClosedLoop FMU' if exp.placement == 'fmu' else 'master'}; "
            f"{res.run.completed} trials of {exp.horizon:g} s at h = {exp.step:g} s, "
            f"FMU tolerance {exp.tolerance:g}; the stored torque is sent as "
            f"{_interpolation_phrase(exp.interpolation)} between the nodes. ")
    if verified is not None:
        channels = res.problem.error_channels
        pos = max(verified[c] for c in channels if c < 2)
        vel = max(verified[c] for c in channels if c >= 2)
        text += (f"Last trial, its feedforward re-simulated at tolerance {VERIFY_TOLERANCE:g}: "
                 f"max position error {fmt(pos)} rad, max velocity error {fmt(vel)} rad/s "
                 f"(in run: {fmt(s.get('max_position'))} rad, {fmt(s.get('max_velocity'))} "
                 "rad/s). ")
    else:
        text += (f"Last trial, in run: max position error {fmt(s.get('max_position'))} rad, "
                 f"max velocity error {fmt(s.get('max_velocity'))} rad/s. ")
    text += (f"First below {exp.threshold:g} (in run): position at trial "
             f"{s.get('first_position_below')}, velocity at trial "
             f"{s.get('first_velocity_below')}.")
    if res.run.stopped:
        text += f" Stopped early: {res.run.stopped}"
    return text


def _interpolation_phrase(order: int) -> str:
    return ("a hold (zero-order)", "a linear polynomial", "a quadratic polynomial")[order]


def _interpolation_study(changes, trials, stream, instances=None) -> list:
    """d-type, 10 trials: each interpolation order at h, and the quadratic at other steps."""
    print("== interpolation of the stored torque between nodes (d-type, 10 trials)",
          file=stream, flush=True)
    cases = [(order, changes["step"], None) for order in (0, 1, 2)]
    cases += [(2, h, None) for h in FLOOR_STEPS if h != changes["step"]]
    cases.append((2, min(FLOOR_STEPS), FLOOR_TIGHT_TOLERANCE))
    rows = []
    for order, h, tol in cases:
        ch = dict(changes, trials=min(trials, 10), interpolation=order, step=h)
        if tol is not None:
            ch["tolerance"] = tol
        problem = paper_experiment("d-type", **ch).resolve()
        instance = None if instances is None else instances.of(problem)
        res = run_experiment(problem, instance=instance)
        m = res.summary.get("final_max_abs", [None] * 4)
        ver = (verify_feedforward(problem, res.records[-1].u_ff, VERIFY_TOLERANCE, instance)
               if res.records else [None] * 4)
        rows.append({"interpolation": INTERPOLATION_NAMES[order], "h": h,
                     "tolerance": problem.experiment.tolerance, "trials": res.run.completed,
                     "in_run": m, "verified": ver, "stopped": res.run.stopped})
        print(f"[interpolation {order}, h {h:g}] {res.run.completed} trials, last max|E1..E4| "
              + " ".join(f"{v:.2e}" for v in m), file=stream, flush=True)
    return rows


def reproduce(out="out/reproduce", trials: int = 20, horizon: float = 3.0, step: float = 1e-3,
              keys=None, tolerance: float | None = None, verify: bool = True,
              extras: bool = False, stream=sys.stdout) -> Reproduction:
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
        Also run the Step 1-3 algorithm as written, the single-motor case
        (loop in the master and in the FMU) and the interpolation study.
    stream : file
        Where progress goes.

    Returns
    -------
    Reproduction
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    keys = list(keys or PAPER_SCENARIOS)
    for k in keys:
        if k not in PAPER_SCENARIOS:
            raise ConfigurationError(f"unknown paper scenario {k!r}; known: "
                                     f"{', '.join(PAPER_SCENARIOS)}")
    changes = dict(trials=trials, horizon=horizon, step=step)
    if tolerance is not None:
        changes["tolerance"] = tolerance
    rep = Reproduction()
    doc_sections = []
    pool = FigurePool()
    with contextlib.ExitStack() as instances:
        _run_all(rep, doc_sections, pool, _Instances(instances), out, keys, changes, extras,
                 verify, stream)
    loops = single_motor_loops({k: rep.results[k] for k in ("single-motor", "single-motor-hold",
                                                             "single-motor-fmu")
                                if k in rep.results})
    rep.summary = {
        "paper_trials": sum(rep.results[k].run.completed for k in keys),
        "paper_step_loop_s": sum(rep.results[k].run.step_time for k in keys),
        "timings": rep.timings, "verified_max_abs": rep.verified,
        "scenarios": {k: r.summary for k, r in rep.results.items()},
        "stopped": {k: r.run.stopped for k, r in rep.results.items() if r.run.stopped}}
    if loops:
        rep.summary["single_motor_loops"] = loops
    (out / "summary.json").write_text(json.dumps(rep.summary, indent=2))
    _document(rep, keys, loops, doc_sections, trials).write(out)
    print(f"wrote {out / 'report.html'} and {out / 'report.md'}", file=stream, flush=True)
    return rep


class _Instances:
    """One FMU instance per FMU file for all the runs of a report, closed with ``stack``.

    Each run resets the instance it is given (FMI 2.0 reset: the state of a fresh one), so
    the scenarios and their verifications share one instance instead of extracting and
    loading the FMU again for each.
    """

    def __init__(self, stack: contextlib.ExitStack):
        self._stack = stack
        self._open: dict[str, object] = {}

    def of(self, problem):
        """The instance of ``problem``'s FMU."""
        key = str(problem.fmu_path)
        if key not in self._open:
            self._open[key] = self._stack.enter_context(
                contextlib.closing(open_cosimulation(problem.fmu_path)))
        return self._open[key]


def _run_all(rep: Reproduction, doc_sections: list, pool: FigurePool, instances: _Instances,
             out: Path, keys, changes, extras, verify, stream) -> None:
    """Run, verify and draw each scenario, then the interpolation study (``extras``)."""
    for key, (title, exp) in _experiments(keys, changes, extras).items():
        print(f"== {title}", file=stream, flush=True)
        problem = exp.resolve()
        t0 = time.perf_counter()
        res = run_experiment(problem, progress=trial_printer(key, exp.trials, stream),
                             instance=instances.of(problem))
        rep.results[key], rep.titles[key] = res, title
        rep.timings[key] = {"trials": res.run.completed, "wall_s": time.perf_counter() - t0,
                            "step_loop_s": res.run.step_time}
        if res.run.stopped:
            print(f"[{key}] stopped: {res.run.stopped}", file=stream, flush=True)
        if verify and res.records and problem.hardware is None:   # noise: nothing to verify
            rep.verified[key] = verify_feedforward(problem, res.records[-1].u_ff,
                                                   VERIFY_TOLERANCE, instances.of(problem))
        figs = scenario_figures(res, out, key, title, PAPER_FIGURES.get(key),
                                rep.verified.get(key), PAPER_TABLE2.get(key), VERIFY_TOLERANCE,
                                pool)
        doc_sections.append((title, _section_text(res, rep.verified.get(key)), figs))
        (out / f"{key}_metrics.json").write_text(json.dumps(
            {"config": exp.to_dict(), **res.to_json()}, indent=2))
    if extras:
        rep.interpolation = _interpolation_study(changes, trials=changes["trials"],
                                                 stream=stream, instances=instances)


def _paper_loop_numbers(res: ExperimentResult) -> tuple[float, float]:
    """Fastest pole (rad/s, at the largest gain weight) and critical sampling step (s)."""
    p = res.problem
    # the analytic Jacobian, not a python-control model: no control (and matplotlib) import
    A, B = jacobian(p.design, actuation=p.actuation)
    K = p.actuation.restrict(p.feedback.K) * max(1.0, float(np.exp(p.feedback.rate * p.horizon)))
    poles = np.linalg.eigvals(A - B @ K)
    return float(np.min(poles.real)), critical_step(SimpleNamespace(A=A, B=B), p.feedback,
                                                    p.horizon, p.actuation)


def _idealisation(rep: Reproduction, keys) -> str:
    """The paper loops' fastest poles and critical steps, grouped where they print alike."""
    groups: dict[tuple[str, str], list[str]] = {}
    for key in keys:
        res = rep.results[key]
        pole, h_crit = _paper_loop_numbers(res)
        at = " at t = T" if res.problem.feedback.rate else ""
        groups.setdefault((f"{fmt(pole)} rad/s{at}", f"{fmt(h_crit * 1e6)} µs"), []).append(key)
    return "; ".join(f"{', '.join(k)}: fastest pole {pole}, critical step {h}"
                     for (pole, h), k in groups.items())


def _document(rep: Reproduction, keys, loops, sections, trials) -> Document:
    doc = Document("ILC of the inertia wheel inverted pendulum: reproduction of the paper's "
                   "scenarios")
    doc.paragraph(
        "Iterative learning control of the inertia wheel inverted pendulum, the paper's "
        "three closed-loop laws run as a C-source FMI 2.0 FMU stepped by fmpy (ILC master "
        "in Python). Fully actuated reading (the paper's): tau_pivot and tau_motor are both "
        "actuated by the 2x2 gains. The paper's current-cycle loops, sampled at the "
        "communication step, would need a step below the critical step of "
        "`ilc.analysis.sampled` (" + _idealisation(rep, keys) + "), so they run "
        "continuously inside the ClosedLoop FMU. That is an idealisation: those poles mean "
        "torque actuation within microseconds and without delay, which no motor drive has; "
        "every result below for these laws holds for that ideal loop. The input stored for "
        "the next trial is the applied torque the FMU reports (eq. 8 at the nodes), sent "
        "back as a quadratic input polynomial per step (fmi2SetRealInputDerivatives, "
        "orders 1-2); between the nodes the FMU applies that interpolant, which sets the "
        "error floor.")
    doc.paragraph(f"{rep.summary['paper_trials']} trials of the paper scenarios took "
                  f"{rep.summary['paper_step_loop_s']:.2f} s in the stepping loops.")
    _tables(doc, rep, keys, trials)
    if loops:
        _loop_tables(doc, loops)
    if rep.interpolation:
        doc.table(["interpolation", "h (s)", "FMU tolerance", "trials",
                   *[f"{n} in run" for n in ERROR_NAMES], "max verified", "stopped"],
                  [[r["interpolation"], r["h"], r["tolerance"], r["trials"], *r["in_run"],
                    max(v for v in r["verified"] if v is not None), r["stopped"] or "-"]
                   for r in rep.interpolation],
                  "What limits the achievable error: the stored torque's interpolation between "
                  "nodes (input polynomial order sent per step) and the step h, d-type, last "
                  f"trial; verified: re-simulated at tolerance {VERIFY_TOLERANCE:g}")
    for title, text, figs in sections:
        doc.heading(title)
        doc.paragraph(text)
        for name, caption in figs:
            doc.figure(name, caption)
    doc.heading("Notes")
    doc.bullets(_notes(rep))
    return doc


def _tables(doc: Document, rep: Reproduction, keys, trials):
    rows = []
    for key in keys:
        res = rep.results[key]
        if not res.metrics:
            continue
        first, last = res.metrics[0].max_abs_error, res.metrics[-1].max_abs_error
        ver = rep.verified.get(key, [None] * 4)
        rows += [[key, name, PAPER_TABLE2[key][j], first[j], last[j], ver[j]]
                 for j, name in enumerate(ERROR_NAMES)]
    doc.table(["scenario", "error", "paper", "trial 1", f"trial {trials}",
               f"verified {VERIFY_TOLERANCE:g}"],
              rows, "Table 2: max |error| of the paper (rad, rad/s) beside this run's first "
              "and last trial, and the last feedforward re-simulated at tolerance "
              f"{VERIFY_TOLERANCE:g}")
    e0 = rep.results[keys[0]].experiment
    def verified(key, res, velocity):
        errors = rep.verified.get(key)
        if errors is None:
            return None
        return max(errors[c] for c in res.problem.error_channels if (c >= 2) == velocity)

    doc.table(["scenario", "trials", "max position (verified)", "max velocity (verified)",
               "max position (in run)", "max velocity (in run)", "pos < thr at",
               "vel < thr at", "target met (in run)"],
              [[k, r.run.completed, verified(k, r, False), verified(k, r, True),
                r.summary.get("max_position"), r.summary.get("max_velocity"),
                r.summary.get("first_position_below"), r.summary.get("first_velocity_below"),
                bool(r.summary.get("reached"))] for k, r in rep.results.items()],
              f"Convergence of the last trial (first trial below {e0.threshold:g}; target "
              f"{e0.target[0]:g} rad and {e0.target[1]:g} rad/s). Verified: its feedforward "
              f"re-simulated at FMU tolerance {VERIFY_TOLERANCE:g}, the result; in run: at the "
              f"runs' tolerance {e0.tolerance:g}, where a velocity error as small as "
              f"{fmt(_smallest_velocity_error(rep), 2)} is the update's fixed point on the "
              f"integrator's own node values, not a physical error")
    doc.table(["scenario", "trials", "stepping loop", "wall"],
              [[k, v["trials"], v["step_loop_s"], v["wall_s"]] for k, v in rep.timings.items()],
              "Timings (s)")


def _smallest_velocity_error(rep: Reproduction) -> float | None:
    """The smallest in-run max |velocity error| of a last trial (the update's fixed point)."""
    values = [r.metrics[-1].max_abs_error[c] for r in rep.results.values() if r.metrics
              for c in r.problem.error_channels if c >= 2]
    return min(values) if values else None


def _loop_tables(doc: Document, loops: dict):
    doc.table(["scenario", "loop", "q", "r", "Kp21", "Kd21", "poles design", "poles FMU model"],
              [[k, v["loop"], ", ".join(f"{w:g}" for w in v["q"]), v["r"], fmt(v["Kp21"], 5),
                fmt(v["Kd21"], 4), fmt_poles(v["poles_design"]),
                fmt_poles(v["poles_fmu_model"])] for k, v in loops.items()],
              "Single-motor stabiliser, LQR on [theta1, omega1] of the design model (weights q "
              "on the states, r on the torque): tau_motor = Kp21 e1 + Kd21 e3; closed-loop "
              "pendulum poles (rad/s; the held loop's as log(z)/h) on the design model and on "
              "the FMU's mismatched one")
    keys = list(loops)
    n_rows = max(len(v["max_error1"]) for v in loops.values())

    def at(values, i):
        return values[i] if i < len(values) else None

    doc.table(["trial"] + [f"{k} {e}" for e in ("Error 1", "Error 3") for k in keys],
              [[i + 1, *[at(loops[k][f], i) for f in ("max_error1", "max_error3")
                         for k in keys]] for i in range(n_rows)],
              "Single motor, 10 % inertia mismatch: max |Error 1| (rad) and |Error 3| (rad/s) "
              "per trial, dlqr loop sampled in the master vs continuous LQR in the ClosedLoop "
              "FMU")


def _table2_factors(rep: Reproduction, channels) -> tuple[float, float] | None:
    """Smallest and largest factor between Table 2 and this run's first trial (either way)."""
    factors = []
    for key, res in rep.results.items():
        if key in PAPER_TABLE2 and res.metrics:
            first = res.metrics[0].max_abs_error
            factors += [max(PAPER_TABLE2[key][j] / first[j], first[j] / PAPER_TABLE2[key][j])
                        for j in channels if first[j] > 0]
    return (min(factors), max(factors)) if factors else None


def _notes(rep: Reproduction) -> list[str]:
    paper = PAPER_TABLE2
    best = max(paper, key=lambda k: paper[k][0])
    pendulum, wheel = _table2_factors(rep, (0, 2)), _table2_factors(rep, (1, 3))
    notes = []
    if pendulum and wheel:
        notes.append(
            f"Table 2 against this run's first trial (feedback only): the pendulum errors "
            f"(Errors 1, 3) differ by a factor {fmt(pendulum[0], 2)} to {fmt(pendulum[1], 2)}, "
            f"the wheel errors (Errors 2, 4) by {fmt(wheel[0], 2)} to {fmt(wheel[1], 2)}. The "
            f"paper's pendulum values are consistent with a feedback-only trial (or with the "
            f"paper's Step 1-3 as written, 'ilc reproduce --extras'), not with a converged "
            f"one; its wheel values match neither.")
    notes += [
        f"The paper's text calls the exponential-gain law the best, although its Error 1 "
        f"({fmt(paper['exp-d-type'][0])}) is the largest Error 1 of Table 2 ({best}).",
        "Eq. 15's second line misses a 1/I factor; the FMU uses the corrected equation "
        "derived from the Lagrangian eq. 14.",
    ]
    if rep.interpolation:
        notes += _floor_notes(rep.interpolation)
    else:
        notes.append("Limit of the achievable error: between nodes the FMU sees the stored "
                     "torque as the input polynomial; 'ilc reproduce --extras' measures the "
                     "floor of each interpolation order and step.")
    hold = rep.results.get("single-motor-hold")
    if hold is not None and hold.metrics:
        notes.append(_hold_note(hold, rep.results.get("single-motor")))
    return notes


def _floor_notes(rows: list[dict]) -> list[str]:
    """What the interpolation study shows: the floor per order, and how it scales with h."""
    base_tol = rows[0]["tolerance"]
    at_step = [r for r in rows if r["h"] == rows[0]["h"] and r["tolerance"] == base_tol]
    floors = {r["interpolation"]: max(r["in_run"]) for r in at_step}
    notes = [
        "Limit of the achievable error: between nodes the FMU sees the stored torque as the "
        "input polynomial. Measured above (d-type, largest error of the last trial at h = "
        f"{fmt(rows[0]['h'])} s): " + ", ".join(f"{k} {fmt(v)}" for k, v in floors.items())
        + ". The FMU accepts input derivatives up to order 2 (MAX_INPUT_DERIVATIVE_ORDER), "
        "so a cubic is not available to test."]
    quad = sorted((r for r in rows if r["interpolation"] == "quadratic"
                   and r["tolerance"] == base_tol), key=lambda r: -r["h"])
    tight = [r for r in rows if r["tolerance"] != base_tol]
    if len(quad) < 2:
        return notes
    steps = ", ".join(fmt(r["h"] * 1e3) for r in quad)
    factors = {j: [a["in_run"][j] / b["in_run"][j] for a, b in zip(quad, quad[1:], strict=False)]
               for j in (0, 1)}
    ratio = quad[0]["h"] / quad[1]["h"]
    text = (f"The quadratic floor does not scale as h^3 (a factor {fmt(ratio ** 3, 2)} per "
            f"step ratio {fmt(ratio, 2)}): at h = {steps} ms the last trial's max |Error 1| is "
            + ", ".join(fmt(r["in_run"][0]) for r in quad) + " rad and max |Error 2| "
            + ", ".join(fmt(r["in_run"][1]) for r in quad) + " rad, falling by "
            + ", ".join(fmt(f, 2) for f in factors[0]) + " (Error 1) and "
            + ", ".join(fmt(f, 2) for f in factors[1]) + " (Error 2) from step to step.")
    if tight:
        t = tight[0]
        same = next(r for r in quad if r["h"] == t["h"])
        change = max(t["in_run"][:2]) / max(same["in_run"][:2])
        text += (f" At h = {fmt(t['h'] * 1e3)} ms the FMU tolerance {fmt(t['tolerance'])} "
                 f"instead of {fmt(base_tol)} changes the largest position error by a factor "
                 f"{fmt(change, 2)}: the position floor is not the integrator's. A plausible "
                 "cause, not measured apart: the quadratic interpolates the stored *applied* "
                 "torque, which contains the stiff feedback's reaction to the previous trial's "
                 "inter-node error, a signal that is not smooth on the scale of h; h^3 holds "
                 "only for a smooth signal.")
    notes.append(text)
    return notes


def _hold_note(hold: ExperimentResult, quadratic: ExperimentResult | None) -> str:
    """The single-motor dlqr loop: what the result needs from the inter-sample feedforward."""
    e1 = [m.max_abs_error[0] for m in hold.metrics]
    best = int(np.argmin(e1))
    sent = (f" (here {_interpolation_phrase(quadratic.experiment.interpolation)})"
            if quadratic is not None else "")
    text = ("The single-motor dlqr loop \"sampled in the master\" is a digital controller "
            "only in its feedback: its result needs the stored torque sent as a polynomial "
            f"between samples{sent}")
    if quadratic is not None and quadratic.metrics:
        text += (f", which reaches max |Error 1| {fmt(quadratic.metrics[-1].max_abs_error[0])} "
                 f"rad at trial {quadratic.metrics[-1].trial}")
    text += (f". With the torque held over each step (what a digital controller's output "
             f"does), max |Error 1| falls to {fmt(e1[best])} rad at trial "
             f"{hold.metrics[best].trial}, then grows: {fmt(e1[-1])} rad at trial "
             f"{hold.metrics[-1].trial}")
    if hold.run.stopped:
        text += f"; the run was stopped: {hold.run.stopped}"
    return text + "."


def _pole_pairs(poles) -> list[list[float]]:
    """Poles as JSON-ready ``[real, imag]`` pairs, sorted by real part."""
    return [[float(p.real), float(p.imag)] for p in sorted(np.asarray(poles, complex),
                                                           key=lambda p: (p.real, p.imag))]


def single_motor_loops(results: dict) -> dict:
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
    out = {}
    for key, res in results.items():
        p = res.problem
        gain = p.feedback
        step = p.step if p.placement == "master" else None
        e = [m.max_abs_error for m in res.metrics]
        out[key] = {
            "loop": ("dlqr, sampled in the master" if step else
                     "continuous lqr, inside the ClosedLoop FMU"),
            "Kp21": float(gain.K[1, 0]), "Kd21": float(gain.K[1, 2]),
            "q": list(map(float, p.law.lqr_q)), "r": float(p.law.lqr_r),
            "poles_design": _pole_pairs(single_motor_poles(p.design, gain, step)),
            "poles_fmu_model": _pole_pairs(single_motor_poles(p.fmu_parameters, gain, step)),
            "max_error1": [v[0] for v in e], "max_error3": [v[2] for v in e],
            "first_below": res.summary.get("first_position_below")}
    return out
