"""The native trial loop (fmu/native, ilc.master.native) against the Python loop.

Both loops must give bitwise the same outputs and applied torques: on both project FMUs
in every placement the runner supports (feedback in the ClosedLoop FMU, sampled in the
master, none), with and without interpolated inputs, for the sampled controller's period,
delay, quantisation and noise, and on a third, independently written FMU
(tests/fmus/oscillator, built here) whose inputs use derivative orders 1 and 2.  A failing
FMU stops both loops at the same step with the same error and the same log message.
"""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ilc.cli.main import build_parser
from ilc.errors import ConfigurationError
from ilc.fmi import fmi_headers_dir, fmu_path
from ilc.fmi.interpolation import input_polynomials
from ilc.laws.operators import Gain
from ilc.master import TrialError, TrialRunner, time_grid
from ilc.master import native as native_module
from ilc.master.runner import SampledFeedback
from ilc.plant import CLOSED_LOOP, PLANT

OSCILLATOR = Path(__file__).resolve().parent / "fmus" / "oscillator"
T = time_grid(0.3, 1e-3)
X0 = [0.05, -0.1, 0.2, 1.0]
#: the paper's PD gains with cross terms, growing as exp(0.8 t) (continuous, in the FMU)
FEEDBACK = Gain([[80.0, 5.0, 400.0, 0.0], [0.0, 80.0, -3.0, 400.0]], rate=0.8)
#: a gain the 1 ms sampling keeps stable, with cross terms and a zero entry
SAMPLED = Gain([[8.0, 0.5, 1.0, 0.0], [0.0, 2.0, -0.1, 0.5]], rate=0.8)
#: the same with a gain on the controller's previous output, cross-coupled, one entry zero
SAMPLED_PREV = Gain(SAMPLED.K, rate=0.8, K_prev=[[0.3, -0.2], [0.0, 0.15]])
ENCODER = 2 * np.pi / 4096


@pytest.fixture(scope="module", autouse=True)
def native_built():
    if native_module.native_loop() is None:
        pytest.fail(f"no {native_module.LIBRARY_NAME}: 'ilc build-fmu' builds it with the FMUs")


def signals(t=T):
    u_ff = np.c_[0.02 * np.sin(7 * t), 0.05 * np.cos(3 * t) - 0.01]
    ref = np.c_[0.1 * np.sin(2 * t), -0.3 * t, 0.2 * np.cos(2 * t), np.full_like(t, -0.3)]
    return u_ff, ref


def both_loops(path, noise=None, trials=2, **kw):
    """Records of ``trials`` trials by each loop (two trials: the reset path too)."""
    u_ff, ref = signals()
    out = {}
    for loop in ("python", "native"):
        with TrialRunner(path, T, X0, loop=loop, **kw) as runner:
            assert runner.loop == loop
            out[loop] = [runner.run_trial(u_ff * (1 + k), ref, noise=noise) for k in range(trials)]
    return out


def assert_bitwise(out):
    for py, nat in zip(out["python"], out["native"], strict=True):
        assert np.all(np.isfinite(nat.y))
        np.testing.assert_array_equal(nat.y, py.y)
        np.testing.assert_array_equal(nat.tau, py.tau)
        assert nat.y.tobytes() == py.y.tobytes() and nat.tau.tobytes() == py.tau.tobytes()


@pytest.mark.fmu
@pytest.mark.parametrize("interpolation", [0, 2])
@pytest.mark.parametrize("reset", ["reset", "state"])
def test_closed_loop_fmu_placement_bitwise(interpolation, reset):
    assert_bitwise(both_loops(fmu_path(CLOSED_LOOP), feedback=FEEDBACK, placement="fmu",
                              interpolation=interpolation, reset=reset))


@pytest.mark.fmu
@pytest.mark.parametrize("interpolation", [0, 1, 2])
def test_master_placement_bitwise(interpolation):
    assert_bitwise(both_loops(fmu_path(PLANT), feedback=SAMPLED, placement="master",
                              interpolation=interpolation))


@pytest.mark.fmu
@pytest.mark.parametrize("loop", ["python", "native"])
def test_a_new_reference_is_picked_up(loop):
    """The reference's derivatives are reused while it repeats, and only then."""
    u_ff, ref = signals()
    other = ref + np.c_[0.01 * np.sin(11 * T), 0 * T, 0.11 * np.cos(11 * T), 0 * T]
    kw = {"feedback": FEEDBACK, "placement": "fmu", "loop": loop}
    with TrialRunner(fmu_path(CLOSED_LOOP), T, X0, **kw) as r:
        r.run_trial(u_ff, ref)
        second = r.run_trial(u_ff, other)
        third = r.run_trial(u_ff, ref)
    for y_ref, rec in ((other, second), (ref, third)):
        with TrialRunner(fmu_path(CLOSED_LOOP), T, X0, **kw) as fresh:
            np.testing.assert_array_equal(rec.y, fresh.run_trial(u_ff, y_ref).y)


@pytest.mark.fmu
def test_plant_without_feedback_bitwise():
    assert_bitwise(both_loops(fmu_path(PLANT), interpolation=2))


@pytest.mark.fmu
@pytest.mark.parametrize("sampling", [
    SampledFeedback(period=1, delay=1),
    SampledFeedback(period=3, delay=0, quantum=(ENCODER, ENCODER, 0.0, 0.0)),
    SampledFeedback(period=2, delay=1, quantum=(ENCODER, 2 * np.pi / 1024, 1e-3, 0.0)),
])
def test_sampled_controller_bitwise_with_noise(sampling):
    noise = np.random.default_rng(7).normal(0.0, [1e-4, 1e-4, 1e-3, 1e-2], (T.size, 4))
    assert_bitwise(both_loops(fmu_path(PLANT), noise=noise, feedback=SAMPLED,
                              placement="master", interpolation=0, sampling=sampling))


@pytest.mark.fmu
@pytest.mark.parametrize("sampling", [
    SampledFeedback(),
    SampledFeedback(period=1, delay=1),
    SampledFeedback(period=3, delay=0, quantum=(ENCODER, ENCODER, 0.0, 0.0)),
    SampledFeedback(period=2, delay=1, quantum=(ENCODER, 2 * np.pi / 1024, 1e-3, 0.0)),
])
def test_previous_output_gain_bitwise_with_noise(sampling):
    """K_prev != 0: c_i = w K e_i - K_prev c_{i-1}, c_{i-1} the previous *sample*'s output."""
    noise = np.random.default_rng(8).normal(0.0, [1e-4, 1e-4, 1e-3, 1e-2], (T.size, 4))
    out = both_loops(fmu_path(PLANT), noise=noise, feedback=SAMPLED_PREV, placement="master",
                     interpolation=0, sampling=sampling)
    assert_bitwise(out)
    plain = both_loops(fmu_path(PLANT), noise=noise, feedback=SAMPLED, placement="master",
                       interpolation=0, sampling=sampling, trials=1)
    assert not np.array_equal(plain["native"][0].tau, out["native"][0].tau)   # K_prev acts


def quantised(y, q):
    return np.where(q > 0, np.floor(y / np.where(q > 0, q, 1.0) + 0.5) * q, y)


@pytest.mark.fmu
@pytest.mark.parametrize("loop", ["python", "native"])
def test_sampled_controller_holds_delays_and_quantises(loop):
    """The applied torque is the held, delayed controller output computed from the record."""
    period, q = 3, np.array([ENCODER, ENCODER, 1e-3, 0.0])
    noise = np.random.default_rng(3).normal(0.0, 1e-4, (T.size, 4))
    u_ff, ref = signals()
    with TrialRunner(fmu_path(PLANT), T, X0, feedback=SAMPLED, placement="master",
                     interpolation=0, loop=loop,
                     sampling=SampledFeedback(period=period, delay=1, quantum=tuple(q))) as r:
        rec = r.run_trial(u_ff, ref, noise=noise)
    measured = quantised(rec.y, q) + noise
    computed = SAMPLED.weight(T)[:, None] * ((ref - measured) @ SAMPLED.K.T)
    expected = np.zeros_like(u_ff)
    samples = np.arange(0, T.size, period)
    for a, b in zip(samples[1:], samples[2:].tolist() + [T.size], strict=True):
        expected[a:b] = computed[a - period]        # computed one sample earlier, then held
    np.testing.assert_allclose(rec.tau - u_ff, expected, rtol=1e-12, atol=1e-15)
    assert np.all(rec.tau[:period] == u_ff[:period])  # nothing computed before t0


@pytest.mark.parametrize("order", [0, 1, 2])
@pytest.mark.parametrize("rows", [3, 4, 3001])
def test_input_polynomials_in_c_are_the_python_ones_bit_for_bit(order, rows):
    rng = np.random.default_rng(rows + order)
    u = rng.normal(0.0, 1.0, (rows, 3)) * 10.0 ** rng.integers(-9, 3, (rows, 3))
    u[rows // 2] = [0.0, -0.0, 1e-300]
    h = 1e-3 if rows > 4 else 0.37
    du, d2u = input_polynomials(u, h, order)
    out = np.full((rows, 8), np.nan)
    native_module.native_loop().input_polynomials(u, h, order, out, 1, 5)
    assert out[:, 1:4].tobytes() == du.tobytes() and out[:, 5:8].tobytes() == d2u.tobytes()
    assert np.all(np.isnan(out[:, [0, 4]]))          # nothing written outside its columns


# ------------------------------------------------------------------ the third FMU
def build_oscillator(folder, fail_time=None):
    """Compile tests/fmus/oscillator into an extracted-FMU folder."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.fail("no C compiler (ci/install.sh installs gcc)")
    binaries = folder / "binaries" / "linux64"
    binaries.mkdir(parents=True)
    shutil.copy2(OSCILLATOR / "modelDescription.xml", folder / "modelDescription.xml")
    define = [] if fail_time is None else [f"-DOSCILLATOR_FAIL_TIME={fail_time!r}"]
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Wno-unused-parameter",
                    "-Werror", "-fPIC", "-shared", *define, f"-I{fmi_headers_dir()}",
                    str(OSCILLATOR / "oscillator.c"), "-lm", "-o",
                    str(binaries / "Oscillator.so")], check=True)
    return folder


@pytest.fixture(scope="module")
def oscillator(tmp_path_factory):
    return build_oscillator(tmp_path_factory.mktemp("oscillator"))


@pytest.fixture(scope="module")
def failing_oscillator(tmp_path_factory):
    return build_oscillator(tmp_path_factory.mktemp("oscillator_failing"), fail_time=0.05)


@pytest.mark.parametrize("interpolation", [0, 1, 2])
@pytest.mark.parametrize("feedback", [None, FEEDBACK])
def test_third_fmu_bitwise(oscillator, feedback, interpolation):
    assert_bitwise(both_loops(oscillator, feedback=feedback, placement="master",
                              interpolation=interpolation))


def test_third_fmu_sampled_bitwise(oscillator):
    noise = np.random.default_rng(11).normal(0.0, 1e-3, (T.size, 4))
    assert_bitwise(both_loops(oscillator, noise=noise, feedback=FEEDBACK, placement="master",
                              interpolation=2,
                              sampling=SampledFeedback(period=4, delay=1, quantum=(1e-3,) * 4)))
    prev = Gain(FEEDBACK.K, FEEDBACK.rate, K_prev=[[0.2, 0.1], [-0.1, 0.3]])
    assert_bitwise(both_loops(oscillator, noise=noise, feedback=prev, placement="master",
                              interpolation=2,
                              sampling=SampledFeedback(period=4, delay=0, quantum=(1e-3,) * 4)))


def test_third_fmu_receives_the_derivative_orders(oscillator):
    """Interpolated inputs change the result, and order 2 integrates a quadratic exactly."""
    t = time_grid(0.3, 1e-2)          # coarse: the input polynomial's terms matter
    u = np.c_[t**2, 1.0 - 3.0 * t]    # exactly representable by the quadratic polynomial
    ref = np.zeros((t.size, 4))
    y = {}
    for order in (0, 2):
        with TrialRunner(oscillator, t, X0, interpolation=order, loop="native") as r:
            y[order] = r.run_trial(u, ref).y
    assert np.max(np.abs(y[2] - y[0])) > 1e-5
    # the uncoupled check: with interpolation 2 the native and a fine Python-side ZOH differ
    # by the ZOH's error, which shrinks as the step does (a sanity bound, not a target)
    fine = time_grid(0.3, 1e-4)
    uf = np.c_[fine**2, 1.0 - 3.0 * fine]
    with TrialRunner(oscillator, fine, X0, interpolation=0, loop="native") as r:
        y_fine = r.run_trial(uf, np.zeros((fine.size, 4))).y[::100]
    assert np.max(np.abs(y[2] - y_fine)) < 0.1 * np.max(np.abs(y[0] - y_fine))


@pytest.mark.parametrize("feedback", [None, FEEDBACK])
def test_failing_fmu_stops_both_loops_alike(failing_oscillator, feedback, capfd):
    u_ff, ref = signals()
    errors = {}
    for loop in ("python", "native"):
        with TrialRunner(failing_oscillator, T, X0, feedback=feedback, placement="master",
                         loop=loop) as r:
            with pytest.raises(TrialError) as exc:
                r.run_trial(u_ff, ref)
            errors[loop] = (str(exc.value), r.outputs.copy())
            log = capfd.readouterr().out
            assert "failing at t=0.05 as asked" in log        # the FMU's log message arrived
            # the runner recovers: the next trial resets the FMU and fails the same way
            with pytest.raises(TrialError):
                r.run_trial(u_ff, ref)
    assert errors["native"][0] == errors["python"][0]
    assert "(step 50)" in errors["native"][0] and "FMI status 3" in errors["native"][0]
    np.testing.assert_array_equal(errors["native"][1], errors["python"][1])


def test_native_loop_in_c_under_sanitizers(tmp_path):
    """Every entry point of trial_loop.c over the oscillator, built with ASan and UBSan."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.fail("no C compiler (ci/install.sh installs gcc)")
    exe = tmp_path / "native_driver"
    native_src = Path(__file__).resolve().parents[1] / "fmu" / "native"
    subprocess.run([cc, "-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-Wno-unused-parameter",
                    "-Werror", "-ffp-contract=off", "-fsanitize=address,undefined",
                    "-fno-sanitize-recover=all", "-fno-omit-frame-pointer",
                    f"-I{fmi_headers_dir()}", f"-I{native_src}",
                    str(OSCILLATOR.parent / "native_driver.c"), str(native_src / "trial_loop.c"),
                    str(OSCILLATOR / "oscillator.c"), "-lm", "-o", str(exe)], check=True)
    res = subprocess.run([str(exe)], capture_output=True, text=True, timeout=120,
                         env={"ASAN_OPTIONS": "detect_leaks=1:halt_on_error=1",
                              "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1"})
    assert res.returncode == 0, res.stderr
    assert "native loop driver: ok" in res.stdout


def test_native_loop_refuses_buffers_it_would_overrun(oscillator):
    with TrialRunner(oscillator, T, X0, loop="native") as r:
        lib = native_module.native_loop()

        def run(**change):
            kw = {"functions": r._functions, "component": r.instance.c, "t": r._t, "h": r.h,
                  "vr_in": r._vr_in, "values": r.values, "vr_der": r._vr_der,
                  "order": r._order, "n_der": r._n_der, "derivatives": r.derivs,
                  "vr_out": r._vr_out, "outputs": r.outputs, **change}
            return lib.run_open(**kw)

        r._initialise()
        with pytest.raises(ConfigurationError, match="outputs must be C-contiguous"):
            run(outputs=np.zeros(r.outputs.shape, order="F"))
        with pytest.raises(ConfigurationError, match="vr_out has 4 entries, the buffers need 6"):
            run(outputs=np.zeros((T.size, 6)))
        with pytest.raises(ConfigurationError, match="derivatives must be"):
            run(derivatives=np.zeros((T.size - 1, r.derivs.shape[1])))
        assert run() is None         # the right buffers still run the trial


# ------------------------------------------------------------------ choosing the loop
@pytest.mark.fmu
def test_auto_is_native_when_built_and_env_forces_python(monkeypatch):
    with TrialRunner(fmu_path(PLANT), T, X0) as r:
        assert r.loop == "native"
    monkeypatch.setenv(native_module.LOOP_ENV, "python")
    with TrialRunner(fmu_path(PLANT), T, X0) as r:
        assert r.loop == "python"
    with native_module.default_loop("native"), TrialRunner(fmu_path(PLANT), T, X0) as r:
        assert r.loop == "native"
    assert native_module.os.environ[native_module.LOOP_ENV] == "python"


@pytest.mark.fmu
def test_unknown_or_unavailable_loop_is_one_clear_error(monkeypatch, tmp_path):
    with pytest.raises(ConfigurationError, match="trial loop must be one of"):
        TrialRunner(fmu_path(PLANT), T, X0, loop="fortran")
    plant = fmu_path(PLANT)
    monkeypatch.setenv("ILC_BUILD_DIR", str(tmp_path))
    monkeypatch.delenv("ILC_FMU_DIR", raising=False)
    monkeypatch.setattr(native_module, "PACKAGED_DIR", tmp_path / "none")
    with pytest.raises(ConfigurationError, match="native trial loop is not available.*build-fmu"):
        TrialRunner(plant, T, X0, loop="native")
    with TrialRunner(plant, T, X0, loop="auto") as r:
        assert r.loop == "python"
        rec = r.run_trial(*signals())
    assert np.all(np.isfinite(rec.y))


def test_sampled_feedback_refuses_bad_settings():
    for kw, match in [({"period": 0}, "period"), ({"delay": 2}, "delay"),
                      ({"quantum": (1.0, 2.0)}, "quantum"),
                      ({"quantum": (-1, 0, 0, 0)}, "quantum")]:
        with pytest.raises(ConfigurationError, match=match):
            SampledFeedback(**kw)
    assert SampledFeedback(quantum=(0, 0, 0, 0)).is_ideal


@pytest.mark.fmu
def test_sampling_and_noise_need_the_master_placement():
    u_ff, ref = signals()
    with pytest.raises(ConfigurationError, match="placement='master'"):
        TrialRunner(fmu_path(CLOSED_LOOP), T, X0, feedback=FEEDBACK, placement="fmu",
                    sampling=SampledFeedback(delay=1))
    with TrialRunner(fmu_path(PLANT), T, X0) as r, \
            pytest.raises(ConfigurationError, match="noise needs"):
        r.run_trial(u_ff, ref, noise=np.zeros((T.size, 4)))


def test_cli_run_has_the_trial_loop_option():
    args = build_parser().parse_args(["run", "--trial-loop", "python"])
    assert args.trial_loop == "python"
    with pytest.raises(ConfigurationError, match="--trial-loop"):
        build_parser().parse_args(["run", "--trial-loop", "fortran"])
