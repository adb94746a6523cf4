"""A master script: sweep the D gain of the paper's PD-type law, and compare laws.

Each experiment is built from a named scenario with ``replace`` (dotted keys
reach into the law), resolved once into a frozen, picklable problem (what a
process pool or a cluster would be sent), and run on the FMU.  The table
lists, per experiment, the last trial's Errors 1-4 (eq. 18-19).

    python examples/gain_sweep.py --trials 5 --horizon 1.0
"""

import argparse
import pickle

import ilc


def experiments(trials: int, horizon: float) -> list:
    base = ilc.scenario("pd-type").replace(trials=trials, horizon=horizon)
    sweep = [base.replace(name=f"pd Kd={kd:g}", **{"law.Kd": kd}) for kd in (100.0, 200.0, 400.0)]
    # the same loop, but learning by norm-optimal ILC instead of storing the applied torque
    norm_optimal = base.replace(name="norm-optimal", law={"type": "norm-optimal", "r": 1e-9})
    return [*sweep, norm_optimal]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--horizon", type=float, default=3.0)
    args = ap.parse_args(argv)
    print(f"{'experiment':<16}{'law':<34}" + "".join(f"{n:>12}" for n in ilc.plant.ERROR_NAMES))
    for exp in experiments(args.trials, args.horizon):
        problem = pickle.loads(pickle.dumps(exp.resolve()))   # as a worker would receive it
        result = ilc.run_experiment(problem)
        if result.run.stopped:
            print(f"{exp.name}: stopped: {result.run.stopped}")
            continue
        errors = result.metrics[-1].max_abs_error
        print(f"{exp.name:<16}{result.law[:33]:<34}" + "".join(f"{e:12.3e}" for e in errors))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
