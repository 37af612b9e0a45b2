"""The per-material JSON record and the batch's ``summary.csv``.

JSON has no infinity, so a non-finite float (``math.inf``: an undetermined standard error, or
γ at the Beckmann limit) is written as the **string** ``"inf"`` (``"-inf"`` for −∞); reading a
record turns these strings back into floats. NaN is never written (ValueError).
"""
from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["encode_floats", "decode_floats", "write_record", "read_record", "record_path",
           "write_summary_csv", "SUMMARY_COLUMNS", "FIT_KINDS"]

#: The fits of every material: the primary fit (``--gamma``, default γ free), GGX (γ = 2) and
#: Beckmann (γ = ∞).
FIT_KINDS = ("primary", "ggx", "beckmann")
_INF_TEXT = {math.inf: "inf", -math.inf: "-inf"}
_TEXT_INF = {"inf": math.inf, "-inf": -math.inf}


def encode_floats(obj: Any) -> Any:
    """``obj`` with ±inf replaced by the strings ``"inf"``/``"-inf"`` (tuples become lists)."""
    if isinstance(obj, float):
        if math.isnan(obj):
            raise ValueError("a record must not contain NaN")
        return _INF_TEXT.get(obj, obj)
    if isinstance(obj, Mapping):
        return {str(k): encode_floats(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [encode_floats(v) for v in obj]
    return obj


def decode_floats(obj: Any) -> Any:
    """The inverse of :func:`encode_floats`: the strings ``"inf"``/``"-inf"`` become floats."""
    if isinstance(obj, str):
        return _TEXT_INF.get(obj, obj)
    if isinstance(obj, dict):
        return {k: decode_floats(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode_floats(v) for v in obj]
    return obj


def record_path(out_dir: str | os.PathLike, name: str) -> str:
    """``out_dir/<name>.json``."""
    return os.path.join(os.fspath(out_dir), f"{name}.json")


def write_record(path: str | os.PathLike, record: Mapping[str, Any]) -> None:
    """Write ``record`` as standard JSON (``"inf"`` for ±inf); atomic (temporary file, rename)."""
    text = json.dumps(encode_floats(record), indent=2, allow_nan=False)
    tmp = f"{os.fspath(path)}.tmp"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text + "\n")
    os.replace(tmp, path)


def read_record(path: str | os.PathLike) -> dict[str, Any]:
    """Read a record written by :func:`write_record` (``"inf"`` back to ``math.inf``)."""
    with open(path, encoding="utf-8") as fh:
        record = decode_floats(json.load(fh))
    if not isinstance(record, dict) or "status" not in record:
        raise ValueError(f"{os.fspath(path)}: not a material record (no 'status')")
    return record


def _fit_columns(prefix: str) -> list[str]:
    return [f"{prefix}{n}" for n in ("sigma", "gamma", "ni", "kd_r", "kd_g", "kd_b")]


#: Columns of ``summary.csv``: the primary fit's parameters, their standard errors and metrics,
#: the image-space difference and its noise floor, and the metrics of the GGX and Beckmann fits.
SUMMARY_COLUMNS = (["name", "file", "status", "error", "samples"] + _fit_columns("")
                   + _fit_columns("stderr_") + ["log_cos_rmse", "rel_l2_cos", "image_rel_diff", "image_rel_noise"]
                   + [f"{k}_{m}" for k in ("ggx", "beckmann") for m in ("log_cos_rmse", "rel_l2_cos")])


def _flat_params(d: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    kd = d["kd"]
    return {f"{prefix}sigma": d["sigma"], f"{prefix}gamma": d["gamma"], f"{prefix}ni": d["ni"],
            f"{prefix}kd_r": kd[0], f"{prefix}kd_g": kd[1], f"{prefix}kd_b": kd[2]}


def _summary_row(record: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"name": record["name"], "file": record["file"], "status": record["status"],
                           "error": record.get("error", "")}
    if record["status"] == "ok":
        primary = record["fits"]["primary"]
        row["samples"] = record["samples"]
        row.update(_flat_params(primary["params"], ""))
        row.update(_flat_params(primary["stderr"], "stderr_"))
        row.update(primary["metrics"])
        row["image_rel_diff"] = record["image_rel_diff"]
        row["image_rel_noise"] = record["image_rel_noise"]
        for kind in ("ggx", "beckmann"):
            for m, v in record["fits"][kind]["metrics"].items():
                row[f"{kind}_{m}"] = v
    return {k: _cell(row.get(k, "")) for k in SUMMARY_COLUMNS}


def _cell(v: Any) -> Any:
    if isinstance(v, float):
        return _INF_TEXT.get(v, repr(v))
    return v


def write_summary_csv(path: str | os.PathLike, records: Iterable[Mapping[str, Any]]) -> None:
    """One row per record (columns :data:`SUMMARY_COLUMNS`; ``"inf"`` for ±inf; failed files
    have ``status = error`` and the one-line reason in ``error``)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=SUMMARY_COLUMNS)
        w.writeheader()
        for r in records:
            w.writerow(_summary_row(r))
