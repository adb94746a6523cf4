"""Other people's FMI importers accept both FMUs and agree with fmpy.

Each importer (libcosimpy, ecospy, FMI4j, fmi-sim; see ci/importers/runners.py)
co-simulates the scenario of ``runners.SCENARIOS`` (non-default parameters,
start values and constant inputs, fixed communication step) and must match a
plain fmpy FMU2Slave loop to 1e-9 relative.  ci/install_importers.sh installs
the importers; outside CI a missing one is skipped, in CI (CI=true) it fails.
"""

import os
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "ci" / "importers"))
import runners  # noqa: E402

from ilc.fmi import fmu_path
from ilc.plant import CLOSED_LOOP, PLANT  # noqa: E402

pytestmark = [pytest.mark.fmu, pytest.mark.importers]

TOLERANCE = 1e-9
IN_CI = os.environ.get("CI", "").lower() == "true"


@pytest.fixture(scope="module")
def references():
    """fmpy's result for each FMU's scenario, computed once."""
    cache = {}

    def get(model):
        if model not in cache:
            sc = runners.SCENARIOS[model]
            cache[model] = runners.run_fmpy(fmu_path(model), sc["step"], sc["n_steps"],
                                            sc["outputs"], sc["values"])
        return cache[model]

    return get


def require(importer):
    ok, info = runners.availability(importer)
    if not ok:
        message = f"{importer} is not available: {info}"
        if IN_CI:
            pytest.fail(message + " (ci/install_importers.sh must install it)")
        pytest.skip(message)
    return info


@pytest.mark.parametrize("model", [PLANT, CLOSED_LOOP])
def test_scenario_is_not_trivial(model, references):
    """The compared trajectories move far from their start and from the defaults."""
    sc = runners.SCENARIOS[model]
    ref = references(model)
    assert ref.shape == (sc["n_steps"], 1 + len(sc["outputs"]))
    assert np.all(np.isfinite(ref))
    np.testing.assert_allclose(ref[:, 0], sc["step"] * np.arange(1, sc["n_steps"] + 1), rtol=1e-12)
    for j in range(1, 5):  # every state moves
        assert np.ptp(ref[:, j]) > 1e-2, sc["outputs"][j - 1]
    default = runners.run_fmpy(fmu_path(model), sc["step"], sc["n_steps"], sc["outputs"], {})
    assert runners.max_deviation(default, ref) > 1e-2


@pytest.mark.parametrize("importer", runners.IMPORTERS)
@pytest.mark.parametrize("model", [PLANT, CLOSED_LOOP])
def test_importer_matches_fmpy(importer, model, references):
    version = require(importer)
    sc = runners.SCENARIOS[model]
    result = runners.RUNNERS[importer](fmu_path(model), sc["step"], sc["n_steps"],
                                       sc["outputs"], sc["values"])
    ref = references(model)
    assert result.shape == ref.shape, f"{importer} {version} returned {result.shape}"
    deviation = runners.max_deviation(result, ref)
    print(f"{importer} {version} {model}: max relative deviation from fmpy {deviation:.3g}")
    assert deviation <= TOLERANCE, f"{importer} {version} deviates {deviation:.3g} from fmpy"


def test_closed_loop_torques_follow_the_control_law(references):
    """The importers' agreement is on the right thing: tau = u_ff + exp(n t)(Kp e + Kd de)."""
    sc = runners.SCENARIOS[CLOSED_LOOP]
    v, ref = sc["values"], references(CLOSED_LOOP)
    t, th1, th2, w1, w2, tau_p, tau_m = ref.T
    gain = np.exp(v["gain_rate"] * t)
    expect_p = v["u_ff_pivot"] + gain * (v["Kp1"] * (v["theta1_ref"] - th1)
                                         + v["Kd1"] * (v["omega1_ref"] - w1))
    expect_m = v["u_ff_motor"] + gain * (v["Kp2"] * (v["theta2_ref"] - th2)
                                         + v["Kd2"] * (v["omega2_ref"] - w2))
    np.testing.assert_allclose(tau_p, expect_p, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tau_m, expect_m, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("model", [PLANT, CLOSED_LOOP])
def test_fmi_sim_model_exchange_matches_fmpy_euler(model):
    """The model-exchange interface too: fmi-sim's forward Euler against fmpy's (same steps,
    so the same arithmetic), and both near the co-simulation's accurate solution."""
    version = require("fmi-sim")
    sc = runners.ME_SCENARIOS[model]
    args = (fmu_path(model), sc["step"], sc["n_steps"], sc["outputs"], sc["values"])
    ref = runners.run_fmpy_me_euler(*args)
    assert np.all(np.isfinite(ref)) and np.ptp(ref[:, 1]) > 1e-2
    result = runners.run_fmi_sim_me(*args)
    deviation = runners.max_deviation(result, ref)
    print(f"fmi-sim {version} {model} model exchange: max relative deviation {deviation:.3g}")
    assert deviation <= TOLERANCE
    # and Euler's first-order error from the co-simulation (RODAS4) solution is small
    accurate = runners.run_fmpy(*args)
    assert runners.max_deviation(result, accurate) < 2e-2
