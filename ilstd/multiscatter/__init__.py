"""Multiple scattering between IL microfacets: random walks and energy compensation."""
from ._all import *  # noqa: F401,F403
from ._all import _frame  # noqa: F401
