"""The Mitsuba 3 plugin ``merl``: a measured MERL ``.binary`` BRDF table.

.. list-table::
   :header-rows: 1

   * - Parameter
     - Type
     - Description
   * - ``filename``
     - string
     - The MERL ``.binary`` file (Matusik et al. 2003), resolved by Mitsuba's file resolver.
       It is read and validated by :func:`ilstd.data.read_merl`; a malformed file raises the
       reader's ``ValueError`` (``mi.load_dict`` passes it on as a ``RuntimeError`` that
       carries its message).

Example::

    {'type': 'merl', 'filename': 'gold-metallic-paint.binary'}

``eval`` returns ``f_r(wi, wo) · cos θo`` with ``f_r`` the value of the bin the pair falls in
(the nearest-bin lookup of MERL's reference reader, a Dr.Jit gather from the table; missing
bins give 0); the half/difference angles and the bins are those of docs/measured-data.md.
``sample`` draws ``wo`` from the cosine-weighted hemisphere (``pdf = cos θo / π``), so the
sample weight is ``π f_r``.  The BSDF is one-sided and not differentiable; the table is held
in float32.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from .data import read_merl

__all__ = ["register", "PLUGIN_NAME"]

PLUGIN_NAME = "merl"
_NH, _ND, _NPHI = 90, 90, 180


def _bin_index(wi, wo):
    """Flat bin index ``(ih·90 + id)·180 + ip`` of direction pairs (unit ``mi.Vector3f``).

    ``h = normalize(wi + wo)``; ``d = R_y(-θh) R_z(-φh) wi``; ``ih = ⌊90 sqrt(θh/(π/2))⌋``,
    ``id = ⌊90 θd/(π/2)⌋``, ``ip = ⌊180 φd/π⌋`` with ``φd`` folded onto ``[0, π)``
    (Matusik et al. 2003, ``BRDFRead.cpp``).
    """
    h = wi + wo
    h = dr.select(dr.squared_norm(h) > 1e-20, dr.normalize(h), mi.Vector3f(0, 0, 1))
    cos_th = dr.clip(h.z, -1.0, 1.0)
    sin_th = dr.sqrt(dr.fma(h.x, h.x, h.y * h.y))
    has_phi = sin_th > 0
    inv = dr.rcp(dr.select(has_phi, sin_th, 1.0))
    cos_ph = dr.select(has_phi, h.x * inv, 1.0)
    sin_ph = dr.select(has_phi, h.y * inv, 0.0)
    x1 = wi.x * cos_ph + wi.y * sin_ph
    y1 = wi.y * cos_ph - wi.x * sin_ph
    dx = x1 * cos_th - wi.z * sin_th
    dz = x1 * sin_th + wi.z * cos_th
    theta_h = dr.safe_acos(cos_th)
    theta_d = dr.safe_acos(dz)
    phi_d = dr.atan2(y1, dx)
    phi_d = dr.select(phi_d < 0, phi_d + dr.pi, phi_d)
    ih = mi.UInt32(dr.clip(dr.floor(dr.safe_sqrt(theta_h * (2 / dr.pi)) * _NH), 0, _NH - 1))
    idd = mi.UInt32(dr.clip(dr.floor(theta_d * (2 / dr.pi) * _ND), 0, _ND - 1))
    ip = mi.UInt32(dr.clip(dr.floor(phi_d * (1 / dr.pi) * _NPHI), 0, _NPHI - 1))
    return (ih * _ND + idd) * _NPHI + ip


def _define_class():
    class MerlBSDF(mi.BSDF):
        """Mitsuba BSDF ``merl`` (see the module docstring)."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            if "filename" not in props:
                raise ValueError("merl: the parameter 'filename' (a MERL .binary file) is required")
            name = str(props.get("filename"))
            self.filename = str(mi.file_resolver().resolve(name))
            table = read_merl(self.filename)
            self.n_missing = table.n_missing
            # (bins, 3) interleaved, so that one gather of a Color3f reads a bin
            self._data = mi.Float(np.ascontiguousarray(table.f, dtype=np.float32).ravel())
            flags = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide
            self.m_components = [flags]
            self.m_flags = flags

        def _active(self, si, wo, active):
            return mi.Bool(active) & (mi.Frame3f.cos_theta(si.wi) > 0) & (mi.Frame3f.cos_theta(wo) > 0)

        def eval(self, ctx, si, wo, active=True):
            if not ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0):
                return mi.Color3f(0.0)
            active = self._active(si, wo, active)
            value = dr.gather(mi.Color3f, self._data, _bin_index(si.wi, wo), active)
            return dr.select(active, value * mi.Frame3f.cos_theta(wo), 0.0)

        def pdf(self, ctx, si, wo, active=True):
            if not ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0):
                return mi.Float(0.0)
            active = self._active(si, wo, active)
            return dr.select(active, mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            bs = dr.zeros(mi.BSDFSample3f)
            if not ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0):
                return bs, mi.Color3f(0.0)
            wo = mi.warp.square_to_cosine_hemisphere(sample2)
            value, pdf = self.eval_pdf(ctx, si, wo, active)
            active = mi.Bool(active) & (pdf > 0)
            bs.wo = wo
            bs.pdf = dr.select(active, pdf, 0.0)
            bs.eta = 1.0
            bs.sampled_component = mi.UInt32(0)
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.GlossyReflection)
            return bs, dr.select(active, value / dr.maximum(pdf, 1e-30), 0.0)

        def to_string(self):
            return f"MERL[filename='{self.filename}', missing bins={self.n_missing}]"

    return MerlBSDF


def register() -> None:
    """Register the ``merl`` BSDF for the active Mitsuba variant (call after ``mi.set_variant``)."""
    if mi.variant() is None:
        raise RuntimeError("ilstd: select a Mitsuba variant first (mi.set_variant)")
    cls = _define_class()
    mi.register_bsdf(PLUGIN_NAME, lambda props: cls(props))
