"""The public API's docstrings (in the spirit of python-control's docstrings_test.py).

Every name a sub-package exports has a docstring; every parameter of an
exported function, class or public method is named in its docstring; and
the exported callables carry type annotations on their parameters.
"""

import importlib
import inspect

import pytest

PACKAGES = ["ilc", "ilc.plant", "ilc.fmi", "ilc.analysis", "ilc.laws", "ilc.master",
            "ilc.experiment", "ilc.reports", "ilc.batch", "ilc.cli"]


def _public():
    seen = {}
    for pkg in PACKAGES:
        mod = importlib.import_module(pkg)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if (inspect.isfunction(obj) or inspect.isclass(obj)) and id(obj) not in seen:
                seen[id(obj)] = (f"{pkg}.{name}", obj)
    return sorted(seen.values(), key=lambda x: x[0])


PUBLIC = _public()


def _callables(name, obj):
    if inspect.isfunction(obj):
        yield name, obj, obj.__doc__
        return
    yield name, obj.__init__, obj.__doc__          # numpydoc: constructor args in the class
    for meth_name, meth in vars(obj).items():
        if meth_name.startswith("_") or not inspect.isfunction(meth):
            continue
        yield f"{name}.{meth_name}", meth, meth.__doc__


def _parameters(fn):
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return []
    return [p for p in sig.parameters.values()
            if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def test_the_public_api_is_not_empty():
    import ilc

    for name in ("Experiment", "load_experiment", "scenario", "run_experiment", "Problem",
                 "CurrentCycle", "PreviousCycle", "NormOptimal", "ConfigurationError"):
        assert name in ilc.__all__
    assert len(PUBLIC) > 60


@pytest.mark.parametrize("name,obj", PUBLIC, ids=[n for n, _ in PUBLIC])
def test_docstrings_name_every_parameter(name, obj):
    assert inspect.getdoc(obj), f"{name} has no docstring"
    missing = []
    for where, fn, doc in _callables(name, obj):
        if fn is object.__init__:
            continue
        params = _parameters(fn)
        if not params:
            continue
        text = inspect.cleandoc(doc or "")
        for p in params:
            if p.name not in text:
                missing.append(f"{where}({p.name})")
    assert not missing, f"parameters not documented: {', '.join(missing)}"


@pytest.mark.parametrize("name,obj", [(n, o) for n, o in PUBLIC if inspect.isfunction(o)],
                         ids=[n for n, o in PUBLIC if inspect.isfunction(o)])
def test_public_functions_are_annotated(name, obj):
    hints = obj.__annotations__
    bare = [p.name for p in _parameters(obj) if p.name not in hints and p.default is p.empty]
    assert "return" in hints, f"{name} has no return annotation"
    assert not bare, f"{name}: required parameters without annotation: {bare}"
