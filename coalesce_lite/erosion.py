"""Erosion: cut every part back by ``tau`` from the segmentation boundary.

COALESCE (paper Sec. 3) removes the neighbourhood of every joint before
it learns to synthesise joints: parts taken from different objects rarely fit
at their seams (a round leg under a square seat hole, arms outside the seat),
and erosion turns all those different seams into the same, predictable gap.

Two erosions live here:

* :func:`erode_points` - the network input: surface samples, points within
  ``tau`` of the boundary dropped, ``n_points`` per part ordered by distance
  to the joint (the first ``n_local`` feed the local encoder branch);
* :func:`erode` - the mesh version used for stitching: each part as an open
  mesh whose cut follows the ``d = tau`` isoline of the exact distance ``d``
  to the boundary (band refinement plus marching triangles).

:func:`boundary_loops` chains the open edges of an eroded part into directed
loops, the seams that Poisson stitching later closes (the tracing itself, like
all mesh connectivity here, is :mod:`coalesce_lite.topology`'s).

Presence rule (shared by both erosions): a part is *present* when, after
erosion, it still has at least :data:`MIN_POINTS` kept surface samples (or, for
meshes, at least one face) and the mean extent of the kept geometry's bounding
box exceeds :data:`MIN_EXTENT` times the shape's bbox diagonal (the authors'
0.01 rule).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ._checks import check_labels, check_mesh, check_positive_int, check_seed, check_tau
from .surface import boundary_distance, sample_surface, segmentation_boundary
from .topology import MeshTopology, topology, weld_vertices
from .settings import MIN_FRAGMENT

__all__ = ["PartPoints", "erode", "erode_points", "boundary_loops", "drop_fragments", "MIN_POINTS", "MIN_EXTENT",
           "MIN_FRAGMENT"]

#: A part needs at least this many kept surface samples to count as present.
MIN_POINTS = 32
#: ... and a kept bounding box whose mean extent exceeds this fraction of the diagonal.
MIN_EXTENT = 0.01
#: Finest refinement allowed near the cut (the face count grows like 1 / edge_length).
MIN_EDGE_LENGTH = 0.001


def _diagonal(mesh: trimesh.Trimesh) -> float:
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    if not diag > 0:
        raise ValueError("mesh is degenerate: its bounding box has zero diagonal")
    return diag


def _big_enough(points: np.ndarray, diag: float) -> bool:
    if len(points) == 0:
        return False
    extent = points.max(axis=0) - points.min(axis=0)
    return bool(extent.mean() > MIN_EXTENT * diag)


# --------------------------------------------------------------------------- points

@dataclass
class PartPoints:
    """Eroded per-part point clouds, the input of the COALESCE encoders.

    Attributes
    ----------
    points : (P, n_points, 3) float32
        Block ``i`` belongs to ``part_names[i]``; all zeros when absent.
    normals : (P, n_points, 3) float32
        Unit face normals of the samples (zeros when absent).
    joint_distance : (P, n_points) float32
        Distance of each point to the segmentation boundary, ascending within
        a block (so ``points[i, :n_local]`` are the points nearest the joint);
        ``inf`` when the shape has a single part, zeros when absent.
    present : (P,) bool
    part_names : list of str
    n_local : int
    """

    points: np.ndarray
    normals: np.ndarray
    joint_distance: np.ndarray
    present: np.ndarray
    part_names: list
    n_local: int

    @property
    def local_points(self) -> np.ndarray:
        """(P, n_local, 3) float32: the points nearest the joint, per part."""
        return self.points[:, :self.n_local]


def erode_points(mesh, face_labels, part_names, *, n_surface: int = 16384, n_points: int = 2048,
                 n_local: int = 512, tau: float = 0.05, seed: int = 0) -> PartPoints:
    """Sample the surface, drop points within ``tau`` of the joints, pick per part.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The whole labelled shape.
    face_labels : (F,) int array_like
        Indices into ``part_names``.
    part_names : sequence of str
        All part names of the category (absent parts get an all-zero block).
    n_surface : int
        Surface samples of the whole shape before erosion.
    n_points : int
        Points per part; drawn without replacement from the part's kept
        samples, with replacement only when it has fewer than ``n_points``.
    n_local : int
        Size of the local-branch prefix, ``<= n_points``.
    tau : float
        Erosion radius as a fraction of the bbox diagonal (a point is dropped
        when its distance to the boundary is below ``tau * diagonal``). 0 keeps
        every point (no erosion: the erosion ablation of
        :mod:`coalesce_lite.baselines`); the points are still sorted by their
        distance to the joint.
    seed : int

    Returns
    -------
    PartPoints

    Examples
    --------
    >>> import data_gen
    >>> s = data_gen.generate("mug", seed=0)
    >>> pp = erode_points(s.mesh, s.face_labels, s.part_names)
    >>> pp.points.shape, bool(pp.present.all())
    ((2, 2048, 3), True)
    """
    mesh = check_mesh(mesh)
    names = list(part_names)
    labels = check_labels(face_labels, len(mesh.faces), names)
    tau = 0.0 if not isinstance(tau, bool) and tau == 0 else check_tau(tau)      # 0: no erosion
    seed = check_seed(seed)
    n_surface = check_positive_int(n_surface, "n_surface")
    n_points = check_positive_int(n_points, "n_points")
    n_local = check_positive_int(n_local, "n_local")
    if n_local > n_points:
        raise ValueError(f"n_local ({n_local}) must not exceed n_points ({n_points})")
    diag = _diagonal(mesh)

    samples = sample_surface(mesh, labels, n=n_surface, seed=seed)
    dist = boundary_distance(samples.points, segmentation_boundary(mesh, labels))
    kept = dist >= tau * diag
    rng = np.random.default_rng([seed, 2])  # independent of the sampling stream

    P = len(names)
    points = np.zeros((P, n_points, 3), dtype=np.float32)
    normals = np.zeros((P, n_points, 3), dtype=np.float32)
    joint = np.zeros((P, n_points), dtype=np.float32)
    present = np.zeros(P, dtype=bool)
    for i in range(P):
        idx = np.flatnonzero(kept & (samples.labels == i))
        if len(idx) < MIN_POINTS or not _big_enough(samples.points[idx], diag):
            continue
        pick = rng.choice(idx, size=n_points, replace=len(idx) < n_points)
        pick = pick[np.argsort(dist[pick], kind="stable")]
        points[i] = samples.points[pick]
        normals[i] = samples.normals[pick]
        joint[i] = dist[pick]
        present[i] = True
    return PartPoints(points=points, normals=normals, joint_distance=joint, present=present,
                      part_names=names, n_local=n_local)


# --------------------------------------------------------------------------- mesh

def _split_edges(verts, faces, data, dist, marked, edges, edge_of, segments):
    """Split the marked edges at their midpoints; faces split 1->2, 1->3 or 1->4.

    ``data`` is a list of per-face arrays (labels, flags) that children inherit.
    Children keep the parent's winding.
    """
    mid_id = np.full(len(edges), -1, dtype=np.int64)
    chosen = np.flatnonzero(marked)
    mid_id[chosen] = len(verts) + np.arange(len(chosen))
    mids = 0.5 * (verts[edges[chosen, 0]] + verts[edges[chosen, 1]])
    verts = np.concatenate([verts, mids])
    dist = np.concatenate([dist, boundary_distance(mids, segments)])

    m = mid_id[edge_of]  # (F, 3): midpoint of edge k = (v_k, v_k+1), or -1
    mask = (m >= 0) @ np.array([1, 2, 4])
    keep = mask == 0
    out_f, out_d = [faces[keep]], [[x[keep] for x in data]]
    # rotate each pattern to a canonical one: one marked edge -> edge 0;
    # two -> edges 0 and 1; all three need no rotation
    rotation = {1: 0, 2: 1, 4: 2, 3: 0, 6: 1, 5: 2, 7: 0}
    for code, r in rotation.items():
        sel = np.flatnonzero(mask == code)
        if len(sel) == 0:
            continue
        v0, v1, v2 = np.roll(faces[sel], -r, axis=1).T
        m0, m1, m2 = np.roll(m[sel], -r, axis=1).T
        if code in (1, 2, 4):
            new = [(v0, m0, v2), (m0, v1, v2)]
        elif code in (3, 6, 5):    # the quad v0 m0 m1 v2 is split along its shorter diagonal
            short = (np.linalg.norm(verts[v0] - verts[m1], axis=1)
                     <= np.linalg.norm(verts[m0] - verts[v2], axis=1))
            new = [(m0, v1, m1), (v0, m0, np.where(short, m1, v2)),
                   (np.where(short, v0, m0), m1, v2)]
        else:
            new = [(v0, m0, m2), (m0, v1, m1), (m2, m1, v2), (m0, m1, m2)]
        out_f += [np.stack(t, 1) for t in new]
        out_d += [[x[sel] for x in data]] * len(new)
    data = [np.concatenate([d[k] for d in out_d]) for k in range(len(data))]
    return verts, np.concatenate(out_f), data, dist


def _flip_round(verts, topo: MeshTopology, labels, active):
    """One round of Delaunay edge flips between coplanar faces of one label.

    The CSG output is full of slivers (long fans across flat faces) and
    bisecting a sliver only makes more slivers, so refinement flips edges
    (Lawson) between pairs of ``active`` faces: only pairs of coplanar
    triangles with the same label whose opposite angles sum to more than pi
    (then the quad is convex), so the surface and the winding do not change.
    ``topo`` is the topology of the faces.  Returns the new faces (the same
    array when nothing flipped) and the number of flips.
    """
    faces, edges, order = topo.faces, topo.edges, topo.half_edge_order
    count, start = topo.edge_face_count, topo.edge_start
    inner = np.flatnonzero(count == 2)
    h1, h2 = order[start[inner]], order[start[inner] + 1]
    f, g = h1 // 3, h2 // 3
    pick = active[f] & active[g] & (labels[f] == labels[g])
    f, g, h1, h2 = f[pick], g[pick], h1[pick], h2[pick]
    k1, k2 = h1 % 3, h2 % 3
    a = faces[f, k1]
    b = faces[f, (k1 + 1) % 3]
    c = faces[f, (k1 + 2) % 3]
    e = faces[g, (k2 + 2) % 3]
    ok = (faces[g, k2] == b) & (c != e)
    tri = verts[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    ok &= np.einsum("ij,ij->i", normal[f], normal[g]) > 1 - 1e-12

    def cot(apex):
        u, w = verts[a] - verts[apex], verts[b] - verts[apex]
        return np.einsum("ij,ij->i", u, w) / np.maximum(np.linalg.norm(np.cross(u, w), axis=1), 1e-300)

    score = cot(c) + cot(e)  # < 0: the opposite angles sum to more than pi
    cand = np.flatnonzero(ok & (score < -1e-9))
    if len(cand) == 0:
        return faces, 0
    # the new diagonal must not exist already (it would make a non-manifold edge)
    n = len(verts)
    ekey = edges[:, 0] * n + edges[:, 1]
    ckey = np.minimum(c[cand], e[cand]) * n + np.maximum(c[cand], e[cand])
    pos = np.minimum(np.searchsorted(ekey, ckey), len(ekey) - 1)
    cand = cand[ekey[pos] != ckey]
    # an independent set: a face flips only its worst edge; ties go to the lower edge
    rank = np.empty(len(cand), dtype=np.int64)
    rank[np.lexsort((cand, score[cand]))] = np.arange(len(cand))
    best = np.full(len(faces), len(cand))
    np.minimum.at(best, f[cand], rank)
    np.minimum.at(best, g[cand], rank)
    win = cand[(best[f[cand]] == rank) & (best[g[cand]] == rank)]
    faces = faces.copy()
    faces[f[win]] = np.stack([c[win], a[win], e[win]], 1)
    faces[g[win]] = np.stack([c[win], e[win], b[win]], 1)
    return faces, len(win)


def _refine(verts, faces, labels, dist, t, h, segments, max_rounds=60):
    """Refine until every face that may cross ``d = t`` has edges <= ``h``.

    ``d`` is 1-Lipschitz, so on a face with longest edge ``L`` every point ``x``
    has ``max_v d(v) - L <= d(x) <= min_v d(v) + L``.  A face for which that
    range misses ``t`` lies wholly on one side of the isoline: it is marked
    settled, and so are its children if a neighbour's split cuts it.  Each
    round bisects the longest edge of every unsettled face that may cross and
    is still longer than ``h``, then flips edges between unsettled faces.
    """
    settled = np.zeros(len(faces), dtype=bool)
    for _ in range(max_rounds):
        topo = MeshTopology.of(None, faces)
        faces, flipped = _flip_round(verts, topo, labels, ~settled)
        if flipped:
            topo = MeshTopology.of(None, faces)
        edges, edge_of = topo.edges, topo.edge_of
        length = np.linalg.norm(verts[edges[:, 1]] - verts[edges[:, 0]], axis=1)
        face_len = length[edge_of]
        L = face_len.max(axis=1)
        dv = dist[faces]
        may_cross = (dv.max(axis=1) - L < t) & (dv.min(axis=1) + L > t)
        settled |= ~may_cross
        split = ~settled & (L > h)
        if not split.any():
            return verts, faces, labels, dist
        marked = np.zeros(len(edges), dtype=bool)
        marked[edge_of[split, np.argmax(face_len[split], axis=1)]] = True
        verts, faces, (labels, settled), dist = _split_edges(
            verts, faces, [labels, settled], dist, marked, edges, edge_of, segments)
    raise RuntimeError("erosion refinement did not converge")  # pragma: no cover


def _edge_root(a, b, fa, fb, t, segments, tol, max_iter=40):
    """Per row, a point between ``a`` (d >= t) and ``b`` (d < t) with d >= t, d ~ t.

    Illinois false position on the exact distance along each edge; returns the
    parameter ``x`` in [0, 1) of the bracket end that keeps ``d >= t``, once
    ``d(x) - t < tol`` or the bracket is shorter than ``tol``.
    """
    n = len(a)
    lo, hi = np.zeros(n), np.ones(n)
    flo, fhi = fa - t, fb - t
    side = np.zeros(n, dtype=np.int8)
    length = np.linalg.norm(b - a, axis=1)
    todo = np.flatnonzero((flo >= tol) & (length > tol))
    for _ in range(max_iter):
        if len(todo) == 0:
            break
        l, h, fl, fh = lo[todo], hi[todo], flo[todo], fhi[todo]
        x = np.clip(l - fl * (h - l) / (fh - fl), l, h)
        fx = boundary_distance(a[todo] + x[:, None] * (b[todo] - a[todo]), segments) - t
        up = fx >= 0
        lo[todo] = np.where(up, x, l)
        flo[todo] = np.where(up, fx, fl)
        hi[todo] = np.where(up, h, x)
        fhi[todo] = np.where(up, fh, fx)
        # Illinois: halve the value kept at the end that did not move twice in a row
        s = side[todo]
        fhi[todo] = np.where(up & (s == 1), fhi[todo] / 2, fhi[todo])
        flo[todo] = np.where(~up & (s == -1), flo[todo] / 2, flo[todo])
        side[todo] = np.where(up, 1, -1)
        done = (flo[todo] < tol) | ((hi[todo] - lo[todo]) * length[todo] < tol)
        todo = todo[~done]
    return lo


def _cut(verts, faces, labels, dist, t, segments, tol, snap=0.01):
    """Keep the ``d >= t`` side of every face (marching triangles)."""
    inside = dist[faces] >= t
    count = inside.sum(axis=1)
    topo = MeshTopology.of(None, faces)
    edges, edge_of = topo.edges, topo.edge_of
    ins = dist[edges] >= t
    cross = np.flatnonzero(ins[:, 0] != ins[:, 1])
    a = np.where(ins[cross, 0], edges[cross, 0], edges[cross, 1])  # the kept end
    b = np.where(ins[cross, 0], edges[cross, 1], edges[cross, 0])
    x = _edge_root(verts[a], verts[b], dist[a], dist[b], t, segments, tol)
    cut_id = np.full(len(edges), -1, dtype=np.int64)
    near = x < snap  # the isoline passes (almost) through the kept vertex: reuse it
    cut_id[cross[near]] = a[near]
    fresh = cross[~near]
    cut_id[fresh] = len(verts) + np.arange(len(fresh))
    new_pts = verts[a[~near]] + x[~near, None] * (verts[b[~near]] - verts[a[~near]])
    verts = np.concatenate([verts, new_pts])

    out_f, out_l = [faces[count == 3]], [labels[count == 3]]
    c = cut_id[edge_of]  # crossing vertex on edge k = (v_k, v_k+1)
    for n_in in (1, 2):
        sel = np.flatnonzero(count == n_in)
        if len(sel) == 0:
            continue
        # rotate: one kept vertex -> it is v0; two kept -> the dropped one is v2
        target = inside[sel] if n_in == 1 else ~inside[sel]
        r = np.argmax(target, axis=1) if n_in == 1 else (np.argmax(target, axis=1) + 1) % 3
        idx = (r[:, None] + np.arange(3)) % 3
        v = np.take_along_axis(faces[sel], idx, 1)
        e = np.take_along_axis(c[sel], idx, 1)
        lab = labels[sel]
        if n_in == 1:  # kept corner v0, cut points on edges 0 (v0v1) and 2 (v2v0)
            out_f.append(np.stack([v[:, 0], e[:, 0], e[:, 2]], 1))
            out_l.append(lab)
        else:          # kept v0, v1; cut points on edges 1 (v1v2) and 2 (v2v0)
            out_f += [np.stack([v[:, 0], v[:, 1], e[:, 1]], 1), np.stack([v[:, 0], e[:, 1], e[:, 2]], 1)]
            out_l += [lab, lab]
    faces, labels = np.concatenate(out_f), np.concatenate(out_l)
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])
    return verts, faces[ok], labels[ok]


def erode(mesh, face_labels, part_names, tau: float = 0.05, *, edge_length: float = 0.005,
          refine: bool = True) -> dict:
    """Erode every part of a labelled mesh by ``tau`` from the segmentation boundary.

    The exact distance ``d`` to the boundary (:func:`~coalesce_lite.surface.boundary_distance`)
    is evaluated at the vertices; faces that may cross ``d = tau`` are refined
    by edge bisection until their edges are at most ``edge_length`` long (new
    vertices get the exact distance too), then each face crossing the isoline
    is cut along it (marching triangles; the crossing point on each edge is
    found on the exact distance, with ``d >= tau`` guaranteed) and the
    ``d >= tau`` side is kept.  Face winding follows the input.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The whole labelled shape (usually watertight).
    face_labels : (F,) int array_like
        Indices into ``part_names``.
    part_names : sequence of str
    tau : float
        Erosion radius, a fraction of the bbox diagonal, in (0, 0.5).
    edge_length : float
        Longest edge of the faces that cross the cut, a fraction of the bbox
        diagonal, in [``MIN_EDGE_LENGTH``, ``tau``].  Between two cut vertices
        the cut deviates from the true isoline by about ``edge_length**2 / (8 R)``
        (``R`` its radius of curvature).
    refine : bool
        ``False`` gives the naive erosion instead: no refinement, no cut, every
        face with a vertex closer than ``tau`` removed whole (for comparison).

    Returns
    -------
    dict of str to trimesh.Trimesh
        One open mesh per present part (see the module's presence rule), in
        ``part_names`` order; a part with several pieces (four legs) is one
        mesh with several connected components.  Duplicate input vertices are
        merged.

    Examples
    --------
    >>> import data_gen
    >>> s = data_gen.generate("chair", seed=0)
    >>> parts = erode(s.mesh, s.face_labels, s.part_names, tau=0.05)
    >>> sorted(parts) == sorted(s.present_parts)
    True
    """
    mesh = check_mesh(mesh)
    names = list(part_names)
    labels = check_labels(face_labels, len(mesh.faces), names)
    tau = check_tau(tau)
    try:
        edge_length = float(edge_length)
    except (TypeError, ValueError):
        raise ValueError(f"edge_length must be a number, got {edge_length!r}") from None
    if not (np.isfinite(edge_length) and MIN_EDGE_LENGTH <= edge_length <= tau):
        raise ValueError(f"edge_length must lie in [{MIN_EDGE_LENGTH}, tau={tau}] (a fraction of the "
                         f"bbox diagonal), got {edge_length!r}")
    diag = _diagonal(mesh)
    t, h = tau * diag, edge_length * diag

    verts, faces, _ = weld_vertices(mesh.vertices, mesh.faces)
    segments = segmentation_boundary(mesh, labels)
    dist = boundary_distance(verts, segments)
    if refine:
        verts, faces, labels, dist = _refine(verts, faces, labels, dist, t, h, segments)
        verts, faces, labels = _cut(verts, faces, labels, dist, t, segments, tol=1e-9 * diag)
    else:
        keep = (dist[faces] >= t).all(axis=1)
        faces, labels = faces[keep], labels[keep]

    parts = {}
    for i, name in enumerate(names):
        f = faces[labels == i]
        if len(f) == 0:
            continue
        used, local = np.unique(f, return_inverse=True)
        if not _big_enough(verts[used], diag):
            continue
        parts[name] = trimesh.Trimesh(verts[used], local.reshape(-1, 3), process=False)
    return parts


# --------------------------------------------------------------------------- loops

def boundary_loops(part_mesh, min_length: int = 0) -> list:
    """The open boundary of a mesh as closed, directed loops of vertex indices.

    Orientation convention (the stitching stage relies on it): every loop
    runs the same way as the faces' half-edges.  For consecutive vertices
    ``(a, b)`` of a loop, wrapping around from the last to the first, the
    directed edge ``a -> b`` occurs in exactly one face (``(a, b)``,
    ``(b, c)`` or ``(c, a)`` of a face ``(a, b, c)``) and ``b -> a`` occurs in
    none.  With counter-clockwise faces seen from outside (outward normals),
    the surface lies to the left of the loop seen from outside, so the loop
    around a hole in a surface runs clockwise seen from outside the solid
    (its vector area ``0.5 * sum(v_i x v_i+1)`` points into the solid).  A
    patch that closes the hole consistently (a synthesised joint) must run
    through its boundary the opposite way, ``b -> a``.

    Every boundary edge is used by exactly one loop, exactly once.  At a pinch
    vertex (several boundary edges leave it, as where two cut lines touch)
    the loop continues with the outgoing boundary edge of the same face fan
    it arrived in (rotate around the vertex through faces until the next
    boundary edge), which is deterministic and keeps the sheets apart; such
    a vertex then appears in several loops, or twice in one loop.  This is
    ``topology(part_mesh, weld="unique").boundary_loops("fan")``
    (:meth:`coalesce_lite.topology.MeshTopology.boundary_loops`); build the
    :class:`~coalesce_lite.topology.MeshTopology` yourself to ask it more.

    Parameters
    ----------
    part_mesh : trimesh.Trimesh
        An open, consistently wound mesh (for example a value of :func:`erode`).
        Vertices with identical coordinates are merged before tracing.
    min_length : int
        Loops with fewer vertices are left out (default 0: none are; loops
        of a valid mesh always have at least 3 vertices).  The authors drop
        loops of 6 vertices or fewer before stitching (``min_length=7``).

    Returns
    -------
    loops : list of (k,) int64 arrays
        Indices into ``part_mesh.vertices`` (where duplicates were merged, the
        lowest index of the duplicates); the first vertex is not repeated at
        the end.  Each loop starts at its lowest index; loops are ordered by
        their first two vertices.  Empty for a closed mesh.

    Raises
    ------
    ValueError
        If an edge has more than two faces or two faces run through an edge in
        the same direction (inconsistent winding): loops would be ambiguous.

    Examples
    --------
    >>> import trimesh
    >>> square = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
    ...                          [[0, 1, 2], [0, 2, 3]], process=False)
    >>> [loop.tolist() for loop in boundary_loops(square)]
    [[0, 1, 2, 3]]
    """
    mesh = check_mesh(part_mesh, "part_mesh")
    if isinstance(min_length, (bool, np.bool_)) or not isinstance(min_length, (int, np.integer)) \
            or min_length < 0:
        raise ValueError(f"min_length must be a non-negative integer, got {min_length!r}")
    return topology(mesh, weld="unique").boundary_loops("fan", min_length=min_length)


def drop_fragments(part_mesh, min_fraction: float = MIN_FRAGMENT):
    """An eroded part without the slivers that erosion can cut off it.

    Where two cut lines of :func:`erode` pass close to each other they can leave a
    sliver of the part on its own: a few dozen faces between two eroded regions,
    with a boundary loop too short or too narrow to meet a joint. Stitching caps such
    a sliver, and it stays a closed piece of its own next to the assembled shape.
    This drops every piece (faces joined over edges, coincident vertices welded, as
    :func:`coalesce_lite.metrics.piece_count` counts them) whose area is below
    ``min_fraction`` of the part's area (the largest piece always stays); the legs of
    a chair, each a quarter of its leg part, or the spindles of a back stay.

    Parameters
    ----------
    part_mesh : trimesh.Trimesh
        (V, 3) vertices, (F, 3) faces, e.g. a value of :func:`erode`.
    min_fraction : float in [0, 1), default 0.005
        0 keeps everything.

    Returns
    -------
    mesh : trimesh.Trimesh
        ``part_mesh`` itself when nothing is dropped; otherwise its kept faces, unused
        vertices removed (``process=False``, the kept faces in their order).
    dropped : list of (int, float)
        Face count and share of the part's area of every dropped piece.

    Raises
    ------
    ValueError
        ``part_mesh`` not a Trimesh, or ``min_fraction`` outside [0, 1).

    Examples
    --------
    >>> import trimesh
    >>> big = trimesh.creation.box()
    >>> speck = trimesh.creation.box(extents=[0.02] * 3).apply_translation([2, 0, 0])
    >>> mesh, dropped = drop_fragments(trimesh.util.concatenate([big, speck]))
    >>> len(mesh.faces), dropped
    (12, [(12, 0.0004)])
    """
    if not isinstance(part_mesh, trimesh.Trimesh):
        raise ValueError(f"part_mesh must be a trimesh.Trimesh, got {type(part_mesh).__name__}")
    min_fraction = float(min_fraction)
    if not 0.0 <= min_fraction < 1.0:
        raise ValueError(f"min_fraction must be in [0, 1), got {min_fraction}")
    faces = np.asarray(part_mesh.faces, dtype=np.int64).reshape(-1, 3)
    if min_fraction == 0.0 or len(faces) == 0:
        return part_mesh, []
    verts = np.asarray(part_mesh.vertices, dtype=np.float64)
    topo = MeshTopology.of(verts, faces, weld="lowest")
    labels, count = topo.face_components()
    if count < 2:
        return part_mesh, []
    area = np.asarray(part_mesh.area_faces, dtype=np.float64)[topo.face_index]
    piece_area = np.bincount(labels, weights=area, minlength=count)
    share = piece_area / max(float(piece_area.sum()), np.finfo(float).tiny)
    small = share < min_fraction
    small[np.argmax(share)] = False                      # the largest piece always stays
    if not small.any():
        return part_mesh, []
    dropped = [(int(np.sum(labels == k)), round(float(share[k]), 4)) for k in np.flatnonzero(small)]
    keep = np.ones(len(faces), dtype=bool)
    keep[topo.face_index[small[labels]]] = False
    used, local = np.unique(faces[keep], return_inverse=True)
    return trimesh.Trimesh(verts[used], local.reshape(-1, 3), process=False), dropped
