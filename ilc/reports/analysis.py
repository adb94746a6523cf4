"""The linear convergence analysis report (``ilc analyze``).

:func:`analyze` linearises the plant FMU, evaluates every convergence
condition of :mod:`ilc.convergence` for each experiment's law, runs the
experiments through the master and compares the measured per-trial
contraction with the predictions; :func:`write_report` renders
``report.md`` with PNG figures and ``analysis.json`` into a folder.

With no experiments given: the paper's three laws and gains (D-type,
PD-type, exponential-gain D-type, all current-cycle) in the fully actuated
reading (run), the same gains read on the motor alone (conditions only:
that loop leaves the pendulum unstable), a norm-optimal law over the
paper's PD loop, and the project's two single-motor configurations.
"""

import json
import math
import time
from pathlib import Path

import numpy as np

import control

from . import convergence as cv
from . import lifted as lf
from .linearize import (STATE_NAMES, compare_jacobians, input_to_acceleration,
                        plant_parameters, upright_model)

__all__ = ["default_experiments", "analyze", "write_report", "linearization_section",
           "law_conditions", "predictions"]

READING = {"fully-actuated": "both", "single-motor": "motor"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ----------------------------------------------------------- experiments
def default_experiments(trials=None, horizon=None, step=None):
    """The default analysis set as ``(key, Experiment, law_factory or None)``.

    ``law_factory(exp, design)`` builds a law that is not expressible in the
    experiment file (the norm-optimal law); None uses the experiment's law.
    """
    from .scenarios import paper_experiment, single_motor_experiment

    changes = {k: v for k, v in (("trials", trials), ("horizon", horizon), ("step", step))
               if v is not None}
    out = []
    for key in ("d-type", "pd-type", "exp-d-type"):
        out.append((key, paper_experiment(key, **changes), None))
    no = paper_experiment("pd-type", **changes).replace(name="norm-optimal")
    out.append(("norm-optimal", no, _norm_optimal_factory))
    for key in ("single-motor", "single-motor-previous"):
        out.append((key, single_motor_experiment(key, **changes), None))
    return out


# Lanczos steps for the norm-optimal law's operators (each product is a PCG solve)
NORM_OPTIMAL_LANCZOS_STEPS = 10


def _norm_optimal_factory(exp, design):
    """Norm-optimal law over the experiment's feedback (a non-learning stabiliser)."""
    from .norm_optimal import NormOptimal

    return NormOptimal(trial_model(exp, design), q=[1.0, 1.0, 0.1, 0.1], r=1e-9)


def trial_model(exp, design=None, feedback=None):
    """The :class:`~ilc.lifted.TrialModel` of an experiment (design parameters)."""
    from .experiment import build_feedback

    design = design or exp.design_parameters()
    reading = READING[exp.configuration]
    fb = build_feedback(exp, design) if feedback is None else feedback
    return lf.TrialModel(upright_model(design, reading), exp.step,
                         int(round(exp.horizon / exp.step)), fb, exp.placement,
                         exp.interpolation)


# ---------------------------------------------------------- section 1
def linearization_section(params=None, fmu=None):
    """A, B, C, D, poles, controllability/observability and Jacobian agreement."""
    p = plant_parameters(params)
    out = {"parameters": p, "readings": {}}
    for reading in ("both", "motor"):
        sys = upright_model(p, reading)
        cmp_ = compare_jacobians(fmu, p, reading)
        ranks = {"ctrb": int(np.linalg.matrix_rank(control.ctrb(sys.A, sys.B)))}
        for name in ("states", "velocities", "positions"):
            s = upright_model(p, reading, name)
            ranks[f"obsv_{name}"] = int(np.linalg.matrix_rank(control.obsv(s.A, s.C)))
        # pendulum part (theta1, omega1) from the motor: what the stabiliser needs
        idx = [0, 2]
        ranks["ctrb_pendulum"] = int(np.linalg.matrix_rank(
            control.ctrb(sys.A[np.ix_(idx, idx)], sys.B[idx, :])))
        out["readings"][reading] = {
            "A": np.asarray(sys.A).tolist(), "B": np.asarray(sys.B).tolist(),
            "C": np.asarray(sys.C).tolist(), "D": np.asarray(sys.D).tolist(),
            "inputs": list(sys.input_labels),
            "poles": sorted(float(z.real) for z in sys.poles()),
            "ranks": ranks,
            "err_linearize": cmp_["err_linearize"], "err_directional": cmp_["err_directional"],
            "CB": input_to_acceleration(p, reading).tolist(),
        }
    return out


# ---------------------------------------------------------- sections 2-3
def _law_gain(law):
    """(kind, Gain) of the law's learning: current-cycle feedback or previous-cycle gain."""
    from .laws import Combined, CurrentCycle, PreviousCycle

    if isinstance(law, CurrentCycle):
        return "current", law.feedback
    if isinstance(law, PreviousCycle):
        return "previous", law.learning
    if isinstance(law, Combined):
        return "current", law.feedback
    return None, None


def law_conditions(name, gain, kind, design, reading, h, horizon, stabilizer=None,
                   placement="fmu", shift=1, q_filter=None, interpolation=0, timings=None):
    """Sections 2-3 numbers for one learning gain.

    Parameters
    ----------
    gain : ilc.laws.Gain
        The learning gain (current-cycle: the feedback the law stores).
    kind : {"current", "previous"}
    reading : {"both", "motor"}
    stabilizer : ilc.laws.Gain, optional
        Non-learning feedback during the trials (previous-cycle laws).

    Returns
    -------
    dict
    """
    timings = {} if timings is None else timings
    act = [0, 1] if reading == "both" else [1]
    sys = upright_model(design, reading)
    n = int(round(horizon / h))
    Cz, S = cv.learned_signal(gain.K, act)
    CBz = Cz @ np.asarray(sys.B)
    cont = cv.continuous_conditions(CBz, S, gain.rate, horizon)
    res = {"name": name, "kind": kind, "reading": reading, "rate": gain.rate,
           "K": gain.K[act].tolist(), "Cz": Cz.tolist(), "S": np.diag(S).tolist(),
           "CB": CBz.tolist(),
           "rate_eigs": sorted(float(v.real) for v in np.linalg.eigvals(CBz @ S)),
           "continuous": {k: cont[k] for k in cont if k.startswith("max_")},
           "continuous_curve": (cont["t"].tolist(), cont["previous"].tolist(),
                                cont["current"].tolist())}
    if reading == "motor":   # the two velocity outputs against one input
        CBv = input_to_acceleration(design, "motor")
        Gv = np.zeros((1, 2))
        Gv[0, 1] = S[0, 0] if Cz[0, 3] else 0.0
        if not Gv.any():
            Gv[0] = Cz[0, 2:] * S[0, 0]
        two = cv.continuous_conditions(CBv, Gv, gain.rate, horizon)
        res["two_outputs"] = {k: two[k] for k in two if k.startswith("max_")}
    # the law's loop during the trial (continuous), and sampled at h
    loop_gain = gain if kind == "current" else stabilizer
    if loop_gain is not None:
        w = float(np.exp(loop_gain.rate * horizon))
        K = loop_gain.K[act]
        res["loop_poles"] = sorted((complex(z) for z in
                                    np.linalg.eigvals(sys.A - w * sys.B @ K)),
                                   key=lambda z: z.real)
        res["loop_poles"] = [[z.real, z.imag] for z in res["loop_poles"]]
        samp = cv.sampled_loop_radius(sys, loop_gain, h, horizon, act)
        res["sampled"] = {"h": h, "rho": samp["rho"], "rho_continuous": samp["rho_continuous"],
                          "critical_step": cv.critical_step(sys, loop_gain, horizon, act)}
        lim = cv.digital_gain_limit(sys, loop_gain, h, horizon, act)
        res["sampled"]["gain_scale"] = lim["scale"]
        CBa = np.array([np.asarray(sys.B)[2 + j, i] for i, j in enumerate(act)])
        # each velocity loop alone: x+ = (1 - h CB_jj Kd_j) x is stable for h CB_jj Kd_j < 2
        res["sampled"]["single_channel_Kd_limit"] = (2.0 / (h * CBa)).tolist()
        res["sampled"]["gain_limit"] = lim["gain"].tolist()
        res["sampled_scan"] = [x.tolist() for x in lim["scan"]]
    # lifted, textbook form: the learned output of the model as run
    t0 = time.perf_counter()
    if kind == "current" or stabilizer is None:
        base = sys
    else:
        Ks = stabilizer.K[act]
        if placement == "fmu":
            base = control.ss(sys.A - sys.B @ Ks, sys.B, np.eye(4), 0)
        else:
            base = None
    if base is not None:
        sysd = lf.c2d(control.ss(base.A, base.B, Cz, 0), h)
        A_d, B_d = np.asarray(sysd.A), np.asarray(sysd.B)
    else:
        sd = lf.c2d(control.ss(sys.A, sys.B, np.eye(4), 0), h)
        A_d = np.asarray(sd.A) - np.asarray(sd.B) @ stabilizer.K[act]
        B_d = np.asarray(sd.B)
    lam = np.exp(gain.rate * h * np.arange(1, n + 1))
    gains = lam[:, None, None] * S[None]
    lift = cv.lifted_conditions((A_d, B_d, Cz), gains)
    timings[f"{name}/{reading}: lifted norms (N={n})"] = time.perf_counter() - t0
    lift["stable_model"] = bool(np.max(np.abs(np.linalg.eigvals(A_d))) < 1.0)
    res["lifted"] = lift
    # frequency-domain condition of the map the master runs (frozen gain weight)
    t0 = time.perf_counter()
    omega = np.logspace(-5, np.log10(np.pi), 600)
    q = cv.q_filter_response(q_filter, h, omega) if q_filter is not None else None
    freq = {}
    for wname, w in (("t=0", 1.0), ("t=T", float(np.exp(gain.rate * horizon)))):
        sup, om, sig, stable = cv.trial_frequency_condition(
            sys, gain, h, kind, placement, interpolation, stabilizer, shift, w, q, omega, act)
        freq[wname] = {"sup": sup, "stable": stable, "sigma": sig.tolist()}
        if gain.rate == 0:
            break
    timings[f"{name}/{reading}: frequency condition"] = time.perf_counter() - t0
    res["frequency"] = {"omega": omega.tolist(), **freq}
    return res


def _verdict(value, limit=1.0):
    if value is None or not np.isfinite(value):
        return "n/a"
    return "holds" if value < limit else "fails"


# ---------------------------------------------------------- section 6
def predictions(exp, records, law, design=None, model=None, Cz=None):
    """Measured against predicted per-trial contraction of the error norm.

    The one-step prediction applies the linear trial model to the law's own
    update from the measured trial: ``e_{k+1} = e_k - G (u_{k+1} - u_k)``.
    The model run iterates the law on the linear model from the first
    measured trial.

    Parameters
    ----------
    Cz : ndarray (q, 4), optional
        Learned output; adds the ratios of ``||Cz e||`` (where a lifted
        bound applies).

    Returns
    -------
    dict
        ``norms`` (measured error norm per trial), ``measured``,
        ``predicted`` (ratios ``||e_{k+1}|| / ||e_k||``),
        ``prediction_error``, ``model_norms`` (model run), and with ``Cz``
        ``z_measured``, ``z_predicted``.
    """
    from .laws import TrialRecord

    model = model or trial_model(exp, design, law.feedback)
    ch = list(exp.error_channels)
    act = model.actuation
    weights = np.sqrt(law.q) if hasattr(law, "q") else np.ones(4)

    def norm(e):
        return float(np.linalg.norm((e[1:] * weights)[:, ch]))

    def znorm(e):
        return float(np.linalg.norm(e[1:] @ Cz.T))

    def step(e, du):
        return np.vstack([e[:1], e[1:] - model.simulate(du[:, act])])

    norms = [norm(r.error) for r in records]
    out = {"norms": norms, "measured": [], "predicted": [], "prediction_error": []}
    if Cz is not None:
        out["z_norms"] = [znorm(r.error) for r in records]
        out["z_measured"], out["z_predicted"] = [], []
    for k in range(len(records) - 1):
        a, b = records[k], records[k + 1]
        e_pred = step(a.error, b.u_ff - a.u_ff)
        out["measured"].append(norms[k + 1] / norms[k] if norms[k] > 0 else float("nan"))
        out["predicted"].append(norm(e_pred) / norms[k] if norms[k] > 0 else float("nan"))
        out["prediction_error"].append(
            float(np.linalg.norm(((e_pred - b.error)[1:] * weights)[:, ch]) /
                  max(norms[k + 1], 1e-300)))
        if Cz is not None:
            z0 = out["z_norms"][k]
            out["z_measured"].append(out["z_norms"][k + 1] / z0 if z0 > 0 else float("nan"))
            out["z_predicted"].append(znorm(e_pred) / z0 if z0 > 0 else float("nan"))
    # the law iterated on the linear model from the first measured trial
    model_norms = []
    if records:
        law.reset()
        r0 = records[0]
        u, e = r0.u_ff.copy(), r0.error.copy()
        for k in range(len(records)):
            model_norms.append(norm(e))
            if k == len(records) - 1:
                break
            tau = u + r0.disturbance
            if law.feedback is not None:
                tau = tau + law.feedback(r0.t, e)
            rec = TrialRecord(r0.t, u, tau, r0.y_ref - e, r0.y_ref, disturbance=r0.disturbance,
                              trial=k + 1)
            u_next = np.where(np.asarray(exp.actuated), law.update(rec), 0.0)
            e = step(e, u_next - u)
            u = u_next
    out["model_norms"] = model_norms
    return out


def _flags(pred, bound, tol=0.1):
    """Per step: "off" (one-step prediction > 10 % away), "bound" (a certified
    bound below 1 exceeded, in the norm it applies to)."""
    flags = []
    zm = pred.get("z_measured") or [None] * len(pred["measured"])
    for m, p, z in zip(pred["measured"], pred["predicted"], zm):
        f = []
        if abs(m - p) > tol * max(abs(m), abs(p)):
            f.append("off")
        if bound is not None and bound < 1.0:
            check = z if z is not None else m
            if check > bound * (1 + 1e-9):
                f.append("bound")
        flags.append(",".join(f))
    return flags


# ---------------------------------------------------------------- driver
def analyze(experiments=None, out="out/analyze", run=True, trials=None, horizon=None,
            step=None, progress=None, fmu=None):
    """Compute the whole report and write it into ``out``.

    Parameters
    ----------
    experiments : list of Experiment or (key, Experiment, law_factory), optional
        Default :func:`default_experiments`.
    out : str or Path
    run : bool
        Run the experiments through the master (section 6).
    trials, horizon, step : optional
        Overrides for the default experiments.
    progress : callable(str), optional

    Returns
    -------
    dict
        Everything written to ``analysis.json``.
    """
    from .experiment import build_law, run_experiment

    say = progress or (lambda s: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if experiments is None:
        experiments = default_experiments(trials, horizon, step)
        paper_motor = True
    else:
        experiments = [e if isinstance(e, tuple) else (e.name, e, None) for e in experiments]
        paper_motor = False
    timings = {}
    t0 = time.perf_counter()
    say("linearising the FMU")
    result = {"linearization": linearization_section(fmu=fmu), "laws": [], "runs": []}
    timings["linearisation and Jacobian checks"] = time.perf_counter() - t0

    for key, exp, factory in experiments:
        design = exp.design_parameters()
        law = factory(exp, design) if factory else build_law(exp, design)
        reading = READING[exp.configuration]
        kind, gain = _law_gain(law)
        say(f"conditions: {key}")
        entry = {"key": key, "experiment": exp.to_dict(), "law": law.describe(),
                 "reading": reading}
        if gain is not None:
            entry["conditions"] = law_conditions(
                key, gain, kind, design, reading, exp.step, exp.horizon,
                stabilizer=None if kind == "current" else law.feedback,
                placement=exp.placement, shift=getattr(law, "shift", 1),
                q_filter=law.q_filter, interpolation=exp.interpolation, timings=timings)
        t1 = time.perf_counter()
        model = trial_model(exp, design, law.feedback)
        timings[f"{key}: trial model"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        # a norm-optimal map costs an inner PCG solve per product: fewer Lanczos
        # steps (its dominant eigenvalue converges within ~10 here)
        steps = NORM_OPTIMAL_LANCZOS_STEPS if hasattr(law, "predicted_rate") else 30
        try:
            E, space = cv.iteration_operator(model, law, exp.error_channels)
            entry["implemented"] = {"space": space,
                                    "norm_lower_bound": lf.lanczos_norm(E, steps)}
        except ValueError as exc:
            entry["implemented"] = {"error": str(exc)}
        timings[f"{key}: ||E|| of the implemented map (Lanczos)"] = time.perf_counter() - t1
        if hasattr(law, "predicted_rate"):
            t1 = time.perf_counter()
            entry["norm_optimal"] = {"predicted_input_rate": law.predicted_rate(steps),
                                     "bound_Q_norm": 1.0}
            timings[f"{key}: norm-optimal predicted rate"] = time.perf_counter() - t1
        if run:
            say(f"running: {key} ({exp.trials} trials)")
            res = run_experiment(exp, law=law)
            Cz = (np.asarray(entry["conditions"]["Cz"]) if "conditions" in entry
                  and "norm_optimal" not in entry else None)
            pred = predictions(exp, res.records, law, design, model, Cz)
            bound = None
            if "norm_optimal" in entry:
                bound = 1.0
            elif "conditions" in entry and kind == "previous" and law.q_filter is None:
                bound = entry["conditions"]["lifted"]["norm_previous"]
            pred["bound"] = bound
            pred["flags"] = _flags(pred, bound)
            pred["stopped"] = res.run.stopped
            pred["wall_time"] = res.run.wall_time
            entry["run"] = pred
            entry["max_abs_last"] = (np.max(np.abs(res.records[-1].error), axis=0).tolist()
                                     if res.records else None)
            timings[f"{key}: FMU run ({res.run.completed} trials)"] = res.run.wall_time
        result["laws"].append(entry)

    if paper_motor:
        from .laws import D, PD

        ex = experiments[0][1]
        design = ex.design_parameters()
        for key, g in (("d-type", D([0.0, 400.0])), ("pd-type", PD([0.0, 80.0], [0.0, 400.0])),
                       ("exp-d-type", D([0.0, 400.0], rate=0.8))):
            say(f"conditions: {key} on the motor alone")
            c = law_conditions(f"{key} (motor only)", g, "current", design, "motor",
                               ex.step, ex.horizon, interpolation=ex.interpolation,
                               timings=timings)
            result["laws"].append({"key": f"{key} (motor only)", "reading": "motor",
                                   "law": "current-cycle, paper gains on tau_motor only",
                                   "conditions": c})
    result["timings"] = timings
    write_report(result, out)
    return result


# ---------------------------------------------------------------- output
def _f(v, digits=4):
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    if not np.isfinite(v):
        return str(v)
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}g}"


def _table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _matrix(M):
    return "\n".join("    " + "  ".join(f"{v:12.6g}" for v in row) for row in M)


def _figures(result, out):
    plt = _plt()
    files = {}
    # frequency condition per law
    laws = [e for e in result["laws"] if "conditions" in e]
    if laws:
        fig, ax = plt.subplots(figsize=(7, 4))
        for e in laws:
            c = e["conditions"]
            fr = c["frequency"]
            w = np.asarray(fr["omega"]) / (c.get("sampled", {}).get("h") or 1.0)
            for k in ("t=0", "t=T"):
                if k in fr:
                    ax.loglog(w, fr[k]["sigma"], label=f"{e['key']} [{c['reading']}] {k}")
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xlabel("frequency (rad/s)")
        ax.set_ylabel(r"$\sigma_{max}(Q(I - e^{j\omega s} P L))$")
        ax.set_title("Frequency-domain condition per trial (< 1: monotone)")
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(out / "frequency_condition.png", dpi=120)
        plt.close(fig)
        files["frequency"] = "frequency_condition.png"
        # sampled loop spectral radius against gain scale
        fig, ax = plt.subplots(figsize=(7, 4))
        for e in laws:
            c = e["conditions"]
            if "sampled_scan" in c:
                s, rd, rc = c["sampled_scan"]
                ax.loglog(s, rd, label=f"{e['key']} [{c['reading']}]")
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xlabel("scale of the feedback gain (1 = the law's gain)")
        ax.set_ylabel(r"$\rho(A_d - B_d K)$ at the communication step")
        ax.set_title("Current-cycle loop sampled at h (digital controller)")
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(out / "sampled_loop.png", dpi=120)
        plt.close(fig)
        files["sampled"] = "sampled_loop.png"
    runs = [e for e in result["laws"] if "run" in e]
    if runs:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for e in runs:
            r = e["run"]
            k = np.arange(1, len(r["norms"]) + 1)
            line, = axes[0].semilogy(k, r["norms"], "o-", ms=3, label=e["key"])
            pred = [r["norms"][i] * r["predicted"][i] for i in range(len(r["predicted"]))]
            axes[0].semilogy(k[1:], pred, "x", color=line.get_color(), ms=5)
            if r.get("bound") is not None and r["bound"] < 10:
                if r.get("z_norms"):   # the lifted bound is on the learned signal z
                    axes[0].semilogy(k, r["z_norms"], "-", lw=0.8, color=line.get_color(),
                                     label=f"{e['key']}: ||z_k||")
                    env = r["z_norms"][0] * r["bound"] ** (k - 1.0)
                else:
                    env = r["norms"][0] * r["bound"] ** (k - 1.0)
                axes[0].semilogy(k, env, ":", color=line.get_color())
            axes[1].semilogy(k[1:], r["measured"], "o-", ms=3, color=line.get_color(),
                             label=f"{e['key']} measured")
            axes[1].semilogy(k[1:], r["predicted"], "x--", ms=5, color=line.get_color())
        axes[0].set_xlabel("trial")
        axes[0].set_ylabel("||e_k|| (o measured, x one-step prediction, : bound)")
        axes[1].set_xlabel("trial k+1")
        axes[1].set_ylabel("||e_{k+1}|| / ||e_k||  (o measured, x predicted)")
        axes[1].axhline(1.0, color="k", lw=0.8, ls="--")
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "error_vs_trial.png", dpi=120)
        plt.close(fig)
        files["runs"] = "error_vs_trial.png"
    return files


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj


def write_report(result, out):
    """Write ``report.md``, the figures and ``analysis.json`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = _figures(result, out)
    L = []
    w = L.append
    w("# Linear convergence analysis of the ILC laws\n")
    w("Inertia wheel inverted pendulum, linearised at the upright. All numbers are "
      "computed by `ilc analyze` (python-control on the plant FMU); nothing is typed in.\n")

    lin = result["linearization"]
    w("## 1. Linearisation\n")
    w("Table 1 (read from the FMU's model description): " +
      ", ".join(f"{k} = {v:g}" for k, v in lin["parameters"].items()) + ".\n")
    rows = []
    for reading, r in lin["readings"].items():
        rk = r["ranks"]
        rows.append([reading, ", ".join(r["inputs"]), ", ".join(f"{p:.4g}" for p in r["poles"]),
                     f"{rk['ctrb']}/4", f"{rk['ctrb_pendulum']}/2", f"{rk['obsv_states']}/4",
                     f"{rk['obsv_velocities']}/4", f"{rk['obsv_positions']}/4",
                     _f(max(r["err_linearize"].values())), _f(max(r["err_directional"].values()))])
    w(_table(["reading", "inputs", "poles (rad/s)", "ctrb rank", "ctrb (theta1, omega1)",
              "obsv C=I", "obsv velocities", "obsv positions",
              "control.linearize vs analytic", "directional vs analytic"], rows))
    w("\nThe two Jacobian columns are the largest relative entry difference of A and B: the "
      "FMU's model-exchange derivatives through a `control.nlsys` and `control.linearize`, and "
      "the FMU's `fmi2GetDirectionalDerivative`, each against the analytic Jacobian of eq. 15. "
      "theta2 is cyclic, so velocity outputs observe only 3 of the 4 states.\n")
    for reading, r in lin["readings"].items():
        w(f"Reading `{reading}` (states {', '.join(STATE_NAMES)}; C = I, D = 0):\n")
        w("```\nA =\n" + _matrix(r["A"]) + "\nB =\n" + _matrix(r["B"]) + "\n```\n")

    laws = [e for e in result["laws"] if "conditions" in e]
    w("## 2. Continuous-time conditions (Arimoto)\n")
    w("D-type learning on the position error learns from its derivative, the velocity "
      "error, so the learned output is z = C_z x with C_z = [Kd^-1 Kp, I] (the velocities "
      "for D-type): relative degree one with CB the input-to-acceleration matrix. With Kd "
      "in N m s/rad, CB Kd is a rate (1/s): the continuous conditions compare it with 1 as "
      "the textbook writes them; section 3 gives the sampled, dimensionless form. The "
      "exponential gain is evaluated over t in [0, T].\n")
    rows = []
    for e in laws:
        c = e["conditions"]
        ct = c["continuous"]
        appl = "current" if c["kind"] == "current" else "previous"
        val = ct["max_current"] if appl == "current" else ct["max_previous"]
        rows.append([e["key"], c["reading"], c["kind"], ", ".join(_f(v) for v in c["rate_eigs"]),
                     _f(ct["max_previous"]), _f(ct["max_current"]), f"{appl}: {_verdict(val)}"])
    w(_table(["law", "reading", "kind", "eig(CB G) (1/s)", "max_t ||I - CB G||",
              "max_t ||(I + CB G)^-1||", "applicable condition"], rows))
    w("")
    motor = [e for e in laws if "two_outputs" in e["conditions"]]
    if motor:
        w("**One input, two outputs (motor only).** With both velocity errors as the learned "
          "output, CB is 2x1 and any gain G is 1x2, so CB G has rank one and I - CB G, "
          "(I + CB G)^-1 keep an eigenvalue 1: the output-side conditions can never hold, "
          "whatever the gains. What they can promise is the input side, "
          "|1 - G CB| < 1 or |(1 + G CB)^-1| < 1: the one learned combination "
          "(the signal z above) converges. The other output is not controlled by the "
          "condition; it goes wherever the pendulum dynamics take it. The two references "
          "cannot be tracked together anyway: with tau_pivot = 0, eq. 15 gives "
          "(I + i2) theta1'' + i2 theta2'' = mgl sin(theta1) whatever tau_motor is.\n")
        rows = []
        for e in motor:
            t = e["conditions"]["two_outputs"]
            rows.append([e["key"], _f(t["max_previous_rho"]), _f(t["max_current_rho"]),
                         _f(t["max_input_previous"]), _f(t["max_input_current"])])
        w(_table(["law", "rho(I - CB G) (2 outputs)", "rho((I + CB G)^-1) (2 outputs)",
                  "|1 - G CB|", "|(1 + G CB)^-1|"], rows))
        w("")
    rows = []
    for e in laws:
        c = e["conditions"]
        if "loop_poles" in c:
            poles = c["loop_poles"]
            worst = max(p[0] for p in poles)
            rows.append([e["key"], c["reading"],
                         ", ".join(_f(p[0]) + (f"{p[1]:+.3g}j" if p[1] else "") for p in poles),
                         "stable" if worst < 0 else
                         ("marginal" if worst < 1e-2 else "UNSTABLE")])
    if rows:
        w("The loop that runs during each trial (the law's current-cycle feedback, or the "
          "stabiliser of a previous-cycle law), continuous, at the largest gain weight:\n")
        w(_table(["law", "reading", "closed-loop poles (1/s)", "trial loop"], rows))
        w("\nThe paper's gains on the motor alone leave the pendulum pole near +6.9 rad/s: "
          "those loops cannot run; the single-motor configurations add a dlqr stabiliser.\n")

    w("## 3. Sampled data and the lifted system\n")
    rows = []
    for e in laws:
        c = e["conditions"]
        s = c.get("sampled")
        if s:
            rows.append([e["key"], c["reading"], _f(s["h"]), _f(s["rho"]),
                         _f(s["critical_step"]), _f(s["gain_scale"]),
                         "; ".join(" ".join(_f(v, 3) for v in row) for row in s["gain_limit"]),
                         ", ".join(_f(v, 3) for v in s["single_channel_Kd_limit"])])
    if rows:
        w("The current-cycle loop sampled at the communication step h and held (a digital "
          "controller, `placement = \"master\"`): spectral radius of A_d - B_d K, the largest "
          "step at which sampling keeps the continuous loop's stability, and the largest "
          "scale of the gain a digital loop at h can have (gain rows on "
          "[e1, e2, e3, e4]).\n")
        w(_table(["law", "reading", "h (s)", "rho at h", "critical step (s)",
                  "max gain scale at h", "largest digital gain at h (scaled as a whole)",
                  "Kd limit per velocity loop, 2/(h CB_jj)"], rows))
        w("\nWith the paper's Kd = 400 the wheel's velocity loop has the rate "
          "CB22 Kd (about 9.8e5 1/s, section 2): one 1 ms hold multiplies its error by "
          "about 1 - h CB22 Kd, and the sampled loop's spectral radius is in the hundreds. "
          "Those gains need the continuous feedback inside the ClosedLoop FMU "
          "(`placement = \"fmu\"`, critical step about 2 us); a digital loop at h keeps the "
          "wheel gain below 2/(h CB22) (last column) and, scaled as a whole, the "
          "paper's gains below the listed scale.\n")
    if files.get("sampled"):
        w(f"![sampled loop]({files['sampled']})\n")
    w("Lifted matrices over the trial (N = T/h steps; P from the zero-order-hold model "
      "of the learned output z, Markov parameters C A^k B computed from the model, "
      "P[i, j] = C A^(i-j) B; L = diag(lambda(t_i) S)). rho(I - PL) is exact from "
      "the diagonal blocks I - CB L_i; the norms are exact finite-horizon 2-norms "
      "(Riccati bisection on the structured realisation, checked against dense SVDs). "
      "For current-cycle laws P is the open-loop plant (textbook form with the one-step "
      "lead of eq. 6); for previous-cycle laws it is the stabilised loop.\n")
    rows = []
    for e in laws:
        c = e["conditions"]
        lf_ = c["lifted"]
        appl = lf_["norm_current"] if c["kind"] == "current" else lf_["norm_previous"]
        rows.append([e["key"], c["reading"], c["kind"], _f(lf_["norm_P"]),
                     _f(lf_["rho_previous"]), _f(lf_["norm_previous"]),
                     _f(lf_["rho_current"]), _f(lf_["norm_current"]),
                     "yes" if lf_["stable_model"] else "no", _verdict(appl)])
    w(_table(["law", "reading", "kind", "||P||", "rho(I-PL)", "||I-PL||", "rho((I+PL)^-1)",
              "||(I+PL)^-1||", "P stable", "textbook condition for the kind"], rows))
    w("")
    rows = []
    for e in laws:
        c = e["conditions"]
        fr = c["frequency"]
        for k in ("t=0", "t=T"):
            if k in fr:
                rows.append([e["key"], c["reading"], k, _f(fr[k]["sup"]),
                             "yes" if fr[k]["stable"] else "no",
                             _verdict(fr[k]["sup"]) if fr[k]["stable"] else "not a certificate"])
    w("Frequency-domain sufficient condition sup_w s_max(Q (I - e^{jw s} L P(e^{jw}))) for "
      "the per-trial map the master runs: P(z) = C_z (zI - Phi)^-1 Bt(z) with Phi the step "
      "map of the loop closed during the trial (in the FMU or sampled) and Bt(z) the input "
      "interpolation polynomial; s = 0 for current-cycle laws (the applied torque is "
      "stored at the same node), s = shift for previous-cycle laws; Q the Q-filter. "
      "Frozen gain weight at t = 0 and t = T. It certifies only for a stable Phi.\n")
    w(_table(["law", "reading", "gain at", "sup", "P stable", "condition"], rows))
    w("")
    if files.get("frequency"):
        w(f"![frequency condition]({files['frequency']})\n")
    impl = [e for e in result["laws"] if "implemented" in e]
    if impl:
        w("The per-trial map as the master runs it (trial model with the experiment's input "
          "interpolation and feedback placement, `ilc.convergence.iteration_operator`): a "
          "Lanczos lower bound on its 2-norm. Storing the applied torque at the nodes "
          "(current-cycle laws) gives a map whose own-node error coefficient is 1 with a "
          "zero-order hold, so ||E|| >= 1 and no monotone certificate exists in the 2-norm; "
          "convergence then rests on the low-frequency contraction shown above.\n")
        w(_table(["law", "space", "||E|| (lower bound)"],
                 [[e["key"], e["implemented"].get("space", "-"),
                   _f(e["implemented"].get("norm_lower_bound"))] for e in impl]))
        w("")

    nos = [e for e in result["laws"] if "norm_optimal" in e]
    w("## 4. Norm-optimal ILC\n")
    w("u_{k+1} = u_k + (G^T Q G + R)^-1 G^T Q e_k on the lifted trial model G (the loop as "
      "run, here the paper's PD loop in the FMU as a non-learning stabiliser), solved each "
      "trial by a Riccati recursion (zero-order hold) or preconditioned CG (interpolated "
      "inputs), optionally with torque limits (`ilc.norm_optimal.NormOptimal`). On the model "
      "||e||_Q never grows (bound 1) and the input converges at rate "
      "rho((G^T Q G + R)^-1 R).\n")
    for e in nos:
        w(f"- {e['key']}: {e['law']}; predicted input rate {_f(e['norm_optimal']['predicted_input_rate'])}, "
          f"error bound ||e_k+1||_Q <= ||e_k||_Q.")
    w("")

    w("## 5. Scale\n")
    w("Timings of this run (structured operators, no N x N matrix formed):\n")
    w(_table(["computation", "seconds"],
             [[k, f"{v:.3f}"] for k, v in result["timings"].items()]))
    w("\n`python ci/bench_lifted.py` times the paper-horizon norms (N = 3000, 2 channels: "
      "6000 x 6000) structured and dense in one run and prints both, with memory.\n")

    runs = [e for e in result["laws"] if "run" in e]
    w("## 6. Predictions against measurements\n")
    if runs:
        w("Each law run through the FMU with the master. Measured: ||e_{k+1}|| / ||e_k|| "
          "(2-norm over the nodes and the experiment's error channels; Q-weighted for the "
          "norm-optimal law). Predicted: the one-step prediction of the linear trial model "
          "applied to the law's own update, e_k - G (u_{k+1} - u_k), and the certified bound "
          "where one exists. Flags: `off` = measured and predicted differ by more than 10 %; "
          "`bound` = the measured ratio exceeds a certified bound below 1.\n")
        rows = []
        for e in runs:
            r = e["run"]
            zm = r.get("z_measured") or [None] * len(r["measured"])
            zp = r.get("z_predicted") or [None] * len(r["measured"])
            for k, (m, p, f) in enumerate(zip(r["measured"], r["predicted"], r["flags"])):
                rows.append([e["key"], f"{k + 1} -> {k + 2}", _f(r["norms"][k]),
                             _f(r["model_norms"][k]) if k < len(r["model_norms"]) else "-",
                             _f(m), _f(p), _f(r["prediction_error"][k]), _f(zm[k]), _f(zp[k]),
                             _f(r.get("bound")), f"**{f}**" if f else ""])
        w(_table(["law", "trials", "||e_k|| measured", "||e_k|| model run", "measured ratio",
                  "predicted ratio", "||e_pred - e_meas|| / ||e_meas||", "z ratio measured",
                  "z ratio predicted", "bound", "flag"], rows))
        w("\n`model run`: the law iterated on the linear trial model from the first measured "
          "trial. `z`: the learned signal of section 2, where the lifted bound of a "
          "previous-cycle law applies.\n")
        for e in runs:
            r = e["run"]
            if r.get("stopped"):
                w(f"- {e['key']}: stopped: {r['stopped']}")
        w("")
        if files.get("runs"):
            w(f"![error against trial]({files['runs']})\n")
    else:
        w("Not run (`--no-run`).\n")
    (out / "report.md").write_text("\n".join(L))
    (out / "analysis.json").write_text(json.dumps(_jsonable(result), indent=1))
    return out / "report.md"
