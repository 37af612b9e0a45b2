"""Shared fixtures: the 'llvm_ad_rgb' variant and float32 / float64 Dr.Jit types."""
from types import SimpleNamespace

import mitsuba as mi
import pytest

mi.set_variant('llvm_ad_rgb')

import drjit as dr  # noqa: E402
from drjit.llvm.ad import (Float, Float64, Array2f, Array2f64,  # noqa: E402
                           Array3f, Array3f64)

F32 = SimpleNamespace(name='float32', Float=Float, Array2f=Array2f, Array3f=Array3f, double=False)
F64 = SimpleNamespace(name='float64', Float=Float64, Array2f=Array2f64, Array3f=Array3f64, double=True)


@pytest.fixture
def f32():
    """float32 types: ``drjit.llvm.ad.Float`` / ``Array3f``."""
    return F32


@pytest.fixture
def f64():
    """float64 types: ``drjit.llvm.ad.Float64`` / ``Array3f64``."""
    return F64


@pytest.fixture(params=[F32, F64], ids=['float32', 'float64'])
def ftypes(request):
    """Both precisions."""
    return request.param


# ----------------------------------------------------------------------------------
# Known failures: tests of requirements the implementation does not meet yet.  They
# stay in the suite and run (reported as XFAIL, or XPASS once fixed); each line of
# tests/known_failures.txt is "<node id prefix>  # reason" and refers to an open issue.
import os as _os  # noqa: E402

_KNOWN = []
_path = _os.path.join(_os.path.dirname(__file__), "known_failures.txt")
if _os.path.exists(_path):
    with open(_path, encoding="utf-8") as _f:
        for _line in _f:
            _line = _line.strip()
            if _line and not _line.startswith("#"):
                _node, _, _why = _line.partition("#")
                _KNOWN.append((_node.strip(), _why.strip() or "known failure"))


def pytest_collection_modifyitems(config, items):
    for item in items:
        for node, why in _KNOWN:
            if item.nodeid == node or item.nodeid.startswith(node + "["):
                item.add_marker(pytest.mark.xfail(reason=why, strict=False))
                break
