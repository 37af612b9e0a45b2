"""Measured reflectance data (NumPy only; no Dr.Jit needed to read).

* :func:`load_rgl` -- samples of an isotropic RGB RGL ``.bsdf`` measurement at its measured
  nodes (``.wi``, ``.wo``, ``.f``), see :mod:`ilstd.data.rgl` (Dupuy & Jakob 2018; a Mitsuba
  ``tensor_file``);
* :func:`read_rgl_tables` -- its validated raw tables;
* :func:`read_tensor_file` -- the raw fields of any Mitsuba ``tensor_file``;
* :func:`load_merl` -- samples of a MERL ``.binary`` table (Matusik et al. 2003), in the same
  form; :func:`read_merl` -- the validated table (:class:`MerlTable`, nearest-bin lookup);
  :func:`save_merl` -- a MERL file of any BRDF callable; see :mod:`ilstd.data.merl`;
* :func:`load_brdf` -- either format, by the file's suffix.
"""
from ._load import load_brdf as load_brdf
from ._tensor import read_tensor_file as read_tensor_file
from .merl import MerlTable as MerlTable
from .merl import load_merl as load_merl
from .merl import read_merl as read_merl
from .merl import save_merl as save_merl
from .rgl import MeasuredBRDF as MeasuredBRDF
from .rgl import load_rgl as load_rgl
from .rgl import read_rgl_tables as read_rgl_tables

__all__ = ["MeasuredBRDF", "load_rgl", "read_rgl_tables", "read_tensor_file", "MerlTable",
           "read_merl", "load_merl", "save_merl", "load_brdf"]
