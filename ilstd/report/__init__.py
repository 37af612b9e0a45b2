"""Batch fitting of measured materials with a static HTML report (``ilstd fit``).

* :func:`run_batch` -- fit many measured files (RGL ``.bsdf``, MERL ``.binary``) in this
  process or on Dask, and write ``summary.csv`` and ``index.html``;
* :func:`fit_material` -- one file: the primary fit (γ free by default), GGX (γ = 2) and
  Beckmann (γ = ∞), its JSON record, figures and renders;
* :func:`read_record` / :func:`write_record` -- the JSON record (``math.inf`` as ``"inf"``);
* :func:`render_comparison` / :func:`image_rel_diff` -- the measured against the fitted
  material in one scene, and the image-space difference ``Σ|a − b| / Σ a``.

Needs the ``report`` extra (matplotlib, tqdm; dask and distributed for ``workers > 1``).
"""
from ._batch import BatchOptions as BatchOptions
from ._batch import MissingExtraError as MissingExtraError
from ._batch import fit_material as fit_material
from ._batch import material_name as material_name
from ._batch import parse_gamma as parse_gamma
from ._batch import require_extras as require_extras
from ._batch import run_batch as run_batch
from ._html import write_index as write_index
from ._records import FIT_KINDS as FIT_KINDS
from ._records import SUMMARY_COLUMNS as SUMMARY_COLUMNS
from ._records import read_record as read_record
from ._records import write_record as write_record
from ._records import write_summary_csv as write_summary_csv
from ._renders import image_rel_diff as image_rel_diff
from ._renders import render_comparison as render_comparison

__all__ = ["run_batch", "fit_material", "BatchOptions", "MissingExtraError", "require_extras",
           "material_name", "parse_gamma", "read_record", "write_record", "write_summary_csv",
           "write_index", "render_comparison", "image_rel_diff", "FIT_KINDS", "SUMMARY_COLUMNS"]
