"""The TTO objective h along a known displacement of one part from its true placement.

For training shapes (generator seeds with ``seed % 5 != 4``), one part of the
eroded shape at its true placement is slid along each axis from -0.04 to
+0.04 in 17 steps, everything else fixed, and
:func:`coalesce_lite.tto.tto_objective` is computed at every step with each
shipped joint network (the default local decoder and the paper's IM-NET).
Where h's minimum is far from 0 displacement, or h barely changes along an
axis, test-time optimisation cannot put a part back along that axis.

Run from the repository root, with the virtual environment active::

    python benchmarks/tto_h_scan.py            # mug handles 0, 1, 2 and chair backs 0, 1; about 1 min
    python benchmarks/tto_h_scan.py --decoders local --match even nearest     # the two N(J) rules

Prints one line per shape, part and network: for each axis the displacement
with the lowest h, h at the truth, the lowest h and the range of h.
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

import data_gen
from coalesce_lite.assembly import part_clouds
from coalesce_lite.erosion import erode
from coalesce_lite.pretrained import load_pretrained
from coalesce_lite.settings import KEPT_AREA
from coalesce_lite.tto import tto_objective

OFFSETS = np.linspace(-0.04, 0.04, 17)
CASES = (("mug", "handle", (0, 1, 2)), ("chair", "back", (0, 1)))


def scan(net, category, part, seed, match="even"):
    """h at every offset along each axis: (3, len(OFFSETS)) array (N(J) by ``match``)."""
    names = list(data_gen.PART_NAMES[category])
    k = names.index(part)
    shape = data_gen.generate(category, seed)
    parts = {n: m for n, m in erode(shape.mesh, shape.face_labels, shape.part_names).items() if m is not None}
    points, normals, present, _, distance = part_clouds(parts, names, 0, kept=KEPT_AREA[category],
                                                        distances=True)
    h = np.zeros((3, len(OFFSETS)))
    for axis in range(3):
        for j, offset in enumerate(OFFSETS):
            moved = points.copy()
            moved[k, :, axis] += offset
            h[axis, j] = tto_objective(net, moved, normals, present, match=match, distances=distance)
    return h


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--match", nargs="+", default=["even"], choices=["even", "nearest"],
                        help="how N(J) is chosen (test_time_optimize's match); several: one line each")
    parser.add_argument("--decoders", nargs="+", default=["local", "imnet"], choices=["local", "imnet"])
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    centre = len(OFFSETS) // 2
    for category, part, seeds in CASES:
        for decoder in args.decoders:
            net = load_pretrained("joints", category, decoder=decoder)[0]
            for seed in seeds:
                for match in args.match:
                    h = scan(net, category, part, seed, match)
                    cells = [f"{'xyz'[a]}: argmin {OFFSETS[h[a].argmin()]:+.3f} h(0) {h[a, centre]:.3f} "
                             f"min {h[a].min():.3f} range {np.ptp(h[a]):.3f}" for a in range(3)]
                    print(f"{category} {seed} {part} {decoder:5s} {match:7s} | " + " | ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
