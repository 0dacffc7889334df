"""The ``coalesce-lite`` command line.

    coalesce-lite demo [--out DIR]
    coalesce-lite data build --category chair --count N --out DIR
"""
from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coalesce-lite", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="render a gallery of generated, labelled and eroded shapes")
    demo.add_argument("--out", default="demo_output", help="output folder (default: %(default)s)")
    demo.add_argument("--chairs", type=int, default=4, help="number of chairs (default: %(default)s)")
    demo.add_argument("--mugs", type=int, default=4, help="number of mugs (default: %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="first seed (default: %(default)s)")

    data = sub.add_parser("data", help="datasets")
    dsub = data.add_subparsers(dest="data_command", required=True)
    build = dsub.add_parser("build", help="build (or resume) a training dataset")
    build.add_argument("--category", required=True, choices=["chair", "mug"])
    build.add_argument("--count", type=int, required=True, help="number of shapes")
    build.add_argument("--out", required=True, help="dataset folder")
    build.add_argument("--seed", type=int, default=0, help="seed of the first shape (default: %(default)s)")
    build.add_argument("--tau", type=float, default=None, help="erosion radius (default: the category's)")
    build.add_argument("--samples", type=int, default=16384, help="occupancy samples per shape")
    build.add_argument("--resolution", type=int, default=256, help="voxel grid of the joint volume")
    build.add_argument("--shapes-only", action="store_true",
                       help="store only the labelled meshes, no points or samples")
    build.add_argument("--overwrite", action="store_true",
                       help="rebuild a folder that holds a dataset of another configuration")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "demo":
            from .demo import run_demo
            run_demo(args.out, n_chairs=args.chairs, n_mugs=args.mugs, seed=args.seed)
        elif args.command == "data" and args.data_command == "build":
            from .data import build_training_dataset
            ds = build_training_dataset(args.category, args.count, args.out, seed=args.seed,
                                        tau=args.tau, n_samples=args.samples,
                                        resolution=args.resolution, shapes_only=args.shapes_only,
                                        overwrite=args.overwrite)
            print(f"{len(ds)} {args.category} shapes in {args.out} "
                  f"({len(ds.train)} train, {len(ds.test)} test; configuration {ds.config_hash})")
    except ValueError as err:
        print(f"coalesce-lite: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("coalesce-lite: interrupted; nothing half-written is left, run the same command "
              "again to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
