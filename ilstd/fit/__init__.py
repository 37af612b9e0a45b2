"""Fitting IL-STD (σ, γ, ni, Kd) to BRDF samples with optimistix solvers.

The solvers reach the Dr.Jit model through one narrow JAX bridge (``custom_jvp`` around
``pure_callback``); the Jacobian comes from Dr.Jit forward-mode AD (σ, γ, ni) and in closed
form (Kd).  Bounds are handled by reparameterisation (σ = e^p, γ = 1 + 1/u with
u = 1/(γ − 1) = u_max (1 + sin p)/2 ∈ [0, u_max], ni = 1 + sinh²p, Kd = (1 + sin p)/2: the
bounds, γ = ∞ (Beckmann, reported as ``math.inf``) included, are reached at finite p).
:class:`FitResult` carries standard errors (``stderr``, Gauss–Newton covariance) and
goodness-of-fit ``metrics`` (:func:`log_cos_rmse`, :func:`relative_l2_cos`).
"""
from ._metrics import log_cos_rmse as log_cos_rmse
from ._metrics import relative_l2_cos as relative_l2_cos
from ._model import LOSSES as LOSSES
from ._model import PARAM_NAMES as PARAM_NAMES
from ._model import eval_brdf as eval_brdf
from ._solve import SOLVERS as SOLVERS
from ._solve import FitResult as FitResult
from ._solve import fit_brdf as fit_brdf
from ._solve import initial_guess as initial_guess

__all__ = ["fit_brdf", "FitResult", "initial_guess", "eval_brdf", "SOLVERS", "LOSSES",
           "PARAM_NAMES", "log_cos_rmse", "relative_l2_cos"]
