"""Seconds per shape for the evaluation metrics: Chamfer distance and light field distance.

For the first ``--count`` held-out shapes of each category (seeds 4, 9, 14,
...), the eroded parts (one mesh) are compared with the shape itself:

- **Chamfer**: :func:`coalesce_lite.metrics.chamfer_distance` at ``--points``
  surface samples per mesh (the evaluation's 16384 by default);
- **LFD pair**: :func:`coalesce_lite.metrics.light_field_distance` on the two
  meshes from scratch (100 silhouettes rendered per mesh, then the distance);
- **LFD descriptor**: one :func:`coalesce_lite.lightfield.light_field_descriptor`
  (what an evaluation pays per mesh, since each mesh is rendered once), and
  **LFD compare**: the distance between two ready descriptors.

The first light field call of a process also starts the off-screen OpenGL
context; it is timed apart ("first call").

Run from the repository root, with the virtual environment active::

    python benchmarks/bench_metrics.py                 # 5 chairs + 5 mugs, about 30 s here
    python benchmarks/bench_metrics.py --count 2 --points 4096
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
import trimesh

import data_gen
from coalesce_lite import erode
from coalesce_lite.lightfield import light_field_descriptor, light_field_distance
from coalesce_lite.metrics import chamfer_distance


def _timed(fn):
    t = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - t


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=5)
    parser.add_argument("--points", type=int, default=16384)
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error("--count must be at least 1")

    first = data_gen.generate("mug", 4).mesh
    _, t_first = _timed(lambda: light_field_descriptor(first))
    print(f"load average {os.getloadavg()[0]:.2f}; first light field call (OpenGL start-up included) "
          f"{t_first:.2f} s\n")
    print("| category | shapes | Chamfer s | LFD pair s | LFD descriptor s | LFD compare s |")
    print("|---|---:|---:|---:|---:|---:|")
    for category in data_gen.CATEGORIES:
        times = {k: [] for k in ("cd", "pair", "desc", "cmp")}
        for seed in range(4, 5 * args.count, 5):
            shape = data_gen.generate(category, seed)
            parts = erode(shape.mesh, shape.face_labels, shape.part_names)
            eroded = trimesh.util.concatenate([m for m in parts.values() if len(m.faces)])
            _, t = _timed(lambda: chamfer_distance(eroded, shape.mesh, n_points=args.points))
            times["cd"].append(t)
            _, t = _timed(lambda: light_field_distance(eroded, shape.mesh))
            times["pair"].append(t)
            a, t = _timed(lambda: light_field_descriptor(eroded))
            times["desc"].append(t)
            b = light_field_descriptor(shape.mesh)
            _, t = _timed(lambda: light_field_distance(a, b))
            times["cmp"].append(t)
        m = {k: float(np.mean(v)) for k, v in times.items()}
        print(f"| {category} | {args.count} | {m['cd']:.3f} | {m['pair']:.2f} | {m['desc']:.2f} | "
              f"{m['cmp']:.4f} |")
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
