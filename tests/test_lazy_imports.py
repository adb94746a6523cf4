"""What the package's start-up imports, and the lazy pieces that keep it small (issue 9).

``import ilc``, the CLI's start-up and ``ilc run`` import neither scipy (about a third of a
second of CPU here) nor matplotlib, dask, pandas or python-control; ``ilc reproduce``
imports matplotlib for its figures and still no scipy.  The laws, analyses and stencils
that need scipy load on first use, and give the same results as when they loaded eagerly.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

#: modules the start-up of a command that only steps the FMU must not import
HEAVY = ("scipy", "matplotlib", "dask", "distributed", "pandas", "control", "tqdm")

_PROBE = """
import sys
{code}
print(sorted(m for m in {heavy!r} if m in sys.modules))
"""


def _imported(code: str, heavy=HEAVY) -> list[str]:
    """The heavy modules a fresh interpreter has imported after running ``code``."""
    out = subprocess.run([sys.executable, "-c", _PROBE.format(code=code, heavy=heavy)],
                         check=True, capture_output=True, text=True, env=dict(os.environ))
    return eval(out.stdout.strip().splitlines()[-1])   # a list of names printed by the probe


@pytest.mark.parametrize("code", [
    "import ilc",
    "import ilc.laws, ilc.analysis, ilc.experiment, ilc.master, ilc.batch, ilc.reports",
    "from ilc.cli.main import main, build_parser; build_parser()",
    pytest.param("import ilc; ilc.law_class('current'); ilc.scenario('pd-type').resolve()",
                 marks=pytest.mark.fmu, id="resolve"),
])
def test_start_up_imports_no_heavy_module(code):
    assert _imported(code) == []


@pytest.mark.fmu
def test_run_imports_no_heavy_module(tmp_path):
    code = ("from ilc.cli.main import main; main(['run', '--scenario', 'pd-type', '--trials', "
            f"'2', '--horizon', '0.2', '--out', {str(tmp_path / 'run')!r}, '--quiet'])")
    assert _imported(code) == []


@pytest.mark.fmu
def test_reproduce_imports_matplotlib_but_not_scipy(tmp_path):
    code = ("import contextlib, io\nfrom ilc.reports.reproduce import reproduce\n"
            f"reproduce({str(tmp_path / 'rep')!r}, trials=2, horizon=0.2, stream=io.StringIO())")
    assert _imported(code, ("scipy", "matplotlib", "control")) == ["matplotlib"]


def test_the_laws_that_need_scipy_load_when_used():
    code = """
import sys
import ilc.laws as laws
assert laws.law_types() == ('previous', 'current', 'combined', 'paper-steps', 'none',
                            'hardware-norm-optimal', 'norm-optimal'), laws.law_types()
assert 'norm-optimal' in laws.LAWS and 'ilc.laws.norm_optimal' not in sys.modules
cls = laws.law_class('norm-optimal')
assert cls.__name__ == 'NormOptimal' and cls is laws.NormOptimal
import ilc
assert ilc.NormOptimal is cls and ilc.LAWS['norm-optimal'] is cls
assert [c.type for c in laws.LAWS.values()] == list(laws.law_types())
assert laws.HardwareNormOptimal.type == 'hardware-norm-optimal'
print('ok')
"""
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    assert out.strip() == "ok"


def test_the_registry_refuses_a_type_twice_and_names_unknown_ones():
    from ilc.errors import ConfigurationError
    from ilc.laws import LAWS, CurrentCycle, law_class

    with pytest.raises(ValueError, match="registered twice"):
        LAWS.add(CurrentCycle)
    with pytest.raises(ConfigurationError, match="norm-optimal.*got 'nope'"):
        law_class("nope")
    with pytest.raises(ConfigurationError):
        law_class(["unhashable"])


def test_the_analysis_exports_load_on_first_use():
    import ilc.analysis as analysis
    from ilc.analysis import lifted, sampled

    assert analysis.TrialModel is lifted.TrialModel
    assert analysis.critical_step is sampled.critical_step
    assert analysis.lifted is lifted
    assert set(analysis.__all__) <= set(dir(analysis))
    with pytest.raises(AttributeError):
        analysis.no_such_name   # noqa: B018


def test_expm_stack_moved_without_change():
    import scipy.linalg as sla

    from ilc.analysis.expm import expm_stack
    from ilc.analysis.lifted import expm_stack as from_lifted

    assert from_lifted is expm_stack
    rng = np.random.default_rng(3)
    M = rng.standard_normal((5, 6, 6))
    for E, m in zip(expm_stack(M), M, strict=True):
        np.testing.assert_allclose(E, sla.expm(m), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(expm_stack(M[0]), sla.expm(M[0]))


def _old_stencil(n_nodes, h, order):
    """The stencil as it was built before (scipy.sparse throughout), for comparison."""
    import scipy.sparse as sp

    n = n_nodes - 1
    Sa = sp.eye(n, n + 1, format="csr")
    zero = sp.csr_matrix((n, n + 1))
    if order == 0:
        return Sa, (zero, 1.0), (zero, 1.0)
    if order == 1:
        return Sa, ((sp.eye(n, n + 1, k=1) - sp.eye(n, n + 1)).tocsr(), h), (zero, 1.0)
    rows = np.repeat(np.arange(n), 3)
    start = np.minimum(np.arange(n), n - 2)
    cols = (start[:, None] + np.arange(3)[None, :]).ravel()
    wb = np.tile(np.array([-3.0, 4.0, -1.0]), (n, 1))
    wb[-1] = np.array([-1.0, 0.0, 1.0])
    wc = np.tile(np.array([1.0, -2.0, 1.0]), (n, 1))
    return (Sa, (sp.csr_matrix((wb.ravel(), (rows, cols)), shape=(n, n + 1)), 2.0 * h),
            (sp.csr_matrix((wc.ravel(), (rows, cols)), shape=(n, n + 1)), h**2))


@pytest.mark.parametrize("order", [0, 1, 2])
@pytest.mark.parametrize("n_nodes", [3, 4, 3001])
def test_dense_input_polynomials_are_the_sparse_products_bit_for_bit(order, n_nodes):
    """The master's input derivatives (numpy only) against the scipy CSR products they
    replaced, and the lifted model's sparse stencil against the old matrices."""
    from ilc.fmi.interpolation import _stencil, input_polynomials, input_stencil

    h = 1e-3
    rng = np.random.default_rng(n_nodes + order)
    old = _old_stencil(n_nodes, h, order)
    for shape in ((n_nodes, 2), (n_nodes,), (n_nodes, 4)):
        u = rng.standard_normal(shape) * 10.0 ** rng.integers(-200, 200, shape)
        u[rng.random(shape) < 0.2] = -0.0
        du, d2u = input_polynomials(u, h, order)
        (_, (Wb, db), (Wc, dc)) = old
        want_du, want_d2u = np.zeros_like(u), np.zeros_like(u)
        with np.errstate(over="ignore", invalid="ignore"):
            want_du[:-1], want_d2u[:-1] = (Wb @ u) / db, (Wc @ u) / dc
        want_du[-1] = want_du[-2] + want_d2u[-2] * h
        want_d2u[-1] = want_d2u[-2]
        assert du.tobytes() == want_du.tobytes() and d2u.tobytes() == want_d2u.tobytes()
    new_parts = _stencil(n_nodes, h, order)
    for (new, _), (was, _) in zip(new_parts[1:], old[1:], strict=True):
        csr = new.tocsr()
        assert csr.data.tobytes() == was.data.tobytes()
        np.testing.assert_array_equal(csr.indices, was.indices)
        np.testing.assert_array_equal(csr.indptr, was.indptr)
    for new, was in zip(input_stencil(n_nodes, h, order),
                        (old[0], (old[1][0] / old[1][1]).tocsr(),
                         (old[2][0] / old[2][1]).tocsr()), strict=True):
        assert new.shape == was.shape and (new != was).nnz == 0
        assert new.data.tobytes() == was.data.tobytes()
