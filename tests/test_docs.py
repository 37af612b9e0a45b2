"""The documentation builds, renders, links to what exists and stands on its own.

- every public function and class of ilstd has a docstring;
- the Sphinx build (autodoc + MyST) succeeds with warnings as errors;
- the built pages render in headless Chromium, with the API entries autodoc generated and the
  math elements of the theory pages in the DOM;
- every relative link and image of README.md and docs/**/*.md names a file of the repository;
- nothing in ilstd/, docs/ or README.md points outside the repository.
"""
from __future__ import annotations

import importlib
import inspect
import os
import re
import subprocess
import sys

import pytest

from conftest import chromium, public_modules

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = os.path.join(ROOT, "docs")
ON_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.mark.parametrize("name", public_modules())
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


# ---------------------------------------------------------------------- the Sphinx build
@pytest.fixture(scope="module")
def built_docs(tmp_path_factory):
    """``sphinx-build -W --keep-going -b html docs OUT`` with this checkout first on the path."""
    try:
        import myst_parser  # noqa: F401
        import sphinx  # noqa: F401
    except ImportError as e:
        if ON_CI:
            raise
        pytest.skip(f"the docs extra is not installed ({e}); pip install '.[docs]'")
    out = tmp_path_factory.mktemp("docs_html")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([ROOT] + [p for p in [env.get("PYTHONPATH")] if p])
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html",
                           "-q", DOCS, str(out)], capture_output=True, text=True, cwd=ROOT,
                          env=env, timeout=900)
    return proc, out


def test_sphinx_build_has_no_warnings(built_docs):
    proc, out = built_docs
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert not proc.stderr.strip(), proc.stderr
    for page in ("index.html", "theory/std.html", "reference/std.html", "architecture.html"):
        assert os.path.isfile(os.path.join(out, page)), page


def _dump_dom(path, tmp_path):
    return chromium("file://" + str(path), tmp_path, "--dump-dom")


def test_pages_render_with_api_entries_and_math(built_docs, tmp_path):
    proc, out = built_docs
    assert proc.returncode == 0, proc.stdout + proc.stderr
    index = _dump_dom(out / "index.html", tmp_path)
    assert "<body" in index and "ilstd" in index
    for target in ("theory/std.html", "theory/interfaced-lambertian.html", "reference/index.html",
                   "architecture.html"):
        assert f'href="{target}' in index, f"the index links to {target}"
    # autodoc generated the API entries: the anchor of the STD class and of its methods
    api = _dump_dom(out / "reference" / "std.html", tmp_path)
    assert re.search(r'id="ilstd\.distributions(\.std)?\.STD"', api), "no STD class entry"
    assert re.search(r'id="ilstd\.distributions(\.std)?\.STD\.\w+"', api), "no STD method entries"
    # the theory pages carry their math (MathJax typesets it from these elements)
    theory = _dump_dom(out / "theory" / "std.html", tmp_path)
    spans = re.findall(r'class="math[^"]*"', theory)
    assert len(spans) > 50, f"{len(spans)} math elements in theory/std.html"
    assert "\\gamma" in theory


# ---------------------------------------------------------------------- links
def _markdown_files():
    files = [os.path.join(ROOT, "README.md")]
    for base, _, names in os.walk(DOCS):
        files += [os.path.join(base, n) for n in names if n.endswith(".md")]
    return sorted(files)


def _links(text):
    """Targets of Markdown links and images outside code (fenced blocks and inline code)."""
    text = re.sub(r"^(```|~~~).*?^\1", "", text, flags=re.S | re.M)
    text = re.sub(r"`[^`\n]*`", "", text)
    return re.findall(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", text)


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: os.path.relpath(p, ROOT))
def test_relative_links_resolve(path):
    with open(path, encoding="utf-8") as f:
        text = f.read()
    broken = []
    for target in _links(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue                                       # URLs and anchors in the same page
        file_part = target.split("#", 1)[0]
        resolved = os.path.normpath(os.path.join(os.path.dirname(path), file_part))
        if not resolved.startswith(ROOT + os.sep) or not os.path.exists(resolved):
            broken.append(target)
    assert not broken, f"{os.path.relpath(path, ROOT)}: links to missing files: {broken}"


def test_links_are_found():
    """The link parser sees the README's links and images (so the test above tests something)."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        links = _links(f.read())
    assert "docs/fig1_fig4_spheres.jpg" in links and "benchmarks/RESULTS.md" in links


# ---------------------------------------------------------------------- self-contained
_OUTSIDE = re.compile(r"\.\./shared|formulas\.md")


def test_nothing_references_outside_the_repository():
    files = [os.path.join(ROOT, "README.md")]
    for top in ("ilstd", "docs"):
        for base, _, names in os.walk(os.path.join(ROOT, top)):
            files += [os.path.join(base, n) for n in names
                      if n.endswith((".py", ".md", ".txt", ".rst", ".json", ".toml"))]
    hits = []
    for path in files:
        with open(path, encoding="utf-8") as f:
            for i, line in enumerate(f, 1):
                if _OUTSIDE.search(line):
                    hits.append(f"{os.path.relpath(path, ROOT)}:{i}")
    assert not hits, f"{len(hits)} references outside the repository: {hits[:20]}"
