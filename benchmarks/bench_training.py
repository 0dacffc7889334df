"""Training steps per second with and without the PointNet++ index cache, per stage.

    python benchmarks/bench_training.py               # 20 chairs, 3 epochs a stage (about 2 min here)
    python benchmarks/bench_training.py --count 40 --epochs 4
    python benchmarks/bench_training.py --category mug --threads 2

Builds a small training dataset (``--count`` chairs or mugs, generator seeds
0, 1, ...; every fifth is a test shape) with
:func:`coalesce_lite.data.build_training_dataset` in a temporary folder, then
runs :func:`coalesce_lite.train.train_joints` (``--epochs`` epochs of each of
the three stages) and :func:`coalesce_lite.train.train_alignment`
(``--epochs`` epochs), once with ``index_cache=False`` (farthest point
sampling and ball query recomputed at every step, the code before the cache)
and once with ``index_cache=True`` (computed in a cloud's first epoch, then
looked up), same seed. It checks that both runs logged the same losses
(``==``) and prints a Markdown table of training steps per second:

- *steps/epoch*: optimizer steps of one training pass (``ceil(items / batch)``;
  bar-back chairs count 4 times);
- *first*: the stage's first epoch (with the cache: the epoch that fills it,
  unless an earlier stage already did);
- *later*: the mean over the stage's other epochs.

Steps per second are a training pass's steps over its CPU time
(``time.process_time``, one thread: the other jobs of a shared machine slow the
wall clock, much less the CPU time); the last column gives the later epochs'
speed-up by the wall clock. Only the training passes are timed (the script
wraps ``coalesce_lite.train._joint_epoch`` and ``_alignment_epoch``), not the
test passes or the checkpoints. The first ``torch.optim.Adam`` of the process
(which imports ``torch._dynamo``) is built before the timings and reported on
its own line. One torch thread by default; the one-minute load average says
how busy the shared machine was.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import tempfile
import time

import torch

import data_gen
from coalesce_lite.data import build_training_dataset
from coalesce_lite import train as T
from coalesce_lite.training_data import AlignmentData


class _Timer:
    """Wraps ``coalesce_lite.train._joint_epoch`` / ``_alignment_epoch``: times the training passes."""

    def __init__(self, fn, joints: bool):
        self.fn, self.joints, self.rows = fn, joints, []

    def __call__(self, *args, **kwargs):
        train = args[8 if self.joints else 6] is not None              # the optimizer argument
        wall, cpu = time.perf_counter(), time.process_time()
        out = self.fn(*args, **kwargs)
        if train:
            stage = args[3] if self.joints else "-"
            self.rows.append((stage, time.process_time() - cpu, time.perf_counter() - wall))
        return out


def _rates(rows, steps, column):
    """{stage: (first, later) steps/s}; column 1: CPU time, 2: wall time."""
    out = {}
    for row in rows:
        out.setdefault(row[0], []).append(steps / row[column])
    return {s: (r[0], statistics.mean(r[1:]) if len(r) > 1 else math.nan) for s, r in out.items()}


def run(data, epochs: int, batch_joints: int, batch_alignment: int, cached: bool) -> dict:
    """steps/s per (network, stage) of one joints run and one alignment run, and their losses."""
    n_items = len(AlignmentData(data, "train"))
    steps = {"joints": math.ceil(n_items / batch_joints),
             "alignment": math.ceil(n_items / batch_alignment)}
    timers = {"joints": _Timer(T._joint_epoch, True), "alignment": _Timer(T._alignment_epoch, False)}
    T._joint_epoch, T._alignment_epoch = timers["joints"], timers["alignment"]
    try:
        joints = T.train_joints(data, epochs=(epochs,) * 3, batch_size=batch_joints, seed=0,
                                progress=False, index_cache=cached)
        alignment = T.train_alignment(data, epochs=epochs, batch_size=batch_alignment, seed=0,
                                      progress=False, index_cache=cached)
    finally:
        T._joint_epoch, T._alignment_epoch = timers["joints"].fn, timers["alignment"].fn
    rates = {}
    for net, timer in timers.items():
        for column, clock in ((1, "cpu"), (2, "wall")):
            for stage, r in _rates(timer.rows, steps[net], column).items():
                rates[net, T.TRAINING_STAGES[stage] if net == "joints" else "-", clock] = r
    losses = ([[r[k] for k in ("train_loss", "train_mse", "train_match", "test_loss")]
               for r in joints.history],
              [[r["train_loss"], r["test_loss"]] for r in alignment.history])
    return {"rates": rates, "losses": losses, "steps": steps}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--category", default="chair", choices=data_gen.CATEGORIES)
    parser.add_argument("--count", type=int, default=20, help="shapes to build (default 20: 16 train)")
    parser.add_argument("--epochs", type=int, default=3, help="epochs per stage and of the alignment")
    parser.add_argument("--batch-joints", type=int, default=4, help="train_joints batch size (default 4)")
    parser.add_argument("--batch-alignment", type=int, default=8,
                        help="train_alignment batch size (default 8)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args(argv)
    if args.count < 5 or args.epochs < 2:
        parser.error("need --count >= 5 (one test shape) and --epochs >= 2 (first and later epochs)")
    torch.set_num_threads(args.threads)

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        data = build_training_dataset(args.category, args.count, tmp, progress=False)
        built = time.perf_counter() - t
        t = time.perf_counter()
        torch.optim.Adam([torch.zeros(1, requires_grad=True)])          # torch._dynamo import, once
        first_adam = time.perf_counter() - t
        load0 = os.getloadavg()[0]
        results = {flag: run(data, args.epochs, args.batch_joints, args.batch_alignment, flag)
                   for flag in (False, True)}
        load1 = os.getloadavg()[0]

    same = results[False]["losses"] == results[True]["losses"]
    print(f"torch {torch.__version__}, {args.threads} thread(s), {platform.machine()}; "
          f"{args.count} {args.category}s ({len(data.train_indices)} train, "
          f"{len(data.test_indices)} test; built in {built:.0f} s), {args.epochs} epochs a stage, "
          f"batch {args.batch_joints} (joints) / {args.batch_alignment} (alignment)\n")
    print("| network | stage | steps/epoch | uncached first | uncached later | cached first "
          "| cached later | speed-up later | speed-up later, wall |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for key in [("joints", s) for s in T.TRAINING_STAGES] + [("alignment", "-")]:
        (u0, u1), (c0, c1) = results[False]["rates"][key + ("cpu",)], results[True]["rates"][key + ("cpu",)]
        wall = results[True]["rates"][key + ("wall",)][1] / results[False]["rates"][key + ("wall",)][1]
        print(f"| {key[0]} | {key[1]} | {results[True]['steps'][key[0]]} | {u0:.2f} | {u1:.2f} "
              f"| {c0:.2f} | {c1:.2f} | {c1 / u1:.2f}x | {wall:.2f}x |")
    print()
    print(f"first torch.optim.Adam of the process (torch._dynamo import): {first_adam:.1f} s, "
          f"not in the table")
    print(f"losses of the cached and uncached runs identical (==): {same}")
    print(f"load average {load0:.2f} at the start, {load1:.2f} at the end")
    if not same:
        raise SystemExit("the cached run logged other losses than the uncached one")


if __name__ == "__main__":
    main()
