"""The batch results store (``ilc.batch.store``): SQLite, resumable, crash-safe (no FMU)."""

import csv
import json
import math
import os
import signal
import sqlite3
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ilc.batch.outcome import STATUSES, Outcome
from ilc.batch.store import (
    TRIAL_COLUMNS,
    Store,
    atomic_savez,
    atomic_write_bytes,
    remove_partial,
)
from ilc.errors import ConfigurationError
from ilc.experiment.metrics import TrialMetrics

REPO = Path(__file__).resolve().parents[1]
AWKWARD = [0.1 + 0.2, 5e-324, 1.7976931348623157e308, 2.2250738585072014e-308, 1 / 3,
           math.pi, 1e-310, math.inf, 2.0**53 + 2, 7.0]


def bits(x):
    return struct.pack("<d", x)


def trial(k, scale=1.0, reached=False):
    """A :meth:`TrialMetrics.to_dict` of trial ``k``."""
    return TrialMetrics(trial=k, max_abs_error=tuple(scale * k * c for c in (0.1, 0.2, 0.3, 0.4)),
                        rms_error=tuple(scale * k * c for c in (0.01, 0.02, 0.03, 0.04)),
                        max_tau=(scale * 1.5, scale * 2.5), reached=reached).to_dict()


def outcome(i, status="done", n_trials=3, values=None, **kw):
    values = {"law.Kd": 100 * i, "law.rate": 0.5} if values is None else values
    return Outcome(id=f"exp-{i:04d}", name=f"kd-sweep-{i}", status=status,
                   experiment={"name": f"kd-sweep-{i}", "law": {"type": "pd", "Kd": 100 * i}},
                   values=values, error=None if status == "done" else f"{status} at trial 2",
                   wall_time=0.25 * i, trials=[trial(k, scale=i) for k in range(1, n_trials + 1)],
                   **kw)


@pytest.fixture
def path(tmp_path):
    return tmp_path / "out" / "results.sqlite"


def fill(path):
    """Three done, one diverged, two failed; closed again."""
    with Store(path) as store:
        batch = store.start_batch("kd-sweep", {"name": "kd-sweep", "grid": {"law.Kd": [1, 2]}},
                                  "0.1.0")
        for i in range(3):
            store.record(outcome(i), batch)
        store.record(outcome(3, "diverged", n_trials=2), batch)
        store.record(outcome(4, "failed", n_trials=0), batch)
        store.record(outcome(5, "failed", n_trials=1), batch)
    return batch


# ------------------------------------------------------------------ basics
def test_round_trip_after_reopen(path):
    batch = fill(path)
    assert path.is_file()                                # folder created
    with Store(path) as store:
        assert store.counts() == {"done": 3, "diverged": 1, "refused": 0, "failed": 2}
        assert set(store.counts()) == set(STATUSES)
        assert store.finished_ids() == {"exp-0000", "exp-0001", "exp-0002", "exp-0003"}
        rows = store.experiments()
        assert [r["id"] for r in rows] == [f"exp-{i:04d}" for i in range(6)]
        r = rows[3]
        assert r["batch_id"] == batch and r["status"] == "diverged"
        assert r["error"] == "diverged at trial 2" and rows[0]["error"] is None
        assert r["experiment"] == outcome(3).experiment and r["params"] == outcome(3).values
        assert r["trials"] == 2 and r["wall_time"] == 0.75 and r["traces"] is None
        assert r["law.Kd"] == 300 and isinstance(r["law.Kd"], int) and r["law.rate"] == 0.5
        assert r["finished"].endswith("+00:00")
        for i, row in enumerate(rows):
            assert store.metrics(row["id"]) == outcome(i, n_trials=row["trials"]).trials
        raw = store.trials("exp-0001")
        assert [t["trial"] for t in raw] == [1, 2, 3]
        assert tuple(raw[0]) == TRIAL_COLUMNS and raw[0]["reached"] == 0
        assert store.trials("nope") == [] and store.metrics("nope") == []
        assert store.planned_count() == 2                # the plan's grid
        (b,) = store.batches()
        assert b["id"] == batch and b["name"] == "kd-sweep" and b["version"] == "0.1.0"
        assert b["plan"]["grid"] == {"law.Kd": [1, 2]} and "T" in b["started"]


def test_metrics_are_those_of_trial_metrics_to_dict(path):
    m = TrialMetrics(trial=7, max_abs_error=(1e-3, 2e-9, 0.1 + 0.2, 4.0), rms_error=(1, 2, 3, 4),
                     max_tau=(5e-324, 1e308), reached=None).to_dict()
    with Store(path) as store:
        store.record(Outcome("a", "a", "done", {}, {}, trials=[m]),
                     store.start_batch("b", {}, "v"))
    with Store(path) as store:
        (got,) = store.metrics("a")
    assert got == m and list(got) == list(m)
    assert all(type(v) is float for key in ("max_abs_error", "rms_error", "max_tau")
               for v in got[key])


def test_floats_round_trip_bitwise(path):
    t = {"trial": 1, "max_abs_error": AWKWARD[:4], "rms_error": AWKWARD[4:8],
         "max_tau": AWKWARD[8:], "reached": True}
    values = {"law.Kd": 0.1 + 0.2, "mismatch.i1": 5e-324, "mismatch.m1": 1.7976931348623157e308,
              "reference.amplitude": -0.0, "step": -1e-310}
    with Store(path) as store:
        store.record(Outcome("x", "x", "done", {"v": AWKWARD}, values, wall_time=0.1 + 0.2,
                             trials=[t]), store.start_batch("b", {}, "v"))
    with Store(path) as store:
        (got,) = store.metrics("x")
        (row,) = store.experiments()
    stored = got["max_abs_error"] + got["rms_error"] + got["max_tau"]
    assert [bits(v) for v in stored] == [bits(v) for v in AWKWARD]
    assert bits(row["wall_time"]) == bits(0.1 + 0.2)
    for key, v in values.items():            # swept columns have no type: even -0.0 kept
        assert type(row[key]) is float and bits(row[key]) == bits(v), key
        assert bits(row["params"][key]) == bits(v)
    assert [bits(v) for v in row["experiment"]["v"]] == [bits(v) for v in AWKWARD]
    with sqlite3.connect(path) as conn:
        assert conn.execute("SELECT typeof(max_abs_error_2), typeof(max_tau_2) FROM trials"
                            ).fetchone() == ("real", "real")


def test_nan_is_stored_as_null_and_read_back_as_nan(path):
    t = {"trial": 1, "max_abs_error": [math.nan, 1.0, math.inf, 2.0], "rms_error": [1.0] * 4,
         "max_tau": [math.nan, 3.0], "reached": False}
    with Store(path) as store:
        store.record(Outcome("x", "x", "diverged", {}, {}, error="NaN", trials=[t]),
                     store.start_batch("b", {}, "v"))
        (got,) = store.metrics("x")
        assert store.trials("x")[0]["max_abs_error_1"] is None
    assert math.isnan(got["max_abs_error"][0]) and math.isnan(got["max_tau"][0])
    assert got["max_abs_error"][1:] == [1.0, math.inf, 2.0] and got["reached"] is False


def test_swept_columns_and_a_later_new_key(path):
    fill(path)
    with Store(path) as store:
        batch = store.start_batch("second", {"grid": {"mismatch.i1": [0.8]}}, "0.1.0")
        odd = {"mismatch.i1": 0.8, "trials": 5, 'odd"key': "text", "law.Kd": 10,
               "x0": [0.1, 0.0, 0.0, 0.0], "law.flag": True}
        store.record(outcome(9, values=odd), batch)
    with Store(path) as store:
        assert len(store.batches()) == 2
        cols = [r[1] for r in sqlite3.connect(path).execute("PRAGMA table_info(experiments)")]
        assert cols[:11] == ["id", "batch_id", "name", "status", "experiment", "params", "error",
                             "wall_time", "trials", "finished", "traces"]
        assert cols[11:] == ["law.Kd", "law.rate", "mismatch.i1", "params.trials", 'odd"key',
                             "x0", "law.flag"]
        assert store.swept_columns()["trials"] == "params.trials"      # clashes with a column
        rows = {r["id"]: r for r in store.experiments()}
        new, old = rows["exp-0009"], rows["exp-0001"]
        assert new["mismatch.i1"] == 0.8 and new['odd"key'] == "text" and new["law.Kd"] == 10
        assert new["params.trials"] == 5 and new["trials"] == 3         # completed trials
        assert json.loads(new["x0"]) == [0.1, 0.0, 0.0, 0.0] and new["law.flag"] == 1
        assert new["law.rate"] is None and old["mismatch.i1"] is None and old["law.Kd"] == 100
        assert new["params"] == odd


def test_rerecording_a_failed_id_replaces_it_and_its_trials(path):
    fill(path)
    with Store(path) as store:
        assert "exp-0005" not in store.finished_ids()
        assert len(store.trials("exp-0005")) == 1
        batch = store.start_batch("kd-sweep", {"name": "kd-sweep"}, "0.1.1")
        again = outcome(5, n_trials=4, traces="traces/exp-0005.npz")
        store.record(again, batch)
    with Store(path) as store:
        assert store.counts() == {"done": 4, "diverged": 1, "refused": 0, "failed": 1}
        rows = [r for r in store.experiments() if r["id"] == "exp-0005"]
        assert len(rows) == 1 and rows[0]["status"] == "done" and rows[0]["batch_id"] == batch
        assert rows[0]["error"] is None and rows[0]["traces"] == "traces/exp-0005.npz"
        assert store.metrics("exp-0005") == again.trials
        n = sqlite3.connect(path).execute("SELECT count(*) FROM trials WHERE experiment_id = ?",
                                          ("exp-0005",)).fetchone()[0]
        assert n == 4


def test_a_record_that_fails_midway_writes_nothing(path):
    fill(path)
    with Store(path) as store:
        before = store.counts(), store.swept_columns(), len(store.trials("exp-0004"))
        bad = outcome(4, n_trials=2, values={"brand.new": 1.0})
        bad.trials.append(dict(bad.trials[0]))           # duplicate trial: fails on insert
        with pytest.raises(sqlite3.IntegrityError):
            store.record(bad, 1)
        assert (store.counts(), store.swept_columns(), len(store.trials("exp-0004"))) == before
        assert [r["status"] for r in store.experiments() if r["id"] == "exp-0004"] == ["failed"]
        assert "brand.new" not in store.experiments()[0]             # ALTER TABLE rolled back
        store.record(outcome(6), 1)                                  # still usable
        assert store.counts()["done"] == 4


@pytest.mark.parametrize("change,match", [
    ({"status": "crashed"}, "status must be one of"),
    ({"trials": [{"trial": 1, "max_abs_error": [1.0] * 3, "rms_error": [1.0] * 4,
                  "max_tau": [1.0] * 2}]}, "max_abs_error has 3 values"),
    ({"trials": [{"trial": 1, "max_abs_error": [1.0] * 4}]}, "rms_error"),
])
def test_bad_outcomes_are_refused(path, change, match):
    fields = {**outcome(1).__dict__, **change}
    with Store(path) as store, pytest.raises(ConfigurationError, match=match):
        store.record(Outcome(**fields), store.start_batch("b", {}, "v"))
    with Store(path) as store:
        assert store.experiments() == []


def test_wal_mode_schema_version_and_foreign_keys(path):
    fill(path)
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert conn.execute("PRAGMA user_version").fetchone()[0] == 1
    conn.execute("PRAGMA foreign_keys = ON")
    assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
    with pytest.raises(sqlite3.IntegrityError):         # CHECK on status
        conn.execute("UPDATE experiments SET status = 'pending'")
    conn.close()
    with Store(path) as store, pytest.raises(sqlite3.IntegrityError):
        store.record(outcome(8), batch_id=99)           # no such batch


def test_not_a_store_is_refused(tmp_path):
    (tmp_path / "text.sqlite").write_text("hello, I am not a database " * 100)
    with pytest.raises(ConfigurationError, match="not a results store"):
        Store(tmp_path / "text.sqlite")
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE t (a)")
    with pytest.raises(ConfigurationError, match="not a results store"):
        Store(other)
    with sqlite3.connect(other) as conn:
        conn.execute("PRAGMA user_version = 99")
    with pytest.raises(ConfigurationError, match="newer"):
        Store(other)


def test_planned_count(path):
    with Store(path) as store:
        assert store.planned_count() == 0
        store.start_batch("p", {"name": "p", "base": {"scenario": "pd-type"},
                                "grid": {"law.Kd": [100, 200, 400], "law.rate": [0.0, 0.8]}},
                          "v")
        assert store.planned_count() == 6
        store.start_batch("p", {"name": "p", "grid": {"law.Kd": [100]}}, "v")
        assert store.planned_count() == 1              # the latest plan


def test_readonly_store(path):
    with pytest.raises(ConfigurationError, match="no results store"):
        Store(path, readonly=True)
    assert not path.exists()
    fill(path)
    with Store(path) as writer, Store(path, readonly=True) as reader:
        writer.record(outcome(7), 1)                    # a reader while the writer writes
        assert reader.counts()["done"] == 4 and "exp-0007" in reader.finished_ids()
        with pytest.raises(ConfigurationError, match="read-only"):
            reader.start_batch("b", {}, "v")


# ------------------------------------------------------------------ export
def test_export_csv(path, tmp_path):
    fill(path)
    with Store(path) as store:
        files = store.export(tmp_path / "export")
        assert files == [tmp_path / "export" / "experiments.csv",
                         tmp_path / "export" / "trials.csv"]
        with open(files[0], newline="") as fh:
            exp = list(csv.reader(fh))
        with open(files[1], newline="") as fh:
            tri = list(csv.DictReader(fh))
    assert exp[0][:4] == ["id", "batch_id", "name", "status"]
    assert exp[0][-2:] == ["law.Kd", "law.rate"] and len(exp) == 1 + 6
    assert json.loads(exp[1][exp[0].index("params")]) == outcome(0).values
    assert list(tri[0]) == list(TRIAL_COLUMNS) and len(tri) == 3 * 3 + 2 + 0 + 1
    assert [r["experiment_id"] for r in tri[:4]] == ["exp-0000"] * 3 + ["exp-0001"]
    assert float(tri[4]["max_abs_error_2"]) == outcome(1).trials[1]["max_abs_error"][1]
    assert not list((tmp_path / "export").glob(".*"))         # no temporary files left


def test_export_parquet(path, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    fill(path)
    with Store(path) as store:
        store.record(outcome(9, values={"law.Kd": "mixed", "mismatch.i1": 0.9}), 1)
        files = store.export(tmp_path / "pq", fmt="parquet")
    assert [f.name for f in files] == ["experiments.parquet", "trials.parquet"]
    exp = pq.read_table(files[0])
    tri = pq.read_table(files[1])
    assert exp.num_rows == 7 and tri.num_rows == 15
    assert exp.column_names[:2] == ["id", "batch_id"] and "mismatch.i1" in exp.column_names
    assert exp.column("law.Kd").to_pylist()[-1] == "mixed"     # mixed types: as strings
    assert tri.column_names == list(TRIAL_COLUMNS)
    assert str(tri.schema.field("reached").type) == "bool"
    assert str(tri.schema.field("max_tau_1").type) == "double"
    got = tri.column("max_abs_error_3").to_pylist()[:3]
    assert [bits(v) for v in got] == [bits(t["max_abs_error"][2]) for t in outcome(0).trials]


def test_export_unknown_format_and_missing_pyarrow(path, tmp_path, monkeypatch):
    fill(path)
    with Store(path) as store:
        with pytest.raises(ConfigurationError, match="'xlsx'"):
            store.export(tmp_path / "x", fmt="xlsx")
        monkeypatch.setitem(sys.modules, "pyarrow", None)
        monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
        with pytest.raises(ConfigurationError, match="pip install pyarrow"):
            store.export(tmp_path / "x", fmt="parquet")


# ------------------------------------------------------------ kill -9
def _spawn(code, *args):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code), *map(str, args)],
                            cwd=REPO, env=env, stderr=subprocess.PIPE)


def _wait_for(proc, condition, timeout=20.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            pytest.fail(f"writer exited early: {proc.stderr.read().decode()}")
        if condition():
            return
        time.sleep(0.01)
    proc.kill()
    pytest.fail("writer made no progress")


RECORDER = """
    import sys
    from ilc.batch.outcome import Outcome
    from ilc.batch.store import Store

    store = Store(sys.argv[1])
    batch = store.start_batch("crash", {"name": "crash"}, "test")
    i = 0
    while True:
        n = 1 + (i * 37) % 300
        trials = [{"trial": k, "max_abs_error": [i + k / 7, 0.1 * k, 1.0, 2.0],
                   "rms_error": [k / 3] * 4, "max_tau": [float(i), float(k)],
                   "reached": k % 2 == 0} for k in range(1, n + 1)]
        values = {"law.Kd": i, "new.k%d" % (i // 10): 0.5}       # a new column every 10
        store.record(Outcome(f"e{i:06d}", "crash", "done", {"i": i}, values, trials=trials),
                     batch)
        i += 1
"""


def test_kill_9_while_recording_never_leaves_a_partial_experiment(path):
    proc = _spawn(RECORDER, path)
    try:
        def visible():
            if not path.exists():
                return False
            try:
                with sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True, timeout=5) as c:
                    return c.execute("SELECT count(*) FROM experiments").fetchone()[0] >= 30
            except sqlite3.OperationalError:          # schema not there yet
                return False

        _wait_for(proc, visible)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    with Store(path) as store:
        rows = store.experiments()
        assert len(rows) >= 30 and store.counts()["done"] == len(rows)
        assert [r["id"] for r in rows] == [f"e{i:06d}" for i in range(len(rows))]
        for i, r in enumerate(rows):
            n = 1 + (i * 37) % 300
            assert r["trials"] == n and r["params"]["law.Kd"] == i == r["law.Kd"]
            assert r[f"new.k{i // 10}"] == 0.5
            m = store.metrics(r["id"])
            assert [t["trial"] for t in m] == list(range(1, n + 1))
            assert m[-1]["max_abs_error"][0] == i + n / 7 and m[-1]["max_tau"] == [i, n]
        conn = store._conn
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert conn.execute("PRAGMA foreign_key_check").fetchall() == []
        orphans = conn.execute("SELECT count(*) FROM trials WHERE experiment_id NOT IN "
                               "(SELECT id FROM experiments)").fetchone()[0]
        assert orphans == 0
        store.record(Outcome("after", "after", "done", {}, {}), 1)    # resumes writing
        assert len(store.experiments()) == len(rows) + 1


WRITER = """
    import sys
    from ilc.batch.store import atomic_write_bytes

    blobs = [b"a" * (8 << 20), b"b" * (8 << 20)]
    i = 0
    while True:
        atomic_write_bytes(sys.argv[1], blobs[i % 2])
        i += 1
"""


def test_kill_9_during_atomic_writes_never_leaves_a_partial_file(tmp_path):
    target = tmp_path / "traces" / "exp.npz"
    for delay in (0.0, 0.05):
        proc = _spawn(WRITER, target)
        try:
            _wait_for(proc, target.exists)
            time.sleep(delay)
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            proc.stderr.close()
        data = target.read_bytes()
        assert data in (b"a" * (8 << 20), b"b" * (8 << 20))
        remove_partial(tmp_path)
        assert [p.name for p in target.parent.iterdir()] == ["exp.npz"]


def test_atomic_write_failure_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "t.bin"
    assert atomic_write_bytes(target, b"old") == target
    monkeypatch.setattr(os, "fsync", lambda fd: (_ for _ in ()).throw(OSError("disk full")))
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(target, b"new" * 1000)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["t.bin"]    # temporary file removed


def test_atomic_savez_and_remove_partial(tmp_path):
    arrays = {"t": np.linspace(0, 1, 11), "error": np.arange(44.0).reshape(11, 4) * (0.1 + 0.2)}
    out = atomic_savez(tmp_path / "traces" / "exp-1.npz", **arrays)
    assert out == tmp_path / "traces" / "exp-1.npz"
    with np.load(out) as z:
        assert sorted(z.files) == ["error", "t"]
        assert all(np.array_equal(z[k], v) for k, v in arrays.items())
    stale = tmp_path / "traces" / ".exp-2.npz.x1y2.part"
    stale.write_bytes(b"half")
    assert remove_partial(tmp_path) == [stale]
    assert [p.name for p in (tmp_path / "traces").iterdir()] == ["exp-1.npz"]
    assert remove_partial(tmp_path / "missing") == []
