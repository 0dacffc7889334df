"""Watertight and manifold fraction of stitched assemblies over the test split.

For held-out shapes (generator seeds with ``seed % 5 == 4``: 4, 9, 14, ...)
of each category the ground-truth placed eroded parts go through the whole
pipeline with the shipped networks,
``coalesce_lite.assembly.assemble(parts, category, align=False)`` (test-time
optimisation and 128^3 extraction at the defaults), and the stitching is
then timed and checked on its own, twice on the same parts and joint:

- **stitched**: :func:`coalesce_lite.stitching.stitch` as ``assemble`` calls
  it (seams, then caps over whatever stays open);
- **no caps**: the same with ``cap=False``: what loop matching, cutting and
  blending close by themselves.

Columns: part loops, loops matched to a joint loop, loops stitched (closed by
a ring), caps (loops closed by a fan instead: part loops without a stitched
seam and open boundaries of the joint), then for the stitched mesh
*watertight* (``mesh.is_watertight and mesh.is_winding_consistent``),
*manifold* (watertight and :func:`~coalesce_lite.stitching.is_manifold`:
one fan of faces round every vertex), *volume* (manifold and
``mesh.is_volume``: outward orientation, positive volume), the same
*watertight* without caps, and the stitch seconds.  Self-intersections are
not checked.  The fractions are over all shapes of a category and over all.

Run from the repository root, with the virtual environment active::

    python benchmarks/bench_stitching.py --chairs 20 --mugs 20    # about 5 min here (assemble: 4-8 s a shape)
    python benchmarks/bench_stitching.py --chairs 2 --mugs 2
    python benchmarks/bench_stitching.py --cache /tmp/stitch_bench  # keep parts and joints between runs

``--cache DIR`` stores each shape's assembled parts and optimised joint in
``DIR`` (one pickle per shape, named after the category, the seed and the
size and modification time of the category's shipped joint network, so a new
network is not mixed with an old cache) and reuses them on the next run.
Prints a Markdown table.
"""
from __future__ import annotations

import argparse
import os
import pickle
import platform
import time

import numpy as np
import torch

import data_gen
from coalesce_lite import erode
from coalesce_lite.assembly import assemble
from coalesce_lite.pretrained import pretrained_path
from coalesce_lite.stitching import is_manifold, stitch


def _network_tag(category: str) -> str:
    stat = pretrained_path("joints", category).stat()
    return f"{stat.st_size}_{int(stat.st_mtime)}"


def parts_and_joint(category: str, seed: int, cache: str | None):
    """The assembled parts and the optimised joint of one test shape (from ``cache`` when there)."""
    path = None
    if cache:
        path = os.path.join(cache, f"{category}_{seed:03d}_{_network_tag(category)}.pkl")
        if os.path.exists(path):
            with open(path, "rb") as f:
                return pickle.load(f)
    shape = data_gen.generate(category, seed)
    parts = erode(shape.mesh, shape.face_labels, shape.part_names)
    result = assemble(parts, category, align=False)
    out = (result.parts, result.stages["optimized_joint"])
    if path:
        os.makedirs(cache, exist_ok=True)
        with open(path + ".tmp", "wb") as f:           # written whole, then renamed: never half a file
            pickle.dump(out, f)
        os.replace(path + ".tmp", path)
    return out


def measure(parts: dict, joint) -> dict:
    """One row of the table: counts, the three checks with and without caps, seconds."""
    start = time.perf_counter()
    result = stitch(parts, joint)
    seconds = time.perf_counter() - start
    mesh = result.mesh
    watertight = bool(mesh.is_watertight and mesh.is_winding_consistent)
    manifold = watertight and is_manifold(mesh)
    volume = bool(manifold and mesh.is_volume)
    bare = stitch(parts, joint, cap=False).mesh
    return {"loops": result.stats["loops"], "matched": result.stats["matched"],
            "stitched": result.stats["stitched"], "caps": len(result.caps), "watertight": watertight,
            "manifold": manifold, "volume": volume,
            "no caps": bool(bare.is_watertight and bare.is_winding_consistent), "seconds": seconds}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--chairs", type=int, default=20, help="test chairs (seeds 4, 9, 14, ...)")
    parser.add_argument("--mugs", type=int, default=20, help="test mugs (seeds 4, 9, 14, ...)")
    parser.add_argument("--cache", default=None, help="folder keeping assembled parts and joints between runs")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    if args.chairs < 0 or args.mugs < 0 or args.chairs + args.mugs == 0:
        parser.error("--chairs and --mugs must be >= 0 and not both 0")

    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s), {platform.processor() or platform.machine()}; "
          f"load average {os.getloadavg()[0]:.2f}\n")
    columns = ["loops", "matched", "stitched", "caps", "watertight", "manifold", "volume", "no caps", "seconds"]
    print("| shape | " + " | ".join(columns) + " |")
    print("|---|" + "---:|" * len(columns))
    rows = {}
    for category, count in (("chair", args.chairs), ("mug", args.mugs)):
        for seed in range(4, 5 * count, 5):
            row = measure(*parts_and_joint(category, seed, args.cache))
            rows[(category, seed)] = row
            cells = [f"{row[c]:.2f}" if c == "seconds" else str(int(row[c])) for c in columns]
            print(f"| {category} {seed} | " + " | ".join(cells) + " |", flush=True)

    print("\n| shapes | n | watertight | manifold | volume | watertight without caps | stitched loops "
          "| stitch s mean | stitch s max |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, keep in (("chair", ("chair",)), ("mug", ("mug",)), ("all", ("chair", "mug"))):
        sel = [r for (c, _), r in rows.items() if c in keep]
        if not sel:
            continue
        frac = {c: np.mean([r[c] for r in sel]) for c in ("watertight", "manifold", "volume", "no caps")}
        loops = sum(r["loops"] for r in sel)
        stitched = sum(r["stitched"] for r in sel)
        seconds = [r["seconds"] for r in sel]
        print(f"| {label} | {len(sel)} | {frac['watertight']:.2f} | {frac['manifold']:.2f} | {frac['volume']:.2f} "
              f"| {frac['no caps']:.2f} | {stitched}/{loops} | {np.mean(seconds):.2f} | {np.max(seconds):.2f} |")
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
