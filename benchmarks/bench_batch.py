"""Batch fit of the three measured RGL materials: ``--workers 1`` against ``--workers 2``.

Runs the command line ``ilstd fit FILE FILE FILE --out DIR --workers N`` in a fresh process for
each N (alternating, ``--reps`` times), with the same options, and reports the wall times and
their ratio. With ``--workers 1`` the three files are fitted one after the other in the CLI's
process (Dr.Jit at its default thread count); with ``--workers 2`` on a Dask ``LocalCluster``
of two single-threaded processes (Dr.Jit at one thread each), so both use the machine's cores.

    python benchmarks/bench_batch.py [--data ../shared/data/rgl] [--reps 1] [--max-samples 2000]
        [--write benchmarks/RESULTS.md]
"""
from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
MATERIALS = ("cg_sunflower_rgb", "colodur_napoli_4f_rgb", "paper_white_rgb")
SECTION = "## Batch fits (benchmarks/bench_batch.py)"


def run_once(files, workers, options):
    """Wall time (s) of one ``ilstd fit`` process and its exit status."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "ilstd.cli", "fit", *files, "--out", out,
               "--workers", str(workers), *options]
        t = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"workers={workers}: exit {proc.returncode}: {proc.stderr[-500:]}")
    return wall


def _cpu():
    try:
        with open("/proc/cpuinfo") as fh:
            m = re.search(r"model name\s*:\s*(.+)", fh.read())
        return m.group(1).strip() if m else platform.processor()
    except OSError:
        return platform.processor()


def _commit():
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          cwd=ROOT).stdout.strip()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.path.join(ROOT, "..", "shared", "data", "rgl"))
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--max-samples", type=int, default=2000)
    ap.add_argument("--max-steps", type=int, default=60)
    ap.add_argument("--write", default=None, help="replace this benchmark's section of RESULTS.md")
    args = ap.parse_args(argv)
    files = [os.path.join(args.data, f"{m}.bsdf") for m in MATERIALS]
    options = ["--max-samples", str(args.max_samples), "--max-steps", str(args.max_steps)]
    load0 = os.getloadavg()[0]
    times = {1: [], 2: []}
    for _ in range(args.reps):
        for w in (1, 2):
            times[w].append(run_once(files, w, options))
            print(f"workers={w}: {times[w][-1]:.1f} s", flush=True)
    load1 = os.getloadavg()[0]
    t1, t2 = min(times[1]), min(times[2])
    argv_text = " ".join(a for a in (argv if argv is not None else sys.argv[1:]) if a)
    lines = [
        SECTION, "",
        "Wall time of `ilstd fit` on the three RGL materials (`cg_sunflower_rgb`,",
        "`colodur_napoli_4f_rgb`, `paper_white_rgb`): four fits per file (γ free from two starts,",
        "GGX, Beckmann), the figures and three 128² renders at 16 spp (the measured material",
        "with two seeds, the fit), each process started",
        "fresh (imports and JIT compilation included). `--workers 1` fits the files one after",
        "the other in one process (Dr.Jit at its default thread count); `--workers 2` runs them",
        "on a Dask LocalCluster of two single-threaded processes. Best of the repetitions.",
        "",
        f"- command: `python benchmarks/bench_batch.py{(' ' + argv_text) if argv_text else ''}`",
        f"- per-process options: `{' '.join(options)}`",
        f"- machine: {os.cpu_count()} cores, {_cpu()}; Python {platform.python_version()}; "
        f"1-min load average {load0:.2f} before, {load1:.2f} after (other jobs running)",
        f"- commit: {_commit()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
        "",
        "| workers | wall time (s) | runs |",
        "|---|---|---|",
        f"| 1 | {t1:.1f} | {', '.join(f'{t:.1f}' for t in times[1])} |",
        f"| 2 | {t2:.1f} | {', '.join(f'{t:.1f}' for t in times[2])} |",
        "",
        f"Ratio workers 2 / workers 1: **{t2 / t1:.2f}** (speed-up {t1 / t2:.2f}×).",
        "",
        "Little is gained on two shared cores: with `--workers 1` Dr.Jit already runs on both "
        "cores, each Dask worker compiles its own kernels (Dr.Jit and JAX) where the serial run "
        "compiles once for all files, and three files split 2 + 1 over two workers.",
        "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write:
        with open(args.write, encoding="utf-8") as fh:
            old = fh.read()
        start = old.find(SECTION)
        if start < 0:
            new = old.rstrip("\n") + "\n\n" + text
        else:
            nxt = old.find("\n## ", start + len(SECTION))
            new = old[:start] + text + ("" if nxt < 0 else old[nxt + 1:])
        with open(args.write, "w", encoding="utf-8") as fh:
            fh.write(new)


if __name__ == "__main__":
    main()
