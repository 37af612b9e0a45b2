"""Fitting IL-STD (σ, γ, ni, Kd) to BRDF samples with optimistix solvers.

The solvers reach the Dr.Jit model through one narrow JAX bridge (``custom_jvp`` around
``pure_callback``); the Jacobian comes from Dr.Jit forward-mode AD (σ, γ, ni) and in closed
form (Kd).  Bounds are handled by reparameterisation (σ = e^p, γ = 1.501 + sinh²p,
ni = 1 + sinh²p, Kd = (1 + sin p)/2: the bounds are reached at finite p).
"""
from ._model import LOSSES as LOSSES
from ._model import PARAM_NAMES as PARAM_NAMES
from ._model import eval_brdf as eval_brdf
from ._solve import SOLVERS as SOLVERS
from ._solve import FitResult as FitResult
from ._solve import fit_brdf as fit_brdf
from ._solve import initial_guess as initial_guess

__all__ = ["fit_brdf", "FitResult", "initial_guess", "eval_brdf", "SOLVERS", "LOSSES",
           "PARAM_NAMES"]
