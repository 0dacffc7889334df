"""Per-stage wall time of ``assemble()`` at the defaults, on held-out chairs and mugs.

For the first ``--count`` held-out shapes of each category (generator seeds
4, 9, 14, ...: ``seed % 5 == 4``, never seen in training), the shape is eroded
and its parts go through :func:`coalesce_lite.assembly.assemble` with the
shipped networks and the defaults (``align=True``, 10 TTO rounds, 128^3,
seed 0). The networks are loaded once beforehand (as a notebook or a server
would), so the table is the time of the call itself. One row per shape: the
seconds of every stage (check, sample, align, raw joint, TTO, optimised joint,
stitch), the total, whether the mesh came out watertight and the number of
warnings; then the mean, median and maximum per category.

Run from the repository root, with the virtual environment active::

    python benchmarks/bench_assembly.py                        # 10 chairs + 10 mugs, about 3 min here
    python benchmarks/bench_assembly.py --count 3 --categories mug
    python benchmarks/bench_assembly.py --no-align               # the ground-truth placement protocol

Prints a Markdown table; ``--json FILE`` also writes the rows.
"""
from __future__ import annotations

import argparse
import json
import os
import platform

import numpy as np
import torch

import data_gen
from coalesce_lite import erode
from coalesce_lite.assembly import ASSEMBLY_STAGES, assemble
from coalesce_lite.pretrained import load_pretrained
from coalesce_lite.settings import LITE_TTO


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--categories", nargs="+", default=list(data_gen.CATEGORIES), choices=data_gen.CATEGORIES)
    parser.add_argument("--count", type=int, default=10, help="held-out shapes per category (seeds 4, 9, ...)")
    parser.add_argument("--no-align", action="store_true", help="keep the ground-truth placement")
    parser.add_argument("--tto-rounds", type=int, default=LITE_TTO.rounds)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--json", default=None, help="also write the rows to this file")
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error("--count must be at least 1")

    print(f"torch {torch.__version__}, 1 thread, {platform.processor() or platform.machine()}; "
          f"align={not args.no_align}, tto_rounds={args.tto_rounds}, resolution={args.resolution}; "
          f"load average {os.getloadavg()[0]:.2f}\n")
    header = ["category", "seed"] + list(ASSEMBLY_STAGES) + ["total", "watertight", "warnings"]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * 2 + "---:|" * (len(ASSEMBLY_STAGES) + 1) + "---|---:|")
    rows = []
    for category in args.categories:
        nets = (load_pretrained("alignment", category)[0], load_pretrained("joints", category)[0])
        for seed in range(4, 5 * args.count, 5):
            shape = data_gen.generate(category, seed)
            parts = erode(shape.mesh, shape.face_labels, shape.part_names)
            result = assemble(parts, category, model=nets, align=not args.no_align,
                              tto_rounds=args.tto_rounds, resolution=args.resolution)
            row = {"category": category, "seed": seed, **{k: result.timings[k] for k in ASSEMBLY_STAGES},
                   "total": result.timings["total"], "watertight": bool(result.mesh.is_watertight),
                   "warnings": len(result.warnings)}
            rows.append(row)
            cells = [category, str(seed)] + [f"{row[k]:.2f}" for k in list(ASSEMBLY_STAGES) + ["total"]] \
                + ["yes" if row["watertight"] else "no", str(row["warnings"])]
            print("| " + " | ".join(cells) + " |", flush=True)

    print(f"\nload average at the end {os.getloadavg()[0]:.2f}\n")
    print("| category | shapes | mean s | median s | max s | slowest stage (mean s) | watertight |")
    print("|---|---:|---:|---:|---:|---|---:|")
    for category in args.categories:
        mine = [r for r in rows if r["category"] == category]
        total = np.array([r["total"] for r in mine])
        means = {k: float(np.mean([r[k] for r in mine])) for k in ASSEMBLY_STAGES}
        slowest = max(means, key=means.get)
        closed = sum(r["watertight"] for r in mine)
        print(f"| {category} | {len(mine)} | {total.mean():.2f} | {np.median(total):.2f} | {total.max():.2f} | "
              f"{slowest} ({means[slowest]:.2f}) | {closed}/{len(mine)} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
