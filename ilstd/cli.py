"""The ``ilstd`` command line: ``ilstd render``, ``ilstd plot`` and ``ilstd fit``.

    ilstd render --sigma 0.2 --gamma 4 --ni 1.5 --kd 0.6 0.3 0.1 --out preview.png
    ilstd plot   --sigma 0.3 --gamma 2 --theta-i 0 30 60 --out lobes.png
    ilstd fit    cg_sunflower_rgb.bsdf --out-json fit.json --out-png fit.png

Argument errors print one line (``ilstd: error: ...``) and exit with status 2.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse, but an error is one line, not a usage dump."""

    def error(self, message):
        self.exit(2, f"ilstd: error: {message} (see 'ilstd {self.prog.split()[-1]} --help')\n"
                  if " " in self.prog else f"ilstd: error: {message} (see 'ilstd --help')\n")


class _CommandError(Exception):
    """An error in the arguments found after parsing (reported as one line)."""


def _positive(name):
    def conv(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}")
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return v
    return conv


def _material_args(p):
    p.add_argument("--sigma", type=_positive("--sigma"), default=0.3, help="roughness σ > 0 (default 0.3)")
    p.add_argument("--gamma", type=_positive("--gamma"), default=2.0, help="STD shape γ > 1.5 (default 2 = GGX)")
    p.add_argument("--ni", type=_positive("--ni"), default=1.5, help="interface index ≥ 1 (default 1.5)")
    p.add_argument("--kd", type=_positive("--kd"), nargs="+", default=[0.5], metavar="KD",
                   help="substrate albedo in [0, 1]: one value or R G B (default 0.5)")
    p.add_argument("--gaf", choices=("smith", "smith_separable", "vcavity"), default="smith",
                   help="masking-shadowing (default smith, height-correlated)")
    p.add_argument("--body-samples", type=int, default=None, help="body quadrature nodes")


def _check_material(args):
    if args.sigma <= 0:
        raise _CommandError(f"--sigma must be > 0, got {args.sigma:g}")
    if args.gamma <= 1.5:
        raise _CommandError(f"--gamma must be > 1.5, got {args.gamma:g}")
    if args.ni < 1:
        raise _CommandError(f"--ni must be >= 1, got {args.ni:g}")
    if len(args.kd) not in (1, 3):
        raise _CommandError(f"--kd takes 1 or 3 values, got {len(args.kd)}")
    if any(not 0 <= k <= 1 for k in args.kd):
        raise _CommandError(f"--kd values must be in [0, 1], got {args.kd}")
    if args.body_samples is not None and not 1 <= args.body_samples <= 4096:
        raise _CommandError(f"--body-samples must be in [1, 4096], got {args.body_samples}")


def _plugin_dict(args):
    kd = args.kd * 3 if len(args.kd) == 1 else args.kd
    d = {"type": "ilstd", "sigma": args.sigma, "gamma": args.gamma, "ni": args.ni,
         "kd": {"type": "rgb", "value": kd}, "gaf": args.gaf}
    if args.body_samples is not None:
        d["body_samples"] = args.body_samples
    return d


def _set_variant(name):
    import mitsuba as mi
    if name not in mi.variants():
        raise _CommandError(f"unknown variant {name!r}; available: {', '.join(mi.variants())}")
    mi.set_variant(name)
    from . import register
    register()
    return mi


def _out_dir(path):
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)


# ----------------------------------------------------------------- render
def _cmd_render(args):
    _check_material(args)
    if args.spp < 1 or args.resolution < 8:
        raise _CommandError("--spp must be >= 1 and --resolution >= 8")
    ext = os.path.splitext(args.out)[1].lower()
    if ext not in (".png", ".exr"):
        raise _CommandError(f"--out must end in .png or .exr, got {args.out!r}")
    mi = _set_variant(args.variant)
    from .preview import preview_scene
    scene = mi.load_dict(preview_scene(_plugin_dict(args), args.resolution, args.spp))
    img = mi.render(scene, seed=args.seed)
    bmp = mi.Bitmap(img)
    _out_dir(args.out)
    if ext == ".png":
        bmp = bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
    bmp.write(args.out)
    print(args.out)


# ------------------------------------------------------------------- plot
def _inplane_lobes(args, thetas_i, n=361):
    """f_r in the plane of incidence for each θi; returns (θo in degrees, list of RGB arrays).

    Negative θo are on the side of the light (backscattering), positive ones on
    the mirror side.
    """
    import drjit as dr
    import numpy as np
    mi_ = _set_variant(args.variant)
    from .distributions import STD
    from .il import InterfacedLambertian
    theta_o = np.linspace(-89.5, 89.5, n)
    kd = args.kd * 3 if len(args.kd) == 1 else args.kd
    kw = {} if args.body_samples is None else {"body_samples": args.body_samples}
    model = InterfacedLambertian(STD(mi_.Float(args.sigma), mi_.Float(args.gamma)), mi_.Float(args.ni),
                                 mi_.Color3f(*kd), gaf=args.gaf, **kw)
    lobes = []
    to = np.radians(theta_o)
    wo = mi_.Vector3f(np.sin(to), np.zeros_like(to), np.cos(to))
    for ti in thetas_i:
        t = math.radians(ti)
        wi = mi_.Vector3f(-math.sin(t), 0.0, math.cos(t))
        f = model.eval(wi, wo)
        lobes.append(np.stack([np.asarray(dr.ravel(f[c])) for c in range(3)], -1))
    return theta_o, lobes


def _cmd_plot(args):
    _check_material(args)
    if any(not 0 <= t < 90 for t in args.theta_i):
        raise _CommandError(f"--theta-i values must be in [0, 90), got {args.theta_i}")
    if os.path.splitext(args.out)[1].lower() != ".png":
        raise _CommandError(f"--out must end in .png, got {args.out!r}")
    from ._optional import require
    matplotlib = require("matplotlib", "matplotlib>=3.7", "ilstd plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    theta_o, lobes = _inplane_lobes(args, args.theta_i)
    if args.polar:
        fig, ax = plt.subplots(subplot_kw={"projection": "polar"}, figsize=(6, 4))
        ax.set_thetamin(-90)
        ax.set_thetamax(90)
        ax.set_theta_zero_location("N")
        ax.set_theta_direction(-1)
        for ti, lobe in zip(args.theta_i, lobes):
            ax.plot(np.radians(theta_o), lobe.mean(-1) * np.cos(np.radians(theta_o)), label=f"θi = {ti:g}°")
        ax.set_title("f·cos θo (mean of RGB), plane of incidence")
    else:
        fig, ax = plt.subplots(figsize=(6, 4))
        for ti, lobe in zip(args.theta_i, lobes):
            ax.plot(theta_o, lobe.mean(-1), label=f"θi = {ti:g}°")
        ax.set_yscale("log" if args.log else "linear")
        ax.set_xlabel("θo in the plane of incidence (°; > 0: mirror side)")
        ax.set_ylabel("f_r (1/sr), mean of RGB")
    ax.legend(fontsize=8)
    fig.suptitle(f"σ={args.sigma:g}, γ={args.gamma:g}, ni={args.ni:g}, kd={args.kd}, {args.gaf}", fontsize=9)
    fig.tight_layout()
    _out_dir(args.out)
    fig.savefig(args.out, dpi=120)
    plt.close(fig)
    print(args.out)


# -------------------------------------------------------------------- fit
def _cmd_fit(args):
    if not os.path.isfile(args.file):
        raise _CommandError(f"no such file: {args.file}")
    if args.fix_gamma is not None and args.fix_gamma <= 1.5:
        raise _CommandError(f"--fix-gamma/--gamma must be > 1.5, got {args.fix_gamma:g}")
    if args.max_steps is not None and args.max_steps < 1:
        raise _CommandError(f"--max-steps must be >= 1, got {args.max_steps}")
    if args.ni_max is not None and not args.ni_max > 1:
        raise _CommandError(f"--ni-max must be > 1, got {args.ni_max:g}")
    from ._optional import require
    tqdm = require("tqdm", "tqdm>=4.60", "ilstd fit").tqdm
    if args.out_png:
        require("matplotlib", "matplotlib>=3.7", "ilstd fit --out-png")
    with tqdm(total=3, desc="ilstd fit", unit="stage", file=sys.stderr) as bar:
        bar.set_postfix_str("reading")
        from .data import load_rgl
        try:
            data = load_rgl(args.file)
        except ValueError as e:
            raise _CommandError(f"{args.file}: {e}")
        bar.update(1)
        bar.set_postfix_str(f"fitting {len(data)} samples")
        _set_variant(args.variant)
        from .fit import fit_brdf
        fixed = {"gamma": args.fix_gamma} if args.fix_gamma is not None else None
        res = fit_brdf(data.wi, data.wo, data.f, fixed=fixed, solver=args.solver, loss=args.loss,
                       max_steps=args.max_steps, ni_max=args.ni_max)
        bar.update(1)
        bar.set_postfix_str("writing")
        summary = {"file": os.path.abspath(args.file), "samples": len(data), "params": res.params,
                   "loss": float(res.loss), "loss_per_channel": [float(x) for x in res.loss_per_channel],
                   "steps": int(res.steps), "status": str(res.message), "solver": args.solver,
                   "loss_kind": args.loss, "fixed": fixed or {}, "ni_max": args.ni_max}
        _out_dir(args.out_json)
        with open(args.out_json, "w") as fh:
            json.dump(summary, fh, indent=2, default=float)
        if args.out_png:
            _plot_fit_slices(data, res, args.out_png)
        bar.update(1)
    p = res.params
    print(f"fit of {os.path.basename(args.file)} ({len(data)} samples, {args.solver}, {res.steps} steps, "
          f"{res.message}):")
    print(f"  sigma = {p['sigma']:.4g}   gamma = {p['gamma']:.4g}   ni = {p['ni']:.4g}   "
          f"kd = ({', '.join(f'{k:.4g}' for k in p['kd'])})   loss = {res.loss:.4g}")
    print(args.out_json)
    if args.out_png:
        print(args.out_png)


def _plot_fit_slices(data, res, out):
    """Measured against fitted f_r in the plane of incidence, one panel per θi slice."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from .fit import eval_brdf
    p = res.params
    f_fit = np.asarray(eval_brdf(data.wi, data.wo, p['sigma'], p['gamma'], p['ni'], p['kd']))
    slices = np.unique(data.slice_index)
    fig, axes = plt.subplots(1, len(slices), figsize=(3 * len(slices), 3), squeeze=False)
    for ax, j in zip(axes[0], slices):
        sel = data.slice_index == j
        wo = data.wo[sel]
        inplane = np.abs(wo[:, 1]) < 0.08
        th = np.degrees(np.arctan2(wo[inplane, 0], wo[inplane, 2]))
        order = np.argsort(th)
        for c, col in enumerate(("r", "g", "b")):
            ax.plot(th[order], data.f[sel][inplane][order, c], col + ".", ms=3)
            ax.plot(th[order], f_fit[sel][inplane][order, c], col + "-", lw=1)
        ax.set_yscale("log")
        ax.set_title(f"θi = {np.degrees(data.theta_i[sel][0]):.0f}°", fontsize=9)
        ax.set_xlabel("θo (°)")
    axes[0][0].set_ylabel("f_r: measured (dots), fitted (lines)")
    fig.tight_layout()
    _out_dir(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    """The ``argparse`` parser of the ``ilstd`` command (subcommands render, plot, fit)."""
    ap = _Parser(prog="ilstd", description="Interfaced Lambertian microfacets with the STD: "
                 "render a preview, plot lobes, fit measured data.")
    sub = ap.add_subparsers(dest="command", parser_class=_Parser, metavar="{render,plot,fit}")
    r = sub.add_parser("render", help="render a material preview (sphere on a floor) to PNG or EXR")
    _material_args(r)
    r.add_argument("--spp", type=int, default=64)
    r.add_argument("--resolution", type=int, default=128)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--variant", default="llvm_ad_rgb")
    r.add_argument("--out", default="ilstd_preview.png", help="output .png or .exr")
    r.set_defaults(func=_cmd_render)
    p = sub.add_parser("plot", help="plot in-plane BRDF lobes to PNG")
    _material_args(p)
    p.add_argument("--theta-i", type=float, nargs="+", default=[0.0, 30.0, 60.0, 75.0])
    p.add_argument("--polar", action="store_true", help="polar plot of f·cos θo")
    p.add_argument("--log", action="store_true", help="logarithmic f_r axis")
    p.add_argument("--variant", default="llvm_ad_rgb")
    p.add_argument("--out", default="ilstd_lobes.png")
    p.set_defaults(func=_cmd_plot)
    f = sub.add_parser("fit", help="fit σ, γ, ni, Kd to a measured RGL .bsdf file")
    f.add_argument("file", help="an RGL tensor_file .bsdf (isotropic, RGB)")
    f.add_argument("--fix-gamma", "--gamma", dest="fix_gamma", type=float, default=None,
                   help="hold γ fixed (2 = GGX, 100 ≈ Beckmann)")
    f.add_argument("--solver", choices=("lm", "dogleg", "bfgs", "adam"), default="lm",
                   help="optimistix LM (default), Dogleg, BFGS, or mi.ad.Adam")
    f.add_argument("--loss", choices=("log_cos", "l2"), default="log_cos")
    f.add_argument("--max-steps", type=int, default=None,
                   help="solver step limit (default 200; Adam 1500)")
    f.add_argument("--ni-max", type=float, default=None,
                   help="upper bound of ni (e.g. 1.8 for paper, whose data cannot identify ni)")
    f.add_argument("--variant", default="llvm_ad_rgb")
    f.add_argument("--out-json", default="ilstd_fit.json")
    f.add_argument("--out-png", default="ilstd_fit.png")
    f.set_defaults(func=_cmd_fit)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ilstd`` console script; returns the exit status."""
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.command is None:
        ap.print_help()
        return 2
    try:
        args.func(args)
    except _CommandError as e:
        print(f"ilstd: error: {e}", file=sys.stderr)
        return 2
    except (ValueError, RuntimeError, OSError) as e:
        msg = str(e).strip().splitlines()
        print(f"ilstd: error: {msg[-1] if msg else type(e).__name__}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
