"""Write one Markdown page per ilstd module into docs/api/, from the docstrings.

    python docs/build_api.py

Each page has the module docstring, then every public class (with its public
methods) and function, with its signature and docstring.
"""
from __future__ import annotations

import importlib
import inspect
import os
import sys

MODULES = [
    "ilstd", "ilstd.distributions", "ilstd.distributions.base", "ilstd.distributions.std",
    "ilstd.distributions.std_lambda", "ilstd.distributions.chebyshev",
    "ilstd.distributions.ggx", "ilstd.distributions.beckmann", "ilstd.distributions.vcavity",
    "ilstd.special", "ilstd.fresnel", "ilstd.il", "ilstd.body_table", "ilstd.sampling", "ilstd.bsdf",
    "ilstd.multiscatter", "ilstd.data", "ilstd.fit", "ilstd.preview", "ilstd.cli",
]


def _sig(obj):
    try:
        return str(inspect.signature(obj))
    except (TypeError, ValueError):
        return "(...)"


def _doc(obj):
    return inspect.cleandoc(obj.__doc__) if obj.__doc__ else "*(no docstring)*"


def page(name):
    mod = importlib.import_module(name)
    out = [f"# `{name}`", "", _doc(mod), ""]
    names = getattr(mod, "__all__", None) or [n for n in vars(mod) if not n.startswith("_")]
    for n in names:
        obj = getattr(mod, n, None)
        if obj is None or inspect.ismodule(obj):
            continue
        if inspect.isclass(obj):
            out += [f"## class `{n}{_sig(obj)}`", "", _doc(obj), ""]
            for mname, meth in vars(obj).items():
                if mname.startswith("_") or not callable(meth):
                    continue
                out += [f"### `{n}.{mname}{_sig(meth)}`", "", _doc(meth), ""]
        elif callable(obj):
            out += [f"## `{n}{_sig(obj)}`", "", _doc(obj), ""]
    return "\n".join(out)


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    sys.path.insert(0, os.path.dirname(here))
    os.makedirs(os.path.join(here, "api"), exist_ok=True)
    index = ["# ilstd API reference", "", "Generated from the docstrings by `docs/build_api.py`.", ""]
    for name in MODULES:
        path = os.path.join(here, "api", f"{name}.md")
        with open(path, "w", encoding="utf-8") as f:
            f.write(page(name))
        index.append(f"- [`{name}`]({name}.md)")
    with open(os.path.join(here, "api", "README.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(index) + "\n")
    print(os.path.join(here, "api", "README.md"))


if __name__ == "__main__":
    main()
