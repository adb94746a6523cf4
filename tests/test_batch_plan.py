"""Experiment plans (ilc.batch.plan): expansion, sampling, stable ids and refusals.

Pure Python: experiments are built and validated, never run (no FMU).
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from ilc.batch import plan as plan_module
from ilc.batch.plan import Plan, PlannedExperiment, load_plan
from ilc.errors import ConfigurationError
from ilc.experiment.scenarios import scenario

KD_SWEEP = """\
name = "kd-sweep"
[base]
scenario = "pd-type"
trials = 10

[grid]
"law.Kd" = [100, 200, 400]
"law.rate" = [0.0, 0.8]

[random]
samples = 5
seed = 1
method = "sobol"
"mismatch.i1" = { uniform = [0.8, 1.2] }
"mismatch.m1" = { normal = [1.0, 0.05] }
"""

BASE = {"scenario": "pd-type", "trials": 3}
GRID = {"law.Kd": [100, 200, 400], "law.rate": [0.0, 0.8]}


def random_table(method="sobol", seed=1, samples=8):
    return {"samples": samples, "seed": seed, "method": method,
            "mismatch.i1": {"uniform": [0.8, 1.2]}, "mismatch.m1": {"normal": [1.0, 0.05]}}


def ids(plan):
    return [p.id for p in plan.expand()]


def refused(match, **kwargs):
    with pytest.raises(ConfigurationError, match=match) as info:
        Plan(kwargs.pop("base", BASE), **kwargs)
    assert "\n" not in str(info.value)
    return str(info.value)


def refused_file(tmp_path, text, match):
    path = tmp_path / "plan.toml"
    path.write_text(text)
    with pytest.raises(ConfigurationError, match=match) as info:
        load_plan(path)
    assert "\n" not in str(info.value)
    return str(info.value)


# ------------------------------------------------------------------ expansion
def test_grid_is_the_cartesian_product_first_key_outermost():
    plan = Plan(BASE, grid=GRID, name="kd")
    planned = plan.expand()
    assert len(plan) == len(planned) == 6
    assert plan.axes == ["law.Kd", "law.rate"]
    assert [p.values for p in planned] == [
        {"law.Kd": kd, "law.rate": n} for kd in (100, 200, 400) for n in (0.0, 0.8)]
    assert [p.experiment.name for p in planned] == [f"kd/{i:04d}" for i in range(6)]
    for p in planned:
        assert isinstance(p, PlannedExperiment)
        assert p.experiment.law.Kd == p.values["law.Kd"]
        assert p.experiment.law.rate == p.values["law.rate"]
        assert p.experiment.trials == 3 and p.experiment.law.Kp == 80.0   # the scenario's
    assert len(set(ids(plan))) == 6


def test_grid_times_random_uses_common_random_numbers():
    plan = Plan(BASE, grid=GRID, random=random_table(samples=4))
    planned = plan.expand()
    assert len(plan) == len(planned) == 24
    assert plan.axes == ["law.Kd", "law.rate", "mismatch.i1", "mismatch.m1"]
    draws = [{k: p.values[k] for k in ("mismatch.i1", "mismatch.m1")} for p in planned]
    for g in range(6):                       # grid outermost, the same 4 samples at each point
        assert draws[4 * g:4 * g + 4] == draws[:4]
        assert {p.values["law.Kd"] for p in planned[4 * g:4 * g + 4]} == {planned[4 * g]
                                                                         .values["law.Kd"]}
    assert planned[0].experiment.mismatch == {"i1": draws[0]["mismatch.i1"],
                                              "m1": draws[0]["mismatch.m1"]}
    assert list(planned[0].values) == plan.axes          # plan order
    assert all(type(v) in (int, float) for p in planned for v in p.values.values())


def test_random_only_and_base_only():
    plan = Plan(BASE, random=random_table(samples=6))
    assert len(plan) == len(plan.expand()) == 6
    assert plan.axes == ["mismatch.i1", "mismatch.m1"]
    single = Plan(BASE, name="one").expand()
    assert len(single) == 1 and single[0].values == {}
    assert single[0].experiment.name == "one/0000"


def test_expansion_is_deterministic():
    a = Plan(BASE, grid=GRID, random=random_table())
    b = Plan(BASE, grid=GRID, random=random_table())
    assert [(p.id, p.values) for p in a.expand()] == [(p.id, p.values) for p in b.expand()]
    assert [p.values for p in a.expand()] == [p.values for p in a.expand()]


@pytest.mark.parametrize("method", plan_module.METHODS)
def test_sampling_methods_stay_in_bounds_and_are_reproducible(method):
    def draws(seed):
        plan = Plan(BASE, random=random_table(method, seed=seed, samples=64))
        return np.array([[p.values["mismatch.i1"], p.values["mismatch.m1"]]
                         for p in plan.expand()])

    with warnings.catch_warnings():
        warnings.simplefilter("error")           # the Sobol balance warning is silenced locally
        first = draws(1)
    assert np.all((first[:, 0] >= 0.8) & (first[:, 0] <= 1.2))
    assert np.all(np.isfinite(first[:, 1]))
    assert abs(np.mean(first[:, 1]) - 1.0) < 0.03 and 0.02 < np.std(first[:, 1]) < 0.08
    np.testing.assert_array_equal(first, draws(1))
    assert not np.array_equal(first, draws(2))


def test_sobol_warning_filter_stays_local():
    before = list(warnings.filters)
    Plan(BASE, random=random_table("sobol", samples=3))
    assert warnings.filters == before


def test_normal_maps_the_median_to_mu_and_clips_the_ends(monkeypatch):
    spec = {"samples": 3, "seed": 0, "method": "uniform",
            "mismatch.m1": {"normal": [1.3, 0.1]}, "mismatch.i1": {"uniform": [0.5, 1.5]}}
    monkeypatch.setattr(plan_module, "_unit_points",
                        lambda method, n, d, seed: np.full((n, d), 0.5))
    values = [p.values for p in Plan(BASE, random={**spec, "samples": 1}).expand()]
    assert values == [{"mismatch.m1": 1.3, "mismatch.i1": 1.0}]
    monkeypatch.setattr(plan_module, "_unit_points",
                        lambda method, n, d, seed: np.array([[0.0, 0.0], [1.0, 1.0],
                                                             [0.5, 0.25]])[:n, :d])
    planned = Plan(BASE, random=spec).expand()
    m1 = [p.values["mismatch.m1"] for p in planned]
    assert all(np.isfinite(m1)) and m1[0] < 1.3 < m1[1]
    assert [p.values["mismatch.i1"] for p in planned] == [0.5, 1.5, 0.75]


def test_values_are_plain_python():
    plan = Plan(BASE, grid={"law.Kd": np.array([100.0, 200.0]), "trials": [np.int64(2)]})
    for p in plan.expand():
        assert type(p.values["law.Kd"]) is float and type(p.values["trials"]) is int
    json.dumps(plan.to_dict())


def test_base_tables():
    exp = Plan({"scenario": "exp-d-type", "law.Kd": 200, "trials": 4}).expand()[0].experiment
    assert (exp.law.Kd, exp.law.rate, exp.trials) == (200, 0.8, 4)
    exp = Plan({"trials": 5, "law.Kd": 300, "mismatch.i1": 1.1}).expand()[0].experiment
    assert (exp.trials, exp.law.Kd, exp.mismatch) == (5, 300, {"i1": 1.1})
    exp = Plan({"scenario": "pd-type", "law": {"Kd": 250}}).expand()[0].experiment
    assert (exp.law.Kd, exp.law.Kp) == (250, 80.0)                # a table updates the table
    base = scenario("single-motor", trials=2)
    plan = Plan(base, grid={"law.lqr_r": [0.01, 0.02]})
    assert plan.base == base.to_dict()
    assert [p.experiment.configuration for p in plan.expand()] == ["single-motor"] * 2


# ------------------------------------------------------------------------ ids
def test_ids_stable_across_loads_and_grid_reordering(tmp_path):
    path = tmp_path / "plan.toml"
    path.write_text(KD_SWEEP)
    first, second = load_plan(path), load_plan(path)
    assert ids(first) == ids(second) and len(first) == 30
    reordered = KD_SWEEP.replace("[100, 200, 400]", "[400, 100, 200]")
    reordered = reordered.replace("[0.0, 0.8]", "[0.8, 0.0]")
    path.write_text(reordered)
    assert sorted(ids(load_plan(path))) == sorted(ids(first))
    path.write_text(KD_SWEEP.replace("[100, 200, 400]", "[100, 200, 400, 800]"))
    grown = ids(load_plan(path))
    assert len(grown) == 40 and set(ids(first)) < set(grown)
    path.write_text(KD_SWEEP.replace('name = "kd-sweep"', 'name = "other"'))
    assert ids(load_plan(path)) == ids(first)           # the name is not content


def test_swapping_grid_keys_keeps_ids():
    swapped = {"law.rate": GRID["law.rate"], "law.Kd": GRID["law.Kd"]}
    assert sorted(ids(Plan(BASE, grid=swapped))) == sorted(ids(Plan(BASE, grid=GRID)))


def test_id_is_the_hash_of_the_content_without_name():
    import hashlib

    p = Plan(BASE, grid={"law.Kd": [100]}).expand()[0]
    d = p.experiment.to_dict()
    del d["name"]
    text = json.dumps(d, sort_keys=True, separators=(",", ":"))
    assert p.id == hashlib.sha256(text.encode()).hexdigest()[:16]


def test_to_dict_from_dict_round_trip(tmp_path):
    path = tmp_path / "plan.toml"
    path.write_text(KD_SWEEP)
    plan = load_plan(path)
    data = json.loads(json.dumps(plan.to_dict()))
    assert set(data) == {"name", "base", "grid", "random"}
    again = Plan.from_dict(data)
    assert again.name == "kd-sweep" and len(again) == len(plan)
    assert [(p.id, p.values, p.experiment.name) for p in again.expand()] == \
        [(p.id, p.values, p.experiment.name) for p in plan.expand()]
    from_exp = Plan(scenario("pd-type"), grid=GRID)
    assert ids(Plan.from_dict(json.loads(json.dumps(from_exp.to_dict())))) == ids(from_exp)


# -------------------------------------------------------------------- loading
def test_load_plan_toml_and_json(tmp_path):
    toml_path = tmp_path / "plan.toml"
    toml_path.write_text(KD_SWEEP)
    json_path = tmp_path / "plan.json"
    json_path.write_text(json.dumps(load_plan(toml_path).to_dict()))
    assert ids(load_plan(json_path)) == ids(load_plan(toml_path))
    dotted = tmp_path / "dotted.toml"          # unquoted dotted keys nest in TOML: flattened
    dotted.write_text(KD_SWEEP.replace('"law.Kd"', "law.Kd").replace('"mismatch.i1"',
                                                                      "mismatch.i1"))
    assert sorted(ids(load_plan(dotted))) == sorted(ids(load_plan(toml_path)))


def test_load_plan_refuses_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigurationError, match="no plan file"):
        load_plan(tmp_path / "absent.toml")
    refused_file(tmp_path, "name = \n", "plan.toml")
    bad = tmp_path / "plan.json"
    bad.write_text("[1, 2]")
    with pytest.raises(ConfigurationError, match="must be a table"):
        load_plan(bad)


# ------------------------------------------------------------------- refusals
def test_refuses_unknown_top_level_table(tmp_path):
    msg = refused_file(tmp_path, KD_SWEEP.replace("[base]", "[bases]"), "bases")
    assert "unknown" in msg


def test_refuses_random_settings_at_top_level(tmp_path):
    msg = refused_file(tmp_path, "samples = 50\n" + KD_SWEEP.split("\n", 1)[1], "samples")
    assert "[random]" in msg


def test_refuses_an_empty_grid_list():
    refused(r"^grid\.law\.Kd: empty list$", grid={"law.Kd": []})


def test_refuses_a_grid_value_that_is_not_a_list():
    refused(r"grid\.law\.Kd: expected a list.*100", grid={"law.Kd": 100})


def test_refuses_a_grid_key_that_is_not_a_field():
    msg = refused(r"^grid\.law\.Kdd = 100: ", grid={"law.Kd": [100], "law.Kdd": [100]})
    assert "Kdd" in msg.split(":", 1)[1]
    refused(r"^grid\.foo = 1: unknown field", grid={"foo": [1]})
    refused(r"^grid\.foo\.bar = 1: ", grid={"foo.bar": [1]})


def test_refuses_a_random_key_that_is_not_a_field():
    refused(r"^random\.mismatch\.zz = ", random={"samples": 2, "mismatch.zz":
                                                 {"uniform": [0.8, 1.2]}})


@pytest.mark.parametrize("grid,key,value", [
    ({"trials": [5, 0]}, "trials", "0"),
    ({"law.Kd": [100, -1e99j]}, "law.Kd", "-1e+99j"),
    ({"law.rate": [0.0], "horizon": [3.0, -1.0]}, "horizon", "-1.0"),
    ({"placement": ["fmu", "nowhere"]}, "placement", "'nowhere'"),
])
def test_refuses_a_bad_value_in_any_expanded_experiment(grid, key, value):
    msg = refused(rf"^grid\.{key} = ", grid=grid)
    assert value in msg


def test_refuses_a_bad_combination_naming_all_values():
    msg = refused(r"^hs/0003 \(grid\.horizon = 0\.003, grid\.step = 0\.002\): horizon/step",
                  grid={"horizon": [3.0, 0.003], "step": [0.001, 0.002]}, name="hs")
    assert "multiple" in msg
    refused(r"^grid\.configuration = 'fully-actuated': law\.feedback",
            base={"scenario": "single-motor"}, grid={"configuration": ["fully-actuated"]})


def test_refuses_a_bad_sampled_value():
    msg = refused(r"^random\.mismatch\.m1 = -",
                  random={"samples": 16, "seed": 0, "mismatch.m1": {"normal": [0.1, 1.0]}})
    assert "positive" in msg


@pytest.mark.parametrize("samples", [0, -3, 2.5, True, "50"])
def test_refuses_samples_that_are_not_a_positive_integer(samples):
    msg = refused(r"random\.samples must be a positive integer",
                  random={**random_table(), "samples": samples})
    assert repr(samples) in msg


def test_refuses_missing_samples_and_random_without_keys():
    refused(r"random\.samples: missing", random={"seed": 1, "trials": {"uniform": [1, 2]}})
    refused(r"random: no sampled key", random={"samples": 4})


def test_refuses_a_bad_seed():
    refused(r"random\.seed .* -1", random={**random_table(), "seed": -1})


def test_refuses_an_unknown_method():
    refused(r"random\.method must be one of .*'halton'",
            random={**random_table(), "method": "halton"})


@pytest.mark.parametrize("spec", [{}, {"uniform": [0.8, 1.2], "normal": [1.0, 0.1]},
                                  {"unifrom": [0.8, 1.2]}, [0.8, 1.2], 1.0])
def test_refuses_a_random_key_without_exactly_one_distribution(spec):
    msg = refused(r"^random\.mismatch\.i1: needs exactly one of uniform",
                  random={"samples": 2, "mismatch.i1": spec})
    assert repr(spec) in msg


@pytest.mark.parametrize("spec,match", [
    ({"uniform": [1.2, 0.8]}, r"random\.mismatch\.i1\.uniform = \[1\.2, 0\.8\]: needs a < b"),
    ({"uniform": [1.0, 1.0]}, r"random\.mismatch\.i1\.uniform = \[1\.0, 1\.0\]: needs a < b"),
    ({"normal": [1.0, 0.0]}, r"random\.mismatch\.i1\.normal = \[1\.0, 0\.0\]: needs sigma > 0"),
    ({"normal": [1.0, -0.1]}, r"random\.mismatch\.i1\.normal = \[1\.0, -0\.1\]: needs sigma"),
    ({"uniform": [0.8]}, r"random\.mismatch\.i1\.uniform must be two finite numbers.*\[0\.8\]"),
    ({"normal": [1.0, float("nan")]}, r"random\.mismatch\.i1\.normal must be two finite"),
])
def test_refuses_bad_bounds(spec, match):
    refused(match, random={"samples": 2, "mismatch.i1": spec})


def test_refuses_a_random_key_also_in_the_grid():
    refused(r"^random\.mismatch\.i1: also a grid key",
            grid={"mismatch.i1": [1.0, 1.1]}, random=random_table())


def test_refuses_a_plan_without_any_experiment(tmp_path):
    refused_file(tmp_path, 'name = "nothing"\n', "no experiment")
    with pytest.raises(ConfigurationError, match="no experiment"):
        Plan.from_dict({})


def test_refuses_a_duplicate_grid_value():
    refused(r"^grid\.law\.Kd: duplicate value 200$", grid={"law.Kd": [100, 200, 200]})


def test_refuses_two_experiments_with_the_same_content(monkeypatch):
    msg = refused(r"^grid\.law = .*same content", grid={"law": [{}, {"Kd": 400.0}]})
    assert "400.0" in msg
    monkeypatch.setattr(plan_module, "_unit_points",
                        lambda method, n, d, seed: np.full((n, d), 0.5))
    refused(r"^random: mismatch\.i1 = 1\.0: two experiments with the same content",
            random={"samples": 2, "mismatch.i1": {"uniform": [0.5, 1.5]}})


def test_refuses_names_in_the_grid_and_bad_plan_names():
    refused(r"grid\.name: .*set by the plan", grid={"name": ["a", "b"]})
    refused(r"name must be a non-empty string", name="")


def test_refuses_a_bad_base():
    refused(r"^base: unknown scenario 'nope'", base={"scenario": "nope"})
    refused(r"^base: trials must be positive, got 0", base={"scenario": "pd-type", "trials": 0})
    refused(r"^base: .*Kdd", base={"law.Kdd": 1})
    refused(r"^base: unknown field\(s\) bogus", base={"bogus": 1})
