"""Reading and checking the properties of the ``ilstd`` plugin (the table in ``bsdf.py``).

:func:`read_properties` turns Mitsuba ``props`` into :class:`PluginProperties` or raises
a ``ValueError`` that names the parameter and what it accepts.  Floats become opaque
``mi.Float`` values, textures stay ``mi.Texture`` (their texels are range-checked).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Optional

import drjit as dr
import mitsuba as mi

from ._bsdf_multiscatter import PLUGIN_KEYS, PluginMultiscatter, plugin_options
from .il import GAF_OPTIONS
from .il._body_aniso import DEFAULT_ANISO_SAMPLES
from .il._body_table import DEFAULT_BUILD_SAMPLES, DEFAULT_TABLE_PHI, DEFAULT_TABLE_THETA

__all__ = ["PluginProperties", "read_properties", "is_constant_zero", "KNOWN_KEYS",
           "BODY_OPTIONS", "SIGMA_MIN", "GAMMA_MIN"]

#: Body-term evaluation options (plugin parameter ``body``).
BODY_OPTIONS = ("table", "quadrature")

#: Every property name the plugin reads.
KNOWN_KEYS = frozenset({"sigma", "sigma_u", "sigma_v", "gamma", "ni", "kd", "gaf", "body_samples",
                        "body", "table_theta", "table_phi"}) | PLUGIN_KEYS
#: Floors applied while rendering (an optimiser may step a parameter out of range).
SIGMA_MIN, GAMMA_MIN = 1e-4, 1.5 + 1e-4


@dataclasses.dataclass(frozen=True)
class PluginProperties:
    """The checked properties of one ``ilstd`` BSDF.

    ``sigma`` is ``None`` when ``anisotropic`` (then ``sigma_u``, ``sigma_v`` are set,
    and the reverse); ``textured``: σ or γ is a texture; ``use_table``: the body term
    is tabulated (``body='table'`` with uniform, isotropic σ, γ on a JIT variant);
    ``use_stack``: the body term is a stack of tables over σ (``body='table'`` with a
    textured isotropic σ and a uniform γ on a JIT variant); ``use_gamma_stack``: a stack
    over γ (a textured γ and a uniform isotropic σ); ``use_sigma_gamma_stack``: a stack
    over σ × γ (both textured, isotropic); ``use_aniso_table``: a 4-D table of
    a uniform anisotropic STD (``body='table'``, σu, σv and γ uniform, a JIT variant);
    ``use_aniso_stack``: 4-D tables combined per lane for a textured σu and/or σv (``body='table'``,
    γ uniform, a JIT variant); ``use_aniso_gamma_stack``: 4-D tables at γ nodes for a
    uniform σu, σv with a textured γ (``body='table'``, a JIT variant);
    ``multiscatter``: ``None`` for single scattering.
    """

    anisotropic: bool
    sigma: Any
    sigma_u: Any
    sigma_v: Any
    gamma: Any
    ni: Any
    kd: Any
    gaf: str
    body: str
    textured: bool
    use_table: bool
    use_stack: bool
    use_gamma_stack: bool
    use_sigma_gamma_stack: bool
    use_aniso_table: bool
    use_aniso_stack: bool
    use_aniso_gamma_stack: bool
    body_samples: int
    table_theta: int
    table_phi: int
    multiscatter: Optional[PluginMultiscatter]


def texture_range(texture) -> tuple[float, float] | None:
    """``(min, max)`` of the float values a texture holds (its traversed parameters: the
    pixels of a bitmap, the values of nested textures), or ``None`` when it exposes none."""
    import numpy as np
    params = mi.traverse(texture)
    values = []
    for key in params.keys():
        v = params[key]
        if dr.is_tensor_v(v) or (dr.is_array_v(v) and dr.is_float_v(v)):
            values.append(np.asarray(dr.detach(v)).ravel())
    values = [v for v in values if v.size]
    if not values:
        return None
    allv = np.concatenate(values)
    return float(allv.min()), float(allv.max())


def read_properties(props) -> PluginProperties:
    """Read and check every property of the plugin (the table in ``bsdf.py``)."""
    unknown = sorted(set(props.keys()) - KNOWN_KEYS)
    if unknown:
        raise ValueError(f"ilstd: unknown parameter(s) {unknown}; expected a subset of {sorted(KNOWN_KEYS)}")
    if "sigma" in props and ("sigma_u" in props or "sigma_v" in props):
        raise ValueError("ilstd: give either 'sigma' or 'sigma_u' and 'sigma_v', not both")
    anisotropic = "sigma_u" in props or "sigma_v" in props
    sigma = sigma_u = sigma_v = None
    if anisotropic:
        if not ("sigma_u" in props and "sigma_v" in props):
            raise ValueError("ilstd: anisotropy needs both 'sigma_u' and 'sigma_v'")
        sigma_u = _read_scalar_or_texture(props, "sigma_u", 0.3, 0.0)
        sigma_v = _read_scalar_or_texture(props, "sigma_v", 0.3, 0.0)
    else:
        sigma = _read_scalar_or_texture(props, "sigma", 0.3, 0.0)
    gamma = _read_scalar_or_texture(props, "gamma", 2.0, 1.5, allow_inf=True)
    ni = props.get("ni", 1.5)
    if isinstance(ni, bool) or not isinstance(ni, (int, float)):
        raise ValueError(f"ilstd: 'ni' must be a float, got {type(ni).__name__}")
    if not (float(ni) >= 1.0) or float(ni) == float("inf"):
        raise ValueError(f"ilstd: 'ni' must be >= 1 and finite, got {ni}")
    ni = mi.Float(float(ni))
    kd = props.get_texture("kd", 0.5)
    _check_texture_range("kd", kd, 0.0, 1.0, strict=False)
    for name, value in (("sigma", sigma), ("sigma_u", sigma_u), ("sigma_v", sigma_v)):
        if isinstance(value, mi.Texture):
            _check_texture_range(name, value, 0.0)
    if isinstance(gamma, mi.Texture):
        _check_texture_range("gamma", gamma, 1.5)
    gaf = props.get("gaf", "smith")
    if gaf not in GAF_OPTIONS:
        raise ValueError(f"ilstd: 'gaf' must be one of {GAF_OPTIONS}, got {gaf!r}")
    body = props.get("body", "table")
    if body not in BODY_OPTIONS:
        raise ValueError(f"ilstd: 'body' must be one of {BODY_OPTIONS}, got {body!r}")
    roughness = (sigma_u, sigma_v) if anisotropic else (sigma,)
    textured = any(isinstance(v, mi.Texture) for v in roughness + (gamma,))
    # the table needs uniform isotropic σ, γ and JIT arrays (not scalar_* variants)
    use_table = body == "table" and not anisotropic and not textured and dr.is_jit_v(mi.Float)
    use_stack = body == "table" and not anisotropic and isinstance(sigma, mi.Texture) and \
        not isinstance(gamma, mi.Texture) and dr.is_jit_v(mi.Float)
    use_gamma_stack = body == "table" and not anisotropic and isinstance(gamma, mi.Texture) and \
        not isinstance(sigma, mi.Texture) and dr.is_jit_v(mi.Float)
    both_textured = isinstance(sigma, mi.Texture) and isinstance(gamma, mi.Texture)
    use_sigma_gamma_stack = body == "table" and not anisotropic and both_textured and dr.is_jit_v(mi.Float)
    use_aniso_table = body == "table" and anisotropic and not textured and dr.is_jit_v(mi.Float)
    use_aniso_stack = body == "table" and anisotropic and textured and not isinstance(gamma, mi.Texture) and \
        dr.is_jit_v(mi.Float)
    use_aniso_gamma_stack = body == "table" and anisotropic and isinstance(gamma, mi.Texture) and \
        not any(isinstance(v, mi.Texture) for v in roughness) and dr.is_jit_v(mi.Float)
    # anisotropic roughness needs the 960-node rule, in tables and per eval alike: at grazing
    # pairs of ratio 8 the 480-node rule is 1–3 % off (docs/accuracy.md#anisotropic-body)
    body_samples = _read_int(props, "body_samples", DEFAULT_ANISO_SAMPLES if anisotropic else DEFAULT_BUILD_SAMPLES,
                             1, 4096)
    table_theta = _read_int(props, "table_theta", DEFAULT_TABLE_THETA, 2, 512)
    table_phi = _read_int(props, "table_phi", DEFAULT_TABLE_PHI, 2, 512)
    multiscatter = plugin_options(props, gaf=gaf, textured=anisotropic and textured)
    return PluginProperties(anisotropic=anisotropic, sigma=sigma, sigma_u=sigma_u, sigma_v=sigma_v,
                            gamma=gamma, ni=ni, kd=kd, gaf=gaf, body=body, textured=textured,
                            use_table=use_table, use_stack=use_stack,
                            use_gamma_stack=use_gamma_stack,
                            use_sigma_gamma_stack=use_sigma_gamma_stack, use_aniso_table=use_aniso_table,
                            use_aniso_stack=use_aniso_stack, use_aniso_gamma_stack=use_aniso_gamma_stack,
                            body_samples=body_samples,
                            table_theta=table_theta, table_phi=table_phi,
                            multiscatter=multiscatter)


def is_constant_zero(tex) -> bool:
    """True for a uniform ``kd`` texture whose value is exactly 0 and carries no
    gradient: the body term is then skipped (checked again on every update)."""
    if tex.is_spatially_varying():
        return False
    params = mi.traverse(tex)
    for key in params.keys():
        v = params[key]
        if dr.is_array_v(v) and (dr.grad_enabled(v) or bool(dr.any(dr.ravel(v) != 0, axis=None))):
            return False
    return len(params.keys()) > 0


def _read_int(props, name, default, lo, hi):
    """An integer parameter in ``[lo, hi]``."""
    value = props.get(name, default)
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"ilstd: '{name}' must be an integer in [{lo}, {hi}], got {value!r}")
    return value


def _read_scalar_or_texture(props, name, default, lo, hi=None, *, strict_lo=True, allow_inf=False):
    """A float parameter stored as an opaque ``mi.Float``, or a ``mi.Texture``; ``allow_inf``:
    ``+inf`` is valid (``gamma``: the Beckmann limit)."""
    value = props.get(name) if name in props else default
    if isinstance(value, mi.Texture):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"ilstd: '{name}' must be a float or a texture, got {type(value).__name__}")
    value = float(value)
    if not (value == value) or value == float("-inf") or (value == float("inf") and not allow_inf):
        raise ValueError(f"ilstd: '{name}' must be {'a number or inf' if allow_inf else 'finite'}, "
                         f"got {value}")
    if (strict_lo and value <= lo) or (not strict_lo and value < lo):
        raise ValueError(f"ilstd: '{name}' must be {'>' if strict_lo else '>='} {lo:g}, got {value:g}")
    if hi is not None and value > hi:
        raise ValueError(f"ilstd: '{name}' must be <= {hi:g}, got {value:g}")
    return mi.Float(value)


def _check_texture_range(name, tex, lo, hi=None, strict=True):
    """Check the texels of a bitmap texture or the value of a uniform one."""
    params = mi.traverse(tex)
    for key in params.keys():
        vals = dr.ravel(params[key]).numpy() if hasattr(params[key], "numpy") else None
        if vals is None:
            continue
        bad = (vals <= lo) if strict else (vals < lo)
        if hi is not None:
            bad |= vals > hi
        if bad.any() or not (vals == vals).all():
            bound = f"{'>' if strict else '>='} {lo:g}" + (f" and <= {hi:g}" if hi is not None else "")
            raise ValueError(f"ilstd: '{name}' must be {bound} everywhere (texture '{key}')")
