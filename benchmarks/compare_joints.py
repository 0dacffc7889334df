"""Compare joint synthesis networks by how well their assemblies connect, on held-out shapes.

For every checkpoint given (``NAME=PATH``; ``shipped`` for the shipped default network,
``shipped:imnet`` or ``shipped:local`` for the shipped one with that decoder) and every
design family asked for, the held-out shapes (seeds 4, 9, 14, ...) go through
``assemble(..., align=False)`` under the ``gt`` protocol (eroded parts at their true
placement, so only the joint network differs) with the shipped alignment network. Per
network and family the script prints: shapes in one piece, shapes joined by seams, mean
pieces, the raw joint's mean loop reach per part label, and the mean stitched Chamfer
distance (x 10^3) to the ground truth (16384 surface samples per mesh, as in ``results/``), the
shapes without self-intersections and the mean seconds of ``assemble``;
``--json FILE`` writes every shape's row too.

Run from the repository root, with the virtual environment active::

    python benchmarks/compare_joints.py --category chair --families classic,stool \\
        shipped=shipped imnet=runs/joints_chairF.pt local=runs/joints_chairF_local.pt
    python benchmarks/compare_joints.py --category mug --count 4 shipped=shipped

This is how ``coalesce_lite/pretrained/README.md`` picks the shipped joint network: the one
that joins more shapes of the trained-on families (on a tie: fewer mean pieces, then the higher loop
reach).
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

import data_gen
from coalesce_lite.assembly import assemble
from coalesce_lite.checkpoint import load_checkpoint
from coalesce_lite.evaluation import connection, held_out_seeds, protocol_input
from coalesce_lite.metrics import chamfer_distance
from coalesce_lite.pretrained import load_pretrained
from coalesce_lite.settings import N_CHAMFER_TABLES


def _network(spec: str, category: str):
    if "=" not in spec:
        raise SystemExit(f"expected NAME=PATH (or NAME=shipped), got {spec!r}")
    name, path = spec.split("=", 1)
    if path == "shipped":
        return name, load_pretrained("joints", category)[0]
    if path.startswith("shipped:"):                  # shipped:imnet, shipped:local
        return name, load_pretrained("joints", category, decoder=path.split(":", 1)[1])[0]
    return name, load_checkpoint(path, kind="joints", category=category)[0]


def measure(category: str, family: str, joint, count: int, seed: int = 0) -> list:
    """One row per held-out shape: connection measures, Chamfer x 10^3 and seconds of ``assemble``."""
    align = load_pretrained("alignment", category)[0]
    rows = []
    for shape_seed in held_out_seeds(count):
        shape = data_gen.generate(category, shape_seed, family=family)
        inp = protocol_input(category, shape_seed, "gt", seed, shape=shape, family=family)
        t = time.perf_counter()
        result = assemble(inp.parts, category, model=(align, joint), align=False, seed=seed)
        seconds = time.perf_counter() - t
        conn = connection(result, category)
        rows.append({"shape_seed": shape_seed, "family": family, "pieces": conn["pieces"],
                     "joined": bool(conn["joined"]), "seconds": seconds,
                     "self_intersections": int(result.stitch.stats.get("self_intersections", -1))
                     if result.stitch is not None else -1,
                     "chamfer_x1e3": 1e3 * chamfer_distance(result.mesh, inp.ground_truth, N_CHAMFER_TABLES),
                     **{k: float(v) for k, v in conn.items() if k.startswith("reach")}})
    return rows


def summary_line(name: str, family: str, rows: list, labels) -> str:
    reach = []
    for label in labels:
        values = [r[f"reach_{label}"] for r in rows if np.isfinite(r[f"reach_{label}"])]
        reach.append(f"{label} {np.mean(values):.2f}" if values else f"{label} -")
    return (f"| {name} | {family} | {len(rows)} | {sum(r['pieces'] == 1 for r in rows)} | "
            f"{sum(r['joined'] for r in rows)} | {np.mean([r['pieces'] for r in rows]):.1f} | "
            f"{', '.join(reach)} | {np.mean([r['chamfer_x1e3'] for r in rows]):.3f} | "
            f"{sum(r['self_intersections'] == 0 for r in rows)} | {np.mean([r['seconds'] for r in rows]):.1f} |")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("networks", nargs="+", metavar="NAME=PATH")
    parser.add_argument("--category", required=True, choices=list(data_gen.CATEGORIES))
    parser.add_argument("--families", default="classic", help="comma-separated (default: %(default)s)")
    parser.add_argument("--count", type=int, default=10, help="held-out shapes per family")
    parser.add_argument("--json", default=None, metavar="FILE")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    labels = data_gen.PART_NAMES[args.category]
    lines = ["| network | family | shapes | one piece | joined | mean pieces | reach per part | "
             "stitched CD x1e3 | no self-intersection | assemble s |",
             "|---|---|---:|---:|---:|---:|---|---:|---:|---:|"]
    everything = {}
    for spec in args.networks:
        name, joint = _network(spec, args.category)
        for family in args.families.split(","):
            rows = measure(args.category, family.strip(), joint, args.count)
            everything[f"{name}/{family}"] = rows
            lines.append(summary_line(name, family, rows, labels))
            print(lines[-1], flush=True)
    print("\n".join(lines))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(everything, f, indent=1)


if __name__ == "__main__":
    main()
