"""Coarse-to-fine against dense joint extraction: decoder evaluations, seconds, and the surfaces' distance.

For held-out test shapes (generator seeds with ``seed % 5 == 4``) of each
category, the shipped joint network's occupancy is sampled on the same grid
(``--resolution``, default 128^3 cells) inside the same joint region
(:func:`coalesce_lite.extraction.joint_region`, radius 0.1) twice:

- **dense**: every node of the region (``evaluate_field(..., coarse=1)``);
- **coarse to fine**: the library's default (coarse step 4, band 0.1, no dilation).

Both grids go through the same marching cubes. The table gives the decoder
evaluations of each (and of the whole grid, (R+1)^3, for scale), the ratio
dense / coarse-to-fine, the seconds of each evaluation (region building
excluded, it is shared and timed apart), the symmetric Hausdorff distance
between the two meshes in voxels (``hausdorff_distance``: 0 for the same
triangles, otherwise an over-estimate by up to about a quarter of a voxel)
and the two meshes' face counts.

Run from the repository root, with the virtual environment active::

    python benchmarks/bench_extraction.py                  # 5 chairs + 5 mugs at 128^3, about 20 s here
    python benchmarks/bench_extraction.py --count 2 --resolution 64 --categories mug
    python benchmarks/bench_extraction.py --coarse 8

Prints a Markdown table.
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import torch

import data_gen
from coalesce_lite.erosion import erode_points
from coalesce_lite.extraction import (evaluate_field, extract_surface, hausdorff_distance, joint_region,
                                      network_field)
from coalesce_lite.pretrained import load_pretrained


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--categories", nargs="+", default=list(data_gen.CATEGORIES), choices=data_gen.CATEGORIES)
    parser.add_argument("--count", type=int, default=5, help="test shapes per category (seeds 4, 9, 14, ...)")
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--coarse", type=int, default=4)
    parser.add_argument("--band", type=float, default=0.1)
    parser.add_argument("--dilation", type=int, default=0)
    parser.add_argument("--radius", type=float, default=0.1)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    R = args.resolution
    print(f"torch {torch.__version__}, {args.threads} thread(s), {platform.processor() or platform.machine()}; "
          f"{R}^3 grid, coarse step {args.coarse}, band {args.band}, dilation {args.dilation}, "
          f"radius {args.radius}; load average {os.getloadavg()[0]:.2f}\n")
    print("| category | seed | grid nodes | dense evaluations | coarse-to-fine evaluations | ratio | "
          "ratio to whole grid | dense s | coarse-to-fine s | region s | Hausdorff (voxels) | faces dense / c2f |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    ratios, worst = [], 0.0
    for category in args.categories:
        net, _ = load_pretrained("joints", category)
        for seed in range(4, 4 + 5 * args.count, 5):
            shape = data_gen.generate(category, seed)
            parts = erode_points(shape.mesh, shape.face_labels, shape.part_names)
            start = time.perf_counter()
            region = joint_region(parts.points, parts.present, radius=args.radius, resolution=R)
            t_region = time.perf_counter() - start
            field = network_field(net, parts.points, parts.normals, parts.present)
            dense = evaluate_field(field, R, region=region, coarse=1)
            fast = evaluate_field(field, R, region=region, coarse=args.coarse, band=args.band,
                                  dilation=args.dilation)
            a, b = extract_surface(dense, allow_empty=True), extract_surface(fast, allow_empty=True)
            if len(a.faces) and len(b.faces):
                distance = f"{hausdorff_distance(a, b) / dense.spacing:.2f}"
                worst = max(worst, float(distance))
            else:
                distance = "no surface" if not len(a.faces) and not len(b.faces) else "missed"
            ratios.append(fast.ratio)
            print(f"| {category} | {seed} | {(R + 1) ** 3} | {dense.evaluated} | {fast.evaluated} | "
                  f"{fast.ratio:.1f}x | {(R + 1) ** 3 / max(fast.evaluated, 1):.0f}x | {dense.seconds:.2f} | "
                  f"{fast.seconds:.2f} | {t_region:.2f} | {distance} | {len(a.faces)} / {len(b.faces)} |",
                  flush=True)
    print(f"\nratio dense / coarse-to-fine: min {min(ratios):.1f}x, median {np.median(ratios):.1f}x; "
          f"largest Hausdorff distance {worst:.2f} voxels")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
