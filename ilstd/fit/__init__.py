"""Fitting IL-STD (σ, γ, ni, Kd) to BRDF samples with optimistix solvers.

The solvers reach the Dr.Jit model through one narrow JAX bridge (``custom_jvp`` around
``pure_callback``); the Jacobian comes from Dr.Jit forward-mode AD.  Bounds are handled by
reparameterisation (σ = e^p, γ = 1.5 + e^p, ni = 1 + e^p, Kd = sigmoid(p)).
"""
from ._model import LOSSES, PARAM_NAMES, eval_brdf
from ._solve import SOLVERS, FitResult, fit_brdf, initial_guess

__all__ = ["fit_brdf", "FitResult", "initial_guess", "eval_brdf", "SOLVERS", "LOSSES",
           "PARAM_NAMES"]
