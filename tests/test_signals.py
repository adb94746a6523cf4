"""SIGINT and SIGTERM during the commands (issue 14, items 8 and 9), in real processes.

Each test starts ``python -m ilc.cli`` with a private ``$TMPDIR``, waits for
its progress output (or the file it writes first), sends the signal and
checks: exit 130 (SIGINT) or 143 (SIGTERM), one line on stderr, no
traceback; the result folder is the previous one untouched or a complete
new one marked partial holding the completed trials; no temporary result
folder and no extracted FMU folder is left behind.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytestmark = pytest.mark.fmu

CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _start(args, tmp_path):
    private = tmp_path / "tmpdir"
    private.mkdir(exist_ok=True)
    env = {**os.environ, "TMPDIR": str(private), "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "ilc.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    return proc, private


def _wait_for_line(proc, text, timeout=120.0, stream="stdout"):
    """Read the process's stdout (or stderr) until a line holds ``text``; the lines read."""
    lines, end = [], time.monotonic() + timeout
    while time.monotonic() < end:
        line = getattr(proc, stream).readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            return lines
    proc.kill()
    raise AssertionError(f"no {text!r} in the output: {''.join(lines)}{proc.stderr.read()}")


def _finish(proc, sig):
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    return proc.returncode, out, err


def _one_line(err, command):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"ilc {command}: interrupted ("), err
    return lines[0]


def _leftovers(out, private):
    temporaries = [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    return temporaries + [p.name for p in private.iterdir()]


def _previous_result(out):
    """A stand-in for an earlier result of the same command (replaced only with --force)."""
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"command": "earlier", "partial": False}))
    (out / "marker.txt").write_text("the previous result")
    return {p.name: p.read_bytes() for p in out.iterdir()}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_run_keeps_its_completed_trials_marked_partial(sig, tmp_path):
    out = tmp_path / "run"
    _previous_result(out)
    proc, private = _start(["run", "--scenario", "pd-type", "--trials", "400", "--horizon", "3",
                            "--out", str(out), "--force"], tmp_path)
    _wait_for_line(proc, "trial   2/400")
    code, stdout, err = _finish(proc, sig)
    assert code == CODES[sig], err
    line = _one_line(err, "run")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["partial"] is True and manifest["command"] == "run"
    k = manifest["completed_trials"]
    assert 2 <= k < 400 and f"kept the {k} completed trial(s) of 400" in line
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["per_trial"]) == k and metrics["stopped"].startswith("interrupted")
    with np.load(out / "traces.npz") as z:             # complete, readable members
        kept = z["trial"].tolist()                     # the kept trials among the completed
        assert kept and kept[0] == 1 and set(kept) <= set(range(1, k + 1))
        assert z["y"].shape == (len(kept), 3001, 4) and np.isfinite(z["y"]).all()
    assert not (out / "marker.txt").exists()          # --force: the new folder replaced it
    assert _leftovers(out, private) == []


def test_run_interrupted_before_its_first_trial_leaves_the_previous_result(tmp_path):
    out = tmp_path / "run"
    before = _previous_result(out)
    proc, private = _start(["run", "--scenario", "pd-type", "--trials", "2", "--horizon", "60",
                            "--step", "1e-4", "--out", str(out), "--force"], tmp_path)
    end = time.monotonic() + 120                      # config.json is written before trial 1
    while not any((p / "config.json").exists() for p in tmp_path.glob(".run.partial-*")):
        assert proc.poll() is None and time.monotonic() < end, proc.stderr.read()
        time.sleep(0.02)
    code, stdout, err = _finish(proc, signal.SIGTERM)
    if "trial 1/2" in stdout:                         # the machine outran the signal
        pytest.skip("the first trial completed before the signal arrived")
    assert code == 143, err
    assert "no trial completed" in _one_line(err, "run")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _leftovers(out, private) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_reproduce_leaves_the_previous_result(sig, tmp_path):
    out = tmp_path / "reproduce"
    before = _previous_result(out)
    proc, private = _start(["reproduce", "--scenario", "d-type", "--trials", "400",
                            "--no-verify", "--out", str(out), "--force"], tmp_path)
    _wait_for_line(proc, "trial   1/400")
    code, stdout, err = _finish(proc, sig)
    assert code == CODES[sig], err
    assert "left as it was" in _one_line(err, "reproduce")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _leftovers(out, private) == []


def test_analyze_leaves_the_previous_result(tmp_path):
    out = tmp_path / "analyze"
    before = _previous_result(out)
    proc, private = _start(["analyze", "--scenario", "d-type", "--trials", "1000",
                            "--out", str(out), "--force"], tmp_path)
    _wait_for_line(proc, "conditions: d-type")        # during the lifted analysis
    code, stdout, err = _finish(proc, signal.SIGTERM)
    assert code == 143, err
    assert "left as it was" in _one_line(err, "analyze")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _leftovers(out, private) == []


def test_batch_keeps_its_store(tmp_path):
    plan = tmp_path / "plan.toml"
    kds = ", ".join(f"{100.0 + i:.1f}" for i in range(60))
    plan.write_text(f'name = "signals"\n[base]\nscenario = "pd-type"\ntrials = 10\n'
                    f'[grid]\n"law.Kd" = [{kds}]\n')
    out = tmp_path / "batch"
    proc, private = _start(["batch", str(plan), "--out", str(out), "--workers", "0"], tmp_path)
    _wait_for_line(proc, "[batch] 2/60", stream="stderr")   # its progress goes to stderr
    code, stdout, err = _finish(proc, signal.SIGINT)
    assert code == 130, err
    lines = err.strip().splitlines()
    assert all(x.startswith("[batch] ") for x in lines[:-1]) and "Traceback" not in err, err
    assert "rerun the plan to resume" in _one_line(lines[-1], "batch")
    status = subprocess.run([sys.executable, "-m", "ilc.cli", "batch", "status", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert status.returncode == 0, status.stderr
    done = int(status.stdout.split("done ")[1].split(",")[0])
    assert 2 <= done < 60
    assert list(private.iterdir()) == []


def test_a_signal_during_the_final_write_waits_for_the_folder():
    from ilc.cli.results import signals_deferred, sigterm_raises
    from ilc.errors import Terminated

    steps = []
    with pytest.raises(Terminated), sigterm_raises(), signals_deferred():
        os.kill(os.getpid(), signal.SIGTERM)
        steps.append("written after the signal")         # not interrupted inside the block
    assert steps == ["written after the signal"]
    with pytest.raises(KeyboardInterrupt), signals_deferred():
        os.kill(os.getpid(), signal.SIGINT)
        steps.append("renamed")
    assert steps[-1] == "renamed"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler   # restored


_INTERRUPT_IMPORT = """
import sys
class Interrupt:                # Ctrl-C arriving while the command line is imported
    def find_spec(self, name, path=None, target=None):
        if name == "ilc.cli.main":
            raise KeyboardInterrupt
        return None
sys.meta_path.insert(0, Interrupt())
from ilc._entry import main
sys.exit(main())
"""


def test_ctrl_c_while_the_command_line_imports_is_one_line():
    """The console script's entry: an interrupt during start-up exits 130 with one line."""
    proc = subprocess.run([sys.executable, "-c", _INTERRUPT_IMPORT], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 130
    assert proc.stderr.strip() == "ilc: interrupted while starting; nothing was done"
    assert "Traceback" not in proc.stderr


def test_the_console_script_is_the_start_up_safe_entry():
    """``ilc`` runs ilc._entry:main, which imports no part of the package but its errors."""
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    scripts = tomllib.loads((root / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["ilc"] == "ilc._entry:main"
    code = ("import sys, ilc._entry; "
            "print(sorted(m for m in sys.modules if m.startswith('ilc')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True).stdout
    assert out.strip() == str(["ilc", "ilc._entry", "ilc._lazy", "ilc.errors"])
