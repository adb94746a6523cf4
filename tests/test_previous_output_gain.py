"""The sampled controller's gain on its own previous output (``Gain.K_prev``).

``delayed_dlqr`` designs the rig's stabiliser on ``z = [theta1, omega1, u_prev]``; the loop
that runs must be that optimum, ``c_i = K e_i - K_prev c_{i-1}``: in the gain, in both trial
loops, in the law's design model and in the sampled-loop check.
"""

import copy
import pickle

import control
import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import ilc
from ilc.analysis.sampled import check_sampled_loop, sampled_loop_radius, zoh
from ilc.errors import ConfigurationError
from ilc.experiment.run import make_runner
from ilc.fmi import fmu_path
from ilc.laws.hardware import MOTOR, SampledDelayedModel, delayed_dlqr
from ilc.laws.operators import Gain
from ilc.master import TrialRunner, time_grid
from ilc.master import native as native_module
from ilc.master.runner import SampledFeedback
from ilc.plant import CLOSED_LOOP, PLANT
from ilc.plant.model import jacobian, plant_parameters
from ilc.plant.vocabulary import Actuation

H = 1e-3
Q_W, R_W = (1e2, 0.1), 1e-2
PENDULUM = [0, 2]                    # theta1, omega1
K_HAND = np.array([[0.0, 0.0, 0.0, 0.0], [-70.0, 0.0, -3.4, 0.0]])


def augmented(design):
    """The delayed, held pendulum ``z = [theta1, omega1, u_prev]`` (as the design writes it)."""
    A, B = jacobian(design, actuation=Actuation.MOTOR)
    Ad, Bd = zoh(A[np.ix_(PENDULUM, PENDULUM)], B[PENDULUM], H)
    return (np.block([[Ad, Bd], [np.zeros((1, 3))]]), np.vstack([np.zeros((2, 1)), [[1.0]]]),
            np.diag([*Q_W, R_W]), np.atleast_2d(R_W))


# ------------------------------------------------------------------------ the gain
def test_the_gain_carries_a_validated_previous_output_gain():
    plain = Gain(K_HAND)
    assert plain.K_prev.shape == (2, 2) and not plain.K_prev.any()
    assert not plain.has_previous_output and "K_prev" not in repr(plain)
    g = Gain(K_HAND, K_prev=[[0.0, 0.0], [0.0, 0.08]])
    assert g.has_previous_output and g != plain and "K_prev" in repr(g)
    for copied in (pickle.loads(pickle.dumps(g)), copy.deepcopy(g)):
        assert copied == g and copied.K_prev[1, 1] == 0.08
    old = Gain.__new__(Gain)                 # the state a Gain pickled before K_prev carried
    old.__setstate__({"K": K_HAND.copy(), "rate": 0.0})
    assert old == plain
    for bad, words in [([[0.1, 0.2]], r"K_prev must have shape \(2, 2\)"),
                       ([[0.0, 0.0], [0.0, np.nan]], "K_prev must be finite"),
                       ([["a", 0.0], [0.0, 0.0]], "K_prev must be a 2x2 array"),
                       ("x", "K_prev must be a 2x2 array")]:
        with pytest.raises(ConfigurationError, match=words) as exc:
            Gain(K_HAND, K_prev=bad)
        assert "\n" not in str(exc.value)


# --------------------------------------------------------------------- the design
def test_delayed_dlqr_keeps_the_delay_state_gain_and_its_loop_is_the_optimum():
    design = plant_parameters()
    Ad, Bd, Q, R = augmented(design)
    K_full, _, _ = control.dlqr(Ad, Bd, Q, R)            # an independent dlqr
    K_full = np.asarray(K_full).ravel()
    gain = delayed_dlqr(design, H, 1, Q_W, R_W)
    # u = -K_full z with e = -x: c_i = K e_i - K_prev c_{i-1}, K_prev = +K_full[u_prev]
    np.testing.assert_allclose(gain.K[MOTOR, PENDULUM], K_full[:2], rtol=1e-9)
    np.testing.assert_allclose(gain.K_prev[MOTOR, MOTOR], K_full[2], rtol=1e-9)
    assert K_full[2] != 0 and not gain.K_prev[1 - MOTOR].any()
    model = SampledDelayedModel(design, H, 10, gain, delay=1)
    assert list(model.loop_states) == [0, 2, 4]
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(
        model.A[np.ix_([0, 2, 4], [0, 2, 4])])), np.sort_complex(np.linalg.eigvals(
            Ad - Bd @ K_full[None])), atol=1e-12)
    assert model.loop_radius == pytest.approx(max(abs(np.linalg.eigvals(Ad - Bd @ K_full[None]))))
    # the cost of the loop as it runs from z0 is the Riccati value z0' P z0: the optimum
    P = solve_discrete_are(Ad, Bd, Q, R)

    def cost(m):
        z = np.zeros(m.A.shape[0])
        z[0] = 1e-2
        J = 0.0
        for _ in range(4000):
            z_next = m.A @ z
            c, c_prev = z_next[4], z[4]       # computed at this sample, applied over this step
            J += Q_W[0] * z[0] ** 2 + Q_W[1] * z[2] ** 2 + R_W * c_prev ** 2 + R_W * c ** 2
            z = z_next
        return J

    optimum = 1e-4 * P[0, 0]
    assert cost(model) == pytest.approx(optimum, rel=1e-9)
    dropped = SampledDelayedModel(design, H, 10, Gain(gain.K), delay=1)
    assert cost(dropped) > optimum * (1 + 1e-6)            # the loop without K_prev is not
    no_delay = delayed_dlqr(design, H, 0, Q_W, R_W)
    assert not no_delay.has_previous_output
    assert SampledDelayedModel(design, H, 10, no_delay, delay=0).A.shape == (4, 4)


# ------------------------------------------------------------------ the trial loops
T = time_grid(0.2, 1e-3)
X0 = [0.01, 0.0, -0.05, 0.0]
ENCODER = 2 * np.pi / 4096


def recursive_output(gain, y, ref, period, delay, quantum, noise):
    """What the controller applies, computed from the record as the docstring states it."""
    measured = np.where(quantum > 0, np.floor(y / np.where(quantum > 0, quantum, 1.0) + 0.5)
                        * quantum, y) + noise
    applied = np.zeros((y.shape[0], 2))
    last, pending, held = np.zeros(2), np.zeros(2), np.zeros(2)
    for i in range(y.shape[0]):
        if i % period == 0:
            c = gain.weight(T[i]) * gain.K @ (ref[i] - measured[i]) - gain.K_prev @ last
            last = c
            held, pending = (pending, c) if delay else (c, pending)
        applied[i] = held
    return applied


@pytest.mark.fmu
@pytest.mark.parametrize("loop", ["python", "native"])
@pytest.mark.parametrize("period, delay", [(1, 1), (3, 1), (2, 0)])
def test_both_loops_apply_the_previous_output_gain(loop, period, delay):
    gain = Gain([[4.0, 0.0, 0.5, 0.0], [-60.0, 0.0, -3.0, 0.0]], rate=0.4,
                K_prev=[[0.3, -0.1], [0.2, 0.08]])
    q = np.array([ENCODER, 0.0, 1e-3, 0.0])
    noise = np.random.default_rng(5).normal(0.0, [1e-5, 0.0, 1e-4, 0.0], (T.size, 4))
    u_ff = np.c_[0.0 * T, 0.01 * np.sin(9 * T)]
    ref = np.c_[0.02 * np.sin(5 * T), 0.0 * T, 0.1 * np.cos(5 * T), 0.0 * T]
    with TrialRunner(fmu_path(PLANT), T, X0, feedback=gain, placement="master",
                     interpolation=0, loop=loop,
                     sampling=SampledFeedback(period=period, delay=delay,
                                              quantum=tuple(q))) as r:
        assert r.loop == loop
        rec = r.run_trial(u_ff, ref, noise=noise)
    expected = recursive_output(gain, rec.y, ref, period, delay, q, noise)
    np.testing.assert_allclose(rec.tau - u_ff, expected, rtol=1e-12, atol=1e-15)
    # K_prev acts: the same trial without it applies another torque
    plain = recursive_output(Gain(gain.K, gain.rate), rec.y, ref, period, delay, q, noise)
    assert np.max(np.abs(plain - expected)) > 1e-3 * np.max(np.abs(expected))


@pytest.mark.fmu
def test_the_ideal_controller_with_a_previous_output_gain_is_not_the_plain_loop():
    """Every step, no delay, exact measurements: the plain loop has no K_prev, so it is not used."""
    gain = Gain(K_HAND, K_prev=[[0.0, 0.0], [0.0, 0.5]])
    u_ff, ref = np.zeros((T.size, 2)), np.zeros((T.size, 4))
    out = {}
    for loop in ("python", "native"):
        with TrialRunner(fmu_path(PLANT), T, X0, feedback=gain, placement="master",
                         actuation="single-motor", interpolation=0, loop=loop) as r:
            out[loop] = r.run_trial(u_ff, ref)
    assert out["python"].tau.tobytes() == out["native"].tau.tobytes()
    expected = recursive_output(gain, out["python"].y, ref, 1, 0, np.zeros(4),
                                np.zeros((T.size, 4)))
    np.testing.assert_allclose(out["python"].tau, expected, rtol=1e-12, atol=1e-15)


@pytest.mark.fmu
def test_a_gain_with_k_prev_is_refused_where_it_cannot_run():
    gain = Gain(K_HAND, K_prev=[[0.0, 0.0], [0.0, 0.1]])
    with pytest.raises(ConfigurationError, match="K_prev.*placement='master'"):
        TrialRunner(fmu_path(CLOSED_LOOP), T, X0, feedback=gain, placement="fmu")
    pivot = Gain(K_HAND, K_prev=[[0.1, 0.0], [0.0, 0.1]])
    with pytest.raises(ConfigurationError, match="K_prev: tau_pivot is not actuated"):
        TrialRunner(fmu_path(PLANT), T, X0, feedback=pivot, placement="master",
                    actuation="single-motor")


@pytest.mark.fmu
def test_a_version_1_native_library_hands_k_prev_to_the_python_loop(monkeypatch):
    """A library built before K_prev reads the controller without it: never given one."""
    lib = native_module.native_loop()
    if lib is None:
        pytest.fail(f"no {native_module.LIBRARY_NAME}: 'ilc build-fmu' builds it")
    assert lib.version == 2
    monkeypatch.setattr(lib, "version", 1)
    gain = Gain(K_HAND, K_prev=[[0.0, 0.0], [0.0, 0.1]])
    kw = {"feedback": gain, "placement": "master", "actuation": "single-motor"}
    with TrialRunner(fmu_path(PLANT), T, X0, loop="auto", **kw) as r:
        assert r.loop == "python"
    with pytest.raises(ConfigurationError, match="version 1, without the previous-output gain"):
        TrialRunner(fmu_path(PLANT), T, X0, loop="native", **kw)
    with TrialRunner(fmu_path(PLANT), T, X0, loop="auto", **{**kw, "feedback": Gain(K_HAND)}) \
            as r:
        assert r.loop == "native"
        with pytest.raises(ConfigurationError, match="rebuild"):
            lib.run_sampled(r._functions, r.instance.c, r._t, r.h, r._vr_in, r.values,
                            r.values.copy(), r._vr_der, r._order, r._n_der, r.derivs,
                            r._vr_out, r.outputs, r._gain, r._weight, np.zeros((T.size, 4)),
                            previous_gain=np.eye(2))


# ------------------------------------------------------------------ the design model
@pytest.mark.fmu
@pytest.mark.parametrize("delay", [0, 1])
def test_the_design_model_with_k_prev_predicts_the_fmu(delay):
    """G of the loop as it runs (K_prev active) predicts the FMU's response to a feedforward
    change; the model that drops K_prev is measurably worse."""
    p = ilc.scenario("hardware-noise-free").replace(
        horizon=0.2, mismatch={}, **{"hardware.actuator": False,
                                     "hardware.delay": delay}).resolve()
    gain = delayed_dlqr(p.design, p.step, 1)       # the delay-1 design, K_prev != 0
    assert gain.has_previous_output and p.sampling.delay == delay
    du = 1e-6 * np.sin(np.arange(p.t.size) * 0.3)
    with make_runner(p, feedback=gain) as runner:
        u = np.zeros((p.t.size, 2))
        base = runner.run_trial(u, p.reference).y
        u[:, 1] = du
        moved = runner.run_trial(u, p.reference).y
    measured = moved[1:] - base[1:]
    errors = {}
    for name, fb in (("with", gain), ("without", Gain(gain.K))):
        model = SampledDelayedModel(p.design, p.step, p.n_steps, fb, delay=delay)
        predicted = model.G.matvec(du).reshape(model.n, 4)
        errors[name] = np.max(np.abs(measured - predicted)) / np.max(np.abs(predicted))
    assert errors["with"] < 1e-4
    assert errors["without"] > 10 * errors["with"]


# --------------------------------------------------------------- the sampled check
def test_the_sampled_loop_check_sees_k_prev_and_the_delay():
    p = ilc.scenario("hardware").resolve()
    sys = ilc.plant.upright_model(p.design, p.actuation)
    model = SampledDelayedModel(p.design, p.step, 10, p.feedback, delay=1)
    rho = sampled_loop_radius(sys, p.feedback, p.step, p.horizon, p.actuation, delay=1)["rho"]
    assert rho == pytest.approx(float(np.max(np.abs(np.linalg.eigvals(model.A)))), abs=1e-12)
    assert p.check_sampled_loop() == pytest.approx(rho)
    # the free wheel keeps an eigenvalue 1 in both: the loop's own states tell K_prev apart
    without = SampledDelayedModel(p.design, p.step, 10, Gain(p.feedback.K), delay=1)
    assert model.loop_radius < 0.99 and without.loop_radius < 0.99
    assert abs(model.loop_radius - without.loop_radius) > 1e-3
    # a previous-output gain above 1 makes the controller's own state grow
    unstable = Gain(p.feedback.K, K_prev=[[0.0, 0.0], [0.0, 1.5]])
    with pytest.raises(ConfigurationError, match="sampled feedback is unstable"):
        p.check_sampled_loop(unstable)
    with pytest.raises(ConfigurationError, match="sampled feedback is unstable"):
        check_sampled_loop(sys, unstable, p.step, p.horizon, p.actuation, delay=0)
    assert p.controller()["K_prev"][0, 0] == p.feedback.K_prev[MOTOR, MOTOR] != 0


def test_the_generic_trial_model_refuses_a_previous_output_gain():
    """TrialModel has no controller state: a K_prev gain is refused, not silently dropped."""
    from ilc.analysis.lifted import TrialModel

    p = ilc.scenario("hardware").resolve()
    sys = ilc.plant.upright_model(p.design, p.actuation)
    with pytest.raises(ConfigurationError, match="K_prev"):
        TrialModel(sys, p.step, 20, feedback=p.feedback, placement="master", interpolation=0)
    TrialModel(sys, p.step, 20, feedback=Gain(p.feedback.K), placement="master",
               interpolation=0)
