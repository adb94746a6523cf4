"""Linearisation at the upright: analytic, control.linearize of the FMU, directional derivatives."""

import control
import numpy as np
import pytest

from ilc.fmi import FMU
from ilc.fmi import linearize as fl
from ilc.plant import model as lz

TABLE1 = dict(m1=3.3081, m2=0.33081, l1=0.06, l2=0.044, i1=0.03146, i2=0.00041, g=9.81)


def test_upright_poles_and_matrices_by_hand():
    sys = lz.upright_model(TABLE1)
    inertia = 3.3081 * 0.06**2 + 0.33081 * 0.044**2 + 0.03146
    mgl = (3.3081 * 0.06 + 0.33081 * 0.044) * 9.81
    assert sys.A[2, 0] == pytest.approx(mgl / inertia, rel=1e-14)
    assert sys.A[3, 0] == pytest.approx(-mgl / inertia, rel=1e-14)
    assert sys.B[3, 1] == pytest.approx((inertia + 0.00041) / (inertia * 0.00041), rel=1e-14)
    poles = np.sort(sys.poles().real)
    assert poles == pytest.approx([-6.8912, 0, 0, 6.8912], abs=1e-4)
    assert np.array_equal(sys.C, np.eye(4)) and not np.any(sys.D)
    assert sys.input_labels == ["tau_pivot", "tau_motor"]


def test_motor_reading_and_outputs():
    sys = lz.upright_model(TABLE1, actuation="single-motor", outputs="velocities")
    assert sys.ninputs == 1 and sys.noutputs == 2
    assert sys.input_labels == ["tau_motor"]
    assert np.allclose(sys.C @ sys.B, lz.input_to_acceleration(TABLE1, "single-motor"))
    # both readings are controllable from the state; the motor alone too
    for act in ("fully-actuated", "single-motor"):
        s = lz.upright_model(TABLE1, actuation=act)
        assert np.linalg.matrix_rank(control.ctrb(s.A, s.B)) == 4
    # theta2 is cyclic: velocity outputs cannot observe it
    s = lz.upright_model(TABLE1, outputs="velocities")
    assert np.linalg.matrix_rank(control.obsv(s.A, s.C)) == 3


def test_rhs_matches_jacobian_by_finite_differences():
    x = np.array([0.4, -1.0, 0.2, 3.0])
    u = np.array([0.1, -0.05])
    A, B = lz.jacobian(TABLE1, x)
    eps = 1e-7
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = eps
        fd = (lz.rhs(x + dx, u, TABLE1) - lz.rhs(x - dx, u, TABLE1)) / (2 * eps)
        assert fd == pytest.approx(A[:, j], rel=1e-6, abs=1e-6)
    assert (lz.rhs(x, u, TABLE1) - lz.rhs(x, 0 * u, TABLE1)) == pytest.approx(B @ u, rel=1e-12)


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="i2"):
        lz.upright_model({**TABLE1, "i2": 0.0})
    with pytest.raises(ValueError, match="actuation"):
        lz.upright_model(TABLE1, actuation="pivot")
    with pytest.raises(ValueError, match="m1"):
        lz.upright_model({**TABLE1, "m1": "heavy"})
    with pytest.raises(ValueError, match="outputs"):
        lz.upright_model(TABLE1, outputs="accelerations")


@pytest.fixture(scope="module")
def plant_fmu(fmu_paths):
    from ilc.plant import PLANT

    return fmu_paths[PLANT]


@pytest.mark.fmu
def test_defaults_come_from_the_fmu(plant_fmu):
    # the vocabulary's Table 1 (read from fmu/spec) is what the built FMU declares
    from ilc.fmi import read_model

    declared = read_model(plant_fmu).parameters
    p = lz.plant_parameters()
    assert p == pytest.approx(TABLE1)
    assert {k: declared[k] for k in p} == p


@pytest.mark.fmu
@pytest.mark.parametrize("actuation", ["fully-actuated", "single-motor"])
def test_fmu_linearisation_agrees(plant_fmu, actuation):
    r = fl.compare_jacobians(plant_fmu, actuation=actuation)
    for route in ("err_linearize", "err_directional"):
        assert r[route]["A"] <= 1e-8 and r[route]["B"] <= 1e-8, (route, r[route])
    lin = fl.linearize_fmu(plant_fmu, actuation=actuation)
    assert np.sort(lin.poles().real) == pytest.approx([-6.8912, 0, 0, 6.8912], abs=1e-4)


@pytest.mark.fmu
def test_fmu_derivatives_off_the_upright(plant_fmu):
    x = np.array([0.7, 0.3, -1.0, 2.0])
    u = np.array([0.3, -0.2])
    params = {**TABLE1, "m2": 0.5}
    with FMU(plant_fmu).model_exchange(params) as model:
        assert model.derivatives(x, u) == pytest.approx(lz.rhs(x, u, params), rel=1e-12)
        A, B = model.jacobian(x, u)
    A0, B0 = lz.jacobian(params, x)
    assert np.allclose(A, A0, rtol=1e-10, atol=1e-12) and np.allclose(B, B0, rtol=1e-12)
