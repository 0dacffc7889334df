"""How close the alignment network places parts, with one or more point samplings and the mirror.

For held-out generated shapes (seeds 4, 9, ..., of every design family the shipped network was
trained on), the parts are eroded as ``assemble`` gets them and left at their true placement,
so the true transform of every part is the identity. ``assemble``'s alignment step
(``coalesce_lite.assembly._placement``, ``_mesh_transforms``) places them from ``k`` independent samplings
(``part_clouds(..., draw=0 .. k-1)``), with and without the mirrored second opinion, and the
errors are those of ``coalesce-lite evaluate alignment``: the distance from a part's placed
centroid (of its first sampling) to its true one, and |scale - 1|, means over the parts.

``assemble`` samples every part at the density of the training data (``part_clouds(...,
kept=KEPT_AREA[category])``: a small part's points repeat some of its samples), with the areas of
the parts as the network first places them; here the parts are at their true placement, so the
areas as given are those.
``--sampling distinct`` draws 2048 distinct samples of every part instead (``kept=None``), and
``--sampling training`` draws the part points as the training data does (``erode_points``: dense
samples of the whole shape, those near the segmentation boundary removed, seed ``shape seed +
1000 k`` for sampling ``k``), to compare the three.

    python benchmarks/alignment_samples.py --category chair --count 10 --samples 4
    python benchmarks/alignment_samples.py --category mug --count 10 --samples 4 --sampling training
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import data_gen
from coalesce_lite.assembly import _mesh_transforms, _placement, part_clouds
from coalesce_lite.erosion import drop_fragments, erode, erode_points
from coalesce_lite.evaluation import held_out_seeds
from coalesce_lite.pretrained import load_pretrained
from coalesce_lite.settings import KEPT_AREA

HELD_OUT = {"chair": "stool", "mug": "slanted_handle"}


def _errors(scale, translation, centroid, present):
    placed = centroid * scale[:, None] + translation
    return np.linalg.norm(placed - centroid, axis=1)[present].mean(), np.abs(scale - 1.0)[present].mean()


def errors(net, category, family, seed, samples, mirror, kept):
    """(samples, 2): the errors with 1 .. samples samplings as ``assemble`` draws them
    (``kept=None``: distinct samples)."""
    shape = data_gen.generate(category, seed, family=family)
    parts = {name: drop_fragments(mesh)[0] for name, mesh in erode(shape.mesh, shape.face_labels,
                                                                   shape.part_names).items()}
    names = list(data_gen.PART_NAMES[category])
    points, normals, present, _ = part_clouds(parts, names, 0, kept=kept)
    centroid = points.astype(np.float64).mean(axis=1)                 # (P, 3), the truth
    out = []
    for k in range(1, samples + 1):
        scale, translation = _placement(net, parts, names, (points, normals), present, 0, k, mirror, "cpu", kept)
        out.append(_errors(scale, translation, centroid, present))
    return np.array(out)


def training_errors(net, category, family, seed, samples, mirror):
    """(samples, 2): the same with the part points drawn as the training data draws them."""
    shape = data_gen.generate(category, seed, family=family)
    clouds = [erode_points(shape.mesh, shape.face_labels, shape.part_names, seed=shape.seed + 1000 * k)
              for k in range(samples)]
    present = clouds[0].present
    centroid = clouds[0].points.astype(np.float64).mean(axis=1)
    pairs = [(pp.points, pp.normals) for pp in clouds]
    return np.array([_errors(*_mesh_transforms(net, pairs[:k], present, mirror, "cpu"), centroid, present)
                     for k in range(1, samples + 1)])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--category", default="chair", choices=["chair", "mug"])
    parser.add_argument("--count", type=int, default=10, help="held-out shapes per family")
    parser.add_argument("--samples", type=int, default=4, help="the most samplings averaged")
    parser.add_argument("--families", default=None, help="comma-separated (default: the trained ones)")
    parser.add_argument("--sampling", default="assemble", choices=["assemble", "distinct", "training"],
                        help="draw the part points as assemble does (default), distinct, or as the training data does")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    net = load_pretrained("alignment", args.category)[0]
    families = (args.families.split(",") if args.families else
                [f for f in data_gen.FAMILIES[args.category] if f != HELD_OUT[args.category]])
    start = time.perf_counter()
    table = {m: [] for m in (False, True)}
    for family in families:
        for seed in held_out_seeds(args.count):
            for mirror in (False, True):
                if args.sampling == "training":
                    row = training_errors(net, args.category, family, seed, args.samples, mirror)
                else:
                    kept = KEPT_AREA[args.category] if args.sampling == "assemble" else None
                    row = errors(net, args.category, family, seed, args.samples, mirror, kept)
                table[mirror].append(row)
    shapes = len(families) * args.count
    print(f"{args.category}, {shapes} held-out shapes ({', '.join(families)}; seeds "
          f"{held_out_seeds(args.count)[0]}..{held_out_seeds(args.count)[-1]}), sampling as {args.sampling}, "
          f"{time.perf_counter() - start:.0f} s\n")
    print("| samplings | translation, single | scale, single | translation, mirrored | scale, mirrored |")
    print("|---:|---:|---:|---:|---:|")
    single, mirrored = (np.mean(table[m], axis=0) for m in (False, True))
    for k in range(args.samples):
        print(f"| {k + 1} | {single[k, 0]:.4f} | {100 * single[k, 1]:.2f} % | {mirrored[k, 0]:.4f} | "
              f"{100 * mirrored[k, 1]:.2f} % |")


if __name__ == "__main__":
    main()
