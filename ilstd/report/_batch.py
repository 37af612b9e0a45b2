"""Batch fits of measured materials: one task per file, in this process or on Dask.

Every file gets three fits of IL-STD (:func:`ilstd.fit.fit_brdf`): the primary fit (γ free by
default, or the γ of :attr:`BatchOptions.gamma`), GGX (γ = 2) and Beckmann (γ = ∞). The free-γ
fit is started both from the data-driven guess and from the better fixed-γ solution, and the
lower loss is kept (γ free contains both fixed families, so its loss must not be larger). The
record, its figures and renders are written into the output directory by the task itself, so
a task that fails leaves the others untouched and is recorded as ``status = "error"`` with a
one-line reason.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from ._records import read_record, record_path, write_record

__all__ = ["BatchOptions", "fit_material", "run_batch", "material_name", "parse_gamma",
           "MissingExtraError", "require_extras", "SUPPORTED_SUFFIXES"]

#: The measured formats :func:`ilstd.data.load_brdf` reads.
SUPPORTED_SUFFIXES = (".bsdf", ".binary")
#: γ of the fixed-γ comparisons.
COMPARISON_GAMMAS = {"ggx": 2.0, "beckmann": math.inf}


class MissingExtraError(ImportError):
    """A module of the ``report`` extra is missing (the message is one line)."""


def require_extras(*modules: str) -> None:
    """Import ``modules``; raise :class:`MissingExtraError` naming ``pip install 'ilstd[report]'``."""
    from .._optional import require
    for m in modules:
        try:
            require(m, "ilstd[report]", "the batch report")
        except ImportError as exc:
            raise MissingExtraError(str(exc)) from None


def parse_gamma(text: str | float) -> float | None:
    """``"free"`` → None; a number > 1.5 or ``"inf"`` (Beckmann) → float; else ValueError."""
    if isinstance(text, str) and text.strip().lower() == "free":
        return None
    try:
        g = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"gamma must be 'free', a number > 1.5 or 'inf', got {text!r}") from None
    if math.isnan(g) or g <= 1.5:
        raise ValueError(f"gamma must be 'free', a number > 1.5 or 'inf', got {text!r}")
    return g


def material_name(path: str | os.PathLike) -> str:
    """The record name of a measured file: its base name without the suffix."""
    return os.path.splitext(os.path.basename(os.fspath(path)))[0]


@dataclasses.dataclass(frozen=True)
class BatchOptions:
    """Options of every task of a batch (picklable, sent to the Dask workers).

    - ``gamma``: γ of the primary fit: None (free), a number > 1.5, or ``math.inf``;
    - ``max_samples``: fit at most this many samples (evenly strided over the file's order);
    - ``max_steps``, ``solver``, ``loss``, ``ni_max``: passed to :func:`ilstd.fit.fit_brdf`;
    - ``merl_stride``: a MERL file is fitted at every ``merl_stride``-th of its measured bin
      centres (``load_merl(sampling="bins")``: the tabulated values at the directions they were
      tabulated for, no nearest-bin error); its figures show the default grid of exact slices;
    - ``resolution``, ``spp``, ``seed``: the renders of the measured and the fitted material;
    - ``variant``: the Mitsuba variant each process selects; ``threads``: Dr.Jit's thread count
      in the task's process (None leaves it).
    """

    gamma: float | None = None
    max_samples: int | None = None
    max_steps: int | None = None
    solver: str = "lm"
    loss: str = "log_cos"
    ni_max: float | None = None
    merl_stride: int = 20
    resolution: int = 128
    spp: int = 16
    seed: int = 0
    variant: str = "llvm_ad_rgb"
    threads: int | None = None

    def __post_init__(self):
        if self.gamma is not None and not self.gamma > 1.5:
            raise ValueError(f"'gamma' must be None, > 1.5 or inf, got {self.gamma!r}")
        if self.max_samples is not None and self.max_samples < 10:
            raise ValueError(f"'max_samples' must be >= 10, got {self.max_samples!r}")
        if self.merl_stride < 1:
            raise ValueError(f"'merl_stride' must be >= 1, got {self.merl_stride!r}")
        if self.resolution < 8 or self.spp < 1:
            raise ValueError(f"'resolution' must be >= 8 and 'spp' >= 1, got "
                             f"{self.resolution!r}, {self.spp!r}")


def _prepare_process(options: BatchOptions):
    """Dr.Jit's thread count, the Mitsuba variant and the ``ilstd`` plugins of this process."""
    import drjit as dr
    import mitsuba as mi
    if options.threads is not None:
        dr.set_thread_count(options.threads)
    if mi.variant() != options.variant:
        mi.set_variant(options.variant)
    import ilstd
    ilstd.register()


def _subsample(n: int, max_samples: int | None) -> np.ndarray:
    if max_samples is None or n <= max_samples:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_samples).round().astype(np.int64))


def _fit_summary(res) -> dict[str, Any]:
    return {"params": res.params, "stderr": res.stderr, "metrics": res.metrics,
            "loss": float(res.loss), "steps": int(res.steps), "status": res.status,
            "message": res.message, "fixed": list(res.fixed)}


def _fits(wi, wo, f, options: BatchOptions) -> dict[str, Any]:
    """{'primary', 'ggx', 'beckmann'} -> FitResult (see the module docstring)."""
    from ..fit import fit_brdf
    kw: dict[str, Any] = dict(max_steps=options.max_steps, solver=options.solver,
                              loss=options.loss, ni_max=options.ni_max)
    out = {k: fit_brdf(wi, wo, f, fixed={"gamma": g}, **kw) for k, g in COMPARISON_GAMMAS.items()}
    same = [k for k, g in COMPARISON_GAMMAS.items() if g == options.gamma]
    if same:
        out["primary"] = out[same[0]]
    elif options.gamma is not None:
        out["primary"] = fit_brdf(wi, wo, f, fixed={"gamma": options.gamma}, **kw)
    else:
        best = min(out.values(), key=lambda r: r.loss)
        init = dict(best.params)
        init["gamma"] = min(max(init["gamma"], 1.6), 60.0)
        cands = [fit_brdf(wi, wo, f, **kw), fit_brdf(wi, wo, f, init=init, **kw)]
        out["primary"] = min(cands, key=lambda r: r.loss)
    return out


def _one_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).strip().splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[-1] if lines else 'no message'}"


def fit_material(path: str | os.PathLike, out_dir: str | os.PathLike,
                 options: BatchOptions = BatchOptions()) -> dict[str, Any]:
    """Fit one measured file, write its record ``out_dir/<name>.json``, figures and renders.

    Returns the record. Any failure (unreadable or corrupted file, fit or render error) is
    caught and recorded as ``{"status": "error", "error": "<Type>: <one line>"}``.
    """
    path = os.path.abspath(os.fspath(path))
    out_dir = os.fspath(out_dir)
    name = material_name(path)
    record: dict[str, Any] = {"name": name, "file": path}
    try:
        _prepare_process(options)
        record.update(_fit_and_draw(path, out_dir, name, options))
        record["status"] = "ok"
        write_record(record_path(out_dir, name), record)     # ValueError on a NaN
    except Exception as exc:        # one bad file must not stop the batch
        return _failed(path, out_dir, exc)
    return record


def _failed(path: str, out_dir: str, exc: BaseException) -> dict[str, Any]:
    """Write and return the error record of ``path``."""
    name = material_name(path)
    record = {"name": name, "file": os.path.abspath(path), "status": "error", "error": _one_line(exc)}
    write_record(record_path(out_dir, name), record)
    return record


def _fit_and_draw(path, out_dir, name, options):
    from ..data import load_brdf
    from ._figures import plot_polar, plot_slices
    from ._renders import render_comparison
    data = load_brdf(path)
    fit_data = (load_brdf(path, sampling="bins", stride=options.merl_stride)
                if os.path.splitext(path)[1].lower() == ".binary" else data)
    sel = _subsample(len(fit_data), options.max_samples)
    results = _fits(fit_data.wi[sel], fit_data.wo[sel], fit_data.f[sel], options)
    fits = {k: _fit_summary(results[k]) for k in ("primary", "ggx", "beckmann")}
    asset_dir = os.path.join(out_dir, name)
    os.makedirs(asset_dir, exist_ok=True)
    params = {k: v["params"] for k, v in fits.items()}
    images = {"slices": plot_slices(data, params, os.path.join(asset_dir, "slices.png")),
              "polar": plot_polar(data, params, os.path.join(asset_dir, "polar.png"))}
    renders = render_comparison(path, params["primary"], asset_dir, resolution=options.resolution,
                                spp=options.spp, seed=options.seed)
    images.update(renders["images"])
    return {"format": os.path.splitext(path)[1].lstrip("."), "description": data.description,
            "samples": int(len(sel)), "samples_total": int(len(fit_data)), "fits": fits,
            "image_rel_diff": renders["image_rel_diff"], "image_rel_noise": renders["image_rel_noise"],
            "images": {k: os.path.relpath(v, out_dir).replace(os.sep, "/") for k, v in images.items()},
            "options": dataclasses.asdict(options)}


def _resumable(out_dir: str, name: str) -> dict[str, Any] | None:
    """The record of a completed fit of ``name`` in ``out_dir``, or None."""
    p = record_path(out_dir, name)
    if not os.path.isfile(p):
        return None
    try:
        record = read_record(p)
    except (ValueError, OSError):
        return None
    return record if record.get("status") == "ok" else None


def _progress(total: int, initial: int):
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, desc="ilstd fit", unit="file", file=sys.stderr)


def run_batch(files: Sequence[str | os.PathLike], out_dir: str | os.PathLike,
              options: BatchOptions = BatchOptions(), *, workers: int = 1,
              scheduler: str | None = None, resume: bool = False) -> list[dict[str, Any]]:
    """Fit ``files`` into ``out_dir`` and write ``summary.csv`` and ``index.html``.

    - ``workers > 1`` (with more than one file to fit) runs the tasks on a Dask
      ``LocalCluster`` of ``workers`` processes with one thread each (and Dr.Jit's thread
      count set to 1 in them); ``scheduler`` connects to an existing Dask scheduler instead
      (its workers write into ``out_dir`` and read the files: they need a shared file system).
    - ``resume``: files whose record in ``out_dir`` is a completed fit are not fitted again
      (failed ones are retried).

    Returns the records in the order of ``files``.
    """
    from ._html import write_index
    from ._records import write_summary_csv
    require_extras("matplotlib", "tqdm")
    on_dask = scheduler is not None or workers > 1
    if on_dask:
        require_extras("dask", "distributed")
    out_dir = os.path.abspath(os.fspath(out_dir))
    os.makedirs(out_dir, exist_ok=True)
    names = [material_name(f) for f in files]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"several files share the record name {dup[0]!r}; rename one")
    records: dict[str, dict[str, Any]] = {}
    if resume:
        for n in names:
            r = _resumable(out_dir, n)
            if r is not None:
                records[n] = r
    todo = [os.path.abspath(os.fspath(f)) for f, n in zip(files, names) if n not in records]
    with _progress(len(files), len(records)) as bar:
        if on_dask and (scheduler is not None or len(todo) > 1):
            parallel = dataclasses.replace(options, threads=1)
            for rec in _run_on_dask(todo, out_dir, parallel, workers, scheduler):
                records[rec["name"]] = rec
                bar.update(1)
        else:
            for f in todo:
                rec = fit_material(f, out_dir, options)
                records[rec["name"]] = rec
                bar.update(1)
    ordered = [records[n] for n in names]
    write_summary_csv(os.path.join(out_dir, "summary.csv"), ordered)
    write_index(os.path.join(out_dir, "index.html"), ordered)
    return ordered


def _run_on_dask(files, out_dir, options, workers, scheduler):
    """Yield the records of ``files`` as their Dask tasks complete."""
    from distributed import Client, LocalCluster, as_completed
    if scheduler is not None:
        client = Client(scheduler)
        cluster = None
    else:
        cluster = LocalCluster(n_workers=min(workers, len(files)), threads_per_worker=1,
                               processes=True, dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        futures = {client.submit(fit_material, f, out_dir, options, pure=False): f for f in files}
        for fut in as_completed(futures):
            try:
                yield fut.result()
            except Exception as exc:    # the task itself records its errors: this is the worker
                yield _failed(futures[fut], out_dir, exc)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
