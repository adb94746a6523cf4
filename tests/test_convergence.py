"""Convergence conditions against hand-computed values on small systems."""

import control
import numpy as np
import pytest

from ilc.analysis import conditions as cv
from ilc.analysis import lifted as lf
from ilc.analysis import sampled
from ilc.laws import PD, CurrentCycle, D, PreviousCycle, QFilter, TrialRecord
from ilc.plant.model import input_to_acceleration, upright_model

TABLE1 = dict(m1=3.3081, m2=0.33081, l1=0.06, l2=0.044, i1=0.03146, i2=0.00041, g=9.81)


def test_arimoto_by_hand():
    r = cv.arimoto(np.diag([2.0, 4.0]), np.diag([0.25, 0.25]))
    assert r["previous"] == pytest.approx(0.5)          # I - CB G = diag(0.5, 0)
    assert r["current"] == pytest.approx(2.0 / 3.0)     # (I + CB G)^-1 = diag(2/3, 1/2)
    # one input, two outputs: I - CB G keeps the eigenvalue 1 whatever G is
    r = cv.arimoto([[1.0], [2.0]], [[0.5, 0.0]])
    assert r["previous_rho"] == pytest.approx(1.0)
    assert r["current_rho"] == pytest.approx(1.0)
    assert r["input_previous"] == pytest.approx(0.5)    # 1 - G CB
    assert r["input_current"] == pytest.approx(1.0 / 1.5)
    with pytest.raises(ValueError, match="gain"):
        cv.arimoto(np.eye(2), np.eye(3))


def test_exponential_gain_over_the_trial():
    # G(t) = 2^t * 0.25, CB = 2 on t in [0, 1]: CB G from 0.5 to 1
    r = cv.continuous_conditions([[2.0]], [[0.25]], rate=np.log(2.0), horizon=1.0)
    assert r["max_previous"] == pytest.approx(0.5)      # at t = 0
    assert r["previous"][-1] == pytest.approx(0.0, abs=1e-12)
    assert r["max_current"] == pytest.approx(1.0 / 1.5)


def test_paper_gains_continuous_numbers():
    CB = input_to_acceleration(TABLE1)
    inertia = 3.3081 * 0.06**2 + 0.33081 * 0.044**2 + 0.03146
    assert CB[1, 1] == pytest.approx(1 / 0.00041 + 1 / inertia)
    r = cv.continuous_conditions(CB, 400 * np.eye(2), rate=0.8, horizon=3.0)
    lam_max = np.linalg.eigvals(CB * 400).real.max()
    assert lam_max == pytest.approx(9.8478e5, rel=1e-4)
    assert r["max_previous_rho"] == pytest.approx(np.exp(2.4) * lam_max - 1, rel=1e-9)
    assert r["max_current"] < 2e-4


def test_learned_signal():
    Cz, S = cv.learned_signal(PD(80.0, 400.0).K)
    assert np.allclose(Cz, [[0.2, 0, 1, 0], [0, 0.2, 0, 1]]) and np.allclose(S, 400 * np.eye(2))
    Cz, S = cv.learned_signal(D([0.0, 400.0]).K, actuation="single-motor")
    assert np.allclose(Cz, [[0, 0, 0, 1]]) and np.allclose(S, [[400]])


def test_sampled_integrator_loop_by_hand():
    sys = control.ss([[0.0]], [[1.0]], [[1.0]], 0)
    k, h = 50.0, 0.03
    r = sampled.sampled_loop_radius(sys, np.array([[k]]), h)
    assert r["rho"] == pytest.approx(abs(1 - k * h))    # x+ = (1 - k h) x
    assert sampled.critical_step(sys, np.array([[k]])) == pytest.approx(2 / k, rel=1e-5)
    g = sampled.digital_gain_limit(sys, np.array([[k]]), h)
    assert g["scale"] == pytest.approx(2 / (k * h), rel=1e-5)


def test_paper_gains_need_the_continuous_loop():
    sys = upright_model(TABLE1)
    r = sampled.sampled_loop_radius(sys, D(400.0), 1e-3)
    assert 900 < r["rho"] < 1000                        # about 1 - 1e-3 * 9.85e5
    h_crit = sampled.critical_step(sys, D(400.0))
    assert h_crit == pytest.approx(2 / 9.8478e5, rel=2e-2)


def test_lifted_conditions_scalar_by_hand():
    a, b, c, gain, n = 0.9, 0.5, 1.0, 1.2, 40
    r = cv.lifted_conditions(([[a]], [[b]], [[c]]), [[gain]], n)
    assert r["rho_previous"] == pytest.approx(abs(1 - c * b * gain))
    assert r["rho_current"] == pytest.approx(1 / (1 + c * b * gain))
    d = cv.lifted_conditions(([[a]], [[b]], [[c]]), [[gain]], n, structured=False)
    for key in ("norm_P", "norm_previous", "norm_current"):
        assert r[key] == pytest.approx(d[key], rel=1e-7)


def test_frequency_condition_scalar_by_hand():
    a, cb, gain = 0.5, 1.0, 0.4
    sup, w, sig, stable = cv.frequency_condition(([[a]], [[1.0]], [[cb]]), [[gain]],
                                                 omega=np.array([1e-9, np.pi]))
    assert stable
    assert sig[0] == pytest.approx(abs((1 - a - cb * gain) / (1 - a)), rel=1e-6)
    assert sig[1] == pytest.approx(abs((1 + a - cb * gain) / (1 + a)), rel=1e-9)   # z = -1
    q = QFilter(10.0).response(0.01, np.array([1e-6, np.pi * 0.999]))
    assert q[0] == pytest.approx(1.0, abs=1e-9) and q[1] < 1e-6


def _linear_trial(model, law, e_star, u_ff):
    """Run the law on the linear model: the error of feedforward u is e* - G u."""
    act = model.channels
    e = np.vstack([np.zeros(4), e_star - model.simulate(u_ff[:, act])])
    tau = u_ff.copy()
    if law.feedback is not None:
        tau = tau + law.feedback(model.t, e)
    rec = TrialRecord(model.t, u_ff, tau, np.zeros_like(e), e)
    return rec, law.update(rec)


@pytest.mark.parametrize("law_kind", ["current", "previous", "previous-q"])
def test_iteration_operator_is_the_law(law_kind):
    sys = upright_model(TABLE1)
    h, n = 0.01, 30
    if law_kind == "current":
        law = CurrentCycle(PD(8.0, 4.0))
        model = lf.TrialModel(sys, h, n, law.feedback, "fmu", 2)
    else:
        q = QFilter(60.0) if law_kind == "previous-q" else None
        law = PreviousCycle(PD(4.0, 0.5), shift=1, q_filter=q, stabilizer=PD(8.0, 4.0))
        model = lf.TrialModel(sys, h, n, law.feedback, "fmu", 0)
    rng = np.random.default_rng(3)
    e_star = rng.standard_normal((n, 4))
    u0 = np.zeros((n + 1, 2))
    rec0, u1 = _linear_trial(model, law, e_star, u0)
    rec1, u2 = _linear_trial(model, law, e_star, u1)
    op, space = cv.iteration_operator(model, law)
    if space == "error":
        assert np.allclose(op @ rec0.error[1:].ravel(), rec1.error[1:].ravel(), atol=1e-10)
    else:   # u_{k+1} - u_k = T (u_k - u_{k-1}) for the input-space map
        assert np.allclose(op @ (u1 - u0).ravel(), (u2 - u1).ravel(), atol=1e-9)


def test_current_cycle_zoh_map_is_unit_lower_triangular():
    sys = upright_model(TABLE1)
    law = CurrentCycle(D(4.0))
    model = lf.TrialModel(sys, 0.01, 20, law.feedback, "fmu", 0)
    E = lf.dense(cv.iteration_operator(model, law)[0])
    assert np.allclose(np.diag(E), 1.0) and np.allclose(np.triu(E, 1), 0.0)
    # numerically the 80-fold defective eigenvalue 1 scatters; the block structure gives it
    assert cv.operator_spectral_radius(E, block=4) == pytest.approx(1.0)
    assert np.linalg.norm(E, 2) >= 1.0
