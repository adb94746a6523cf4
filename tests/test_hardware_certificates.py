"""Certificates of the hardware configuration's per-trial map (ilc.analysis.hardware).

The lifted map is checked against a step-by-step linear simulation of the
same sampled loop (zero-order hold, one-sample delay, Q-filter, learning
matrix, measurement noise) to round-off; the noise floor against the series
over trials; the robust set's construction; and the design model against
the hardware law's own model and step (ilc.laws.hardware).
"""

import numpy as np
import pytest

from ilc.analysis import hardware as hw
from ilc.errors import ConfigurationError
from ilc.laws.hardware import HardwareNormOptimal, SampledDelayedModel, delayed_dlqr
from ilc.laws.operators import QFilter
from ilc.plant.model import plant_parameters

H = 1e-3
N = 60


def _ci_script(name):
    """The module ``ci/<name>.py`` (scripts, not a package)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "ci" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _loop(delay=1, n=N):
    p = plant_parameters()
    gain = delayed_dlqr(p, H, delay)
    return hw.HardwareLoop(K=gain.K[1:2], h=H, n=n, delay=delay, params=p,
                           K_prev=float(getattr(gain, "K_prev", np.zeros((2, 2)))[1, 1]))


def _laws(loop, Gu):
    """(name, Q, L): the current-cycle law (L = lifted feedback) and norm-optimal, Q on/off."""
    Q = QFilter(300.0).matrix(loop.n + 1, loop.h)
    F = hw.lifted_feedback(loop.K, loop.n, loop.delay)
    Lno = hw.norm_optimal_gain(Gu, [1.0, 0.0, 1e-4, 0.0], 1e-9, 0.7)
    return [("current", None, F), ("current+Q", Q, F), ("norm-optimal+Q", Q, Lno)]


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("variation", [None, hw.PlantVariation({"mgl": 1.2, "i2": 0.8},
                                                               lag=1e-3, label="v")])
def test_lifted_map_matches_the_sampled_simulation(delay, variation):
    """u_{k+1} - u'_{k+1} = T (u_k - u'_k) and the noise response, against the time loop."""
    loop = _loop(delay)
    Gu_nom, _ = loop.lifted()
    Gu, Gn = loop.lifted(variation)
    rng = np.random.default_rng(3)
    t = np.arange(N + 1) * H
    ref = np.zeros((N + 1, 4))
    ref[:, 0] = 0.05 * np.sin(2 * np.pi * t / t[-1])
    ref[:, 2] = np.gradient(ref[:, 0], H)
    x0 = np.array([0.01, 0.0, -0.02, 0.0])
    noise = {k: 1e-3 * rng.standard_normal((N + 1, 4)) for k in range(1, 5)}
    for name, Q, L in _laws(loop, Gu_nom):
        def update(u, em, Q=Q, L=L):
            v = u + L @ em.ravel()
            return v if Q is None else Q @ v

        ua = rng.standard_normal(N + 1) * 1e-2
        ub = rng.standard_normal(N + 1) * 1e-2
        sa, ea = hw.simulate_trials(loop, variation, update, ua, x0, ref, 4)
        sb, eb = hw.simulate_trials(loop, variation, update, ub, x0, ref, 4)
        sn, en = hw.simulate_trials(loop, variation, update, ua, x0, ref, 4,
                                    noise=lambda k: noise[k])
        m = hw.HardwareMap(Gu, Gn, Q, L)
        T, Nn = m.T, m.noise_input
        du = ua - ub
        dn = np.zeros(N + 1)
        for k in range(4):
            scale = max(np.abs(sa[k]).max(), 1.0)
            assert np.abs((sa[k] - sb[k]) - du).max() <= 1e-9 * scale, name
            assert np.abs((sn[k] - sa[k]) - dn).max() <= 1e-9 * scale, name
            # the error: e_k - e'_k = -G_u (u_k - u'_k) (and -G_n n_k with noise)
            assert np.allclose((ea[k] - eb[k]).ravel(), -Gu @ du, rtol=0, atol=1e-10), name
            nk = noise[k + 1].ravel()
            assert np.allclose((en[k] - ea[k]).ravel(), -Gu @ dn - Gn @ nk, rtol=0,
                               atol=1e-10), name
            du = T @ du
            dn = T @ dn + Nn @ nk


def test_design_model_and_gain_are_the_hardware_laws():
    """G_u of the nominal loop is the law's SampledDelayedModel; the dense L its step."""
    loop = _loop(1, n=80)
    Gu, _ = loop.lifted()
    gain = delayed_dlqr(loop.params, H, 1)
    model = SampledDelayedModel(loop.params, H, loop.n, gain, 1)
    assert np.array_equal(model.matrix(), Gu[4:])
    assert not np.any(Gu[:4])
    law = HardwareNormOptimal(model, q=(1.0, 0.0, 1e-4, 0.0), r=1e-9, beta=0.7,
                              q_filter=QFilter(300.0))
    L = hw.norm_optimal_gain(Gu, law.q, law.r, law.beta)
    e = np.random.default_rng(0).standard_normal((loop.n, 4))
    du = law.beta * law.step(e)
    got = L @ np.vstack([np.zeros((1, 4)), e]).ravel()
    assert np.allclose(got, du, rtol=0, atol=1e-9 * np.abs(du).max())
    Q = law.q_filter.matrix(loop.n + 1, H)
    T = hw.HardwareMap(Gu, np.zeros((Gu.shape[0],) * 2), Q, L).T
    assert np.allclose(T, law.iteration_matrix(), rtol=0, atol=1e-8)


def test_noise_floor_is_the_series_over_trials():
    """X_u = T X_u T' + N Sigma N' against the summed series; Cov(e) assembled from it."""
    loop = _loop(1, n=40)
    Gu, Gn = loop.lifted()
    L = hw.norm_optimal_gain(Gu, [1.0, 0.0, 1e-4, 0.0], 1e-9, 0.5)
    m = hw.HardwareMap(Gu, Gn, QFilter(300.0).matrix(41, H), L)
    var = hw.noise_covariance([1e-4, 0.0, 1e-3, 0.0], [2 * np.pi / 65536, 0, 0, 0], loop.n)
    assert var[0] == pytest.approx(1e-8 + (2 * np.pi / 65536) ** 2 / 12)
    floor = hw.noise_floor(m, var, draws=2000)
    T, Nn = m.T, m.noise_input
    X, term = np.zeros((41, 41)), (Nn * var) @ Nn.T
    for _ in range(3000):
        X += term
        term = T @ term @ T.T
    cov = Gu[0::4] @ X @ Gu[0::4].T + (Gn[0::4] * var) @ Gn[0::4].T
    assert np.allclose(floor["std"], np.sqrt(np.diag(cov)), rtol=1e-8)
    assert floor["rms"] == pytest.approx(np.sqrt(np.mean(np.diag(cov)[1:])), rel=1e-8)
    assert floor["rms"] < floor["max"] < floor["max_p90"]


def test_weighted_norm_contracts_where_the_two_norm_does_not():
    """A non-normal T with rho < 1 <= ||T||: the Lyapunov norm contracts as stated."""
    T = np.array([[0.5, 4.0], [0.0, 0.5]])
    w = hw.lyapunov_norm(T)
    P = hw.stein(T.T, np.eye(2))
    assert np.allclose(T.T @ P @ T, P - np.eye(2))
    v = np.random.default_rng(0).standard_normal((2, 50))
    ratio = np.sqrt(np.einsum("ik,ij,jk->k", T @ v, P, T @ v) / np.einsum("ik,ij,jk->k", v, P, v))
    assert ratio.max() <= w["rate"] * (1 + 1e-12)
    assert hw.lyapunov_norm(np.diag([1.0, 0.5])) is None
    with pytest.raises(ConfigurationError, match="does not converge"):
        hw.stein(np.diag([1.0, 0.5]), np.eye(2))


def test_uncertainty_set_and_robust_certificate():
    """Latin-hypercube samples within +-20 %, the 32 vertices, the lag on every plant."""
    plants = hw.uncertainty_set(samples=10, seed=1)
    assert len(plants) == 1 + 10 + 32
    assert all(p.lag == hw.LAG_TIME_CONSTANT for p in plants)
    for p in plants[1:]:
        for k in hw.UNCERTAIN_PARAMETERS:
            assert 0.8 - 1e-12 <= p.scale(k) <= 1.2 + 1e-12
    A, B, C = hw.continuous_model(None, hw.PlantVariation({"mgl": 1.2}))
    A0, _, _ = hw.continuous_model(None)
    assert A[2, 0] == pytest.approx(1.2 * A0[2, 0]) and A.shape == (4, 4)
    assert hw.continuous_model(None, plants[0])[0].shape == (5, 5)
    loop = _loop(1, n=50)
    Gu, _ = loop.lifted()
    L = hw.norm_optimal_gain(Gu, [1.0, 0.0, 1e-4, 0.0], 1e-9, 0.5)
    rc = hw.robust_certificate(loop, QFilter(300.0).matrix(51, H), L, plants[:5])
    assert rc.worst_rho == rc.rho.max() and len(rc.norm) == 5
    assert set(rc.failures) == {p.label for p, r in zip(plants[:5], rc.rho, strict=True)
                                if r >= 1}
    with pytest.raises(ConfigurationError, match="unknown parameter"):
        hw.PlantVariation({"g": 1.1})


def test_iterative_radius_and_norm_agree_with_dense(monkeypatch):
    """ARPACK above DENSE_LIMIT gives LAPACK's numbers on a hardware map."""
    monkeypatch.setattr(hw, "DENSE_LIMIT", 100)
    loop = _loop(1, n=140)
    Gu, Gn = loop.lifted()
    L = hw.norm_optimal_gain(Gu, [1.0, 0.0, 1e-4, 0.0], 1e-9, 0.7)
    T = hw.HardwareMap(Gu, Gn, QFilter(300.0).matrix(loop.n + 1, H), L).T
    assert hw.spectral_radius(T) == pytest.approx(np.max(np.abs(np.linalg.eigvals(T))),
                                                  rel=1e-8)
    assert hw.norm2(T) == pytest.approx(np.linalg.norm(T, 2), rel=1e-8)


def test_one_blas_thread_restores_the_thread_count():
    """The section's BLAS limit is undone afterwards (numpy's OpenBLAS, when found)."""
    import ctypes

    from ilc.reports.hardware_study import _BLAS_THREADS, one_blas_thread

    with open("/proc/self/maps") as maps:
        paths = sorted({ln.split()[-1] for ln in maps if "openblas" in ln and ".so" in ln})
    counts = []
    for path in paths:
        lib = ctypes.CDLL(path)
        for get, _ in _BLAS_THREADS:
            if hasattr(lib, get):
                counts.append(getattr(lib, get))
                break
    before = [int(g()) for g in counts]
    with one_blas_thread():
        assert all(int(g()) == 1 for g in counts)
    assert [int(g()) for g in counts] == before


@pytest.mark.fmu
def test_hardware_section_is_formatted_from_the_study():
    """compute_hardware on a short trial; the section prints its numbers, nothing typed."""
    from ilc.reports.analysis import _hardware
    from ilc.reports.hardware_study import compute_hardware
    from ilc.reports.render import Document, fmt

    study = compute_hardware(horizon=0.1, trials=4, robust_samples=2, cutoffs=(1000.0,),
                             margins=True)
    assert study.n == 100 and len(study.measured_rms) == 4
    assert study.robust["samples"] == 1 + 2 + 32
    assert [t.cutoff for t in study.trade_off] == [300.0, 1000.0]    # the law's own and one
    assert study.trade_off[0].rho == study.plant.rho
    assert all(t.margin == pytest.approx(1 - t.worst_rho) for t in study.trade_off)
    doc = Document("t")
    _hardware(doc, study, {})
    md = doc.markdown()
    for v in (study.plant.rho, study.design.rho, study.robust["worst_rho"]):
        assert fmt(v, 4) in md
    assert fmt(study.plant.floor_rms) in md and "Uncertainty set, on a 0.1 s trial: 35 plants" in md
    assert "--hardware full` certifies the scenario's own 3 s trial" in md


@pytest.mark.fmu
def test_set_and_trade_off_on_their_own_trial():
    """set_horizon: certificates on one trial, the set and the trade-off on another.

    The study states both lengths, the section says which trial T is (the
    scenario's own when the lengths agree), and the set's numbers are those
    of a study run wholly on the short trial.
    """
    from dataclasses import replace

    from ilc.reports.analysis import _hardware
    from ilc.reports.hardware_study import compute_hardware
    from ilc.reports.render import Document

    both = compute_hardware(horizon=0.12, trials=3, robust_samples=1, set_horizon=0.08)
    short = compute_hardware(horizon=0.08, run=False, robust_samples=1)
    assert both.n == 120 and both.horizon == pytest.approx(0.12)
    assert both.set_horizon == pytest.approx(0.08) and both.scenario_horizon == 3.0
    assert both.robust["worst_norm"] == pytest.approx(short.robust["worst_norm"], rel=1e-12)
    assert both.plant.rho != pytest.approx(short.plant.rho, rel=1e-6)
    doc = Document("t")
    _hardware(doc, replace(both, scenario_horizon=both.horizon), {})
    md = doc.markdown()
    assert "Here T is the scenario's own 0.12 s trial (N = 120)" in md
    assert "Uncertainty set, on a 0.08 s trial" in md


def test_never_acting_last_sample_is_left_out():
    """Without a Q-filter u(t_N) is a fixed mode (eigenvalue 1) no error sees: set aside."""
    loop = _loop(1, n=50)
    Gu, Gn = loop.lifted()
    L = hw.norm_optimal_gain(Gu, [1.0, 0.0, 1e-4, 0.0], 1e-9, 1.0)
    m = hw.HardwareMap(Gu, Gn, None, L)
    T = m.T
    assert np.max(np.abs(np.linalg.eigvals(T))) == pytest.approx(1.0, abs=1e-12)
    c = m.certificate()
    assert c["acting"] == 50 and c["rho"] < 0.5
    assert c["rho"] == pytest.approx(np.max(np.abs(np.linalg.eigvals(T[:50, :50]))))
    var = hw.noise_covariance([1e-4, 0.0, 1e-3, 0.0], None, 50)
    assert hw.noise_floor(m, var)["rms"] > 0
    # a Q-filter mixes u(t_N) back in: every sample counts
    mq = hw.HardwareMap(Gu, Gn, QFilter(300.0).matrix(51, H), L)
    assert mq.certificate()["acting"] == 51


@pytest.mark.fmu
def test_hardware_figures_are_drawn(tmp_path):
    """Both hardware figures from a study, written by the report's figure step."""
    from ilc.reports.analysis import HARDWARE_FIGURES, _figures
    from ilc.reports.analysis_study import AnalysisResult
    from ilc.reports.hardware_study import compute_hardware

    study = compute_hardware(horizon=0.1, trials=3, cutoffs=(1000.0,))
    files = _figures(AnalysisResult({}, {}, [], {}, hardware=study), tmp_path)
    assert files == HARDWARE_FIGURES
    assert all((tmp_path / f).stat().st_size > 1000 for f in files.values())


@pytest.mark.fmu
def test_montecarlo_script_runs(capsys):
    """ci/montecarlo_hardware.py on two plants and a short trial: the table and the summary."""
    mod = _ci_script("montecarlo_hardware")
    assert mod.main(["--samples", "1", "--no-vertices", "--trials", "4", "--horizon", "0.1",
                     "--scenario", "hardware"]) == 0
    out = capsys.readouterr().out
    assert "nominal" in out and "LHS 1" in out
    assert "summary: hardware: 2/2 converge, 0 disagreements" in out
    # rho is computed only where the norm does not certify: the verdict must not need it
    assert mod._predicted(float("nan"), 0.5) == "converges"
    assert mod._predicted(0.9, 1.2) == "converges"
    assert mod._predicted(float("nan"), 1.2) == "diverges"
    assert mod._predicted(1.01, 1.2) == "diverges"


@pytest.mark.parametrize("delay, K_prev", [(1, None), (1, 0.4), (0, 0.3)])
def test_trial_map_equals_the_dense_lifted_map(delay, K_prev):
    """trial_map (Markov parameters and Riccati sweeps) is the dense map to round-off.

    On a varied plant with the unmodelled lag, with the Q-filter and noise on
    every channel: T, the floor's covariance parts, the certificate and the
    floor; also the robust certificate through the sweep against the dense L.
    """
    n = 70
    loop = _loop(delay, n)
    if K_prev is not None:
        loop = hw.HardwareLoop(K=loop.K, h=H, n=n, delay=delay, params=loop.params,
                               K_prev=K_prev)
    q, r, beta = [1.0, 0.0, 1e-4, 0.0], 1e-9, 0.6
    Gu_nom, _ = loop.lifted()
    L = hw.norm_optimal_gain(Gu_nom, q, r, beta)
    Phi, Bu, _, Cz = loop.closed_loop(None)
    sweep = hw.NormOptimalSweep(Phi, Bu, Cz, q, r, n, beta)
    v = hw.PlantVariation({"mgl": 1.15, "i1": 0.85}, lag=1e-3, label="v")
    Gu, Gn = loop.lifted(v)
    Q = QFilter(300.0, edge="zero").matrix(n + 1, H)
    var4 = np.array([1e-8, 1e-9, 4e-6, 1e-6])
    dense = hw.HardwareMap(Gu, Gn, Q, L).trial_map(np.tile(var4, n + 1))
    fast = hw.trial_map(loop, v, sweep, Q, var4, chunk=13)
    scale = np.abs(dense.T).max()
    assert np.abs(fast.T - dense.T).max() <= 1e-12 * scale
    assert np.array_equal(fast.output, dense.output)
    # the noise columns come in another order: compare the covariances they give
    W_d, W_f = dense.noise @ dense.noise.T, fast.noise @ fast.noise.T
    assert np.abs(W_f - W_d).max() <= 1e-12 * np.abs(W_d).max()
    S_d = dense.output_noise @ dense.output_noise.T
    S_f = fast.output_noise @ fast.output_noise.T
    assert np.abs(S_f - S_d).max() <= 1e-12 * np.abs(S_d).max()
    cd, cf = dense.certificate(), fast.certificate()
    assert cf["acting"] == cd["acting"]
    assert cf["rho"] == pytest.approx(cd["rho"], rel=1e-10)
    assert cf["norm"] == pytest.approx(cd["norm"], rel=1e-10)
    fd, ff = dense.floor(draws=200), fast.floor(draws=200)
    assert np.allclose(ff["std"], fd["std"], rtol=1e-9, atol=0)
    assert ff["max"] == pytest.approx(fd["max"], rel=1e-6)
    rd = hw.robust_certificate(loop, Q, L, [v])
    rf = hw.robust_certificate(loop, Q, sweep, [v])
    assert rf.rho[0] == pytest.approx(rd.rho[0], rel=1e-10)
    assert rf.norm[0] == pytest.approx(rd.norm[0], rel=1e-10)


def test_sweep_is_the_hardware_laws_step():
    """NormOptimalSweep on blocks equals the law's step column by column, and both the
    dense ``beta (G' W G + r I)^-1 G' W`` (an independent solve)."""
    loop = _loop(1, n=90)
    gain = delayed_dlqr(loop.params, H, 1)
    model = SampledDelayedModel(loop.params, H, loop.n, gain, 1)
    law = HardwareNormOptimal(model, q=(1.0, 0.0, 1e-4, 0.0), r=1e-9, beta=0.7)
    Phi, Bu, _, Cz = loop.closed_loop(None)
    sweep = hw.NormOptimalSweep(Phi, Bu, Cz, law.q, law.r, loop.n, law.beta)
    e = np.random.default_rng(5).standard_normal((loop.n, 4, 3))
    got = sweep.apply(np.einsum("dc,ncm->ndm", sweep.CW, e))
    Gu, _ = loop.lifted()
    L = hw.norm_optimal_gain(Gu, law.q, law.r, law.beta)
    for m in range(3):
        want = law.beta * law.step(e[:, :, m])
        assert np.allclose(got[:, m], want, rtol=0, atol=1e-12 * np.abs(want).max())
        dense = L @ np.vstack([np.zeros((1, 4)), e[:, :, m]]).ravel()
        assert np.allclose(got[:, m], dense, rtol=0, atol=1e-9 * np.abs(dense).max())


def test_floor_needs_noise_and_norm_of_a_long_square_map():
    """A noise-free TrialMap has no floor (one line); norm2 above DENSE_LIMIT is the SVD's."""
    loop = _loop(1, n=30)
    Phi, Bu, _, Cz = loop.closed_loop(None)
    sweep = hw.NormOptimalSweep(Phi, Bu, Cz, [1.0, 0.0, 1e-4, 0.0], 1e-9, loop.n)
    with pytest.raises(ConfigurationError, match="no measurement noise"):
        hw.trial_map(loop, None, sweep).floor()
    with pytest.raises(ConfigurationError, match="steps"):
        hw.trial_map(_loop(1, n=31), None, sweep)
    M = np.random.default_rng(2).standard_normal((hw.DENSE_LIMIT + 5,) * 2)
    assert hw.norm2(M) == pytest.approx(np.linalg.svd(M, compute_uv=False)[0], rel=1e-12)


@pytest.mark.fmu
def test_fmu_updates_contract_within_the_certified_norm():
    """The FMU run's feedforward updates shrink by at most ||T||_2 per trial.

    ``hardware-noise-free`` on a 1 s trial with the wheel pre-spun so that it
    never reverses (away from the smoothed Coulomb friction's steep middle the
    actuator is linear enough): ``du_k = u_{k+1} - u_k`` obeys
    ``||du_k|| <= ||T||_2 ||du_{k-1}||`` in every trial above the floor, and
    the theta1 error falls every trial until it reaches the integrator's.
    """
    from ilc.experiment.run import run_experiment
    from ilc.reports.hardware_study import fmu_variation, hardware_loop, hardware_problem, law_parts

    p = hardware_problem("hardware-noise-free", 1.0, trials=8,
                         **{"hardware.wheel_prespin": -300.0})
    loop = hardware_loop(p)
    Q, sweep = law_parts(p, loop)
    tmap = hw.trial_map(loop, fmu_variation(p), sweep, Q)
    k = tmap.acting()
    norm = tmap.certificate(weighted=False)["norm"]
    assert norm < 1.0
    res = run_experiment(p, keep_traces="all")
    assert res.run.completed == 8
    u = np.array([r.u_ff[:k, 1] for r in res.records])
    du = np.linalg.norm(np.diff(u, axis=0), axis=1)
    above = du[1:] > 1e-9 * du[0]
    assert above.sum() >= 5
    assert np.all((du[1:] <= norm * du[:-1])[above])
    e1 = [m.max_abs_error[0] for m in res.metrics]
    assert all(b < a for a, b in zip(e1[:4], e1[1:4], strict=False))


@pytest.mark.fmu
def test_hardware_checks_script_runs(capsys):
    """ci/hardware_checks.py prints the model accuracy and the contraction table."""
    mod = _ci_script("hardware_checks")
    assert mod.main(["--trials", "3"]) == 0
    out = capsys.readouterr().out
    acc = {}
    for name in ("with K_prev (as it runs)", "without K_prev", "without the delay"):
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(name))
        acc[name] = float(line.split()[-1])
    assert acc["with K_prev (as it runs)"] < 1e-4
    assert min(acc["without K_prev"], acc["without the delay"]) > 10 * acc[
        "with K_prev (as it runs)"]
    assert "from rest: ||T||_2 = " in out and "pre-spun to -300 rad/s" in out
