"""How fast are datasets built? Seconds per shape and shapes per minute.

    python benchmarks/bench_generate.py                      # 64 chairs + 64 mugs, both modes
    python benchmarks/bench_generate.py --count 8 --modes shapes

For each category and mode (``shapes``: labelled meshes only, as
``python -m data_gen build``; ``full``: plus eroded part points and
joint-focused occupancy samples, as ``coalesce-lite data build``) a dataset
is built into a temporary folder with :func:`data_gen.build_dataset`, and a
Markdown table is printed:

- s/shape mean, p95: wall time from the start of one shape to the start of
  the next (generation + extras + writing the file);
- generate, extras: mean seconds in the generator and in the extras alone;
- shapes/min: count over the whole build's wall time;
- MB/shape: size of the files on disk.

The load average at the start and the end is printed too: on a shared
machine it tells how quiet the run was.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import data_gen


class Timed:
    """Wrap a callable and keep the start time and duration of every call."""

    def __init__(self, fn):
        self.fn = fn
        self.starts, self.durations = [], []

    def __call__(self, *args):
        t = time.perf_counter()
        self.starts.append(t)
        out = self.fn(*args)
        self.durations.append(time.perf_counter() - t)
        return out


def bench(category: str, mode: str, count: int, seed: int, n_samples: int, resolution: int) -> dict:
    generator = Timed(data_gen.generate)
    extras, extras_config = None, None
    if mode == "full":
        from coalesce_lite.data import DEFAULT_TAU, training_extras
        fn, extras_config = training_extras(DEFAULT_TAU[category], n_samples, resolution)
        extras = Timed(fn)
    with tempfile.TemporaryDirectory(prefix="bench_dataset_") as tmp:
        t0 = time.perf_counter()
        data_gen.build_dataset(category, count, tmp, seed=seed, extras=extras,
                               extras_config=extras_config, progress=False, generator=generator)
        t1 = time.perf_counter()
        size = sum(p.stat().st_size for p in Path(tmp).glob("shape_*.npz")) / count / 1e6
    per_shape = np.diff(np.array(generator.starts + [t1]))
    return {"category": category, "mode": mode, "count": count,
            "mean": float(per_shape.mean()), "p95": float(np.percentile(per_shape, 95)),
            "generate": float(np.mean(generator.durations)),
            "extras": float(np.mean(extras.durations)) if extras is not None else 0.0,
            "per_min": 60.0 * count / (t1 - t0), "mb": size}


def markdown(rows) -> str:
    lines = ["| category | data | shapes | s/shape mean | s/shape p95 | generate s | extras s "
             "| shapes/min | MB/shape |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['category']} | {r['mode']} | {r['count']} | {r['mean']:.3f} | {r['p95']:.3f} "
                     f"| {r['generate']:.3f} | {r['extras']:.3f} | {r['per_min']:.1f} | {r['mb']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--count", type=int, default=64, help="shapes per run (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--categories", nargs="+", default=list(data_gen.CATEGORIES))
    p.add_argument("--modes", nargs="+", default=["shapes", "full"], choices=["shapes", "full"])
    p.add_argument("--samples", type=int, default=16384, help="occupancy samples (full mode)")
    p.add_argument("--resolution", type=int, default=256, help="joint voxel grid (full mode)")
    args = p.parse_args(argv)

    load_start = os.getloadavg()
    rows = []
    for category in args.categories:
        for mode in args.modes:
            rows.append(bench(category, mode, args.count, args.seed, args.samples, args.resolution))
            print(f"  done: {category} {mode} ({rows[-1]['mean']:.3f} s/shape)", flush=True)
    load_end = os.getloadavg()
    print()
    print(markdown(rows))
    print()
    print(f"{os.cpu_count()} CPUs; load average (1 min) {load_start[0]:.2f} at the start, "
          f"{load_end[0]:.2f} at the end; full mode: {args.samples} samples, {args.resolution}^3 grid")


if __name__ == "__main__":
    main()
