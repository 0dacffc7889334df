"""The public entry point: eroded parts in, one assembled mesh out (paper 3.1-3.4 and the supplement).

:func:`assemble` chains the stages of the library for one input:

1. **check** the input (see *Bad input* below);
2. **sample** 2048 surface points per part (:func:`part_points`), sorted by
   distance to the part's open boundary, so that the first 512 are the ones
   nearest the joint, as :func:`coalesce_lite.erosion.erode_points` sorts
   them for the networks (there the distance is to the segmentation
   boundary, which lies ``tau`` beyond the cut: the same order), each part at
   the density of the training data (:func:`part_clouds` with
   ``kept=settings.KEPT_AREA[category]``: a small part, such as a mug's handle,
   repeats some of its samples, as it does there);
3. **align** (``align=True``): normalise every part on its own
   (:func:`coalesce_lite.nn.alignment.normalize_parts`) and place it with the
   alignment network; the predicted scale and translation are applied to the
   part mesh too. By default (``align_mirror=True``, beyond the paper) the
   network's answer is averaged with its answer for the parts' mirror image,
   reflected back (:meth:`coalesce_lite.nn.alignment.AlignmentNet.place`).
   Parts of different objects may come at any size, so the network first
   places 2048 distinct samples of each part, and the parts are then sampled
   again at the training density of their areas at that placement and placed
   from those.
   With ``align=False`` the parts keep the placement they were given (the
   paper's ground-truth-aligned protocol);
4. **raw joint**: the joint network's joint for the placed parts
   (:func:`coalesce_lite.extraction.extract_joint`);
5. **optimise** (``tto_rounds > 0``): test-time optimisation of the part
   transforms and the decoder (:func:`coalesce_lite.tto.test_time_optimize`,
   on a copy of the network), the part meshes follow their points; 10 rounds
   (the paper: 25) with step sizes a tenth (transforms) and 0.3 (decoder) of the
   paper's, and steps that raise the objective undone, chosen on training shapes
   (:data:`coalesce_lite.settings.LITE_TTO`, :data:`TTO_DEFAULTS`): the paper's
   made the results worse;
6. **optimised joint**: extraction with the optimised network;
7. **stitch** the part meshes and the joint into one mesh
   (:func:`coalesce_lite.stitching.stitch`: seams, caps, then the exact union of
   closed pieces that overlap, and a count of the self-intersections left).

Everything a notebook shows is kept in :class:`Assembly`: the stages, the
per-part transforms (alignment and TTO composed), the wall time of every
stage and the warnings. Same input and seed, same output.

Conventions
-----------
- A part's transform maps its input mesh to its assembled place:
  ``assembled = input * scale + translation`` (uniform scale).
- Threads: unless the environment variable ``OMP_NUM_THREADS`` is set (the
  caller's choice), torch runs with one thread inside :func:`assemble` and the
  previous count is restored on return. On this shared 2-core machine one
  thread is as fast as two at best and much faster when the other core is busy
  (``tests/conftest.py``), and one thread keeps results bit-identical.
- Bad input raises ValueError naming the problem: ``parts`` not a non-empty
  mapping, a part name the category does not have, a value that is not a
  ``trimesh.Trimesh``, a mesh without faces, NaN or infinite vertices, a part
  whose bounding box has zero size. Size and position: with ``align=True``
  every part is normalised before the alignment network places it, so any
  size and any position are accepted (a part a thousand times too large or
  far away is placed like the same part at the right size). With
  ``align=False`` the parts must already lie in the normalised frame the
  networks know (the object inside [-0.5, 0.5]^3): a part with a vertex
  outside [-1, 1]^3 is refused.
- Stitching trouble (unmatched loops, a fallback to the unstitched joint, caps
  over loops that no seam closes), an empty joint and skipped steps are
  warnings in :attr:`Assembly.warnings`, never exceptions.

>>> import data_gen
>>> from coalesce_lite import erode
>>> mug = data_gen.generate("mug", 4)                                  # a held-out mug
>>> parts = erode(mug.mesh, mug.face_labels, mug.part_names)
>>> result = assemble(parts, "mug", align=False, tto_rounds=2, resolution=64)   # doctest: +SKIP
>>> sorted(result.timings)                                             # doctest: +SKIP
['align', 'check', 'optimized_joint', 'raw_joint', 'sample', 'stitch', 'tto']
"""
from __future__ import annotations

import itertools
import os
import time
from collections.abc import Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import trimesh

from ._checks import check_device, check_positive_int, check_seed
from .metrics import loop_distances, loop_gaps, piece_labels
from .nn import check_network
from .settings import ALIGN_SAMPLES, KEPT_AREA, LITE_TTO, N_LOCAL, N_POINTS, N_SURFACE
from .erosion import MIN_POINTS, boundary_loops, drop_fragments
from .surface import boundary_distance

__all__ = ["Assembly", "assemble", "tto_settings", "ASSEMBLY_STAGES", "STAGES", "part_points", "part_clouds",
           "parts_from", "loop_gaps", "loop_distances", "N_POINTS", "N_LOCAL", "MAX_COORDINATE",
           "TTO_DEFAULTS"]

# N_POINTS (points per part fed to the networks) and N_LOCAL (the local-branch prefix, nearest the
# joint) come from coalesce_lite.settings; loop_gaps and loop_distances from coalesce_lite.metrics.
#: With ``align=False``, every vertex must lie inside [-MAX_COORDINATE, MAX_COORDINATE]^3.
MAX_COORDINATE = 1.0
#: The stages timed, in order (``Assembly.timings``).
ASSEMBLY_STAGES = STAGES = ("check", "sample", "align", "raw_joint", "tto", "optimized_joint", "stitch")


@dataclass
class Assembly:
    """What :func:`assemble` returns.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The final mesh: the placed parts, the stitched joint and the seam rings
        (or the parts and the unstitched joint when stitching fell back); loops that
        no seam closes are capped (``stitch.caps``, one warning each), and closed pieces
        that overlap are united into one solid (``stitch.stats["pieces_before_union"]``
        counts the pieces before; see :class:`~coalesce_lite.stitching.StitchResult`
        on what that means for *joined*).
    joint_mesh : trimesh.Trimesh
        The joint as it went into ``mesh`` (cut and blended when stitched; may be empty).
    transforms : dict of str to dict
        Per present part ``{"scale": float, "translation": (3,) float64}``, alignment and
        test-time optimisation composed: ``assembled = input * scale + translation``.
    stages : dict
        ``"aligned"``: dict of part name to the placed part mesh (before TTO);
        ``"raw_joint"``: the joint of the network before TTO;
        ``"optimized_joint"``: the joint after TTO (the raw joint when TTO was skipped);
        ``"stitched"``: the stitched mesh (``mesh``).
    timings : dict of str to float
        Wall seconds of every stage: "check", "sample", "align", "raw_joint", "tto",
        "optimized_joint", "stitch" (0.0 for a skipped one), and "total".
    warnings : list of str
        Skipped steps, an empty joint, stitching trouble; one line each.
    parts : dict of str to trimesh.Trimesh
        The part meshes in their final (assembled) placement.
    tto : TTOResult or None
        The test-time optimisation's result (objective history for plots), None when skipped.
    stitch : StitchResult or None
        The stitching's result (loop matching, statistics), None when there was no joint.
    """

    mesh: trimesh.Trimesh
    joint_mesh: trimesh.Trimesh
    transforms: dict
    stages: dict
    timings: dict
    warnings: list
    parts: dict = field(default_factory=dict)
    tto: object = None
    stitch: object = None

    def pieces(self) -> list:
        """The connected pieces of :attr:`mesh`, largest first, and the parts each one holds.

        A watertight result can still be several closed pieces (a part capped apart from its
        joint, a joint sheet on its own): this says which. The pieces are those of
        :func:`coalesce_lite.metrics.piece_count` (faces over shared edges, coincident
        vertices welded), so ``len(result.pieces()) == piece_count(result.mesh)``.

        Returns
        -------
        list of (int, list of str)
            Per piece: its face count and the names of the parts with a vertex on it
            (empty for a piece of joint only).
        """
        from scipy.spatial import cKDTree

        mesh = self.mesh
        if len(mesh.faces) == 0:
            return []
        labels = piece_labels(mesh)
        vertex_piece = np.full(len(mesh.vertices), -1)
        vertex_piece[np.asarray(mesh.faces).ravel()] = np.repeat(labels, 3)
        tree = cKDTree(np.asarray(mesh.vertices))
        holds = {}
        for name, part in self.parts.items():
            _, index = tree.query(np.asarray(part.vertices))
            for piece in np.unique(vertex_piece[index]):
                holds.setdefault(int(piece), []).append(name)
        sizes = np.bincount(labels)
        return [(int(sizes[k]), holds.get(int(k), [])) for k in np.argsort(-sizes, kind="stable")]


# ----------------------------------------------------------------------------- checks

def _check_category(category) -> tuple:
    import data_gen
    if category not in data_gen.CATEGORIES:
        raise ValueError(f"category must be one of {list(data_gen.CATEGORIES)}, got {category!r}")
    return tuple(data_gen.PART_NAMES[category])


def _check_parts(parts, names: tuple, align: bool) -> dict:
    if not isinstance(parts, Mapping):
        raise ValueError(f"parts must be a dict of part name to trimesh.Trimesh, got {type(parts).__name__}")
    if len(parts) == 0:
        raise ValueError(f"parts is empty: give at least one of the parts {list(names)}")
    unknown = [k for k in parts if k not in names]
    if unknown:
        raise ValueError(f"unknown part name(s) {unknown}: the category's parts are {list(names)}")
    out = {}
    for name in names:                                      # category order
        if name not in parts:
            continue
        mesh = parts[name]
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"part {name!r} must be a trimesh.Trimesh, got {type(mesh).__name__}")
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces)
        if len(faces) == 0 or len(verts) == 0:
            raise ValueError(f"part {name!r} is empty: its mesh has no faces")
        if not np.isfinite(verts).all():
            bad = int((~np.isfinite(verts)).any(axis=1).sum())
            raise ValueError(f"part {name!r} has {bad} vertices with NaN or infinite coordinates")
        used = verts[np.unique(faces)]
        if not np.linalg.norm(used.max(axis=0) - used.min(axis=0)) > 1e-9 or not mesh.area > 0:
            raise ValueError(f"part {name!r} is degenerate: its faces have zero size")
        if not align and np.abs(used).max() > MAX_COORDINATE:
            raise ValueError(
                f"part {name!r} reaches {np.abs(used).max():.3g} from the origin, outside the normalised "
                f"frame [-{MAX_COORDINATE:g}, {MAX_COORDINATE:g}]^3 that align=False needs (the parts "
                "of a normalised object lie in [-0.5, 0.5]^3); pass align=True to have it placed")
        out[name] = trimesh.Trimesh(verts.copy(), faces.astype(np.int64).copy(), process=False)
    return out


def _check_model(model, category: str):
    from .pretrained import load_pretrained

    if model is None:
        return load_pretrained("alignment", category)[0], load_pretrained("joints", category)[0]
    if not isinstance(model, (tuple, list)) or len(model) != 2:
        raise ValueError("model must be None (the shipped networks) or a pair (alignment network, "
                         f"joint network), got {type(model).__name__}")
    alignment, joints = model
    return (check_network(alignment, "alignment", category, "model[0]"),
            check_network(joints, "joints", category, "model[1]"))


@contextmanager
def _threads():
    """One torch thread unless OMP_NUM_THREADS says otherwise; the old count restored."""
    import torch
    old = torch.get_num_threads()
    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(old)


# ----------------------------------------------------------------------------- points

def part_points(mesh, n: int = N_POINTS, seed=0, distinct=None):
    """Surface samples of one eroded part, sorted by distance to its open boundary.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        An eroded part (open along its cut, :func:`coalesce_lite.erosion.erode`).
    n : int, default 2048
    seed : int or sequence of int, seeds the sampling (``numpy.random.default_rng(seed)``)
    distinct : int, optional
        Draw the ``n`` points from this many distinct surface samples, with replacement, when it
        is below ``n``: the way :func:`~coalesce_lite.erosion.erode_points` draws a small part's
        points from the few dense samples of the whole shape that fall on it. ``None`` (default)
        or ``>= n``: ``n`` distinct samples.

    Returns
    -------
    points : (n, 3) float32, ascending distance to the open boundary (first = nearest)
    normals : (n, 3) float32, unit face normals of the samples
    distance : (n,) float64, the distances (``inf`` when the mesh has no open boundary:
        then the samples keep their drawing order)

    Examples
    --------
    >>> box = trimesh.creation.box()
    >>> open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)   # two faces removed
    >>> p, nrm, d = part_points(open_box, 256)
    >>> p.shape, bool(np.all(np.diff(d) >= 0))
    ((256, 3), True)
    >>> p, _, _ = part_points(open_box, 256, distinct=64)        # 256 points, 64 of them distinct
    >>> len(np.unique(p, axis=0)) <= 64
    True
    """
    n = check_positive_int(n, "n")
    m = n if distinct is None else min(check_positive_int(distinct, "distinct"), n)
    rng = np.random.default_rng(seed)
    points, face_index = trimesh.sample.sample_surface(mesh, m, seed=rng)
    if m < n:
        pick = rng.choice(m, size=n, replace=True)
        points, face_index = points[pick], face_index[pick]
    normals = np.asarray(mesh.face_normals)[face_index]
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    loops = boundary_loops(mesh)
    if loops:
        segments = np.concatenate([np.stack([verts[lp], verts[np.roll(lp, -1)]], axis=1) for lp in loops])
        distance = boundary_distance(points, segments)
        order = np.argsort(distance, kind="stable")
        points, normals, distance = points[order], normals[order], distance[order]
    else:
        distance = np.full(n, np.inf)
    return points.astype(np.float32), normals.astype(np.float32), distance


def part_clouds(parts, names, seed=0, draw: int = 0, kept=None, scale=None, distances: bool = False):
    """The network inputs of placed part meshes: :func:`part_points` of each, in part order.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Keyed by some of ``names``; the others are absent.
    names : sequence of str
        The category's part names, in label order.
    seed : int
        Part ``i`` is sampled with seed ``[seed, i]``.
    draw : int >= 0, default 0
        Another independent sampling of the same parts: seed ``[seed, i, draw]`` for
        ``draw > 0`` (:func:`assemble`'s ``align_samples`` averages the placements of several).
    kept : float in (0, 1], optional
        Sample each part at the density of the training data: the parts are taken to be this
        share of a whole shape's surface, which ``N_SURFACE`` samples cover, so part ``i`` gets
        ``N_SURFACE * kept * area_i / area(parts)`` distinct samples, at least ``MIN_POINTS``
        (32, the fewest with which the training data keeps a part; :func:`part_points`'
        ``distinct``). ``settings.KEPT_AREA[category]`` for eroded parts (what :func:`assemble`
        passes), 1 for un-eroded ones. ``None`` (default): ``N_POINTS`` distinct samples of every
        part.
    scale : (P,) array_like of float > 0, optional
        With ``kept``: the scale each part will have in the assembled shape, so that part ``i``'s
        area counts ``scale[i] ** 2`` times (:func:`assemble` passes the alignment network's
        first placement: parts of different objects may come at any size). Default: the parts'
        areas as given.
    distances : bool, default False
        Also return each point's distance to its part's open boundary.

    Returns
    -------
    points, normals : (P, N_POINTS, 3) float32, zeros for absent parts
    present : (P,) bool
    sorted : (P,) bool
        Whether the part has an open boundary, so that its points are sorted toward a joint.
    distance : (P, N_POINTS) float64, only with ``distances=True``
        In the units of the meshes as given, ascending within a block; ``inf`` for absent parts
        and parts without an open boundary (test-time optimisation's ``match="nearest"``).
    """
    distinct = {}
    if kept is not None:
        if isinstance(kept, bool) or not isinstance(kept, (int, float, np.floating)) or not 0 < kept <= 1:
            raise ValueError(f"kept must be a share of the surface in (0, 1] (or None), got {kept!r}")
        factor = np.ones(len(names)) if scale is None else np.asarray(scale, dtype=np.float64)
        if factor.shape != (len(names),) or not np.all(np.isfinite(factor) & (factor > 0)):
            raise ValueError(f"scale must hold {len(names)} positive numbers, one per part name, got {scale!r}")
        areas = {name: float(parts[name].area) * factor[i] ** 2 for i, name in enumerate(names) if name in parts}
        total = sum(areas.values())
        distinct = {name: max(MIN_POINTS, int(round(N_SURFACE * kept * a / total)))
                    for name, a in areas.items() if total > 0}
    P = len(names)
    points = np.zeros((P, N_POINTS, 3), np.float32)
    normals = np.zeros((P, N_POINTS, 3), np.float32)
    present = np.zeros(P, bool)
    sorted_ = np.zeros(P, bool)
    distance = np.full((P, N_POINTS), np.inf)
    for i, name in enumerate(names):
        if name in parts:
            draw_seed = [seed, i] if draw == 0 else [seed, i, draw]
            points[i], normals[i], distance[i] = part_points(parts[name], N_POINTS, seed=draw_seed,
                                                             distinct=distinct.get(name))
            present[i], sorted_[i] = True, np.isfinite(distance[i, 0])
    if distances:
        return points, normals, present, sorted_, distance
    return points, normals, present, sorted_


def parts_from(category: str, sources) -> dict:
    """Eroded parts taken from different generated objects: ``{name: seed}`` in, ``{name: mesh}`` out.

    Each part is cut out of its own object (``data_gen.generate(category, seed)``) and eroded
    there (:func:`coalesce_lite.erosion.erode`, the category's tau), so it arrives where it was
    in that object: what :func:`assemble` with ``align=True`` expects from parts of different
    objects.

    Parameters
    ----------
    category : {"chair", "mug"}
    sources : dict of str to int
        Part name -> generator seed (held-out seeds have ``seed % 5 == 4``).

    Returns
    -------
    dict of str to trimesh.Trimesh

    Raises
    ------
    ValueError
        Unknown category or part name, a bad seed, an object that lacks the part.

    Examples
    --------
    >>> parts = parts_from("mug", {"body": 4, "handle": 9})
    >>> sorted(parts)
    ['body', 'handle']
    """
    import data_gen

    from .erosion import erode

    names = _check_category(category)
    if not isinstance(sources, Mapping) or not sources:
        raise ValueError(f"sources must be a non-empty dict of part name -> seed, got {sources!r}")
    parts = {}
    for name, seed in sources.items():
        if name not in names:
            raise ValueError(f"unknown part name {name!r}: the category's parts are {list(names)}")
        shape = data_gen.generate(category, check_seed(seed))
        if name not in shape.present_parts:
            raise ValueError(f"{category} {seed} has no {name!r}: choose another seed")
        parts[name] = erode(shape.mesh, shape.face_labels, shape.part_names)[name]
    return parts


# ----------------------------------------------------------------------------- the pipeline

_TTO_OPTIONS = ("lr_transform", "lr_decoder", "betas", "lam", "n", "schedule", "patience", "tol",
                "step_rule", "match")
#: The TTO settings ``assemble`` uses unless told otherwise (with ``LITE_TTO.rounds``, 10 rounds): a
#: tenth of the paper's step for the transforms (0.002), 0.3 of its 1e-4 for the decoder, and steps
#: that raise h undone. Chosen on *training* shapes by ``benchmarks/tto_validation.py``
#: (``results/tto_validation.md``: mean stitched Chamfer distance x10^3 over 3 chairs and 3 mugs under
#: gt and jitter, 10 rounds: chairs 0.191, mugs 0.118; 25 rounds: 0.209 and 0.116; the paper's steps:
#: 0.372 and 0.324; skipping TTO: 0.188 and 0.123).
TTO_DEFAULTS = {"lr_transform": LITE_TTO.lr_transform, "lr_decoder": LITE_TTO.lr_decoder,
                "step_rule": LITE_TTO.step_rule}


def tto_settings(options=None) -> dict:
    """The TTO keyword arguments of :func:`assemble`: ``options`` over :data:`TTO_DEFAULTS`, checked."""
    if options is None:
        return dict(TTO_DEFAULTS)
    if not isinstance(options, dict) or any(k not in _TTO_OPTIONS for k in options):
        raise ValueError(f"tto_options must be a dict with keys among {list(_TTO_OPTIONS)}, got {options!r}")
    return {**TTO_DEFAULTS, **options}


def _apply(mesh: trimesh.Trimesh, scale: float, translation: np.ndarray) -> trimesh.Trimesh:
    return trimesh.Trimesh(np.asarray(mesh.vertices) * scale + translation, mesh.faces.copy(), process=False)


def _joint(net, points, normals, present, resolution, device, warnings, what):
    from .extraction import extract_joint
    mesh, _ = extract_joint(net, points, normals, present, resolution=resolution, device=device,
                            allow_empty=True)
    if len(mesh.faces) == 0:
        warnings.append(f"the {what} is empty: the network's field never reaches 0.5 near the parts")
    return mesh


def _mesh_transforms(alignment, clouds, present, mirror, device):
    """The alignment network's mesh transforms (scale (P,), translation (P, 3), float64), averaged.

    ``clouds`` yields ``(points, normals)``, (P, N, 3) each: samplings of the same parts in
    their given placement. For each, ``placed = (p - centroid) / diag * s + t = p * scale +
    translation``; over several, the scales are averaged in the log, the translations plainly.
    """
    import torch

    from .nn.alignment import normalize_parts
    present_t = torch.from_numpy(present)
    scales, translations = [], []
    for points, normals in clouds:
        x, centroid, diag = normalize_parts(torch.from_numpy(points), present_t)
        with torch.no_grad():
            t_pred, s_pred = alignment.place(x[None].to(device), torch.from_numpy(normals)[None].to(device),
                                             present_t[None].to(device), mirror=mirror)
        scale = np.where(present, s_pred[0].cpu().double().numpy() / diag.double().numpy(), 1.0)
        translations.append(np.where(present[:, None], t_pred[0].cpu().double().numpy()
                                     - centroid.double().numpy() * scale[:, None], 0.0))
        scales.append(scale)
    if len(translations) == 1:                   # one sampling: its transform as it is, bit for bit
        return scales[0], translations[0]
    return np.exp(np.mean(np.log(scales), axis=0)), np.mean(translations, axis=0)


def _placement(alignment, meshes, names, first, present, seed, samples, mirror, device, kept=None, scale=None):
    """:func:`_mesh_transforms` of ``first`` (sampling 0, what the joint network reads) and of
    samplings 1 .. ``samples`` - 1 of ``meshes``, drawn here (:func:`part_clouds`, ``draw``,
    ``kept`` and ``scale``)."""
    drawn = (part_clouds(meshes, names, seed, draw=draw, kept=kept, scale=scale)[:2]
             for draw in range(1, samples))
    return _mesh_transforms(alignment, itertools.chain([first], drawn), present, mirror, device)


def assemble(parts, category, *, model=None, align: bool = True, align_mirror: bool = True,
             align_samples: int = ALIGN_SAMPLES, training_density: bool = True, tto_rounds: int = LITE_TTO.rounds,
             resolution: int = 128, seed: int = 0, device="cpu", progress: bool = False, tto_options=None) -> Assembly:
    """Assemble eroded parts into one mesh: place, synthesise the joint, optimise, extract, stitch.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Eroded parts (:func:`coalesce_lite.erosion.erode`), from the same or from different
        objects, keyed by the category's part names; missing parts are allowed. Pieces
        of a part with under 0.5 % of its area (slivers that erosion cut off) are dropped
        first (:func:`coalesce_lite.erosion.drop_fragments`, a warning each).
    category : {"chair", "mug"}
    model : (AlignmentNet, JointSynthesisNet), optional
        The networks to use; default the shipped ones (``load_pretrained``). Neither is
        changed (TTO optimises a copy).
    align : bool, default True
        Normalise every part and place it with the alignment network. False: keep the given
        placement (which must be in the normalised frame, see the module's conventions).
    align_mirror : bool, default True
        Place the parts as the mean of the alignment network's answers for the parts and for
        their mirror image across the category's plane of symmetry
        (:meth:`coalesce_lite.nn.alignment.AlignmentNet.place`; beyond the paper, one more
        forward pass). False: the network's answer for the parts alone, as in the paper.
    align_samples : int >= 1, default 1 (:data:`coalesce_lite.settings.ALIGN_SAMPLES`, as in the paper)
        Independent point samplings of every part (:func:`part_clouds` with ``draw`` 0, 1, ...)
        that the alignment network places; their mesh transforms are averaged (mean
        translation, geometric mean scale). The network's answer moves with the sampling of
        the points, and the mean of two is closer to the truth (mugs: 0.0075 -> 0.0058 off), at about
        0.1 s per part and extra sampling (``benchmarks/alignment_samples.py``). The joint
        network always reads the first sampling.
    training_density : bool, default True
        Sample every part at the density of the training data (:func:`part_clouds` with
        ``kept=settings.KEPT_AREA[category]``; with ``align``, at the areas the parts have at the
        network's first placement of distinct samples, then placed again from those). False:
        2048 distinct samples of every part, placed once (for comparison: on held-out mugs the
        alignment network places the parts 0.0088 off from those, 0.0075 at the training density).
    tto_rounds : int >= 0, default 10 (``LITE_TTO.rounds``; the paper: 25)
        Rounds of test-time optimisation; 0 skips it (a warning says so).
    resolution : int, default 128
        Grid cells per axis of the joint extraction.
    seed : int, default 0
        Seeds the point sampling and the optimisation.
    device : str or torch.device, default "cpu"
    progress : bool, default False
        Show the optimisation's progress bar.
    tto_options : dict, optional
        Keyword arguments of :func:`coalesce_lite.tto.test_time_optimize` (``lr_transform``,
        ``lr_decoder``, ``betas``, ``lam``, ``n``, ``schedule``, ``patience``, ``tol``,
        ``step_rule``, ``match``: ``"nearest"`` chooses N(J) as training did, from the
        points' distances to their parts' open boundaries, which ``assemble`` passes), over
        :data:`TTO_DEFAULTS` (step sizes
        2e-4 and 3e-5, validated for the lite networks). The paper's step sizes:
        ``tto_options={"lr_transform": 0.002, "lr_decoder": 1e-4}``.

    Returns
    -------
    Assembly

    Raises
    ------
    ValueError
        Bad input, named (see the module's conventions), a network of another category,
        a negative ``tto_rounds``.

    Examples
    --------
    >>> result = assemble({"body": body, "handle": handle}, "mug")       # doctest: +SKIP
    >>> result.mesh, result.timings["total"], result.warnings           # doctest: +SKIP
    """
    import torch

    with _threads():
        start = t = time.perf_counter()
        timings = {}

        def lap(name):
            nonlocal t
            now = time.perf_counter()
            timings[name] = now - t
            t = now

        names = _check_category(category)
        meshes = _check_parts(parts, names, bool(align))
        tto_rounds = check_positive_int(tto_rounds, "tto_rounds", minimum=0)
        if not isinstance(align_mirror, (bool, np.bool_)):
            raise ValueError(f"align_mirror must be True or False, got {align_mirror!r}")
        align_samples = check_positive_int(align_samples, "align_samples")
        if not isinstance(training_density, (bool, np.bool_)):
            raise ValueError(f"training_density must be True or False, got {training_density!r}")
        kept = KEPT_AREA[category] if training_density else None
        tto_kwargs = tto_settings(tto_options)
        resolution = check_positive_int(resolution, "resolution", minimum=2)
        seed = check_seed(seed)
        device = check_device(device)
        alignment, joints = _check_model(model, category)
        warnings = []
        for name in list(meshes):
            meshes[name], dropped = drop_fragments(meshes[name])
            for faces, share in dropped:
                warnings.append(f"part {name!r}: a piece of {faces} faces ({100 * share:.2g} % of its area) "
                                "dropped as erosion debris (erosion.drop_fragments)")
        lap("check")

        P = len(names)
        # at the training density of the parts as given; with alignment, distinct samples for the
        # network's first look, and again at the density of the parts as it places them (parts of
        # different objects may come at any size)
        points, normals, present, sorted_, distance = part_clouds(meshes, names, seed, kept=None if align else kept,
                                                                  distances=True)
        for i, name in enumerate(names):
            if present[i] and not sorted_[i]:
                warnings.append(f"part {name!r} has no open boundary (is it eroded?): its points are "
                                "not sorted toward a joint")
        lap("sample")

        scale = np.ones(P)
        translation = np.zeros((P, 3))
        if align:
            first = None
            if kept is not None:
                first, _ = _placement(alignment, meshes, names, (points, normals), present, seed, 1,
                                      align_mirror, device)
                points, normals, present, sorted_, distance = part_clouds(meshes, names, seed, kept=kept,
                                                                          scale=first, distances=True)
            scale, translation = _placement(alignment, meshes, names, (points, normals), present, seed,
                                            align_samples, align_mirror, device, kept, first)
            placed = (points.astype(np.float64) * scale[:, None, None] + translation[:, None, :])
            points = np.where(present[:, None, None], placed, 0.0).astype(np.float32)
            distance = distance * scale[:, None]                 # in the assembled frame
        else:
            warnings.append("alignment skipped (align=False): the parts keep their given placement")
        aligned = {name: _apply(meshes[name], scale[i], translation[i])
                   for i, name in enumerate(names) if name in meshes}
        lap("align")

        raw = _joint(joints, points, normals, present, resolution, device, warnings, "raw joint")
        lap("raw_joint")

        final = dict(aligned)
        result_tto = None
        net = joints
        if tto_rounds > 0:
            from .tto import test_time_optimize
            result_tto = test_time_optimize(joints, points, normals, present, rounds=tto_rounds, seed=seed,
                                            distances=distance, category=category, device=device,
                                            progress=progress, **tto_kwargs)
            net = result_tto.model
            s2 = result_tto.scale.astype(np.float64)
            t2 = result_tto.translation.astype(np.float64)
            c = result_tto.centers.astype(np.float64)
            for i, name in enumerate(names):
                if name in meshes:
                    # x'' = c + s2 (x' - c) + t2, x' = x * scale + translation
                    translation[i] = s2[i] * translation[i] + (1.0 - s2[i]) * c[i] + t2[i]
                    scale[i] = s2[i] * scale[i]
                    final[name] = _apply(meshes[name], scale[i], translation[i])
            points = result_tto.points
        else:
            warnings.append("test-time optimisation skipped (tto_rounds=0)")
        lap("tto")

        if result_tto is not None:
            optimized = _joint(net, points, normals, present, resolution, device, warnings, "optimised joint")
        else:
            optimized = raw
        lap("optimized_joint")

        stitch_result = None
        if len(optimized.faces):
            from .stitching import stitch
            stitch_result = stitch(final, optimized)   # its fallback is a result; a bug raises
        if stitch_result is not None:
            warnings.extend(stitch_result.warnings)
            mesh, joint_out = stitch_result.mesh, stitch_result.joint_mesh
        else:
            if not len(optimized.faces):
                warnings.append("stitching skipped: there is no joint; the result is the placed parts alone")
            mesh = trimesh.util.concatenate(list(final.values()) + ([optimized] if len(optimized.faces) else []))
            joint_out = optimized
        lap("stitch")
        timings["total"] = time.perf_counter() - start

    transforms = {name: {"scale": float(scale[i]), "translation": translation[i].copy()}
                  for i, name in enumerate(names) if name in meshes}
    stages = {"aligned": aligned, "raw_joint": raw, "optimized_joint": optimized, "stitched": mesh}
    return Assembly(mesh=mesh, joint_mesh=joint_out, transforms=transforms, stages=stages,
                    timings=timings, warnings=warnings, parts=final, tto=result_tto, stitch=stitch_result)
