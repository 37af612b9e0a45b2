"""The package's rooms import only what docs/architecture.md allows.

Every ``import`` and ``from ... import`` statement of every module in ``ilstd/`` (including
imports inside functions) is read with :mod:`ast`, resolved to an absolute module name,
and checked against the dependency rules:

- the shared numerics know nothing of the rest of ilstd;
- the distributions and the optics (Fresnel) know nothing of the IL model, multiple
  scattering, sampling, the plugin, fitting, the data loaders or the command line;
- the IL model knows nothing of multiple scattering, the plugin, fitting or the command line;
- no part of the library imports the command line;
- the kernels (everything but the plugin, fitting, the command line and the preview) never
  import the Mitsuba plugin or JAX.
"""
from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "ilstd"


def _module_name(path: pathlib.Path, root: pathlib.Path = ROOT) -> str:
    rel = path.relative_to(root).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: pathlib.Path, root: pathlib.Path = ROOT) -> set[str]:
    """Absolute names of the modules that ``path`` imports (relative imports resolved)."""
    name = _module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            # ``from . import x`` imports the submodule x
            out.update(f"{mod}.{alias.name}" for alias in node.names)
    return out


MODULES = {_module_name(p): _imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def _in(module: str, room: str) -> bool:
    return module == room or module.startswith(room + ".")


#: room -> rooms (or top-level packages) it must not import
RULES = {
    "ilstd._numerics": ("ilstd.distributions", "ilstd.fresnel", "ilstd.il", "ilstd.multiscatter",
                        "ilstd.sampling", "ilstd.bsdf", "ilstd.fit", "ilstd.data", "ilstd.cli",
                        "ilstd.preview", "mitsuba", "jax", "optimistix"),
    "ilstd.distributions": ("ilstd.il", "ilstd.multiscatter", "ilstd.sampling", "ilstd.bsdf",
                            "ilstd.fit", "ilstd.data", "ilstd.cli", "ilstd.preview", "jax",
                            "optimistix"),
    "ilstd.fresnel": ("ilstd.distributions", "ilstd.il", "ilstd.multiscatter", "ilstd.sampling",
                      "ilstd.bsdf", "ilstd.fit", "ilstd.data", "ilstd.cli", "jax", "optimistix"),
    "ilstd.il": ("ilstd.multiscatter", "ilstd.bsdf", "ilstd.fit", "ilstd.cli", "ilstd.preview",
                 "jax", "optimistix"),
    "ilstd.multiscatter": ("ilstd.bsdf", "ilstd.fit", "ilstd.cli", "ilstd.preview", "jax",
                           "optimistix"),
    "ilstd.sampling": ("ilstd.bsdf", "ilstd.fit", "ilstd.cli", "jax", "optimistix"),
    "ilstd.data": ("ilstd.bsdf", "ilstd.fit", "ilstd.cli", "jax", "optimistix"),
    "ilstd.fit": ("ilstd.cli", "ilstd.bsdf"),
    "ilstd.bsdf": ("ilstd.cli", "ilstd.fit", "jax", "optimistix"),
}


def _cases():
    for module, imports in MODULES.items():
        for room, forbidden in RULES.items():
            if _in(module, room) or (room == "ilstd.bsdf" and module.startswith("ilstd._bsdf")):
                yield module, imports, forbidden


@pytest.mark.parametrize("module, imports, forbidden",
                         [pytest.param(*c, id=c[0]) for c in _cases()])
def test_room_imports_only_what_it_may(module, imports, forbidden):
    bad = sorted(i for i in imports for f in forbidden if _in(i, f))
    assert not bad, f"{module} imports {bad}, which docs/architecture.md does not allow"


def test_nothing_in_the_library_imports_the_command_line():
    bad = sorted(m for m, imports in MODULES.items()
                 if m != "ilstd.cli" and any(_in(i, "ilstd.cli") for i in imports))
    assert not bad, f"{bad} import ilstd.cli"


def test_every_module_is_checked():
    """A new room must be given its rules here (and in docs/architecture.md)."""
    rooms = tuple(RULES) + ("ilstd._bsdf", "ilstd.cli", "ilstd.preview", "ilstd._validate")
    unruled = sorted(m for m in MODULES if m != "ilstd" and not any(
        _in(m, r) or m.startswith(r) for r in rooms))
    assert not unruled, f"modules without import rules: {unruled}"


def test_the_checker_sees_a_forbidden_import(tmp_path):
    """The checker itself can fail: relative imports of the plugin and of the command line
    from a distribution module, one of them inside a function."""
    probe = tmp_path / "ilstd" / "distributions" / "_probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text("from ..bsdf import register\n\ndef f():\n    from .. import cli\n")
    imports = _imports(probe, tmp_path)
    assert {"ilstd.bsdf", "ilstd.cli"} <= imports
    forbidden = RULES["ilstd.distributions"]
    assert any(_in(i, f) for i in imports for f in forbidden)
