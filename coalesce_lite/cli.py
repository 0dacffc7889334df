"""The ``coalesce-lite`` command line.

    coalesce-lite demo [--out DIR]
    coalesce-lite data build --category chair --count N --out DIR [--families F1,F2] [--balance joints]
    coalesce-lite data derive --baseline uneroded|whole --from DIR --out DIR2
    coalesce-lite train alignment|joints --category chair --data DIR [--epochs ...] [--out PATH]
                                         [--frame joint|object] [--alpha A] [--decoder imnet|local]
    coalesce-lite evaluate alignment|joints --data DIR [--model PATH] [--out FILE.json]
    coalesce-lite evaluate --category chair|mug --protocol gt|sine|jitter|mixed [--count N]
                           [--family F] [--no-baselines]
    coalesce-lite export CHECKPOINT [--out PATH]
    coalesce-lite student-edition [OUT]
    coalesce-lite assemble seat=a.obj back=b.ply leg=c.stl --category chair -o out.glb [--png out.png]
    coalesce-lite assemble seat=chair_a.obj#seat leg=chair_b.ply#leg --category chair -o out.obj
    coalesce-lite assemble --from chair_a.obj --category chair -o out.obj
"""
from __future__ import annotations

import argparse
import sys

from .settings import ALIGN_SAMPLES, LITE_TTO

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coalesce-lite", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="the course's main job: a gallery of generated and eroded "
                                       "shapes, and new shapes assembled from parts of different objects")
    demo.add_argument("--out", default="demo_output", help="output folder (default: %(default)s)")
    demo.add_argument("--chairs", type=int, default=4, help="number of chairs (default: %(default)s)")
    demo.add_argument("--mugs", type=int, default=4, help="number of mugs (default: %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="first seed (default: %(default)s)")
    demo.add_argument("--no-assembly", action="store_true",
                      help="skip assembling new shapes from parts of different objects")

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
    build.add_argument("--families", default="classic",
                       help="comma-separated design families to draw from (default: %(default)s; "
                            "see data_gen.FAMILIES)")
    build.add_argument("--balance", default="none", choices=["none", "joints"],
                       help="joints: give every joint (part label) an equal share of the "
                            "joint-focused samples (default: %(default)s)")

    derive = dsub.add_parser("derive", help="derive a trained baseline's dataset from the method's "
                             "(coalesce_lite.baselines)")
    derive.add_argument("--baseline", required=True, choices=["uneroded", "whole"],
                        help="uneroded: part points without erosion; whole: occupancy of the "
                             "entire shape")
    derive.add_argument("--from", dest="source", required=True, metavar="DIR",
                        help="the method's dataset (coalesce-lite data build)")
    derive.add_argument("--out", required=True, help="the new dataset folder")
    derive.add_argument("--overwrite", action="store_true",
                        help="rebuild a folder that holds another configuration")

    train = sub.add_parser("train", help="train the alignment or the joint synthesis network",
                           description="Train a network on a dataset built by 'coalesce-lite data "
                                       "build'; a checkpoint is saved after every epoch and the "
                                       "losses go to a CSV next to it.")
    train.add_argument("kind", choices=["alignment", "joints"])
    train.add_argument("--category", required=True, choices=["chair", "mug"])
    train.add_argument("--data", required=True, help="training dataset folder")
    train.add_argument("--config", default="lite", choices=["lite", "paper"],
                       help="network sizes (default: %(default)s)")
    train.add_argument("--epochs", type=int, nargs="+", default=None, metavar="N",
                       help="alignment: one count (default 20); joints: three counts, the "
                            "pretrain, mse and full stages (default 1 2 10)")
    train.add_argument("--queries", type=int, default=None,
                       help="joints: occupancy queries per shape per step (default 2048)")
    train.add_argument("--batch-size", type=int, default=None,
                       help="(default: 8 for alignment, as in the paper; 4 shapes for joints)")
    train.add_argument("--out", default=None,
                       help="checkpoint file (default: KIND_CATEGORY_CONFIG.pt, or the --resume file)")
    train.add_argument("--resume", default=None, metavar="PATH",
                       help="continue from this checkpoint")
    train.add_argument("--frame", default="joint", choices=["joint", "object"],
                       help="joints: the network's frame (default: %(default)s; the entire-shape "
                            "baseline uses object)")
    train.add_argument("--alpha", type=float, default=None,
                       help="joints: weight of L_match in stage iii (default: 0.2; 0 for the "
                            "entire-shape baseline)")
    train.add_argument("--decoder", default="imnet", choices=["imnet", "local"],
                       help="joints: the decoder (default: %(default)s, the paper's IM-NET; local "
                            "also sees features of the part points near each query)")
    train.add_argument("--lr-schedule", default=None, choices=["step", "constant"],
                       help="alignment: the learning rate, step (a tenth for the last quarter of "
                            "the epochs; the default) or constant (the paper's)")
    train.add_argument("--drop", nargs="+", default=None, metavar="PART=P",
                       help="alignment: part dropout, e.g. back=0.25 (a training chair loses its "
                            "back with probability 0.25 and is re-framed to the parts left)")
    train.add_argument("--mirror", type=float, default=None, metavar="P",
                       help="alignment: mirror augmentation, the probability that a training "
                            "shape is reflected across its plane of symmetry (x for chairs, z for "
                            "mugs), e.g. 0.5")
    train.add_argument("--seed", type=int, default=0, help="(default: %(default)s)")
    train.add_argument("--device", default="cpu", help="torch device (default: %(default)s)")
    train.add_argument("--threads", type=int, default=1,
                       help="torch CPU threads (default: %(default)s; on a machine shared with "
                            "other jobs one thread is often faster than two)")

    ev = sub.add_parser("evaluate", help="measure the networks, or the whole method, on held-out shapes",
                        description="With a kind: measure one trained network on a dataset's test "
                                    "split (alignment: translation and scale errors next to the "
                                    "mean-placement baseline; joints: IoU in the dilated joint "
                                    "volume for the network, the assembled shape and the eroded parts "
                                    "alone). With --protocol: assemble held-out shapes under the "
                                    "paper's protocols and write Chamfer and light field distances "
                                    "of every stage and baseline as CSV and Markdown.")
    ev.add_argument("kind", nargs="?", choices=["alignment", "joints"],
                    help="a network to evaluate on --data (leave out with --protocol)")
    ev.add_argument("--data", default=None, help="dataset folder (its category picks the model)")
    ev.add_argument("--model", default=None, metavar="PATH",
                    help="checkpoint to evaluate (default: the shipped pretrained network)")
    ev.add_argument("--split", default="test", choices=["test", "train"])
    ev.add_argument("--limit", type=int, default=None, help="only the first N shapes (joints)")
    ev.add_argument("--drop", nargs="+", default=None, metavar="PART=P",
                    help="alignment: take parts away first, e.g. back=1 (every back removed, "
                         "the shapes re-framed to the parts left)")
    ev.add_argument("--mirror", action="store_true",
                    help="alignment: average the network's answers for the parts and for their "
                         "mirror image (what assemble does by default)")
    ev.add_argument("--out", default=None, metavar="FILE", help="also write the results as JSON")
    ev.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: %(default)s)")
    ev.add_argument("--category", default=None, choices=["chair", "mug"], help="with --protocol")
    ev.add_argument("--protocol", default=None, choices=["gt", "sine", "jitter", "mixed"],
                    help="gt: ground-truth placement; sine: warped inputs and truth; jitter: "
                         "random global scale and translation of the inputs; mixed: parts of "
                         "different objects, no ground truth (also writes a PNG of the results)")
    ev.add_argument("--count", type=int, default=10, help="held-out shapes (default: %(default)s)")
    ev.add_argument("--seed", type=int, default=0, help="protocol seed (default: %(default)s)")
    ev.add_argument("--family", default="classic",
                    help="with --protocol: the design family of the test shapes (data_gen.FAMILIES; "
                         "default: %(default)s); results go to <category>-<family>_<protocol>.*")
    ev.add_argument("--no-baselines", action="store_true",
                    help="with --protocol: leave out the trained baselines (entire shape, with and "
                         "without latent optimisation; joints on un-eroded parts)")
    ev.add_argument("--distinct-samples", action="store_true",
                    help="with --protocol: assemble from 2048 distinct samples of every part instead of "
                         "sampling each at the training data's density (write them elsewhere with --results)")
    ev.add_argument("--results", default="results", metavar="DIR",
                    help="folder for <category>_<protocol>.csv and .md (default: %(default)s)")

    ex = sub.add_parser("export", help="strip a training checkpoint for shipping",
                        description="Copy a checkpoint without its optimizer state and stage-i "
                                    "decoder; by default into the package's pretrained folder, "
                                    "under the name load_pretrained looks for.")
    ex.add_argument("checkpoint")
    ex.add_argument("--out", default=None, help="destination (default: the shipped file)")

    se = sub.add_parser("student-edition", help="write the notebooks without their solutions, for a class",
                        description="Copy the course notebooks without the solution cells and without the "
                                    "stored outputs of the exercise cells (coalesce_lite.course). Put the "
                                    "folder next to notebooks/ (the default): notebook 09 reads ../results.")
    se.add_argument("out", nargs="?", default="student", help="output folder (default: %(default)s)")
    se.add_argument("--notebooks", default="notebooks", help="the course notebooks (default: %(default)s)")
    se.add_argument("--overwrite", action="store_true", help="replace notebooks the folder already holds")

    asm = sub.add_parser("assemble", help="assemble eroded parts into one mesh with the shipped networks",
                         description="Place the parts with the alignment network, synthesise the "
                                     "joints, optimise them at test time, extract and stitch: one "
                                     "mesh. The output is written only when the assembly succeeded. "
                                     "A part is either a mesh of that part alone, used as it is "
                                     "(PART=FILE: erode it beforehand), or a part of a whole "
                                     "labelled shape, eroded here as the training shapes were "
                                     "(PART=FILE#LABEL, --from FILE). Labelled shapes: an OBJ whose "
                                     "groups or objects are the parts (g seat), a PLY with a face "
                                     "property label, part or segment (numbered as the category "
                                     "lists its parts: chair back, seat, leg, arm; mug body, handle), "
                                     "a folder of part files named by part (seat.obj, leg.stl), or a "
                                     "mesh with a label file NAME_labels.txt next to it (a part name "
                                     "line, then a line of its face numbers from 1, per part).")
    asm.add_argument("parts", nargs="*", metavar="PART=FILE[#LABEL]",
                     help="a part name of the category and a mesh file trimesh reads "
                          "(OBJ, PLY, STL, OFF, GLB, ...) holding that part alone, already eroded, "
                          "e.g. seat=a.obj; or FILE#LABEL: the part LABEL of a labelled shape, "
                          "eroded here, e.g. seat=chair_a.obj#seat leg=chair_b.ply#leg")
    asm.add_argument("--from", dest="from_file", default=None, metavar="FILE",
                     help="take every part of this labelled shape (a file or folder as for "
                          "FILE#LABEL); parts given as PART=... replace its parts of that name")
    asm.add_argument("--category", required=True, choices=["chair", "mug"])
    asm.add_argument("-o", "--out", required=True,
                     help="output mesh; the format follows the extension (.obj .ply .stl .off .glb)")
    asm.add_argument("--png", default=None, help="also write a before/after picture (PNG)")
    asm.add_argument("--no-align", action="store_true",
                     help="keep the parts where they are (they must be placed in the normalised frame)")
    asm.add_argument("--no-mirror", action="store_true",
                     help="place the parts with the alignment network's single answer (the paper's) "
                          "instead of the mean of its answers for the parts and their mirror image")
    asm.add_argument("--align-samples", type=int, default=ALIGN_SAMPLES, metavar="N",
                     help="point samplings of every part whose placements are averaged "
                          "(default: %(default)s, as in the paper)")
    asm.add_argument("--distinct-samples", action="store_true",
                     help="sample 2048 distinct points of every part instead of sampling each at the "
                          "density of the training data (for comparison)")
    asm.add_argument("--tto-rounds", type=int, default=LITE_TTO.rounds, help="test-time optimisation rounds "
                                                               "(default: %(default)s; 0 skips it)")
    asm.add_argument("--resolution", type=int, default=128, help="joint grid (default: %(default)s)")
    asm.add_argument("--seed", type=int, default=0, help="(default: %(default)s)")
    asm.add_argument("--device", default="cpu", help="torch device (default: %(default)s)")
    return p


def _parse_drop(items):
    """``["back=0.25", ...]`` as ``{"back": 0.25}`` (None stays None); the names are checked later."""
    if items is None:
        return None
    out = {}
    for item in items:
        name, sep, rate = item.partition("=")
        try:
            out[name] = float(rate)
        except ValueError:
            sep = ""
        if not sep or not name:
            raise ValueError(f"--drop takes PART=PROBABILITY, e.g. back=0.25; got {item!r}")
    return out


def _part_files(items) -> dict:
    """``PART=FILE`` and ``PART=FILE#LABEL`` items as ``{part: (file, label or None)}``."""
    from pathlib import Path

    files = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise ValueError(f"parts are given as NAME=FILE or NAME=FILE#LABEL (e.g. seat=a.obj, "
                             f"seat=chair.obj#seat), got {item!r}")
        if name in files:
            raise ValueError(f"part {name!r} is given twice")
        label = None
        if "#" in path and not Path(path).exists():     # a file whose name has a '#' stays whole
            path, _, label = path.rpartition("#")
            if not path or not label:
                raise ValueError(f"{item!r}: NAME=FILE#LABEL needs a file before the '#' and a part "
                                 "label after it (e.g. seat=chair.obj#seat)")
        files[name] = (path, label)
    return files


def _assemble(args) -> int:
    from pathlib import Path

    import data_gen

    from .assembly import assemble
    from .meshio import WRITE_FORMATS, load_mesh, load_parts, save_mesh
    files = _part_files(args.parts)
    if not files and args.from_file is None:
        raise ValueError("no parts: give them as PART=FILE or PART=FILE#LABEL, or take every part "
                         "of a labelled shape with --from FILE")
    names = data_gen.PART_NAMES[args.category]
    unknown = [n for n in files if n not in names]
    if unknown:
        raise ValueError(f"unknown part name(s) {unknown} for a {args.category}: its parts are {list(names)}")
    for name, (path, label) in files.items():
        if label is not None and label not in names:
            raise ValueError(f"{name}={path}#{label}: unknown part label {label!r} for a "
                             f"{args.category}: its parts are {list(names)}")
    out = Path(args.out)
    if out.suffix.lower().lstrip(".") not in WRITE_FORMATS:
        raise ValueError(f"cannot write {out.name!r}: the output format follows the extension, one of "
                         + ", ".join("." + f for f in WRITE_FORMATS))
    if args.png is not None and Path(args.png).suffix.lower() != ".png":
        raise ValueError(f"--png must name a .png file, got {args.png!r}")
    # labelled shapes: each read and eroded once, however many of its parts are taken
    wanted = {}
    for path, label in files.values():
        if label is not None:
            wanted.setdefault(Path(path), set()).add(label)
    if args.from_file is not None:
        wanted[Path(args.from_file)] = None                     # all of its parts
    shapes = {path: load_parts(path, args.category, parts=None if labels is None else sorted(labels))
              for path, labels in wanted.items()}
    parts = dict(shapes[Path(args.from_file)]) if args.from_file is not None else {}
    for name, (path, label) in files.items():
        if label is None:
            parts[name] = load_mesh(path, f"part {name!r}")     # used as given: eroded already
        elif label not in shapes[Path(path)]:
            raise ValueError(f"{name}={path}#{label}: {Path(path).name!r} has no part {label!r} left "
                             f"after erosion; it has {sorted(shapes[Path(path)])}")
        else:
            parts[name] = shapes[Path(path)][label]
    if not parts:
        raise ValueError(f"{args.from_file!r} has no part left after erosion")
    result = assemble(parts, args.category, align=not args.no_align, align_mirror=not args.no_mirror,
                      align_samples=args.align_samples, training_density=not args.distinct_samples,
                      tto_rounds=args.tto_rounds,
                      resolution=args.resolution, seed=args.seed, device=args.device, progress=True)
    picture = None
    if args.png is not None:
        import matplotlib.pyplot as plt

        from . import viz
        picture = viz.assembly_figure(result, parts, category=args.category)
    save_mesh(result.mesh, out)
    if picture is not None:
        try:
            viz.save_png(picture, args.png)
        finally:
            plt.close(picture)
    for line in result.warnings:
        print(f"warning: {line}", file=sys.stderr)
    closed = "watertight" if result.mesh.is_watertight else "not watertight"
    print(f"assembled {len(parts)} part(s) of a {args.category}: {len(result.mesh.vertices)} vertices, "
          f"{len(result.mesh.faces)} faces, {closed} -> {out}" + (f", {args.png}" if args.png else ""))
    print("  " + ", ".join(f"{k} {v:.2f} s" for k, v in result.timings.items()))
    return 0


def _evaluate_protocol(args) -> int:
    from .evaluation import evaluate_protocol, write_results
    if args.kind is not None or args.data is not None:
        raise ValueError("--protocol evaluates the whole method on generated held-out shapes: "
                         "leave out the kind and --data")
    if args.category is None:
        raise ValueError("--protocol needs --category chair|mug")
    if args.drop is not None or args.mirror:
        raise ValueError("--drop and --mirror apply to evaluate alignment --data DIR; --protocol "
                         "places parts as assemble does (the mirrored second opinion included)")
    if args.count < 1:
        raise ValueError(f"--count must be at least 1, got {args.count}")
    methods = None
    if not args.no_baselines:
        from .baselines import baseline_methods
        methods = baseline_methods(args.category, seed=args.seed)
    result = evaluate_protocol(args.category, args.protocol, count=args.count, seed=args.seed,
                               progress=True, methods=methods, family=args.family,
                               training_density=not args.distinct_samples)
    csv_path, md_path = write_results(result, args.results)
    written = f"{csv_path} and {md_path}"
    if args.protocol == "mixed":             # no ground truth: the pictures are part of the result
        from .evaluation import render_stitched
        written = f"{csv_path}, {md_path} and {render_stitched(result, args.results)}"
    print(md_path.read_text(), end="")
    print(f"wrote {written}")
    return 0


def _evaluate(args) -> int:
    import json
    from pathlib import Path

    import torch

    if args.protocol is not None:
        return _evaluate_protocol(args)
    if args.distinct_samples:
        raise ValueError("--distinct-samples applies to --protocol (how assemble samples the parts); "
                         "evaluate alignment|joints --data DIR reads the dataset's own points")
    if args.kind is None or args.data is None:
        raise ValueError("evaluate needs a kind (alignment or joints) with --data DIR, "
                         "or --category and --protocol")

    from . import network_metrics
    from .checkpoint import load_checkpoint
    from .pretrained import load_pretrained
    from .training_data import open_training_dataset
    if args.threads < 1:
        raise ValueError(f"--threads must be at least 1, got {args.threads}")
    dataset = open_training_dataset(args.data)
    if args.model is None:
        model, meta = load_pretrained(args.kind, dataset.category)
    else:
        model, meta = load_checkpoint(args.model, kind=args.kind, category=dataset.category)
    threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        if args.kind == "alignment":
            result = network_metrics.evaluate_alignment(model, dataset, split=args.split,
                                                        drop=_parse_drop(args.drop),
                                                        mirror=args.mirror)
        else:
            if args.drop is not None or args.mirror:
                raise ValueError("--drop and --mirror apply to alignment only")
            result = network_metrics.evaluate_joints(model, dataset, split=args.split, limit=args.limit)
    finally:
        torch.set_num_threads(threads)
    summary = {k: v for k, v in result.items() if k != "per_shape"}
    if args.kind == "alignment":
        summary["mirror"] = bool(args.mirror)
    summary.update(category=dataset.category, model=args.model or "pretrained",
                   model_epoch=meta.get("epoch"), data_config_hash=dataset.config_hash)
    text = json.dumps(summary, indent=2)
    print(text)
    if args.out is not None:
        from data_gen.io import atomic_write
        full = dict(summary, per_shape=result.get("per_shape"))
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        atomic_write(Path(args.out), lambda f: f.write((json.dumps(full, indent=2) + "\n").encode()))
    return 0


def _train(args) -> int:
    from pathlib import Path
    from . import train
    from .training_data import open_training_dataset
    dataset = open_training_dataset(args.data)
    if dataset.category != args.category:
        raise ValueError(f"--category is {args.category}, but the dataset in {args.data} holds "
                         f"{dataset.category}s")
    out = Path(args.out if args.out is not None else
               args.resume if args.resume is not None else
               f"{args.kind}_{args.category}_{args.config}.pt")
    if out.exists() and (args.resume is None or Path(args.resume).resolve() != out.resolve()):
        raise ValueError(f"{out} exists: add --resume {out} to continue it, or choose another --out")
    if args.threads < 1:
        raise ValueError(f"--threads must be at least 1, got {args.threads}")
    batch_size = args.batch_size if args.batch_size is not None else (
        8 if args.kind == "alignment" else 4)
    common = dict(config=args.config, batch_size=batch_size, seed=args.seed,
                  device=args.device, out=out, resume=args.resume)
    import torch
    threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        if args.kind == "alignment":
            if args.epochs is not None and len(args.epochs) != 1:
                raise ValueError(f"--epochs takes one count for alignment, got {args.epochs}")
            if (args.queries is not None or args.alpha is not None or args.frame != "joint"
                    or args.decoder != "imnet"):
                raise ValueError("--queries, --alpha, --frame and --decoder apply to joints only")
            epochs = args.epochs[0] if args.epochs else train.DEFAULT_ALIGNMENT_EPOCHS
            run = train.train_alignment(dataset, epochs=epochs, drop=_parse_drop(args.drop),
                                        mirror=args.mirror or 0.0,
                                        lr_schedule=args.lr_schedule or "step", **common)
        else:
            if args.lr_schedule is not None or args.drop is not None or args.mirror is not None:
                raise ValueError("--lr-schedule, --drop and --mirror apply to alignment only")
            if args.epochs is not None and len(args.epochs) != 3:
                raise ValueError(f"--epochs takes three counts for joints (pretrain mse full), "
                                 f"got {args.epochs}")
            epochs = tuple(args.epochs) if args.epochs else train.DEFAULT_JOINT_EPOCHS
            queries = args.queries if args.queries is not None else train.DEFAULT_QUERIES
            alpha = args.alpha if args.alpha is not None else train.losses.ALPHA
            run = train.train_joints(dataset, epochs=epochs, queries=queries, frame=args.frame,
                                     alpha=alpha, decoder=args.decoder, **common)
    except KeyboardInterrupt:
        if out.exists():
            print(f"coalesce-lite: interrupted; {out} holds the last finished epoch: add "
                  f"--resume {out} to continue", file=sys.stderr)
        else:
            print("coalesce-lite: interrupted before the first epoch ended; nothing was saved",
                  file=sys.stderr)
        return 130
    finally:
        torch.set_num_threads(threads)
    last = run.history[-1] if run.history else None
    loss = f", last train loss {last['train_loss']:.4g}" if last else ""
    print(f"{args.kind} {args.category} ({args.config}): {len(run.history)} epochs{loss}; "
          f"checkpoint {out}, losses {out.with_suffix('.csv')}")
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "demo":
            from .demo import run_demo
            from .demo import MIXES
            run_demo(args.out, n_chairs=args.chairs, n_mugs=args.mugs, seed=args.seed,
                     mixes={} if args.no_assembly else MIXES)
        elif args.command == "data" and args.data_command == "build":
            from .data import build_training_dataset
            ds = build_training_dataset(args.category, args.count, args.out, seed=args.seed,
                                        tau=args.tau, n_samples=args.samples,
                                        resolution=args.resolution, shapes_only=args.shapes_only,
                                        overwrite=args.overwrite,
                                        families=tuple(f.strip() for f in args.families.split(",")),
                                        balance=args.balance)
            print(f"{len(ds)} {args.category} shapes in {args.out} "
                  f"({len(ds.train)} train, {len(ds.test)} test; configuration {ds.config_hash})")
        elif args.command == "data" and args.data_command == "derive":
            from .baselines import build_baseline_dataset
            ds = build_baseline_dataset(args.baseline, args.source, args.out,
                                        overwrite=args.overwrite)
            print(f"{len(ds)} {ds.category} shapes in {args.out} for the {args.baseline} baseline "
                  f"({len(ds.train)} train, {len(ds.test)} test; configuration {ds.config_hash})")
        elif args.command == "train":
            return _train(args)
        elif args.command == "evaluate":
            return _evaluate(args)
        elif args.command == "assemble":
            return _assemble(args)
        elif args.command == "export":
            from .pretrained import export_pretrained
            print(f"wrote {export_pretrained(args.checkpoint, args.out)}")
        elif args.command == "student-edition":
            from .course import student_edition
            written = student_edition(args.notebooks, args.out, overwrite=args.overwrite)
            print(f"wrote {len(written)} notebooks without solutions to {args.out}/")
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
