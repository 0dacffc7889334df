"""Measures of shapes, joints and connection (paper section 4, in miniature).

Measures of trained networks over a dataset split (alignment errors, joint IoU) are in
:mod:`coalesce_lite.network_metrics`; this module only measures meshes, points and
occupancies, so it sits below the networks.

Joint IoU probes (:func:`joint_volume_points`, :func:`eroded_occupancy`)
    The dilated joint volume of a shape (the voxels the samples of
    :func:`coalesce_lite.sampling.joint_focused_samples` call group 0) is
    probed at its voxel centres. Occupancies compared there with the true one:
    ``eroded``, the eroded parts alone, the predictor that fills nothing (a point
    inside the shape counts as eroded-part material when the surface point nearest
    to it survives erosion: boundary distance at least ``tau``); a network's field
    thresholded at 0.5; and their union, what the assembled shape holds. :func:`iou`
    compares two of them.

Shape distances (:func:`chamfer_distance`, :func:`light_field_distance`)
    The paper's table measures between an output mesh and the ground truth.

Connection (:func:`piece_count`, :func:`is_joined`, :func:`loop_reach`)
    Watertight is not joined: a part that no seam reaches is capped and stays a
    closed piece of its own. :func:`piece_count` counts the pieces of a mesh,
    :func:`is_joined` says whether a stitched mesh is one piece because seams join
    every part to the joint, and :func:`loop_reach` measures, per part, how much of
    its cut the network's joint reaches at all (the share of boundary-loop vertices
    within 0.01 of the joint's surface).

>>> import data_gen
>>> from coalesce_lite.metrics import joint_volume_points, iou
>>> s = data_gen.generate("mug", 0)
>>> jv = joint_volume_points(s.mesh, s.face_labels, s.part_names, resolution=64)
>>> jv.points.shape[1], 0.0 < iou(jv.eroded, jv.inside) < 1.0
(3, True)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ._checks import (check_labels, check_mesh, check_nonnegative_float, check_points, check_positive_int,
                      check_seed, check_tau)
from .erosion import boundary_loops
from .occupancy import contains
from .settings import N_CHAMFER, REACH_THRESHOLD
from .sampling import joint_focused_samples
from .surface import boundary_distance, sample_surface, segmentation_boundary

__all__ = ["JointVolume", "joint_volume_points", "eroded_occupancy", "iou",
           "chamfer_distance", "light_field_distance",
           "piece_count", "piece_labels", "is_joined", "loop_reach", "loop_distances", "loop_gaps", "REACH_THRESHOLD"]

N_SURFACE = 65536        # surface samples that decide which interior points are eroded-part material


@dataclass
class JointVolume:
    """Voxel-centre probes of one shape's dilated joint volume.

    Attributes
    ----------
    points : (K, 3) float32
        Centres of the joint-volume voxels (all of them, or a seeded subset
        of ``max_points``).
    inside : (K,) bool
        True occupancy of the whole shape.
    eroded : (K,) bool
        Occupancy of the eroded parts alone (:func:`eroded_occupancy`).
    n_voxels : int
        Voxels in the joint volume before any subsetting.
    """

    points: np.ndarray
    inside: np.ndarray
    eroded: np.ndarray
    n_voxels: int


def iou(pred, truth) -> float:
    """Intersection over union of two boolean occupancies of the same points.

    Parameters
    ----------
    pred, truth : (K,) bool array_like

    Returns
    -------
    float
        1.0 when both are empty.

    >>> iou([True, True, False], [True, False, False])
    0.5
    """
    a, b = np.asarray(pred, dtype=bool), np.asarray(truth, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"pred and truth must have the same shape, got {a.shape} and {b.shape}")
    union = int(np.count_nonzero(a | b))
    return 1.0 if union == 0 else int(np.count_nonzero(a & b)) / union


def eroded_occupancy(mesh, face_labels, part_names, points, *, tau: float = 0.05,
                     inside=None, seed: int = 0, n_surface: int = N_SURFACE) -> np.ndarray:
    """Which points lie inside the eroded parts (the shape minus what erosion removes).

    A point counts when it is inside the shape and the surface sample
    nearest to it lies at least ``tau`` from the segmentation boundary, i.e.
    the solid is cut where its nearest surface was eroded away. Deep inside
    a thick part this keeps everything; in a wall or a leg near a joint it
    removes the slab whose surface erosion took.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Watertight, part-labelled shape.
    face_labels : (F,) int array_like
    part_names : sequence of str
    points : (K, 3) array_like
    tau : float
        The erosion radius the parts were eroded with.
    inside : (K,) bool array_like, optional
        Known occupancy of ``points`` (saves the inside test).
    seed : int
        Seed of the surface samples.
    n_surface : int
        Surface samples (65536 by default: about 0.004 apart on a unit-diagonal shape).

    Returns
    -------
    (K,) bool
    """
    mesh = check_mesh(mesh)
    labels = check_labels(face_labels, len(mesh.faces), part_names)
    tau = check_tau(tau)
    points = check_points(points)
    inside = contains(mesh, points) if inside is None else np.asarray(inside, dtype=bool)
    if inside.shape != (len(points),):
        raise ValueError(f"inside must have shape ({len(points)},), got {inside.shape}")
    surf = sample_surface(mesh, labels, n=n_surface, seed=check_seed(seed))
    kept = boundary_distance(surf.points, segmentation_boundary(mesh, labels)) >= tau
    _, nearest = cKDTree(surf.points).query(points)
    return inside & kept[nearest]


def joint_volume_points(mesh, face_labels, part_names, *, tau: float = 0.05, resolution: int = 256,
                        max_points: int | None = 32768, seed: int = 0) -> JointVolume:
    """Probe points of the dilated joint volume with true and eroded-part occupancy.

    Parameters
    ----------
    mesh, face_labels, part_names
        A normalised, watertight, part-labelled shape (``data_gen.generate``).
    tau : float
        Erosion radius (0.05 for chairs and mugs).
    resolution : int
        Voxel grid of the joint volume (256: the one the training samples use).
    max_points : int or None
        Keep at most this many voxel centres (a seeded uniform subset; None: all).
    seed : int

    Returns
    -------
    JointVolume
    """
    seed = check_seed(seed)
    if max_points is not None:
        max_points = check_positive_int(max_points, "max_points (None: every point)")
    js = joint_focused_samples(mesh, face_labels, part_names, n=10, resolution=resolution,
                               tau=tau, seed=seed)
    voxels = js.joint_voxels.astype(np.int64)
    n_voxels = len(voxels)
    if max_points is not None and n_voxels > max_points:
        pick = np.random.default_rng(seed).choice(n_voxels, size=int(max_points), replace=False)
        voxels = voxels[np.sort(pick)]
    points = -0.5 + (voxels + 0.5) * js.voxel_size
    inside = contains(mesh, points)
    eroded = eroded_occupancy(mesh, face_labels, part_names, points, tau=tau, inside=inside, seed=seed)
    return JointVolume(points=points.astype(np.float32), inside=inside, eroded=eroded,
                       n_voxels=int(n_voxels))


# ----------------------------------------------------------------------------- shape metrics (paper tables)



def _chamfer_points(x, name: str, n_points: int, seed: int) -> np.ndarray:
    """Area-uniform surface samples of a mesh, or a point array checked as it is."""
    import trimesh

    if isinstance(x, trimesh.Trimesh):
        mesh = check_mesh(x, name)
        area = mesh.area_faces
        if not np.isfinite(area.sum()) or area.sum() <= 0:
            raise ValueError(f"{name} has zero surface area: every face is degenerate")
        rng = np.random.default_rng(seed)
        face = rng.choice(len(area), size=n_points, p=area / area.sum())
        u, v = rng.random(n_points), rng.random(n_points)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        tri = mesh.triangles[face]
        return tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    if isinstance(x, np.ndarray):
        points = check_points(x, name)
        if len(points) == 0:
            raise ValueError(f"{name} has no points")
        return points
    raise ValueError(f"{name} must be a trimesh.Trimesh or an (N, 3) array, got {type(x).__name__}")


def chamfer_distance(mesh_a, mesh_b, n_points: int = N_CHAMFER, seed: int = 0) -> float:
    """Symmetric Chamfer distance between two surfaces, in the convention of the paper's tables.

    ``CD = mean_i min_j |a_i - b_j|^2 + mean_j min_i |a_i - b_j|^2``: squared
    Euclidean distances, the mean over the points of each direction, the two
    directions summed (not halved), as in IM-NET/BSP-Net evaluation and
    :func:`coalesce_lite.losses.chamfer`. Each mesh is sampled at ``n_points``
    area-uniform surface points (4096 by default; seeded, the same seed for
    both, so identical meshes give exactly 0); nearest neighbours are exact
    (``scipy.spatial.cKDTree``). The paper reports ``CD x 10^3`` for shapes
    normalised to a unit bounding-box diagonal: multiply by 1000 to compare.

    Sampling alone puts a floor under the value: two independent 4096-point
    samples of the same unit-diagonal chair are 0.10e-3 to 0.15e-3 apart
    (a mug, with more surface, 0.25e-3); the floor falls as ``1 / n_points``
    (16384 points: 0.025e-3 to 0.04e-3 for chairs). For scale: the paper's
    sine warp ``y += 0.02 sin(4 pi z)`` moves a chair by 0.19e-3.

    Parameters
    ----------
    mesh_a, mesh_b : trimesh.Trimesh or (N, 3) float array
        Meshes are sampled; point arrays are used as they are.
    n_points : int
        Surface samples per mesh.
    seed : int
        Seed of the surface sampling.

    Returns
    -------
    float
        In squared units of the input (unit-diagonal shapes: ~1e-4 .. 1e-3 for close shapes).

    >>> import numpy as np
    >>> chamfer_distance(np.zeros((1, 3)), np.array([[0.0, 0, 0], [0, 0, 2.0]]))  # 0 + (0 + 4) / 2
    2.0
    """
    from ._checks import check_positive_int
    n_points = check_positive_int(n_points, "n_points")
    seed = check_seed(seed)
    a = _chamfer_points(mesh_a, "mesh_a", n_points, seed)
    b = _chamfer_points(mesh_b, "mesh_b", n_points, seed)
    a_to_b, _ = cKDTree(b).query(a)
    b_to_a, _ = cKDTree(a).query(b)
    return float(np.mean(a_to_b ** 2) + np.mean(b_to_a ** 2))


def light_field_distance(mesh_a, mesh_b) -> float:
    """Light field distance (Chen et al. 2003) between two meshes or their descriptors.

    A thin entry point to :func:`coalesce_lite.lightfield.light_field_distance`
    (read that module for the method and where it differs from the original);
    to evaluate many shapes, compute each one's
    :func:`coalesce_lite.lightfield.light_field_descriptor` once and pass those.

    Parameters
    ----------
    mesh_a, mesh_b : trimesh.Trimesh or coalesce_lite.lightfield.LightFieldDescriptor

    Returns
    -------
    float
        0 for identical shapes; not on the scale of the paper's tables.
    """
    from .lightfield import light_field_distance as _lfd
    return _lfd(mesh_a, mesh_b)


# ----------------------------------------------------------------------------- connection

#: Default ``threshold`` of :func:`loop_reach`: 0.01 in units of the unit-diagonal shape
#: (about one cell of the 128^3 joint extraction).


def _check_trimesh(mesh, name: str, *, allow_empty: bool = False):
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"{name} must be a trimesh.Trimesh, got {type(mesh).__name__}")
    if not allow_empty and (len(mesh.faces) == 0 or len(mesh.vertices) == 0):
        raise ValueError(f"{name} is empty: it has no faces")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{name} has vertices with NaN or infinite coordinates")
    return mesh


def _face_pieces(vertices, faces) -> np.ndarray:
    """(F,) component label per face: faces meet over a shared edge once identical vertex positions are welded."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64)
    # weld: one index per distinct position (+ 0.0 makes -0.0 and 0.0 one position)
    _, weld = np.unique(np.asarray(vertices, dtype=np.float64) + 0.0, axis=0, return_inverse=True)
    f = weld.reshape(-1)[faces]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    n = int(f.max()) + 1
    key = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])
    owner = np.tile(np.arange(len(f)), 3)
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    same = key[1:] == key[:-1]
    graph = coo_matrix((np.ones(int(same.sum())), (owner[:-1][same], owner[1:][same])),
                       shape=(len(f), len(f)))
    return connected_components(graph, directed=False)[1]


def piece_labels(mesh) -> np.ndarray:
    """The piece of every face, as :func:`piece_count` counts them.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        (V, 3) vertices, (F, 3) faces.

    Returns
    -------
    (F,) int64
        Labels ``0 .. piece_count(mesh) - 1``; faces with one label form one piece.

    Raises
    ------
    ValueError
        ``mesh`` not a Trimesh, or with NaN or infinite vertices.

    Examples
    --------
    >>> import trimesh
    >>> a, b = trimesh.creation.box(), trimesh.creation.box()
    >>> _ = b.apply_translation([2.0, 0, 0])
    >>> np.bincount(piece_labels(trimesh.util.concatenate([a, b]))).tolist()   # faces per piece
    [12, 12]
    """
    mesh = _check_trimesh(mesh, "mesh", allow_empty=True)
    return np.asarray(_face_pieces(mesh.vertices, mesh.faces), dtype=np.int64)


def piece_count(mesh) -> int:
    """The connected pieces of a mesh's surface: faces joined over shared edges, coincident vertices welded.

    Two faces are in one piece when a chain of faces links them in which each
    neighbour shares an edge with the next, once vertices at identical
    positions (bit-exact coordinates, no tolerance) are treated as one vertex.
    So pieces of a mesh that only *index* separate copies of the same points
    along a common edge (an unwelded crease) count as one piece, while pieces
    that merely touch at a single point (the vertex copies that
    :func:`coalesce_lite.stitching.cap_holes` makes where two sheets meet at
    one point, or any other point contact) stay apart: a point contact is not a
    join. Nearby but not coincident surfaces (a cap through a joint that runs
    on into the part) stay apart too. Unreferenced vertices are ignored.

    ``mesh.body_count`` instead counts vertex-connected groups of the mesh as
    indexed (unwelded, unreferenced vertices counting one each); on the
    stitched meshes of :func:`coalesce_lite.assembly.assemble` (seams share vertex
    indices, no unreferenced or non-manifold vertices) the two agree, and so does
    ``len(Assembly.pieces())``.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        (V, 3) vertices, (F, 3) faces; any winding, open or closed.

    Returns
    -------
    int
        0 for a mesh without faces.

    Raises
    ------
    ValueError
        ``mesh`` not a Trimesh, or with NaN or infinite vertices.

    Examples
    --------
    >>> import trimesh
    >>> a, b = trimesh.creation.box(), trimesh.creation.box()
    >>> _ = b.apply_translation([2.0, 0, 0])
    >>> piece_count(trimesh.util.concatenate([a, b]))                  # two boxes apart
    2
    >>> _ = b.apply_translation([-1.0, 0, 0])                          # now sharing a face plane
    >>> piece_count(trimesh.util.concatenate([a, b]))                  # touching over edges: welded
    1
    """
    labels = piece_labels(mesh)
    return int(labels.max()) + 1 if len(labels) else 0


def is_joined(mesh, seams, parts) -> bool:
    """Whether a stitched mesh is one piece *joined by seams*.

    Definition: a part is **joined** when at least one of its boundary loops is
    closed onto the joint by a seam ring (``StitchResult.seams``), not by a
    cap; the mesh is **joined** when it is one piece (:func:`piece_count` is 1)
    and every present part is joined. A part closed by caps alone, or one
    without any open boundary, is not joined even where its caps touch or
    overlap other surfaces; a capped part loop of a part that is joined
    elsewhere is allowed (what it leaves apart is caught by the piece count:
    a leg capped off the joint is a closed piece of its own). So is a part sewn
    only to a joint island that does not reach the other parts (a blob of joint
    capping a chair leg): the part has its seam, the piece count says the mesh is
    not one piece. On a stitching fallback (``seams`` empty for every part)
    nothing is joined.

    This applies to the stitched pipeline only; a mesh that was not stitched
    (the eroded parts, the naive or whole-shape baselines) has no seams to ask
    about: see :func:`piece_count` for those.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The stitched mesh (``Assembly.mesh`` or ``StitchResult.mesh``).
    seams : dict of str to (sequence of int or int)
        Per part, the loops a seam closes (``StitchResult.seams``) or their number;
        a part missing from it has none.
    parts : dict of str to trimesh.Trimesh, or iterable of str
        The present parts (their names are what counts).

    Returns
    -------
    bool

    Raises
    ------
    ValueError
        ``mesh`` not a Trimesh or without faces, no parts, ``seams`` not a dict, a seam
        count below 0, or a part in ``seams`` that is not among ``parts``.

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box()
    >>> is_joined(box, {"seat": [0]}, ["seat"]), is_joined(box, {"seat": []}, ["seat"])
    (True, False)
    """
    from collections.abc import Mapping

    mesh = _check_trimesh(mesh, "mesh")
    names = [str(k) for k in parts] if not isinstance(parts, str) else [parts]
    if not names:
        raise ValueError("parts is empty: give the names (or the dict) of the present parts")
    if not isinstance(seams, Mapping):
        raise ValueError(f"seams must be a dict of part name to stitched loop numbers (StitchResult.seams), "
                         f"got {type(seams).__name__}")
    unknown = [k for k in seams if k not in names]
    if unknown:
        raise ValueError(f"unknown part(s) {unknown} in seams: the present parts are {names}")
    counts = {}
    for name, value in seams.items():
        count = int(value) if isinstance(value, (int, np.integer)) and not isinstance(value, bool) \
            else len(value)
        if count < 0:
            raise ValueError(f"seams[{name!r}] must be a count >= 0 or a list of loop numbers, got {value!r}")
        counts[name] = count
    return bool(piece_count(mesh) == 1 and all(counts.get(name, 0) >= 1 for name in names))


def loop_reach(parts, joint_mesh, threshold: float = REACH_THRESHOLD, *, names=None) -> dict:
    """Per part, the share of its boundary-loop vertices within ``threshold`` of the joint's surface.

    How much of each part's cut a joint reaches: 1.0 when every loop vertex of the
    part lies within ``threshold`` of the joint's triangles (distance to the surface,
    not to its vertices), 0.0 when the joint stays away from all of them. Measured on
    the network's raw joint (``Assembly.stages["raw_joint"]`` with the parts of
    ``stages["aligned"]``) it says which loops the joint could be stitched to at all.
    The loops are those of :func:`coalesce_lite.erosion.boundary_loops`, all loops of
    a part pooled (a leg part of four legs: the vertices of its four cuts).

    The distances are those of :func:`loop_distances` (exact
    point-to-triangle distances), thresholded.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Placed eroded parts (open along their cuts), keyed by part name.
    joint_mesh : trimesh.Trimesh
        The joint, with faces (an empty joint reaches nothing: callers that may have
        one give every part 0.0 themselves).
    threshold : float >= 0, default 0.01
        In the parts' units (unit-diagonal shapes: 0.01 is about one cell of a 128^3
        extraction).
    names : sequence of str, optional
        The category's part names (``data_gen.PART_NAMES[category]``): the result then
        has exactly these keys, in this order, NaN for a part not in ``parts``.

    Returns
    -------
    dict of str to float
        Keys: ``names`` if given, else the keys of ``parts``; values in [0, 1], NaN for an
        absent part or one without an open boundary.

    Raises
    ------
    ValueError
        ``parts`` not a non-empty dict of non-empty Trimeshes, ``joint_mesh`` not a
        Trimesh or without faces, a negative or non-finite ``threshold``, a part not
        among ``names``.

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box()
    >>> open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)   # one square hole
    >>> loop_reach({"body": open_box}, box)
    {'body': 1.0}
    >>> far = box.copy().apply_translation([0, 0, 5.0])
    >>> loop_reach({"body": open_box}, far, names=["body", "handle"])
    {'body': 0.0, 'handle': nan}
    """
    from collections.abc import Mapping

    if not isinstance(parts, Mapping) or not parts:
        raise ValueError(f"parts must be a non-empty dict of part name to trimesh.Trimesh, got {parts!r:.80}")
    for name, part in parts.items():
        _check_trimesh(part, f"part {name!r}")
    joint_mesh = _check_trimesh(joint_mesh, "joint_mesh")
    threshold = check_nonnegative_float(threshold, "threshold")
    keys = list(parts)
    if names is not None:
        keys = [str(n) for n in names]
        unknown = [k for k in parts if k not in keys]
        if unknown:
            raise ValueError(f"unknown part(s) {unknown}: the part names are {keys}")

    distances = loop_distances({name: parts[name] for name in keys if name in parts}, joint_mesh)
    return {name: float(np.mean(distances[name] <= threshold)) if name in distances else float("nan")
            for name in keys}


# ----------------------------------------------------------------------------- seams: loop to joint distances

def loop_gaps(parts, joint_mesh) -> dict:
    """Per part, the mean distance from its boundary-loop vertices to the joint's surface.

    How closely the joint meets each seam (0: the joint runs through every loop vertex).

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Placed eroded parts (open along their cuts).
    joint_mesh : trimesh.Trimesh

    Returns
    -------
    dict of str to float
        Only parts with an open boundary; empty when the joint has no faces.

    Examples
    --------
    >>> box = trimesh.creation.box()
    >>> open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)
    >>> {k: round(v, 6) for k, v in loop_gaps({"body": open_box}, box).items()}
    {'body': 0.0}
    """
    return {name: float(np.mean(d)) for name, d in loop_distances(parts, joint_mesh).items()}


def loop_distances(parts, joint_mesh) -> dict:
    """Per part, the distance of every boundary-loop vertex to the joint's surface (its triangles).

    Exact point-to-triangle distances (``trimesh.proximity.closest_point``), not distances to
    the joint's vertices: a loop vertex over the middle of a large joint triangle is at the
    distance to that triangle.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Placed eroded parts (open along their cuts).
    joint_mesh : trimesh.Trimesh or None

    Returns
    -------
    dict of str to (K,) float64 array
        Only parts with an open boundary, K their loop vertices (the loops of
        :func:`~coalesce_lite.erosion.boundary_loops` one after the other); empty when the
        joint is None or has no faces.

    Examples
    --------
    >>> box = trimesh.creation.box()
    >>> open_box = trimesh.Trimesh(box.vertices, box.faces[2:], process=False)
    >>> {k: v.shape for k, v in loop_distances({"body": open_box}, box).items()}
    {'body': (4,)}
    """
    if joint_mesh is None or len(joint_mesh.faces) == 0:
        return {}
    out = {}
    for name, part in parts.items():
        loops = boundary_loops(part)
        if loops:
            vertices = np.asarray(part.vertices)[np.concatenate(loops)]
            out[name] = trimesh.proximity.closest_point(joint_mesh, vertices)[1]
    return out
