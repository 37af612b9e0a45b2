"""Shared fixtures: the 'llvm_ad_rgb' variant, float32 / float64 Dr.Jit types, the
location of the measured data, and the known failures."""
import os
import shutil
import subprocess
from pathlib import Path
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
# Test tiers: `make test-fast` runs `-m "not slow"`, `make test` (CI) everything.
def tiered(argnames, cases, fast):
    """``parametrize`` arguments in which only the cases in ``fast`` belong to the fast
    tier; the others are marked ``slow``.  The node ids are those of the plain list::

        @pytest.mark.parametrize(*tiered('sigma,gamma', CASES, fast=[(0.5, 4.0)]))
    """
    n = len([a for a in argnames.split(',') if a.strip()])
    params = [c if c in fast else pytest.param(*(c if n > 1 else (c,)), marks=pytest.mark.slow)
              for c in cases]
    assert all(f in cases for f in fast), "a fast case is not among the cases"
    return argnames, params


# ----------------------------------------------------------------------------------
# Measured data: the RGL files (``<name>.bsdf``) live outside the repository, in
# $ILSTD_DATA_DIR if set, else in ../shared/data/rgl beside the repository root.  A test
# that needs one calls measured_data_file(name): where the file is missing the test is
# skipped with the path and the variable as its reason, or fails with the same message
# under CI (CI=true), where the data must be present.
DATA_DIR_VARIABLE = "ILSTD_DATA_DIR"
_MISSING = "measured data not found"
_REPO = Path(__file__).resolve().parents[1]


def measured_data_dir() -> Path:
    """The directory of the measured RGL files: ``$ILSTD_DATA_DIR``, else
    ``<repo>/../shared/data/rgl``."""
    env = os.environ.get(DATA_DIR_VARIABLE)
    return Path(env) if env else _REPO.parent / "shared" / "data" / "rgl"


def _under_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def measured_data_file(name: str) -> Path:
    """The path of the measured file ``<name>.bsdf``; skips the calling test (fails it
    under ``CI=true``) when the file is missing."""
    path = measured_data_dir() / f"{name}.bsdf"
    if not path.is_file():
        msg = (f"{_MISSING}: {path} (set {DATA_DIR_VARIABLE} to the directory "
               f"of the RGL .bsdf files; default <repo>/../shared/data/rgl)")
        if _under_ci():
            pytest.fail(msg + " [CI=true: the data is required]", pytrace=False)
        pytest.skip(msg)
    return path


def pytest_report_header(config):
    d = measured_data_dir()
    state = "found" if d.is_dir() else (
        "MISSING: the data tests " + ("fail (CI=true)" if _under_ci() else "are skipped"))
    return f"measured data ({DATA_DIR_VARIABLE}): {d} [{state}]"


def pytest_terminal_summary(terminalreporter):
    """One line, also under ``-q``, when tests were skipped for want of the measured data."""
    skipped = [r for r in terminalreporter.stats.get("skipped", []) if _MISSING in str(r.longrepr)]
    if skipped:
        terminalreporter.write_line(
            f"{len(skipped)} test(s) skipped: {_MISSING} in {measured_data_dir()} "
            f"(set {DATA_DIR_VARIABLE}; under CI=true they fail)", yellow=True)


# ----------------------------------------------------------------------------------
# Known failures: tests of requirements the implementation does not meet yet.  They
# stay in the suite and run (reported as XFAIL, or XPASS once fixed); each line of
# tests/known_failures.txt is "<node id prefix>  # reason" and refers to an open issue.
_KNOWN = []
_path = os.path.join(os.path.dirname(__file__), "known_failures.txt")
if os.path.exists(_path):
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


def public_modules():
    """``ilstd`` and every submodule none of whose path components starts with '_' (the
    public modules, for the docstring and annotation checks)."""
    import pkgutil

    import ilstd
    names = ["ilstd"]
    for info in pkgutil.walk_packages(ilstd.__path__, "ilstd."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


# ----------------------------------------------------------------------------------
# Headless Chromium, for the page tests (the documentation and the fit report).
CHROMIUM = next((p for p in ("/usr/bin/chromium", shutil.which("chromium"),
                             shutil.which("chromium-browser")) if p and os.path.exists(p)), None)


def chromium(url: str, tmp_path, *args: str, timeout: float = 120) -> str:
    """Run headless Chromium on ``url`` with ``args`` (e.g. ``--dump-dom``); returns stdout.

    Skips the calling test where there is no Chromium (fails it under ``CI=true``)."""
    if CHROMIUM is None:
        if _under_ci():
            pytest.fail("no Chromium (/usr/bin/chromium) to render the page with")
        pytest.skip("no Chromium (/usr/bin/chromium) to render the page with")
    profile = tmp_path / "chromium-profile"
    proc = subprocess.run(
        [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run",
         f"--user-data-dir={profile}", *args, url],
        capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout
