"""The batch report (``ilc.batch.report``) on stores filled by hand (no FMU)."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import pytest

from ilc.batch.outcome import Outcome
from ilc.batch.report import FIGURES, MAX_BANDS, MESSAGE_LENGTH, RANKED, write_report
from ilc.batch.store import Store

TARGET = [1e-6, 1e-6]


def trials(n: int, start: float = 1e-2, rate: float = 0.1, reach_at: int | None = None,
           tolerance: float = 1e-6) -> list[dict]:
    """``n`` trials with errors falling by ``rate`` per trial; reached from ``reach_at``."""
    out = []
    for k in range(1, n + 1):
        e = start * rate ** (k - 1)
        reached = (k >= reach_at) if reach_at else e <= tolerance
        out.append({"trial": k, "max_abs_error": [e, 2 * e, 3 * e, 4 * e],
                    "rms_error": [e / 3, e / 2, e, e], "max_tau": [1.0, 2.0],
                    "reached": reached})
    return out


def outcome(i: int, values: dict, status: str = "done", n: int = 5, start: float = 1e-2,
            rate: float = 0.1, configuration: str = "fully-actuated", error: str | None = None,
            plan: str = "plan", reach_at: int | None = None) -> Outcome:
    experiment = {"name": f"{plan}/{i:04d}", "configuration": configuration, "trials": n,
                  "target": TARGET, "threshold": 1e-4, "law": {"type": "current"}}
    if status != "done" and error is None:
        error = f"{status} at trial {n}"
    completed = 0 if status == "failed" else n
    return Outcome(id=f"{plan}-{i:04d}", name=f"{plan}/{i:04d}", status=status,
                   experiment=experiment, values=values, error=error, wall_time=0.1,
                   trials=trials(completed, start, rate, reach_at))


def fill(path: Path, plan: dict, outcomes: list[Outcome]) -> Store:
    store = Store(path / "results.sqlite")
    batch = store.start_batch(plan["name"], plan, "0.1.0")
    for o in outcomes:
        store.record(o, batch)
    return store


def check_files(out: Path, md: Path) -> str:
    """report.md and report.html exist, every PNG is > 1 kB and referenced; the markdown."""
    assert md == out / "report.md" and md.is_file()
    html = (out / "report.html").read_text()
    text = md.read_text()
    pngs = sorted(p.name for p in out.glob("*.png"))
    for name in pngs:
        assert (out / name).stat().st_size > 1024, name
        assert f"]({name})" in text, name
    assert html.count("data:image/png;base64,") == len(pngs)
    assert set(re.findall(r"\]\(([^)]+\.png)\)", text)) == set(pngs)
    return text


def figures(out: Path) -> set[str]:
    return {k for k, name in FIGURES.items() if (out / name).is_file()}


# ------------------------------------------------------------------ one axis
def test_one_axis_final_error_against_the_axis(tmp_path):
    kd = [50.0, 100.0, 200.0, 400.0, 800.0]
    plan = {"name": "kd-sweep", "base": {"scenario": "pd-type", "trials": 5},
            "grid": {"law.Kd": kd}}
    outs = [outcome(0, {"law.Kd": kd[0]}, rate=0.5),                 # never reaches
            outcome(1, {"law.Kd": kd[1]}, rate=0.1, reach_at=5),
            outcome(2, {"law.Kd": kd[2]}, rate=0.01, reach_at=3),
            outcome(3, {"law.Kd": kd[3]}, status="diverged", n=2, rate=10.0),
            outcome(4, {"law.Kd": kd[4]}, status="failed", error="worker crashed: SIGSEGV")]
    with fill(tmp_path, plan, outs) as store:
        md = write_report(store, tmp_path / "report")
    text = check_files(tmp_path / "report", md)
    assert figures(tmp_path / "report") == {"axis"}
    assert "Plan **kd-sweep**, 5 planned experiments" in text
    assert "3 done, 1 diverged, 0 refused, 1 failed, 5 in total" in text
    assert "grid `law.Kd`: 50, 100, 200, 400, 800 (5 values)" in text
    assert "worker crashed: SIGSEGV" in text and "diverged at trial 2" in text
    assert "2 of 5 experiments (40 %)" in text                   # converged
    assert "target (position 1e-06 rad and velocity 1e-06 rad/s)" in text
    # the ranking: best first, with the swept value and the trials to reach
    ranked = text.split("best first by final position error")[1]
    assert ranked.index("plan/0002") < ranked.index("plan/0001") < ranked.index("plan/0000")
    assert "| plan/0002 | 200 | 2e-10 | 4e-10 | 3 | 5 |" in text


def test_one_categorical_axis(tmp_path):
    plan = {"name": "feedback", "base": {}, "grid": {"law.feedback": ["d", "pd", "lqr"]}}
    outs = [outcome(i, {"law.feedback": f}, rate=0.1 * (i + 1))
            for i, f in enumerate(["d", "pd", "lqr"])]
    with fill(tmp_path, plan, outs) as store:
        md = write_report(store, tmp_path)
    check_files(tmp_path, md)
    assert figures(tmp_path) == {"axis"}
    assert "No experiment diverged, was refused or failed." in md.read_text()


def test_best_and_worst_tables(tmp_path):
    values = list(range(1, 2 * RANKED + 3))
    plan = {"name": "many", "base": {}, "grid": {"law.Kd": values}}
    outs = [outcome(i, {"law.Kd": v}, start=1e-3 * v) for i, v in enumerate(values)]
    with fill(tmp_path, plan, outs) as store:
        text = write_report(store, tmp_path).read_text()
    best = text.split(f"The {RANKED} best of {len(values)} done experiments")[1]
    worst = best.split(f"The {RANKED} worst of {len(values)}")[1]
    best = best.split(f"The {RANKED} worst")[0]
    assert "plan/0000" in best and "plan/0011" not in best
    assert "plan/0011" in worst and "plan/0000" not in worst
    assert worst.index("plan/0011") < worst.index("plan/0010")      # worst first


# ------------------------------------------------------------------ two axes
def test_two_axes_heat_map_and_failed_messages(tmp_path):
    kd, rate = [100.0, 200.0, 400.0], [0.0, 0.8]
    plan = {"name": "pd-kd-rate", "base": {"scenario": "pd-type"},
            "grid": {"law.Kd": kd, "law.rate": rate}}
    long = "refused: " + "the sampled loop is unstable at this step " * 20
    outs = []
    for i, (k, r) in enumerate(itertools.product(kd, rate)):
        values = {"law.Kd": k, "law.rate": r}
        if i == 1:
            outs.append(outcome(i, values, status="failed", error=long))
        elif i == 4:
            outs.append(outcome(i, values, status="diverged", n=3, rate=20.0,
                                error="diverged: max |Error 1| grew 20x at trial 3"))
        else:
            outs.append(outcome(i, values, start=1e-2 / k, rate=0.1 + r / 10))
    with fill(tmp_path, plan, outs) as store:
        md = write_report(store, tmp_path)
    text = check_files(tmp_path, md)
    assert figures(tmp_path) == {"heatmap"}
    assert "4 done, 1 diverged, 0 refused, 1 failed, 6 in total" in text
    assert "grid `law.rate`: 0, 0.8 (2 values)" in text
    assert "diverged: max \\|Error 1\\| grew 20x at trial 3" in text  # '|' escaped in a cell
    cell = next(line for line in text.splitlines() if line.startswith("| plan/0001 |"))
    message = cell.split(" | ")[-1].rstrip(" |")
    assert message.startswith("refused: the sampled loop") and message.endswith("…")
    assert len(message) == MESSAGE_LENGTH


# ------------------------------------------------------------------ random
def random_plan(grid: dict, samples: int) -> dict:
    return {"name": "robust", "base": {"scenario": "single-motor-fmu"}, "grid": grid,
            "random": {"samples": samples, "seed": 1, "method": "sobol",
                       "mismatch.i1": {"uniform": [0.8, 1.2]},
                       "mismatch.m1": {"normal": [1.0, 0.05]}}}


def random_outcomes(grid: dict, samples: int) -> list[Outcome]:
    outs = []
    points = list(itertools.product(*grid.values())) if grid else [()]
    for p, s in itertools.product(points, range(samples)):
        i = len(outs)
        values = dict(zip(grid, p, strict=True))
        values.update({"mismatch.i1": 0.8 + 0.4 * s / samples, "mismatch.m1": 1.0 + 0.01 * s})
        status = "failed" if s == samples - 1 else "done"
        outs.append(outcome(i, values, status=status, n=6, rate=0.05 + 0.05 * s,
                            configuration="single-motor", plan="robust"))
    return outs


def test_random_with_a_grid_bands_per_grid_point(tmp_path):
    grid = {"law.Kd": [100.0, 400.0]}
    with fill(tmp_path, random_plan(grid, 8), random_outcomes(grid, 8)) as store:
        md = write_report(store, tmp_path)
    text = check_files(tmp_path, md)
    assert figures(tmp_path) == {"bands"}                  # one axis with random: bands
    assert "one band per grid point" in text
    assert "random `mismatch.i1`: uniform on [0.8, 1.2]" in text
    assert "random `mismatch.m1`: normal, mean 1, standard deviation 0.05" in text
    assert "random: 8 samples by sobol, seed 1" in text
    assert "single-motor: Error 1, Error 3" in text
    assert "converged %" in text                           # the table per grid point
    row = next(line for line in text.splitlines() if line.startswith("| 100 | 8 |"))
    # 8 experiments: 7 done, 0 diverged, 1 failed; converged: errors fall below 1e-6 by trial 6
    assert row.startswith("| 100 | 8 | 7 | 0 | 0 | 1 |")


def test_random_only(tmp_path):
    with fill(tmp_path, random_plan({}, 10), random_outcomes({}, 10)) as store:
        md = write_report(store, tmp_path)
    text = check_files(tmp_path, md)
    assert figures(tmp_path) == {"bands"}
    assert "all samples together" in text
    assert "converged %" not in text                       # no grid: no table per grid point


def test_many_grid_axes_and_points(tmp_path):
    grid = {"a": [1, 2], "b": [1, 2], "c": [1, 2]}
    assert MAX_BANDS < 2 * 2 * 2                           # the overall band only
    with fill(tmp_path, random_plan(grid, 3), random_outcomes(grid, 3)) as store:
        md = write_report(store, tmp_path)
    text = check_files(tmp_path, md)
    assert figures(tmp_path) == {"bands"}
    assert "3 grid axes (a, b, c)" in text and "table per grid point only" in text
    assert f"more than {MAX_BANDS}: the convergence figure shows the overall band" in text
    assert text.count("\n| 1 | 1 | 1 | 3 |") == 1


def test_random_with_two_axes_heat_map_of_medians(tmp_path):
    grid = {"law.Kd": [100.0, 400.0], "law.rate": [0.0, 0.8]}
    with fill(tmp_path, random_plan(grid, 4), random_outcomes(grid, 4)) as store:
        md = write_report(store, tmp_path)
    check_files(tmp_path, md)
    assert figures(tmp_path) == {"heatmap", "bands"}


# ------------------------------------------------------------------ edge cases
def test_empty_store_still_reports(tmp_path):
    plan = {"name": "kd-sweep", "base": {}, "grid": {"law.Kd": [1.0, 2.0]}}
    with fill(tmp_path, plan, []) as store:
        md = write_report(store, tmp_path)
    text = check_files(tmp_path, md)
    assert "No experiments are stored yet" in text
    assert "0 done, 0 diverged, 0 refused, 0 failed, 0 in total" in text
    assert not figures(tmp_path)


def test_store_without_a_batch(tmp_path):
    with Store(tmp_path / "results.sqlite") as store:
        text = write_report(store, tmp_path / "r").read_text()
    assert "No batch has been started" in text and "No experiments are stored yet" in text


def test_experiments_of_an_earlier_plan_and_stale_figures(tmp_path):
    old = {"name": "p", "base": {}, "grid": {"law.Kd": [1.0, 2.0], "law.rate": [0.0, 0.5]}}
    new = {"name": "p", "base": {}, "grid": {"law.Kd": [1.0, 2.0, 4.0]}}
    with Store(tmp_path / "results.sqlite") as store:
        batch = store.start_batch("p", old, "0.1.0")
        for i, (k, r) in enumerate(itertools.product(*old["grid"].values())):
            store.record(outcome(i, {"law.Kd": k, "law.rate": r}), batch)
        write_report(store, tmp_path)
        assert figures(tmp_path) == {"heatmap"}
        batch = store.start_batch("p", new, "0.1.0")
        store.record(outcome(10, {"law.Kd": 4.0}), batch)
        md = write_report(store, tmp_path)
    text = check_files(tmp_path, md)
    assert figures(tmp_path) == {"axis"}                   # the heat map of before is gone
    assert "(4 of them not of this plan" in text
    assert "| plan/0010 | 4 | - |" in text                 # law.rate not swept by it


@pytest.mark.parametrize("status", ["diverged", "failed"])
def test_nothing_done(tmp_path, status):
    plan = {"name": "bad", "base": {}, "grid": {"law.Kd": [1.0, 2.0]}}
    outs = [outcome(i, {"law.Kd": v}, status=status, n=2, rate=50.0)
            for i, v in enumerate(plan["grid"]["law.Kd"])]
    with fill(tmp_path, plan, outs) as store:
        md = write_report(store, tmp_path)
    text = check_files(tmp_path, md)
    assert "No experiment is done: no ranking." in text
    assert "0 of 2 experiments (0 %)" in text
