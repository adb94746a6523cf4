"""The linear convergence analysis report of ``ilc analyze``: rendering only.

:func:`write_report` turns an :class:`~ilc.reports.analysis_study.AnalysisResult`
(computed by :func:`ilc.reports.analysis_study.analyze`) into a
:class:`~ilc.reports.render.Document` of six sections, written as
``report.md`` and ``report.html`` with the PNG figures, and ``analysis.json``.
Every number in the report, tables and prose, is formatted from the result.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..experiment.config import Experiment
from ..plant.vocabulary import STATE_NAMES, Actuation
from .analysis_study import AnalysisResult, LawEntry, Linearization, compute
from .render import Document, fmt, fmt_poles, pyplot

__all__ = ["analyze", "write_report", "FIGURES"]

#: the figures of the report: key -> file name
FIGURES = {"frequency": "frequency_condition.png", "sampled": "sampled_loop.png",
           "runs": "error_vs_trial.png"}
# a trial loop whose largest pole real part is below this is "marginal", not unstable
MARGINAL_POLE = 1e-2


def analyze(experiments: list[Experiment] | None = None, out="out/analyze", run: bool = True,
            trials: int | None = None, horizon: float | None = None,
            step: float | None = None, progress: Callable[[str], None] | None = None,
            fmu=None) -> AnalysisResult:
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

    Returns
    -------
    AnalysisResult
    """
    result = compute(experiments, run=run, trials=trials, horizon=horizon, step=step,
                     progress=progress, fmu=fmu)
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
        doc.paragraph("The current-cycle loop sampled at the communication step h and held (a "
                      "digital controller, `placement = \"master\"`): spectral radius of "
                      "A_d - B_d K, the largest step at which sampling keeps the continuous "
                      "loop's stability, and the largest scale of the gain a digital loop at h "
                      "can have (gain rows on [e1, e2, e3, e4]).")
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
        doc.figure(figures["sampled"], "Spectral radius of the trial loop sampled at h against "
                   "the scale of its gain")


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
        doc.figure(figures["frequency"], "Frequency-domain condition of the per-trial map "
                   "(below 1 for a stable trial loop: monotone convergence of long trials; "
                   "dotted: the trial's resolution 2 pi / T)")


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
    doc.paragraph("Timings of this run. The analysis rows use structured operators (no N x N "
                  "matrix formed); the `FMU run` rows are the wall time of each law's trials "
                  "through the FMU with the master.")
    doc.table(["computation", "seconds"], [[k, f"{v:.3f}"] for k, v in timings.items()])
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
                  "||e_k|| (2-norm over the nodes and the experiment's error channels; "
                  "Q-weighted for the norm-optimal law). Predicted: the one-step prediction of "
                  "the linear trial model applied to the law's own update, "
                  "e_k - G (u_{k+1} - u_k), and the certified bound where one exists. Flags: "
                  f"`off` = measured and predicted differ by more than {tol} %; `bound` = the "
                  "measured ratio exceeds a certified bound below 1.")
    doc.table(["law", "trials", "||e_k|| measured", "||e_k|| model run", "measured ratio",
               "predicted ratio", "||e_pred - e_meas|| / ||e_meas||", "z ratio measured",
               "z ratio predicted", "bound", "flag"],
              [row for e in runs for row in _prediction_rows(e)])
    doc.paragraph("`model run`: the law iterated on the linear trial model from the first "
                  "measured trial. `z`: the learned signal of section 2, where the lifted bound "
                  "of a previous-cycle law applies.")
    stopped = [f"{e.key}: stopped: {e.run.stopped}" for e in runs if e.run.stopped]
    if stopped:
        doc.bullets(stopped)
    if "runs" in figures:
        doc.figure(figures["runs"], "Error norm per trial (measured, one-step prediction, "
                   "bound) and its ratio between trials")


def _prediction_rows(e: LawEntry) -> list[list[str]]:
    r = e.run
    n = len(r.measured)
    zm = r.z_measured or [None] * n
    zp = r.z_predicted or [None] * n
    rows = []
    for k, (m, p, f) in enumerate(zip(r.measured, r.predicted, r.flags, strict=True)):
        rows.append([e.key, f"{k + 1} -> {k + 2}", fmt(r.norms[k], 4),
                     fmt(r.model_norms[k], 4) if k < len(r.model_norms) else "-",
                     fmt(m, 4), fmt(p, 4), fmt(r.prediction_error[k], 4), fmt(zm[k], 4),
                     fmt(zp[k], 4), fmt(r.bound, 4), f"**{f}**" if f else ""])
    return rows


# ------------------------------------------------------------------ figures
def _figures(result: AnalysisResult, out: Path) -> dict[str, str]:
    """Draw the figures that have data; ``{key: file name}`` of those written."""
    plt = pyplot()
    laws = [e for e in result.laws if e.conditions is not None]
    files = {}
    for key, draw, entries in (
            ("frequency", _frequency_figure, laws),
            ("sampled", _sampled_figure, [e for e in laws if e.conditions.sampled is not None]),
            ("runs", _runs_figure, [e for e in result.laws if e.run is not None])):
        if not entries:
            continue
        fig = draw(plt, entries)
        fig.tight_layout()
        fig.savefig(out / FIGURES[key], dpi=120)
        plt.close(fig)
        files[key] = FIGURES[key]
    return files


def _frequency_figure(plt, laws: list[LawEntry]):
    fig, ax = plt.subplots(figsize=(7, 4))
    for e in laws:
        c = e.conditions
        for fc in c.frequency:
            ax.loglog(c.omega / c.h, fc.sigma, label=f"{e.key} [{c.actuation.value}] {fc.at}")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel(r"$\sigma_{max}(Q(I - e^{j\omega s} P L))$")
    ax.axvline(_resolution(laws), color="0.5", ls=":", lw=1, label="trial resolution 2 pi / T")
    ax.set_title("Frequency-domain condition per trial (below 1 for a stable trial loop)")
    ax.legend(fontsize=6)
    return fig


def _resolution(laws: list[LawEntry]) -> float:
    """2 pi / T (rad/s) of the longest trial among the laws."""
    return 2.0 * np.pi / max(float(e.conditions.continuous_curve[0][-1]) for e in laws)


def _sampled_figure(plt, laws: list[LawEntry]):
    fig, ax = plt.subplots(figsize=(7, 4))
    for e in laws:
        scales, rho_digital, _ = e.conditions.sampled.scan
        ax.loglog(scales, rho_digital, label=f"{e.key} [{e.conditions.actuation.value}]")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("scale of the feedback gain (1 = the law's gain)")
    ax.set_ylabel(r"$\rho(A_d - B_d K)$ at the communication step")
    ax.set_title("Current-cycle loop sampled at h (digital controller)")
    ax.legend(fontsize=6)
    return fig


def _runs_figure(plt, runs: list[LawEntry]):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for e in runs:
        r = e.run
        k = np.arange(1, len(r.norms) + 1)
        line, = axes[0].semilogy(k, r.norms, "o-", ms=3, label=e.key)
        pred = [r.norms[i] * r.predicted[i] for i in range(len(r.predicted))]
        axes[0].semilogy(k[1:], pred, "x", color=line.get_color(), ms=5)
        if r.bound is not None and r.bound < 10:
            if r.z_norms:   # the lifted bound is on the learned signal z
                axes[0].semilogy(k, r.z_norms, "-", lw=0.8, color=line.get_color(),
                                 label=f"{e.key}: ||z_k||")
                env = r.z_norms[0] * r.bound ** (k - 1.0)
            else:
                env = r.norms[0] * r.bound ** (k - 1.0)
            axes[0].semilogy(k, env, ":", color=line.get_color())
        axes[1].semilogy(k[1:], r.measured, "o-", ms=3, color=line.get_color(),
                         label=f"{e.key} measured")
        axes[1].semilogy(k[1:], r.predicted, "x--", ms=5, color=line.get_color())
    axes[0].set_xlabel("trial")
    axes[0].set_ylabel("||e_k|| (o measured, x one-step prediction, : bound)")
    axes[1].set_xlabel("trial k+1")
    axes[1].set_ylabel("||e_{k+1}|| / ||e_k||  (o measured, x predicted)")
    axes[1].axhline(1.0, color="k", lw=0.8, ls="--")
    axes[0].legend(fontsize=7)
    return fig
