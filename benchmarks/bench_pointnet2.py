"""How fast are the PointNet++ pieces on this CPU? FPS, ball query, encoder forward/backward.

    python benchmarks/bench_pointnet2.py                 # batch 4 (one chair's parts), 1 thread
    python benchmarks/bench_pointnet2.py --threads 2 --batch 8

For each configuration ("lite", "paper") and encoder (A, B on 2048 points,
C on 512, as the networks use them) a Markdown table row gives the median
milliseconds over ``--repeats`` runs of:

- fps: farthest point sampling of the first layer (N -> n_centers);
- ball query: the first layer's neighbourhoods (n_centers balls, k neighbours);
- forward: the whole encoder, no gradient;
- fwd+bwd: forward, then backward of the sum of the output into every weight.

A last line adds up what the joint synthesis network needs per chair (four
parts: B on 2048 points + C on 512) and what that means for an epoch budget.
The load average before and after says how busy the (shared) machine was.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from coalesce_lite.nn.pointnet2 import ENCODER_SPECS, ball_query, farthest_point_sample, group_points, make_encoder

POINTS = {"A": 2048, "B": 2048, "C": 512}


def median_ms(fn, repeats: int) -> float:
    fn()                                            # warm-up (allocator, first-call costs)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def bench(config: str, kind: str, batch: int, repeats: int) -> dict:
    n = POINTS[kind]
    g = torch.Generator().manual_seed(0)
    xyz = torch.rand(batch, n, 3, generator=g) - 0.5
    normals = torch.nn.functional.normalize(torch.randn(batch, n, 3, generator=g), dim=-1)
    first = ENCODER_SPECS[config][kind][0]
    centers = group_points(xyz, farthest_point_sample(xyz, first.n_centers))
    encoder = make_encoder(kind, config, seed=0)

    def forward():
        with torch.no_grad():
            encoder(xyz, normals)

    def forward_backward():
        encoder.zero_grad()
        encoder(xyz, normals).sum().backward()

    return {
        "fps": median_ms(lambda: farthest_point_sample(xyz, first.n_centers), repeats),
        "ball": median_ms(lambda: ball_query(xyz, centers, first.radius, first.k), repeats),
        "forward": median_ms(forward, repeats),
        "fwd+bwd": median_ms(forward_backward, repeats),
        "params": sum(p.numel() for p in encoder.parameters()),
        "n": n,
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=["lite", "paper"], choices=sorted(ENCODER_SPECS))
    parser.add_argument("--batch", type=int, default=4, help="clouds per batch (default 4: a chair's parts)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--shapes", type=int, default=300, help="for the epoch estimate")
    parser.add_argument("--epochs", type=int, default=100, help="for the epoch estimate")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    load0 = os.getloadavg()[0]

    print(f"batch {args.batch}, {args.threads} thread(s), median of {args.repeats} runs, milliseconds\n")
    print("| config | encoder | points | params | fps | ball query | forward | fwd+bwd |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    rows = {}
    for config in args.configs:
        for kind in "ABC":
            r = rows[config, kind] = bench(config, kind, args.batch, args.repeats)
            print(f"| {config} | {kind} | {r['n']} | {r['params']} | {r['fps']:.1f} | {r['ball']:.1f} "
                  f"| {r['forward']:.1f} | {r['fwd+bwd']:.1f} |", flush=True)
    print()
    for config in args.configs:
        per_shape = (rows[config, "B"]["fwd+bwd"] + rows[config, "C"]["fwd+bwd"]) / 1000
        hours = per_shape * args.shapes * args.epochs / 3600
        print(f"{config}: joint encoders (B + C) fwd+bwd per batch {per_shape * 1000:.0f} ms; "
              f"{args.shapes} batches x {args.epochs} epochs = {hours:.2f} h of encoder time")
    print(f"\nload average {load0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
