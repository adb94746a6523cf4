"""Batches end to end: Dask workers against in-process runs, resume after kill -9, a crashing
FMU isolated, the time limit, an external Dask scheduler with two ``dask worker`` processes."""

import json
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from ilc.batch import Plan, Store, run_batch
from ilc.fmi import fmi_headers_dir, fmu_path
from ilc.plant import PLANT

pytestmark = pytest.mark.fmu
ROOT = Path(__file__).resolve().parent.parent


def small_plan(name="small", kds=(200.0, 400.0), trials=2, **base):
    return Plan({"scenario": "pd-type", "trials": trials, "horizon": 0.3, **base},
                grid={"law.Kd": list(kds)}, name=name)


def metrics(store):
    return {row["id"]: (row["status"], store.metrics(row["id"])) for row in store.experiments()}


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    out = tmp_path_factory.mktemp("in-process")
    with run_batch(small_plan(), out=out, workers=0, quiet=True, report=False) as store:
        return metrics(store)


def test_dask_workers_match_the_in_process_run_bitwise(in_process, tmp_path, monkeypatch):
    """Bitwise the in-process metrics; the closed workers leave no extraction folder."""
    assert len(in_process) == 2 and all(s == "done" for s, _ in in_process.values())
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))      # the worker processes' temporary dir
    with run_batch(small_plan(), out=tmp_path / "out", workers=2, quiet=True,
                   report=False) as store:
        assert metrics(store) == in_process
        assert store.counts()["done"] == 2
    assert not list(scratch.glob("ilc-worker-*"))


def test_stale_worker_folders_are_removed(tmp_path):
    """A killed worker's folder goes with the next worker; live and foreign ones stay."""
    import fcntl

    from ilc.batch.worker import LOCK_NAME, remove_stale_folders

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f"ilc-worker-{dead.pid}-abc"
    live = tmp_path / f"ilc-worker-{os.getppid()}-abc"
    foreign = tmp_path / "ilc-worker-notapid"
    for d in (stale, live, foreign):
        (d / "sub").mkdir(parents=True)
    # a dead id whose folder is still locked: another PID namespace's live worker
    locked = tmp_path / f"ilc-worker-{dead.pid}-locked"
    locked.mkdir()
    fd = os.open(locked / LOCK_NAME, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        assert remove_stale_folders(tmp_path) == [stale]
    finally:
        os.close(fd)
    assert not stale.exists() and live.exists() and foreign.exists() and locked.exists()
    assert remove_stale_folders(tmp_path) == [locked]      # unlocked now: its owner is gone


def test_rerun_skips_what_is_stored_and_a_changed_plan_adds_only_new(in_process, tmp_path):
    with run_batch(small_plan(), out=tmp_path, workers=0, quiet=True, report=False) as store:
        first = {r["id"]: r["finished"] for r in store.experiments()}
    with run_batch(small_plan(), out=tmp_path, workers=0, quiet=True, report=False) as store:
        assert {r["id"]: r["finished"] for r in store.experiments()} == first   # nothing re-run
    bigger = small_plan(kds=(200.0, 400.0, 100.0))
    with run_batch(bigger, out=tmp_path, workers=0, quiet=True, report=False) as store:
        rows = {r["id"]: r["finished"] for r in store.experiments()}
    assert len(rows) == 3 and all(rows[i] == first[i] for i in first)


def _write_plan(path, kds, trials=3):
    path.write_text('name = "kill"\n[base]\nscenario = "pd-type"\n'
                    f'trials = {trials}\nhorizon = 0.5\n[grid]\n'
                    f'"law.Kd" = {json.dumps(list(kds))}\n')
    return path


def _done_rows(db):
    if not db.exists():
        return 0
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as conn:
        try:
            return conn.execute("SELECT COUNT(*) FROM experiments").fetchone()[0]
        except sqlite3.OperationalError:
            return 0


def test_kill_9_and_resume_loses_nothing_committed(tmp_path):
    kds = [float(k) for k in range(100, 420, 20)]          # 16 experiments
    plan = _write_plan(tmp_path / "plan.toml", kds)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "ilc.cli", "batch", str(plan), "--out", str(out),
           "--workers", "0", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    db = out / "results.sqlite"
    deadline = time.time() + 120
    while _done_rows(db) < 3 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert proc.poll() is None, "the batch ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    before = _done_rows(db)
    assert 3 <= before < len(kds)
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, timeout=300)
    with Store(db) as store:
        ids = [r["id"] for r in store.experiments()]
        resumed = metrics(store)
        assert store.counts()["done"] == len(kds)
    assert len(ids) == len(set(ids)) == len(kds)         # each exactly once
    with run_batch(plan, out=tmp_path / "straight", workers=0, quiet=True,
                   report=False) as store:
        assert metrics(store) == resumed                   # bitwise as uninterrupted


def _broken_fmu(tmp_path):
    """The plant FMU whose binary segfaults in every FMI function."""
    names = sorted(set(re.findall(r"#define (fmi2\w+)\s+fmi2FullName",
                                  (fmi_headers_dir() / "fmi2Functions.h").read_text())))
    src = tmp_path / "crash.c"
    src.write_text("#include <signal.h>\n" + "".join(
        f"void *{n}(void) {{ raise(SIGSEGV); return 0; }}\n" for n in names))
    so = tmp_path / f"{PLANT}.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-o", str(so), str(src)], check=True)
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(fmu_path(PLANT)) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename.endswith(f"/{PLANT}.so"):
                data = so.read_bytes()
            zout.writestr(item, data)
    return broken


def test_a_crashing_fmu_fails_its_experiment_only(tmp_path):
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    broken = _broken_fmu(tmp_path)
    plan = Plan({"scenario": "pd-type", "trials": 2, "horizon": 0.3, "placement": "master",
                 "law": {"type": "previous", "feedback": "pd", "Kp": 5.0, "Kd": 0.2,
                         "learn_Kp": 1.0}},
                grid={"fmu": [str(fmu_path(PLANT)), str(broken)], "law.Kd": [0.2, 400.0]},
                name="crash")
    with run_batch(plan, out=tmp_path / "out", workers=2, quiet=True, report=False) as store:
        rows = {(r["params"]["fmu"], r["params"]["law.Kd"]): r for r in store.experiments()}
    assert len(rows) == 4
    good = rows[(str(fmu_path(PLANT)), 0.2)]
    assert good["status"] == "done" and good["trials"] == 2
    crashed = rows[(str(broken), 0.2)]
    assert crashed["status"] == "failed" and "worker lost" in crashed["error"]
    # the paper's D gain sampled at 1 ms is refused before it runs, recorded, not raised
    refused = rows[(str(fmu_path(PLANT)), 400.0)]
    assert refused["status"] == "refused" and "sampled feedback is unstable" in refused["error"]


def test_time_limit_fails_a_runaway(tmp_path):
    plan = small_plan(kds=(400.0,), trials=20)
    with run_batch(plan, out=tmp_path, workers=0, quiet=True, time_limit=1e-6,
                   report=False) as store:
        (row,) = store.experiments()
    assert row["status"] == "failed" and "time limit" in row["error"] and row["trials"] == 1


@pytest.fixture
def dask_cluster(tmp_path):
    pytest.importorskip("distributed")
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [subprocess.Popen(dask + ["--scheduler-file", str(sched_file), "--port", "0",
                                      "--host", "127.0.0.1", "--dashboard-address", ":0"],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    deadline = time.time() + 60
    while not sched_file.exists() and time.time() < deadline:
        time.sleep(0.1)
    for _ in range(2):
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
             str(sched_file), "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    from dask.distributed import Client

    address = json.loads(sched_file.read_text())["address"]
    with Client(address, timeout=60) as client:
        client.wait_for_workers(2, timeout=60)
    yield address
    for p in procs[::-1]:
        p.terminate()
    for p in procs:
        p.wait(timeout=30)


def test_external_scheduler_gives_the_same_metrics(in_process, dask_cluster, tmp_path):
    with run_batch(small_plan(), out=tmp_path, scheduler=dask_cluster, quiet=True,
                   report=False) as store:
        assert metrics(store) == in_process


def test_batch_commands(tmp_path, capsys):
    from ilc.cli import main

    plan = _write_plan(tmp_path / "plan.toml", [200.0, 400.0], trials=2)
    out = tmp_path / "out"
    assert main(["batch", str(plan), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    assert (out / "report.html").is_file() and (out / "report.md").is_file()
    capsys.readouterr()
    assert main(["batch", "status", str(out)]) == 0
    assert capsys.readouterr().out.strip() == \
        "done 2, diverged 0, refused 0, failed 0, pending 0 (of 2 planned)"
    assert main(["batch", "export", str(out), "--format", "csv"]) == 0
    rows = (out / "trials.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 and "max_abs_error_1" in rows[0]
    pytest.importorskip("pyarrow")
    assert main(["batch", "export", str(out), "--format", "parquet"]) == 0
    assert (out / "experiments.parquet").stat().st_size > 0
    # bad input: one line, exit code 2, nothing run
    (tmp_path / "bad.toml").write_text('[base]\nscenario = "pd-type"\n[grid]\n"law.Kd" = []\n')
    assert main(["batch", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "law.Kd" in err and "empty" in err
    assert not (tmp_path / "bad" / "results.sqlite").exists()
    assert main(["batch", "status", str(tmp_path / "nowhere")]) == 2
