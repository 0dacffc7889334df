"""``python -m data_gen build --category chair --count N --out DIR [--seed S] [--families F,G]``

``--families classic,stool`` mixes design families (``data_gen.FAMILIES``;
default ``classic``, the original generator): each shape's family follows
from its seed (see :func:`data_gen.dataset.family_of`).

Builds (or resumes) a dataset of labelled shapes only: meshes, face labels and
styles, no points or occupancy samples (``coalesce-lite data build`` adds
those).
"""
from __future__ import annotations

import argparse
import sys

from .dataset import build_dataset
from .generate import CATEGORIES


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m data_gen",
                                description="procedural, part-labelled shapes")
    sub = p.add_subparsers(dest="command", required=True)
    build = sub.add_parser("build", help="build (or resume) a dataset of labelled shapes")
    build.add_argument("--category", required=True, choices=list(CATEGORIES))
    build.add_argument("--count", type=int, required=True, help="number of shapes")
    build.add_argument("--out", required=True, help="dataset folder")
    build.add_argument("--seed", type=int, default=0, help="seed of the first shape (default: %(default)s)")
    build.add_argument("--families", default="classic",
                       help="comma-separated design families to mix, e.g. classic,stool "
                            "(default: %(default)s)")
    build.add_argument("--overwrite", action="store_true",
                       help="rebuild a folder that holds a dataset of another configuration")
    build.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    families = tuple(f.strip() for f in args.families.split(",") if f.strip())
    try:
        ds = build_dataset(args.category, args.count, args.out, seed=args.seed,
                           overwrite=args.overwrite, progress=not args.quiet, families=families)
    except ValueError as err:
        print(f"python -m data_gen: error: {err}", file=sys.stderr)
        return 2
    print(f"{len(ds)} {args.category} shapes in {args.out} (train {len(ds.train)}, "
          f"test {len(ds.test)}, families {','.join(ds.family_options)}, config hash {ds.config_hash})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
