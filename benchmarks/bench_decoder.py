"""Split versus plain IM-NET decoding: seconds per call and the speed-up.

The IM-NET decoder of :class:`coalesce_lite.nn.joint.IMNetDecoder` re-concatenates
``[h, p, z]`` before every hidden layer. ``decode`` splits each such layer into a
per-shape term ``W^z z + b`` (computed once) and per-query terms ``W^p p + W^h h``;
``decode_plain`` concatenates for every query. This script times both, without
autograd, for a chair code (4 parts x 256 = 1024 numbers), the lite and paper
decoder widths and two query counts: 32768 (the largest training stage) and
128^3 / 8 = 262144 (an eighth of a 128^3 grid, about what coarse-to-fine joint
extraction evaluates). Both are fed the queries in slices of ``--chunk`` (the
plain form would need 2 GB for one 262144-query concatenation at paper widths).
Each time is the best of ``--repeat`` runs (the machine is shared; the minimum is
the least disturbed), after one warm-up call.

Run from the repository root, with the virtual environment active::

    python benchmarks/bench_decoder.py                       # about 3 min here, 1 thread
    python benchmarks/bench_decoder.py --threads 2 --repeat 2
    python benchmarks/bench_decoder.py --queries 32768 --configs lite --widths 512-256-128

Prints a Markdown table.
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import torch

from coalesce_lite.nn.joint import CONFIGS, IMNetDecoder


def best_time(fn, repeat: int) -> float:
    fn()                                     # warm-up (allocator, kernels)
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def plain_in_slices(decoder, z, queries, chunk):
    return torch.cat([decoder.decode_plain(z, queries[:, s:s + chunk])
                      for s in range(0, queries.shape[1], chunk)], dim=1)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", nargs="+", default=["lite", "paper"], choices=sorted(CONFIGS))
    parser.add_argument("--queries", nargs="+", type=int, default=[32768, 128 ** 3 // 8])
    parser.add_argument("--code-dim", type=int, default=1024, help="4 chair parts x 256 (mugs: 512)")
    parser.add_argument("--widths", nargs="*", default=[],
                        help="extra hidden widths to time, e.g. 512-256-128 (a final 1 is added)")
    parser.add_argument("--chunk", type=int, default=4096, help="queries per decoder call")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    load = os.getloadavg()[0]
    print(f"torch {torch.__version__}, {args.threads} thread(s), {platform.processor() or platform.machine()}, "
          f"code {args.code_dim}, chunk {args.chunk}, best of {args.repeat}; load average {load:.2f}\n")
    print("| config | decoder widths | queries | plain s | split s | speed-up | max difference |")
    print("|---|---|---:|---:|---:|---:|---:|")
    with torch.no_grad():
        rows = [(c, CONFIGS[c].decoder) for c in args.configs]
        rows += [("custom", tuple(int(w) for w in text.split("-"))) for text in args.widths]
        for config, widths in rows:
            decoder = IMNetDecoder(args.code_dim, widths)
            z = torch.randn(1, args.code_dim) * 0.1
            for n in args.queries:
                queries = torch.rand(1, n, 3) - 0.5
                split = decoder.decode(z, queries, chunk=args.chunk)
                plain = plain_in_slices(decoder, z, queries, args.chunk)
                diff = (split - plain).abs().max().item()
                t_plain = best_time(lambda: plain_in_slices(decoder, z, queries, args.chunk), args.repeat)
                t_split = best_time(lambda: decoder.decode(z, queries, chunk=args.chunk), args.repeat)
                print(f"| {config} | {'-'.join(map(str, widths))}-1 | {n} | {t_plain:.3f} | {t_split:.3f} | "
                      f"{t_plain / t_split:.1f}x | {diff:.1e} |", flush=True)
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
