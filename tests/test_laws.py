"""Learning laws on small cases against hand-computed updates (no FMU)."""

import numpy as np
import pytest

from ilc.fmi.interpolation import input_polynomials
from ilc.laws import (
    PD,
    Combined,
    CurrentCycle,
    D,
    Gain,
    P,
    PaperSteps,
    PreviousCycle,
    QFilter,
    TrialRecord,
)
from ilc.master import time_grid


def record(u_ff=None, tau=None, y=None, y_ref=None, d=None, n=4, h=0.5):
    t = np.arange(n) * h
    z2, z4 = np.zeros((n, 2)), np.zeros((n, 4))
    return TrialRecord(t, z2 if u_ff is None else u_ff, z2 if tau is None else tau,
                       z4 if y is None else y, z4 if y_ref is None else y_ref, disturbance=d)


def test_record_error_and_feedback():
    y = np.arange(16.0).reshape(4, 4)
    y_ref = np.ones((4, 4))
    u = np.array([[1.0, 2.0]] * 4)
    tau = u + [[0.5, -0.5]] * 4 + [[0.1, 0.0]] * 4
    d = np.array([[0.1, 0.0]] * 4)
    r = record(u_ff=u, tau=tau, y=y, y_ref=y_ref, d=d)
    np.testing.assert_array_equal(r.error, y_ref - y)
    np.testing.assert_allclose(r.u_fb, [[0.5, -0.5]] * 4)
    assert r.h == 0.5 and r.n_steps == 3


def test_record_rejects_bad_shapes():
    with pytest.raises(ValueError, match="y_ref"):
        TrialRecord(np.arange(3.0), np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 4)),
                    np.zeros((2, 4)))


def test_pd_operator_by_hand():
    # e = [e1, e2, e3, e4] = [1, 2, 3, 4]; Kp = diag(10, 20), Kd = diag(1, 2)
    L = PD([10, 20], [1, 2])
    out = L(np.array([0.0]), np.array([[1.0, 2.0, 3.0, 4.0]]))
    np.testing.assert_allclose(out, [[10 * 1 + 1 * 3, 20 * 2 + 2 * 4]])
    np.testing.assert_allclose(P(3)(np.zeros(1), [[1, 2, 3, 4]]), [[3, 6]])
    np.testing.assert_allclose(D(3)(np.zeros(1), [[1, 2, 3, 4]]), [[9, 12]])
    full = PD([[1, 2], [3, 4]], 0)
    np.testing.assert_allclose(full(np.zeros(1), [[1, 1, 0, 0]]), [[3, 7]])
    assert not full.is_diagonal() and L.is_diagonal()


def test_exponential_gain_eq10():
    L = D(400, rate=0.8)
    t = np.array([0.0, 1.0, 2.5])
    e = np.tile([0.0, 0.0, 1e-3, -2e-3], (3, 1))
    expected = np.exp(0.8 * t)[:, None] * np.array([0.4, -0.8])
    np.testing.assert_allclose(L(t, e), expected)


def test_gain_validation():
    with pytest.raises(ValueError, match="Kp"):
        PD(np.ones(3), 0)
    with pytest.raises(ValueError, match="K must have shape"):
        Gain(np.ones((2, 2)))
    with pytest.raises(ValueError, match="finite"):
        D(np.nan)


def test_previous_cycle_eq6_uses_next_sample():
    # u_{k+1}(t_i) = u_k(t_i) + Kp e_k(t_{i+1}), last sample held
    e1 = np.array([0.0, 1.0, 2.0, 4.0])
    y_ref = np.zeros((4, 4))
    y_ref[:, 0] = e1
    u = np.full((4, 2), 5.0)
    law = PreviousCycle(P([2.0, 0.0]), shift=1)
    new = law.update(record(u_ff=u, y_ref=y_ref))
    np.testing.assert_allclose(new[:, 0], 5.0 + 2.0 * np.array([1.0, 2.0, 4.0, 4.0]))
    np.testing.assert_allclose(new[:, 1], 5.0)
    no_shift = PreviousCycle(P([2.0, 0.0]), shift=0).update(record(u_ff=u, y_ref=y_ref))
    np.testing.assert_allclose(no_shift[:, 0], 5.0 + 2.0 * e1)


def test_current_cycle_stores_applied_torque_eq8():
    # the applied torque was u + Kd e(t) (plus a disturbance that must not be learnt)
    u = np.array([[1.0, 2.0]] * 4)
    fb = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6], [0.7, 0.8]])
    d = np.array([[0.05, 0.0]] * 4)
    new = CurrentCycle(D(400)).update(record(u_ff=u, tau=u + fb + d, d=d))
    np.testing.assert_allclose(new, u + fb)
    assert CurrentCycle(D(400)).lifted_parts().stored_feedback == D(400)
    assert PreviousCycle(P(1), stabilizer=D(1)).lifted_parts().stored_feedback is None


def test_combined_adds_both_terms():
    u = np.ones((4, 2))
    fb = np.full((4, 2), 0.25)
    y_ref = np.zeros((4, 4))
    y_ref[:, 2] = [1.0, 2.0, 3.0, 4.0]          # velocity error of joint 1
    law = Combined(D([10.0, 0.0]), D(400), shift=1)
    new = law.update(record(u_ff=u, tau=u + fb, y_ref=y_ref))
    np.testing.assert_allclose(new[:, 0], 1.25 + 10.0 * np.array([2.0, 3.0, 4.0, 4.0]))
    np.testing.assert_allclose(new[:, 1], 1.25)


def test_paper_steps_as_written():
    # u[k] = u[k-1] + Kp e[k] + Kd (e[k] - e[k-1]), e[0] = 0
    law = PaperSteps(Kp=2.0, Kd=10.0)
    y_ref = np.zeros((4, 4))
    y_ref[:, :2] = [[1.0, -1.0]] * 4
    u0 = np.zeros((4, 2))
    u1 = law.update(record(u_ff=u0, y_ref=y_ref))           # e1 = [1, -1]
    np.testing.assert_allclose(u1, [[2 + 10, -2 - 10]] * 4)
    y_ref2 = y_ref.copy()
    y_ref2[:, :2] = [[0.5, 0.0]] * 4                         # e2 = [0.5, 0]
    u2 = law.update(record(u_ff=u1, y_ref=y_ref2))
    np.testing.assert_allclose(u2, u1 + [[2 * 0.5 + 10 * (0.5 - 1), 0 + 10 * (0 + 1)]] * 4)
    law.reset()
    np.testing.assert_allclose(law.update(record(u_ff=u0, y_ref=y_ref)), u1)


def test_q_filter_zero_phase_low_pass():
    t = np.arange(2001) * 1e-3
    slow = np.sin(3 * t)
    fast = 0.1 * np.sin(2000 * t)
    q = QFilter(cutoff=100.0, order=2)
    out = q(t, np.column_stack([slow + fast, slow]))
    mid = slice(200, 1800)                       # away from the edge transients
    assert np.max(np.abs(out[mid, 0] - slow[mid])) < 2e-3      # fast part removed
    assert np.max(np.abs(out[mid, 1] - slow[mid])) < 1e-3      # no phase lag at 3 rad/s
    law = PreviousCycle(P(0.0), q_filter=q)
    u = np.column_stack([slow + fast, slow])
    rec = TrialRecord(t, u, u, np.zeros((t.size, 4)), np.zeros((t.size, 4)))
    np.testing.assert_allclose(law.update(rec), out)
    with pytest.raises(ValueError, match="Nyquist"):
        QFilter(cutoff=1e4)(t, u)
    with pytest.raises(ValueError, match="cutoff"):
        QFilter(cutoff=-1)


def test_input_polynomials_exact_for_quadratics():
    h = 0.1
    t = np.arange(6) * h
    u = np.column_stack([1 + 2 * t - 3 * t**2, 0.5 * t])
    du, d2u = input_polynomials(u, h, order=2)
    np.testing.assert_allclose(du[:-1, 0], 2 - 6 * t[:-1], atol=1e-12)
    np.testing.assert_allclose(d2u[:-1, 0], -6, atol=1e-9)
    np.testing.assert_allclose(du[:, 1], 0.5, atol=1e-12)
    # every step's polynomial passes through its end node (continuity)
    for order in (1, 2):
        du, d2u = input_polynomials(np.sin(3 * t)[:, None], h, order)
        end = np.sin(3 * t[:-1]) + du[:-1, 0] * h + d2u[:-1, 0] * h**2 / 2
        np.testing.assert_allclose(end, np.sin(3 * t[1:]), atol=1e-12)
    du0, d2u0 = input_polynomials(u, h, order=0)
    assert not du0.any() and not d2u0.any()
    with pytest.raises(ValueError, match="order"):
        input_polynomials(u, h, order=3)


def test_time_grid_validation():
    np.testing.assert_allclose(time_grid(3.0, 1e-3)[[0, -1]], [0.0, 3.0])
    assert time_grid(3.0, 1e-3).size == 3001
    with pytest.raises(ValueError, match="multiple"):
        time_grid(1.0, 0.3)
    with pytest.raises(ValueError, match="step"):
        time_grid(1.0, -1e-3)
