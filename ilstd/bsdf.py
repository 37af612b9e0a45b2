"""The Mitsuba 3 plugin ``ilstd``: rough interfaced Lambertian microfacets with STD.

.. list-table::
   :header-rows: 1

   * - Parameter
     - Type
     - Description
   * - ``sigma``
     - float or texture
     - Roughness σ > 0 (default 0.3).  σ = GGX α at γ = 2 and Beckmann α as γ → ∞.
       *Differentiable.*
   * - ``sigma_u``, ``sigma_v``
     - float or texture
     - Anisotropic roughness (instead of ``sigma``).  *Differentiable.*
   * - ``gamma``
     - float or texture
     - STD shape γ > 1.5 (default 2.0, GGX), or ``inf`` (Beckmann).  Larger γ: sharper
       highlights with shorter tails, towards Beckmann.  *Differentiable.*
   * - ``ni``
     - float
     - Relative index of the interface, ≥ 1 (default 1.5).  ``ni = 1``: rough
       Lambertian microfacets.  *Differentiable.*
   * - ``kd``
     - spectrum or texture
     - Substrate albedo in [0, 1] (default 0.5).  ``kd = 0``: Cook–Torrance
       specular microfacets.  *Differentiable.*
   * - ``gaf``
     - string
     - Masking-shadowing: ``smith`` (height-correlated, default),
       ``smith_separable`` or ``vcavity`` (Torrance–Sparrow).
   * - ``body``
     - string
     - How the body term is evaluated: ``table`` (default) or ``quadrature``.
       ``table`` interpolates a differentiable table of the body integral over
       (θi, θo, φ), built with AD at load time and in ``parameters_changed``
       (``BodyTable`` of :mod:`ilstd.il`); a textured isotropic σ with a uniform γ
       interpolates a stack of such tables over the texture's σ range (cubic in
       log σ), a textured γ with a uniform σ a stack over γ's range (cubic in
       log(γ − 3/2)), σ and γ both textured a stack over both ranges (bicubic), and a
       uniform ``sigma_u``/``sigma_v`` a 4-D table over (θi, θo, Δφ, mean azimuth)
       (``BodyAnisoTable``), a textured ``sigma_u`` and/or ``sigma_v`` with a uniform γ
       such tables combined per lane over the textures' ranges (``BodyAnisoStack``), a
       uniform ``sigma_u``/``sigma_v`` with a textured γ such tables at γ nodes, cubic in
       log(γ − 3/2) (``BodyAnisoGammaStack``).  They need a JIT variant; textured
       ``sigma_u``/``sigma_v`` with a textured γ and ``scalar_*`` variants fall back to the
       quadrature.  ``quadrature``
       evaluates the polar product rule at every eval (the reference).
   * - ``body_samples``
     - integer
     - Quadrature nodes of the body rule, per table entry when the table is built
       and per eval otherwise: default 480, the 0.5 % rule (960 for anisotropic
       roughness, tables and per eval).  See docs/accuracy.md and docs/performance.md for the accuracy and speed
       trade-off.
   * - ``table_theta``, ``table_phi``
     - integer
     - Table nodes per θ axis and on φ ∈ [0, π] (defaults 96 and 96; 2 … 512).
   * - ``multiscatter``
     - string
     - Light bouncing between microfacets: ``none`` (single scattering,
       default), ``walk`` (stochastic Smith random walk, or V-groove walk for
       ``gaf='vcavity'``: unbiased but noisy eval, gradients of the single
       scattering only) or ``compensate`` (deterministic, differentiable
       energy compensation; isotropic σ, σ and γ uniform or textures).  See :mod:`ilstd.multiscatter`.
   * - ``max_bounces``
     - integer
     - Collisions followed by ``multiscatter='walk'`` (default 64; γ < 2 needs
       that many, larger γ stops earlier by itself).

Example::

    {'type': 'ilstd', 'sigma': 0.3, 'gamma': 4.0, 'ni': 1.5,
     'kd': {'type': 'rgb', 'value': [0.6, 0.3, 0.1]}}

Appearance: σ widens the highlight and flattens the body (rough microfacets
look flatter than Lambert at grazing angles, as in Oren–Nayar); γ controls the
highlight's tail: γ = 2 is GGX's long glow, large γ a compact Beckmann spot of
the same width; ni sets the strength of the white specular reflection and the
darkening of the coloured body towards grazing angles; Kd is the colour.
``eval`` returns ``f · cos θo`` (Mitsuba's convention); the BSDF is one-sided.
"""
from __future__ import annotations

import drjit as dr
import mitsuba as mi

from .distributions import GGX, STD, SamplingTables, STDShape
from .fresnel import diffuse_reflectance_internal
from ._numerics.interpolation import LogNodes
from .il._body_aniso import BodyAnisoTable
from .il._body_aniso_gamma import BodyAnisoGammaStack
from .il._body_aniso_stack import BodyAnisoStack
from .il._body_stack import DEFAULT_LOG_GAMMA_STEP, DEFAULT_LOG_SIGMA_STEP, BodyGammaStack, BodySigmaStack
from .il._body_stack2d import BodySigmaGammaStack
from .il._body_basis import AnisoTableBasis, BodyTableBasis
from .il import InterfacedLambertian
from . import sampling
from ._bsdf_props import GAMMA_MIN as _GAMMA_MIN, SIGMA_MIN as _SIGMA_MIN
from ._bsdf_props import BODY_OPTIONS as BODY_OPTIONS
from ._bsdf_props import is_constant_zero as _is_constant_zero, read_properties, texture_range

__all__ = ["bsdf_class", "register", "PLUGIN_NAME", "BODY_OPTIONS"]

PLUGIN_NAME = "ilstd"

_CLASSES: dict[str, type] = {}


def bsdf_class() -> type:
    """The ``mi.BSDF`` subclass for the active variant (Mitsuba types are per variant)."""
    variant = mi.variant()
    if variant is None:
        raise RuntimeError("ilstd: select a Mitsuba variant first (mi.set_variant)")
    if variant not in _CLASSES:
        _CLASSES[variant] = _define_class()
    return _CLASSES[variant]


#: σ range of the body stack of a textured σ when the texture exposes no values, and the
#: floor of its range (a smaller σ takes the body term of σ = 0.01).
STACK_SIGMA_MIN, STACK_SIGMA_MAX = 0.01, 1.5
#: γ range of the body stack of a textured γ when the texture exposes no values; a texel
#: outside takes the body term of the nearest end.
STACK_GAMMA_MIN, STACK_GAMMA_MAX = 1.55, 1000.0


def _define_class():
    class ILSTDBSDF(mi.BSDF):
        """Mitsuba BSDF ``ilstd`` (see the module docstring for the parameter table)."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            p = read_properties(props)
            self.anisotropic = p.anisotropic
            if p.anisotropic:
                self.sigma_u, self.sigma_v = p.sigma_u, p.sigma_v
            else:
                self.sigma = p.sigma
            self.gamma, self.ni, self.kd = p.gamma, p.ni, p.kd
            self.gaf, self.body = p.gaf, p.body
            self._use_table, self._use_stack, self._use_gamma_stack = p.use_table, p.use_stack, p.use_gamma_stack
            self._use_sigma_gamma_stack = p.use_sigma_gamma_stack
            self._use_aniso_table = p.use_aniso_table
            self._use_aniso_stack = p.use_aniso_stack
            self._use_aniso_gamma_stack = p.use_aniso_gamma_stack
            self.body_samples, self.table_theta, self.table_phi = p.body_samples, p.table_theta, p.table_phi
            self._table = None
            self._tables = None       # the BodyTableBasis (or AnisoTableBasis) that gives self._table
            self._stack = None
            self._std_tables = None
            self._ms = p.multiscatter

            glossy = mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide
            diffuse = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide
            if self._spatially_varying():
                glossy |= mi.BSDFFlags.SpatiallyVarying
                diffuse |= mi.BSDFFlags.SpatiallyVarying
            self.m_components = [glossy, diffuse]
            self.m_flags = glossy | diffuse
            self.parameters_changed([])

        # ------------------------------------------------------------ parameters
        def _roughness_params(self):
            return ("sigma_u", "sigma_v") if self.anisotropic else ("sigma",)

        def _spatially_varying(self):
            names = self._roughness_params() + ("gamma",)
            return any(isinstance(getattr(self, n), mi.Texture) for n in names) or \
                self.kd.is_spatially_varying()

        def traverse(self, cb):
            flags = mi.ParamFlags.Differentiable
            for name in self._roughness_params() + ("gamma",):
                cb.put(name, getattr(self, name), flags)
            cb.put("ni", self.ni, flags)
            cb.put("kd", self.kd, flags)

        def parameters_changed(self, keys=None):
            for name in self._roughness_params() + ("gamma",):
                value = getattr(self, name)
                if not isinstance(value, mi.Texture):
                    dr.make_opaque(value)
            dr.make_opaque(self.ni)
            ni = dr.maximum(self.ni, 1.0)
            self._ni = ni
            self._r_i = diffuse_reflectance_internal(ni)
            dr.make_opaque(self._r_i)
            self._ggx = self._gamma_is_two()
            # the γ-dependent state of STD, built here, outside the render's symbolic scopes:
            # one shape of a uniform γ (with its sampling tables), shared by the STDs of a
            # textured σ; for a textured γ the parameter-free tables of per-lane γ
            symbolic = dr.flag(dr.JitFlag.SymbolicScope)
            self._std_shape = None
            if not isinstance(self.gamma, mi.Texture):
                self._std_shape = STDShape(dr.maximum(self.gamma, _GAMMA_MIN), mi.Float, validate=False)
                if not self._ggx and not symbolic:
                    self._std_shape.prepare_sampling()
            elif self._std_tables is None and not symbolic and dr.is_jit_v(mi.Float) and \
                    dr.type_v(mi.Float) == dr.VarType.Float32:
                self._std_tables = SamplingTables(mi.Float)
            self._uniform_dist = None
            std_dist = None
            if not any(isinstance(getattr(self, n), mi.Texture)
                       for n in self._roughness_params() + ("gamma",)):
                std_dist = self._distribution(None, True, ggx=False)
                self._uniform_dist = self._distribution(None, True) if self._ggx else std_dist
            self._kd_zero = _is_constant_zero(self.kd)
            if self._use_table and not self._kd_zero:
                # unchanged values re-attach the stored table to the current AD variables;
                # new values (an optimiser step) are projected onto the stored tables where
                # that reproduces the rule, else a table is built (BodyTableBasis).  Not
                # built while Kd is a constant 0 (the body is skipped; a Kd update builds it).
                if self._tables is None:
                    self._tables = BodyTableBasis(self.gaf, self.body_samples, self.table_theta, self.table_phi)
                self._table = self._tables.table(std_dist.sigma_u, std_dist.gamma, self._ni)
            if self._use_aniso_table and not self._kd_zero:
                # a uniform anisotropic STD: the 4-D table, in the same way (AnisoTableBasis)
                if self._tables is None:
                    self._tables = AnisoTableBasis(self.gaf, self.body_samples, self.table_theta, self.table_phi)
                self._table = self._tables.table(std_dist.sigma_u, std_dist.sigma_v, std_dist.gamma, self._ni)
            if self._use_aniso_stack and not self._kd_zero:
                self._update_aniso_stack()
            if self._use_aniso_gamma_stack and not self._kd_zero:
                self._update_aniso_gamma_stack()
            # textured parameters of an isotropic STD: a stack of tables over their ranges (the
            # body's, when tabulated, and the compensation's; plugin_options checked the rest)
            per_lane = self._textured_parameter()
            use_stack = (self._use_stack or self._use_gamma_stack or self._use_sigma_gamma_stack) and \
                not self._kd_zero
            compensate = per_lane is not None and self._ms is not None and self._ms.mode == "compensate"
            stack = self._stack_settings(per_lane) if use_stack or compensate else None
            if use_stack and per_lane == "sigma_gamma":
                self._update_stack_2d(*stack)
            elif use_stack:
                cls, rng, other, _, _ = stack
                self._update_stack(cls, *rng, other)
            if self._ms is not None:
                nodes = other = None
                if compensate and per_lane == "sigma_gamma":
                    # the albedo tables at the nodes of the body's σ × γ stack
                    nodes = (LogNodes.covering(*stack[0], DEFAULT_LOG_SIGMA_STEP),
                             LogNodes.covering(*stack[1], DEFAULT_LOG_GAMMA_STEP, 1.5))
                elif compensate:
                    # the albedo tables at the nodes of the body's stack
                    _, rng, other, offset, step = stack
                    nodes = LogNodes.covering(*rng, step, offset)
                self._ms.update(std_dist, self._ni, self._r_i, self.gaf, self.body_samples, per_lane, nodes,
                                other)

        def _textured_parameter(self):
            """``'sigma'`` or ``'gamma'`` when exactly that one of an isotropic STD's σ and γ
            is a texture, ``'sigma_gamma'`` when both are (what a stack of tables covers),
            else ``None``."""
            if self.anisotropic:
                return None
            textured = [n for n in ("sigma", "gamma") if isinstance(getattr(self, n), mi.Texture)]
            return "_".join(textured) or None

        def _stack_settings(self, per_lane):
            """``(stack class, range, uniform other parameter, node offset, node step)`` of the
            textured parameter ``per_lane``; for ``'sigma_gamma'`` ``(σ range, γ range)``."""
            if per_lane == "sigma_gamma":
                return self._sigma_texture_range(), self._gamma_texture_range()
            if per_lane == "sigma":
                return (BodySigmaStack, self._sigma_texture_range(), dr.maximum(self.gamma, _GAMMA_MIN), 0.0,
                        DEFAULT_LOG_SIGMA_STEP)
            return (BodyGammaStack, self._gamma_texture_range(), dr.maximum(self.sigma, _SIGMA_MIN), 1.5,
                    DEFAULT_LOG_GAMMA_STEP)

        def _sigma_texture_range(self, name="sigma"):
            """The range of the roughness ``name`` (``sigma``, ``sigma_u`` or ``sigma_v``): a
            texture's values or a uniform value, at least ``STACK_SIGMA_MIN``."""
            value = getattr(self, name)
            if isinstance(value, mi.Texture):
                rng = texture_range(value) or (STACK_SIGMA_MIN, STACK_SIGMA_MAX)
            else:
                rng = (float(dr.detach(value)[0]),) * 2
            lo = max(rng[0], STACK_SIGMA_MIN)
            return lo, max(rng[1], lo)

        def _gamma_texture_range(self):
            """The γ range of a textured γ: the texture's values within
            [``STACK_GAMMA_MIN``, ``STACK_GAMMA_MAX``]."""
            rng = texture_range(self.gamma) or (STACK_GAMMA_MIN, STACK_GAMMA_MAX)
            lo = min(max(rng[0], STACK_GAMMA_MIN), STACK_GAMMA_MAX)
            return lo, min(max(rng[1], lo), STACK_GAMMA_MAX)

        def _update_stack(self, cls, lo, hi, other):
            """The stack ``cls`` (σ or γ stack) of a textured σ or γ over ``[lo, hi]`` at the
            uniform parameter ``other``: while it covers the range, its slices move to the new
            ``other`` and ni (re-attached, projected onto their stored tables, or built), else
            it is rebuilt."""
            if isinstance(self._stack, cls) and self._stack.covers(lo, hi):
                self._stack.update(other, self._ni)
            else:
                self._stack = cls(lo, hi, other, self._ni, self.gaf, self.body_samples,
                                  self.table_theta, self.table_phi)

        def _update_aniso_stack(self):
            """The 4-D tables of a textured σu and/or σv over their ranges at the uniform γ:
            while they cover the ranges, moved to the new γ and ni (re-attached, projected
            onto their stored tables, or built), else rebuilt."""
            ranges = self._sigma_texture_range("sigma_u"), self._sigma_texture_range("sigma_v")
            gamma = dr.maximum(self.gamma, _GAMMA_MIN)
            if isinstance(self._stack, BodyAnisoStack) and self._stack.covers(*ranges):
                self._stack.update(gamma, self._ni)
                return
            self._stack = None
            self._stack = BodyAnisoStack(*ranges, gamma, self._ni, self.gaf, self.body_samples,
                                         iso_theta=self.table_theta, iso_phi=self.table_phi)

        def _update_aniso_gamma_stack(self):
            """The 4-D tables at the γ nodes of a textured γ's range, for the uniform σu, σv:
            while they cover the range, moved to the new σu, σv and ni (re-attached, projected
            onto their stored tables, or built), else rebuilt."""
            rng = self._gamma_texture_range()
            sigmas = [dr.maximum(getattr(self, n), _SIGMA_MIN) for n in ("sigma_u", "sigma_v")]
            if isinstance(self._stack, BodyAnisoGammaStack) and self._stack.covers(*rng):
                self._stack.update(*sigmas, self._ni)
                return
            self._stack = None
            self._stack = BodyAnisoGammaStack(*rng, *sigmas, self._ni, self.gaf, self.body_samples,
                                              iso_theta=self.table_theta, iso_phi=self.table_phi)

        def _update_stack_2d(self, sigma_range, gamma_range):
            """The σ × γ stack over ``sigma_range`` × ``gamma_range``: while it covers them,
            moved to the new ni (re-attached, interpolated between its ends or given new
            ones), else rebuilt (its built slices start the new one's projection basis)."""
            old = self._stack if isinstance(self._stack, BodySigmaGammaStack) else None
            if old is not None and old.covers(*sigma_range, *gamma_range):
                old.update(self._ni)
                return
            self._stack = None
            self._stack = BodySigmaGammaStack(*sigma_range, *gamma_range, self._ni, self.gaf, self.body_samples,
                                              self.table_theta, self.table_phi,
                                              basis=old.built_slices if old is not None else ())

        def _gamma_is_two(self):
            """True when γ is a uniform, exact 2.0 that carries no gradient (checked at load
            and on every update): STD is then exactly GGX (docs/theory/std.md#limits), and the
            closed-form GGX kernels (rational D, algebraic Λ, Heitz's visible normals) are
            used instead of the general STD ones (continued-fraction Λ, Newton sampler).
            Not with ``multiscatter`` (its walk keeps the STD kernels)."""
            g = self.gamma
            if self._ms is not None or isinstance(g, mi.Texture) or dr.grad_enabled(g) or dr.width(g) != 1:
                return False
            return float(dr.detach(g)[0] if dr.is_array_v(g) else g) == 2.0

        def _value(self, name, si, active):
            v = getattr(self, name)
            return v.eval_1(si, active) if isinstance(v, mi.Texture) else v

        def _distribution(self, si, active, ggx=None):
            if self.anisotropic:
                sigma = (dr.maximum(self._value("sigma_u", si, active), _SIGMA_MIN),
                         dr.maximum(self._value("sigma_v", si, active), _SIGMA_MIN))
            else:
                sigma = dr.maximum(self._value("sigma", si, active), _SIGMA_MIN)
            if self._ggx if ggx is None else ggx:
                return GGX(sigma, validate=False)
            shape = self._std_shape
            if shape is None:
                shape = STDShape(dr.maximum(self._value("gamma", si, active), _GAMMA_MIN), mi.Float,
                                 tables=self._std_tables, validate=False)
            return STD(sigma, shape, validate=False)

        def _model(self, si, active):
            dist = self._uniform_dist if self._uniform_dist is not None else self._distribution(si, active)
            kd = dr.clip(self.kd.eval(si, active), 0.0, 1.0)
            # the body evaluator: the table where there is one, else the polar rule
            body = self._table if self._table is not None else self._stack
            return InterfacedLambertian(dist, self._ni, kd, gaf=self.gaf, body_samples=self.body_samples,
                                        body=body, r_i=self._r_i, validate=False)

        # ------------------------------------------------------------ BSDF API
        def _lobes(self, ctx):
            return ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0), \
                ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1)

        def _p_spec(self, model, wi, has_s, has_b):
            if self._kd_zero and has_s:     # Kd ≡ 0: no body lobe to choose (P_s = 1, a constant)
                return 1.0
            return sampling.specular_probability(model, wi, dr.mean(model.kd), has_s, has_b)

        def eval_pdf(self, ctx, si, wo, active=True):
            has_s, has_b = self._lobes(ctx)
            wi = si.wi
            active = mi.Bool(active) & (mi.Frame3f.cos_theta(wi) > 0) & (mi.Frame3f.cos_theta(wo) > 0)
            if not (has_s or has_b):
                return mi.Color3f(0.0), mi.Float(0.0)
            model = self._model(si, active)
            value = mi.Color3f(0.0)
            if has_b and not self._kd_zero:     # Kd ≡ 0 (not differentiated): f_b = 0
                value += model.body(wi, wo)     # f_b = Kd/(π ni² (1 − Kd r_i)) · B(i, o)
            if has_s:
                value += model.specular(wi, wo)
            value *= mi.Frame3f.cos_theta(wo)
            if self._ms is not None and has_s and has_b:
                value += self._ms.eval(model, si, wo)
            pdf = sampling.mixture_pdf(model, wi, wo, self._p_spec(model, wi, has_s, has_b))
            return dr.select(active, value, 0.0), dr.select(active, pdf, 0.0)

        def eval(self, ctx, si, wo, active=True):
            return self.eval_pdf(ctx, si, wo, active)[0]

        def pdf(self, ctx, si, wo, active=True):
            has_s, has_b = self._lobes(ctx)
            wi = si.wi
            active = mi.Bool(active) & (mi.Frame3f.cos_theta(wi) > 0) & (mi.Frame3f.cos_theta(wo) > 0)
            if not (has_s or has_b):
                return mi.Float(0.0)
            model = self._model(si, active)
            pdf = sampling.mixture_pdf(model, wi, wo, self._p_spec(model, wi, has_s, has_b))
            return dr.select(active, pdf, 0.0)

        def sample(self, ctx, si, sample1, sample2, active=True):
            has_s, has_b = self._lobes(ctx)
            wi = si.wi
            active = mi.Bool(active) & (mi.Frame3f.cos_theta(wi) > 0)
            bs = dr.zeros(mi.BSDFSample3f)
            if not (has_s or has_b):
                return bs, mi.Color3f(0.0)
            model = self._model(si, active)
            if self._ms is not None and self._ms.samples and has_s and has_b:
                return self._ms.sample(self, ctx, model, si, sample1, sample2, active)
            p_spec = self._p_spec(model, wi, has_s, has_b)
            wo, pick_s = sampling.sample_direction(model, wi, sample1, sample2, p_spec)
            value, pdf = self.eval_pdf(ctx, si, wo, active)
            active &= pdf > 0
            bs.wo = wo
            bs.pdf = dr.select(active, pdf, 0.0)
            bs.eta = 1.0
            bs.sampled_component = dr.select(pick_s, mi.UInt32(0), mi.UInt32(1))
            bs.sampled_type = dr.select(pick_s, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                                        mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
            weight = dr.select(active, value / dr.maximum(pdf, 1e-30), 0.0)
            return bs, weight

        def eval_diffuse_reflectance(self, si, active=True):
            return self.kd.eval(si, active)

        def _body_kind(self):
            """How the body term is evaluated, for :meth:`to_string`."""
            if isinstance(self._table, BodyAnisoTable):
                return "anisotropic table"
            if isinstance(self._stack, BodyAnisoStack):
                return "anisotropic stack"
            if isinstance(self._stack, BodyAnisoGammaStack):
                return "anisotropic γ stack"
            if self._table is not None:
                return "table"
            for cls, kind in ((BodySigmaStack, "σ stack"), (BodyGammaStack, "γ stack"),
                              (BodySigmaGammaStack, "σ × γ stack")):
                if isinstance(self._stack, cls):
                    return kind
            tabulated = self._use_table or self._use_stack or self._use_gamma_stack or \
                self._use_sigma_gamma_stack or self._use_aniso_table or self._use_aniso_stack or \
                self._use_aniso_gamma_stack
            return "none: Kd = 0" if tabulated else "quadrature"

        def to_string(self):
            rough = ", ".join(f"{n}={getattr(self, n)}" for n in self._roughness_params())
            return (f"ILSTD[{rough}, gamma={self.gamma}, ni={self.ni}, kd={self.kd}, "
                    f"gaf='{self.gaf}', body='{self.body}' ({self._body_kind()}), "
                    f"body_samples={self.body_samples}]")

    return ILSTDBSDF


def register() -> None:
    """Register the ``ilstd`` BSDF for the active Mitsuba variant (call after ``mi.set_variant``)."""
    cls = bsdf_class()
    mi.register_bsdf(PLUGIN_NAME, lambda props: cls(props))
