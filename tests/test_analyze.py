"""``ilc analyze``: the report on a short horizon, from Python and from the command line."""

import json

import numpy as np
import pytest

from ilc.cli import main
from ilc.plant.vocabulary import Actuation
from ilc.reports.analysis import analyze
from ilc.reports.analysis_study import default_experiments

pytestmark = pytest.mark.fmu


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("analyze")
    result = analyze(out=out, trials=3, horizon=0.3)
    return out, result


@pytest.mark.slow
def test_report_files_and_sections(report):
    out, result = report
    text = (out / "report.md").read_text()
    for heading in ("## 1. Linearisation", "## 2. Continuous-time", "## 3. Sampled data",
                    "## 4. Norm-optimal", "## 5. Scale", "## 6. Predictions"):
        assert heading in text
    for png in ("frequency_condition.png", "sampled_loop.png", "error_vs_trial.png"):
        assert (out / png).stat().st_size > 1000 and png in text
    assert (out / "report.html").is_file()
    data = json.loads((out / "analysis.json").read_text())
    assert len(data["laws"]) == len(default_experiments()) + 3   # + paper gains on the motor
    assert data == json.loads(json.dumps(result.to_json()))


@pytest.mark.slow
def test_report_numbers(report):
    _, result = report
    lin = result.linearization
    for act in Actuation:
        assert max(lin[act].err_directional.values()) <= 1e-8
        assert max(lin[act].err_linearize.values()) <= 1e-8
        assert np.allclose(sorted(lin[act].poles), [-6.8912, 0, 0, 6.8912], atol=1e-3)
    laws = {e.key: e for e in result.laws}
    d = laws["d-type"].conditions
    # paper gains: the wheel's rate CB22 Kd ~ 9.8e5 1/s; sampled at 1 ms rho in the hundreds
    assert max(d.rate_eigs) == pytest.approx(9.848e5, rel=1e-3)
    assert 900 < d.sampled.rho < 1000
    assert d.sampled.single_channel_Kd_limit[1] == pytest.approx(2 / (1e-3 * 2461.75),
                                                                 rel=1e-4)
    assert d.continuous["max_current"] < 1e-3 and d.continuous["max_previous"] > 1e5
    # motor alone: the two-output conditions keep the eigenvalue 1; the loop is unstable
    m = laws["d-type (motor only)"].conditions
    assert m.two_outputs["max_current_rho"] == pytest.approx(1.0)
    assert max(p.real for p in m.loop_poles) > 6.0
    # runs: the linear one-step prediction tracks the FMU once the error is small
    run = laws["pd-type"].run
    assert len(run.measured) == 2
    assert run.prediction_error[-1] < 0.2
    no = laws["norm-optimal"].run
    assert all(r <= 1 + 1e-6 for r in no.measured)


def test_cli_with_a_config(tmp_path):
    cfg = tmp_path / "exp.toml"
    cfg.write_text('name = "short-pd"\nconfiguration = "fully-actuated"\ntrials = 2\n'
                   'horizon = 0.2\nstep = 0.001\nplacement = "fmu"\n'
                   '[law]\ntype = "current"\nKp = 80\nKd = 400\n[reference]\nkind = "paper"\n')
    out = tmp_path / "rep"
    assert main(["analyze", "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    data = json.loads((out / "analysis.json").read_text())
    assert [e["key"] for e in data["laws"]] == ["short-pd"]
    assert (out / "report.md").is_file()


def test_cli_bad_option(tmp_path, capsys):
    assert main(["analyze", "--scenario", "no-such", "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err   # the parser's one-line error names option and value
    assert "--scenario" in err and "no-such" in err
