"""γ free against GGX (γ = 2) and Beckmann (γ = ∞) on every measured material; writes
docs/measured-comparison.md and its images.

The materials: the three RGL files (``--data``) and synthetic MERL files written by
:func:`ilstd.data.save_merl` from known IL-STD parameters (:data:`SYNTHETIC`), whose fits must
give those parameters back. All are fitted by the batch of ``ilstd fit``
(:func:`ilstd.report.run_batch`) into ``--out``; the figures and renders of each material are
copied into ``docs/measured-comparison/<name>/`` and the tables written from the records.

    python examples/compare_measured.py [--data $ILSTD_DATA_DIR] [--out out/compare]
        [--workers 2] [--max-samples 4000]
"""
from __future__ import annotations

import argparse
import math
import os
import shutil
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
DATA = os.environ.get("ILSTD_DATA_DIR", os.path.join(ROOT, "..", "shared", "data", "rgl"))
DOCS = os.path.join(ROOT, "docs")
PAGE = os.path.join(DOCS, "measured-comparison.md")
IMAGE_DIR = os.path.join(DOCS, "measured-comparison")
RGL = ("cg_sunflower_rgb", "colodur_napoli_4f_rgb", "paper_white_rgb")
#: synthetic MERL materials: name -> the IL-STD parameters they are written from
SYNTHETIC = {
    "synthetic_std_g3": {"sigma": 0.15, "gamma": 3.0, "ni": 1.5, "kd": (0.5, 0.3, 0.1)},
    "synthetic_std_g8": {"sigma": 0.3, "gamma": 8.0, "ni": 1.7, "kd": (0.1, 0.35, 0.6)},
}
IMAGES = ("slices", "polar", "render_measured", "render_fit", "render_diff")


def write_synthetic_merl(path, params, block=20000):
    """A MERL ``.binary`` of IL-STD with ``params`` (``eval_brdf`` at every bin centre)."""
    from ilstd.data import save_merl
    from ilstd.fit import eval_brdf

    def brdf(wi, wo):
        return np.concatenate([eval_brdf(wi[i:i + block], wo[i:i + block], params["sigma"],
                                         params["gamma"], params["ni"], params["kd"])
                               for i in range(0, len(wi), block)])
    save_merl(path, brdf)


def _v(x, e=None):
    def f(v):
        return "∞" if isinstance(v, float) and math.isinf(v) else f"{v:.4g}"
    return f(x) if e is None else f"{f(x)} ± {f(e)}"


def _fit_rows(rec):
    labels = {"primary": "γ free", "ggx": "GGX (γ = 2)", "beckmann": "Beckmann (γ = ∞)"}
    rows = ["| fit | σ | γ | ni | Kd (R, G, B) | log-cos RMSE | rel. L2 (cos) | loss |",
            "|---|---|---|---|---|---|---|---|"]
    for k, label in labels.items():
        fit = rec["fits"][k]
        p, e, m = fit["params"], fit["stderr"], fit["metrics"]
        kd = ", ".join(_v(a, b) for a, b in zip(p["kd"], e["kd"]))
        gamma = f"{_v(p['gamma'])} (fixed)" if "gamma" in fit["fixed"] else _v(p["gamma"], e["gamma"])
        rows.append(f"| {label} | {_v(p['sigma'], e['sigma'])} | {gamma} | "
                    f"{_v(p['ni'], e['ni'])} | {kd} | {_v(m['log_cos_rmse'])} | "
                    f"{_v(m['rel_l2_cos'])} | {_v(fit['loss'])} |")
    return rows


def _recovery_rows(rec, known):
    p = rec["fits"]["primary"]["params"]
    rows = ["| parameter | written | recovered (γ free) | relative error |", "|---|---|---|---|"]
    pairs = [(n, known[n], p[n]) for n in ("sigma", "gamma", "ni")]
    pairs += [(f"kd_{c}", known["kd"][i], p["kd"][i]) for i, c in enumerate("rgb")]
    for n, a, b in pairs:
        rows.append(f"| {n} | {a:.4g} | {b:.6g} | {abs(b - a) / a:.2e} |")
    return rows


def _copy_images(rec, out):
    dest = os.path.join(IMAGE_DIR, rec["name"])
    os.makedirs(dest, exist_ok=True)
    rel = {}
    for k in IMAGES:
        src = os.path.join(out, rec["images"][k])
        target = os.path.join(dest, os.path.basename(src))
        shutil.copyfile(src, target)
        if os.path.getsize(target) > 150_000:
            raise RuntimeError(f"{target} is larger than 150 kB")
        rel[k] = os.path.relpath(target, DOCS).replace(os.sep, "/")
    return rel


def write_page(records, out, command):
    """docs/measured-comparison.md from the batch records."""
    lines = [
        "# Measured materials: γ free, GGX and Beckmann", "",
        "Every measured material fitted three times by `ilstd fit` "
        "([batch fits](theory/fitting.md#batch-fits)): γ free, GGX (γ = 2) and Beckmann "
        "(γ = ∞), each with σ, ni and Kd free. The three RGL materials are measurements "
        "(Dupuy & Jakob 2018); the `synthetic_*` materials are MERL `.binary` files (the format of "
        "Matusik et al. 2003) written by `ilstd.data.save_merl` from known IL-STD parameters, "
        "so their γ-free fit must give those parameters back. Values are ± one standard error "
        "(`FitResult.stderr`, ∞ where a parameter is not determined by the data); the metrics "
        "are those of `FitResult.metrics` on the fitted samples; *image diff.* is "
        "Σ|a − b| / Σ a over the sphere's pixels of the measured (a) and the γ-free fit's (b) "
        "render, Monte Carlo noise included; *noise floor* is the same between two renders of "
        "the measured material with different seeds.", "",
        "Regenerate this page and its images with:", "",
        f"    {command}", "",
        "## Overview", "",
        "| material | samples fitted | log-cos RMSE γ free | GGX | Beckmann | best fixed γ | image diff. | noise floor |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        m = {k: r["fits"][k]["metrics"]["log_cos_rmse"] for k in ("primary", "ggx", "beckmann")}
        best = "GGX" if m["ggx"] <= m["beckmann"] else "Beckmann"
        lines.append(f"| [{r['name']}](#{r['name'].replace('_', '-')}) | {r['samples']} of "
                     f"{r['samples_total']} | {_v(m['primary'])} | {_v(m['ggx'])} | "
                     f"{_v(m['beckmann'])} | {best} | {_v(r['image_rel_diff'])} | "
                     f"{_v(r['image_rel_noise'])} |")
    lines.append("")
    for r in records:
        rel = _copy_images(r, out)
        lines += [f"## {r['name']}", "", f"{r['description']} ({r['format']}).", ""]
        lines += _fit_rows(r) + [""]
        if r["name"] in SYNTHETIC:
            lines += _recovery_rows(r, SYNTHETIC[r["name"]]) + [""]
        lines += [f"![in-plane slices of {r['name']}]({rel['slices']})", "",
                  f"![polar lobes of {r['name']}]({rel['polar']})"
                  f" ![measured]({rel['render_measured']}) ![fitted]({rel['render_fit']})"
                  f" ![difference]({rel['render_diff']})", "",
                  "Renders: measured, γ-free fit, and mean_RGB |measured − fit| relative to the "
                  "mean measured value (white = 50 %).", ""]
    with open(PAGE, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines).rstrip() + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=DATA)
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "compare"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--max-samples", type=int, default=4000)
    ap.add_argument("--spp", type=int, default=32)
    args = ap.parse_args(argv)
    import drjit as dr
    import mitsuba as mi
    dr.set_thread_count(1)
    mi.set_variant("llvm_ad_rgb")
    from ilstd.report import BatchOptions, run_batch
    inputs = os.path.join(args.out, "inputs")
    os.makedirs(inputs, exist_ok=True)
    files = [os.path.join(args.data, f"{n}.bsdf") for n in RGL]
    for name, params in SYNTHETIC.items():
        path = os.path.join(inputs, f"{name}.binary")
        if not os.path.isfile(path):
            print(f"writing {path}", flush=True)
            write_synthetic_merl(path, params)
        files.append(path)
    options = BatchOptions(max_samples=args.max_samples, spp=args.spp)
    records = run_batch(files, os.path.join(args.out, "report"), options, workers=args.workers)
    failed = [r for r in records if r["status"] != "ok"]
    if failed:
        sys.exit(f"failed: {', '.join(r['name'] + ': ' + r['error'] for r in failed)}")
    argv_text = " ".join(argv if argv is not None else sys.argv[1:])
    write_page(records, os.path.join(args.out, "report"),
               f"python examples/compare_measured.py {argv_text}".strip())
    print(PAGE)


if __name__ == "__main__":
    main()
