"""Measured reflectance data (NumPy only; no Dr.Jit needed to read).

* :func:`load_rgl` -- samples of an isotropic RGB RGL ``.bsdf`` measurement at its measured
  nodes (``.wi``, ``.wo``, ``.f``), see :mod:`ilstd.data.rgl` (Dupuy & Jakob 2018; a Mitsuba
  ``tensor_file``);
* :func:`read_rgl_tables` -- its validated raw tables;
* :func:`read_tensor_file` -- the raw fields of any Mitsuba ``tensor_file``.
"""
from ._tensor import read_tensor_file as read_tensor_file
from .rgl import MeasuredBRDF as MeasuredBRDF
from .rgl import load_rgl as load_rgl
from .rgl import read_rgl_tables as read_rgl_tables

__all__ = ["MeasuredBRDF", "load_rgl", "read_rgl_tables", "read_tensor_file"]
