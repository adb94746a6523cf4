"""One sampled-loop criterion: what ``ilc run --placement master`` accepts is what
``ilc analyze`` reports as the critical step (issue: they disagreed by 32x for Kd = 1)."""

import json

import pytest

from ilc.cli import main

pytestmark = pytest.mark.fmu

CASES = {            # law gains, horizon (s): short horizons where the step is microseconds
    "D gain 1": ({"Kp": 0.0, "Kd": 1.0}, 3.0),
    "D gain 10": ({"Kp": 0.0, "Kd": 10.0}, 3.0),
    "D gain 400": ({"Kp": 0.0, "Kd": 400.0}, 0.02),
    "paper PD": ({"Kp": 80.0, "Kd": 400.0}, 0.02),
}


def _config(tmp_path, gains, horizon):
    law = "\n".join(f"{k} = {v!r}" for k, v in gains.items())
    path = tmp_path / "sampled.toml"
    path.write_text(f'name = "sampled"\nconfiguration = "fully-actuated"\ntrials = 1\n'
                    f'horizon = {horizon!r}\nstep = 0.001\nplacement = "master"\n'
                    f'[law]\ntype = "current"\n{law}\n[reference]\nkind = "paper"\n')
    return path


@pytest.mark.parametrize("case", list(CASES))
def test_largest_accepted_step_is_the_reported_critical_step(case, tmp_path, capsys):
    gains, horizon = CASES[case]
    cfg = _config(tmp_path, gains, horizon)
    out = tmp_path / "analysis"
    assert main(["analyze", "--config", str(cfg), "--no-run", "--quiet", "--out", str(out)]) == 0
    laws = json.loads((out / "analysis.json").read_text())["laws"]
    h_crit = laws[0]["conditions"]["sampled"]["critical_step"]
    assert 1e-7 < h_crit < 1e-2
    capsys.readouterr()
    for factor, accepted in ((0.99, True), (1.01, False)):
        h = factor * h_crit
        n = max(2, round(horizon / h))
        rc = main(["run", "--config", str(cfg), "--step", repr(h), "--horizon", repr(n * h),
                   "--out", str(tmp_path / "run"), "--quiet"])
        err = capsys.readouterr().err
        if accepted:
            assert rc in (0, 3), err          # it ran (3: stopped by the divergence guard)
            assert "sampled feedback is unstable" not in err
        else:
            assert rc == 2 and "sampled feedback is unstable" in err, err
            assert f"h <= {h_crit:.4g} s" in err        # the refusal names the same step
