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
