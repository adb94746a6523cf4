"""The public API for master scripts: resolve, pickle, run; laws from the registry; the CLI face."""

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ilc
from ilc.analysis import TrialModel, iteration_operator
from ilc.cli import main
from ilc.errors import ConfigurationError
from ilc.laws import LearningLaw, LiftedParts, register_law

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parent.parent


def test_resolve_pickle_run():
    # the "done when" script
    exp = ilc.scenario("pd-type").replace(trials=3)
    problem = exp.resolve()
    again = pickle.loads(pickle.dumps(problem))
    assert again is not None
    result = ilc.run_experiment(again)
    assert len(result.metrics) == 3
    last = result.metrics[-1].max_abs_error
    assert len(last) == 4 and max(last) < 1e-5
    assert result.metrics[-1].rms_error[0] <= last[0]
    # the pickled problem runs exactly like the original
    direct = ilc.run_experiment(problem)
    assert direct.metrics[-1].max_abs_error == last


def test_problem_is_plain_frozen_data():
    problem = ilc.scenario("single-motor-varying", trials=2, horizon=0.5).resolve()
    assert problem.actuation is ilc.Actuation.MOTOR
    assert problem.fmu_parameters["i1"] == pytest.approx(1.1 * problem.design["i1"])
    assert problem.reference.shape == (problem.n_steps + 1, 4)
    with pytest.raises(ValueError):
        problem.reference[0, 0] = 1.0           # read-only arrays
    with pytest.raises(AttributeError):
        problem.feedback = None                 # frozen
    d1, d2 = problem.disturbance_signal(1), problem.disturbance_signal(2)
    assert not np.allclose(d1, d2) and np.array_equal(d1, problem.disturbance_signal(1))


def test_replace_with_dotted_keys_and_law_types():
    exp = ilc.scenario("pd-type").replace(trials=2, **{"law.Kd": 200, "mismatch.i1": 1.2})
    assert exp.law.Kd == 200 and exp.law.Kp == 80.0 and exp.mismatch == {"i1": 1.2}
    prev = ilc.scenario("single-motor-previous")
    assert prev.law.options["learn_Kd"] == [[0.0, 0.0], [-10.0, 0.0]]
    # switching the law type drops the old law's own options
    cur = prev.replace(**{"law.type": "current"})
    assert cur.law.options == {}
    with pytest.raises(ConfigurationError, match=r"\[law\] learn_Kp"):
        ilc.scenario("pd-type").replace(law={"learn_Kp": 3.0})
    with pytest.raises(ConfigurationError, match="law.type must be one of"):
        ilc.scenario("pd-type").replace(**{"law.type": "magic"})


def test_norm_optimal_from_toml_and_from_ilc_run(tmp_path):
    cfg = tmp_path / "no.toml"
    cfg.write_text('name = "no"\ntrials = 3\nhorizon = 0.5\ninterpolation = 0\n'
                   '[law]\ntype = "norm-optimal"\nKp = 80\nKd = 400\nq = [1.0, 1.0, 0.1, 0.1]\n'
                   'r = 1e-9\n')
    exp = ilc.load_experiment(cfg)
    assert exp.law.options == {"q": [1.0, 1.0, 0.1, 0.1], "r": 1e-9, "torque_limits": None}
    res = ilc.run_experiment(exp)
    e1 = [m.max_abs_error[0] for m in res.metrics]
    assert res.run.stopped is None and e1[-1] < 0.5 * e1[0]      # learning
    out = tmp_path / "run"
    assert main(["run", "--scenario", "pd-type", "--law", "norm-optimal", "--law-option",
                 "r=1e-9", "--trials", "2", "--horizon", "0.5", "--out", str(out),
                 "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["law"].startswith("norm-optimal") and len(metrics["per_trial"]) == 2


@register_law
class HalfStep(LearningLaw):
    """A law defined outside the package: half of the stored current-cycle torque.

    Parameters
    ----------
    feedback : Gain
        The current-cycle feedback.
    fraction : float
        Share of the applied feedback torque learnt (option ``fraction``).
    """

    type = "test-half-step"
    options = {"fraction": 0.5}
    needs_feedback = True

    def __init__(self, feedback, fraction):
        self.feedback, self.fraction = feedback, fraction

    @classmethod
    def validate_options(cls, options, actuation):
        if not 0 < options["fraction"] <= 1:
            raise ConfigurationError(f"law.fraction must be in (0, 1], got {options['fraction']}")

    @classmethod
    def from_problem(cls, problem):
        return cls(problem.feedback, problem.law.options["fraction"])

    def update(self, record):
        return record.u_ff + self.fraction * record.u_fb

    def lifted_parts(self):
        return LiftedParts(stored_feedback=ilc.Gain(self.fraction * self.feedback.K,
                                                    self.feedback.rate))


def test_a_law_is_one_class():
    # registered in this file only: usable from a configuration, the run and the analysis
    exp = ilc.scenario("pd-type", trials=3, horizon=0.5,
                       law={"type": "test-half-step", "fraction": 0.5})
    res = ilc.run_experiment(exp)
    e = [m.max_abs_error[0] for m in res.metrics]
    assert res.run.stopped is None and e[2] < e[0]
    with pytest.raises(ConfigurationError, match="law.fraction"):
        exp.replace(**{"law.fraction": 2.0})
    problem = exp.replace(horizon=0.05, step=0.01).resolve()
    law = ilc.experiment.build_law(problem)
    op, space = iteration_operator(problem.trial_model(), law)
    # on the linear model one trial maps the error e to e - G L e, L the stored half torque
    model = problem.trial_model()
    e = np.random.default_rng(0).standard_normal(4 * problem.n_steps)
    du = np.zeros((problem.n_steps + 1, 2))
    du[1:] = 0.5 * (e.reshape(-1, 4) @ problem.feedback.K.T)
    assert space == "error"
    assert np.allclose(op @ e, e - model.G @ du.ravel(), atol=1e-12 * np.abs(e).max())
    other = TrialModel(ilc.upright_model(problem.design), problem.step, problem.n_steps,
                       ilc.Gain(0.5 * problem.feedback.K), "fmu", 2)
    with pytest.raises(ConfigurationError, match="does not apply"):
        iteration_operator(other, law)    # the model must run the law's own feedback


def test_cli_errors_are_one_line_with_exit_codes(tmp_path, capsys, monkeypatch):
    assert main(["run", "--scenario", "no-such"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "invalid choice" in err[0] and "no-such" in err[0]
    assert main(["run", "--trials", "0", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == \
        "ilc run: error: trials must be positive, got 0"
    assert main(["run", "--fmu", str(tmp_path / "missing.fmu"), "--out", str(tmp_path)]) == 5
    assert "FMU not found" in capsys.readouterr().err
    with pytest.raises(ConfigurationError):
        main(["run", "--trials", "0", "--debug"])          # --debug: the traceback
    monkeypatch.setenv("PATH", str(tmp_path))               # no cmake on the path
    monkeypatch.setenv("ILC_BUILD_DIR", str(tmp_path / "build"))
    assert main(["build-fmu"]) == 4
    assert "building the FMUs needs cmake, make" in capsys.readouterr().err


def test_example_master_script_runs():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "gain_sweep.py"), "--trials",
                        "2", "--horizon", "0.3"], capture_output=True, text=True, env=env,
                       timeout=300, check=True)
    rows = [line for line in r.stdout.splitlines() if line.startswith(("pd Kd", "norm"))]
    assert len(rows) == 4 and "stopped" not in r.stdout
    errors = [float(v) for v in rows[2].split()[-4:]]     # Kd = 400
    assert max(errors) < 1e-3
