"""Choose the test-time optimisation step sizes on *training* shapes, never on the test set.

The paper's step sizes (0.002 for the part transforms, 1e-4 for the decoder)
made the Chamfer distance worse with the lite networks (results/, README). This
script measures, for a few pairs ``(lr_transform, lr_decoder)``, the Chamfer
distance x 10^3 to the ground truth of the three stages of ``assemble`` (before
optimisation, after it, stitched) on shapes of the *training* split (generator
seeds with ``seed % 5 != 4``: 0, 1, 2, 3, 5, ...), under the ``gt`` and
``jitter`` protocols of :mod:`coalesce_lite.evaluation`. The held-out shapes of
``results/`` are not touched, so choosing the defaults here does not tune the
test set.

Run from the repository root, with the virtual environment active::

    python benchmarks/tto_validation.py                 # 4 chairs + 4 mugs, 2 protocols, 6 settings
    python benchmarks/tto_validation.py --count 2 --categories mug

Prints one Markdown table per category and protocol (mean over the shapes) and
the pair with the lowest mean stitched Chamfer distance over everything;
``--json FILE`` also writes the per-shape rows.
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

import data_gen
from coalesce_lite.assembly import assemble
from coalesce_lite.evaluation import protocol_input
from coalesce_lite.metrics import chamfer_distance
from coalesce_lite.pretrained import load_pretrained
from coalesce_lite.tto import LR_DECODER, LR_TRANSFORM

#: (lr_transform, lr_decoder) pairs tried; the first is the paper's.
SETTINGS = ((LR_TRANSFORM, LR_DECODER), (5e-4, 1e-4), (2e-4, 1e-4), (5e-4, 3e-5), (2e-4, 3e-5),
            (1e-4, 1e-5))


def training_seeds(count: int) -> list:
    """The first ``count`` generator seeds of the training split (``seed % 5 != 4``)."""
    return [s for s in range(count + count // 4 + 1) if s % 5 != 4][:count]


def cd(mesh, truth) -> float:
    return float(chamfer_distance(mesh, truth, n_points=16384) * 1e3)


def concat(meshes):
    import trimesh
    return trimesh.util.concatenate([m for m in meshes if len(m.faces)])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--categories", nargs="+", default=list(data_gen.CATEGORIES),
                        choices=data_gen.CATEGORIES)
    parser.add_argument("--protocols", nargs="+", default=["gt", "jitter"], choices=["gt", "jitter"])
    parser.add_argument("--count", type=int, default=4, help="training shapes per category")
    parser.add_argument("--json", default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    for category in args.categories:
        model = (load_pretrained("alignment", category)[0], load_pretrained("joints", category)[0])
        for protocol in args.protocols:
            for seed in training_seeds(args.count):
                inp = protocol_input(category, seed, protocol)
                for lr_t, lr_d in SETTINGS:
                    t = time.perf_counter()
                    r = assemble(inp.parts, category, model=model, align=protocol == "jitter",
                                 tto_options={"lr_transform": lr_t, "lr_decoder": lr_d})
                    before = concat(list(r.stages["aligned"].values()) + [r.stages["raw_joint"]])
                    after = concat(list(r.parts.values()) + [r.stages["optimized_joint"]])
                    rows.append({"category": category, "protocol": protocol, "seed": seed,
                                 "lr_transform": lr_t, "lr_decoder": lr_d,
                                 "before": cd(before, inp.ground_truth), "after": cd(after, inp.ground_truth),
                                 "stitched": cd(r.mesh, inp.ground_truth),
                                 "seconds": time.perf_counter() - t})
                    print(json.dumps(rows[-1]), flush=True)
    print()
    for category in args.categories:
        for protocol in args.protocols:
            print(f"### {category}, {protocol}, training seeds {training_seeds(args.count)}\n")
            print("| lr_transform | lr_decoder | before | after | stitched |\n|---:|---:|---:|---:|---:|")
            for lr_t, lr_d in SETTINGS:
                mine = [r for r in rows if (r["category"], r["protocol"], r["lr_transform"], r["lr_decoder"])
                        == (category, protocol, lr_t, lr_d)]
                m = {k: np.mean([r[k] for r in mine]) for k in ("before", "after", "stitched")}
                print(f"| {lr_t:g} | {lr_d:g} | {m['before']:.3f} | {m['after']:.3f} | {m['stitched']:.3f} |")
            print()
    score = {s: np.mean([r["stitched"] for r in rows if (r["lr_transform"], r["lr_decoder"]) == s])
             for s in SETTINGS}
    best = min(score, key=score.get)
    print(f"lowest mean stitched Chamfer x1e3 over everything: lr_transform {best[0]:g}, "
          f"lr_decoder {best[1]:g} ({score[best]:.3f}; the paper's pair {score[SETTINGS[0]]:.3f})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
