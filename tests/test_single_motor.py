"""The real single-motor pendulum: dlqr loop in the master, 10 % inertia mismatch."""

import numpy as np
import pytest

from ilc.experiment import build_feedback, make_runner, run_experiment
from ilc.linearize import upright_model
from ilc.master import check_sampled_loop
from ilc.scenarios import disturbance_signal, single_motor_experiment


def test_lqr_loop_stable_on_design_and_mismatched_model():
    exp = single_motor_experiment()
    design = exp.design_parameters()
    gain = build_feedback(exp, design)
    assert not gain.K[0].any()                       # nothing on the pivot
    assert gain.K[1, 1] == 0 and gain.K[1, 3] == 0   # wheel free
    for params in (design, exp.fmu_parameters(design)):
        rho = check_sampled_loop(upright_model(params, actuation="motor"), gain, exp.step,
                                 actuation=[1])
        assert rho <= 1 + 1e-9                       # wheel modes marginal, pendulum stable
    assert exp.fmu_parameters(design)["i1"] == pytest.approx(1.1 * design["i1"])


@pytest.mark.parametrize("key", ["single-motor", "single-motor-previous"])
def test_theta1_error_below_1e4_within_10_trials(key):
    exp = single_motor_experiment(key)
    assert exp.mismatch == {"i1": 1.1, "i2": 1.1} and exp.trials == 10
    res = run_experiment(exp)
    assert res.run.stopped is None
    s = res.summary
    assert s["first_position_below"] is not None and s["first_position_below"] <= 10
    assert s["max_position"] <= 1e-4
    e1 = [m["max_abs"][0] for m in res.per_trial]
    assert e1[-1] < 1e-2 * e1[0]                    # learning, not luck
    for rec in res.records:                          # the pivot is never actuated
        assert not rec.u_ff[:, 0].any()
        np.testing.assert_array_equal(rec.tau[:, 0], rec.disturbance[:, 0])


def test_repeating_disturbance_is_learnt_varying_is_not():
    rep = run_experiment(single_motor_experiment("single-motor-repeating", trials=6))
    var = run_experiment(single_motor_experiment("single-motor-varying", trials=6))
    assert rep.run.stopped is None and var.run.stopped is None
    assert rep.summary["max_position"] <= 1e-5
    # a disturbance changing every trial limits the error to the loop's rejection
    assert 1e-6 < var.summary["max_position"] < 1e-3
    d = rep.records[0].disturbance[:, 0]
    assert np.max(np.abs(d)) == pytest.approx(0.05, rel=1e-3)
    fn = disturbance_signal(var.experiment, var.records[0].t)
    assert not np.allclose(fn(1), fn(2))


def test_single_motor_refuses_pivot_gains_and_fmu_lqr():
    with pytest.raises(ValueError, match="pivot row"):
        single_motor_experiment(law=dict(feedback="pd", Kp=[5.0, 0.0]))
    with pytest.raises(ValueError, match="placement"):
        single_motor_experiment(placement="fmu")
    with pytest.raises(ValueError, match="reference.kind"):
        single_motor_experiment(reference=dict(kind="paper"))


def test_mismatch_reaches_the_fmu():
    exp = single_motor_experiment(trials=1, horizon=0.5)
    t = exp.time_grid()
    from ilc.scenarios import reference

    y_ref = reference(exp, t)
    u = np.zeros((t.size, 2))
    ys = []
    for mismatch in ({}, {"i1": 1.1, "i2": 1.1}):
        e = exp.replace(mismatch=mismatch)
        with make_runner(e) as runner:
            assert runner.parameters.get("i1", e.design_parameters()["i1"]) == \
                pytest.approx(e.fmu_parameters()["i1"])
            ys.append(runner.run_trial(u, y_ref).y)
    assert np.max(np.abs(ys[0][:, 0] - ys[1][:, 0])) > 1e-6
