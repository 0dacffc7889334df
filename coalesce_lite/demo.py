"""``coalesce-lite demo``: the course in one command.

Part one, per shape: generate, label, erode and render a few chairs and mugs
(every shape goes through the stages in :data:`STAGES`; each stage adds a
gallery row and files).  Part two, the point of the course: new shapes
assembled from parts of *different* held-out objects with the shipped
networks (:data:`MIXES`: a chair whose back, seat and legs come from three
chairs, a mug whose handle comes from another mug), shown before and after,
with the time of every stage.

Written to ``out_dir``::

    gallery.png                    one row per (category, stage)
    assembly.png                   per mix: input parts, aligned + joint, after TTO, stitched
    meshes/chair_000.ply           labelled mesh: per-face colours and a "label" property
    meshes/chair_000_seat_eroded.ply   each eroded part on its own
    meshes/assembled_chair.ply     each assembled mix (also .glb)
    index.json                     every shape and mix: seeds, style, faces, files, timings
    README.txt                     what the files are

>>> from coalesce_lite.demo import run_demo
>>> result = run_demo("demo_output", n_chairs=1, n_mugs=1)   # doctest: +SKIP
"""
from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from data_gen.io import atomic_write

from ._checks import check_seed, check_tau

__all__ = ["run_demo", "DEMO_STAGES", "STAGES", "MIXES"]

GALLERY_PANEL = (320, 320)  # pixels per gallery panel
ASSEMBLY_PANEL = (300, 300)  # pixels per assembly.png panel

#: The assembled mixes: category -> part name -> generator seed of the object it comes from.
#: All seeds are held out (``seed % 5 == 4``): the shipped networks never saw these shapes.
MIXES = {
    "chair": {"back": 19, "seat": 44, "leg": 59},
    "mug": {"body": 4, "handle": 9},
}


@dataclass
class DemoShape:
    """One generated shape and what the stages made of it."""

    name: str                   # "chair_000"
    category: str
    seed: int
    shape: object               # data_gen.LabeledShape
    panels: dict = field(default_factory=dict)   # stage -> (image, title)
    files: dict = field(default_factory=dict)    # stage -> list of relative paths
    results: dict = field(default_factory=dict)  # stage -> stage output (e.g. eroded parts)


# ----------------------------------------------------------------------------- writing

def _write_atomic(path: Path, data: bytes) -> None:
    atomic_write(path, lambda f: f.write(data))


def _coloured_ply(mesh, colors_rgb, labels=None) -> bytes:
    """Binary PLY bytes of ``mesh`` with per-face RGB colours (and labels)."""
    import trimesh

    out = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    rgba = np.concatenate([colors_rgb, np.full((len(colors_rgb), 1), 255, np.uint8)], axis=1)
    out.visual.face_colors = rgba
    if labels is not None:
        out.face_attributes["label"] = np.asarray(labels, dtype=np.int32)
    return out.export(file_type="ply", include_attributes=labels is not None)


def _check_out_dir(out_dir) -> Path:
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out_dir {str(out)!r} is a file, not a folder")
    try:
        (out / "meshes").mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".write-test.", dir=out / "meshes")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise ValueError(f"out_dir {str(out)!r} is not writable: {err.strerror or err}") from None
    return out


# ----------------------------------------------------------------------------- stages
# A stage is a function (DemoShape, out: Path, options: dict) -> None that may
# set item.panels[stage], item.files[stage] and item.results[stage].

def _stage_shape(item: DemoShape, out: Path, options: dict) -> None:
    from . import viz

    s = item.shape
    table = np.array([np.round(np.asarray(viz.part_color(n)) * 255) for n in s.part_names], np.uint8)
    rel = f"meshes/{item.name}.ply"
    _write_atomic(out / rel, _coloured_ply(s.mesh, table[s.face_labels], s.face_labels))
    item.files["shape"] = [rel]
    styles = ", ".join(f"{k}: {v}" for k, v in s.style.items())
    title = f"{item.category} {item.seed}\n{styles}" if styles else f"{item.category} {item.seed}"
    item.panels["shape"] = (viz.render_shape(s.mesh, s.face_labels, s.part_names, size=GALLERY_PANEL),
                            title)


def _stage_erode(item: DemoShape, out: Path, options: dict) -> None:
    from . import viz
    from .erosion import erode

    s, tau = item.shape, options["tau"]
    parts = {n: m for n, m in erode(s.mesh, s.face_labels, s.part_names, tau=tau).items()
             if m is not None and len(m.faces)}
    item.results["erode"] = parts
    files = []
    for name in sorted(parts):
        rgb = np.round(np.asarray(viz.part_color(name)) * 255).astype(np.uint8)
        rel = f"meshes/{item.name}_{name}_eroded.ply"
        _write_atomic(out / rel, _coloured_ply(parts[name], np.tile(rgb, (len(parts[name].faces), 1))))
        files.append(rel)
    item.files["erode"] = files
    item.panels["erode"] = (viz.render_parts(parts, size=GALLERY_PANEL),
                            f"{item.category} {item.seed} eroded\n(tau {tau:g}, loops in black)")


#: The demo's stages in order: (name, function, gallery-row label).
DEMO_STAGES = STAGES = [
    ("shape", _stage_shape, "labelled shapes"),
    ("erode", _stage_erode, "eroded parts and boundary loops"),
]


# ----------------------------------------------------------------------------- gallery

def _gallery(items: list, out: Path) -> Path:
    import matplotlib.pyplot as plt

    from . import viz

    by_cat = {}
    for it in items:
        by_cat.setdefault(it.category, []).append(it)
    ncols = max(len(v) for v in by_cat.values())
    images, titles = [], []
    for cat_items in by_cat.values():
        for stage, _, _ in STAGES:
            row = [it.panels[stage] for it in cat_items if stage in it.panels]
            if not row:
                continue
            row += [(None, "")] * (ncols - len(row))  # empty panels
            images += [im for im, _ in row]
            titles += [t for _, t in row]
    fig = viz.show_grid(images, titles=titles, ncols=ncols)
    try:
        return viz.save_png(fig, out / "gallery.png")
    finally:
        plt.close(fig)


def _readme(items: list, options: dict, assemblies: list = ()) -> str:
    lines = [
        "coalesce-lite demo output",
        "=========================",
        "",
        f"{len(items)} procedural shapes (seed {options['seed']} onwards), each labelled by part,",
        f"then eroded: every part loses the surface within tau = {options['tau']:g} (a fraction of the",
        "bounding-box diagonal) of the other parts, leaving open parts with boundary loops.",
        "",
        "gallery.png                    one row per category and stage",
        "meshes/<name>.ply              watertight labelled mesh; per-face RGB colours (the course",
        "                               palette) and an integer face property 'label'",
        "meshes/<name>_<part>_eroded.ply  one eroded (open) part, in that part's colour",
        "index.json                     per shape: category, seed, style, face count, files",
        "",
        "Shapes:",
    ]
    for it in items:
        style = ", ".join(f"{k}={v}" for k, v in it.shape.style.items())
        lines.append(f"  {it.name}: seed {it.seed}, {style}")
    if assemblies:
        lines += ["", "Assembled from parts of different held-out objects with the shipped networks",
                  "(alignment, joint synthesis, test-time optimisation, marching cubes, stitching):",
                  "assembly.png                   per mix: input parts, aligned + network joint,",
                  "                               after test-time optimisation, stitched mesh",
                  "meshes/assembled_<cat>.ply/.glb  the assembled mesh"]
        for a in assemblies:
            lines.append(f"  {a['category']}: {a['origin']} ({'watertight' if a['watertight'] else 'not watertight'})")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- assembly

def _assemble_mixes(mixes: dict, inputs: dict, out: Path, progress: bool) -> list:
    import matplotlib.pyplot as plt

    from . import viz
    from .assembly import assemble
    from .meshio import save_mesh

    done, images, titles = [], [], []
    for category, sources in mixes.items():
        parts = inputs[category]
        result = assemble(parts, category, progress=progress)
        files = []
        for ext in ("ply", "glb"):
            rel = f"meshes/assembled_{category}.{ext}"
            save_mesh(result.mesh, out / rel)
            files.append(rel)
        row, row_titles = viz.assembly_panels(result, parts, category=category, size=ASSEMBLY_PANEL)
        origin = ", ".join(f"{n} of {category} {seed}" for n, seed in sources.items())
        images += row
        titles += [f"{category}: {t}" for t in row_titles]
        done.append({"category": category, "sources": dict(sources), "origin": origin, "files": files,
                     "faces": int(len(result.mesh.faces)), "watertight": bool(result.mesh.is_watertight),
                     "timings": {k: round(float(v), 3) for k, v in result.timings.items()},
                     "warnings": list(result.warnings)})
    fig = viz.show_grid(images, titles=titles, ncols=4)
    try:
        viz.save_png(fig, out / "assembly.png")
    finally:
        plt.close(fig)
    return done


# ----------------------------------------------------------------------------- main job

def run_demo(out_dir, n_chairs: int = 4, n_mugs: int = 4, seed: int = 0, *, tau: float = 0.05,
             mixes=MIXES, progress: bool = True, verbose: bool = True) -> dict:
    """Generate, erode and render chairs and mugs; assemble new ones from parts of different objects.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created if missing).  Files in it are replaced atomically.
    n_chairs, n_mugs : int
        How many of each (>= 0, not both 0).  Shape ``i`` of a category uses
        ``data_gen.generate(category, seed + i)``.
    seed : int
        First seed.
    tau : float
        Erosion radius as a fraction of the bounding-box diagonal.
    mixes : dict, default :data:`MIXES`
        category -> part name -> generator seed: the shapes assembled from parts of different
        objects with the shipped networks (about 10-20 s each); ``{}`` or None skips them.
    progress : bool
        Show a tqdm progress bar (on stderr).
    verbose : bool
        Print a short summary of what was written, with timings.

    Returns
    -------
    result : dict
        ``"out_dir"`` (Path), ``"gallery"``, ``"index"``, ``"readme"`` (Paths),
        ``"meshes"`` and ``"parts"`` (lists of Paths), ``"shapes"`` (the index
        entries), ``"assemblies"`` (per mix: sources, files, watertight, timings per
        stage, warnings), ``"assembly_png"`` (Path or None) and ``"timings"`` (seconds
        per stage plus ``"total"``).

    Raises
    ------
    ValueError
        If a count is negative or not an integer, both are 0 (and there is no mix),
        a mix names a part its object lacks, or ``out_dir`` is a file or cannot be written.

    Examples
    --------
    >>> r = run_demo("demo_output", n_chairs=1, n_mugs=1, progress=False)  # doctest: +SKIP
    >>> sorted(p.name for p in r["meshes"])                                 # doctest: +SKIP
    ['chair_000.ply', 'mug_000.ply']
    """
    t_start = time.perf_counter()
    counts = {}
    for category, n in (("chair", n_chairs), ("mug", n_mugs)):
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)):
            raise ValueError(f"n_{category}s must be an integer, got {n!r}")
        if n < 0:
            raise ValueError(f"n_{category}s must be >= 0, got {n}")
        counts[category] = int(n)
    mixes = dict(mixes or {})
    for category, sources in mixes.items():
        if category not in ("chair", "mug") or not isinstance(sources, dict) or not sources:
            raise ValueError(f"mixes must map 'chair'/'mug' to a non-empty dict of part name -> seed, "
                             f"got {category!r}: {sources!r}")
    if sum(counts.values()) == 0 and not mixes:
        raise ValueError("nothing to do: n_chairs and n_mugs are both 0 and there is no mix")
    seed = check_seed(seed)
    options = {"tau": check_tau(tau), "seed": seed}
    from .assembly import parts_from
    mix_inputs = {category: parts_from(category, sources) for category, sources in mixes.items()}
    out = _check_out_dir(out_dir)

    import data_gen
    from tqdm.auto import tqdm

    jobs = [(cat, seed + i, f"{cat}_{i:03d}") for cat, n in counts.items() for i in range(n)]
    timings = {"generate": 0.0} | {name: 0.0 for name, _, _ in STAGES}
    items = []
    bar = tqdm(total=len(jobs) * (1 + len(STAGES)), desc="demo", unit="step", disable=not progress)
    try:
        for category, shape_seed, name in jobs:
            bar.set_postfix_str(name)
            t = time.perf_counter()
            item = DemoShape(name, category, shape_seed, data_gen.generate(category, shape_seed))
            timings["generate"] += time.perf_counter() - t
            bar.update()
            for stage, run, _ in STAGES:
                t = time.perf_counter()
                run(item, out, options)
                timings[stage] += time.perf_counter() - t
                bar.update()
            items.append(item)
    finally:
        bar.close()

    t = time.perf_counter()
    gallery = _gallery(items, out) if items else None
    timings["gallery"] = time.perf_counter() - t

    t = time.perf_counter()
    assemblies = _assemble_mixes(mixes, mix_inputs, out, progress) if mixes else []
    timings["assembly"] = time.perf_counter() - t

    entries = []
    for it in items:
        s = it.shape
        entries.append({
            "name": it.name, "category": it.category, "seed": it.seed, "style": dict(s.style),
            "parts": s.present_parts, "faces": int(len(s.mesh.faces)),
            "files": {stage: list(files) for stage, files in it.files.items()},
        })
    index = {"tau": options["tau"], "first_seed": seed, "stages": [name for name, _, _ in STAGES],
             "gallery": "gallery.png" if gallery else None, "shapes": entries,
             "assembly": "assembly.png" if assemblies else None, "assemblies": assemblies}
    _write_atomic(out / "index.json", (json.dumps(index, indent=2) + "\n").encode("utf-8"))
    _write_atomic(out / "README.txt", _readme(items, options, assemblies).encode("utf-8"))
    timings["total"] = time.perf_counter() - t_start

    meshes = [out / f for it in items for f in it.files.get("shape", [])]
    parts = [out / f for it in items for f in it.files.get("erode", [])]
    if verbose:
        per_stage = ", ".join(f"{k} {v:.1f} s" for k, v in timings.items() if k != "total")
        plural = lambda n, word: f"{n} {word}" + ("" if n == 1 else "s")  # noqa: E731
        print(f"coalesce-lite demo: {plural(counts['chair'], 'chair')}, {plural(counts['mug'], 'mug')} -> {out}")
        print(f"  gallery.png, index.json, README.txt, {len(meshes)} labelled meshes, "
              f"{len(parts)} eroded parts in meshes/")
        for a in assemblies:
            closed = "watertight" if a["watertight"] else "not watertight"
            print(f"  assembled {a['category']} ({a['origin']}): {a['faces']} faces, {closed}, "
                  f"{len(a['warnings'])} warnings -> {a['files'][0]}")
            print("    " + ", ".join(f"{k} {v:.2f} s" for k, v in a["timings"].items()))
        if assemblies:
            print("  assembly.png: input parts, aligned + joint, after TTO, stitched")
        print(f"  took {timings['total']:.1f} s ({per_stage})")
    return {"out_dir": out, "gallery": gallery, "index": out / "index.json",
            "readme": out / "README.txt", "meshes": meshes, "parts": parts,
            "shapes": entries, "assemblies": assemblies,
            "assembly_png": out / "assembly.png" if assemblies else None, "timings": timings}
