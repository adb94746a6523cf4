"""The hardware configuration of the single-motor pendulum (issue 13, items 2, 3 and 5).

A 1 kHz dlqr with a zero-order hold and a one-sample delay, encoders, seeded
measurement noise per trial, torque and wheel-speed limits, held feedforward
samples, a feasible swing, the initial-state policy; the held norm-optimal law
with its Q-filter edges, the learned first node and the torque projection.
"""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import sosfiltfilt

import ilc
from ilc.errors import ConfigurationError
from ilc.experiment.signals import free_wheel, swing
from ilc.laws import HardwareNormOptimal, QFilter, SampledDelayedModel, TrialRecord
from ilc.plant.model import derived_constants

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parents[1]


def run(key, **changes):
    exp = ilc.scenario(key).replace(**changes) if changes else ilc.scenario(key)
    return ilc.run_experiment(exp, keep_traces="all")


def theta1_errors(result):
    return [m.max_abs_error[0] for m in result.metrics]


def weighted_norms(result, law):
    """The law's own error norm ||e||_W of each trial (true errors, t_1..t_N)."""
    w = law.q
    return [float(np.sqrt(np.sum(w * rec.error[1:] ** 2))) for rec in result.records]


def test_noise_free_hardware_learns_below_1e5_within_20_trials_with_a_monotone_norm():
    res = run("hardware-noise-free")
    p = res.problem
    assert p.sampling.delay == 1 and p.sampling.period == 1 and p.interpolation == 0
    assert res.run.stopped is None and res.run.completed == 20
    errors = theta1_errors(res)
    assert min(errors) <= 1e-5
    law = ilc.experiment.build_law(p)
    norms = weighted_norms(res, law)
    # the norm the law is designed in decreases every trial until round-off level
    assert all(b <= a * (1 + 1e-6) + 1e-12 for a, b in zip(norms, norms[1:], strict=False))
    assert norms[-1] < 1e-3 * norms[0]
    hw = p.hardware
    for rec in res.records:
        assert np.max(np.abs(rec.tau[:, 1])) <= hw.motor_torque_limit
        assert np.max(np.abs(rec.y[:, 3])) <= hw.wheel_speed_limit


def test_noisy_hardware_after_50_trials_and_within_the_limits():
    res = run("hardware")
    p = res.problem
    assert p.hardware.noise[0] == 1e-4 and p.hardware.counts_theta2 == 4096
    assert res.run.stopped is None and res.run.completed == 50
    assert theta1_errors(res)[-1] <= 5e-4
    assert max(theta1_errors(res)[10:]) <= 5e-4
    for rec in res.records:
        assert np.max(np.abs(rec.tau[:, 1])) <= p.hardware.motor_torque_limit
        assert np.max(np.abs(rec.y[:, 3])) <= p.hardware.wheel_speed_limit
        # the rig's sensors: the law learnt from the measured error, not the true one
        assert not np.array_equal(rec.measured_error, rec.error)


def test_without_a_q_filter_the_noise_drives_the_motor_into_its_limit():
    """The Q-filter is what keeps the learnt noise out of the motor: without it the
    applied torque crosses the limit within a few trials and the guard stops the run."""
    res = ilc.run_experiment(ilc.scenario("hardware").replace(trials=10, **{"law.q_cutoff": None}),
                             keep_traces="none")
    assert res.run.stopped is not None and "exceeds the motor's limit" in res.run.stopped


def test_noise_is_a_new_seeded_realisation_every_trial_and_measurement_quantises():
    p = ilc.scenario("hardware").resolve()
    n1, n2 = p.noise(1), p.noise(2)
    assert n1.shape == (p.t.size, 4) and not np.array_equal(n1, n2)
    np.testing.assert_array_equal(n1, p.noise(1))
    assert abs(np.std(n1[:, 0]) / 1e-4 - 1) < 0.1 and not n1[:, 1].any()
    y = np.zeros((p.t.size, 4))
    y[:, 0] = 0.3 * p.hardware.quantum()[0]      # below half a count: reads 0 (+ noise)
    np.testing.assert_allclose(p.measure(y, 1), n1)
    assert ilc.scenario("hardware-noise-free").resolve().noise(1) is None


def test_random_initial_state_policy_starts_each_trial_from_its_draw():
    exp = ilc.scenario("hardware-noise-free").replace(
        trials=2, **{"hardware.x0_policy": "random", "hardware.x0_sigma": [1e-3, 0, 0, 0],
                     "hardware.wheel_prespin": 50.0})
    p = exp.resolve()
    assert p.x0[3] == 50.0
    x1, x2 = p.initial_state(1), p.initial_state(2)
    assert x1[0] != x2[0] and x1[3] == x2[3] == 50.0
    res = ilc.run_experiment(p, keep_traces="all")
    for rec, x in zip(res.records, (x1, x2), strict=True):
        np.testing.assert_allclose(rec.y[0], x, atol=1e-15)


def test_swing_reference_is_at_rest_at_both_ends_and_within_the_motor_limits():
    p = ilc.scenario("hardware").resolve()
    t = p.t
    th, om = swing(t, 0.1)
    assert abs(th[0]) < 1e-15 and abs(th[-1]) < 1e-15 and abs(om[0]) < 1e-15
    assert abs(np.trapezoid(th, t)) < 1e-6
    inertia, mgl, _ = derived_constants(p.fmu_parameters)
    alpha = np.gradient(om, t)
    tau = mgl * np.sin(th) - inertia * alpha            # inverse dynamics of the rig's model
    _, om2 = free_wheel(t, th, om, p.fmu_parameters)
    assert np.max(np.abs(tau)) < 0.7 * p.hardware.motor_torque_limit
    assert np.max(np.abs(om2)) < 0.7 * p.hardware.wheel_speed_limit
    assert abs(om2[-1]) < 1e-3 * np.max(np.abs(om2))    # the wheel ends the trial at rest


def test_q_filter_edges_do_not_drift_the_trial_start():
    """Applied every trial, scipy's short default pad moved u(t0) (issue 13: to 0.089 N m);
    the long odd extension keeps a smooth signal's edge values."""
    t = np.arange(3001) * 1e-3
    u0 = 0.05 + 0.02 * t + 0.03 * np.sin(3 * t)
    q = QFilter(300.0)
    old, new = u0.copy(), u0.copy()
    for _ in range(200):
        old = sosfiltfilt(q.sos(1e-3), old)
        new = q(t, new[:, None])[:, 0]
    assert abs(old[0] - u0[0]) > 1e-2                 # what the old filter did
    assert abs(new[0] - u0[0]) < 2e-5
    qz = QFilter(300.0, edge="zero").matrix(401, 1e-3)
    np.testing.assert_allclose(qz, qz.T, atol=1e-15)  # lifted symmetric, ||Q|| <= 1
    assert np.linalg.norm(qz, 2) <= 1 + 1e-12
    with pytest.raises(ConfigurationError, match="edge"):
        QFilter(300.0, edge="reflect")


def test_noise_at_the_trial_start_is_filtered_by_the_lifted_symmetric_q():
    """Odd-extension edges pass the endpoint sample unfiltered: the noise the law learns
    there accumulates in u_ff(t0) until the motor saturates at t = 1 ms; Q = F F^T does not."""
    noisy = {"trials": 20, "hardware.noise": [3e-4, 0.0, 2e-3, 0.0]}
    odd = ilc.run_experiment(ilc.scenario("hardware").replace(**noisy, **{"law.q_edge": "odd"}),
                             keep_traces="none")
    assert odd.run.stopped is not None and "t=0.001 s exceeds the motor's limit" in odd.run.stopped
    zero = ilc.run_experiment(ilc.scenario("hardware").replace(**noisy), keep_traces="last")
    assert zero.run.stopped is None
    assert abs(zero.records[-1].u_ff[0, 1]) < 5e-3
    assert zero.metrics[-1].max_abs_error[0] <= 5e-4


def short_law(**kw):
    p = ilc.scenario("hardware-noise-free").replace(horizon=0.2).resolve()
    model = SampledDelayedModel(p.design, p.step, p.n_steps, p.feedback, delay=1)
    return p, model, HardwareNormOptimal(model, feedback=p.feedback, **kw)


def test_the_first_node_is_learnt_and_the_iteration_contracts():
    p, model, law = short_law(q=[1.0, 0.0, 1e-4, 0.0], r=1e-9, beta=0.5,
                              q_filter=QFilter(300.0))
    # the implemented delayed loop (K_prev on the pending output included) is stable, not
    # at 1 to round-off: the free wheel's eigenvalues 1 are outside the loop
    assert model.loop_radius < 0.99 and list(model.loop_states) == [0, 2, 4]
    e = np.zeros((model.n, 4))
    e[0, 0] = 1e-6                                     # only e(t1)
    assert law.step(e)[0] != 0                         # u(t0) is driven by e(t1)
    G = model.matrix()
    np.testing.assert_allclose(G @ np.arange(model.n + 1.0), model.G.matvec(np.arange(
        model.n + 1.0)), rtol=1e-12, atol=1e-18)
    assert np.all(G[:, -1] == 0)                       # u(t_N) never acts under the hold
    M = law.iteration_matrix()[:-1, :-1]
    assert abs(M[0, 0]) < 1                            # no eigenvalue 1 at node 0
    assert np.max(np.abs(np.linalg.eigvals(M))) < 1


def test_the_delayed_model_is_the_runner_s_loop():
    """G predicts the FMU's response to a small feedforward change (delay, hold, gain); the
    ideal actuator: friction is not in the learning model (the law learns it as a disturbance)."""
    p = ilc.scenario("hardware-noise-free").replace(horizon=0.2, mismatch={},
                                                    **{"hardware.actuator": False}).resolve()
    assert p.feedback.has_previous_output           # the dlqr's gain on the delay state
    model = SampledDelayedModel(p.design, p.step, p.n_steps, p.feedback, delay=1)
    du = 1e-6 * np.sin(np.arange(p.t.size) * 0.3)
    with ilc.experiment.run.make_runner(p) as runner:
        u = np.zeros((p.t.size, 2))
        base = runner.run_trial(u, p.reference).y
        u[:, 1] = du
        moved = runner.run_trial(u, p.reference).y
    predicted = model.G.matvec(du).reshape(model.n, 4)
    np.testing.assert_allclose(moved[1:] - base[1:], predicted, atol=1e-4 * np.max(
        np.abs(predicted)))


def test_the_projection_keeps_the_feedforward_inside_the_torque_limit():
    p, model, law = short_law(torque_limit=0.01)
    t = p.t
    y_ref = np.zeros((t.size, 4))
    y_ref[:, 0] = 1e-2
    rec = TrialRecord(t, np.zeros((t.size, 2)), np.zeros((t.size, 2)), np.zeros((t.size, 4)),
                      y_ref)
    u = law.update(rec)
    assert np.max(np.abs(u[:, 1])) == pytest.approx(0.01) and not u[:, 0].any()
    assert law.projected[-1] > 0


@pytest.mark.parametrize("change, words", [
    ({"configuration": "fully-actuated", "reference.kind": "paper", "law.feedback": "pd"},
     "hardware.enabled"),
    ({"interpolation": 2}, "interpolation = 0"),
    ({"hardware.sample_period": 1.5e-3}, "hardware.sample_period"),
    ({"hardware.delay": 2}, "hardware.delay"),
    ({"hardware.noise": [1e-4, 0.0]}, "hardware.noise"),
    ({"hardware.x0_policy": "sometimes"}, "hardware.x0_policy"),
    ({"hardware.enabled": 1}, "hardware.enabled"),
    ({"law.beta": 1.5}, "law.beta"),
    ({"law.q_edge": "wrap"}, "law.q_edge"),
])
def test_bad_hardware_configuration_is_named(change, words):
    with pytest.raises(ConfigurationError, match=words.replace(".", r"\.")):
        ilc.scenario("hardware").replace(**change)


def test_the_rig_runs_on_the_fmu_s_actuator_model():
    p = ilc.scenario("hardware").resolve()
    assert p.fmu_parameters["actuator_model"] == 1.0
    assert p.fmu_parameters["motor_torque_limit"] == p.hardware.motor_torque_limit
    ideal = ilc.scenario("hardware").replace(**{"hardware.actuator": False}).resolve()
    assert "actuator_model" not in ideal.fmu_parameters


def test_the_hardware_law_needs_the_hardware_table():
    exp = ilc.scenario("single-motor").replace(**{"law.type": "hardware-norm-optimal"})
    with pytest.raises(ConfigurationError, match="hardware"):
        ilc.run_experiment(exp)
    slow = ilc.scenario("hardware").replace(**{"hardware.sample_period": 2e-3})
    with pytest.raises(ConfigurationError, match="sample_period"):
        ilc.run_experiment(slow)


def test_the_cli_runs_the_hardware_scenario(tmp_path, capsys):
    from ilc.cli import main

    rc = main(["run", "--scenario", "hardware", "--trials", "3", "--out", str(tmp_path / "o"),
               "--quiet"])
    assert rc == 0, capsys.readouterr().err
    # config.json carries the [hardware] table: the run repeats bit for bit (seeded noise)
    rc = main(["run", "--config", str(tmp_path / "o" / "config.json"), "--out",
               str(tmp_path / "again"), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    first, again = (json.loads((tmp_path / d / "metrics.json").read_text())["per_trial"]
                    for d in ("o", "again"))
    assert [t["max_abs_error"] for t in first] == [t["max_abs_error"] for t in again]


@pytest.mark.slow
def test_500_noisy_trials_do_not_drift():
    spec = importlib.util.spec_from_file_location("soak", ROOT / "ci" / "soak_hardware.py")
    soak = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(soak)
    rows = soak.soak(500, 300.0, "zero", 1e-4, 1500.0)
    assert len(rows) == 10
    assert all(r["worst_err"] <= 5e-4 for r in rows[1:])
    hf = [r["hf_rms"] for r in rows[1:]]
    assert max(hf[-3:]) <= 1.5 * max(hf[:3])          # bounded: no growth over the trials
    assert all(r["max_tau"] <= 0.3 and r["max_wheel"] <= 600 for r in rows)


@pytest.mark.parametrize("plan, size", [("hardware-noise-q", 12), ("hardware-uncertainty", 128)])
def test_the_hardware_plans_expand_into_valid_experiments(plan, size):
    from ilc.batch.plan import load_plan

    planned = load_plan(ROOT / "examples" / "plans" / f"{plan}.toml").expand()
    assert len(planned) == size
    for p in planned[:: max(1, size // 8)]:
        assert p.experiment.hardware.enabled
        p.experiment.resolve()


def test_the_python_and_native_loops_run_the_rig_bit_for_bit(monkeypatch):
    exp = ilc.scenario("hardware").replace(
        trials=3, **{"hardware.x0_policy": "random", "hardware.x0_sigma": [1e-4, 0, 1e-3, 0]})
    runs = {}
    for loop in ("native", "python"):
        monkeypatch.setenv("ILC_TRIAL_LOOP", loop)
        res = ilc.run_experiment(exp, keep_traces="all")
        runs[loop] = res.records
    for a, b in zip(runs["native"], runs["python"], strict=True):
        np.testing.assert_array_equal(a.y, b.y)
        np.testing.assert_array_equal(a.tau, b.tau)


def _wrong(default):
    if isinstance(default, bool):
        return [1, 0.0, "yes", [True], {"a": 1}]
    if isinstance(default, str):
        return [True, 5, 1.5, [1.0], {"a": 1}]
    if isinstance(default, list):
        return [True, 5, "text", [], [float("nan")] * 4, [True] * 4, [-1.0] * 4]
    return [True, "text", [1.0, 2.0], {"a": 1}, float("nan"), float("inf"), -1e300]


def test_every_hardware_field_refuses_every_wrong_type():
    """The [hardware] table's matrix, derived from the dataclass (as test_cli_abuse does for
    the other tables): each field, each wrong type, one ConfigurationError naming it."""
    import dataclasses

    from ilc.experiment import HardwareConfig

    base = ilc.scenario("hardware").to_dict()
    bad = []
    for f in dataclasses.fields(HardwareConfig):
        default = getattr(HardwareConfig(), f.name)
        for v in _wrong(default):
            if f.name == "wheel_prespin" and v == -1e300:
                continue                                  # any finite speed is a start
            data = {**base, "hardware": {**base["hardware"], f.name: v}}
            try:
                ilc.Experiment.from_dict(data)
                bad.append(f"{f.name}={v!r}: accepted")
            except ConfigurationError as exc:
                if f.name not in str(exc) or "\n" in str(exc):
                    bad.append(f"{f.name}={v!r}: {exc}")
    assert not bad, "\n".join(bad)


def test_the_guard_watches_the_motor_and_the_wheel_not_the_pivot_disturbance():
    p = ilc.scenario("hardware").resolve()
    guard = p.guard()
    t = p.t
    tau = np.zeros((t.size, 2))
    tau[:, 0] = 0.5                                   # a pivot disturbance above the motor limit
    tau[:, 1] = 0.1
    y = np.zeros((t.size, 4))
    assert guard.check(TrialRecord(t, np.zeros_like(tau), tau, y, y), []) is None
    tau[7, 1] = 0.31
    assert "motor's limit" in guard.check(TrialRecord(t, np.zeros_like(tau), tau, y, y), [])
    tau[7, 1] = 0.1
    y[9, 3] = 601.0
    assert "wheel speed" in guard.check(TrialRecord(t, np.zeros_like(tau), tau, y, y), [])
