"""The public API is annotated, and the package type-checks with mypy.

Every function, method and constructor exported by a public module's ``__all__`` carries
annotations on its parameters and its return value; ``mypy`` (configured in pyproject.toml)
reports no error on ``ilstd/``.
"""
from __future__ import annotations

import importlib
import inspect
import os
import subprocess
import sys

import pytest

from conftest import public_modules

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _callables(module):
    for name in getattr(module, "__all__", ()):
        obj = getattr(module, name)
        if inspect.isclass(obj):
            if obj.__module__.startswith("ilstd"):
                yield f"{name}.__init__", obj.__init__
                for meth_name, meth in vars(obj).items():
                    if not meth_name.startswith("_") and inspect.isfunction(meth):
                        yield f"{name}.{meth_name}", meth
        elif inspect.isfunction(obj):
            yield name, obj


def _missing_annotations(fn):
    sig = inspect.signature(fn)
    missing = [p.name for p in sig.parameters.values()
               if p.name not in ("self", "cls") and p.annotation is inspect.Parameter.empty
               and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    if sig.return_annotation is inspect.Signature.empty and fn.__name__ != "__init__":
        missing.append("return")
    return missing


@pytest.mark.parametrize("name", public_modules())
def test_public_api_is_annotated(name):
    import mitsuba as mi
    if name == "ilstd.bsdf":
        mi.set_variant("llvm_ad_rgb")
    module = importlib.import_module(name)
    assert hasattr(module, "__all__"), f"{name} has no __all__"
    bad = {}
    for qual, fn in _callables(module):
        if fn is object.__init__:
            continue
        missing = _missing_annotations(fn)
        if missing:
            bad[qual] = missing
    assert not bad, f"{name}: unannotated {bad}"


def test_the_annotation_check_can_fail():
    def annotated(x: int, *, y: float = 1.0) -> float:
        return x * y

    def bare(x, y=1.0):
        return x * y
    assert _missing_annotations(annotated) == []
    assert _missing_annotations(bare) == ["x", "y", "return"]


@pytest.mark.slow
def test_mypy_reports_no_error():
    pytest.importorskip("mypy")
    proc = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
