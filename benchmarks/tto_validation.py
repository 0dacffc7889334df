"""Choose the test-time optimisation step sizes on *training* shapes, never on the test set.

The paper's step sizes (0.002 for the part transforms, 1e-4 for the decoder)
made the Chamfer distance worse with the lite networks (results/, README). This
script measures, for a few settings (:data:`VARIANTS`: step sizes, step rule, early stop), the Chamfer
distance x 10^3 to the ground truth of the three stages of ``assemble`` (before
optimisation, after it, stitched) on shapes of the *training* split (generator
seeds with ``seed % 5 != 4``: 0, 1, 2, 3, 5, ...), under the ``gt`` and
``jitter`` protocols of :mod:`coalesce_lite.evaluation`. The held-out shapes of
``results/`` are not touched, so choosing the defaults here does not tune the
test set.

Run from the repository root, with the virtual environment active::

    python benchmarks/tto_validation.py                 # 4 chairs + 4 mugs, 2 protocols, 7 settings
    python benchmarks/tto_validation.py --count 2 --categories mug
    python benchmarks/tto_validation.py --count 6 --variants "no TTO" "lite, monotone, 10 rounds, nearest"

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
from coalesce_lite.checkpoint import load_checkpoint
from coalesce_lite.evaluation import connection, protocol_input
from coalesce_lite.metrics import chamfer_distance
from coalesce_lite.pretrained import load_pretrained
from coalesce_lite.tto import LR_DECODER, LR_TRANSFORM

#: Step sizes (transforms, decoder): the paper's, and "lite", a tenth of its transform step and
#: 0.3 of its decoder step.
PAPER = {"lr_transform": LR_TRANSFORM, "lr_decoder": LR_DECODER}
LITE = {"lr_transform": 2e-4, "lr_decoder": 3e-5}
#: The variants tried: a name and ``assemble``'s ``tto_rounds`` and ``tto_options``. The first
#: skips the stage; "monotone" undoes a step that raises h (``step_rule="monotone"``).
VARIANTS = (
    ("no TTO", 0, {}),
    ("paper", 25, dict(PAPER, step_rule="adam")),
    ("paper, monotone", 25, dict(PAPER, step_rule="monotone")),
    ("lite", 25, dict(LITE, step_rule="adam")),
    ("lite, monotone", 25, dict(LITE, step_rule="monotone")),
    ("lite, monotone, patience 3", 25, dict(LITE, step_rule="monotone", patience=3)),
    ("lite, monotone, 10 rounds", 10, dict(LITE, step_rule="monotone")),
    # added later, run only when named with --variants (results/tto_validation.md has the seven above)
    ("lite, monotone, 10 rounds, transforms only", 10, dict(LITE, lr_decoder=1e-12, step_rule="monotone")),
    ("lite, monotone, 10 rounds, decoder only", 10, dict(LITE, lr_transform=1e-12, step_rule="monotone")),
    ("lite, monotone, 10 rounds, nearest", 10, dict(LITE, step_rule="monotone", match="nearest")),
    ("lite, monotone, nearest", 25, dict(LITE, step_rule="monotone", match="nearest")),
    ("paper, monotone, nearest", 25, dict(PAPER, step_rule="monotone", match="nearest")),
)
#: What runs without ``--variants``: the seven of ``results/tto_validation.md``.
DEFAULT_VARIANTS = tuple(name for name, _, _ in VARIANTS[:7])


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
    parser.add_argument("--joints", nargs="*", default=[], metavar="CATEGORY=PATH",
                        help="a joint network checkpoint to use instead of the shipped one")
    parser.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS), metavar="NAME",
                        choices=[name for name, _, _ in VARIANTS],
                        help="the variants to run, by name (default: the seven of results/tto_validation.md)")
    args = parser.parse_args(argv)
    variants = [v for v in VARIANTS if v[0] in args.variants]
    joints = dict(spec.split("=", 1) for spec in args.joints)
    torch.set_num_threads(1)
    rows = []
    for category in args.categories:
        joint = (load_checkpoint(joints[category], kind="joints", category=category)[0] if category in joints
                 else load_pretrained("joints", category)[0])
        model = (load_pretrained("alignment", category)[0], joint)
        for protocol in args.protocols:
            for seed in training_seeds(args.count):
                inp = protocol_input(category, seed, protocol)
                for name, rounds, options in variants:
                    t = time.perf_counter()
                    r = assemble(inp.parts, category, model=model, align=protocol == "jitter",
                                 tto_rounds=rounds, tto_options=options)
                    before = concat(list(r.stages["aligned"].values()) + [r.stages["raw_joint"]])
                    after = concat(list(r.parts.values()) + [r.stages["optimized_joint"]])
                    conn = connection(r, category)
                    rows.append({"category": category, "protocol": protocol, "seed": seed, "variant": name,
                                 "before": cd(before, inp.ground_truth), "after": cd(after, inp.ground_truth),
                                 "stitched": cd(r.mesh, inp.ground_truth), "pieces": conn["pieces"],
                                 "joined": bool(conn["joined"]), "seconds": time.perf_counter() - t})
                    print(json.dumps(rows[-1]), flush=True)
    print()
    for category in args.categories:
        for protocol in args.protocols:
            print(f"### {category}, {protocol}, training seeds {training_seeds(args.count)}\n")
            print("| variant | before | after | stitched | one piece | joined | s |\n"
                  "|---|---:|---:|---:|---:|---:|---:|")
            for name, _, _ in variants:
                mine = [r for r in rows if (r["category"], r["protocol"], r["variant"]) == (category, protocol, name)]
                m = {k: np.mean([r[k] for r in mine]) for k in ("before", "after", "stitched", "seconds")}
                print(f"| {name} | {m['before']:.3f} | {m['after']:.3f} | {m['stitched']:.3f} | "
                      f"{sum(r['pieces'] == 1 for r in mine)}/{len(mine)} | {sum(r['joined'] for r in mine)}/{len(mine)} "
                      f"| {m['seconds']:.1f} |")
            print()
    score = {name: np.mean([r["stitched"] for r in rows if r["variant"] == name]) for name, _, _ in variants}
    best = min(score, key=score.get)
    print(f"lowest mean stitched Chamfer x1e3 over everything: {best} ({score[best]:.3f}; "
          + ", ".join(f"{k} {v:.3f}" for k, v in score.items()) + ")")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
