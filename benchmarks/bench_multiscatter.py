"""Benchmark of multiple scattering in the ``ilstd`` plugin.

Render time of ``multiscatter='walk'`` and ``multiscatter='compensate'`` against
single scattering (``'none'``), in the same run, on the benchmark scene of the IL
BSDF issue (``benchmarks/scene.py``: sphere and floor with the material, procedural
sky envmap, point light; ``path``, max_depth 6, llvm_ad_rgb).  Material: σ = 0.3,
γ = 2, ni = 1.5, Kd = (0.6, 0.45, 0.3) (bench_bsdf.py's default), plus the Figure 6
material (rough Lambertian ni = 1, σ = 0.7, γ = 8).  For 'compensate' the load time
(which builds the albedo table) is reported separately.

Method as ``bench_bsdf.py``: one untimed warm-up render per case (compiles the
kernels), then ``--reps`` timed renders with ``dr.sync_thread()``; median and min;
the cases are interleaved (none, walk, compensate, none, ...) so that load changes
on the shared machine hit them alike.

Usage::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 \\
        .venv/bin/python benchmarks/bench_multiscatter.py [--res 256] [--spp 16] [--reps 3]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

from bench_bsdf import machine  # noqa: E402  (same machine line as the plugin benchmark)

KD = [0.6, 0.45, 0.3]
MATERIALS = {
    "plastic-like (σ 0.3, γ 2, ni 1.5)": {"sigma": 0.3, "gamma": 2.0, "ni": 1.5,
                                          "kd": {"type": "rgb", "value": KD}},
    "Figure 6 (σ 0.7, γ 8, ni 1)": {"sigma": 0.7, "gamma": 8.0, "ni": 1.0,
                                    "kd": {"type": "rgb", "value": [0.9, 0.75, 0.55]}},
}
MODES = ("none", "walk", "compensate")


def run(res, spp, reps):
    import drjit as dr
    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    import ilstd
    ilstd.register()
    from benchmarks.scene import make_scene
    rows = []
    for mat_name, mat in MATERIALS.items():
        scenes, load_s, means = {}, {}, {}
        for mode in MODES:
            t0 = time.perf_counter()
            scenes[mode] = make_scene({"type": "ilstd", "multiscatter": mode, **mat}, res=res)
            dr.sync_thread()
            load_s[mode] = time.perf_counter() - t0
        first = {}
        for mode in MODES:                                   # warm-up: compiles
            t0 = time.perf_counter()
            img = mi.render(scenes[mode], spp=spp, seed=0)
            dr.eval(img)
            dr.sync_thread()
            first[mode] = time.perf_counter() - t0
            means[mode] = float(dr.mean(img, axis=None).array[0])
        times = {m: [] for m in MODES}
        for r in range(reps):                                # interleaved timed runs
            for mode in MODES:
                t0 = time.perf_counter()
                img = mi.render(scenes[mode], spp=spp, seed=r + 1)
                dr.eval(img)
                dr.sync_thread()
                times[mode].append(time.perf_counter() - t0)
        base = statistics.median(times["none"])
        for mode in MODES:
            med = statistics.median(times[mode])
            rows.append((mat_name, mode, load_s[mode], first[mode], med, min(times[mode]),
                         med / base, means[mode]))
            print(f"{mat_name:36s} {mode:11s} load {load_s[mode]:6.2f} s  first {first[mode]:7.2f} s  "
                  f"median {med:7.3f} s  min {min(times[mode]):7.3f} s  ratio {med / base:5.2f}x  "
                  f"mean {means[mode]:.4f}", flush=True)
    return rows


def table(rows):
    out = ["| material | multiscatter | load (s) | first render (s) | median (s) | min (s) | ratio to 'none' | image mean |",
           "|---|---|---|---|---|---|---|---|"]
    for mat, mode, load, first, med, mn, ratio, mean in rows:
        out.append(f"| {mat} | {mode} | {load:.2f} | {first:.2f} | {med:.3f} | {mn:.3f} | "
                   f"**{ratio:.2f}×** | {mean:.4f} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    rows = run(args.res, args.spp, args.reps)
    load1 = os.getloadavg()[0]
    print()
    print(f"{machine()}; 1-min load average {load0:.2f} before, {load1:.2f} after; "
          f"{args.res}x{args.res}, {args.spp} spp, path max_depth 6, llvm_ad_rgb")
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
