"""Labelled surface samples and distances to the segmentation boundary.

The segmentation boundary of a part-labelled mesh is the set of mesh edges
whose two faces carry different part labels (a polyline network where, for
example, a chair leg meets the seat).  Erosion (paper Sec. 3) removes
everything closer than ``tau`` to it, so this module provides three things:

* :func:`sample_surface` - area-weighted, seeded surface samples with face
  normals and part labels;
* :func:`segmentation_boundary` - the boundary edges as ``(E, 2, 3)`` segments;
* :func:`boundary_distance` - the exact Euclidean distance from points to the
  nearest of those segments.

Mesh connectivity (welding, edges and their faces) comes from
:mod:`coalesce_lite.topology`; :func:`weld_vertices` is that module's, kept here too.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ._checks import check_mesh, check_points, check_seed
from .topology import MeshTopology, weld_vertices

#: Up to this many segments, :func:`boundary_distance` simply tries them all.
BRUTE_FORCE_SEGMENTS = 384
#: Target number of KD-tree samples placed along the segments (speed only).
SEGMENT_SAMPLES = 2048

__all__ = ["SurfaceSamples", "sample_surface", "segmentation_boundary", "boundary_distance",
           "weld_vertices"]


@dataclass
class SurfaceSamples:
    """Points on a mesh surface with their face normals and part labels.

    Attributes
    ----------
    points : (n, 3) float64
    normals : (n, 3) float64
        Unit normal of the face each point lies on.
    labels : (n,) int64
        Part label of that face.
    face_index : (n,) int64
        Index into ``mesh.faces``.
    """

    points: np.ndarray
    normals: np.ndarray
    labels: np.ndarray
    face_index: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def _labels_for(mesh: trimesh.Trimesh, face_labels) -> np.ndarray:
    labels = np.asarray(face_labels)
    if labels.ndim != 1 or len(labels) != len(mesh.faces):
        raise ValueError(f"face_labels has shape {labels.shape}, expected ({len(mesh.faces)},): "
                         "one label per face")
    if not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"face_labels must be integers, got dtype {labels.dtype}")
    return labels.astype(np.int64, copy=False)


def sample_surface(mesh, face_labels, n: int = 16384, seed: int = 0) -> SurfaceSamples:
    """Area-weighted random points on the surface, with normals and labels.

    Faces are chosen by stratified sampling of the cumulative area (sample
    ``i`` uses ``(i + u_i) / n`` with ``u_i`` uniform), which spreads points
    more evenly than independent draws while keeping the density proportional
    to area; the position inside a face is uniform (square-root barycentric
    trick).  The same ``seed`` gives the same samples.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    face_labels : (F,) int array_like
    n : int
        Number of points, at least 1.
    seed : int

    Returns
    -------
    SurfaceSamples

    Examples
    --------
    >>> import trimesh, numpy as np
    >>> box = trimesh.creation.box()
    >>> s = sample_surface(box, np.zeros(len(box.faces), int), n=100, seed=1)
    >>> s.points.shape, s.labels.dtype
    ((100, 3), dtype('int64'))
    """
    mesh = check_mesh(mesh)
    labels = _labels_for(mesh, face_labels)
    seed = check_seed(seed)
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    n = int(n)
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    total = area.sum()
    if not total > 0:
        raise ValueError("mesh has zero surface area: cannot sample it")
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(area) / total
    u = (np.arange(n) + rng.random(n)) / n
    face = np.minimum(np.searchsorted(cdf, u, side="right"), len(area) - 1)
    rng.shuffle(face)  # stratification orders points by face index; don't leak that order
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    tri = np.asarray(mesh.vertices, dtype=np.float64)[mesh.faces[face]]
    points = ((1 - r1)[:, None] * tri[:, 0] + (r1 * (1 - r2))[:, None] * tri[:, 1]
              + (r1 * r2)[:, None] * tri[:, 2])
    normals = np.asarray(mesh.face_normals, dtype=np.float64)[face]
    return SurfaceSamples(points=points, normals=normals, labels=labels[face],
                          face_index=face.astype(np.int64))


def segmentation_boundary(mesh, face_labels) -> np.ndarray:
    """Mesh edges shared by faces of different part labels, as segments.

    Vertices with identical coordinates are merged first, so a mesh whose
    parts were stored with duplicated seam vertices gives the same boundary.
    An edge counts when the faces around it carry at least two labels (this
    also covers non-manifold edges).

    Parameters
    ----------
    mesh : trimesh.Trimesh
    face_labels : (F,) int array_like

    Returns
    -------
    segments : (E, 2, 3) float64
        Endpoints of each boundary edge, in a deterministic order; ``E == 0``
        for a mesh with a single label.

    Examples
    --------
    >>> import trimesh, numpy as np
    >>> box = trimesh.creation.box()
    >>> labels = (box.triangles_center[:, 0] > 0).astype(int)
    >>> segmentation_boundary(box, labels).shape[1:]
    (2, 3)
    """
    mesh = check_mesh(mesh)
    labels = _labels_for(mesh, face_labels)
    verts, faces, _ = weld_vertices(mesh.vertices, mesh.faces)
    topo = MeshTopology.of(verts, faces)       # welded, degenerate faces kept (they carry labels)
    lo, hi = topo.edge_value_range(labels)
    chosen = topo.edges[lo != hi]
    return verts[chosen].reshape(-1, 2, 3)


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact distances between rows: ``points[i]`` to segment ``(a[i], b[i])``.

    All three arrays are ``(N, 3)`` float64 (or broadcastable); zero-length
    segments are treated as points.
    """
    ab = b - a
    ap = points - a
    den = np.einsum("...j,...j->...", ab, ab)
    num = np.einsum("...j,...j->...", ap, ab)
    t = np.divide(num, den, out=np.zeros(np.broadcast(num, den).shape), where=den > 0)
    t = np.clip(t, 0.0, 1.0)
    diff = ap - t[..., None] * ab
    return np.sqrt(np.einsum("...j,...j->...", diff, diff))


def _segment_samples(segments: np.ndarray):
    """Points along every segment, at most ``h`` apart, and their segment ids."""
    length = np.linalg.norm(segments[:, 1] - segments[:, 0], axis=1)
    scale = float(np.max(np.abs(segments))) if len(segments) else 1.0
    # about SEGMENT_SAMPLES samples in all (more when there are more segments):
    # a dense chain keeps the candidate shell of boundary_distance thin
    h = min(float(np.mean(length)), float(length.sum()) / SEGMENT_SAMPLES)
    h = max(h, 1e-9 * max(scale, 1.0))
    count = np.maximum(np.ceil(length / h).astype(np.int64), 1) + 1  # both endpoints
    seg_id = np.repeat(np.arange(len(segments)), count)
    start = np.cumsum(count) - count
    t = (np.arange(len(seg_id)) - start[seg_id]) / (count[seg_id] - 1)
    pts = segments[seg_id, 0] + t[:, None] * (segments[seg_id, 1] - segments[seg_id, 0])
    # consecutive samples of one segment are length/(count-1) <= h apart
    spacing = float(np.max(length / (count - 1)))
    return pts, seg_id, spacing


def _brute_distance(p: np.ndarray, seg: np.ndarray, budget: int = 1 << 16) -> np.ndarray:
    """Minimum over all segments, in cache-sized chunks of point-segment pairs."""
    a = seg[:, 0]
    ab = seg[:, 1] - a
    length = np.sqrt(np.einsum("ij,ij->i", ab, ab))
    u = np.divide(ab, length[:, None], out=np.zeros_like(ab), where=length[:, None] > 0)
    (ax, ay, az), (ux, uy, uz) = a.T, u.T
    out = np.empty(len(p))
    step = max(1, budget // len(seg))
    for i in range(0, len(p), step):
        q = p[i:i + step]
        dx, dy, dz = q[:, 0:1] - ax, q[:, 1:2] - ay, q[:, 2:3] - az
        s = dx * ux
        s += dy * uy
        s += dz * uz
        np.clip(s, 0.0, length, out=s)  # arc length of the closest point
        dx -= s * ux
        dy -= s * uy
        dz -= s * uz
        dx *= dx
        dx += dy * dy
        dx += dz * dz
        out[i:i + step] = dx.min(axis=1)
    return np.sqrt(out)


def boundary_distance(points, segments, k: int = 16) -> np.ndarray:
    """Exact Euclidean distance from each point to the nearest segment.

    With few segments (at most ``BRUTE_FORCE_SEGMENTS``) every segment is
    tried.  Otherwise a KD-tree over points placed along the segments (at most
    ``s`` apart, endpoints included) proposes candidate segments and the
    answer is the exact point-to-segment distance minimised over them.

    Why the candidates always contain the nearest segment: let ``m`` be the
    smallest exact distance found so far for a query ``q`` and let ``S*``
    be the truly nearest segment with closest point ``c*``, ``|q - c*| = d* <=
    m``.  Some sample of ``S*`` lies within ``s/2`` of ``c*``, hence within
    ``d* + s/2 <= m + s/2`` of ``q``.  So once the ``j`` nearest samples have
    been tried and the ``j``-th lies farther than ``m + s/2``, no untried
    segment can be nearer.  Queries that fail this test are retried with 8
    times more samples, up to all of them (which is brute force).  No
    tolerance or tuned radius is involved: the result equals the brute-force
    minimum (up to rounding).

    Parameters
    ----------
    points : (N, 3) array_like
    segments : (E, 2, 3) array_like
        For example from :func:`segmentation_boundary`; ``E`` may be 0.
    k : int
        Number of nearest samples tried first (speed only, not accuracy).

    Returns
    -------
    distance : (N,) float64
        ``inf`` everywhere when there are no segments (a one-part shape).

    Examples
    --------
    >>> seg = np.array([[[0., 0, 0], [1, 0, 0]]])
    >>> boundary_distance([[0.5, 2, 0], [-3, 0, 4]], seg)
    array([2., 5.])
    """
    p = check_points(points)
    seg = np.asarray(segments, dtype=np.float64)
    if seg.size == 0:
        return np.full(len(p), np.inf)
    if seg.ndim != 3 or seg.shape[1:] != (2, 3):
        raise ValueError(f"segments must have shape (E, 2, 3), got {seg.shape}")
    if not np.all(np.isfinite(seg)):
        raise ValueError("segments contain NaN or infinite values")
    if len(p) == 0:
        return np.zeros(0)
    if len(seg) <= BRUTE_FORCE_SEGMENTS:
        return _brute_distance(p, seg)
    samples, seg_id, spacing = _segment_samples(seg)
    tree = cKDTree(samples)
    best = np.full(len(p), np.inf)
    todo = np.arange(len(p))
    j = max(int(k), 1)
    while len(todo):
        j = min(j, len(samples))
        near_d, near_i = tree.query(p[todo], k=j)
        near_d, near_i = near_d.reshape(len(todo), j), near_i.reshape(len(todo), j)
        cand = seg_id[near_i]
        exact = point_segment_distance(p[todo, None, :], seg[cand, 0], seg[cand, 1]).min(axis=1)
        best[todo] = np.minimum(best[todo], exact)
        if j == len(samples):
            break
        slack = 0.5 * spacing + 1e-12 * (1.0 + best[todo])  # rounding slack only
        todo = todo[near_d[:, -1] <= best[todo] + slack]
        j *= 8
    return best
