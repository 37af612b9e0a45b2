"""How cheap can STD's D be?  A lower bound on the cost of its one power ``x^(γ−2)``.

STD's D is GGX's rational kernel plus one power (``ilstd.distributions.STD.eval``).  This
times, in one process and interleaved, on 2^22 cosine-distributed normals (llvm_ad_rgb,
opaque parameters):

- Mitsuba's C++ GGX ``MicrofacetDistribution.eval`` (the reference of the speed goal);
- GGX's D as a plain Dr.Jit kernel with the power done by Dr.Jit's ``exp``/``log``;
- the same with a *cost-only* power: exponent split by bit operations and a Horner
  polynomial of degree 3, 5 or 7 for each of log2 and exp2, with placeholder coefficients
  (the results are not accurate; only the instruction count is that of a fast power).

If even the degree-3 power, which could not be float32-accurate, costs more than 1.5× C++ GGX,
the 1.5× goal for STD eval is out of reach for any float32-accurate power on this backend.

Usage::

    python benchmarks/bench_pow_floor.py [--log2n 22] [--reps 15]
"""
from __future__ import annotations

import argparse
import os
import statistics
import time


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log2n", type=int, default=22)
    ap.add_argument("--reps", type=int, default=15)
    args = ap.parse_args()

    import drjit as dr
    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    Float, Int = mi.Float, mi.Int32

    rng = mi.PCG32(1 << args.log2n)
    m = mi.warp.square_to_cosine_hemisphere(mi.Point2f(rng.next_float32(), rng.next_float32()))
    dr.eval(m)
    alpha, gamma, k = (dr.opaque(Float, v) for v in (0.3, 4.0, 2.0))
    cpp = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, alpha)

    def ggx_parts():
        ct2 = m.z * m.z
        b = ct2 + (m.x * m.x + m.y * m.y) / (alpha * alpha * (gamma - 1))
        return ct2 / b, 1 / (dr.pi * alpha * alpha * b * b)

    def horner(t, degree, c):
        p = Float(0.1)
        for _ in range(degree):
            p = dr.fma(p, t, c)
        return p

    def cost_only_pow(x, y, degree):
        bits = dr.reinterpret_array(Int, x)
        e = Float((bits >> 23) - 127)
        t = dr.reinterpret_array(Float, (bits & 0x7FFFFF) | 0x3F800000) - 1
        z = dr.maximum(y * (e + horner(t, degree, 0.3) * t), -126.0)
        zi = dr.floor(z)
        scale = dr.reinterpret_array(Float, (Int(zi) + 127) << 23)
        return horner(z - zi, degree, 0.7) * scale

    def drjit_pow():
        x, rest = ggx_parts()
        return dr.exp(k * dr.log(x)) * rest

    def fast(degree):
        def f():
            x, rest = ggx_parts()
            return cost_only_pow(x, k, degree) * rest
        return f

    def ggx_only():
        _, rest = ggx_parts()
        return rest

    cases = {"C++ GGX eval": lambda: cpp.eval(m), "GGX kernel (no power)": ggx_only,
             "GGX kernel + Dr.Jit exp/log power": drjit_pow}
    for d in (3, 5, 7):
        cases[f"GGX kernel + cost-only power, degree {d}"] = fast(d)
    times = {c: [] for c in cases}
    for _ in range(args.reps + 3):
        for name, fn in cases.items():
            dr.sync_thread()
            t0 = time.perf_counter()
            dr.eval(fn())
            dr.sync_thread()
            times[name].append(time.perf_counter() - t0)
    base = statistics.median(times["C++ GGX eval"][3:])
    print(f"2^{args.log2n} lanes, llvm_ad_rgb, median of {args.reps} interleaved runs; "
          f"load average {os.getloadavg()[0]:.2f}")
    print("| kernel | ms | ratio to C++ GGX |\n|---|---|---|")
    for name, v in times.items():
        med = statistics.median(v[3:])
        print(f"| {name} | {1e3 * med:.2f} | {med / base:.2f}× |")


if __name__ == "__main__":
    main()
