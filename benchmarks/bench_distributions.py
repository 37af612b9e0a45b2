"""Throughput of ilstd's distribution kernels against Mitsuba's C++ ``MicrofacetDistribution``.

On 2^22 random directions (by default) in one Mitsuba variant (``llvm_ad_rgb`` by
default), this times

- ``eval``  D(m),
- ``smith_g1``  G1(wi, m) (and ilstd's ``smith_lambda``, against C++ ``smith_g1``,
  whose cost is that of Λ),
- ``pdf``  the visible-normal density,
- ``sample``  with ``visible=True`` and ``visible=False``,

for Mitsuba's C++ GGX, ilstd's GGX and ilstd's STD (γ = 4), all in the same process.
The parameters are opaque (``dr.opaque``), so every repetition reuses the compiled
kernel.  Each case runs ``--reps`` + 1 times; the first (tracing + compilation) is
dropped, and the median of the rest is reported, both as wall time (Python tracing
+ kernel launch + execution, measured around ``dr.eval`` + ``dr.sync_thread``) and as
the kernel execution time reported by Dr.Jit's kernel history.

Usage::

    python benchmarks/bench_distributions.py [--log2n 22] [--reps 9] [--variant llvm_ad_rgb]
                                             [--write benchmarks/RESULTS.md]
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import subprocess
import sys
import time


def _cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _git_commit():
    try:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        out = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True).stdout.strip()
        return out + (" (+ uncommitted changes)" if dirty else "")
    except Exception:
        return "unknown"


def _gpu_name():
    try:
        return subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"],
                              capture_output=True, text=True, check=True).stdout.strip()
    except Exception:
        return None


def _measure(fn):
    """Wall time, summed kernel execution time (ms) and IR operation count of one
    evaluation of ``fn``."""
    import drjit as dr

    dr.kernel_history()                                  # clear
    dr.sync_thread()
    t0 = time.perf_counter()
    out = fn()
    dr.eval(out)
    dr.sync_thread()
    wall = (time.perf_counter() - t0) * 1e3
    hist = dr.kernel_history()
    kern = sum(k.get("execution_time", 0.0) for k in hist)
    ops = sum(k.get("operation_count", 0) for k in hist)
    return wall, kern, ops


def time_cases(impls, reps):
    """Median wall and kernel times (ms) per implementation.

    Every implementation first runs once (tracing + compilation; discarded), then
    the repetitions are interleaved (C++, GGX, STD, C++, ...) so that a change of
    machine load affects all of them alike.
    """
    for fn in impls.values():
        _measure(fn)
    samples = {name: [] for name in impls}
    for _ in range(reps):
        for name, fn in impls.items():
            samples[name].append(_measure(fn))
    return {name: (statistics.median(w for w, _, _ in v), statistics.median(k for _, k, _ in v),
                   v[-1][2]) for name, v in samples.items()}


def build_inputs(mi, dr, n, seed=0):
    """Random upper-hemisphere directions wi, m and uniform 2-D samples (evaluated)."""
    rng = mi.PCG32(size=n, initstate=seed)
    u = mi.Point2f(rng.next_float32(), rng.next_float32())
    wi = mi.warp.square_to_uniform_hemisphere(mi.Point2f(rng.next_float32(), rng.next_float32()))
    m = mi.warp.square_to_cosine_hemisphere(mi.Point2f(rng.next_float32(), rng.next_float32()))
    # a normal that faces wi, so that G1 is not trivially zero
    m_vis = dr.normalize(wi + mi.Vector3f(0, 0, 1))
    dr.eval(u, wi, m, m_vis)
    dr.sync_thread()
    return wi, m, m_vis, u


def run(log2n=22, reps=9, variant="llvm_ad_rgb", sigma=0.3, gamma=4.0, only=None):
    import drjit as dr
    import mitsuba as mi

    mi.set_variant(variant)
    from ilstd.distributions import GGX, STD

    load_before = os.getloadavg()[0]
    n = 1 << log2n
    wi, m, m_vis, u = build_inputs(mi, dr, n)
    alpha = dr.opaque(mi.Float, sigma)
    g = dr.opaque(mi.Float, gamma)
    cpp_vis = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, alpha, True)
    cpp_all = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, alpha, False)
    ggx = GGX(alpha)
    std = STD(alpha, g)
    std.prepare_sampling()            # the sampling tables of its γ, built once (~0.2 s)
    k_pow = dr.opaque(mi.Float, gamma - 2)

    def floor_ggx():
        # GGX D(m) as a plain Dr.Jit kernel (what the C++ kernel does)
        b = m.z * m.z + (m.x * m.x + m.y * m.y) / (alpha * alpha)
        return 1 / (dr.pi * alpha * alpha * b * b)

    def floor_pow():
        # the same plus the one power x^(γ−2) that STD's D needs, with Dr.Jit's exp/log
        b = m.z * m.z + (m.x * m.x + m.y * m.y) / (alpha * alpha * (g - 1))
        x = m.z * m.z / b
        return dr.exp(k_pow * dr.log(x)) / (dr.pi * alpha * alpha * b * b)

    cases = {
        "eval": {
            "cpp": lambda: cpp_vis.eval(m),
            "ggx": lambda: ggx.eval(m),
            "std": lambda: std.eval(m),
        },
        "eval floor (GGX kernel / + one pow)": {
            "cpp": lambda: cpp_vis.eval(m),
            "ggx": floor_ggx,
            "std": floor_pow,
        },
        "smith_g1": {
            "cpp": lambda: cpp_vis.smith_g1(wi, m_vis),
            "ggx": lambda: ggx.smith_g1(wi, m_vis),
            "std": lambda: std.smith_g1(wi, m_vis),
        },
        "smith_lambda (C++: smith_g1)": {
            "cpp": lambda: cpp_vis.smith_g1(wi, m_vis),
            "ggx": lambda: ggx.smith_lambda(wi),
            "std": lambda: std.smith_lambda(wi),
        },
        "pdf (visible)": {
            "cpp": lambda: cpp_vis.pdf(wi, m_vis),
            "ggx": lambda: ggx.pdf(wi, m_vis, visible=True),
            "std": lambda: std.pdf(wi, m_vis, visible=True),
        },
        "sample (visible)": {
            "cpp": lambda: cpp_vis.sample(wi, u),
            "ggx": lambda: ggx.sample(wi, u, visible=True),
            "std": lambda: std.sample(wi, u, visible=True),
        },
        "sample (not visible)": {
            "cpp": lambda: cpp_all.sample(wi, u),
            "ggx": lambda: ggx.sample(wi, u, visible=False),
            "std": lambda: std.sample(wi, u, visible=False),
        },
    }

    if only:
        # --only: the operations whose name starts with one of the given prefixes
        cases = {op: impls for op, impls in cases.items() if any(op.startswith(o) for o in only)}
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    results = {}
    for op, impls in cases.items():
        results[op] = time_cases(impls, reps)
        for name, (w, k, _) in results[op].items():
            print(f"{op:30s} {name:4s} wall {w:9.2f} ms  kernel {k:9.2f} ms  "
                  f"{n / (w * 1e3):8.1f} M/s", file=sys.stderr, flush=True)
    dr.set_flag(dr.JitFlag.KernelHistory, False)

    meta = {
        "n": n, "log2n": log2n, "reps": reps, "variant": variant, "sigma": sigma, "gamma": gamma,
        "drjit": dr.__version__, "mitsuba": mi.__version__,
        "llvm": ".".join(map(str, dr.detail.llvm_version())) if variant.startswith("llvm") else None,
        "nproc": os.cpu_count(), "load": os.getloadavg(), "cpu": _cpu_model(), "gpu": _gpu_name() if "cuda" in variant else None,
        "load_before": load_before, "python": platform.python_version(), "commit": _git_commit(),
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }
    return meta, results


def table(meta, results):
    """The results as a Markdown table (times in ms, ratios ilstd / C++)."""
    n = meta["n"]
    lines = [
        f"| operation ({meta['variant']}, 2^{meta['log2n']} lanes) | C++ GGX ms (M/s) "
        f"| ilstd GGX ms | ratio | ilstd STD γ={meta['gamma']:g} ms | ratio "
        f"| kernel-only ratio GGX / STD | IR ops C++ / GGX / STD |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for op, r in results.items():
        (cw, ck, co), (gw, gk, go), (sw, sk, so) = r["cpp"], r["ggx"], r["std"]
        lines.append(
            f"| {op} | {cw:.1f} ({n / (cw * 1e3):.0f}) | {gw:.1f} | {gw / cw:.2f}× "
            f"| {sw:.1f} | **{sw / cw:.2f}×** | {gk / ck:.2f}× / {sk / ck:.2f}× | {co} / {go} / {so} |")
    return "\n".join(lines)


def machine_line(meta):
    s = (f"{meta['nproc']} cores, {meta['cpu']}; Python {meta['python']}, Dr.Jit {meta['drjit']}, "
         f"Mitsuba {meta['mitsuba']}")
    if meta.get("llvm"):
        s += f", LLVM {meta['llvm']}"
    if "load_before" in meta:
        s += f"; 1-min load average {meta['load_before']:.2f} before, {meta['load'][0]:.2f} after"
    if meta.get("gpu"):
        s += f"; GPU {meta['gpu']}"
    return s


#: The heading of this benchmark's section in benchmarks/RESULTS.md.
SECTION = "## Distribution kernels"
#: The title of benchmarks/RESULTS.md, written when the file does not exist yet.
RESULTS_TITLE = "# Benchmark results"


def section(meta, results, command):
    """This run's section of benchmarks/RESULTS.md, from its heading to a final newline."""
    return f"""{SECTION}

Throughput of ilstd's kernels against Mitsuba's C++ `MicrofacetDistribution(GGX)`, in the
same process (`benchmarks/bench_distributions.py`, what `make bench` runs). Wall times include
Python tracing and the kernel launch; the "kernel-only" column compares Dr.Jit's kernel
execution times. Medians of {meta['reps']} interleaved runs after a discarded first (compiling) run;
parameters are opaque, σ = α = {meta['sigma']:g}. Ratios are ilstd / C++ (lower is better; < 1 is faster
than C++).

- command: `{command}`
- machine: {machine_line(meta)}
- commit: {meta['commit']}, {meta['date']}

{table(meta, results)}

The row "eval floor" is what is physically achievable for STD's D with Dr.Jit's
transcendentals: its "ilstd GGX" column is GGX's D written as a plain Dr.Jit kernel, its
"ilstd STD" column the same kernel plus the one power x^(γ−2) (`dr.exp(k * dr.log(x))`)
that STD's D needs and GGX's does not. STD visible sampling takes its first slope from a
table of the distribution's γ (`STD.prepare_sampling`, called before timing).

The last column is the number of operations in the traced kernels (Dr.Jit's kernel
history), a load-independent measure of the work; it includes the operations on the
width-1 parameters, which LLVM computes once per kernel rather than per lane.

Inputs: `wi` uniform on the upper hemisphere, `m` cosine-distributed (eval), the half-vector
`normalize(wi + n)` (G1, pdf), `sample2` uniform, all from `mi.PCG32`. The C++ `smith_g1`
is listed against ilstd's `smith_lambda` because C++ has no separate Λ; G1 costs Λ plus a
division.
"""


def write_results(path, meta, results, command):
    """Replace this benchmark's section of ``path`` (benchmarks/RESULTS.md) by this run's.

    The other sections (other benchmarks) are kept as they are; the section is inserted after
    the title when the file has none yet."""
    text = section(meta, results, command)
    old = ""
    if os.path.exists(path):
        with open(path, encoding="utf-8") as f:
            old = f.read()
    if not old.strip():
        old = RESULTS_TITLE + "\n"
    i = old.find(SECTION + "\n")
    if i >= 0:
        j = old.find("\n## ", i + len(SECTION))
        new = old[:i] + text + (old[j:] if j >= 0 else "")
    else:
        k = old.find("\n## ")
        head, tail = (old, "") if k < 0 else (old[:k + 1], old[k:])
        new = head.rstrip("\n") + "\n\n" + text + tail
    with open(path, "w", encoding="utf-8") as f:
        f.write(new)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--log2n", type=int, default=22)
    p.add_argument("--reps", type=int, default=9)
    p.add_argument("--variant", default="llvm_ad_rgb")
    p.add_argument("--sigma", type=float, default=0.3)
    p.add_argument("--gamma", type=float, default=4.0)
    p.add_argument("--write", metavar="PATH",
                   help="replace the section 'Distribution kernels' of PATH (benchmarks/RESULTS.md) "
                        "by this run's")
    p.add_argument("--only", metavar="OPS",
                   help="comma-separated prefixes of the operations to time, e.g. "
                        "'smith_lambda,smith_g1' (default: all)")
    args = p.parse_args(argv)
    only = [o.strip() for o in args.only.split(",")] if args.only else None
    meta, results = run(args.log2n, args.reps, args.variant, args.sigma, args.gamma, only)
    print(machine_line(meta))
    print(table(meta, results))
    if args.write:
        cmd = "python benchmarks/bench_distributions.py " + " ".join(argv if argv is not None
                                                                    else sys.argv[1:])
        write_results(args.write, meta, results, cmd.strip())
        print(f"wrote {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
