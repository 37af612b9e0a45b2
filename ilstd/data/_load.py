"""Reading a measured BRDF by the suffix of its file name."""
from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .merl import load_merl
from .rgl import MeasuredBRDF, load_rgl

#: file suffix -> reader
READERS: dict[str, Callable[..., MeasuredBRDF]] = {".bsdf": load_rgl, ".binary": load_merl}


def load_brdf(path: str | os.PathLike, **options: Any) -> MeasuredBRDF:
    """Load a measured BRDF as samples: ``.bsdf`` with :func:`~ilstd.data.load_rgl`,
    ``.binary`` with :func:`~ilstd.data.load_merl` (``options`` go to the reader).

    Raises ``ValueError`` for any other suffix, and what the reader raises.
    """
    suffix = Path(os.fspath(path)).suffix.lower()
    if suffix not in READERS:
        raise ValueError(f"{os.fspath(path)}: unknown measured-BRDF format {suffix!r}; "
                         f"expected one of {sorted(READERS)} (RGL .bsdf, MERL .binary)")
    return READERS[suffix](path, **options)
