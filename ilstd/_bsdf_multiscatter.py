"""The ``multiscatter`` option of the ``ilstd`` plugin: reading it and what it adds.

:func:`plugin_options` reads and checks ``multiscatter`` and ``max_bounces`` from the
Mitsuba properties; :class:`PluginMultiscatter` is what the plugin (``bsdf.py``) calls
in ``parameters_changed``, ``eval`` and ``sample``.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .distributions import STD
from .il import InterfacedLambertian
from .multiscatter import (CompensationStack, CompensationStack2D, EnergyCompensation, RandomWalkIL, VGrooveWalkIL,
                           key_from_samples)
from .multiscatter._rng import hash_floats

__all__ = ["PluginMultiscatter", "plugin_options", "MULTISCATTER_OPTIONS", "PLUGIN_KEYS",
           "DEFAULT_MAX_BOUNCES"]

#: Values of the plugin option ``multiscatter``.
MULTISCATTER_OPTIONS = ("none", "walk", "compensate")
#: Plugin property names read by :func:`plugin_options`.
PLUGIN_KEYS = frozenset({"multiscatter", "max_bounces"})
#: Default ``max_bounces``: γ = 1.6, σ = 1 loses 8.6 % of the paths after 16
#: collisions and 0.08 % after 64 (tests/test_multiscatter.py).
DEFAULT_MAX_BOUNCES = 64


def plugin_options(props, *, textured=False, gaf="smith"):
    """Read and check ``multiscatter`` and ``max_bounces`` from Mitsuba ``props``.

    Returns ``None`` for ``multiscatter='none'`` (single scattering), else a
    :class:`PluginMultiscatter`.  ``textured``: an anisotropic σ or γ is a texture (not
    supported by ``'compensate'``, whose tables are built per uniform parameter set; a
    textured isotropic σ, a textured γ or both use a stack of tables over those
    parameters).
    Raises ``ValueError`` with the allowed values for bad input.
    """
    mode = props.get("multiscatter", "none") if "multiscatter" in props else "none"
    if not isinstance(mode, str) or mode not in MULTISCATTER_OPTIONS:
        raise ValueError(f"ilstd: 'multiscatter' must be one of {MULTISCATTER_OPTIONS}, got {mode!r}")
    bounces = props.get("max_bounces", DEFAULT_MAX_BOUNCES) if "max_bounces" in props \
        else DEFAULT_MAX_BOUNCES
    if isinstance(bounces, bool) or not isinstance(bounces, int) or not 1 <= bounces <= 4096:
        raise ValueError(f"ilstd: 'max_bounces' must be an integer in [1, 4096], got {bounces!r}")
    if mode == "none":
        return None
    if not dr.is_jit_v(mi.Float):
        raise ValueError(f"ilstd: multiscatter={mode!r} needs a JIT variant (llvm_* or cuda_*), "
                         f"not {mi.variant()!r}")
    if mode == "compensate" and textured:
        raise ValueError("ilstd: multiscatter='compensate' needs an isotropic 'sigma' when 'sigma' or "
                         "'gamma' is textured (its albedo tables are built over σ and γ); use 'walk' "
                         "with these textures")
    return PluginMultiscatter(mode, bounces, gaf)


class PluginMultiscatter:
    """The multiple-scattering part of the ``ilstd`` plugin (what ``bsdf.py`` calls).

    - ``'walk'``: ``eval`` adds the orders ≥ 2 of the random walk
      (:class:`RandomWalkIL`, or :class:`VGrooveWalkIL` for ``gaf='vcavity'``)
      to the deterministic single scattering: an unbiased *stochastic*
      estimate, keyed from the bits of ``(wi, wo, si.p)`` (the same query
      gives the same value).  ``sample`` follows one full walk keyed from
      ``(sample1, sample2)``; its weight is the path throughput (mean ≤ 1).
      ``pdf`` stays the single-scattering mixture pdf: a *proxy* density used
      consistently by both MIS strategies, so MIS weights still sum to one and
      the estimator stays unbiased (only less efficient than with the walk's
      true, unknown density).  Derivatives: the walk is detached, so gradients
      see only the single-scattering part, and ``weight ≠ eval/pdf`` per sample
      (PRB's assumption), so PRB gradients are biased in this mode.
    - ``'compensate'``: ``eval`` adds the deterministic, differentiable lobe of
      :class:`EnergyCompensation` (built in ``update`` with AD through σ, γ,
      ni; Kd enters per lane); ``sample``/``pdf`` are the single-scattering ones
      (their cosine lobe covers the compensation lobe), weight = eval/pdf.

    The multiple-scattering light is added only when both lobes are enabled
    in the BSDF context (all of Mitsuba's integrators do so).
    """

    def __init__(self, mode, max_bounces, gaf="smith"):
        self.mode = mode
        self.max_bounces = max_bounces
        self.gaf = gaf
        self.compensation = None
        self._per_lane = None     # 'sigma', 'gamma' or 'sigma_gamma': the textured parameters

    def __repr__(self):
        return f"PluginMultiscatter({self.mode!r}, max_bounces={self.max_bounces})"

    @property
    def samples(self):
        """True when ``sample`` must follow the walk (mode ``'walk'``)."""
        return self.mode == "walk"

    def update(self, dist, ni, r_i, gaf, body_samples, per_lane=None, nodes=None, other=None):
        """Rebuild the compensation table (``'compensate'``): for the uniform distribution
        ``dist``, or, for a textured σ or γ (``dist`` ``None``; ``per_lane`` ``'sigma'`` or
        ``'gamma'``), at the ``nodes`` (:class:`~ilstd._numerics.interpolation.LogNodes`) of
        that parameter with the uniform ``other`` (γ or σ); for σ and γ both textured
        (``per_lane`` ``'sigma_gamma'``), at the tensor grid of ``nodes`` = (σ nodes, γ nodes)."""
        if self.mode != "compensate":
            return

        def white(d):
            return InterfacedLambertian(d, ni, 1.0, gaf=gaf, body_samples=body_samples,
                                        r_i=r_i, validate=False)

        def model_at(x):
            x = dr.opaque(mi.Float, x)
            return white(STD(x, other, validate=False) if per_lane == "sigma" else
                         STD(other, x, validate=False))
        self._per_lane = per_lane
        if per_lane == "sigma_gamma":
            def model_at_2d(s, g):
                return white(STD(dr.opaque(mi.Float, s), dr.opaque(mi.Float, g), validate=False))
            sigma_nodes, gamma_nodes = nodes
            self.compensation = CompensationStack2D(model_at_2d(*sigma_nodes.values()[1:2],
                                                                *gamma_nodes.values()[1:2]),
                                                    model_at_2d, sigma_nodes, gamma_nodes)
            return
        if dist is None:
            self.compensation = CompensationStack(model_at(nodes.values()[1]), model_at, nodes)
            return
        ec = EnergyCompensation(white(dist))
        e, e_avg = ec.table()
        dr.make_opaque(*e, e_avg)
        self.compensation = ec

    def walk(self, model):
        """The walk for ``model``: :class:`VGrooveWalkIL` for ``gaf='vcavity'``, else :class:`RandomWalkIL`."""
        if self.gaf == "vcavity":
            return VGrooveWalkIL(model, self.max_bounces)
        return RandomWalkIL(model, self.max_bounces)

    def eval(self, model, si, wo):
        """The multiple-scattering ``f_ms · cos θo`` to add to the single scattering."""
        wi = si.wi
        if self.mode == "compensate":
            if isinstance(self.compensation, CompensationStack2D):
                d = model.distribution
                return self.compensation.eval(wi, wo, d.sigma_u, d.gamma, kd=model.kd)
            if isinstance(self.compensation, CompensationStack):
                d = model.distribution
                x = d.sigma_u if self._per_lane == "sigma" else d.gamma
                return self.compensation.eval(wi, wo, x, kd=model.kd)
            return self.compensation.eval(wi, wo, kd=model.kd)
        key = hash_floats(wi.x, wi.y, wi.z, wo.x, wo.y, wo.z, si.p.x, si.p.y, si.p.z, seed=1)
        return self.walk(model).eval(wi, wo, key, min_order=2)

    def sample(self, plugin, ctx, model, si, sample1, sample2, active):
        """``(BSDFSample3f, weight)`` of one walk (mode ``'walk'``), pdf = ``plugin.pdf``."""
        wo, weight = self.walk(model).sample(si.wi, key_from_samples(sample1, sample2))
        active = mi.Bool(active) & (wo.z > 0)
        pdf = plugin.pdf(ctx, si, wo, active)
        active &= pdf > 0
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = wo
        bs.pdf = dr.select(active, pdf, 0.0)
        bs.eta = 1.0
        bs.sampled_component = mi.UInt32(1)
        bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
        return bs, dr.select(active, mi.Color3f(weight), 0.0)
