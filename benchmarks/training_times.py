"""How long the shipped networks took to train, stage by stage, from their own logs.

Every checkpoint written by ``coalesce_lite.train`` carries its per-epoch history,
with the wall time of each epoch (``seconds``: the training pass and the test-split
pass). This script sums them per stage for the shipped networks (or for any
checkpoints given on the command line) and compares the totals with the course's
budgets: at most 1 hour for an alignment network and 4 hours for a joint network
per category, on this course's 2-core CPU.

    python benchmarks/training_times.py                       # the shipped networks
    python benchmarks/training_times.py runs/joints_mug.pt    # your own runs

The times are those of the machine and the moment the network was trained (they
include a dataset-reading share and whatever else the machine was doing).
"""
from __future__ import annotations

import argparse
from collections import defaultdict

from coalesce_lite.checkpoint import load_checkpoint
from coalesce_lite.pretrained import available, pretrained_path

BUDGET_MIN = {"alignment": 60, "joints": 240}


def stage_times(history) -> dict:
    """Seconds and epochs per stage (``"alignment"`` for alignment runs), in training order."""
    out = defaultdict(lambda: [0.0, 0])
    for row in history:
        stage = row.get("stage", "alignment")
        out[stage][0] += float(row["seconds"])
        out[stage][1] += 1
    return dict(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", nargs="*", help="checkpoint files (default: the shipped ones)")
    args = parser.parse_args(argv)
    paths = args.checkpoints or [pretrained_path(*key) for key in available()]
    print("| network | data | stages: epochs, minutes | total min | budget min |")
    print("|---|---|---|---:|---:|")
    for path in paths:
        _, meta = load_checkpoint(path)
        times = stage_times(meta.get("history", []))
        total = sum(s for s, _ in times.values()) / 60
        stages = ", ".join(f"{name} {n} ep {s / 60:.1f}" for name, (s, n) in times.items())
        budget = BUDGET_MIN[meta["kind"]]
        flag = "" if total <= budget else " (over)"
        kind = meta["kind"] if "baseline" not in meta else f"{meta['baseline']} baseline"
        if meta["kind"] == "joints" and "baseline" not in meta:
            kind += f" ({meta.get('decoder', 'imnet')} decoder)"
        print(f"| {kind} {meta['category']} ({meta['config']}) | {meta.get('data_folder', '?')} | "
              f"{stages} | {total:.1f}{flag} | {budget} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
