"""Imports of optional packages with an error that names the pip command."""
from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["require"]


def require(module: str, requirement: str, what: str) -> ModuleType:
    """``importlib.import_module(module)``, or ``ImportError`` naming ``what`` needs it and the
    pip command that installs ``requirement`` (e.g. ``"tqdm>=4.60"``)."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(f"{what} needs the package {module!r}, which is not installed: "
                          f"pip install '{requirement}'") from e
