"""The linear convergence analysis report of ``ilc analyze``: rendering only.

:func:`write_report` turns an :class:`~ilc.reports.analysis_study.AnalysisResult`
(computed by :func:`ilc.reports.analysis_study.analyze`) into a
:class:`~ilc.reports.render.Document` of six sections, written as
``report.md`` and ``report.html`` with the PNG figures, and ``analysis.json``.
Every number in the report, tables and prose, is formatted from the result.
"""

from __future__ import annotations

import json
import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..experiment.config import Experiment
from ..plant.vocabulary import STATE_NAMES, Actuation
from .analysis_study import FLOOR_DROP, AnalysisResult, LawEntry, Linearization, compute
from .hardware_study import FLOOR_TRIALS, HardwareStudy
from .render import Document, fmt, fmt_poles, log_axis, new_figure, save_figure

__all__ = ["analyze", "write_report", "FIGURES", "HARDWARE_FIGURES"]

#: the figures of the report: key -> file name
FIGURES = {"frequency": "frequency_condition.png", "sampled": "sampled_loop.png",
           "runs": "error_vs_trial.png"}
#: the hardware section's figures (with the default set): key -> file name
HARDWARE_FIGURES = {"hardware_floor": "hardware_floor.png",
                    "hardware_trade_off": "hardware_trade_off.png"}
# a trial loop whose largest pole real part is below this is "marginal", not unstable
MARGINAL_POLE = 1e-2


def analyze(experiments: list[Experiment] | None = None, out="out/analyze", run: bool = True,
            trials: int | None = None, horizon: float | None = None,
            step: float | None = None, progress: Callable[[str], None] | None = None,
            fmu=None, hardware: str = "basic") -> AnalysisResult:
    """Compute the analysis (:func:`~ilc.reports.analysis_study.compute`) and write the report.

    Parameters
    ----------
    experiments : list of Experiment, optional
        Default: :func:`~ilc.reports.analysis_study.default_experiments` and the
        paper's gains on the motor alone (conditions only).
    out : str or Path
        Folder of ``report.md``, ``report.html``, the figures and ``analysis.json``.
    run : bool
        Run the experiments through the master (section 6).
    trials, horizon, step : int, float, float, optional
        Overrides for the experiments.
    progress : callable(str), optional
        Progress messages.
    fmu : str or Path, optional
        Plant FMU for the linearisation (default: the built one).
    hardware : {"basic", "full", "none"}
        The hardware section (section 7) with the default set:
        :data:`ilc.reports.analysis_study.HARDWARE_MODES`.

    Returns
    -------
    AnalysisResult
    """
    result = compute(experiments, run=run, trials=trials, horizon=horizon, step=step,
                     progress=progress, fmu=fmu, hardware=hardware)
    write_report(result, out)
    return result


def write_report(result: AnalysisResult, out) -> Path:
    """Write ``report.md``, ``report.html``, the figures and ``analysis.json`` into ``out``.

    Parameters
    ----------
    result : AnalysisResult
    out : str or Path
        Output folder (created).

    Returns
    -------
    Path
        ``report.md``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = _figures(result, out)
    laws = [e for e in result.laws if e.conditions is not None]
    doc = Document("Linear convergence analysis of the ILC laws")
    doc.paragraph("Inertia wheel inverted pendulum, linearised at the upright. All numbers are "
                  "computed by `ilc analyze` (python-control on the plant FMU); nothing is "
                  "typed in.")
    _linearisation(doc, result)
    _continuous(doc, laws)
    _two_outputs(doc, laws)
    _trial_loops(doc, laws)
    _sampled(doc, laws, figures)
    _lifted(doc, laws)
    _frequency(doc, laws, figures)
    _implemented(doc, result.laws)
    _norm_optimal(doc, result.laws)
    _scale(doc, result.timings)
    _predictions(doc, result.laws, figures)
    if result.hardware is not None:
        _hardware(doc, result.hardware, figures)
    md, _ = doc.write(out)
    (out / "analysis.json").write_text(json.dumps(result.to_json(), indent=1))
    return md


# ------------------------------------------------------------------ helpers
def _verdict(value, limit: float = 1.0) -> str:
    if value is None or not np.isfinite(value):
        return "n/a"
    return "holds" if value < limit else "fails"


def _span(values, digits: int = 2) -> str:
    """``a`` if the values print alike, else ``a to b`` (smallest to largest)."""
    lo, hi = fmt(min(values), digits), fmt(max(values), digits)
    return lo if lo == hi else f"{lo} to {hi}"


def _keys(entries) -> str:
    return ", ".join(e.key for e in entries)


def _matrix(M) -> str:
    return "\n".join("    " + "  ".join(fmt(float(v), 6).rjust(12) for v in row) for row in M)


def _worst_pole(entry: LawEntry) -> float:
    return max(z.real for z in entry.conditions.loop_poles)


# ---------------------------------------------------------------- section 1
def _linearisation(doc: Document, result: AnalysisResult) -> None:
    lin = result.linearization
    doc.heading("1. Linearisation")
    doc.paragraph("Table 1 (read from the FMU's model description): " +
                  ", ".join(f"{k} = {fmt(v, 6)}" for k, v in result.parameters.items()) + ".")
    doc.table(["reading", "inputs", "poles (rad/s)", "ctrb rank", "ctrb (theta1, omega1)",
               "obsv C=I", "obsv velocities", "obsv positions",
               "control.linearize vs analytic", "directional vs analytic"],
              [_linearisation_row(r) for r in lin.values()])
    n = len(STATE_NAMES)
    observed = _span([r.ranks["obsv_velocities"] for r in lin.values()])
    doc.paragraph("The two Jacobian columns are the largest relative entry difference of A and "
                  "B: the FMU's model-exchange derivatives through a `control.nlsys` and "
                  "`control.linearize`, and the FMU's `fmi2GetDirectionalDerivative`, each "
                  "against the analytic Jacobian of eq. 15. theta2 is cyclic, so velocity "
                  f"outputs observe only {observed} of the {n} states.")
    for act, r in lin.items():
        doc.paragraph(f"Reading `{act.value}` (states {', '.join(STATE_NAMES)}; "
                      "C = I, D = 0):")
        doc.code("A =\n" + _matrix(r.A) + "\nB =\n" + _matrix(r.B))


def _linearisation_row(r: Linearization) -> list[str]:
    rk, n = r.ranks, r.A.shape[0]
    return [r.actuation.value, ", ".join(r.inputs), ", ".join(fmt(p, 4) for p in r.poles),
            f"{rk['ctrb']}/{n}", f"{rk['ctrb_pendulum']}/2", f"{rk['obsv_states']}/{n}",
            f"{rk['obsv_velocities']}/{n}", f"{rk['obsv_positions']}/{n}",
            fmt(max(r.err_linearize.values()), 4), fmt(max(r.err_directional.values()), 4)]


# ---------------------------------------------------------------- section 2
def _continuous(doc: Document, laws: list[LawEntry]) -> None:
    doc.heading("2. Continuous-time conditions (Arimoto)")
    doc.paragraph("D-type learning on the position error learns from its derivative, the "
                  "velocity error, so the learned output is z = C_z x with C_z = [Kd^-1 Kp, I] "
                  "(the velocities for D-type): relative degree one with CB the "
                  "input-to-acceleration matrix. With Kd in N m s/rad, CB Kd is a rate (1/s): "
                  "the continuous conditions compare it with 1 as the textbook writes them; "
                  "section 3 gives the sampled, dimensionless form. The exponential gain is "
                  "evaluated over t in [0, T].")
    doc.paragraph("These are the paper's conditions as written, and they decide nothing "
                  "here: for previous-cycle laws the comparison of the rate CB G (1/s) with 1 "
                  "flips with the time unit (seconds against milliseconds), and for "
                  "current-cycle laws ||(I + CB G)^-1|| < 1 holds for any positive-definite "
                  "gain. The paper's \"D-type\" law on the positions is a P-type law on the "
                  "velocities. The verdicts belong to the sampled and lifted forms of "
                  "section 3.")
    rows = []
    for e in laws:
        c = e.conditions
        ct = c.continuous
        val = ct["max_current"] if c.kind == "current" else ct["max_previous"]
        meaning = ("holds for any positive-definite gain" if c.kind == "current" else
                   f"{_verdict(val)} in seconds (unit-dependent)")
        rows.append([e.key, c.actuation.value, c.kind,
                     ", ".join(fmt(v, 4) for v in c.rate_eigs), fmt(ct["max_previous"], 4),
                     fmt(ct["max_current"], 4), f"{c.kind}: {meaning}"])
    doc.table(["law", "reading", "kind", "eig(CB G) (1/s)", "max_t ||I - CB G||",
               "max_t ||(I + CB G)^-1||", "the paper's condition (no verdict)"], rows)


def _two_outputs(doc: Document, laws: list[LawEntry]) -> None:
    motor = [e for e in laws if e.conditions.two_outputs is not None]
    if not motor:
        return
    doc.paragraph("**One input, two outputs (motor only).** With both velocity errors as the "
                  "learned output, CB is 2x1 and any gain G is 1x2, so CB G has rank one and "
                  "I - CB G, (I + CB G)^-1 keep an eigenvalue 1: the output-side conditions can "
                  "never hold, whatever the gains. What they can promise is the input side, "
                  "|1 - G CB| < 1 or |(1 + G CB)^-1| < 1: the one learned combination (the "
                  "signal z above) converges. The other output is not controlled by the "
                  "condition; it goes wherever the pendulum dynamics take it. The two "
                  "references cannot be tracked together anyway: with tau_pivot = 0, eq. 15 "
                  "gives (I + i2) theta1'' + i2 theta2'' = mgl sin(theta1) whatever tau_motor "
                  "is.")
    rows = []
    for e in motor:
        t = e.conditions.two_outputs
        rows.append([e.key, fmt(t["max_previous_rho"], 4), fmt(t["max_current_rho"], 4),
                     fmt(t["max_input_previous"], 4), fmt(t["max_input_current"], 4)])
    doc.table(["law", "rho(I - CB G) (2 outputs)", "rho((I + CB G)^-1) (2 outputs)",
               "|1 - G CB|", "|(1 + G CB)^-1|"], rows)


def _loop_verdict(worst: float, horizon: float) -> str:
    if worst < 0:
        return "stable"
    if worst == 0:
        return "marginal (a pole at 0: the free wheel angle)"
    if worst < MARGINAL_POLE:
        return (f"unstable, slowly (pole +{fmt(worst)} 1/s: a factor "
                f"{fmt(float(np.exp(worst * horizon)), 4)} over the {fmt(horizon)} s trial)")
    return "UNSTABLE"


def _trial_loops(doc: Document, laws: list[LawEntry]) -> None:
    loops = [e for e in laws if e.conditions.loop_poles is not None]
    if not loops:
        return
    doc.paragraph("The loop that runs during each trial (the law's current-cycle feedback, or "
                  "the stabiliser of a previous-cycle law), continuous, at the largest gain "
                  "weight:")
    doc.table(["law", "reading", "closed-loop poles (1/s)", "trial loop"],
              [[e.key, e.conditions.actuation.value, fmt_poles(e.conditions.loop_poles, 4),
                _loop_verdict(_worst_pole(e), float(e.conditions.continuous_curve[0][-1]))]
               for e in loops])
    unstable = [e for e in loops if _worst_pole(e) >= MARGINAL_POLE]
    if not unstable:
        return
    text = (f"The trial loops of {_keys(unstable)} leave the pendulum pole at "
            f"{_span([_worst_pole(e) for e in unstable])} rad/s: those loops cannot run")
    stabilised = [e for e in loops if _worst_pole(e) < MARGINAL_POLE
                  and e.experiment is not None and e.conditions.actuation is Actuation.MOTOR]
    if stabilised:
        text += (f"; the single-motor configurations ({_keys(stabilised)}) add a stabiliser "
                 f"(feedback "
                 f"{', '.join(sorted({e.experiment['law']['feedback'] for e in stabilised}))})")
    doc.paragraph(text + ".")


# ---------------------------------------------------------------- section 3
def _sampled(doc: Document, laws: list[LawEntry], figures: dict[str, str]) -> None:
    doc.heading("3. Sampled data and the lifted system")
    sampled = [e for e in laws if e.conditions.sampled is not None]
    if sampled:
        doc.paragraph("The current-cycle loop sampled at the communication step h and held "
                      "(`placement = \"master\"`): spectral radius of A_d - B_d K, the largest "
                      "step at which sampling keeps the continuous loop's stability, and the "
                      "largest scale of the gain a digital loop at h can have (gain rows on "
                      "[e1, e2, e3, e4]).")
        _digital(doc, sampled)
        rows = []
        for e in sampled:
            s = e.conditions.sampled
            rows.append([e.key, e.conditions.actuation.value, fmt(s.h, 4), fmt(s.rho, 4),
                         fmt(s.critical_step, 4), fmt(s.gain_scale, 4),
                         "; ".join(" ".join(fmt(v, 3) for v in row) for row in s.gain_limit),
                         ", ".join(fmt(v, 3) for v in s.single_channel_Kd_limit)])
        doc.table(["law", "reading", "h (s)", "rho at h", "critical step (s)",
                   "max gain scale at h", "largest digital gain at h (scaled as a whole)",
                   "Kd limit per velocity loop, 2/(h CB_jj)"], rows)
        _too_fast(doc, sampled)
    if "sampled" in figures:
        doc.figure(figures["sampled"], "Spectral radius of the trial loop sampled and held at "
                   "h against the scale of its gain; the outlined markers at scale 1 are the "
                   "laws' own gains; coinciding curves share one line and legend entry")


def _digital(doc: Document, sampled: list[LawEntry]) -> None:
    """What the master's sampled loop is and is not: the feedforward between samples."""
    master = [e for e in sampled if e.experiment is not None
              and e.experiment.get("placement") == "master"]
    if not master:
        return
    orders = sorted({int(e.experiment.get("interpolation", 0)) for e in master})
    if orders == [0]:
        return
    names = ("a hold", "a linear polynomial", "a quadratic polynomial")
    doc.paragraph(
        f"The loops run sampled in the master ({_keys(master)}) are digital controllers only "
        "in their feedback, which is held over each step: the stored feedforward is sent "
        f"as {', '.join(names[o] for o in orders)} between the samples "
        "(`interpolation` of the experiment), which no zero-order-hold output does"
        + ("; with the feedforward held too, the single-motor dlqr loop's error first falls "
           "and then grows over the trials (`ilc reproduce --extras` measures it), so its "
           "results in section 6 hold for the interpolated feedforward only"
           if any(e.conditions.actuation is Actuation.MOTOR for e in master) else "") + ".")


def _too_fast(doc: Document, sampled: list[LawEntry]) -> None:
    """The loops whose critical step is below the communication step, in numbers."""
    fast = [e for e in sampled if e.conditions.sampled.critical_step < e.conditions.sampled.h]
    if not fast:
        return
    rate = max(max(e.conditions.rate_eigs) for e in fast)
    h = fast[0].conditions.sampled.h
    doc.paragraph(
        f"With the gains of {_keys(fast)} the wheel's velocity loop has the rate CB22 Kd (up "
        f"to {fmt(rate, 2)} 1/s, the largest eig(CB G) of section 2): one hold of "
        f"h = {_span([e.conditions.sampled.h for e in fast], 3)} s multiplies its error by "
        f"about 1 - h CB22 Kd = {fmt(1.0 - h * rate, 3)}, and the sampled loop's spectral "
        f"radius is {_span([e.conditions.sampled.rho for e in fast], 3)}. Those gains need the "
        "continuous feedback inside the ClosedLoop FMU (`placement = \"fmu\"`, critical step "
        f"{_span([e.conditions.sampled.critical_step for e in fast])} s); a digital loop at h "
        "keeps the wheel gain below 2/(h CB22) (last column) and, scaled as a whole, those "
        "gains below the listed scale.")
    poles: dict[str, list[str]] = {}
    for e in fast:
        if e.conditions.loop_poles:
            value = fmt(min(z.real for z in e.conditions.loop_poles))
            poles.setdefault(value, []).append(e.key)
    if poles:
        doc.paragraph(
            "That continuous loop is an idealisation: its fastest pole, at the largest gain "
            "weight, is at " + "; ".join(f"{v} rad/s ({', '.join(k)})" for v, k in poles.items())
            + ", i.e. torque actuation within microseconds and without delay, which no motor "
            "drive has. The results of the paper's laws in this report and in "
            "`ilc reproduce` hold for that ideal loop.")


def _lifted(doc: Document, laws: list[LawEntry]) -> None:
    doc.paragraph("Lifted matrices over the trial (N = T/h steps; P from the zero-order-hold "
                  "model of the learned output z, Markov parameters C A^k B computed from the "
                  "model, P[i, j] = C A^(i-j) B; L = diag(lambda(t_i) S)). rho(I - PL) is exact "
                  "from the diagonal blocks I - CB L_i; the norms are exact finite-horizon "
                  "2-norms (Riccati bisection on the structured realisation, checked against "
                  "dense SVDs). For current-cycle laws P is the open-loop plant (textbook form "
                  "with the one-step lead of eq. 6); for previous-cycle laws it is the "
                  "stabilised loop.")
    rows = []
    for e in laws:
        c = e.conditions
        lf = c.lifted
        appl = lf.norm_current if c.kind == "current" else lf.norm_previous
        verdict = _verdict(appl)
        if c.kind == "current":   # the textbook form is an implicit update on the open loop
            verdict += " (idealised: not the map the master runs, see below)"
        rows.append([e.key, c.actuation.value, c.kind, fmt(lf.norm_P, 4),
                     fmt(lf.rho_previous, 4), fmt(lf.norm_previous, 4),
                     fmt(lf.rho_current, 4), fmt(lf.norm_current, 4),
                     "yes" if lf.stable_model else "no", verdict])
    doc.table(["law", "reading", "kind", "||P||", "rho(I-PL)", "||I-PL||", "rho((I+PL)^-1)",
               "||(I+PL)^-1||", "P stable", "textbook condition for the kind"], rows)


def _frequency(doc: Document, laws: list[LawEntry], figures: dict[str, str]) -> None:
    doc.paragraph("Frequency-domain sufficient condition sup_w s_max(Q (I - e^{jw s} L "
                  "P(e^{jw}))) for the per-trial map the master runs: P(z) = C_z (zI - Phi)^-1 "
                  "Bt(z) with Phi the step map of the loop closed during the trial (in the FMU "
                  "or sampled) and Bt(z) the input interpolation polynomial; s = 0 for "
                  "current-cycle laws (the applied torque is stored at the same node), "
                  "s = shift for previous-cycle laws; Q the Q-filter. Frozen gain weight at "
                  "t = 0 and t = T. It certifies only for a stable Phi, and only for long "
                  "trials: frequencies below the trial's resolution 2 pi / T "
                  f"({fmt(_resolution(laws), 3)} rad/s) are not resolved by one trial, and "
                  "the finite-horizon edges (the first node, the end of the trial) are not in "
                  "it, which is why it can hold where the implemented map's 2-norm (below) "
                  "exceeds 1; it is also on the learned signal z, not the four-channel error.")
    rows = [[e.key, e.conditions.actuation.value, fc.at, fmt(fc.sup, 4),
             "yes" if fc.stable else "no",
             _verdict(fc.sup) if fc.stable else "not a certificate"]
            for e in laws for fc in e.conditions.frequency]
    doc.table(["law", "reading", "gain at", "sup", "P stable", "condition"], rows)
    if "frequency" in figures:
        doc.figure(figures["frequency"], "Frequency-domain condition of the per-trial map: "
                   "below 1 it certifies monotone convergence of long trials only for a "
                   "stable trial loop (the others are marked 'not a certificate'); shaded: "
                   "below the trial's resolution 2 pi / T; coinciding curves share one line "
                   "and legend entry")


def _implemented(doc: Document, entries: list[LawEntry]) -> None:
    impl = [e for e in entries if e.implemented is not None]
    if not impl:
        return
    doc.paragraph("The per-trial map as the master runs it (trial model with the experiment's "
                  "input interpolation and feedback placement, "
                  "`ilc.analysis.conditions.iteration_operator`): a Lanczos lower bound on its "
                  "2-norm. Storing the applied torque at the nodes (current-cycle laws) gives a "
                  "map whose own-node error coefficient is 1 with a zero-order hold, so "
                  "||E|| >= 1 and no monotone certificate exists in the 2-norm; convergence "
                  "then rests on the low-frequency contraction shown above. The first node "
                  "is never updated: the initial state is the reference's, so e_k(t_0) = 0 "
                  "in every trial and the implemented map keeps an eigenvalue 1 on that "
                  "coordinate, a fixed mode, not a diverging one.")
    doc.table(["law", "space", "||E|| (lower bound)"],
              [[e.key, e.implemented.space or "-", fmt(e.implemented.norm_lower_bound, 4)]
               for e in impl])


# ------------------------------------------------------------- sections 4-5
def _norm_optimal(doc: Document, entries: list[LawEntry]) -> None:
    doc.heading("4. Norm-optimal ILC")
    doc.paragraph("u_{k+1} = u_k + (G^T Q G + R)^-1 G^T Q e_k on the lifted trial model G (the "
                  "loop as run, here the paper's PD loop in the FMU as a non-learning "
                  "stabiliser), solved each trial by a Riccati recursion (zero-order hold) or "
                  "preconditioned CG (interpolated inputs), optionally with torque limits "
                  "(`ilc.laws.NormOptimal`). On the model ||e||_Q never grows (bound 1) and "
                  "the input converges at rate rho((G^T Q G + R)^-1 R).")
    nos = [e for e in entries if e.norm_optimal is not None]
    if nos:
        doc.bullets(f"{e.key}: {e.law}; predicted input rate "
                    f"{fmt(e.norm_optimal['predicted_input_rate'], 4)}, error bound "
                    f"||e_k+1||_Q <= {fmt(e.norm_optimal['bound_Q_norm'], 4)} ||e_k||_Q."
                    for e in nos)


def _scale(doc: Document, timings: dict[str, float]) -> None:
    doc.heading("5. Scale")
    doc.paragraph("Wall times of this run. The analysis rows use structured operators (no "
                  "N x N matrix formed). Of each law's trials, `FMU step loops` is the time "
                  "inside the master's stepping loops (the FMU simulating), `law updates and "
                  "checks` the rest of the run (the learning law's solves, the divergence "
                  "guard); `predictions on the linear model` is section 6's model run.")
    doc.table(["computation", "wall time (s)"], [[k, f"{v:.3f}"] for k, v in timings.items()])
    doc.paragraph("`python ci/bench_lifted.py` times the paper-horizon norms (N = 3000, 2 "
                  "channels: 6000 x 6000) structured and dense in one run and prints both, "
                  "with memory.")


# ---------------------------------------------------------------- section 6
def _predictions(doc: Document, entries: list[LawEntry], figures: dict[str, str]) -> None:
    doc.heading("6. Predictions against measurements")
    runs = [e for e in entries if e.run is not None]
    if not runs:
        doc.paragraph("Not run (`--no-run`).")
        return
    tol = _span([e.run.off_tolerance * 100 for e in runs], 3)
    doc.paragraph("Each law run through the FMU with the master. Measured: ||e_{k+1}|| / "
                  "||e_k|| in the law's own norm: the 2-norm over the nodes and the "
                  "experiment's error channels, which adds position errors (rad) and velocity "
                  "errors (rad/s) in one sum (the norm the lifted bounds are stated in), "
                  "Q-weighted for the norm-optimal law. The position and velocity norms are "
                  "listed apart, unweighted. Predicted: the one-step prediction of the linear "
                  "trial model applied to the law's own update, e_k - G (u_{k+1} - u_k), and "
                  "the certified bound where one exists. Flags: `off` = measured and "
                  f"predicted differ by more than {tol} %; `bound` = the measured ratio "
                  "exceeds a certified bound below 1; `floor` = a ratio of 1 (within "
                  f"{tol} %) once the error has fallen below {fmt(FLOOR_DROP)} of the first "
                  "trial's: the error has stopped changing at the floor set by the input "
                  "interpolation and the integrator, and a predicted ratio of 1 there "
                  "validates nothing.")
    doc.table(["law", "trials", "||e_k|| positions (rad)", "||e_k|| velocities (rad/s)",
               "||e_k|| law's norm", "||e_k|| model run", "measured ratio",
               "predicted ratio", "||e_pred - e_meas|| / ||e_meas||", "z ratio measured",
               "z ratio predicted", "bound", "implied ||e_inf||", "flag"],
              [row for e in runs for row in _prediction_rows(e)])
    doc.paragraph("`model run`: the law iterated on the linear trial model from the first "
                  "measured trial. `z`: the learned signal of section 2, where the lifted bound "
                  "of a previous-cycle law applies. `implied ||e_inf||`: see below.")
    _off_flags(doc, runs)
    _limit_error(doc, runs)
    stopped = [f"{e.key}: stopped: {e.run.stopped}" for e in runs if e.run.stopped]
    if stopped:
        doc.bullets(stopped)
    if "runs" in figures:
        tols = sorted({float(e.experiment["tolerance"]) for e in runs if e.experiment})
        doc.figure(figures["runs"], "Error norms per trial, positions (rad) and velocities "
                   "(rad/s) on their own axes, unweighted; ratios between trials in the "
                   "laws' own norms, the Q-weighted norm-optimal law on its own axes. All "
                   "measured in the runs (FMU tolerance "
                   f"{', '.join(fmt(t) for t in tols)}): velocity norms down to "
                   f"{fmt(min(min(e.run.velocity_norms) for e in runs), 2)} are the update's "
                   "fixed point on the integrator's node values, not physical errors "
                   "(`ilc reproduce` re-simulates its learned inputs at a tight tolerance)")


def _off_flags(doc: Document, runs: list[LawEntry]) -> None:
    """Why the first steps are flagged: the swing away from the linearisation point."""
    early = [e for e in runs if any("off" in f for f in e.run.flags)]
    if not early:
        return
    last_off = max(max(k for k, f in enumerate(e.run.flags) if "off" in f) for e in early)
    swing = max(e.run.swing for e in early)
    shrink = min(m for e in early for m, f in zip(e.run.measured, e.run.flags, strict=True)
                 if "off" in f)
    doc.paragraph(
        f"The `off` flags ({_keys(early)}; up to step {last_off + 1} -> {last_off + 2}) come "
        "from the linearisation, not from the law: the trial model is the linearisation at "
        f"the upright, while theta1 swings up to {fmt(swing, 3)} rad in these trials "
        f"(measured), where the gravity term's Jacobian is cos(theta1) = "
        f"{fmt(float(np.cos(swing)), 3)} times the upright's. The flagged steps shrink the "
        f"error by factors up to {fmt(1.0 / shrink, 3)} in one trial, so what remains is of "
        "the order of the nonlinear remainder the linear model leaves out; once the error "
        "is small, the prediction is close again.")


def _limit_error(doc: Document, runs: list[LawEntry]) -> None:
    """Why a measured ratio rises past the predicted rate: a nonzero limit error."""
    for e in runs:
        lim = e.run.limit_norms
        rate = (e.norm_optimal or {}).get("predicted_input_rate")
        if not lim or rate is None:
            continue
        tail = [v for v in lim[-5:] if np.isfinite(v)]
        if not tail:
            continue
        last_norm = e.run.norms[-1]
        doc.paragraph(
            f"{e.key}: the measured ratio rises past the predicted rate {fmt(rate, 3)} (to "
            f"{fmt(e.run.measured[-1], 3)} at the last step) because the error converges to "
            "a nonzero limit e_inf: the norm-optimal update with R > 0 does not drive the "
            "error to zero. With e_k = e_inf + d_k, ||d_k+1|| = rate ||d_k|| and the two "
            "orthogonal, each measured ratio implies ||e_inf|| (column `implied ||e_inf||`); "
            f"over the last "
            f"{len(tail)} steps it is {_span(tail, 3)} (Q-weighted), against "
            f"||e_k|| = {fmt(last_norm, 3)} at trial {len(e.run.norms)}: the limit is "
            f"{fmt(100 * tail[-1] / last_norm, 2)} % of the last trial's error, so the "
            "ratio tends to 1.")


def _prediction_rows(e: LawEntry) -> list[list[str]]:
    r = e.run
    n = len(r.measured)
    zm = r.z_measured or [None] * n
    zp = r.z_predicted or [None] * n
    lim = r.limit_norms or [None] * n
    pos = r.position_norms or [None] * (n + 1)
    vel = r.velocity_norms or [None] * (n + 1)
    rows = []
    for k, (m, p, f) in enumerate(zip(r.measured, r.predicted, r.flags, strict=True)):
        rows.append([e.key, f"{k + 1} -> {k + 2}", fmt(pos[k], 4), fmt(vel[k], 4),
                     fmt(r.norms[k], 4),
                     fmt(r.model_norms[k], 4) if k < len(r.model_norms) else "-",
                     fmt(m, 4), fmt(p, 4), fmt(r.prediction_error[k], 4), fmt(zm[k], 4),
                     fmt(zp[k], 4), fmt(r.bound, 4),
                     fmt(lim[k], 3) if lim[k] is not None and np.isfinite(lim[k]) else "-",
                     f"**{f}**" if f else ""])
    return rows


# ---------------------------------------------------------------- section 7
def _opt(v, digits: int = 3) -> str:
    return "-" if v is None else fmt(v, digits)


def _measured(study: HardwareStudy) -> tuple[int, float, float] | None:
    """Trials averaged, mean RMS and mean max |theta1 error| of the run's last trials."""
    if not study.measured_rms:
        return None
    k = min(FLOOR_TRIALS, len(study.measured_rms))
    return (k, float(np.mean(study.measured_rms[-k:])), float(np.mean(study.measured_max[-k:])))


def _hardware(doc: Document, study: HardwareStudy, figures: dict[str, str]) -> None:
    doc.heading("7. The hardware configuration: certificates of the map as it runs")
    cut = "no Q-filter" if study.cutoff is None else f"Q-filter {fmt(study.cutoff)} rad/s"
    doc.paragraph(
        f"Scenario `{study.scenario}` ({study.law}): the dlqr stabiliser sampled every "
        f"{fmt(study.step * 1e3)} ms with a zero-order hold and a {study.delay}-sample delay"
        + (f" (it also feeds back its own previous output with gain "
           f"{fmt(study.previous_output_gain, 4)}: dlqr's delay state)"
           if study.previous_output_gain else "")
        + f", the feedforward held (interpolation 0), {cut}. The learning iterates the stored "
        "feedforward u(t_0..t_N) exactly as u_{k+1} - u_inf = T (u_k - u_inf) + N_n n_k with "
        "T = Q (I - L G_u) (`ilc.analysis.hardware`): G_u the lifted sampled loop of the plant "
        "the law runs on, L the law's norm-optimal step as a matrix on the design model, Q "
        "the Q-filter's matrix with its edge extension, n_k the trial's measurement noise; "
        "T is built from the loop's impulse response and the law's Riccati sweeps "
        "(`trial_map`), no lifted matrix of four channels is formed. "
        "T is the map certified: it is square, while the error-space map I - G_u L of one "
        "motor and four error channels keeps an eigenvalue 1 whatever the law. Without a "
        "Q-filter mixing it back, u(t_N), which never acts under the hold, is a fixed mode "
        "of T that no error sees (eigenvalue 1 for a law that holds du(t_N)): T is then "
        "evaluated on u(t_0..t_{N-1}). The lifted "
        "map equals a step-by-step simulation of the sampled loop to round-off "
        "(`tests/test_hardware_certificates.py`). "
        + (f"Here T is the scenario's own {fmt(study.horizon)} s trial (N = {study.n}). "
           if study.horizon == study.scenario_horizon else
           f"This section runs the same loop and law on a trial of {fmt(study.horizon)} s "
           f"(N = {study.n}; the eigenvalues and the floor's series cost O(N^3): `ilc "
           "analyze --hardware full` certifies the scenario's own"
           + ("" if study.scenario_horizon is None else
              f" {fmt(study.scenario_horizon)} s")
           + " trial), the swing scaled to the same torque; the floor does not depend on the "
           "reference."))
    rows = [[c.plant, fmt(c.rho, 4), fmt(c.norm, 4), _opt(c.weighted_rate, 4),
             _opt(c.weighted_condition), c.monotone or "none", _opt(c.floor_rms),
             _opt(c.floor_max), _opt(c.floor_max_p90)] for c in (study.design, study.plant)]
    doc.table(["plant", "rho(T)", "||T||_2", "||T||_P", "cond(P)", "monotone in",
               "predicted RMS |theta1 error| (rad)", "predicted E max |theta1 error| (rad)",
               "90th percentile (rad)"], rows)
    p = study.plant
    if p.rho >= 1.0:
        verdict = f"rho(T) = {fmt(p.rho, 4)} >= 1: no convergence is certified."
    elif p.monotone == "2-norm":
        verdict = (f"rho(T) = {fmt(p.rho, 4)} and ||T||_2 = {fmt(p.norm, 4)} < 1: the "
                   "feedforward converges monotonically in the 2-norm.")
    else:
        verdict = (f"rho(T) = {fmt(p.rho, 4)} < 1, so the feedforward converges, but "
                   f"||T||_2 = {fmt(p.norm, 4)} >= 1: it is not monotone in the 2-norm "
                   "(the Q-filter's matrix at the trial's edges is non-normal). Monotone "
                   "convergence holds in the weighted norm ||v||_P = sqrt(v' P v), "
                   "T' P T = P - I, with ||T||_P = sqrt(1 - 1/lambda_max(P)) = "
                   f"{_opt(p.weighted_rate, 4)} per trial; cond(P) = "
                   f"{_opt(p.weighted_condition)} bounds how far that norm is from the "
                   "2-norm.")
    doc.paragraph(f"On the FMU's plant: {verdict}")
    noise = ", ".join(f"{fmt(v)}" for v in study.noise)
    quanta = ", ".join(f"{fmt(v)}" for v in study.quantum)
    doc.paragraph(
        "Predicted noise floor: the steady state over trials of the lifted map driven by the "
        f"measurement noise (standard deviations [{noise}] on [theta1, theta2, omega1, "
        f"omega2], a new realisation each trial) and the encoders' quantisation (steps "
        f"[{quanta}] rad, as uniform noise of variance q^2/12): X_u = T X_u T' + N_n Sigma "
        "N_n', Cov(e) = G_u X_u G_u' + G_n Sigma G_n' (solved by doubling); the expected "
        "maximum over the trial from Gaussian draws of that covariance. The converged "
        "noise-free error is not included.")
    meas = _measured(study)
    if meas is None:
        doc.paragraph("Measured floor: not run (`--no-run`).")
    else:
        k, rms, mx = meas
        doc.table(["|theta1 error| (rad)", "predicted", "measured", "measured / predicted"],
                  [["RMS over the trial", _opt(p.floor_rms), fmt(rms),
                    _opt(None if not p.floor_rms else rms / p.floor_rms)],
                   ["max over the trial", _opt(p.floor_max), fmt(mx),
                    _opt(None if not p.floor_max else mx / p.floor_max)]])
        doc.paragraph(f"Measured: the mean over the last {k} of {len(study.measured_rms)} "
                      f"trials of the scenario run through the FMU on the same "
                      f"{fmt(study.horizon)} s trial (its plant, its noise seed).")
    set_horizon = study.horizon if study.set_horizon is None else study.set_horizon
    if study.robust is not None:
        r = study.robust
        fails = ", ".join(r["failures"]) if r["failures"] else "none"
        doc.paragraph(
            f"Uncertainty set, on a {fmt(set_horizon)} s trial: {r['samples']} plants "
            "(the nominal plant, Latin-hypercube "
            "samples and the 32 vertices of +-20 % on m1, l1, i1, i2 and m̄l·g, every one "
            f"with an unmodelled first-order actuator lag of {fmt(study.lag * 1e3)} ms), the "
            f"law and Q designed on the design model. Worst rho(T) = {fmt(r['worst_rho'], 4)} "
            f"({r['worst_rho_plant']}); worst ||T||_2 = {fmt(r['worst_norm'], 4)} "
            f"({r['worst_norm_plant']}); plants with rho(T) >= 1 (certificate fails): "
            f"{fails}; plants converging but not monotone in the 2-norm: "
            f"{r['not_monotone']}.")
    if study.trade_off:
        margins = study.trade_off[0].margin is not None
        doc.paragraph(
            f"Q-filter trade-off, on a {fmt(set_horizon)} s trial: the same law (its "
            "filter's order and edge handling) with "
            "other cut-offs, on the FMU's plant: the cut-off against the convergence numbers "
            "and the predicted floor"
            + ("; the robustness margin is 1 - worst rho(T) over the nominal plant and the "
               "32 vertices of the set, with the lag." if margins else
               " (`ilc analyze --hardware full` adds each cut-off's robustness margin over "
               "the uncertainty set)."))
        doc.table(["cut-off (rad/s)", "rho(T)", "||T||_2", "||T||_P",
                   "predicted RMS (rad)", "predicted E max (rad)", "worst rho(T)",
                   "margin"],
                  [[fmt(t.cutoff), fmt(t.rho, 4), fmt(t.norm, 4), _opt(t.weighted_rate, 4),
                    _opt(t.floor_rms), _opt(t.floor_max), _opt(t.worst_rho, 4),
                    _opt(t.margin, 3)] for t in study.trade_off])
    if "hardware_floor" in figures:
        doc.figure(figures["hardware_floor"], "|theta1 error| per trial of the hardware "
                   "scenario through the FMU (RMS and maximum over each trial) against the "
                   "predicted floor")
    if "hardware_trade_off" in figures:
        doc.figure(figures["hardware_trade_off"], "Q-filter cut-off against the convergence "
                   "numbers of the per-trial map and the predicted floor")


# ------------------------------------------------------------------ figures
_STYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "<", ">")
_LEGEND_RIGHT = dict(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                     fontsize=7, frameon=False)


def _figures(result: AnalysisResult, out: Path) -> dict[str, str]:
    """Draw the figures that have data; ``{key: file name}`` of those written."""
    laws = [e for e in result.laws if e.conditions is not None]
    files = {}
    study = result.hardware
    if study is not None:
        for key, draw, wanted in (("hardware_floor", _hardware_floor_figure,
                                   study.measured_rms is not None),
                                  ("hardware_trade_off", _trade_off_figure,
                                   bool(study.trade_off))):
            if wanted:
                save_figure(draw(study), out / HARDWARE_FIGURES[key], dpi=100)
                files[key] = HARDWARE_FIGURES[key]
    for key, draw, entries in (
            ("frequency", _frequency_figure, laws),
            ("sampled", _sampled_figure, [e for e in laws if e.conditions.sampled is not None]),
            ("runs", _runs_figure, [e for e in result.laws if e.run is not None])):
        if not entries:
            continue
        save_figure(draw(entries), out / FIGURES[key], dpi=100)
        files[key] = FIGURES[key]
    return files


def _grouped(curves):
    """Curves ``(label, x, y)`` that coincide merged into one entry with their labels joined.

    Identical curves (the paper's D and PD loops, say) would hide one another; one line per
    distinct curve, its legend naming all of them, keeps every curve visible.
    """
    groups: list[tuple[list[str], np.ndarray, np.ndarray]] = []
    for label, x, y in curves:
        y = np.asarray(y, float)
        for labels, gx, gy in groups:
            if gx.shape == x.shape and np.allclose(gx, x) and np.allclose(
                    gy, y, rtol=1e-6, atol=0.0, equal_nan=True):
                labels.append(label)
                break
        else:
            groups.append(([label], np.asarray(x, float), y))
    return [(", ".join(labels), x, y) for labels, x, y in groups]


def _curve(ax, i: int, x, y, label: str, **kw) -> None:
    """Curve ``i``: its own colour, line style and sparse markers, staggered so that
    curves lying on one another stay distinguishable; the legend label wrapped."""
    every = max(len(x) // 12, 1)
    ax.plot(x, y, _STYLES[i % len(_STYLES)], color=f"C{i % 10}",
            marker=_MARKERS[i % len(_MARKERS)], ms=4, markevery=(i * every // 5 % every, every),
            label=textwrap.fill(label, 40), **kw)


def _frequency_figure(laws: list[LawEntry]):
    fig, ax = new_figure(9.0, 4.6, (0.85, 3.1, 0.55, 0.45))
    curves = [(f"{e.key} [{e.conditions.actuation.value}] {fc.at}"
               + ("" if fc.stable else " (not a certificate)"),
               e.conditions.omega / e.conditions.h, fc.sigma)
              for e in laws for fc in e.conditions.frequency]
    for i, (label, x, y) in enumerate(_grouped(curves)):
        _curve(ax, i, x, y, label, lw=1.2)
    log_axis(ax, "x")
    log_axis(ax, "y")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="1 (the condition's bound)")
    resolution = _resolution(laws)
    ax.axvspan(min(float(x.min()) for _, x, _ in curves), resolution, color="0.9", zorder=0,
               label=textwrap.fill(f"below the trial resolution 2π/T = {fmt(resolution, 3)} "
                                   "rad/s: not resolved by one trial", 40))
    ax.set_xlabel("frequency ω (rad/s)")
    ax.set_ylabel(r"$\sigma_{max}(Q(I - e^{j\omega s} L P))$ (dimensionless)")
    ax.set_title(f"Frequency-domain condition of the per-trial map, h = "
                 f"{fmt(laws[0].conditions.h * 1e3)} ms", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(**_LEGEND_RIGHT)
    return fig


def _resolution(laws: list[LawEntry]) -> float:
    """2 pi / T (rad/s) of the longest trial among the laws."""
    return 2.0 * np.pi / max(float(e.conditions.continuous_curve[0][-1]) for e in laws)


def _sampled_figure(laws: list[LawEntry]):
    fig, ax = new_figure(9.0, 4.6, (0.85, 3.1, 0.55, 0.45))
    curves = [(f"{e.key} [{e.conditions.actuation.value}]", *e.conditions.sampled.scan[:2])
              for e in laws]
    own = {f"{e.key} [{e.conditions.actuation.value}]": e.conditions.sampled.rho for e in laws}
    for i, (label, scales, rho) in enumerate(_grouped(curves)):
        _curve(ax, i, scales, rho, label, lw=1.2)
        first = label.split(", ")[0]
        ax.plot([1.0], [own[first]], _MARKERS[i % len(_MARKERS)], color=f"C{i % 10}", ms=9,
                mec="k", mew=0.8)
    ax.axvline(1.0, color="0.5", lw=0.8, ls=":",
               label=textwrap.fill("scale 1: each law's own gain (large outlined markers)", 40))
    log_axis(ax, "x")
    log_axis(ax, "y")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="ρ = 1 (stability limit)")
    h = laws[0].conditions.sampled.h
    ax.set_xlabel("scale of the feedback gain, 1 = the law's gain (dimensionless)")
    ax.set_ylabel(r"$\rho(A_d - B_d K)$ at h (dimensionless)")
    ax.set_title(f"Current-cycle loop sampled and held at h = {fmt(h * 1e3)} ms", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(**_LEGEND_RIGHT)
    return fig


def _runs_figure(runs: list[LawEntry]):
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator

    fig, axes = new_figure(11.0, 7.0, (0.9, 2.6, 0.6, 0.35), rows=2, cols=2, hspace=0.4,
                           wspace=0.35)
    weighted = [e for e in runs if e.norm_optimal is not None]
    plain = [e for e in runs if e.norm_optimal is None]
    colors = {e.key: f"C{i % 10}" for i, e in enumerate(runs)}
    for ax, attr, unit in ((axes[0, 0], "position_norms", "rad"),
                           (axes[0, 1], "velocity_norms", "rad/s")):
        for e in runs:
            values = getattr(e.run, attr)
            k = np.arange(1, len(values) + 1)
            ax.plot(k, values, "o-", ms=3, color=colors[e.key])
        which = "positions" if unit == "rad" else "velocities"
        ax.set_ylabel(rf"$\|e_k\|_2$, {which} ({unit})")
        ax.set_title(f"error norm per trial, {which} (unweighted)", fontsize=9)
    for ax, entries, title in ((axes[1, 0], plain, "the laws' norms (unweighted)"),
                               (axes[1, 1], weighted, "Q-weighted norm (norm-optimal)")):
        for e in entries:
            r = e.run
            k = np.arange(2, len(r.measured) + 2)
            ax.plot(k, r.measured, "o-", ms=3, color=colors[e.key])
            ax.plot(k, r.predicted, "x", ms=5, color=colors[e.key])
            if r.bound is not None and r.bound < 1.0:
                ax.axhline(r.bound, color=colors[e.key], ls=":", lw=1.2)
            rate = (e.norm_optimal or {}).get("predicted_input_rate")
            if rate is not None:
                ax.axhline(rate, color=colors[e.key], ls="--", lw=1.0)
        ax.axhline(1.0, color="k", lw=0.8, ls="-")
        ax.set_ylabel(r"$\|e_{k+1}\| \,/\, \|e_k\|$ (dimensionless)")
        ax.set_title(f"ratio between trials, {title}", fontsize=9)
    for (row, _), ax in np.ndenumerate(axes):
        log_axis(ax)
        ax.set_xlabel("trial k" if row == 0 else "trial k+1")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True, steps=[1, 2, 5, 10]))
        ax.grid(True, alpha=0.3)
    handles = [Line2D([], [], color=colors[e.key], marker="o", ms=3, label=e.key)
               for e in runs]
    handles += [Line2D([], [], color="0.3", marker="o", ms=3, label="measured"),
                Line2D([], [], color="0.3", marker="x", ls="", ms=5,
                       label="one-step prediction"),
                Line2D([], [], color="0.3", ls=":", label="certified bound (< 1)"),
                Line2D([], [], color="0.3", ls="--", label="predicted rate (norm-optimal)"),
                Line2D([], [], color="k", lw=0.8, label="ratio 1")]
    fig.legend(handles=handles, loc="center right", fontsize=8, frameon=False)
    return fig


def _hardware_floor_figure(study: HardwareStudy):
    fig, ax = new_figure(9.0, 4.2, (0.9, 2.9, 0.55, 0.4))
    k = np.arange(1, len(study.measured_rms) + 1)
    ax.plot(k, study.measured_max, "o-", ms=3, color="C0", label="measured max over the trial")
    ax.plot(k, study.measured_rms, "s-", ms=3, color="C1", label="measured RMS over the trial")
    p = study.plant
    for v, color, ls, label in ((p.floor_max, "C0", "--", "predicted E max"),
                                (p.floor_max_p90, "C0", ":", "predicted 90th percentile"),
                                (p.floor_rms, "C1", "--", "predicted RMS")):
        if v is not None:
            ax.axhline(v, color=color, ls=ls, lw=1.2, label=label)
    log_axis(ax)
    ax.set_xlabel("trial k")
    ax.set_ylabel(r"$|\theta_1$ error$|$ (rad)")
    ax.set_title(f"{study.scenario}: measured against predicted noise floor, "
                 f"T = {fmt(study.horizon)} s", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(**_LEGEND_RIGHT)
    return fig


def _trade_off_figure(study: HardwareStudy):
    fig, axes = new_figure(11.0, 4.2, (0.9, 2.6, 0.55, 0.4), cols=2, wspace=0.35)
    pts = study.trade_off
    x = np.array([t.cutoff for t in pts])
    ax = axes[0]
    ax.plot(x, [t.rho for t in pts], "o-", color="C0", label="ρ(T)")
    ax.plot(x, [t.norm for t in pts], "s--", color="C1", label="‖T‖₂")
    rates = [np.nan if t.weighted_rate is None else t.weighted_rate for t in pts]
    ax.plot(x, rates, "^-.", color="C2", label="‖T‖_P (weighted)")
    if pts[0].worst_rho is not None:
        ax.plot(x, [t.worst_rho for t in pts], "v:", color="C3",
                label="worst ρ(T) over the set")
    ax.axhline(1.0, color="k", lw=0.8, label="1")
    ax.set_ylabel("convergence per trial (dimensionless)")
    ax.set_title("convergence against the Q-filter cut-off", fontsize=9)
    ax = axes[1]
    for attr, marker, color, label in (("floor_max", "D-", "C4", "predicted E max floor"),
                                       ("floor_rms", "P-", "C5", "predicted RMS floor")):
        y = [np.nan if getattr(t, attr) is None else getattr(t, attr) for t in pts]
        ax.plot(x, y, marker, color=color, label=label)
    log_axis(ax)
    ax.set_ylabel(r"$|\theta_1$ error$|$ floor (rad)")
    ax.set_title("noise floor against the cut-off", fontsize=9)
    for ax in axes:
        log_axis(ax, "x")
        ax.set_xlabel("Q-filter cut-off (rad/s)")
        ax.grid(True, alpha=0.3)
    handles, labels = [], []
    for ax in axes:
        h, lb = ax.get_legend_handles_labels()
        handles += h
        labels += lb
    fig.legend(handles, labels, loc="center right", fontsize=8, frameon=False)
    return fig
