"""The paper's evaluation protocols in miniature (paper section 4, Tables 1-4).

Every test shape is a held-out one (generator seeds with ``seed % 5 == 4``:
4, 9, 14, ...). One protocol turns it into an *input* (eroded parts, the
un-eroded parts for the naive baseline, a ground truth), deterministically
from the shape seed and the protocol seed (:func:`protocol_input`):

``gt``
    The eroded parts at their ground-truth placement; the ground truth is the
    shape's mesh (paper Tables 1 and 2).
``sine``
    ``y <- y + 0.02 sin(4 pi z + f)``, one ``f`` uniform in ``[-pi, pi]`` per
    shape, applied to the input parts and to the ground truth alike (Table 3).
    Before the warp, edges spanning more than :data:`SINE_MAX_DZ` in z are split
    (conforming, no T-junctions, the surface unchanged), so that the warp bends
    long flat faces too instead of moving only their corners.
``jitter``
    One random global scale in ``[0.9, 1.1]`` about the origin and one
    translation in ``[-0.04, 0.04]^3``, applied to all input parts; the ground
    truth is unchanged (Table 4).
``mixed``
    Parts from different objects, as the method is meant to be used: part ``i``
    (in the category's part order) from held-out shape ``seed + 5 i``
    (:func:`mixed_sources`), each where it was in its own object. There is no
    ground truth, so the Chamfer and light field distances are NaN; what
    remains is the watertight and manifold fractions, the connection measures
    (pieces, joined, loop reach), the joint gap, and pictures (``coalesce-lite
    evaluate`` renders the stitched results).

The methods evaluated on each input (:data:`METHODS`):

``before_opt``, ``after_opt``, ``stitched``
    The three stages of :func:`coalesce_lite.assembly.assemble` (Table 1): the
    placed parts with the raw joint; the optimised parts with the optimised
    joint (both simply concatenated); the stitched mesh. ``gt`` and ``sine``
    assemble with ``align=False`` (the given placement), ``jitter`` and ``mixed``
    with ``align=True`` (the alignment network places the parts).
``stitched_no_tto``
    The same assembly without test-time optimisation (``tto_rounds=0``): the
    network's joint stitched as it comes, the TTO ablation.
``eroded``
    The eroded parts alone, as placed in the input (what erosion leaves).
``naive``
    The original, un-eroded parts under the same input transform, simply placed:
    as given under ``gt`` and ``sine``, and moved by the method's per-part
    transforms (``Assembly.transforms``) under ``jitter`` and ``mixed``. Under ``gt`` this is
    the ground truth itself (Chamfer distance 0): the baseline is only
    informative when the placement has to be found.

More methods plug in through ``methods=``: a mapping of name to a callable
``(parts, originals, inp) -> trimesh.Trimesh``, with ``parts`` the eroded parts
as the method placed them before optimisation (as given under ``gt`` and
``sine``, by the alignment network under ``jitter``), ``originals`` the
un-eroded parts under the same placement (what ``naive`` shows) and ``inp`` the
whole :class:`ProtocolInput`. The trained baselines of
:mod:`coalesce_lite.baselines` come in this way
(:func:`~coalesce_lite.baselines.baseline_methods`): ``whole_shape`` and
``whole_shape_latent`` (the entire shape from the parts' codes, without and
with latent optimisation) and ``uneroded_joint`` (the erosion ablation).

The metrics per (shape, method) are in :data:`COLUMNS`: Chamfer distance x 10^3
(:func:`coalesce_lite.metrics.chamfer_distance` at :data:`N_CHAMFER` points,
whose sampling floor is 4x lower than at the metric's default 4096), light field
distance (each mesh rendered once, :mod:`coalesce_lite.lightfield`), watertight
(``mesh.is_watertight``), manifold (:func:`coalesce_lite.stitching.is_manifold`),
the connection measures (watertight is not joined: a part that no seam reaches is
capped and stays a closed piece of its own, see :func:`connection`) and the joint
boundary gap: the mean distance from the boundary-loop vertices of the placed parts
to the joint mesh of that stage (NaN where no joint). The connection measures:

``pieces``
    Connected pieces of the mesh (:func:`coalesce_lite.metrics.piece_count`: faces
    joined over shared edges, vertices at identical positions welded, a point
    contact is no join), for every method. On the stitched meshes it equals
    ``mesh.body_count`` and ``len(Assembly.pieces())`` (the seams share vertex
    indices; equal on all 20 stitched meshes of the ten ``gt`` chairs). Before the
    connection measures this column was ``mesh.body_count``, which does not weld: the
    ``naive`` meshes (the un-eroded parts, whose meshes meet along the part
    boundaries with a copy of every vertex each) counted one body per part component
    (6-8 on those chairs) and are one piece welded, like the ground truth.
``joined``
    Only for the stitched methods (``stitched``, ``stitched_no_tto``; NaN for every
    other method, the baselines included: they have no seams, their ``pieces`` says
    whether they are one piece): the stitched mesh is one piece and every present part
    has at least one loop closed onto the joint by a seam ring
    (:func:`coalesce_lite.metrics.is_joined`). False when stitching fell back or there
    was no joint.
``reach``, ``reach_<label>``
    Loop reach of the raw joint (the network's joint before TTO, ``stages["raw_joint"]``,
    with the parts as placed before TTO, ``stages["aligned"]``): per part label the
    share of the part's boundary-loop vertices within :data:`REACH_THRESHOLD` (0.01) of
    the joint's surface (:func:`coalesce_lite.metrics.loop_reach`); ``reach`` is the
    mean over the shape's parts. One column per part label of every category
    (:data:`REACH_COLUMNS`; NaN for a label of the other category and for an absent
    part); only the rows with a raw joint have them: ``before_opt``, ``after_opt`` and
    ``stitched`` (one assembly, the same values) and ``stitched_no_tto`` (its own
    assembly); an empty raw joint reaches nothing (0.0).

>>> result = evaluate_protocol("mug", "gt", count=1, tto_rounds=2, resolution=64,
...                            progress=False)                          # doctest: +SKIP
>>> result.means["stitched"]["chamfer_x1e3"]                          # doctest: +SKIP
>>> write_results(result, "results")                                  # doctest: +SKIP
"""
from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from data_gen.generate import PART_NAMES

from ._checks import check_positive_int, check_seed
from .settings import LITE_TTO, N_CHAMFER_TABLES, N_LFD_ROTATIONS, REACH_THRESHOLD

__all__ = ["PROTOCOLS", "METHODS", "BASELINES", "COLUMNS", "ProtocolInput", "EvaluationResult",
           "held_out_seeds", "mixed_sources", "protocol_input", "sine_warp", "placed_originals",
           "evaluate_protocol", "write_results", "render_stitched", "read_rows",
           "joint_gap", "connection", "raw_joint_reach", "command_line", "results_stem", "connection_table",
           "REACH_COLUMNS",
           "REACH_THRESHOLD"]

PROTOCOLS = ("gt", "sine", "jitter", "mixed")
#: The built-in methods, in table order.
METHODS = ("before_opt", "after_opt", "stitched", "stitched_no_tto", "eroded", "naive")
#: The trained baselines that ``coalesce-lite evaluate`` adds
#: (:func:`coalesce_lite.baselines.baseline_methods`).
BASELINES = ("whole_shape", "whole_shape_latent", "uneroded_joint")
#: Loop reach of the raw joint within this distance (unit-diagonal shape units).
#: The part labels with a reach column, every category's in its part order (chair, then mug).
REACH_LABELS = tuple(dict.fromkeys(name for names in PART_NAMES.values() for name in names))
#: ``reach_<label>`` per part label: ``reach_back``, ``reach_seat``, ..., ``reach_handle``.
REACH_COLUMNS = tuple(f"reach_{name}" for name in REACH_LABELS)
#: The columns of a row (and of the CSV), in order.
COLUMNS = ("category", "protocol", "shape_seed", "method", "chamfer_x1e3", "lfd", "watertight",
           "manifold", "pieces", "joined", "reach", *REACH_COLUMNS, "joint_gap", "seconds_method",
           "seconds_chamfer", "seconds_lfd")
#: The columns of CSVs written before the connection measures (``read_rows`` still reads them).
LEGACY_COLUMNS = ("category", "protocol", "shape_seed", "method", "chamfer_x1e3", "lfd", "watertight",
                  "manifold", "pieces", "joint_gap", "seconds_method", "seconds_chamfer", "seconds_lfd")
#: The columns averaged over shapes (booleans give the fraction that pass).
MEAN_COLUMNS = ("chamfer_x1e3", "lfd", "watertight", "manifold", "pieces", "joined", "reach",
                *REACH_COLUMNS, "joint_gap", "seconds_method", "seconds_chamfer", "seconds_lfd")
N_CHAMFER = N_CHAMFER_TABLES   # surface samples per mesh for the tables' Chamfer distances
SINE_AMPLITUDE = 0.02
SINE_FREQUENCY = 4 * math.pi
SINE_MAX_DZ = 0.02       # edges longer than this in z are split before the sine warp
JITTER_SCALE = (0.9, 1.1)
JITTER_SHIFT = 0.04
_PROTOCOL_CODE = {"gt": 0, "sine": 1, "jitter": 2, "mixed": 3}
#: Protocols whose parts the alignment network places (the others keep the given placement).
ALIGNED = ("jitter", "mixed")
#: The settings that ``coalesce-lite evaluate`` uses (the Markdown names any others).
DEFAULT_SETTINGS = {"tto_rounds": LITE_TTO.rounds, "resolution": 128, "n_chamfer": N_CHAMFER,
                    "n_lfd_rotations": N_LFD_ROTATIONS, "training_density": True}


@dataclass
class ProtocolInput:
    """One test shape turned into an input by a protocol.

    Attributes
    ----------
    shape : data_gen.LabeledShape
        The held-out shape, untouched.
    protocol : str
        ``"gt"``, ``"sine"`` or ``"jitter"``.
    parts : dict of str to trimesh.Trimesh
        The eroded parts, transformed by the protocol (the method's input).
    originals : dict of str to trimesh.Trimesh
        The un-eroded parts (``shape.part_mesh``) under the same transform.
    ground_truth : trimesh.Trimesh or None
        The shape's mesh (warped under ``sine``); None under ``mixed``.
    params : dict
        ``{"phase": f}`` for ``sine``; ``{"scale": s, "translation": (3,) float64}`` for
        ``jitter``; ``{"sources": {part: seed}}`` for ``mixed``; empty for ``gt``.
    """

    shape: object
    protocol: str
    parts: dict
    originals: dict
    ground_truth: trimesh.Trimesh | None
    params: dict = field(default_factory=dict)

    @property
    def category(self) -> str:
        return self.shape.category


@dataclass
class EvaluationResult:
    """What :func:`evaluate_protocol` returns.

    Attributes
    ----------
    category, protocol : str
    count, seed : int
        Number of shapes; protocol seed.
    methods : list of str
        Method names in table order (built-in ones, then the extra ones).
    rows : list of dict
        One per (shape, method), keys :data:`COLUMNS`. Floats (NaN where a value does not
        apply), booleans for ``watertight`` and ``manifold``, an int for ``pieces``, a boolean
        or NaN (not a stitched method) for ``joined``.
    means : dict of str to dict
        Per method, the mean of each of :data:`MEAN_COLUMNS` over the shapes (NaN values
        left out; the booleans' mean is the fraction that pass).
    settings : dict
        The assembly settings (``tto_rounds``, ``resolution``) and ``n_chamfer``.
    warnings : dict of int to list of str
        The assembly's warnings per shape seed.
    stitched : dict of int to trimesh.Trimesh
        The method's stitched mesh per shape seed (for pictures).
    family : str
        The design family of the test shapes.
    """

    category: str
    protocol: str
    count: int
    seed: int
    methods: list
    rows: list
    means: dict
    settings: dict
    warnings: dict = field(default_factory=dict)
    stitched: dict = field(default_factory=dict)
    family: str = "classic"

    @property
    def command(self) -> str:
        """The command line that produces this result (see :func:`command_line`)."""
        line = command_line(self.category, self.protocol, self.count, self.seed, self.family)
        if not self.settings.get("training_density", True):
            line += " --distinct-samples"
        return line if any(m in self.methods for m in BASELINES) else line + " --no-baselines"


# ----------------------------------------------------------------------------- checks

def _check_category(category) -> str:
    import data_gen
    if category not in data_gen.CATEGORIES:
        raise ValueError(f"category must be one of {list(data_gen.CATEGORIES)}, got {category!r}")
    return category


def _check_protocol(protocol) -> str:
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {list(PROTOCOLS)}, got {protocol!r}")
    return protocol


def _check_methods(methods) -> dict:
    if methods is None:
        return {}
    if not isinstance(methods, Mapping):
        raise ValueError(f"methods must be a dict of name to callable (parts, originals, inp) -> mesh, "
                         f"got {type(methods).__name__}")
    for name, fn in methods.items():
        if not isinstance(name, str) or not name or name in METHODS:
            raise ValueError(f"methods: {name!r} is not a new method name (built-in: {list(METHODS)})")
        if not callable(fn):
            raise ValueError(f"methods[{name!r}] must be callable, got {type(fn).__name__}")
    return dict(methods)


# ----------------------------------------------------------------------------- protocol inputs

def held_out_seeds(count: int) -> list:
    """The generator seeds of the first ``count`` held-out shapes: 4, 9, 14, ...

    >>> held_out_seeds(3)
    [4, 9, 14]
    """
    count = check_positive_int(count, "count")
    return [5 * i + 4 for i in range(count)]


def _split_long_z(vertices: np.ndarray, faces: np.ndarray, max_dz: float):
    """Split every edge spanning more than ``max_dz`` in z at its midpoint, conformingly.

    Old vertices keep their indices (new ones are appended); a face with k split
    edges becomes k + 1 triangles with the same orientation; two faces sharing an
    edge share its midpoint, so a closed mesh stays closed and open boundaries
    keep their loops.
    """
    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    while len(f):
        edges = np.sort(np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)  # (3F, 2)
        long = np.abs(v[edges[:, 0], 2] - v[edges[:, 1], 2]) > max_dz
        if not long.any():
            break
        unique, inverse = np.unique(edges[long], axis=0, return_inverse=True)
        mid = np.full(len(edges), -1, dtype=np.int64)
        mid[long] = len(v) + inverse.reshape(-1)
        mid = mid.reshape(-1, 3)                 # mid[:, k]: midpoint of edge (f[:, k], f[:, k+1])
        v = np.vstack([v, 0.5 * (v[unique[:, 0]] + v[unique[:, 1]])])
        split = mid >= 0
        n = split.sum(axis=1)
        # roll each face so that its pattern is canonical: 1 split on edge 0, 2 splits on edges 0 and 1
        first = np.argmax(split, axis=1)
        unsplit = np.argmin(split, axis=1)
        roll = np.where(n == 1, first, np.where(n == 2, (unsplit + 1) % 3, 0))
        idx = (np.arange(3)[None, :] + roll[:, None]) % 3
        a, b, c = np.take_along_axis(f, idx, axis=1).T
        m0, m1, m2 = np.take_along_axis(mid, idx, axis=1).T
        new = [np.stack([a, b, c], 1)[n == 0]]
        one = n == 1
        new += [np.stack([a, m0, c], 1)[one], np.stack([m0, b, c], 1)[one]]
        two = n == 2
        new += [np.stack([m0, b, m1], 1)[two], np.stack([a, m0, m1], 1)[two], np.stack([a, m1, c], 1)[two]]
        three = n == 3
        new += [np.stack([a, m0, m2], 1)[three], np.stack([m0, b, m1], 1)[three],
                np.stack([m2, m1, c], 1)[three], np.stack([m0, m1, m2], 1)[three]]
        f = np.concatenate(new)
    return v, f


def sine_warp(mesh, phase: float, *, amplitude: float = SINE_AMPLITUDE, max_dz: float = SINE_MAX_DZ):
    """The paper's sine warp ``y <- y + amplitude sin(4 pi z + phase)`` of a mesh.

    Edges longer than ``max_dz`` in z are first split at their midpoints (the
    surface does not change, old vertices keep their indices), then every
    vertex is moved; between two vertices the warp is linear, which ``max_dz = 0.02``
    keeps within ``amplitude (4 pi max_dz)^2 / 8 ~ 1.6e-4`` of the true warp (a squared
    error of 3e-8, far below the Chamfer distances compared).

    Parameters
    ----------
    mesh : trimesh.Trimesh
    phase : float
        ``f`` of the paper, in radians.
    amplitude : float, default 0.02
    max_dz : float, default 0.02

    Returns
    -------
    trimesh.Trimesh
        A new mesh (``process=False``): vertices (V', 3) float64 with V' >= V, the first V
        being the input's vertices warped.

    >>> box = trimesh.creation.box()
    >>> warped = sine_warp(box, 0.0)
    >>> bool(np.allclose(warped.vertices[:8, [0, 2]], box.vertices[:, [0, 2]])), warped.is_watertight
    (True, True)
    """
    verts, faces = _split_long_z(mesh.vertices, mesh.faces, float(max_dz))
    verts = verts.copy()
    verts[:, 1] += amplitude * np.sin(SINE_FREQUENCY * verts[:, 2] + float(phase))
    return trimesh.Trimesh(verts, faces, process=False)


def _moved(mesh: trimesh.Trimesh, scale: float, translation) -> trimesh.Trimesh:
    return trimesh.Trimesh(np.asarray(mesh.vertices) * scale + np.asarray(translation),
                           np.asarray(mesh.faces).copy(), process=False)


def mixed_sources(category: str, shape_seed: int, family: str = "classic") -> dict:
    """The source shape of every part under the ``mixed`` protocol: part ``i`` from ``shape_seed + 5 i``.

    Steps of 5 keep a held-out seed held out (``seed % 5 == 4``). A part its source
    lacks (a chair without arms) is left out. The sources are shapes of ``family``
    (``data_gen.FAMILIES``).

    >>> mixed_sources("mug", 4)
    {'body': 4, 'handle': 9}
    """
    import data_gen

    names = data_gen.PART_NAMES[_check_category(category)]
    sources = {name: check_seed(shape_seed) + 5 * i for i, name in enumerate(names)}
    return {name: s for name, s in sources.items()
            if name in data_gen.generate(category, s, family=family).present_parts}


def protocol_input(category: str, shape_seed: int, protocol: str, seed: int = 0, *,
                   shape=None, family: str = "classic") -> ProtocolInput:
    """Turn one shape into a protocol's input, deterministically from (shape seed, protocol seed).

    Parameters
    ----------
    category : {"chair", "mug"}
    shape_seed : int
        Generator seed (``data_gen.generate(category, shape_seed)``); held-out shapes have
        ``shape_seed % 5 == 4``, but any seed is accepted.
    protocol : {"gt", "sine", "jitter", "mixed"}
    seed : int, default 0
        Protocol seed: with the shape seed it fixes the phase (``sine``) or the scale and
        translation (``jitter``).
    shape : data_gen.LabeledShape, optional
        The generated shape, when the caller has it already (under ``mixed``: the source of
        the first part).
    family : str, default "classic"
        The design family of the shapes (``data_gen.FAMILIES[category]``): the test shapes of
        a family that training left out measure designs the networks never saw.

    Returns
    -------
    ProtocolInput

    >>> inp = protocol_input("mug", 4, "jitter")                           # doctest: +SKIP
    >>> 0.9 <= inp.params["scale"] <= 1.1                                  # doctest: +SKIP
    True
    """
    import data_gen
    from .erosion import erode

    category = _check_category(category)
    protocol = _check_protocol(protocol)
    shape_seed, seed = check_seed(shape_seed), check_seed(seed)
    if shape is None:
        shape = data_gen.generate(category, shape_seed, family=family)
    if protocol == "mixed":
        sources = mixed_sources(category, shape_seed, family)
        eroded, originals = {}, {}
        for name, s in sources.items():
            source = shape if s == shape_seed else data_gen.generate(category, s, family=family)
            eroded[name] = erode(source.mesh, source.face_labels, source.part_names)[name]
            originals[name] = source.part_mesh(name)
        return ProtocolInput(shape=shape, protocol=protocol, parts=eroded, originals=originals,
                             ground_truth=None, params={"sources": sources})
    eroded = erode(shape.mesh, shape.face_labels, shape.part_names)
    originals = {name: shape.part_mesh(name) for name in eroded}
    rng = np.random.default_rng([seed, shape_seed, _PROTOCOL_CODE[protocol]])
    params, truth = {}, shape.mesh
    if protocol == "sine":
        phase = float(rng.uniform(-math.pi, math.pi))
        params = {"phase": phase}
        eroded = {k: sine_warp(m, phase) for k, m in eroded.items()}
        originals = {k: sine_warp(m, phase) for k, m in originals.items()}
        truth = sine_warp(shape.mesh, phase)
    elif protocol == "jitter":
        scale = float(rng.uniform(*JITTER_SCALE))
        translation = rng.uniform(-JITTER_SHIFT, JITTER_SHIFT, size=3)
        params = {"scale": scale, "translation": translation}
        eroded = {k: _moved(m, scale, translation) for k, m in eroded.items()}
        originals = {k: _moved(m, scale, translation) for k, m in originals.items()}
    return ProtocolInput(shape=shape, protocol=protocol, parts=eroded, originals=originals,
                         ground_truth=truth, params=params)


# ----------------------------------------------------------------------------- metrics

def _concatenate(meshes) -> trimesh.Trimesh:
    """One mesh of the non-empty ``meshes``, in order (``trimesh.util.concatenate``)."""
    return trimesh.util.concatenate([m for m in meshes if len(m.faces)])


def joint_gap(parts, joint_mesh) -> float:
    """Mean distance from the parts' boundary-loop vertices to the joint's surface.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Placed eroded parts (open along their cuts).
    joint_mesh : trimesh.Trimesh or None

    Returns
    -------
    float
        NaN when there is no joint (None or no faces) or no part has an open boundary.

    >>> box = trimesh.creation.box()
    >>> open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)
    >>> round(joint_gap({"body": open_box}, box), 6)
    0.0
    """
    from .metrics import loop_distances

    distances = list(loop_distances(parts, joint_mesh).values())
    return float(np.mean(np.concatenate(distances))) if distances else math.nan


def raw_joint_reach(result, category: str, threshold: float = REACH_THRESHOLD) -> dict:
    """Loop reach of an assembly's raw joint: ``{"reach_<label>": share}`` for every label of :data:`REACH_COLUMNS`.

    :func:`coalesce_lite.metrics.loop_reach` of ``result.stages["raw_joint"]`` (the network's
    joint before test-time optimisation) and the parts as placed then
    (``result.stages["aligned"]``), at ``threshold``; plus ``"reach"``, the mean over the
    present parts with an open boundary (NaN when none).

    Parameters
    ----------
    result : coalesce_lite.assembly.Assembly
    category : {"chair", "mug"}
    threshold : float >= 0, default 0.01

    Returns
    -------
    dict of str to float
        ``"reach"`` and every column of :data:`REACH_COLUMNS`: NaN for the labels of other
        categories and for absent parts; 0.0 for every part with a loop when the raw joint
        is empty.
    """
    from .erosion import boundary_loops
    from .metrics import loop_reach

    names = PART_NAMES[_check_category(category)]
    aligned, raw = result.stages["aligned"], result.stages["raw_joint"]
    if len(raw.faces):
        reach = loop_reach(aligned, raw, threshold, names=names)
    else:                                   # no joint: it reaches no loop (parts without loops stay NaN)
        reach = {name: 0.0 if name in aligned and boundary_loops(aligned[name]) else math.nan
                 for name in names}
    out = {f"reach_{name}": reach.get(name, math.nan) for name in REACH_LABELS}
    values = [v for v in reach.values() if math.isfinite(v)]
    out["reach"] = float(np.mean(values)) if values else math.nan
    return out


def connection(result, category: str, threshold: float = REACH_THRESHOLD) -> dict:
    """The connection measures of one assembly's stitched mesh: pieces, joined, loop reach.

    Parameters
    ----------
    result : coalesce_lite.assembly.Assembly
    category : {"chair", "mug"}
    threshold : float >= 0, default 0.01
        Of the loop reach.

    Returns
    -------
    dict
        ``"pieces"``: int, :func:`coalesce_lite.metrics.piece_count` of ``result.mesh``;
        ``"joined"``: bool, :func:`coalesce_lite.metrics.is_joined` of ``result.mesh`` with
        the seams the stitching recorded (``result.stitch.seams``; False without a stitch);
        ``"seams"``: per present part the number of its loops closed by a seam ring;
        ``"reach"`` and the ``reach_<label>`` columns of :func:`raw_joint_reach`.

    >>> connection(assemble(parts, "mug"), "mug")["joined"]              # doctest: +SKIP
    True
    """
    from .metrics import piece_count

    return {"pieces": piece_count(result.mesh), "joined": _joined(result), "seams": _seams(result),
            **raw_joint_reach(result, category, threshold)}


def _seams(result) -> dict:
    """Per present part of an assembly, how many of its loops a seam ring closes."""
    seams = result.stitch.seams if result.stitch is not None else {}
    return {name: len(seams.get(name, ())) for name in result.parts}


def _joined(result) -> bool:
    """Joined by seams: one piece before overlapping pieces were united, and every part sewn.

    :func:`coalesce_lite.metrics.is_joined` of the stitched mesh, with the piece count that
    seams and caps alone make (``stats["pieces_before_union"]``): a boolean union of
    overlapping pieces makes one solid, but not one joined by seams. False without a stitch.
    """
    from .metrics import is_joined

    if result.stitch is None:
        return False
    before = result.stitch.stats.get("pieces_before_union", 1)
    return before == 1 and is_joined(result.mesh, _seams(result), result.parts)


def placed_originals(inp: ProtocolInput, result) -> dict:
    """The un-eroded parts placed as the method placed the eroded ones (before optimisation).

    As given under ``gt`` and ``sine``; under ``jitter`` and ``mixed`` moved by the
    alignment's per-part transforms (``result.transforms``).
    """
    if inp.protocol not in ALIGNED:
        return dict(inp.originals)
    return {k: _moved(m, result.transforms[k]["scale"], result.transforms[k]["translation"])
            for k, m in inp.originals.items()}


def _outputs(inp: ProtocolInput, result, naive) -> dict:
    """(mesh, joint gap) of every built-in method for one assembled input."""
    stages = result.stages
    before = _concatenate(list(stages["aligned"].values()) + [stages["raw_joint"]])
    after = _concatenate(list(result.parts.values()) + [stages["optimized_joint"]])
    naive = list(naive.values())
    return {"before_opt": (before, joint_gap(stages["aligned"], stages["raw_joint"])),
            "after_opt": (after, joint_gap(result.parts, stages["optimized_joint"])),
            "stitched": (result.mesh, joint_gap(result.parts, result.joint_mesh)),
            "eroded": (_concatenate(inp.parts.values()), math.nan),
            "naive": (_concatenate(naive), math.nan)}


#: A row's connection values where they do not apply (not a stitched method, no raw joint).
_NO_CONNECTION = {"joined": math.nan, "reach": math.nan, **{c: math.nan for c in REACH_COLUMNS}}


def _row(inp, method, mesh, gap, truth_lfd, seconds_method, n_chamfer, conn, n_lfd_rotations) -> dict:
    from .lightfield import light_field_descriptor, light_field_distance
    from .metrics import chamfer_distance, piece_count
    from .stitching import is_manifold

    cd = lfd = t_cd = t_lfd = math.nan
    if inp.ground_truth is not None:
        t = time.perf_counter()
        cd = chamfer_distance(mesh, inp.ground_truth, n_points=n_chamfer) * 1e3
        t_cd = time.perf_counter() - t
        t = time.perf_counter()
        lfd = light_field_distance(light_field_descriptor(mesh, n_rotations=n_lfd_rotations), truth_lfd)
        t_lfd = time.perf_counter() - t
    return {"category": inp.category, "protocol": inp.protocol, "shape_seed": int(inp.shape.seed),
            "method": method, "chamfer_x1e3": float(cd), "lfd": float(lfd),
            "watertight": bool(mesh.is_watertight), "manifold": bool(is_manifold(mesh)),
            "pieces": piece_count(mesh),
            **{k: (conn or {}).get(k, v) for k, v in _NO_CONNECTION.items()},
            "joint_gap": float(gap), "seconds_method": float(seconds_method),
            "seconds_chamfer": t_cd, "seconds_lfd": t_lfd}


def _means(rows: list, methods: list) -> dict:
    out = {}
    for method in methods:
        mine = [r for r in rows if r["method"] == method]
        out[method] = {}
        for col in MEAN_COLUMNS:
            values = np.array([float(r[col]) for r in mine], dtype=np.float64)
            values = values[np.isfinite(values)]
            out[method][col] = float(values.mean()) if len(values) else math.nan
    return out


def evaluate_protocol(category, protocol, *, count: int = 10, seed: int = 0, model=None,
                      progress: bool = True, methods=None, tto_rounds: int = LITE_TTO.rounds, resolution: int = 128,
                      n_chamfer: int = N_CHAMFER, family: str = "classic",
                      n_lfd_rotations: int = N_LFD_ROTATIONS, training_density: bool = True) -> EvaluationResult:
    """Evaluate the method's stages and the baselines on the first ``count`` held-out shapes.

    Parameters
    ----------
    category : {"chair", "mug"}
    protocol : {"gt", "sine", "jitter", "mixed"}
    count : int >= 1, default 10
        Shapes: the held-out seeds 4, 9, 14, ... (:func:`held_out_seeds`).
    seed : int, default 0
        Protocol seed (phases, scales, translations) and the assembly's seed.
    model : (AlignmentNet, JointSynthesisNet), optional
        Default: the shipped networks, loaded once.
    progress : bool, default True
        A tqdm bar over the shapes.
    methods : dict of str to callable, optional
        Extra methods (the trained baselines): ``fn(parts, originals, inp) -> trimesh.Trimesh``
        (see the module docstring).
    tto_rounds, resolution : int
        Passed to :func:`coalesce_lite.assembly.assemble` (its defaults: 10, 128).
    n_chamfer : int, default 16384
        Surface samples per mesh for the Chamfer distance.
    family : str, default "classic"
        The design family of the test shapes (``data_gen.FAMILIES[category]``).
    n_lfd_rotations : int >= 1, default 10
        Rotated dodecahedra per light field descriptor (Chen et al.: 10). Fewer render
        fewer silhouettes (10 each), faster and a coarser minimum over the rotations; the
        committed tables use 10.
    training_density : bool, default True
        Passed to :func:`coalesce_lite.assembly.assemble`: False samples 2048 distinct points of
        every part instead of sampling at the training data's density (for comparison).

    Returns
    -------
    EvaluationResult
        ``count * (6 + len(methods))`` rows.

    Raises
    ------
    ValueError
        Unknown category, protocol or family, ``count < 1``, a bad seed, a bad ``methods``;
        ``assemble`` raises for a bad model or settings.
    """
    import data_gen
    from tqdm.auto import tqdm

    from .assembly import assemble
    from .lightfield import light_field_descriptor
    from .pretrained import load_pretrained

    category = _check_category(category)
    protocol = _check_protocol(protocol)
    count = check_positive_int(count, "count")
    seed = check_seed(seed)
    extra = _check_methods(methods)
    n_chamfer = check_positive_int(n_chamfer, "n_chamfer")
    n_lfd_rotations = check_positive_int(n_lfd_rotations, "n_lfd_rotations")
    if family not in data_gen.FAMILIES[category]:
        raise ValueError(f"unknown {category} family {family!r}: expected one of {data_gen.FAMILIES[category]}")
    if model is None:
        model = (load_pretrained("alignment", category)[0], load_pretrained("joints", category)[0])
    names = list(METHODS) + list(extra)
    rows, warnings, stitched = [], {}, {}
    for shape_seed in tqdm(held_out_seeds(count), desc=f"{category}/{protocol}", disable=not progress):
        shape = data_gen.generate(category, shape_seed, family=family)
        inp = protocol_input(category, shape_seed, protocol, seed, shape=shape, family=family)
        t = time.perf_counter()
        result = assemble(inp.parts, category, model=model, align=protocol in ALIGNED,
                          tto_rounds=tto_rounds, resolution=resolution, seed=seed,
                          training_density=training_density)
        t_assemble = time.perf_counter() - t
        warnings[shape_seed] = list(result.warnings)
        originals = placed_originals(inp, result)
        outputs = {k: (mesh, gap, t_assemble if k in METHODS[:3] else 0.0)
                   for k, (mesh, gap) in _outputs(inp, result, originals).items()}
        t = time.perf_counter()
        plain = assemble(inp.parts, category, model=model, align=protocol in ALIGNED,
                         tto_rounds=0, resolution=resolution, seed=seed, training_density=training_density)
        outputs["stitched_no_tto"] = (plain.mesh, joint_gap(plain.parts, plain.joint_mesh),
                                      time.perf_counter() - t)
        # connection: the reach of each assembly's raw joint; joined for the stitched meshes only
        reach = raw_joint_reach(result, category)
        conn = {"before_opt": reach, "after_opt": reach, "stitched": {**reach, "joined": _joined(result)},
                "stitched_no_tto": {**raw_joint_reach(plain, category), "joined": _joined(plain)}}
        for name, fn in extra.items():
            t = time.perf_counter()
            mesh = fn(dict(result.stages["aligned"]), dict(originals), inp)
            if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
                raise ValueError(f"method {name!r} returned {type(mesh).__name__} for shape {shape_seed}, "
                                 "not a non-empty trimesh.Trimesh")
            outputs[name] = (mesh, math.nan, time.perf_counter() - t)
        truth_lfd = (None if inp.ground_truth is None
                     else light_field_descriptor(inp.ground_truth, n_rotations=n_lfd_rotations))
        stitched[shape_seed] = result.mesh
        for name in names:
            mesh, gap, seconds = outputs[name]
            rows.append(_row(inp, name, mesh, gap, truth_lfd, seconds, n_chamfer, conn.get(name),
                             n_lfd_rotations))
    return EvaluationResult(category=category, protocol=protocol, count=count, seed=seed, methods=names,
                            rows=rows, means=_means(rows, names),
                            settings={"tto_rounds": tto_rounds, "resolution": resolution,
                                      "n_chamfer": n_chamfer, "n_lfd_rotations": n_lfd_rotations,
                                      "training_density": bool(training_density)},
                            warnings=warnings, stitched=stitched, family=family)


# ----------------------------------------------------------------------------- files

def command_line(category: str, protocol: str, count: int, seed: int = 0, family: str = "classic") -> str:
    """The ``coalesce-lite evaluate`` command of an evaluation (``--seed``, ``--family`` only when not the default).

    >>> command_line("mug", "gt", 5)
    'coalesce-lite evaluate --category mug --protocol gt --count 5'
    >>> command_line("chair", "mixed", 10, family="stool")
    'coalesce-lite evaluate --category chair --protocol mixed --count 10 --family stool'
    """
    line = f"coalesce-lite evaluate --category {category} --protocol {protocol} --count {count}"
    return line + (f" --seed {seed}" if seed else "") + (f" --family {family}" if family != "classic" else "")


def results_stem(category: str, protocol: str, family: str = "classic") -> str:
    """The file name stem of an evaluation's results: ``chair_gt``, or ``chair-stool_gt`` for a family.

    >>> results_stem("chair", "gt"), results_stem("mug", "jitter", "bowl")
    ('chair_gt', 'mug-bowl_jitter')
    """
    return f"{category}_{protocol}" if family == "classic" else f"{category}-{family}_{protocol}"


def _format(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    return str(value)


def _markdown(result: EvaluationResult) -> str:
    lines = [f"`{result.command}`", ""]
    reachable = {**DEFAULT_SETTINGS, "training_density": result.settings.get("training_density", True)}
    if result.settings != reachable:           # --distinct-samples is in the command
        lines += ["Settings not reachable from that command: "
                  + ", ".join(f"{k}={v}" for k, v in result.settings.items()), ""]
    seeds = ", ".join(str(s) for s in held_out_seeds(result.count))
    family = "" if result.family == "classic" else f" of the family `{result.family}`"
    lines += [f"{result.category}, protocol `{result.protocol}`, {result.count} held-out shapes{family} (seeds "
              f"{seeds}), protocol seed {result.seed}. Means over the shapes; watertight and manifold "
              "are the fractions that pass; LFD is on this library's scale, not the paper's; seconds "
              "are per shape (the method's: one assembly, shared by its three stages).", "",
              "Watertight is not joined. *pieces*: connected pieces of the mesh (faces sharing an edge, "
              "coincident vertices welded; a capped part the joint does not reach is a closed piece of its "
              "own). *joined*: the fraction of shapes whose stitched mesh is one piece with every part sewn "
              "to the joint by at least one seam (not by caps alone); stitched methods only. *reach*: the "
              f"share of a part's cut (boundary-loop vertices) within {REACH_THRESHOLD:g} of the raw joint's "
              "surface (the network's joint before TTO; mean over the parts, then the shapes); rows with a "
              "raw joint only, per part label below.", ""]
    if result.protocol == "mixed":
        lines += [f"Parts from different objects: part i from held-out shape seed + 5 i "
                  f"({', '.join(f'{k} {v}' for k, v in mixed_sources(result.category, 4, result.family).items())} for "
                  "the first). No ground truth: the Chamfer and light field distances do not apply.", ""]
    lines += ["| method | CD x10^3 | LFD | watertight | manifold | pieces | joined | reach | joint gap "
              "| s method | s CD | s LFD |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    formats = [("chamfer_x1e3", ".3f"), ("lfd", ".2f"), ("watertight", ".2f"), ("manifold", ".2f"),
               ("pieces", ".1f"), ("joined", ".2f"), ("reach", ".2f"),
               ("joint_gap", ".4f"), ("seconds_method", ".2f"), ("seconds_chamfer", ".3f"),
               ("seconds_lfd", ".2f")]
    for method in result.methods:
        m = result.means[method]
        cells = ["-" if math.isnan(m[key]) else format(m[key], fmt) for key, fmt in formats]
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    lines += ["", *_reach_table(result)]
    return "\n".join(lines) + "\n"


#: The rows of the reach table: (row title, the method whose rows hold that assembly's reach).
_REACH_ROWS = (("before_opt, after_opt, stitched", "stitched"), ("stitched_no_tto", "stitched_no_tto"))


def _reach_table(result: EvaluationResult) -> list:
    """Markdown lines: the raw joint's loop reach per part label of the category (mean, shapes with the part)."""
    labels = PART_NAMES[result.category]
    lines = [f"Loop reach of the raw joint per part label: the share of the part's boundary-loop vertices "
             f"within {REACH_THRESHOLD:g} of the joint's surface before TTO, mean over the n shapes that have "
             "the part; the three stages share one assembly.", ""]
    counts = {}
    for label in labels:
        values = [r[f"reach_{label}"] for r in result.rows if r["method"] == "stitched"]
        counts[label] = sum(math.isfinite(v) for v in values)
    lines += ["| raw joint of | " + " | ".join(f"{label} (n={counts[label]})" for label in labels) + " |",
              "|---|" + "---|" * len(labels)]
    for title, method in _REACH_ROWS:
        if method in result.means:
            m = result.means[method]
            cells = ["-" if math.isnan(m[f"reach_{label}"]) else format(m[f"reach_{label}"], ".2f")
                     for label in labels]
            lines.append(f"| {title} | " + " | ".join(cells) + " |")
    return lines


def write_results(result: EvaluationResult, folder) -> tuple:
    """Write ``<stem>.csv`` (per-shape rows) and ``.md`` (the means), atomically (:func:`results_stem`).

    Parameters
    ----------
    result : EvaluationResult
    folder : str or Path
        Created when missing.

    Returns
    -------
    (Path, Path)
        The CSV and the Markdown file.
    """
    from data_gen.io import atomic_write

    if not isinstance(result, EvaluationResult):
        raise ValueError(f"result must be an EvaluationResult, got {type(result).__name__}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in result.rows:
        writer.writerow([_format(row[c]) for c in COLUMNS])
    stem = results_stem(result.category, result.protocol, result.family)
    csv_path = atomic_write(folder / f"{stem}.csv", lambda f: f.write(text.getvalue().encode()))
    md_path = atomic_write(folder / f"{stem}.md", lambda f: f.write(_markdown(result).encode()))
    return csv_path, md_path


def render_stitched(result: EvaluationResult, folder, *, ncols: int = 5) -> Path:
    """Write ``<stem>.png`` (:func:`results_stem`): the method's stitched mesh of every shape, titled.

    Each title names the shape (under ``mixed``, the source of every part) and
    whether the mesh is watertight.

    Returns
    -------
    Path
    """
    import matplotlib.pyplot as plt

    from . import viz

    if not isinstance(result, EvaluationResult):
        raise ValueError(f"result must be an EvaluationResult, got {type(result).__name__}")
    if not result.stitched:
        raise ValueError("the result holds no stitched meshes to render")
    images, titles = [], []
    for shape_seed, mesh in result.stitched.items():
        images.append(viz.render_mesh(mesh, camera=result.category, size=(320, 320)))
        who = (" + ".join(f"{k} {v}" for k, v in mixed_sources(result.category, shape_seed, result.family).items())
               if result.protocol == "mixed" else f"{result.category} {shape_seed}")
        titles.append(f"{who}\n{'watertight' if mesh.is_watertight else 'NOT watertight'}")
    figure = viz.show_grid(images, titles, ncols=min(ncols, len(images)))
    try:
        return viz.save_png(figure, Path(folder) / f"{results_stem(result.category, result.protocol, result.family)}.png")
    finally:
        plt.close(figure)


def read_rows(path) -> list:
    """Read the rows of a CSV written by :func:`write_results` back, with their types.

    A CSV written before the connection measures (columns :data:`LEGACY_COLUMNS`) is read
    too, with ``joined`` and the reach columns NaN (its ``pieces`` is ``mesh.body_count``).

    Returns
    -------
    list of dict
        Keys :data:`COLUMNS`; ``shape_seed`` and ``pieces`` int, ``watertight`` and ``manifold`` bool,
        ``joined`` bool or NaN, the other numbers float, ``category``, ``protocol``, ``method`` str.
    """
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        columns = tuple(reader.fieldnames or ())
        if columns not in (COLUMNS, LEGACY_COLUMNS):
            raise ValueError(f"{path} is not an evaluation CSV: its columns are {reader.fieldnames}")
        rows = []
        for raw in reader:
            row = {col: raw.get(col, "nan") for col in COLUMNS}
            row["shape_seed"] = int(row["shape_seed"])
            row["pieces"] = int(row["pieces"])
            for col in ("watertight", "manifold"):
                row[col] = row[col] == "true"
            row["joined"] = {"true": True, "false": False}.get(row["joined"], math.nan)
            for col in COLUMNS[4:]:
                if col not in ("watertight", "manifold", "pieces", "joined"):
                    row[col] = float(row[col])
            rows.append(row)
    return rows


def connection_table(tables: dict, method: str = "stitched") -> str:
    """A Markdown table of how well one method joins the parts, one line per (category, protocol).

    Parameters
    ----------
    tables : dict of (str, str) to list of dict
        ``{(category, protocol): rows}``, the rows as :func:`read_rows` returns them.
    method : str, default "stitched"
        The method whose rows are summarised (``"stitched"`` or ``"stitched_no_tto"``).

    Returns
    -------
    str
        Columns: shapes, one piece (count), joined by seams (count), mean pieces, and the raw
        joint's mean loop reach per part label of the category (``-`` where no shape has the part).

    Raises
    ------
    ValueError
        No rows of ``method`` in some table.
    """
    lines = ["| category | protocol | shapes | one piece | joined | mean pieces | reach per part |",
             "|---|---|---:|---:|---:|---:|---|"]
    for (category, protocol), rows in tables.items():
        mine = [r for r in rows if r["method"] == method]
        if not mine:
            raise ValueError(f"the {category}/{protocol} rows hold no {method!r} rows")
        joined = sum(r["joined"] is True for r in mine)
        reach = []
        for label in PART_NAMES[category]:
            values = [r[f"reach_{label}"] for r in mine if math.isfinite(r[f"reach_{label}"])]
            reach.append(f"{label} {np.mean(values):.2f}" if values else f"{label} -")
        lines.append(f"| {category} | {protocol} | {len(mine)} | {sum(r['pieces'] == 1 for r in mine)} | "
                     f"{joined} | {np.mean([r['pieces'] for r in mine]):.1f} | {', '.join(reach)} |")
    return "\n".join(lines) + "\n"
