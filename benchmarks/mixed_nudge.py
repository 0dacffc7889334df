"""Is a mixed result in pieces because of where a part was placed?  Slide it and look.

For one shape of the ``mixed`` protocol (part i from held-out shape seed + 5 i, placed by the
alignment network, as ``coalesce-lite evaluate --protocol mixed`` assembles it), the script
prints every open boundary loop of one part with the distance of its vertices to the other
placed parts (median and minimum), then slides that part towards the others by a few steps,
assembles again from there (``align=False``: the placement is kept) and prints the connected
pieces, whether the result is joined by seams and the raw joint's loop reach of every label.
The direction is the mean offset from the nearer half of the part's loop vertices to their
closest points on the other parts. If the reach does not grow as the part comes closer, the
placement is not what keeps the joint from it.

    python benchmarks/mixed_nudge.py --category chair --seed 4 --part back
    python benchmarks/mixed_nudge.py --category chair --seed 24 --part back --steps 0 0.01 0.02 0.03
"""
from __future__ import annotations

import argparse

import numpy as np
import torch
import trimesh

import data_gen
from coalesce_lite.assembly import assemble
from coalesce_lite.erosion import boundary_loops
from coalesce_lite.evaluation import connection, protocol_input


def loops_near_others(placed: dict, part: str):
    """The loops of ``placed[part]`` against the other placed parts, computed once.

    Returns ``(loops, vertices, closest, distance)``: the loops of
    :func:`~coalesce_lite.erosion.boundary_loops`, their vertices one loop after the other
    (K, 3), the closest points on the other parts (K, 3) and the distances (K,) (the
    exact point-to-triangle distances of ``coalesce_lite.metrics.loop_distances``, here with
    the points, which that function does not return).
    """
    others = trimesh.util.concatenate([m for name, m in placed.items() if name != part])
    loops = boundary_loops(placed[part])
    vertices = np.concatenate([np.asarray(placed[part].vertices)[loop] for loop in loops])
    closest, distance, _ = trimesh.proximity.closest_point(others, vertices)
    return loops, vertices, closest, distance


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--category", choices=data_gen.CATEGORIES, default="chair")
    parser.add_argument("--seed", type=int, required=True, help="the mixed shape's seed (its first part's)")
    parser.add_argument("--part", required=True, help="the part to slide, e.g. back")
    parser.add_argument("--steps", type=float, nargs="+", default=[0.0, 0.01, 0.02, 0.03])
    args = parser.parse_args(argv)
    if args.part not in data_gen.PART_NAMES[args.category]:
        parser.error(f"--part must be one of {data_gen.PART_NAMES[args.category]}, got {args.part!r}")
    torch.set_num_threads(1)
    inp = protocol_input(args.category, args.seed, "mixed")
    if args.part not in inp.parts:
        parser.error(f"mixed {args.category} {args.seed} has no {args.part!r} (sources {inp.params['sources']})")
    placed = assemble(inp.parts, args.category, tto_rounds=0).stages["aligned"]
    loops, vertices, closest, distance = loops_near_others(placed, args.part)
    print(f"mixed {args.category} {args.seed}, sources {inp.params['sources']}; loops of the {args.part}:")
    start = np.cumsum([0] + [len(loop) for loop in loops])
    for i, (lo, hi) in enumerate(zip(start, start[1:])):
        d = distance[lo:hi]
        print(f"  loop {i}: {hi - lo} vertices, centre {np.round(vertices[lo:hi].mean(axis=0), 3).tolist()}, "
              f"distance to the other parts median {np.median(d):.3f}, min {d.min():.3f}")
    # towards the others: the mean offset of the nearer half of the loop vertices to their closest points
    near = distance <= np.median(distance)
    direction = (closest - vertices)[near].mean(axis=0)
    direction /= np.linalg.norm(direction)
    print(f"sliding the {args.part} along {np.round(direction, 3).tolist()}")
    print("| step | pieces | joined | " + " | ".join(f"reach {n}" for n in data_gen.PART_NAMES[args.category])
          + " |\n|---:|---:|---|" + "---:|" * len(data_gen.PART_NAMES[args.category]))
    for step in args.steps:
        moved = {name: m.copy().apply_translation(direction * step) if name == args.part else m
                 for name, m in placed.items()}
        c = connection(assemble(moved, args.category, align=False), args.category)
        reach = [c[f"reach_{n}"] for n in data_gen.PART_NAMES[args.category]]
        print(f"| {step:.3f} | {c['pieces']} | {'yes' if c['joined'] else 'no'} | "
              + " | ".join("-" if np.isnan(r) else f"{r:.2f}" for r in reach) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
