"""Benchmark of the ``ilstd`` Mitsuba plugin against Mitsuba's C++ ``roughplastic`` (GGX).

One scene (``benchmarks/scene.py``: a sphere on a floor,
both with the material under test, a procedural sky envmap and a point light),
256×256 at 64 spp, ``path`` (max_depth 6), llvm_ad_rgb.  All cases run in the same
process, one after the other:

* ``roughplastic`` (C++, GGX, α = 0.3, int_ior 1.5)  — the reference;
* ``ilstd`` with Kd = 0 (specular only; σ = 0.3, γ = 2, ni = 1.5): at γ = 2 exactly the
  plugin runs the closed-form GGX kernels (STD is GGX there);
* ``ilstd`` with Kd = (0.6, 0.45, 0.3) and the default body (``body='table'``, 96³
  table built from 480 nodes, within 0.5 % of the brute force);
* ``ilstd_kd0_std`` / ``ilstd_default_std``: the same at γ = 2 + 2^-22 (one float32 ulp
  above 2), which runs the general STD kernels (continued-fraction Λ, STD visible
  sampler): the cost of any other γ;
* ``ilstd_textured`` / ``ilstd_textured_std``: ``ilstd_default`` / ``ilstd_default_std``
  with σ from a bitmap texture of values in 0.1–0.6 (the body term's σ stack);
* ``ilstd_textured_gamma``: ``ilstd_default`` with γ from a bitmap of values in 1.8–4 (the
  γ stack; the general STD kernels);
* ``ilstd_textured_both``: ``ilstd_textured`` with also γ from a bitmap of values in 1.6–4
  (another pattern; the σ × γ stack);
* ``ilstd_aniso`` / ``ilstd_aniso_std``: ``ilstd_default`` / ``ilstd_default_std`` with
  σu = 0.2, σv = 0.45 (the 4-D anisotropic table); ``ilstd_aniso_quad``: the same at
  γ = 2 + 1 ulp with ``body='quadrature'`` (480 nodes per eval, a symbolic loop over the
  rings); ``ilstd_aniso_textured_gamma``: σu = 0.2, σv = 0.45 with γ from a bitmap of values
  in 1.6–4 (4-D tables at the nodes of a γ stack); ``ilstd_aniso_textured``: σu
  and σv from two bitmaps of values in 0.1–0.6 (other patterns) at γ = 2 + 1 ulp (the
  anisotropic stack); ``ilstd_vcavity_std`` / ``ilstd_aniso_vcavity_std``:
  ``ilstd_default_std`` / ``ilstd_aniso_std`` with V-cavity masking;
* ``ilstd_table48``: a 48³ table; ``ilstd_quad180`` / ``ilstd_bs80`` / ``ilstd_bs320`` /
  ``ilstd_bs480``: ``body='quadrature'`` with 180 / 80 / 320 / 480 nodes per eval
  (480, the default, meets the 0.5 % body accuracy);
* eval throughput: ``bsdf.eval`` on a ``SurfaceInteraction3f`` with 2^22 lanes
  (random wi, wo in the upper hemisphere), ilstd vs roughplastic;
* a ``prb`` forward+backward pass (d mean / d all parameters), ilstd vs roughplastic,
  each pass as in tests/test_render_gradients.py (enable gradients, ``params.update()``,
  render, backward, disable, ``params.update()``); for ilstd also with a small σ step
  before each pass (an optimiser step: the body table is rebuilt with its Jacobian);
  with ``--prb-textured``, the textured-σ scene ``ilstd_textured_std`` instead, with a γ or
  ni step (the σ stack's slices projected onto their stored tables, or built); with
  ``--prb-aniso-textured-gamma`` for ``ilstd_aniso_textured_gamma_narrow`` (γ textured over
  2.2–2.8 with σu = 0.2, σv = 0.45) with a σu or ni step; with
  ``--prb-textured-aniso`` the same for ``ilstd_aniso_textured_narrow`` (σu, σv textured over
  0.2–0.25 and 0.3–0.36: the anisotropic stack's tables projected, or built); with
  ``--prb-textured-both`` for ``ilstd_textured_both`` (σ and γ textured: the σ × γ stack),
  with an ni step only (its one uniform parameter); with ``--prb-textured-gamma`` for
  ``ilstd_textured_gamma`` (γ textured: the γ stack), with a σ or ni step.

Method: every case is loaded and warmed up by one untimed render (it
compiles the kernels), then the cases are timed round-robin, ``--reps`` rounds, with
``dr.sync_thread()`` after ``dr.eval``; we report the median and the min (and every
time).  Parameters are opaque (the plugin makes them so; wi/wo come from arrays), and
seeds differ per run (Mitsuba makes the seed opaque, so no recompiles).

Also printed: the body-term accuracy of the quadrature at each ``body_samples`` against the
independent float64 brute-force quadrature ``tests/bsdf_reference.py`` on a small
grid of directions (median and max relative error of f_b).

Usage::

    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1 \\
        .venv/bin/python benchmarks/bench_bsdf.py [--res 256] [--spp 64] [--reps 5]

The render table's memory column is the growth of the process's resident memory over a
case's load and first render (its tables and kernels).  ``--threads N`` sets Dr.Jit's worker
threads.  ``--quick`` runs a 64×64 / 8 spp smoke version.  The run takes a few minutes at
the default size; it is not part of CI.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))

KD = [0.6, 0.45, 0.3]
#: float32 successor of 2.0 (2 + 2^-22): forces the general STD kernels at (almost) γ = 2.
GAMMA_STD = float(np.nextafter(np.float32(2.0), np.float32(3.0)))


def sigma_texture(n=64, lo=0.1, hi=0.6, seed=3):
    """A bitmap texture of σ (raw, bilinear): smooth random values in [lo, hi] (also γ's
    texture, with other bounds)."""
    import mitsuba as mi
    rng = np.random.default_rng(seed)
    coarse = rng.uniform(lo, hi, (n // 8, n // 8))
    img = np.kron(coarse, np.ones((8, 8)))[..., None].astype(np.float32)
    return {"type": "bitmap", "bitmap": mi.Bitmap(img), "raw": True}


def materials():
    base = {"type": "ilstd", "sigma": 0.3, "gamma": 2.0, "ni": 1.5}
    aniso = {"type": "ilstd", "sigma_u": 0.2, "sigma_v": 0.45, "gamma": 2.0, "ni": 1.5}
    return {
        # σ textured over 0.1–0.6 (the σ stack of body='table'), γ = 2 and γ = 2 + 1 ulp
        "ilstd_textured": {**base, "sigma": sigma_texture(), "kd": {"type": "rgb", "value": KD}},
        "ilstd_textured_std": {**base, "sigma": sigma_texture(), "gamma": GAMMA_STD,
                               "kd": {"type": "rgb", "value": KD}},
        # γ textured over 1.8–4 (the γ stack), σ = 0.3
        "ilstd_textured_gamma": {**base, "gamma": sigma_texture(lo=1.8, hi=4.0), "kd": {"type": "rgb", "value": KD}},
        # σ textured over 0.1–0.6 and γ over 1.6–4 (another pattern): the σ × γ stack
        "ilstd_textured_both": {**base, "sigma": sigma_texture(), "gamma": sigma_texture(lo=1.6, hi=4.0, seed=4),
                                "kd": {"type": "rgb", "value": KD}},
        # anisotropic σu = 0.2, σv = 0.45 (√(σu σv) = 0.3): the 4-D anisotropic table, and the
        # per-eval quadrature; γ = 2 and γ = 2 + 1 ulp
        "ilstd_aniso": {**aniso, "kd": {"type": "rgb", "value": KD}},
        "ilstd_aniso_std": {**aniso, "gamma": GAMMA_STD, "kd": {"type": "rgb", "value": KD}},
        # V-cavity masking, isotropic and anisotropic (its 4-D table has 64 θ nodes)
        "ilstd_vcavity_std": {**base, "gamma": GAMMA_STD, "gaf": "vcavity", "kd": {"type": "rgb", "value": KD}},
        "ilstd_aniso_vcavity_std": {**aniso, "gamma": GAMMA_STD, "gaf": "vcavity",
                                    "kd": {"type": "rgb", "value": KD}},
        # σu, σv textured over 0.1–0.6 (the anisotropic stack), γ = 2 + 1 ulp
        "ilstd_aniso_textured": {**aniso, "sigma_u": sigma_texture(seed=5), "sigma_v": sigma_texture(seed=6),
                                 "gamma": GAMMA_STD, "kd": {"type": "rgb", "value": KD}},
        # narrower textures (σu 0.2–0.25, σv 0.3–0.36: 6 tables) for the PRB steps of the stack
        "ilstd_aniso_textured_narrow": {**aniso, "sigma_u": sigma_texture(lo=0.2, hi=0.25, seed=5),
                                        "sigma_v": sigma_texture(lo=0.3, hi=0.36, seed=6), "gamma": GAMMA_STD,
                                        "kd": {"type": "rgb", "value": KD}},
        "ilstd_aniso_quad": {**aniso, "gamma": GAMMA_STD, "kd": {"type": "rgb", "value": KD},
                             "body": "quadrature"},
        "ilstd_aniso_textured_gamma": {**aniso, "gamma": sigma_texture(lo=1.6, hi=4.0, seed=4),
                                       "kd": {"type": "rgb", "value": KD}},
        # a narrower γ texture (2.2–2.8: 5 nodes) for the PRB steps of that stack
        "ilstd_aniso_textured_gamma_narrow": {**aniso, "gamma": sigma_texture(lo=2.2, hi=2.8, seed=4),
                                              "kd": {"type": "rgb", "value": KD}},
        "roughplastic": {"type": "roughplastic", "distribution": "ggx", "alpha": 0.3, "int_ior": 1.5,
                         "diffuse_reflectance": {"type": "rgb", "value": KD}},
        "ilstd_kd0": {**base, "kd": {"type": "rgb", "value": 0.0}},
        "ilstd_default": {**base, "kd": {"type": "rgb", "value": KD}},            # body='table'
        # γ one float32 ulp above 2: the general STD kernels (continued-fraction Λ, STD
        # visible sampler) instead of the closed-form GGX ones used at γ = 2 exactly
        "ilstd_kd0_std": {**base, "gamma": GAMMA_STD, "kd": {"type": "rgb", "value": 0.0}},
        "ilstd_default_std": {**base, "gamma": GAMMA_STD, "kd": {"type": "rgb", "value": KD}},
        "ilstd_table48": {**base, "kd": {"type": "rgb", "value": KD}, "table_theta": 48, "table_phi": 48},
        "ilstd_quad180": {**base, "kd": {"type": "rgb", "value": KD}, "body": "quadrature", "body_samples": 180},
        "ilstd_bs80": {**base, "kd": {"type": "rgb", "value": KD}, "body": "quadrature", "body_samples": 80},
        "ilstd_bs320": {**base, "kd": {"type": "rgb", "value": KD}, "body": "quadrature", "body_samples": 320},
        "ilstd_bs480": {**base, "kd": {"type": "rgb", "value": KD}, "body": "quadrature", "body_samples": 480},
    }


def _timeit(fn, reps):
    import drjit as dr
    t0 = time.perf_counter()
    fn()
    dr.sync_thread()
    warm = time.perf_counter() - t0
    ts = []
    for i in range(reps):
        t0 = time.perf_counter()
        fn(i + 1)
        dr.sync_thread()
        ts.append(time.perf_counter() - t0)
    return dict(first=warm, median=statistics.median(ts), min=min(ts), all=ts)


def bench_renders(mats, res, spp, reps, max_depth=6):
    """Render every case once untimed (compile), then ``reps`` rounds in which each case is
    timed once, round-robin (a drift of the machine's load hits all cases alike)."""
    import drjit as dr
    import mitsuba as mi
    from benchmarks.scene import make_scene
    out = {}
    scenes = {}
    for name, mat in mats.items():
        rss0 = _rss_mb()
        t0 = time.perf_counter()
        scenes[name] = make_scene(mat, res=res, integrator="path", max_depth=max_depth)
        dr.sync_thread()
        load = time.perf_counter() - t0
        t0 = time.perf_counter()
        img = mi.render(scenes[name], spp=spp, seed=0)
        dr.eval(img)
        dr.sync_thread()
        first = time.perf_counter() - t0
        out[name] = dict(load=load, first=first, all=[], mean=float(dr.mean(img, axis=None).array[0]),
                         memory=_rss_mb() - rss0)
        print(f"#   {name}: load {load:.2f} s, first render {first:.2f} s, "
              f"memory +{out[name]['memory']:.0f} MB", flush=True)
    for i in range(reps):
        for name, scene in scenes.items():
            t0 = time.perf_counter()
            img = mi.render(scene, spp=spp, seed=i + 1)
            dr.eval(img)
            dr.sync_thread()
            out[name]["all"].append(time.perf_counter() - t0)
    for r in out.values():
        r["median"], r["min"] = statistics.median(r["all"]), min(r["all"])
    return out


def bench_eval(bsdf_dict, n, reps):
    import drjit as dr
    import mitsuba as mi
    bsdf = mi.load_dict(bsdf_dict)
    rng = np.random.default_rng(0)

    def hemi(k):
        ct = rng.uniform(0.01, 1, k)
        phi = rng.uniform(0, 2 * math.pi, k)
        st = np.sqrt(1 - ct * ct)
        return [mi.Float(x.astype(np.float32)) for x in (st * np.cos(phi), st * np.sin(phi), ct)]
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.wi = mi.Vector3f(*hemi(n))
    si.n = mi.Vector3f(0, 0, 1)
    si.sh_frame = mi.Frame3f(si.n)
    wo = mi.Vector3f(*hemi(n))
    dr.eval(si, wo)
    ctx = mi.BSDFContext()

    def run(seed=0):
        v = bsdf.eval(ctx, si, wo)
        dr.eval(v)
    r = _timeit(run, reps)
    r["mqps"] = n / r["median"] / 1e6
    return r


def bench_prb(bsdf, keys, res, spp, reps, max_depth=6, step_key=None, step=1e-3):
    """One ``prb`` forward+backward pass: enable the gradients, ``params.update()``, render,
    backward, disable, ``params.update()`` (as tests/test_render_gradients.py does).
    ``step_key``: before each pass, move that parameter by another relative ``step`` (the
    path of an optimiser: ilstd projects its body table onto its stored tables or builds
    one); otherwise the values stay the same and ilstd re-attaches its stored table."""
    import drjit as dr
    import mitsuba as mi
    from benchmarks.scene import make_scene
    scene = make_scene(bsdf, res=res, integrator="prb", max_depth=max_depth)
    params = mi.traverse(scene)
    x0 = float(params[step_key][0]) if step_key else None

    def run(seed=0):
        if step_key:
            params[step_key] = type(params[step_key])(x0 * (1 + step * (seed + 1)))
        for k in keys:
            dr.enable_grad(params[k])
        t0 = time.perf_counter()
        params.update()
        dr.sync_thread()
        run.update.append(time.perf_counter() - t0)
        img = mi.render(scene, params, spp=spp, seed=seed, seed_grad=seed + 100)
        dr.backward(dr.mean(img, axis=None))
        grads = [dr.grad(params[k]) for k in keys]
        dr.eval(*grads)
        for k in keys:
            dr.disable_grad(params[k])
        params.update()
    run.update = []
    r = _timeit(run, reps)
    r["update_first"] = run.update[0]
    r["update_median"] = statistics.median(run.update[1:])
    r["updates"] = run.update
    return r


def body_accuracy(body_samples_list, gaf="smith"):
    """Relative error of f_b vs tests/bsdf_reference.py (float64 brute force) on a small grid."""
    import mitsuba as mi
    sys.path.insert(0, os.path.join(HERE, "..", "tests"))
    import bsdf_reference as ref
    from ilstd import InterfacedLambertian
    from ilstd.distributions import STD
    cases = []
    for sigma in (0.05, 0.2, 0.5, 0.9):
        for gamma in (1.6, 2.0, 8.0):
            for ti, to, po in ((0, 30, 0), (45, 45, 90), (60, 30, 180), (85, 60, 45), (80, 85, 180)):
                cases.append((sigma, gamma, ti, to, po))
    ni, kd = 1.5, 1.0
    refs = []
    for sigma, gamma, ti, to, po in cases:
        i, o = ref.direction(ti, 0.0), ref.direction(to, po)
        refs.append(float(ref.body(i, o, sigma, gamma, ni, kd, gaf)))
    refs = np.array(refs)
    out = {}
    Vec = mi.Vector3f
    ii = np.array([ref.direction(c[2], 0.0) for c in cases]).T
    oo = np.array([ref.direction(c[3], c[4]) for c in cases]).T
    sig = mi.Float(np.array([c[0] for c in cases], np.float32))
    gam = mi.Float(np.array([c[1] for c in cases], np.float32))
    wi = Vec(*[mi.Float(x.astype(np.float32)) for x in ii])
    wo = Vec(*[mi.Float(x.astype(np.float32)) for x in oo])
    for nb in body_samples_list:
        model = InterfacedLambertian(STD(sig, gam, validate=False), mi.Float(ni), mi.Float(kd),
                                     gaf=gaf, body_samples=nb, validate=False)
        val = np.array(model.body(wi, wo), np.float64)
        rel = np.abs(val - refs) / np.abs(refs)
        out[nb] = dict(median=float(np.median(rel)), p95=float(np.quantile(rel, 0.95)),
                       max=float(rel.max()), n=len(cases))
    return out


def _rss_mb():
    """The process's resident memory (MB; 0 where /proc is not available)."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def machine():
    cpu = "?"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} logical CPUs (nproc {os.cpu_count()}), {cpu}, {platform.system()} {platform.release()}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--reps", type=int, default=5, help="timed rounds (after one warm-up per case)")
    ap.add_argument("--eval-log2", type=int, default=22)
    ap.add_argument("--prb-res", type=int, default=128)
    ap.add_argument("--prb-spp", type=int, default=16)
    ap.add_argument("--prb-reps", type=int, default=3)
    ap.add_argument("--prb-step", type=float, default=1e-2,
                    help="relative parameter step before each pass of the stepped PRB cases")
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--cases", default="roughplastic,ilstd_kd0,ilstd_kd0_std,ilstd_default,ilstd_default_std,"
                                       "ilstd_quad180")
    ap.add_argument("--no-accuracy", action="store_true")
    ap.add_argument("--prb-only", action="store_true", help="only the prb forward+backward passes")
    ap.add_argument("--prb-textured", action="store_true",
                    help="prb passes of the textured-σ scene (ilstd_textured_std: d/dγ, ni, Kd), without and "
                         "with a γ or ni step, instead of the uniform ones")
    ap.add_argument("--prb-textured-aniso", action="store_true",
                    help="prb passes of a textured σu, σv (ilstd_aniso_textured_narrow: d/dγ, ni, Kd), without "
                         "and with a γ or ni step, instead of the uniform ones")
    ap.add_argument("--prb-aniso-textured-gamma", action="store_true",
                    help="prb passes of a uniform σu, σv with a textured γ (ilstd_aniso_textured_gamma_narrow: "
                         "d/dσu, σv, ni, Kd), without and with a σu or ni step, instead of the uniform ones")
    ap.add_argument("--prb-textured-both", action="store_true",
                    help="prb passes of a textured σ and γ (ilstd_textured_both: d/dni, Kd), without and with "
                         "an ni step, instead of the uniform ones")
    ap.add_argument("--prb-textured-gamma", action="store_true",
                    help="prb passes of a textured γ (ilstd_textured_gamma: d/dσ, ni, Kd), without and with "
                         "a σ or ni step, instead of the uniform ones")
    ap.add_argument("--no-prb", action="store_true", help="no prb forward+backward passes")
    ap.add_argument("--quick", action="store_true", help="64x64, 8 spp, 2^18 eval queries, 2 reps")
    ap.add_argument("--threads", type=int, default=0, help="Dr.Jit worker threads (0: its default)")
    args = ap.parse_args(argv)
    if args.quick:
        args.res, args.spp, args.reps, args.eval_log2, args.prb_res, args.prb_spp = 64, 8, 2, 18, 32, 8
        args.prb_reps = 2

    import drjit as dr
    import mitsuba as mi
    if args.threads:
        dr.set_thread_count(args.threads)
    mi.set_variant(args.variant)
    import ilstd
    ilstd.register()
    mats = materials()
    cases = args.cases.split(",")
    print(f"# ilstd benchmark: {args.variant}, mitsuba {mi.__version__}, drjit {dr.__version__}")
    print(f"# machine: {machine()}")
    print(f"# command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True,
                             text=True).stdout.strip()
        print(f"# git: {rev}")
    except OSError:
        pass
    print(f"# load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"# render: {args.res}x{args.res}, {args.spp} spp, path max_depth 6; "
          f"1 warm-up + {args.reps} timed rounds (cases round-robin)\n")

    if not args.prb_only:
        rows = bench_renders({name: mats[name] for name in cases}, args.res, args.spp, args.reps)
        ref = rows.get("roughplastic")
        print("\n| case | load (s) | first (s, compile) | median (s) | min (s) | ratio vs roughplastic "
              "(median / min) | mean pixel | memory (MB) |")
        print("|---|---|---|---|---|---|---|---|")
        for name in cases:
            r = rows[name]
            ratio = f"{r['median'] / ref['median']:.2f}x / {r['min'] / ref['min']:.2f}x" if ref else "-"
            print(f"| {name} | {r['load']:.2f} | {r['first']:.2f} | {r['median']:.3f} | {r['min']:.3f} | {ratio} | "
                  f"{r['mean']:.4f} | {r['memory']:.0f} |", flush=True)
        print("# all times (s): " + "; ".join(f"{n}: " + ", ".join(f"{x:.3f}" for x in rows[n]["all"])
                                             for n in cases))

        n = 1 << args.eval_log2
        print(f"\n## eval throughput, 2^{args.eval_log2} queries\n")
        print("| bsdf | first (s) | median (s) | min (s) | Mqueries/s | ratio vs roughplastic |")
        print("|---|---|---|---|---|---|")
        ev = {}
        for name in ("roughplastic", "ilstd_kd0", "ilstd_kd0_std", "ilstd_default", "ilstd_default_std",
                     "ilstd_quad180"):
            r = bench_eval(mats[name], n, args.reps)
            ev[name] = r
            ratio = f"{r['median'] / ev['roughplastic']['median']:.1f}x"
            print(f"| {name} | {r['first']:.2f} | {r['median']:.4f} | {r['min']:.4f} | {r['mqps']:.1f} | {ratio} |",
                  flush=True)

    if not args.no_prb:
        print(f"\n## prb forward+backward, {args.prb_res}x{args.prb_res}, {args.prb_spp} spp, d mean / d all params\n")
        print("| bsdf | first (s) | median (s) | min (s) | ratio (median) | params.update() first / median (s) |")
        print("|---|---|---|---|---|---|")
        pr = {}
        il_keys = ("mat.sigma", "mat.gamma", "mat.ni", "mat.kd.value")
        rp_keys = ("mat.alpha", "mat.diffuse_reflectance.value")
        step = f"{args.prb_step:g} step"
        rows = [("roughplastic", "roughplastic", rp_keys, None),
                (f"roughplastic, α {step} before each pass", "roughplastic", rp_keys, "mat.alpha")]
        if args.prb_textured_both:
            both_keys = ("mat.ni", "mat.kd.value")
            rows += [("ilstd_textured_both", "ilstd_textured_both", both_keys, None),
                     (f"ilstd_textured_both, ni {step} before each pass", "ilstd_textured_both", both_keys,
                      "mat.ni")]
        elif args.prb_textured_gamma:
            gamma_keys = ("mat.sigma", "mat.ni", "mat.kd.value")
            tex = "ilstd_textured_gamma"
            rows += [(tex, tex, gamma_keys, None),
                     (f"{tex}, σ {step} before each pass", tex, gamma_keys, "mat.sigma"),
                     (f"{tex}, ni {step} before each pass", tex, gamma_keys, "mat.ni")]
        elif args.prb_aniso_textured_gamma:
            keys = ("mat.sigma_u", "mat.sigma_v", "mat.ni", "mat.kd.value")
            tex = "ilstd_aniso_textured_gamma_narrow"
            rows += [(tex, tex, keys, None),
                     (f"{tex}, σu {step} before each pass", tex, keys, "mat.sigma_u"),
                     (f"{tex}, ni {step} before each pass", tex, keys, "mat.ni")]
        elif args.prb_textured or args.prb_textured_aniso:
            tex_keys = ("mat.gamma", "mat.ni", "mat.kd.value")
            tex = "ilstd_textured_std" if args.prb_textured else "ilstd_aniso_textured_narrow"
            rows += [(tex, tex, tex_keys, None),
                     (f"{tex}, γ {step} before each pass", tex, tex_keys, "mat.gamma"),
                     (f"{tex}, ni {step} before each pass", tex, tex_keys, "mat.ni")]
        else:
            rows += [("ilstd_default", "ilstd_default", il_keys, None),
                     (f"ilstd_default, σ {step} before each pass", "ilstd_default", il_keys, "mat.sigma"),
                     (f"ilstd_default, γ {step} before each pass", "ilstd_default", il_keys, "mat.gamma"),
                     (f"ilstd_default, ni {step} before each pass", "ilstd_default", il_keys, "mat.ni")]
        for label, name, keys, step_key in rows:
            r = bench_prb(mats[name], keys, args.prb_res, args.prb_spp, args.prb_reps, step_key=step_key,
                          step=args.prb_step)
            pr[label] = r
            print(f"| {label} | {r['first']:.2f} | {r['median']:.3f} | {r['min']:.3f} | "
                  f"{r['median'] / pr['roughplastic']['median']:.2f}x | "
                  f"{r['update_first']:.2f} / {r['update_median']:.3f} |", flush=True)

    if not args.no_accuracy:
        print("\n## body term accuracy vs tests/bsdf_reference.py (ni 1.5, Kd 1, smith; "
              "σ ∈ {0.05, 0.2, 0.5, 0.9}, γ ∈ {1.6, 2, 8}, 5 direction pairs up to 85°)\n")
        print("| body_samples | median rel. err | 95th pct | max |")
        print("|---|---|---|---|")
        acc = body_accuracy([80, 180, 320, 480])
        for nb, a in acc.items():
            print(f"| {nb} | {a['median']:.2e} | {a['p95']:.2e} | {a['max']:.2e} |", flush=True)


if __name__ == "__main__":
    main()
