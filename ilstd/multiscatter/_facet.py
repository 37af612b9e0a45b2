"""Scattering at one IL microfacet, shared by the random walks.

See docs/theory/multiple-scattering.md#facet-phase-function.

An IL facet of normal ``m`` hit from the direction ``ω`` (pointing away from it)
reflects specularly with probability ``F(ω·m)`` (the weight is unchanged), else the
light enters the substrate and leaves cosine-distributed about ``m`` with the weight
factor ``Kd T(o·m) / (ni² (1 − Kd r_i))`` (Ribardière et al. 2017, MAM, Eq. 4,
``T = 1 − F``).
"""
from __future__ import annotations

import math

import drjit as dr

from ..fresnel import fresnel_dielectric
from ._rng import uniform_at

__all__ = ["tangent_frame", "facet_body", "facet_sample", "scatter", "array2_t", "spectrum_type"]


def tangent_frame(m):
    """Two unit tangents orthogonal to ``m`` (Duff et al. 2017), ``m.z > 0`` expected."""
    vec_t = type(m)
    sgn = dr.select(m.z >= 0, 1.0, -1.0)
    a = -1 / (sgn + m.z)
    b = m.x * m.y * a
    s = vec_t(1 + sgn * m.x * m.x * a, sgn * b, -sgn * m.x)
    t = vec_t(b, sgn + m.y * m.y * a, -m.y)
    return s, t


def facet_body(model, omega, wo, m):
    """``f_b^μ(ω, wo, m) ⟨wo, m⟩⁺`` of one IL facet (Ribardière et al. 2017, MAM, Eq. 4;
    docs/theory/interfaced-lambertian.md#microfacet-brdf)."""
    c_om = dr.dot(wo, m)
    c_wm = dr.dot(omega, m)
    body = (1 - fresnel_dielectric(c_wm, model.ni)) * (1 - fresnel_dielectric(c_om, model.ni)) * \
        dr.maximum(c_om, 0)
    return model.body_factor() * dr.select((c_om > 0) & (c_wm > 0), body, 0)


def facet_sample(model, omega, m, u_choice, u1, u2):
    """Scatter ``ω`` at the facet ``m`` (module docstring) with the uniform numbers
    ``u_choice`` (the event) and ``u1, u2`` (the cosine lobe, Malley's method).
    Returns ``(o, is_specular, body weight factor)``."""
    c_wm = dr.dot(omega, m)
    f = fresnel_dielectric(c_wm, model.ni)
    spec = u_choice < f
    o_spec = 2 * c_wm * m - omega
    r = dr.sqrt(u1)
    s, c = dr.sincos(2 * math.pi * u2)
    tx, ty = tangent_frame(m)
    o_body = dr.normalize(tx * (r * c) + ty * (r * s) + m * dr.sqrt(dr.maximum(1 - u1, 0)))
    c_om = dr.maximum(dr.dot(o_body, m), 0)
    fac_body = (math.pi * model.body_factor()) * (1 - fresnel_dielectric(c_om, model.ni))
    o = dr.select(spec, o_spec, o_body)
    return o, spec, fac_body


def scatter(model, omega, m, weight, key, ctr, t):
    """One facet event of a walk: draws ``u_choice, u1, u2`` at the counter ``ctr`` of
    ``key`` (:func:`~ilstd.multiscatter._rng.uniform_at`), scatters with
    :func:`facet_sample` and updates the path weight.
    Returns ``(o, is_specular, weight, ctr)``."""
    uc, ctr = uniform_at(key, ctr, t)
    u1, ctr = uniform_at(key, ctr, t)
    u2, ctr = uniform_at(key, ctr, t)
    o, spec, fac = facet_sample(model, omega, m, uc, u1, u2)
    return o, spec, dr.select(spec, weight, weight * fac), ctr


def array2_t(vec3_t):
    """The 2-vector type matching a 3-vector type."""
    f = dr.value_t(vec3_t)
    mod = __import__(f.__module__, fromlist=["Array2f"])
    return getattr(mod, "Array2f64" if dr.type_v(f) == dr.VarType.Float64 else "Array2f")


def spectrum_type(model, t):
    """The type of a path weight: the colour type of ``model.kd`` if it is one, else ``t``."""
    kd = model.kd
    if dr.is_array_v(kd) and dr.depth_v(kd) > 1:
        return type(kd)
    return t
