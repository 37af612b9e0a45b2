"""Fit IL-STD to the three measured RGL materials with γ free, γ = 2 (GGX) and γ = 100 fixed.

Writes ``docs/fits/<material>.png`` (measured vs fitted f_r in the plane of incidence at
several incidences, the three fits overlaid) and ``docs/fits/fits.json`` / ``fits.md``
(parameters and loss of every fit).  The free-γ fit is started from the better of the two
fixed-γ solutions as well as from the data-driven initial guess, and the better result is
kept: γ free is a superset of both fixed fits, so its loss must not be larger.

``MATERIAL_OPTIONS`` holds per-material fit options: paper_white is fitted with ni ≤ 1.8
(``ni_max``), because its data cannot identify ni within single-scattering IL: up to θ = 60°
the paper is Lambertian (σ, ni unidentified), and beyond it forward scattering that the IL body
(which darkens towards grazing) cannot give pulls ni to ~3.6 through the Fresnel-weighted
specular lobe; the blue channel (π f ≈ 1.0, optical brighteners) saturates Kd at 1.  The
unbounded γ-free fit is kept in ``fits.json`` as ``free_unbounded`` for comparison.

    python examples/fit_measured.py [--data ../shared/data/rgl] [--out docs/fits] [--stride 1]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "..", "shared", "data", "rgl")
MATERIALS = ("cg_sunflower_rgb", "colodur_napoli_4f_rgb", "paper_white_rgb")
GAMMAS = (None, 2.0, 100.0)
#: Per-material options of ``fit_brdf`` (see the module docstring).
MATERIAL_OPTIONS = {"paper_white_rgb": {"ni_max": 1.8}}


def fit_material(path, stride=1, max_steps=200, log=print, **options):
    """The three fits of one file: {'free', 'ggx', 'g100'} -> FitResult, and the data.

    ``options`` go to every ``fit_brdf`` call (e.g. ``ni_max``)."""
    log = log or (lambda s: None)
    from ilstd.data import load_rgl
    from ilstd.fit import fit_brdf
    data = load_rgl(path)
    wi, wo, f = data.wi[::stride], data.wo[::stride], data.f[::stride]
    out = {}
    for key, g in (("ggx", 2.0), ("g100", 100.0)):
        t = time.time()
        out[key] = fit_brdf(wi, wo, f, fixed={"gamma": g}, max_steps=max_steps, **options)
        log(f"  γ = {g:g}: loss {out[key].loss:.5g} ({out[key].steps} steps, {time.time() - t:.0f} s)")
    t = time.time()
    cands = [fit_brdf(wi, wo, f, max_steps=max_steps, **options)]
    best_fixed = min(out.values(), key=lambda r: r.loss)
    init = dict(best_fixed.params)
    init["gamma"] = min(max(init["gamma"], 1.6), 60.0)
    cands.append(fit_brdf(wi, wo, f, init=init, max_steps=max_steps, **options))
    out["free"] = min(cands, key=lambda r: r.loss)
    log(f"  γ free: loss {out['free'].loss:.5g} (from guess {cands[0].loss:.5g}, from best fixed "
        f"{cands[1].loss:.5g}; {time.time() - t:.0f} s)")
    return out, data


def plot(data, fits, out_png, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ilstd.fit import eval_brdf
    slices = np.unique(data.slice_index)
    slices = slices[np.linspace(0, len(slices) - 1, min(4, len(slices))).round().astype(int)]
    fig, axes = plt.subplots(1, len(slices), figsize=(2.6 * len(slices), 2.6), squeeze=False)
    styles = {"free": "-", "ggx": "--", "g100": ":"}
    for ax, j in zip(axes[0], slices):
        sel = np.flatnonzero(data.slice_index == j)
        wo = data.wo[sel]
        keep = np.abs(wo[:, 1]) < 0.08
        sel = sel[keep]
        th = np.degrees(np.arctan2(data.wo[sel, 0], data.wo[sel, 2]))
        o = np.argsort(th)
        for c, col in enumerate(("r", "g", "b")):
            ax.plot(th[o], data.f[sel][o, c], col + ".", ms=2)
        for key, res in fits.items():
            p = res.params
            fm = eval_brdf(data.wi[sel], data.wo[sel], p["sigma"], p["gamma"], p["ni"], p["kd"])
            for c, col in enumerate(("r", "g", "b")):
                ax.plot(th[o], fm[o, c], col + styles[key], lw=0.8,
                        label=(f"{key}" if c == 0 else None))
        ax.set_yscale("log")
        ax.set_title(f"θi = {np.degrees(data.theta_i[sel][0]):.0f}°", fontsize=8)
        ax.set_xlabel("θo in plane (°)", fontsize=7)
        ax.tick_params(labelsize=6)
    axes[0][0].set_ylabel("f_r", fontsize=7)
    axes[0][-1].legend(fontsize=6, title="lines: fits; dots: measured", title_fontsize=6)
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png, dpi=72)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=DATA)
    ap.add_argument("--out", default=os.path.join(HERE, "..", "docs", "fits"))
    ap.add_argument("--stride", type=int, default=1, help="use every n-th sample")
    ap.add_argument("--max-steps", type=int, default=200)
    ap.add_argument("--materials", nargs="+", default=list(MATERIALS))
    a = ap.parse_args(argv)
    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    os.makedirs(a.out, exist_ok=True)
    table = {}
    for name in a.materials:
        print(name, flush=True)
        opts = MATERIAL_OPTIONS.get(name, {})
        fits, data = fit_material(os.path.join(a.data, name + ".bsdf"), a.stride, a.max_steps,
                                  log=lambda s: print(s, flush=True), **opts)
        table[name] = {k: {"params": r.params, "loss": r.loss, "steps": r.steps,
                           "status": r.status, "samples": int(len(data.f[::a.stride])),
                           "options": opts}
                       for k, r in fits.items()}
        if "ni_max" in opts:
            from ilstd.fit import fit_brdf
            r = fit_brdf(data.wi[::a.stride], data.wo[::a.stride], data.f[::a.stride],
                         max_steps=a.max_steps)
            print(f"  γ free, ni unbounded: loss {r.loss:.5g}, ni {r.params['ni']:.3f}", flush=True)
            table[name]["free_unbounded"] = {"params": r.params, "loss": r.loss,
                                             "steps": r.steps, "status": r.status,
                                             "samples": int(len(data.f[::a.stride])),
                                             "options": {}}
        plot(data, fits, os.path.join(a.out, name + ".png"), name)
        with open(os.path.join(a.out, "fits.json"), "w") as fh:
            json.dump(table, fh, indent=1)
    lines = ["| material | fit | σ | γ | ni | Kd (R, G, B) | loss | steps |",
             "|---|---|---|---|---|---|---|---|"]
    labels = dict(free="γ free", ggx="γ = 2", g100="γ = 100", free_unbounded="γ free, ni unbounded")
    for name, fits in table.items():
        for k in ("free", "ggx", "g100", "free_unbounded"):
            if k not in fits:
                continue
            r = fits[k]
            p = r["params"]
            lab = labels[k] + ("".join(f", {o} {v:g}" for o, v in r["options"].items()))
            lines.append(f"| {name} | {lab} | "
                         f"{p['sigma']:.4f} | {p['gamma']:.3f} | {p['ni']:.3f} | "
                         f"{', '.join(f'{x:.3f}' for x in p['kd'])} | {r['loss']:.5g} | {r['steps']} |")
    with open(os.path.join(a.out, "fits.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
