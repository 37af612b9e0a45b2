"""The Student's t-distribution of slopes (STD) of Ribardière et al. (2017)."""
from ._distribution import GAMMA_ASYMPTOTIC as GAMMA_ASYMPTOTIC
from ._distribution import STD as STD
from ._distribution import prepare_tables as prepare_tables

__all__ = ["STD", "GAMMA_ASYMPTOTIC", "prepare_tables"]
