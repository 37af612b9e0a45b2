"""The package, its environment and its README say what is true.

- the README starts with the two commands, and its Python examples run;
- the README stays short (≤ 200 lines), and benchmarks/RESULTS.md gives, for every benchmark,
  the command that reproduces it, the commit and the machine;
- Dr.Jit runs on an LLVM >= 16 (LLVM 15 aborts on float min/max), and
  .ci/find-libllvm finds one;
- the Makefile has the targets the README names.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _read(*parts):
    with open(os.path.join(ROOT, *parts), encoding="utf-8") as f:
        return f.read()


def _code_blocks(text, lang):
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def test_readme_starts_with_the_two_commands():
    readme = _read("README.md")
    first = re.search(r"```\w*\n(.*?)```", readme, flags=re.S)
    assert first is not None and readme.index(first.group(0)) < 200
    lines = [ln.split("#")[0].strip() for ln in first.group(1).splitlines()]
    assert lines[:2] == ["make demo", "make test"]


def test_makefile_targets():
    makefile = _read("Makefile")
    for target in ("demo", "test", "bench", "docs"):
        assert re.search(rf"^{target}:", makefile, flags=re.M), target
    assert "DRJIT_LIBLLVM_PATH" in makefile


def test_readme_python_example_runs():
    blocks = _code_blocks(_read("README.md"), "python")
    assert blocks, "the README has a Python example"
    for code in blocks:
        assert len(code.strip().splitlines()) <= 15
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              cwd=ROOT, timeout=300)
        assert proc.returncode == 0, proc.stderr
        assert "nan" not in proc.stdout.lower()


def test_readme_is_short():
    assert len(_read("README.md").splitlines()) <= 200


def test_results_say_how_to_reproduce_each_benchmark():
    results = _read("benchmarks", "RESULTS.md")
    sections = re.split(r"^## ", results, flags=re.M)[1:]
    assert sections, "benchmarks/RESULTS.md has no benchmark sections"
    for sec in sections:
        title = sec.splitlines()[0]
        assert re.search(r"[Cc]ommand: `python benchmarks/\w+\.py", sec), title
        assert re.search(r"commit:? [0-9a-f]{7}", sec), title
        assert "machine" in sec, title


def test_drjit_uses_llvm_16_or_newer():
    import drjit as dr

    found = subprocess.run([os.path.join(ROOT, ".ci", "find-libllvm")], capture_output=True,
                           text=True, timeout=60).stdout.strip()
    if found:
        assert os.path.isfile(found)
    try:
        x = dr.llvm.Float([1.0, 3.0])
        y = dr.minimum(x, 2.0)                    # aborts the process on LLVM 15
        dr.eval(y)
    except RuntimeError as e:                     # no LLVM at all: say so clearly
        pytest.fail(f"Dr.Jit's LLVM backend is unavailable ({e}); install libLLVM >= 16 and "
                    f"set DRJIT_LIBLLVM_PATH (found: {found or 'none'})")
    assert dr.detail.llvm_version()[0] >= 16, (dr.detail.llvm_version(), found)


def test_public_modules_import():
    import ilstd
    from ilstd import distributions, fresnel

    assert ilstd.__version__
    for name in fresnel.__all__:
        assert callable(getattr(fresnel, name)) and getattr(fresnel, name).__doc__
    for name in ("STD", "GGX", "Beckmann"):
        assert hasattr(distributions, name)
