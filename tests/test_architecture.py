"""The package's rooms import only what docs/architecture.md allows.

Every ``import`` and ``from ... import`` statement of every module in ``ilstd/`` (including
imports inside functions) is read with :mod:`ast`, resolved to an absolute module name,
and checked against the dependency rules:

- the shared numerics and the parameter checks know nothing of the rest of ilstd;
- the distributions and the optics (Fresnel) are leaves beside each other: they know nothing
  of the IL model, sampling, multiple scattering, the plugin, fitting, the data readers or
  the command line;
- the IL model knows nothing of sampling, multiple scattering, the plugin, fitting or the
  command line; sampling and multiple scattering know nothing of the plugin or fitting;
- the data readers and the preview scene import nothing of ilstd; the plugin of measured MERL
  tables imports only the data readers; the batch report uses the library but not the command
  line;
- no part of the library imports the command line, and only fitting imports JAX.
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
    """``module`` is ``room`` or inside it (``ilstd._bsdf`` stands for the ``ilstd._bsdf_*``
    modules beside the plugin)."""
    if room == "ilstd._bsdf":
        return module.startswith("ilstd._bsdf")
    return module == room or module.startswith(room + ".")


#: room -> rooms (or top-level packages) it must not import
_ALL = ("ilstd._numerics", "ilstd._validate", "ilstd._optional", "ilstd.distributions", "ilstd.fresnel", "ilstd.il",
        "ilstd.sampling", "ilstd.multiscatter", "ilstd.bsdf", "ilstd._bsdf", "ilstd.data",
        "ilstd.fit", "ilstd.preview", "ilstd.report", "ilstd.cli", "ilstd.merl_bsdf")


def _except(*allowed):
    """Every room of ilstd but ``allowed`` (which names the room itself too)."""
    return tuple(r for r in _ALL if r not in allowed)


_NO_JAX = ("jax", "optimistix")

#: room -> what it must not import (docs/architecture.md, "Rooms")
RULES = {
    "ilstd._numerics": _except("ilstd._numerics") + ("mitsuba",) + _NO_JAX,
    "ilstd._validate": _except("ilstd._validate") + _NO_JAX,
    "ilstd._optional": _except("ilstd._optional") + _NO_JAX,
    "ilstd.distributions": _except("ilstd._numerics", "ilstd._validate", "ilstd.distributions")
    + _NO_JAX,
    "ilstd.fresnel": _except("ilstd._numerics", "ilstd._validate", "ilstd.fresnel") + _NO_JAX,
    "ilstd.il": _except("ilstd._numerics", "ilstd._validate", "ilstd.distributions",
                        "ilstd.fresnel", "ilstd.il") + _NO_JAX,
    "ilstd.sampling": _except("ilstd._numerics", "ilstd.distributions", "ilstd.fresnel",
                              "ilstd.il", "ilstd.sampling") + _NO_JAX,
    "ilstd.multiscatter": _except("ilstd._numerics", "ilstd._validate", "ilstd.distributions",
                                  "ilstd.fresnel", "ilstd.il", "ilstd.sampling",
                                  "ilstd.multiscatter") + _NO_JAX,
    "ilstd.bsdf": ("ilstd.fit", "ilstd.data", "ilstd.cli", "ilstd.preview") + _NO_JAX,
    "ilstd._bsdf": ("ilstd.fit", "ilstd.data", "ilstd.cli", "ilstd.preview") + _NO_JAX,
    "ilstd.data": _except("ilstd.data") + ("mitsuba", "drjit") + _NO_JAX,
    "ilstd.fit": ("ilstd.multiscatter", "ilstd.sampling", "ilstd.bsdf", "ilstd._bsdf",
                  "ilstd.preview", "ilstd.cli"),
    "ilstd.preview": _except("ilstd.preview") + _NO_JAX,
    "ilstd.merl_bsdf": _except("ilstd.data", "ilstd.merl_bsdf") + _NO_JAX,
    "ilstd.report": ("ilstd.cli",) + _NO_JAX,
}


def _cases():
    for module, imports in MODULES.items():
        for room, forbidden in RULES.items():
            if _in(module, room):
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
    rooms = tuple(RULES) + ("ilstd.cli",)
    unruled = sorted(m for m in MODULES if m != "ilstd" and not any(_in(m, r) for r in rooms))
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
