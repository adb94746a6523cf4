"""The per-trial work of the master loop besides simulating: metrics, divergence checks.

``ilc run --trials 2000`` spends its CPU simulating (issue 9) because each trial's
metrics and checks take each trace's column maxima in one contiguous sweep, the guard
takes the trial's largest error once, and ``ilc run`` takes the metrics once.  These
tests hold those shortcuts to the plain numpy definitions, bit for bit, and the guard's
messages to what they were.
"""

import dataclasses

import numpy as np
import pytest

from ilc.experiment.metrics import TrialMetrics, trial_metrics
from ilc.laws.record import TrialRecord
from ilc.master.loop import DivergenceGuard, column_max_abs


def _special(rng, shape):
    a = rng.standard_normal(shape) * 10.0 ** rng.integers(-300, 300, shape)
    a[rng.random(shape) < 0.1] = -0.0
    return a


@pytest.mark.parametrize("shape", [(3001, 4), (3001, 2), (2, 1), (7, 3), (3001, 1)])
def test_column_max_abs_is_numpys_bit_for_bit(shape):
    rng = np.random.default_rng(sum(shape))
    for extra in (None, np.inf, -np.inf, np.nan):
        a = _special(rng, shape)
        if extra is not None:
            a[rng.integers(0, shape[0]), rng.integers(0, shape[1])] = extra
        copy = a.copy()
        got, want = column_max_abs(a), np.max(np.abs(a), axis=0)
        assert got.shape == want.shape
        assert np.array_equal(got, want, equal_nan=True)
        assert got[np.isfinite(got)].tobytes() == want[np.isfinite(want)].tobytes()
        assert a.tobytes() == copy.tobytes()          # the input is left alone
    # a column of a wider array (a view) and a Fortran-ordered trace
    wide = _special(rng, (shape[0], shape[1] + 3))
    for a in (wide[:, 1:1 + shape[1]], np.asfortranarray(wide)):
        assert column_max_abs(a).tobytes() == np.max(np.abs(a), axis=0).tobytes()


def _record(n=301, trial=3, seed=0, **changes):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 0.3, n)
    fields = dict(t=t, u_ff=rng.standard_normal((n, 2)), tau=rng.standard_normal((n, 2)),
                  y=rng.standard_normal((n, 4)) * 1e-3, y_ref=rng.standard_normal((n, 4)) * 1e-3,
                  trial=trial)
    fields.update(changes)
    return TrialRecord(**fields)


def _old_trial_metrics(record, tolerance=None, channels=(0, 1, 2, 3)):
    """trial_metrics as it was written before (numpy reductions down the columns)."""
    e = record.error
    m = np.max(np.abs(e), axis=0)
    reached = None
    if tolerance is not None:
        pos, vel = tolerance
        reached = bool(all(m[c] <= (pos if c < 2 else vel) for c in channels))
    return TrialMetrics(trial=int(record.trial), max_abs_error=tuple(map(float, m)),
                        rms_error=tuple(map(float, np.sqrt(np.mean(e**2, axis=0)))),
                        max_tau=tuple(map(float, np.max(np.abs(record.tau), axis=0))),
                        reached=reached)


def _bits(metrics: TrialMetrics):
    return [np.array(v, dtype=float).tobytes() for v in
            (metrics.max_abs_error, metrics.rms_error, metrics.max_tau)]


@pytest.mark.parametrize("seed", range(4))
def test_trial_metrics_and_their_json_are_unchanged(seed):
    rec = _record(n=3001, seed=seed)
    for tolerance, channels in ((None, (0, 1, 2, 3)), ((1e-3, 2e-3), (0, 2)), ((10.0, 10.0),
                                                                           (0, 1, 2, 3))):
        new, old = trial_metrics(rec, tolerance, channels), _old_trial_metrics(rec, tolerance,
                                                                              channels)
        assert new == old and _bits(new) == _bits(old)
        as_was = {k: (list(v) if isinstance(v, tuple) else v)
                  for k, v in dataclasses.asdict(old).items()}
        assert new.to_dict() == as_was and list(new.to_dict()) == list(as_was)


def _old_max_error(guard, record):
    return float(np.max(np.abs(record.error[:, list(guard.channels)])))


def test_guard_max_error_is_unchanged():
    for channels in ((0, 1, 2, 3), (0, 2), (3,)):
        guard = DivergenceGuard(channels=channels)
        for seed in range(3):
            rec = _record(seed=seed)
            assert guard.max_error(rec) == _old_max_error(guard, rec)


def test_guard_messages_are_unchanged():
    guard = DivergenceGuard(torque_limit=5.0, growth=10.0, floor=1e-9, motor_limit=2.0,
                            speed_limit=1.0)
    rec = _record(tau=np.zeros((301, 2)), y=np.zeros((301, 4)))
    assert guard.check(rec, []) is None

    y = np.zeros((301, 4))
    y[120, 1] = np.nan
    y[200, 0] = np.inf
    msg = guard.check(_record(y=y, tau=np.zeros((301, 2))), [1.0])
    assert msg == "trial 3: NaN/Inf in the outputs or torques from t=0.12 s"
    tau = np.zeros((301, 2))
    tau[250, 0] = -np.inf
    assert "NaN/Inf" in guard.check(_record(y=np.zeros((301, 4)), tau=tau), [])

    tau = np.zeros((301, 2))
    tau[40, 1], tau[30, 0] = 7.0, -6.0       # the first node over the limit is named
    msg = guard.check(_record(y=np.zeros((301, 4)), tau=tau), [])
    assert msg == ("trial 3: applied torque -6 N m on channel tau_pivot at t=0.03 s exceeds "
                   "the limit 5 N m")
    tau = np.zeros((301, 2))
    tau[50, 1] = 3.0
    assert "exceeds the motor's limit 2 N m" in guard.check(
        _record(y=np.zeros((301, 4)), tau=tau), [])
    y = np.zeros((301, 4))
    y[60, 3] = -1.5
    assert "wheel speed -1.5 rad/s" in guard.check(_record(y=y, tau=np.zeros((301, 2))), [])

    rec = _record(tau=np.zeros((301, 2)), y=np.zeros((301, 4)))
    err = guard.max_error(rec)
    grown = guard.check(rec, [err / 20, 1.0])
    assert grown.startswith("trial 3: the error is growing over trials")
    assert guard.check(rec, [err / 20]) == grown          # only the smallest counts
    assert guard.check(rec, [err / 20], max_error=err) == grown
    assert guard.check(rec, [err / 5], max_error=err) is None


@pytest.mark.fmu
def test_run_experiment_fills_the_callers_metrics_list(fmu_paths):
    from ilc.experiment.run import run_experiment
    from ilc.experiment.scenarios import scenario

    seen = []
    metrics = []

    def progress(rec):      # the trial's metrics are in the list before progress is called
        seen.append(len(metrics))

    res = run_experiment(scenario("pd-type").replace(trials=3, horizon=0.2), progress=progress,
                         metrics=metrics)
    assert res.metrics is metrics and [m.trial for m in metrics] == [1, 2, 3]
    assert seen == [1, 2, 3]
    for rec in res.records:
        assert metrics[rec.trial - 1] == _old_trial_metrics(
            rec, tuple(res.experiment.target), res.problem.error_channels)


@pytest.mark.fmu
def test_one_instance_for_several_experiments_gives_what_fresh_instances_give(fmu_paths):
    """``ilc reproduce`` runs its scenarios and their verifications on one FMU instance:
    each run resets it, so its results are those of a fresh instance, bit for bit."""
    from ilc.experiment.run import run_experiment, verify_feedforward
    from ilc.experiment.scenarios import paper_experiment
    from ilc.fmi.access3 import open_cosimulation

    problems = [paper_experiment(k, trials=3, horizon=0.3).resolve()
                for k in ("exp-d-type", "d-type", "pd-type")]
    assert len({str(p.fmu_path) for p in problems}) == 1
    fresh = []
    for p in problems:
        res = run_experiment(p)
        fresh.append((res, verify_feedforward(p, res.records[-1].u_ff, 1e-12)))
    shared = open_cosimulation(problems[0].fmu_path)
    try:
        for p, (want, want_verified) in zip(problems, fresh, strict=True):
            res = run_experiment(p, instance=shared)
            verified = verify_feedforward(p, res.records[-1].u_ff, 1e-12, instance=shared)
            assert [_bits(m) for m in res.metrics] == [_bits(m) for m in want.metrics]
            for a, b in zip(res.records, want.records, strict=True):
                assert a.y.tobytes() == b.y.tobytes() and a.tau.tobytes() == b.tau.tobytes()
            assert np.array(verified).tobytes() == np.array(want_verified).tobytes()
    finally:
        shared.close()
