"""Parameter validation shared by the distributions, the BSDF and the fitting code.

Every check raises ``ValueError`` with a message that names the parameter and
the constraint, in the style of Dr.Jit's optimisers ("'gamma' must be > 1.5").
Dr.Jit arrays are checked lane by lane when their contents can be read; inside
a symbolic recording (a Mitsuba vcall) they cannot, and the caller is expected
to pass values that were validated before.
"""
from __future__ import annotations

import math
import numbers

import drjit as dr
import numpy as np

__all__ = ["as_values", "check_range", "check_sigma_pair", "check_width"]


def as_values(name, value):
    """Return the lanes of ``value`` as a NumPy array (or None if unreadable)."""
    if isinstance(value, bool):
        raise ValueError(f"'{name}' must be a number, got a bool")
    if isinstance(value, numbers.Real):
        return np.array([float(value)])
    if dr.is_array_v(value):
        if dr.depth_v(value) > 1:
            raise ValueError(f"'{name}' must be a scalar or a 1-D Dr.Jit array, "
                             f"got {type(value).__name__}")
        try:
            return np.asarray(dr.detach(value).numpy(), dtype=np.float64).ravel()
        except RuntimeError:            # symbolic variable: cannot be read here
            return None
    if isinstance(value, np.ndarray):
        return value.astype(np.float64).ravel()
    raise ValueError(f"'{name}' must be a float or a Dr.Jit array, got "
                     f"{type(value).__name__}")


def check_range(name, value, *, gt=None, ge=None, le=None, lt=None, allow_inf=False):
    """Check that every lane of ``value`` is finite (or ``+inf`` with ``allow_inf``, e.g.
    STD's Beckmann limit γ = ∞) and inside the given bounds."""
    vals = as_values(name, value)
    if vals is None:
        return value
    if vals.size == 0:
        raise ValueError(f"'{name}' is empty")
    bad = np.isnan(vals) | (vals == -np.inf) if allow_inf else ~np.isfinite(vals)
    if np.any(bad):
        what = "a number or +inf" if allow_inf else "finite"
        raise ValueError(f"'{name}' must be {what}, got {_show(vals[bad])}")
    for bound, bad, op in ((gt, lambda v, b: v <= b, '>'), (ge, lambda v, b: v < b, '>='),
                           (le, lambda v, b: v > b, '<='), (lt, lambda v, b: v >= b, '<')):
        if bound is not None and np.any(bad(vals, bound)):
            raise ValueError(f"'{name}' must be {op} {bound:g}, got {_show(vals[bad(vals, bound)])}")
    return value


def check_width(**arrays):
    """Check that Dr.Jit arrays have width 1 or a common width."""
    widths = {k: dr.width(v) for k, v in arrays.items() if dr.is_array_v(v)}
    big = {w for w in widths.values() if w != 1}
    if len(big) > 1:
        shown = ", ".join(f"{k}: {w}" for k, w in widths.items())
        raise ValueError(f"mismatched shapes: parameters must have width 1 or a common width ({shown})")


def check_sigma_pair(sigma):
    """Split ``sigma`` into ``(sigma_u, sigma_v)``; accepts a value or a pair."""
    if isinstance(sigma, (tuple, list)):
        if len(sigma) != 2:
            raise ValueError(f"'sigma' must be a value or a pair (sigma_u, sigma_v), got {len(sigma)} values")
        return sigma[0], sigma[1]
    if isinstance(sigma, np.ndarray) and sigma.shape == (2,):
        return float(sigma[0]), float(sigma[1])
    return sigma, sigma


def _show(vals):
    vals = np.unique(vals)
    head = ", ".join(f"{v:g}" if math.isfinite(v) else str(v) for v in vals[:3])
    return head + (", ..." if vals.size > 3 else "")
