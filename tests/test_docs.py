"""Every public function and class of ilstd has a docstring, and the API pages build."""
import importlib
import inspect
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "docs"))
import build_api  # noqa: E402


@pytest.mark.parametrize("name", build_api.MODULES)
def test_public_api_has_docstrings(name):
    mod = importlib.import_module(name)
    assert mod.__doc__ and len(mod.__doc__.strip()) > 20, f"{name} has no module docstring"
    missing = []
    for n in getattr(mod, "__all__", []):
        obj = getattr(mod, n)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            if not (obj.__doc__ or "").strip():
                missing.append(n)
            if inspect.isclass(obj):
                for m, meth in vars(obj).items():
                    if not m.startswith("_") and inspect.isfunction(meth) and not (meth.__doc__ or "").strip():
                        missing.append(f"{n}.{m}")
    assert not missing, f"{name}: public objects without a docstring: {missing}"


def test_api_pages_build(tmp_path):
    page = build_api.page("ilstd.il")
    assert "InterfacedLambertian" in page and "seed Eq. 2" in page
