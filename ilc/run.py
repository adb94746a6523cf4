"""``ilc run``: one experiment from options or a TOML file; traces, config, metrics.

The experiment starts from ``--config FILE`` (TOML or JSON, see
:mod:`ilc.experiment`) or ``--scenario NAME`` (a paper scenario or a
single-motor configuration) or the defaults; options given on the command
line override it.  Output folder: ``config.json`` (the validated
configuration), ``metrics.json`` (per-trial max/RMS errors, summary,
timings) and ``traces.npz`` or ``traces.csv`` (every completed trial).
A diverging run stops with a message, keeps its completed trials and
exits with status 3.
"""

import csv
import json
import sys
from pathlib import Path

import numpy as np

__all__ = ["save_traces", "experiment_from_args"]


def _gain_arg(text):
    """'400', '80,400' (pivot, motor) or a JSON 2x2 matrix."""
    text = text.strip()
    try:
        if text.startswith("["):
            return json.loads(text)
        parts = [float(p) for p in text.split(",")]
    except (ValueError, json.JSONDecodeError):
        raise ValueError(f"gain {text!r}: give a number, 'pivot,motor' or a JSON 2x2 "
                         f"matrix") from None
    return parts[0] if len(parts) == 1 else parts


def _mismatch_arg(text):
    out = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--mismatch item {item!r}: expected NAME=FACTOR")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--mismatch {name}: factor {value!r} is not a number") from None
    return out


_gain_arg.__name__ = "gain"
_mismatch_arg.__name__ = "mismatch"

LAW_OPTIONS = {"law": "type", "feedback": "feedback", "Kp": "Kp", "Kd": "Kd", "rate": "rate",
               "learn_Kp": "learn_Kp", "learn_Kd": "learn_Kd", "learn_rate": "learn_rate",
               "shift": "shift", "q_cutoff": "q_cutoff"}
TOP_OPTIONS = ("name", "configuration", "trials", "horizon", "step", "placement", "fmu",
               "tolerance", "interpolation", "torque_limit", "mismatch")


def base_experiment(config=None, scenario_name=None):
    """The experiment of a ``--config`` file or a ``--scenario`` name (None if neither)."""
    from .experiment import load_experiment
    from .scenarios import scenario

    if config and scenario_name:
        raise ValueError("give either --config or --scenario, not both")
    if config:
        return load_experiment(config)
    if scenario_name:
        return scenario(scenario_name)
    return None


def experiment_from_args(args):
    """The :class:`~ilc.experiment.Experiment` described by parsed options."""
    from .experiment import Experiment

    exp = base_experiment(args.config, args.scenario) or Experiment()
    changes = {k: getattr(args, k) for k in TOP_OPTIONS if getattr(args, k) is not None}
    law = {field: getattr(args, opt) for opt, field in LAW_OPTIONS.items()
           if getattr(args, opt) is not None}
    if law:
        changes["law"] = law
    if args.disturbance is not None:
        changes["disturbance"] = {"kind": args.disturbance}
    return exp.replace(**changes) if changes else exp


def save_traces(path, records, fmt="npz"):
    """Write the completed trials' traces.

    ``npz``: arrays ``t`` (N+1,), ``trial`` (K,), and ``u_ff``, ``tau``,
    ``disturbance`` (K, N+1, 2), ``y``, ``y_ref``, ``error`` (K, N+1, 4).
    ``csv``: one row per trial and node.
    """
    from .laws import INPUT_NAMES, OUTPUT_NAMES

    path = Path(path)
    if fmt == "npz":
        if records:
            arrays = {name: np.stack([getattr(r, name) for r in records])
                      for name in ("u_ff", "tau", "disturbance", "y", "y_ref", "error")}
            t = records[0].t
        else:
            arrays, t = {}, np.zeros(0)
        np.savez_compressed(path, t=t, trial=np.array([r.trial for r in records]), **arrays)
        return path
    if fmt != "csv":
        raise ValueError(f"format must be npz or csv, got {fmt!r}")
    header = (["trial", "t"] + [f"u_ff_{n[4:]}" for n in INPUT_NAMES] + list(INPUT_NAMES)
              + list(OUTPUT_NAMES) + [f"{n}_ref" for n in OUTPUT_NAMES]
              + [f"error{j}" for j in range(1, 5)])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in records:
            block = np.column_stack([np.full(r.t.size, r.trial), r.t, r.u_ff, r.tau, r.y,
                                     r.y_ref, r.error])
            w.writerows(block.tolist())
    return path


def add_parser(subparsers):
    p = subparsers.add_parser("run", help="run one ILC experiment (options or TOML) and "
                              "save traces, config and metrics")
    p.add_argument("--config", help="experiment file (TOML or JSON)")
    p.add_argument("--scenario", help="start from a named scenario: d-type, pd-type, "
                   "exp-d-type, single-motor (dlqr loop in the master), single-motor-fmu "
                   "(continuous LQR loop in the ClosedLoop FMU), single-motor-repeating, "
                   "single-motor-varying, single-motor-previous")
    p.add_argument("--out", default="out/run", help="output folder (default out/run)")
    p.add_argument("--format", choices=("npz", "csv"), default="npz", help="trace format")
    p.add_argument("--quiet", action="store_true", help="no per-trial progress")
    g = p.add_argument_group("experiment (override the file/scenario)")
    g.add_argument("--name")
    g.add_argument("--configuration", help="fully-actuated or single-motor")
    g.add_argument("--trials", type=int)
    g.add_argument("--horizon", type=float, help="trial length T (s)")
    g.add_argument("--step", type=float, help="communication step h (s)")
    g.add_argument("--placement", help="where the current-cycle feedback runs: fmu "
                   "(continuously in the ClosedLoop FMU; with --feedback lqr a continuous "
                   "lqr design) or master (sampled; with lqr a dlqr design at the step)")
    g.add_argument("--fmu", help="FMU path (default: the built plant/ClosedLoop FMU)")
    g.add_argument("--tolerance", type=float, help="FMU integrator tolerance")
    g.add_argument("--interpolation", type=int, help="input polynomial order 0, 1 or 2")
    g.add_argument("--torque-limit", dest="torque_limit", type=float,
                   help="divergence: torque limit (N m)")
    g.add_argument("--mismatch", type=_mismatch_arg,
                   help="FMU parameter factors vs the design model, e.g. i1=1.1,i2=1.1")
    g.add_argument("--disturbance", help="pivot disturbance: none, repeating or varying")
    law = p.add_argument_group("law")
    law.add_argument("--law", help="current, previous, combined, paper-steps or none")
    law.add_argument("--feedback", help="current-cycle feedback: pd, lqr (single-motor "
                     "stabiliser on theta1, omega1) or none")
    law.add_argument("--Kp", type=_gain_arg, help="feedback Kp: number, 'pivot,motor' or 2x2 JSON")
    law.add_argument("--Kd", type=_gain_arg, help="feedback Kd")
    law.add_argument("--n", "--rate", dest="rate", type=float,
                     help="exponential gain rate n of exp(n t) (eq. 10)")
    law.add_argument("--learn-Kp", dest="learn_Kp", type=_gain_arg, help="learning Kp")
    law.add_argument("--learn-Kd", dest="learn_Kd", type=_gain_arg, help="learning Kd")
    law.add_argument("--learn-rate", dest="learn_rate", type=float)
    law.add_argument("--shift", type=int, help="previous-cycle time shift (steps)")
    law.add_argument("--q-cutoff", dest="q_cutoff", type=float, help="Q-filter cut-off (rad/s)")
    p.set_defaults(func=_cmd)


def _cmd(args):
    from .experiment import run_experiment
    from .metrics import ERROR_NAMES

    exp = experiment_from_args(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(exp.to_dict(), indent=2))

    def progress(rec):
        if not args.quiet:
            m = np.max(np.abs(rec.error), axis=0)
            print(f"[{exp.name}] trial {rec.trial}/{exp.trials}  "
                  + "  ".join(f"{n} {v:.3e}" for n, v in zip(ERROR_NAMES, m)), flush=True)

    res = run_experiment(exp, progress=progress)
    save_traces(out / f"traces.{args.format}", res.records, args.format)
    (out / "metrics.json").write_text(json.dumps(res.metrics(), indent=2))
    s = res.summary
    print(f"{res.run.completed} trials in {res.run.wall_time:.2f} s; last trial max position "
          f"error {s.get('max_position', float('nan')):.3g} rad, max velocity error "
          f"{s.get('max_velocity', float('nan')):.3g} rad/s; wrote {out}")
    if res.run.stopped:
        print(f"ilc run: stopped: {res.run.stopped} (kept {res.run.completed} completed "
              f"trials)", file=sys.stderr)
        return 3
    return 0
