"""The main job of ``make demo``: draw the paper's figures into ``out/`` with ilstd.

Usage::

    python examples/demo.py [--quick | --hq] [--out DIR] [--only NAME ...]

Each figure is a function ``fn(out_dir, quality) -> result`` with a ``path``
attribute, registered in :data:`FIGURES` with a caption that says which effect
it shows.  The demo runs them under a progress bar, writes ``index.html``
beside the images and prints the index's path last.  ``--quick`` is what the
tests run; ``--hq`` is for print resolution.
"""
from __future__ import annotations

import argparse
import html
import os
import sys
import time

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

from plot_std_slopes import figure_std_slopes  # noqa: E402
from figures_render import (figure_flat_body, figure_gaf, figure_sigma_gamma,  # noqa: E402
                            figure_spheres, figure_textured)
from figure_multiscatter import figure_multiple_scattering  # noqa: E402

#: (name, function, caption): the figures, in the order of the paper.
FIGURES = [
    ("fig1_std_slopes", figure_std_slopes,
     "Figure 1 (middle): STD slope distributions P22 on a log scale for σ = 0.1 and 0.5, "
     "γ ∈ {2, 4, 8, 49}, Beckmann dashed. γ controls the tails: small γ gives heavy "
     "power-law tails, large γ approaches Beckmann near the peak."),
    ("fig1_spheres", figure_spheres,
     "Figure 1 (left, right): rough specular IL microfacets (ni = 1.5; the highlight "
     "gets more compact as γ grows and wider as σ grows) and rough Lambertian microfacets "
     "(ni = 1; large σ gives the flat-looking, Oren–Nayar-like rough diffuse appearance)."),
    ("fig4_sigma_gamma", figure_sigma_gamma,
     "Figure 4 on the paper's grid: σ ∈ {0.1, 0.3} (rows) × γ ∈ {1.55, 8} (columns), ni = 1.5. "
     "At γ = 1.55 the heavy slope tails spread a faint halo far around the highlight; at γ = 8 "
     "the highlight is compact, close to Beckmann."),
    ("fig3_flat_body", figure_flat_body,
     "Figure 3: the body BRDF of a flat IL surface (Kd = 0.6): constant Kd/π for ni = 1, "
     "darker and falling off towards grazing angles as ni grows; renders at σ = 0.02."),
    ("fig5_smith_vs_vcavity", figure_gaf,
     "Figure 5: Smith (height-correlated) against Torrance–Sparrow V-cavities at γ = 1.75, "
     "σ = 0.5, ni = 1.5; V-cavities are brighter at grazing angles and retro-reflect."),
    ("fig_textured_roughness", figure_textured,
     "Textured roughness: σ varies between 0.03 and 0.5 in stripes around the sphere "
     "through a bitmap texture, splitting the highlight, and γ alternates between 1.6 and "
     "20 in bands (middle), beside a uniform sphere at the mean σ. Mitsuba's roughplastic "
     "cannot texture its roughness."),
    ("fig6_multiple_scattering", figure_multiple_scattering,
     "Figure 6: rough Lambertian microfacets (ni = 1, γ = 8, σ = 0.7, Smith), single scattering "
     "against multiple bounces (the plugin's multiscatter='walk' and 'compensate'). Single "
     "scattering loses the light that would bounce between facets, so the rough sphere looks "
     "darker, most at grazing angles; both multiple-bounce modes give it back (albedo 1 for Kd = 1)."),
]


def _progress(items, enabled):
    try:
        from tqdm import tqdm
    except ImportError:                  # tqdm is optional: plain lines instead
        for name, *rest in items:
            print(f"[demo] {name} ...", file=sys.stderr, flush=True)
            yield (name, *rest)
        return
    bar = tqdm(items, desc="ilstd demo", unit="figure", disable=not enabled)
    for item in bar:
        bar.set_postfix_str(item[0])
        yield item


def write_index(out_dir, entries):
    """Write ``out_dir/index.html`` that shows every figure with its caption."""
    rows = []
    for name, path, caption, seconds in entries:
        rel = os.path.relpath(path, out_dir)
        rows.append(f'<figure id="{html.escape(name)}"><img src="{html.escape(rel)}" '
                    f'style="max-width:100%"><figcaption>{html.escape(caption)} '
                    f'<small>({seconds:.1f} s)</small></figcaption></figure>')
    page = ("<!doctype html><meta charset='utf-8'><title>ilstd demo</title>"
            "<h1>ilstd: interfaced Lambertian microfacets with the STD</h1>\n"
            + "\n".join(rows) + "\n")
    index = os.path.join(out_dir, "index.html")
    with open(index, "w", encoding="utf-8") as f:
        f.write(page)
    return index


def run(out_dir="out", quality="default", only=None, progress=True):
    """Draw the selected figures; returns ``(index_path, {name: result})``."""
    os.makedirs(out_dir, exist_ok=True)
    todo = [f for f in FIGURES if not only or f[0] in only]
    results, entries = {}, []
    for name, fn, caption in _progress(todo, progress):
        t0 = time.perf_counter()
        res = fn(out_dir, quality)
        results[name] = res
        entries.append((name, res.path, caption, time.perf_counter() - t0))
    return write_index(out_dir, entries), results


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    q = parser.add_mutually_exclusive_group()
    q.add_argument("--quick", action="store_const", dest="quality", const="quick",
                   help="low resolution, for tests and CI")
    q.add_argument("--hq", action="store_const", dest="quality", const="hq",
                   help="high resolution (slower)")
    parser.add_argument("--out", default="out", help="output folder (default: out)")
    parser.add_argument("--only", nargs="+", metavar="NAME", choices=[f[0] for f in FIGURES],
                        help="draw only these figures")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    index, results = run(args.out, args.quality or "default", args.only,
                         progress=not args.no_progress)
    for res in results.values():
        print(res.path)
    print(index)
    return 0


if __name__ == "__main__":
    sys.exit(main())
