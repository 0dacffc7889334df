"""Poisson mesh stitching of eroded parts and a synthesised joint (the paper's supplement).

Stitching has four steps and three checks and repairs of the result:

1. **Loop correspondence** (:func:`match_loop`, :func:`match_loops`): for each
   directed boundary loop ``S`` of each eroded part, a closed edge path ``T``
   on the joint mesh that follows it.
2. **Cutting** (:func:`cut_joint`): the joint mesh is split along the
   matched joint loops and the side inside the parts is dropped; where the
   joint surface runs on past a loop, a short extra cut separates the sides
   (a longer one for a part that no loop would sew otherwise).
3. **Blending** (:func:`blend_joint`): a least-squares (Poisson) deformation
   of the cut joint that keeps its edge vectors and pulls its loop vertices
   onto the part loops; the parts are not changed.
4. **Closing the seams** (:func:`ring_faces`, :func:`stitch`): a ring of
   triangles between each part loop and its joint loop, giving one mesh.
5. **Capping what stays open** (:func:`cap_holes`, the fallback): a part
   loop that no seam closes (no joint loop found, or one that cannot be cut
   along) and any open boundary of the joint itself get a fan of triangles
   to their centroid, and a vertex where two sheets meet at one point is
   split, so that the result is closed and manifold (:func:`is_manifold`).
   Every cap is one line of the warnings.  Caps are topological patches:
   where the joint runs on into a part, the cap and the joint intersect.
6. **Uniting overlapping pieces** (:func:`unite_pieces`, ``unite=True``): the
   result can still be several closed pieces, and some overlap (a capped leg
   whose top runs into the seat or the joint).  Every group of closed pieces
   that overlap is replaced by its exact union (manifold3d, as
   ``data_gen.solid`` builds the shapes); pieces apart stay apart.
7. **Counting self-intersections** (:func:`self_intersections`): pairs of
   non-adjacent triangles that meet, in ``stats`` and the warnings.  Uniting
   removes those between the pieces it unites; those inside one piece (a cap
   across a joint that runs on into its part, a blended joint through the part
   beside its seam) stay and are counted.

The joint mesh is read once into a :class:`JointGraph` (duplicates welded, vertex
normals, 1-rings, a KD-tree and its :class:`~coalesce_lite.topology.MeshTopology`) that
matching and cutting share; all mesh connectivity here (half-edges, loops, fans,
closedness) is :mod:`coalesce_lite.topology`'s.

On the 20 + 20 held-out shapes of ``benchmarks/bench_stitching.py`` (shipped
networks, 128^3 joints, ground-truth placement) all 40 outputs are watertight,
manifold and enclose a positive volume; seams close 113 of the mugs' 115 part
loops and 217 of the chairs' 236, the rest are capped.

The distance between a part-loop point ``p`` and a joint vertex ``q`` is the
supplement's

    D(p, q) = ||p - q|| * (2 - n_p . n_q)

with unit normals: it is the Euclidean distance where the normals agree and up
to three times it where they are opposite, so that the walk prefers the side
of a thin joint that faces the same way as the part.  Joint-mesh vertex normals
must point outward (:func:`coalesce_lite.extraction.extract_surface` orients
them so), like the parts'.

The walk (:func:`match_loop`): start at a part-loop vertex ``S[r]`` and the
joint vertex closest to it under ``D`` (exact search over the whole joint
mesh).  Then for each next part-loop vertex ``S[r+1], S[r+2], ...`` (around the
loop and back to ``S[r]``) move over joint-mesh edges: among the current
joint vertex and its 1-ring pick the one closest to the target under ``D``,
and repeat from there while that strictly lowers ``D`` (the authors' code takes
one such step per part vertex; repeating it lets a sparse part loop be
followed over a fine joint mesh too).  Greedy descent can be caught where the
joint surface dips away between the walk and its target (a groove, the inner
corner of a joint round a seat's edge): every neighbour is farther, the
walk stays put and the part loop runs on without it.  So where the walk ends
farther than :data:`JUMP_DISTANCE` (0.02) from its target and the joint
vertex closest to the target is less than half as far, it goes there along
the shortest joint-edge path (:meth:`JointGraph.path`); a walk whose end is
not next to its start is closed the same way.  On the ten held-out gt
chairs of ``results/``, without the jump every start on the seat's long loop
(round the back, the rear legs and the arms: 700-2200 vertices) is caught,
and 5 of the 10 chairs are joined by seams; with it 7 are (9 with the extra
cut of :func:`cut_joint` as well).  Every vertex moved to is appended to the
walk, so consecutive walk vertices share a joint edge.  The walk is given
up when a target ends farther than ``max_distance`` (Euclidean) from its
joint vertex, or when it does not come back to (or next to) its first vertex.
A closed walk that crosses itself is split into simple cycles (each time a
vertex repeats, the stretch since its previous visit is cut out); cycles of
fewer than three vertices are back-and-forth spurs and are dropped, and the
largest remaining cycle is the match.  Several start points are tried
(evenly spaced around the loop); the match covering the most of the part
loop wins, ties broken by the lower mean ``D``.
"""
from __future__ import annotations

import math

import time
from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ._checks import check_mesh, check_positive_float, check_positive_int
from .erosion import boundary_loops
from .topology import MeshTopology, lowest_copies

__all__ = ["LoopMatch", "LoopMatching", "JointGraph", "match_loop", "match_loops", "loop_cost",
           "CutJoint", "cut_joint", "blend_joint", "ring_faces", "StitchResult", "stitch",
           "is_manifold", "cap_holes", "intersecting_pairs", "self_intersections", "unite_pieces",
           "MAX_DISTANCE", "MIN_COVERAGE", "JUMP_DISTANCE", "LEAK_LIMIT", "UNSEWN_LEAK_LIMIT"]

_EMPTY = np.zeros(0, dtype=np.int64)

#: Default ``max_distance`` of the walk.  The authors give up at 0.05.  On the shipped networks' joints
#: (20 + 20 test shapes, benchmarks/bench_stitching.py) 0.1 stitches 287 of 374 part loops instead of
#: 273: a joint often stops short of a leg (mean distance 0.04-0.07 over the loop) or a walk round a
#: large loop strays 0.051 once, and blending pulls such a joint onto the part where a cap would leave
#: a gap (distance to the true shape unchanged or lower on every shape measured).
MAX_DISTANCE = 0.1
#: A joint loop following less of its part loop than this (LoopMatch.coverage) is not a match: good
#: matches measure 0.6-0.99, the stray walks that only touch the part loop 0.06-0.55.
MIN_COVERAGE = 0.55
#: Where the greedy walk ends farther than this from its target part vertex while the joint vertex
#: closest to that target is less than half as far, the walk was caught in a dent of the surface: it
#: jumps there along the shortest joint-edge path.  The part loops of the shipped networks' chairs lie
#: within 0.006-0.022 of their joints, and joint edges at 128^3 are about 0.008 long.
JUMP_DISTANCE = 0.02
#: A loop whose cut does not separate the joint is still cut along when a minimum cut of at most this
#: times the loop's own length separates its part side (:func:`cut_joint`).
LEAK_LIMIT = 0.5
#: The same limit for the loops of a part that no loop sews otherwise: one of them is cut along when
#: its extra cut is at most this times its length.  On training chairs the loops it could take measure
#: 0.72, 0.74 and 0.995 (mixed joined 3 -> 4 of 10, gt unchanged; ``benchmarks/README.md``); a cut as
#: long as the loop itself (1.0, a wrong loop on a tube, ``tests/test_stitching.py``) is refused.
UNSEWN_LEAK_LIMIT = 0.9


def loop_cost(p, n_p, q, n_q) -> np.ndarray:
    """The supplement's distance ``D(p, q) = ||p - q|| (2 - n_p . n_q)``.

    Parameters
    ----------
    p, n_p : (..., 3) array_like of float
        Points and their unit normals.
    q, n_q : (..., 3) array_like of float
        Points and their unit normals (broadcast against ``p``).

    Returns
    -------
    (...,) float64 array

    Examples
    --------
    >>> float(loop_cost([0, 0, 0], [0, 0, 1], [1, 0, 0], [0, 0, -1]))
    3.0
    """
    p, n_p, q, n_q = (np.asarray(a, dtype=np.float64) for a in (p, n_p, q, n_q))
    return np.linalg.norm(p - q, axis=-1) * (2.0 - np.sum(n_p * n_q, axis=-1))


# ----------------------------------------------------------------------------- results

@dataclass(frozen=True)
class LoopMatch:
    """The joint-mesh loop that corresponds to one part loop (or why there is none).

    Attributes
    ----------
    joint_loop : (K,) int64 array
        Joint-mesh vertex indices, a simple closed edge path (no repeated
        vertex; consecutive vertices, last to first included, share a joint
        edge) running the same way as the part loop.  Empty when skipped.
    part_index : (K,) int64 array
        For each joint vertex, the position in the part loop (index into the
        ``part_vertices`` given, or into ``part_loop``) that the walk was
        following when it reached that vertex.  Increases (cyclically) along
        the loop.  Empty when skipped.
    mean_cost : float
        Mean ``D`` over the pairs ``(part_index, joint_loop)``; NaN when skipped.
    mean_distance : float
        Mean Euclidean distance over the same pairs; NaN when skipped.
    coverage : float
        Fraction of the part loop that the joint loop follows: one minus the
        largest cyclic gap between consecutive ``part_index`` values, over the
        loop length.  A full match falls short of 1.0 by about one joint edge
        over the loop's length (0.8-0.98 on 64^3 joints); 0.0 when skipped.
    start : int
        Part-loop position the chosen walk started from (-1 when skipped).
    reason : str or None
        Why the loop was skipped, ``None`` when it was matched.
    part : str or None
        Part name (set by :func:`match_loops`).
    part_loop : (L,) int64 array
        The part loop as vertex indices into the part mesh (set by
        :func:`match_loops`; empty from :func:`match_loop`).
    """

    joint_loop: np.ndarray
    part_index: np.ndarray
    mean_cost: float
    mean_distance: float
    coverage: float
    start: int
    reason: str | None = None
    part: str | None = None
    part_loop: np.ndarray = field(default_factory=lambda: _EMPTY)

    @property
    def matched(self) -> bool:
        """True when a joint loop was found."""
        return self.reason is None


@dataclass(frozen=True)
class LoopMatching:
    """Every part loop of an assembly and its joint loop, or the reason it has none.

    Attributes
    ----------
    loops : list of LoopMatch
        One per part boundary loop, parts in the order of the ``parts`` dict,
        loops in :func:`~coalesce_lite.erosion.boundary_loops` order; loops
        shorter than ``min_length`` are included as skipped.
    warnings : list of str
        One line per skipped loop or unreadable part, for ``Assembly.warnings``.
    """

    loops: list
    warnings: list

    @property
    def matched(self) -> list:
        """The loops that have a joint loop."""
        return [m for m in self.loops if m.matched]

    @property
    def skipped(self) -> list:
        """The loops that were skipped, each with its ``reason``."""
        return [m for m in self.loops if not m.matched]

    def for_part(self, name: str) -> list:
        """The matched loops of part ``name``."""
        return [m for m in self.loops if m.matched and m.part == name]


def _skipped(reason: str, **extra) -> LoopMatch:
    return LoopMatch(_EMPTY, _EMPTY, float("nan"), float("nan"), 0.0, -1, reason, **extra)


# ----------------------------------------------------------------------------- the joint mesh as a graph

class JointGraph:
    """The joint mesh as the loop walk and the cut see it, built once per joint mesh.

    Exact duplicate vertices are merged onto their lowest index (so indices still
    address ``mesh.vertices``) and the faces that this leaves degenerate are dropped
    (:meth:`coalesce_lite.topology.MeshTopology.of` with ``weld="lowest"``).  Pass it
    instead of the joint mesh to :func:`match_loop`, :func:`match_loops` and
    :func:`cut_joint` to build it only once (:func:`stitch` does).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The joint mesh, outward normals.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The mesh it was built from.
    topology : coalesce_lite.topology.MeshTopology
        Its welded topology (``weld="lowest"``).
    vertices : (V, 3) float64
        ``mesh.vertices``.
    rep : (V,) int64
        Each vertex's lowest-index copy.
    faces : (F', 3) int64
        The welded, non-degenerate faces, indices into ``vertices``.
    used : (U,) int64
        The vertices those faces use, ascending.
    normals : (V, 3) float64
        Area-weighted vertex normals of the welded faces (zero for unused vertices).
    edges : (E, 2) int64
        The welded edges ``(a, b)``, ``a < b``, sorted.
    indptr, neighbours : (V + 1,) and (2E,) int64
        The 1-rings: the neighbours of ``v`` are ``neighbours[indptr[v]:indptr[v + 1]]``, ascending.

    Raises
    ------
    ValueError
        ``mesh`` not a Trimesh, empty or with NaN/infinite vertices, or only
        degenerate faces once duplicates are merged.

    Examples
    --------
    >>> import trimesh
    >>> graph = JointGraph(trimesh.creation.box())
    >>> len(graph.used), len(graph.edges), graph.ring(0).tolist()
    (8, 18, [0, 1, 2, 3, 4])
    """

    def __init__(self, mesh):
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"joint_mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
        check_mesh(mesh, "joint_mesh")
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        # merge exact duplicates onto their lowest index, so indices still address mesh.vertices
        self.topology = topo = MeshTopology.of(verts, mesh.faces, weld="lowest")
        self.rep = topo.vertex_map                       # (V,) each vertex's lowest-index copy
        faces = topo.faces
        if len(faces) == 0:
            raise ValueError("joint_mesh has only degenerate faces once duplicate vertices are merged")
        tri = verts[faces]
        weighted = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])   # face normal * 2 area
        normals = np.zeros_like(verts)
        for k in range(3):
            np.add.at(normals, faces[:, k], weighted)
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        self.normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
        edges = topo.edges
        both = np.concatenate([edges, edges[:, ::-1]])
        both = both[np.lexsort((both[:, 1], both[:, 0]))]
        self.indptr = np.searchsorted(both[:, 0], np.arange(len(verts) + 1))
        self.neighbours = both[:, 1]
        self.edges = edges
        self._edge_set = {(int(a), int(b)) for a, b in edges}
        used = np.unique(faces)
        self.mesh = mesh
        self.faces = faces
        self.used = used
        self.vertices = verts
        self.tree = cKDTree(verts[used])
        self._lists = None
        self._csr = None

    def lists(self):
        """Vertices, normals (lists of 3-lists of floats) and 1-rings (list of lists), made once."""
        if self._lists is None:
            self._lists = (self.vertices.tolist(), self.normals.tolist(),
                           [self.neighbours[a:b].tolist() for a, b in zip(self.indptr[:-1], self.indptr[1:])])
        return self._lists

    def path(self, a: int, b: int, limit: float):
        """The shortest edge path from ``a`` to ``b`` (without ``a``, ending at ``b``), or None.

        Edges weigh their Euclidean length; paths longer than ``limit`` are not searched.
        """
        if self._csr is None:
            from scipy.sparse import csr_matrix
            a_, b_ = self.edges[:, 0], self.edges[:, 1]
            w = np.linalg.norm(self.vertices[a_] - self.vertices[b_], axis=1) + 1e-12
            n = len(self.vertices)
            self._csr = csr_matrix((np.concatenate([w, w]), (np.concatenate([a_, b_]), np.concatenate([b_, a_]))),
                                   shape=(n, n))
        from scipy.sparse.csgraph import dijkstra
        dist, pred = dijkstra(self._csr, indices=int(a), return_predecessors=True, limit=float(limit))
        if not np.isfinite(dist[b]):
            return None
        route, v = [], int(b)
        while v != a:
            route.append(v)
            v = int(pred[v])
        return route[::-1]

    def adjacent(self, a: int, b: int) -> bool:
        """Whether vertices ``a`` and ``b`` share a (welded) edge."""
        return (min(a, b), max(a, b)) in self._edge_set

    def ring(self, v: int) -> np.ndarray:
        """``v`` followed by its 1-ring."""
        return np.concatenate([[v], self.neighbours[self.indptr[v]:self.indptr[v + 1]]])

    def closest(self, p: np.ndarray, n: np.ndarray) -> int:
        """The vertex with the smallest ``D`` to ``(p, n)``, exactly (D >= the Euclidean distance)."""
        k = min(16, len(self.used))
        _, idx = self.tree.query(p, k=k)
        idx = self.used[np.atleast_1d(idx)]
        cost = loop_cost(p, n, self.vertices[idx], self.normals[idx])
        best = float(cost.min())
        ball = self.used[np.asarray(self.tree.query_ball_point(p, best * (1 + 1e-12) + 1e-15), dtype=np.int64)]
        if len(ball):
            idx = np.concatenate([idx, ball])
            cost = loop_cost(p, n, self.vertices[idx], self.normals[idx])
        order = np.lexsort((idx, cost))          # lowest cost, then lowest index: deterministic
        return int(idx[order[0]])


def _graph(joint_mesh) -> JointGraph:
    """``joint_mesh`` itself when it is a JointGraph already, else the JointGraph of it."""
    return joint_mesh if isinstance(joint_mesh, JointGraph) else JointGraph(joint_mesh)


# ----------------------------------------------------------------------------- the walk

def _largest_cycle(walk: list, targets: list):
    """Split a closed walk (first vertex not repeated at the end) into simple cycles; the largest."""
    stack, tstack, where, cycles = [], [], {}, []
    for v, t in zip(walk, targets):
        if v in where:
            j = where[v]
            cycles.append((stack[j:], tstack[j:]))
            for u in stack[j + 1:]:
                del where[u]
            del stack[j + 1:], tstack[j + 1:]
            tstack[j] = t
        else:
            where[v] = len(stack)
            stack.append(v)
            tstack.append(t)
    cycles.append((stack, tstack))
    cycles = [c for c in cycles if len(c[0]) >= 3]
    if not cycles:
        return None
    return max(cycles, key=lambda c: len(c[0]))     # first of the largest: deterministic


def _coverage(part_index: np.ndarray, n: int) -> float:
    idx = np.unique(part_index)
    gaps = np.diff(np.concatenate([idx, [idx[0] + n]]))
    return float(1.0 - (gaps.max() - 1) / n)


def _walk(sv, sn, joint: JointGraph, r: int, max_distance: float):
    """One walk from part-loop position ``r``: (cycle vertices, part indices) or a reason string."""
    n = len(sv)
    current = joint.closest(sv[r], sn[r])
    dist = float(np.linalg.norm(joint.vertices[current] - sv[r]))
    if dist > max_distance:
        return f"the joint vertex closest to part-loop vertex {r} is {dist:.3g} away (> max_distance {max_distance:g})"
    walk, targets = [current], [r]
    verts, normals, rings = joint.lists()
    max_moves = len(verts)
    sqrt = math.sqrt

    def cost(v, px, py, pz, qx, qy, qz):
        # loop_cost in plain floats (the same operations in the same order as the numpy
        # form, so the same bits): this loop is most of the stitching time, and numpy's
        # per-call overhead on 3-vectors dominated it
        x, y, z = verts[v]
        a, b, c = normals[v]
        dx, dy, dz = x - px, y - py, z - pz
        return sqrt(dx * dx + dy * dy + dz * dz) * (2.0 - (a * qx + b * qy + c * qz))

    for step in range(1, n + 1):
        t = (r + step) % n
        px, py, pz = (float(v) for v in sv[t])
        qx, qy, qz = (float(v) for v in sn[t])
        best = cost(current, px, py, pz, qx, qy, qz)
        for _ in range(max_moves):
            k, low = -1, best
            for u in rings[current]:            # first of the lowest; staying put wins ties
                c = cost(u, px, py, pz, qx, qy, qz)
                if c < low:
                    k, low = u, c
            if k < 0:
                break
            best, current = low, k
            walk.append(current)
            targets.append(t)
        x, y, z = verts[current]
        dx, dy, dz = x - px, y - py, z - pz
        dist = sqrt(dx * dx + dy * dy + dz * dz)
        if dist > JUMP_DISTANCE:            # caught in a dent: jump to the closest vertex, along the edges
            near = joint.closest(sv[t], sn[t])
            gap = float(np.linalg.norm(joint.vertices[near] - sv[t]))
            route = joint.path(current, near, 4.0 * dist + JUMP_DISTANCE) if gap < 0.5 * dist else None
            if route:
                walk.extend(route)
                targets.extend([t] * len(route))
                current, dist = near, gap
        if dist > max_distance:
            return (f"the walk from part-loop vertex {r} ended {dist:.3g} away from part-loop vertex {t} "
                    f"(> max_distance {max_distance:g})")
    if walk[-1] != walk[0] and not joint.adjacent(walk[-1], walk[0]):
        # close the walk along the edges when its ends are near
        gap = float(np.linalg.norm(joint.vertices[walk[-1]] - joint.vertices[walk[0]]))
        route = joint.path(walk[-1], walk[0], 4.0 * gap + JUMP_DISTANCE) if gap < max_distance else None
        if not route:
            return f"the walk from part-loop vertex {r} did not come back to its first joint vertex"
        walk.extend(route)
        targets.extend([r] * len(route))
    if walk[-1] == walk[0] and len(walk) > 1:
        walk, targets = walk[:-1], targets[:-1]
    cycle = _largest_cycle(walk, targets)
    if cycle is None:
        return f"the walk from part-loop vertex {r} has no cycle of three or more joint vertices"
    return np.asarray(cycle[0], dtype=np.int64), np.asarray(cycle[1], dtype=np.int64)


def _check_loop(part_vertices, part_normals):
    sv = np.asarray(part_vertices, dtype=np.float64)
    sn = np.asarray(part_normals, dtype=np.float64)
    if sv.ndim != 2 or sv.shape[1] != 3 or len(sv) < 3:
        raise ValueError(f"part_vertices must have shape (L, 3) with L >= 3, got {sv.shape}")
    if sn.shape != sv.shape:
        raise ValueError(f"part_normals must have the shape of part_vertices {sv.shape}, got {sn.shape}")
    if not (np.all(np.isfinite(sv)) and np.all(np.isfinite(sn))):
        raise ValueError("part_vertices or part_normals contain NaN or infinite values")
    length = np.linalg.norm(sn, axis=1, keepdims=True)
    sn = np.divide(sn, length, out=np.zeros_like(sn), where=length > 0)
    return sv, sn


def _match(sv, sn, joint: JointGraph, starts: int, max_distance: float) -> LoopMatch:
    n = len(sv)
    best, reasons = None, []
    for r in sorted({(k * n) // starts for k in range(starts)}):
        out = _walk(sv, sn, joint, r, max_distance)
        if isinstance(out, str):
            reasons.append(out)
            continue
        loop, index = out
        cost = loop_cost(sv[index], sn[index], joint.vertices[loop], joint.normals[loop])
        dist = np.linalg.norm(sv[index] - joint.vertices[loop], axis=1)
        m = LoopMatch(loop, index, float(cost.mean()), float(dist.mean()), _coverage(index, n), int(r))
        if best is None or (m.coverage, -m.mean_cost) > (best.coverage, -best.mean_cost):
            best = m
    if best is None:
        return _skipped(f"no start point gave a closed loop ({len(reasons)} tried); first: {reasons[0]}")
    if best.coverage < MIN_COVERAGE:
        return _skipped(f"the best joint loop follows only {best.coverage:.2f} of the part loop "
                        f"(< {MIN_COVERAGE:g})")
    return best


def match_loop(part_vertices, part_normals, joint_mesh, *, starts: int = 4,
               max_distance: float = MAX_DISTANCE) -> LoopMatch:
    """The joint-mesh loop corresponding to one directed part loop (greedy walk, module docstring).

    Parameters
    ----------
    part_vertices : (L, 3) array_like of float
        The part loop's vertices in loop order (``part.vertices[loop]`` for a
        loop from :func:`~coalesce_lite.erosion.boundary_loops`), L >= 3.
    part_normals : (L, 3) array_like of float
        Their outward normals (``part.vertex_normals[loop]``); normalised here.
    joint_mesh : trimesh.Trimesh or JointGraph
        The synthesised joint, vertex normals pointing outward (face winding
        counter-clockwise seen from outside).  Exact duplicate vertices are
        merged (onto the lowest index) before walking.  A :class:`JointGraph`
        of it may be given instead, to reuse one built before.
    starts : int, default 4
        Number of start points, evenly spaced around the part loop.
    max_distance : float, default MAX_DISTANCE (0.1)
        A walk is given up when a part vertex ends farther than this
        (Euclidean, shape units) from its joint vertex.  The authors use
        0.05; here 0.1, see :data:`MAX_DISTANCE`.

    Returns
    -------
    LoopMatch
        ``.matched`` False, with ``.reason``, when no start gave a loop.  Never
        raises for a loop that simply has no counterpart.

    Raises
    ------
    ValueError
        Bad shapes, NaN or infinite values, an empty joint mesh or one that
        is not a Trimesh, ``starts`` not a positive integer, ``max_distance``
        not a positive number.

    Examples
    --------
    >>> import trimesh
    >>> ring = trimesh.creation.cylinder(radius=0.1, height=0.2, sections=32)
    >>> t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    >>> circle = np.stack([0.1 * np.cos(t), 0.1 * np.sin(t), np.full_like(t, 0.1)], axis=1)
    >>> m = match_loop(circle, np.tile([0.0, 0.0, 1.0], (64, 1)), ring)
    >>> m.matched, len(m.joint_loop)
    (True, 32)
    """
    sv, sn = _check_loop(part_vertices, part_normals)
    starts = check_positive_int(starts, "starts")
    max_distance = check_positive_float(max_distance, "max_distance")
    return _match(sv, sn, _graph(joint_mesh), starts, max_distance)


def match_loops(parts, joint_mesh, *, min_length: int = 7, starts: int = 4,
                max_distance: float = MAX_DISTANCE) -> LoopMatching:
    """Match every boundary loop of every eroded part to a loop on the joint mesh.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Eroded parts (values of :func:`~coalesce_lite.erosion.erode`, placed
        where they are assembled), open along their cuts.
    joint_mesh : trimesh.Trimesh or JointGraph
        The synthesised joint, outward normals, or its :class:`JointGraph`
        (see :func:`match_loop`).
    min_length : int, default 7
        Part loops with fewer vertices are skipped (the authors drop loops of
        6 vertices or fewer).
    starts, max_distance
        See :func:`match_loop`.

    Returns
    -------
    LoopMatching
        Every loop, matched or skipped with a reason, and one warning line per
        skipped loop of at least ``min_length`` vertices or unreadable part.

    Raises
    ------
    ValueError
        ``parts`` not a non-empty dict of str to Trimesh, a part or the joint
        mesh empty or with NaN/infinite vertices, bad ``min_length``,
        ``starts`` or ``max_distance``.

    Examples
    --------
    >>> import data_gen                                               # doctest: +SKIP
    >>> s = data_gen.generate("mug", 4)                               # doctest: +SKIP
    >>> parts = erode(s.mesh, s.face_labels, s.part_names)            # doctest: +SKIP
    >>> result = match_loops(parts, joint_mesh)                       # doctest: +SKIP
    >>> [(m.part, len(m.joint_loop)) for m in result.matched]         # doctest: +SKIP
    """
    if not isinstance(parts, dict):
        raise ValueError(f"parts must be a dict of part name to trimesh.Trimesh, got {type(parts).__name__}")
    if not parts:
        raise ValueError("parts is empty: there are no part loops to match")
    for name, mesh in parts.items():
        if not isinstance(name, str):
            raise ValueError(f"parts keys must be part names (str), got {name!r}")
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"parts[{name!r}] must be a trimesh.Trimesh, got {type(mesh).__name__}")
        check_mesh(mesh, f"parts[{name!r}]")
    min_length = check_positive_int(min_length, "min_length", minimum=0)
    starts = check_positive_int(starts, "starts")
    max_distance = check_positive_float(max_distance, "max_distance")
    joint = _graph(joint_mesh)

    loops, warnings = [], []
    for name, mesh in parts.items():
        try:
            part_loops = boundary_loops(mesh)
        except ValueError as err:
            warnings.append(f"part {name!r}: no boundary loops ({err})")
            continue
        normals = np.asarray(mesh.vertex_normals, dtype=np.float64)
        for i, loop in enumerate(part_loops):
            if len(loop) < max(min_length, 3):
                loops.append(_skipped(f"only {len(loop)} vertices (min_length {min_length})",
                                      part=name, part_loop=loop))
                continue
            m = _match(*_check_loop(mesh.vertices[loop], normals[loop]), joint, starts, max_distance)
            loops.append(LoopMatch(m.joint_loop, m.part_index, m.mean_cost, m.mean_distance, m.coverage,
                                   m.start, m.reason, part=name, part_loop=loop))
            if not m.matched:
                warnings.append(f"part {name!r}, loop {i} ({len(loop)} vertices) skipped: {m.reason}")
    return LoopMatching(loops, warnings)


# ----------------------------------------------------------------------------- (ii) cutting

@dataclass(frozen=True)
class CutJoint:
    """The joint mesh cut along its matched loops, with the side inside the parts removed.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The kept joint faces, unreferenced vertices dropped (``process=False``);
        its open boundary is the kept loops.
    loops : list of LoopMatch
        The matches that were cut along, in matching order, with
        ``joint_loop`` re-indexed into ``mesh.vertices``.
    vertex_map : (V,) int64 array
        For each vertex of the input joint mesh its index in ``mesh`` (-1
        where removed; duplicates map like their lowest-index copy).
    warnings : list of str
        One line per matched loop that was not cut along, and why.
    removed_faces : int
        Number of (merged, non-degenerate) joint faces dropped.
    """

    mesh: trimesh.Trimesh
    loops: list
    vertex_map: np.ndarray
    warnings: list
    removed_faces: int


def _sides(loop: np.ndarray, topo: MeshTopology):
    """Faces left (inside the part: ``u -> v``) and right (kept: ``v -> u``) of a directed loop; None if open."""
    after = np.roll(loop, -1)
    inside, outside = topo.half_edge_faces(loop, after), topo.half_edge_faces(after, loop)
    if np.any(inside < 0) or np.any(outside < 0):
        return None
    return inside, outside


def _loop_numbers(matching: LoopMatching) -> list:
    """For each loop of ``matching`` its index among its part's loops (as in the warnings of match_loops)."""
    seen, out = {}, []
    for m in matching.loops:
        out.append(seen.get(m.part, 0))
        seen[m.part] = out[-1] + 1
    return out


def _cut_edges(loops: list, extra=()) -> set:
    """The edges ``(a, b)``, ``a < b``, of the joint loops of ``loops``, and the edges ``extra``."""
    cut = {(min(a, b), max(a, b)) for _, _, loop in loops
           for a, b in zip(loop.tolist(), np.roll(loop, -1).tolist())}
    cut.update(extra)
    return cut


def _cut_conflict(topo: MeshTopology, loops: list, sides: list, extra=()):
    """Face components after cutting along ``loops`` (and the edges ``extra``), and the loops
    touching a component on both sides."""
    comp, _ = topo.face_components(sorted(_cut_edges(loops, extra)))
    inner = [set(comp[s[0]].tolist()) for s in sides]
    outer = [set(comp[s[1]].tolist()) for s in sides]
    both = set().union(*inner) & set().union(*outer) if sides else set()
    return comp, [k for k in range(len(loops)) if (inner[k] | outer[k]) & both]


def _leak_cut(joint: JointGraph, loops: list, sides: list, extra: set, comp: np.ndarray):
    """Edges that separate the inside of the parts from the outside where the loops alone do not.

    A joint surface can run on over a part's uncut surface and come out again (round a seat's
    edge, under a resting arm), so that a component after cutting along the loops lies on both
    sides of them.  There the faces are split by a minimum cut of the dual graph (faces joined
    over their shared edges, capacity the edge's length): every face on the part side of a loop
    on the source side, every face on the kept side on the sink side.  Returns the cut's edges
    (vertex pairs ``a < b``) added to ``extra`` and their total length, or None where a face lies
    on both sides of the loops (no cut separates them).  ``comp``: the face components after
    cutting along ``loops`` and ``extra`` (from :func:`_cut_conflict`, which found the conflict).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order, maximum_flow
    faces, verts = joint.faces, joint.vertices
    inner = np.unique(np.concatenate([s[0] for s in sides]))
    outer = np.unique(np.concatenate([s[1] for s in sides]))
    both = np.intersect1d(np.unique(comp[inner]), np.unique(comp[outer]))
    members = np.flatnonzero(np.isin(comp, both))
    src, snk = np.intersect1d(inner, members), np.intersect1d(outer, members)
    if len(np.intersect1d(src, snk)):
        return None
    local = np.full(len(faces), -1, dtype=np.int64)
    local[members] = np.arange(len(members))
    # faces joined over uncut edges lie in one component, so a pair is in members or out of it
    a, b, edge = joint.topology.face_adjacency(sorted(_cut_edges(loops, extra)))
    inside = local[a] >= 0
    a, b, edge = local[a[inside]], local[b[inside]], edge[inside]
    length = np.linalg.norm(verts[edge[:, 0]] - verts[edge[:, 1]], axis=1)
    unit = float(np.median(length)) if len(length) else 1.0
    cap = np.maximum(1, np.round(1000.0 * length / unit)).astype(np.int64)
    m = len(members)
    s_node, t_node = m, m + 1
    big = int(cap.sum()) + 1
    rows = np.concatenate([a, b, np.full(len(src), s_node), local[snk]])
    cols = np.concatenate([b, a, local[src], np.full(len(snk), t_node)])
    caps = np.concatenate([cap, cap, np.full(len(src), big), np.full(len(snk), big)])
    if big >= 2 ** 31:
        return None
    graph = coo_matrix((caps.astype(np.int32), (rows, cols)), shape=(m + 2, m + 2)).tocsr()
    graph.sum_duplicates()
    flow = maximum_flow(graph, s_node, t_node).flow
    residual = (graph - flow).tocsr()
    residual.data = (residual.data > 0).astype(np.int8)
    residual.eliminate_zeros()
    reached = np.zeros(m + 2, dtype=bool)
    reached[breadth_first_order(residual, s_node, directed=True, return_predecessors=False)] = True
    sever = reached[a] != reached[b]
    new = {(int(p), int(q)) for p, q in edge[sever]}
    return set(extra) | new, float(length[sever].sum())


def _with_leak_cut(joint: JointGraph, topo, loops: list, sides: list, extra: set, loop, side, limit: float):
    """Try to cut along one more loop, with an extra minimum cut (:func:`_leak_cut`) where needed.

    Returns ``(components, extra edges, note)`` when the loop is taken (``note`` is "" when no
    extra cut was needed, else it gives the cut's length); otherwise the extra cut's length
    relative to the loop's (``inf`` where no cut separates the sides), a float.
    """
    comp, conflict = _cut_conflict(topo, loops + [loop], sides + [side], extra)
    if not conflict:
        return comp, extra, ""
    leak = _leak_cut(joint, loops + [loop], sides + [side], extra, comp)
    ring = loop[2]
    own = float(np.linalg.norm(joint.vertices[ring] - joint.vertices[np.roll(ring, -1)], axis=1).sum())
    ratio = float("inf") if leak is None else leak[1] / own
    if ratio > limit:
        return ratio
    comp, conflict = _cut_conflict(topo, loops + [loop], sides + [side], leak[0])
    if conflict:                                         # not expected: a minimum cut separates the seeds
        return float("inf")
    return comp, leak[0], (f"the joint surface runs on past it; cut {leak[1]:.3g} more across the joint to "
                           "separate the part side (a fan fills the hole that cut leaves)")


def cut_joint(joint_mesh, matching: LoopMatching) -> CutJoint:
    """Cut the joint mesh along the matched loops and drop the side inside the parts.

    A joint loop runs the same way as its part loop, and a part's faces lie
    to the left of its loops (:func:`~coalesce_lite.erosion.boundary_loops`),
    so the joint faces holding a loop's half-edges ``u -> v`` are on the
    part's side (they overlap the part) and those holding ``v -> u`` close
    the hole.  The faces are flood-filled over every edge that is not a loop
    edge; a component reached from a ``v -> u`` face is kept, one reached
    only from ``u -> v`` faces is removed, and one reached from no loop at
    all (a stray piece, not connected to any seam) is removed too.

    Which loops to cut along: each matched loop is first cut on its own, to
    count the faces that its cut alone removes (0 for a loop that does not
    separate the mesh by itself, such as one of a handle's two loops on a
    joint shaped like a ring).  Loops are taken in that order, fewest first,
    then lowest ``mean_distance``, then matching order; a loop sharing a
    vertex with one taken before it, or with a loop edge lacking a face on one
    side, is skipped with a warning.  The joint is then cut along all the
    others at once; while some component lies on both sides (the cuts do not
    separate the mesh), the loop touching such a component whose cut alone
    removes the most is dropped (a loop that closes a part's stump removes a
    small cap of joint surface; one whose part side is most of the joint is
    the likelier to be wrong: dropping the farthest match instead kept a seat
    loop whose part side held 97 % of a chair's joint, and the back's and the
    arms' joint surface went with it).  Each dropped loop then
    gets a second chance, fewest removed faces first: it is put back if the
    cut stays clean with it.  Adding a cut only splits components, so the
    loops kept before stay clean.  The loops still left out are tried once
    more, in the same order, with an extra cut: where the joint surface runs
    on past a loop over the part's uncut surface and comes out again (round a
    seat's edge, under an arm that rests on the seat), a minimum cut of the
    faces (:func:`_leak_cut`, edges weighed by length) separates every face
    on the part side of a loop from every face on the kept side.  The loop is
    cut along when that extra cut is at most :data:`LEAK_LIMIT` (0.5) times
    the loop's own length (a warning gives its length); the hole it leaves in
    the joint is capped later.  Last, a part that no loop sews yet gets one of
    its loops left out, the one of the shortest extra cut relative to its
    length, when that is at most :data:`UNSEWN_LEAK_LIMIT` (0.9): a part held
    by one seam is joined, a capped one is not.  The loops still left out are
    skipped with a warning.

    Parameters
    ----------
    joint_mesh : trimesh.Trimesh or JointGraph
        The joint mesh that ``matching`` was computed on, or its :class:`JointGraph`
        (the one given to :func:`match_loops`, to build it only once).
    matching : LoopMatching
        From :func:`match_loops`.

    Returns
    -------
    CutJoint

    Raises
    ------
    ValueError
        ``joint_mesh`` not a valid Trimesh, ``matching`` not a LoopMatching,
        or a joint loop index outside the joint mesh.

    Examples
    --------
    >>> cut = cut_joint(joint, match_loops(parts, joint))             # doctest: +SKIP
    >>> len(cut.loops), cut.removed_faces                             # doctest: +SKIP
    """
    if not isinstance(matching, LoopMatching):
        raise ValueError(f"matching must be a LoopMatching (from match_loops), got {type(matching).__name__}")
    joint = _graph(joint_mesh)
    topo = joint.topology                  # faces: joint.faces, vertices: joint.vertices
    faces, n = joint.faces, len(joint.vertices)
    warnings, candidates = [], []
    number = _loop_numbers(matching)
    for i, m in enumerate(matching.loops):
        if not m.matched:
            continue
        loop = np.asarray(m.joint_loop, dtype=np.int64)
        if loop.min() < 0 or loop.max() >= n:
            raise ValueError(f"loop {i} of matching indexes joint vertices outside the joint mesh ({n} vertices)")
        side = _sides(loop, topo)
        if side is None:
            warnings.append(f"part {m.part!r}, loop {number[i]} not stitched: its joint loop runs along an "
                            "open edge of the joint mesh")
            continue
        comp, conflict = _cut_conflict(topo, [(i, m, loop)], [side])
        removed = 0 if conflict else int(np.isin(comp, np.setdiff1d(comp[side[0]], comp[side[1]])).sum())
        candidates.append(((removed, m.mean_distance, i), m, loop, side))
    loops, sides, keys, claimed = [], [], [], set()
    for key, m, loop, side in sorted(candidates, key=lambda c: c[0]):
        if claimed.intersection(loop.tolist()):
            warnings.append(f"part {m.part!r}, loop {number[key[2]]} not stitched: its joint loop shares "
                            "vertices with a loop already cut along")
            continue
        claimed.update(loop.tolist())
        loops.append((key[2], m, loop))
        sides.append(side)
        keys.append(key)
    # all loops at once; while some component is on both sides, drop the conflicting loop
    # whose cut alone removes the most
    dropped = []
    while True:
        comp, conflict = _cut_conflict(topo, loops, sides)
        if not conflict:
            break
        bad = max(conflict, key=lambda k: keys[k])
        dropped.append((keys.pop(bad), loops.pop(bad), sides.pop(bad)))
    # then give every dropped loop a second chance, fewest removed faces first; where its cut does
    # not separate the mesh, a short extra cut may (_leak_cut)
    extra, leaky = set(), []
    for key, (i, m, loop), side in sorted(dropped, key=lambda d: d[0]):
        trial_comp, conflict = _cut_conflict(topo, loops + [(i, m, loop)], sides + [side])
        if conflict:
            leaky.append((key, (i, m, loop), side))
            continue
        loops.append((i, m, loop))
        sides.append(side)
        comp = trial_comp
    # third, the same order: an extra cut where the joint runs on past the loop; then, for a part
    # that no loop sews yet, its loop of the shortest extra cut (relative to its length) at the
    # higher UNSEWN_LEAK_LIMIT
    unsewn = []
    for key, (i, m, loop), side in leaky:
        taken = _with_leak_cut(joint, topo, loops, sides, extra, (i, m, loop), side, LEAK_LIMIT)
        if isinstance(taken, float):
            unsewn.append((taken, key, (i, m, loop), side))
            continue
        comp, extra, note = taken
        loops.append((i, m, loop))
        sides.append(side)
        if note:
            warnings.append(f"part {m.part!r}, loop {number[i]}: {note}")
    sewn = {m.part for _, m, _ in loops}
    for ratio, key, (i, m, loop), side in sorted(unsewn, key=lambda u: (u[0], u[1])):
        taken = None
        if m.part not in sewn and ratio <= UNSEWN_LEAK_LIMIT:
            taken = _with_leak_cut(joint, topo, loops, sides, extra, (i, m, loop), side, UNSEWN_LEAK_LIMIT)
        if taken is None or isinstance(taken, float):
            warnings.append(f"part {m.part!r}, loop {number[i]} not stitched: cutting along it does not "
                            "separate the joint mesh (both sides stay connected)")
            continue
        comp, extra, note = taken
        loops.append((i, m, loop))
        sides.append(side)
        sewn.add(m.part)
        warnings.append(f"part {m.part!r}, loop {number[i]}: no other loop sews this part; "
                        f"{note or 'its cut separates the joint mesh now'}")
    loops.sort(key=lambda t: t[0])                     # back to matching order
    all_out = set(comp[np.concatenate([s[1] for s in sides])].tolist()) if sides else set()
    keep_faces = np.isin(comp, np.fromiter(all_out, dtype=np.int64)) if loops else np.zeros(len(faces), bool)
    kept = faces[keep_faces]
    vertex_map = np.full(len(joint.vertices), -1, dtype=np.int64)
    used = np.unique(kept)
    vertex_map[used] = np.arange(len(used))
    vertex_map = vertex_map[joint.rep]    # duplicates of a vertex map like the copy they were merged onto
    mesh = trimesh.Trimesh(joint.vertices[used], vertex_map[kept], process=False)
    out = [LoopMatch(vertex_map[loop], m.part_index, m.mean_cost, m.mean_distance, m.coverage, m.start,
                     None, m.part, m.part_loop) for _, m, loop in loops]
    return CutJoint(mesh, out, vertex_map, warnings, int(len(faces) - len(kept)))


# ----------------------------------------------------------------------------- (iii) blending

def _loop_targets(loops: list, parts: dict):
    """Joint loop vertices and the part-loop points they are tied to (the vertex each was following)."""
    idx = np.concatenate([m.joint_loop for m in loops])
    target = np.concatenate([np.asarray(parts[m.part].vertices, dtype=np.float64)[m.part_loop[m.part_index]]
                             for m in loops])
    return idx, target


def blend_joint(cut: CutJoint, parts: dict, *, weight: float = 10.0) -> trimesh.Trimesh:
    """Poisson (gradient-domain) blending of the cut joint onto the part loops (Yu et al. 2004).

    Per coordinate, the least-squares solution of one equation per joint
    edge, ``x_i - x_j = v_i - v_j`` (keep the original edge vectors), and one
    soft constraint of weight ``weight`` per loop vertex, ``x_k = p_k``, the
    part-loop vertex it corresponds to (``part_loop[part_index]``); a
    1e-8-weighted pull to the original positions keeps the normal equations
    non-singular.  Solved with a sparse LU of the normal equations.  The
    part meshes are not changed.

    Parameters
    ----------
    cut : CutJoint
        From :func:`cut_joint`.
    parts : dict of str to trimesh.Trimesh
        The parts the loops were matched on.
    weight : float, default 10.0
        Weight of the position constraints (the authors use about 10).

    Returns
    -------
    trimesh.Trimesh
        ``cut.mesh`` with moved vertices (same faces, ``process=False``).

    Raises
    ------
    ValueError
        ``cut`` not a CutJoint, a part of a loop missing from ``parts``,
        ``weight`` not a positive number.

    Examples
    --------
    >>> blended = blend_joint(cut_joint(joint, matching), parts)      # doctest: +SKIP
    """
    from scipy.sparse import coo_matrix, identity
    from scipy.sparse.linalg import splu
    if not isinstance(cut, CutJoint):
        raise ValueError(f"cut must be a CutJoint (from cut_joint), got {type(cut).__name__}")
    weight = check_positive_float(weight, "weight")
    missing = sorted({m.part for m in cut.loops} - set(parts))
    if missing:
        raise ValueError(f"parts has no part named {missing[0]!r} that a cut loop belongs to")
    verts = np.asarray(cut.mesh.vertices, dtype=np.float64)
    if not cut.loops or len(cut.mesh.faces) == 0:
        return cut.mesh.copy()
    edges = np.asarray(cut.mesh.edges_unique, dtype=np.int64)
    idx, target = _loop_targets(cut.loops, parts)
    n, e, c = len(verts), len(edges), len(idx)
    rows = np.concatenate([np.arange(e), np.arange(e), e + np.arange(c)])
    cols = np.concatenate([edges[:, 0], edges[:, 1], idx])
    vals = np.concatenate([np.ones(e), -np.ones(e), np.full(c, weight)])
    a = coo_matrix((vals, (rows, cols)), shape=(e + c, n)).tocsr()
    rhs = np.concatenate([verts[edges[:, 0]] - verts[edges[:, 1]], weight * target])
    eps = 1e-8
    lu = splu((a.T @ a + eps * identity(n)).tocsc())
    moved = lu.solve(np.asarray(a.T @ rhs + eps * verts))
    return trimesh.Trimesh(moved, np.asarray(cut.mesh.faces), process=False)


# ----------------------------------------------------------------------------- (iv) the ring

def ring_faces(part_loop, joint_loop, part_index) -> np.ndarray:
    """Triangles closing the gap between a part loop and its joint loop.

    Both loops run the same way; the part lies to their left and the cut
    joint to their right (:func:`cut_joint`), so every ring triangle holds a
    part-loop edge reversed (``P[j+1] -> P[j]``) or a joint-loop edge forward
    (``J[k] -> J[k+1]``), consistently with both.  The two loops are merged
    by the part position each joint vertex follows (``part_index``): the
    ring starts at the rung ``J[0] - P[part_index[0]]`` and advances along
    the part until it reaches the next joint vertex's position, then one
    step along the joint.  ``L + K`` triangles.

    Parameters
    ----------
    part_loop : (L,) array_like of int
        Part-loop vertex indices (into the combined mesh).
    joint_loop : (K,) array_like of int
        Joint-loop vertex indices (into the combined mesh), K >= 1.
    part_index : (K,) array_like of int
        For each joint vertex its position in ``part_loop`` (increasing
        cyclically, once round).

    Returns
    -------
    (L + K, 3) int64 array

    Raises
    ------
    ValueError
        Empty loops, or ``part_index`` not of the joint loop's length or out of range.

    Examples
    --------
    >>> ring_faces([0, 1, 2, 3], [10, 11], [0, 2]).tolist()
    [[1, 0, 10], [2, 1, 10], [2, 10, 11], [3, 2, 11], [0, 3, 11], [0, 11, 10]]
    """
    p = np.asarray(part_loop, dtype=np.int64).reshape(-1)
    q = np.asarray(joint_loop, dtype=np.int64).reshape(-1)
    t = np.asarray(part_index, dtype=np.int64).reshape(-1)
    n_p, n_q = len(p), len(q)
    if n_p < 1 or n_q < 1:
        raise ValueError(f"part_loop and joint_loop must not be empty, got {n_p} and {n_q} vertices")
    if len(t) != n_q or t.min() < 0 or t.max() >= n_p:
        raise ValueError(f"part_index must have {n_q} entries in [0, {n_p}), got {len(t)}")
    step = np.diff(t) % n_p
    pos = np.minimum(np.concatenate([[0], np.cumsum(step), [n_p]]), n_p)   # joint k follows part t[0] + pos[k]
    out, j, k = [], 0, 0
    while j < n_p or k < n_q:
        if k == n_q or (j < n_p and j < pos[k + 1]):
            out.append((p[(t[0] + j + 1) % n_p], p[(t[0] + j) % n_p], q[k % n_q]))
            j += 1
        else:
            out.append((p[(t[0] + j) % n_p], q[k % n_q], q[(k + 1) % n_q]))
            k += 1
    return np.asarray(out, dtype=np.int64)


# ----------------------------------------------------------------------------- checks of the result

def is_manifold(mesh) -> bool:
    """True when every edge has at most two faces and every vertex a single fan of faces.

    Around a vertex ``v`` the faces holding it are chained over their shared
    edges through ``v``; the vertex is manifold when they form one chain (a
    closed fan for an interior vertex, an open one on a boundary) and no edge
    through ``v`` is held by more than two faces.  Vertices no face uses are
    ignored.  Self-intersections are *not* checked: two sheets that cross
    without sharing vertices pass.  This is
    :attr:`coalesce_lite.topology.MeshTopology.is_manifold` of the faces (unwelded).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Any triangle mesh; its ``faces`` (F, 3) int are used as they are
        (``process=False`` meshes keep duplicate vertices apart, and two copies
        of one point are two vertices here).

    Returns
    -------
    bool
        False also for an empty mesh or one with a degenerate face (a vertex
        repeated in a face).

    Examples
    --------
    >>> import trimesh
    >>> is_manifold(trimesh.creation.box())
    True
    >>> two = trimesh.util.concatenate([trimesh.creation.box(), trimesh.creation.box()])
    >>> bowtie = trimesh.Trimesh(two.vertices, np.where(two.faces == 8, 0, two.faces), process=False)
    >>> is_manifold(bowtie)                     # two boxes sharing a single vertex
    False
    """
    return MeshTopology.of(None, np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)).is_manifold


# ----------------------------------------------------------------------------- (v) the fallback: caps

def _split_fans(verts: np.ndarray, faces: np.ndarray):
    """Give every extra fan of a vertex its own copy of the vertex (same position): (verts, faces, copies)."""
    centre, fan, _ = MeshTopology.of(None, faces).fans()
    pairs = np.unique(np.stack([centre, fan], axis=1), axis=0)          # one row per (vertex, fan)
    first = np.concatenate([[True], pairs[1:, 0] != pairs[:-1, 0]])
    extra = pairs[~first]
    if len(extra) == 0:
        return verts, faces, 0
    new_index = len(verts) + np.arange(len(extra))
    lookup = {(int(v), int(f)): int(k) for (v, f), k in zip(extra, new_index)}
    flat = faces.reshape(-1).copy()
    for c, (v, f) in enumerate(zip(centre.tolist(), fan.tolist())):
        k = lookup.get((v, f))
        if k is not None:
            flat[c] = k
    return np.concatenate([verts, verts[extra[:, 0]]]), flat.reshape(-1, 3), int(len(extra))


def _describe(loop: np.ndarray, owners: list, part_loops: dict) -> str:
    """Whose open boundary a loop is: a part loop (with its index), the joint, or several meshes."""
    names = {name for name, lo, hi in owners if np.any((loop >= lo) & (loop < hi))}
    if len(names) == 1:
        (name,) = names
        if name in part_loops:
            lo = next(lo for n, lo, _ in owners if n == name)
            for i, part_loop in enumerate(part_loops[name]):
                if np.isin(loop - lo, part_loop).all():
                    return f"part {name!r}, loop {i} ({len(loop)} vertices)"
            return f"an open boundary of part {name!r} ({len(loop)} vertices)"
        return f"an open boundary of the joint mesh ({len(loop)} vertices)"
    return f"an open boundary across {' and '.join(sorted(names))} ({len(loop)} vertices)"


def cap_holes(verts, faces, *, owners=(), part_loops=None):
    """Close every open boundary with a fan of triangles to its centroid; split non-manifold vertices.

    The fallback of :func:`stitch` for what matching and cutting leave open.
    Every boundary half-edge ``a -> b`` (no face holds ``b -> a``) gets the
    cap triangle ``(b, a, c)``, ``c`` a new vertex at the mean of its loop,
    so caps are wound consistently with the faces they close.  Boundary
    half-edges are chained into loops (a vertex where several leave takes the
    lowest-numbered free one: :meth:`coalesce_lite.topology.MeshTopology.boundary_loops`
    with ``pinch="lowest"``, on the faces as given).  Then a vertex whose faces form several fans
    (two sheets meeting at one point) gets one copy per extra fan, so that
    every vertex is manifold.  A cap is a topological patch: it may cut
    through other faces (:func:`self_intersections` counts where).

    Parameters
    ----------
    verts : (V, 3) array_like of float
    faces : (F, 3) array_like of int
    owners : sequence of (str, int, int), optional
        ``(name, first, end)`` vertex ranges naming the meshes the vertices
        come from, for the cap descriptions.
    part_loops : dict of str to list of (L,) int arrays, optional
        Boundary loops of the named parts (indices local to the part), so that
        a cap over a whole part loop is named by its index.

    Returns
    -------
    verts : (V', 3) float64 array
    faces : (F', 3) int64 array
    caps : list of str
        One description per cap (whose loop, how many vertices).
    left_over : int
        Boundary half-edges that could not be chained into a loop (from
        inconsistently wound faces); 0 when the result is closed.

    Raises
    ------
    ValueError
        ``verts`` not a finite (V, 3) array, ``faces`` not an (F, 3) integer
        array or indexing a vertex that does not exist.

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box()
    >>> v, f, caps, left = cap_holes(box.vertices, box.faces[2:])           # two faces removed
    >>> len(f), caps, left
    (14, ['an open boundary of the mesh (4 vertices)'], 0)
    """
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces)
    if verts.ndim != 2 or verts.shape[1] != 3 or not np.all(np.isfinite(verts)):
        raise ValueError(f"verts must be a finite (V, 3) array, got shape {verts.shape}")
    if faces.size and (faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer)):
        raise ValueError(f"faces must be an (F, 3) integer array, got shape {faces.shape} of {faces.dtype}")
    faces = faces.astype(np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return verts, faces, [], 0
    if faces.min() < 0 or faces.max() >= len(verts):
        raise ValueError(f"faces index vertices outside [0, {len(verts)})")
    loops, left_over = MeshTopology.of(None, faces).boundary_loops("lowest", return_left_over=True)
    new_verts, new_faces, caps = [verts], [faces], []
    count = len(verts)
    for loop in loops:
        centre = verts[loop].mean(axis=0)
        new_verts.append(centre[None])
        new_faces.append(np.stack([np.roll(loop, -1), loop, np.full(len(loop), count)], axis=1))
        count += 1
        caps.append(_describe(loop, list(owners), part_loops or {}) if owners
                    else f"an open boundary of the mesh ({len(loop)} vertices)")
    verts, faces = np.concatenate(new_verts), np.concatenate(new_faces)
    verts, faces, _ = _split_fans(verts, faces)
    return verts, faces, caps, left_over


# ----------------------------------------------------------------------------- (vi) self-intersections

#: Triangles per chunk of the narrow phase (bounds its temporary arrays to ~100 MB).
_CHUNK = 50_000
#: Faces round one vertex above which the broad phase skips their pairs among themselves at once.
_STAR = 32


def _bisect_large(tri: np.ndarray, limit: float, budget: int):
    """Split triangles (F, 3, 3) at their longest edge's midpoint until each box half-diagonal <= ``limit`` (F,).

    Returns the pieces (M, 3, 3) and the triangle each came from (M,); ``None`` when that takes
    more than ``budget`` pieces.  The pieces of a triangle cover it exactly, so that two
    triangles that meet have pieces whose boxes meet.
    """
    done, parents = [], []
    todo, parent = tri, np.arange(len(tri))
    count = 0
    while len(todo):
        radius = np.linalg.norm(todo.max(axis=1) - todo.min(axis=1), axis=1) / 2.0
        small = radius <= limit[parent]
        done.append(todo[small])
        parents.append(parent[small])
        count += int(small.sum())
        todo, parent = todo[~small], parent[~small]
        if count + 2 * len(todo) > budget:
            return None
        if not len(todo):
            break
        length = np.stack([np.sum((todo[:, (k + 1) % 3] - todo[:, k]) ** 2, axis=1) for k in range(3)], axis=1)
        k = np.argmax(length, axis=1)                    # longest edge k -> k + 1
        rows = np.arange(len(todo))[:, None]
        t = todo[rows, (k[:, None] + np.arange(3)) % 3]     # rotated: the longest edge is 0 -> 1
        mid = (t[:, 0] + t[:, 1]) / 2.0
        todo = np.concatenate([np.stack([t[:, 0], mid, t[:, 2]], axis=1), np.stack([mid, t[:, 1], t[:, 2]], axis=1)])
        parent = np.concatenate([parent, parent])
    return np.concatenate(done), np.concatenate(parents)


def _box_pairs(tri: np.ndarray, star=None) -> np.ndarray:
    """(P, 2) pairs ``i < j`` of triangles (F, 3, 3) whose boxes meet, sorted: the broad phase.

    ``star`` (F,) int, optional: triangles with the same value ``>= 0`` are not paired (they share
    a vertex: the fan round a cap's centre, whose thousands of slivers all meet there, would
    otherwise give millions of pairs); -1 for none.

    Large triangles are first split into pieces (:func:`_bisect_large`), so that their boxes stay
    tight: those of a star (the long slivers of a cap's fan) down to the median size of the other
    triangles, the others (a part's flat sides) down to their 98th percentile; the limits are
    doubled while that would take more than four pieces per triangle.  Two meeting boxes have
    centres at most the sum of their half-diagonals ``r`` apart:
    the pieces outside the stars are put into levels by ``r`` (powers of two), one KD-tree on
    the centres per level and one per star, and every pair of trees ``(a, b)`` (but a star with
    itself) is searched once at ``rmax_a + rmax_b``
    (``cKDTree.sparse_distance_matrix``; ``query_pairs`` within a level), within a factor of two
    of the distance needed.  The candidates are then tested box against box, and pieces are
    mapped back to their triangles.  A superset of the pairs that intersect.
    """
    n = len(tri)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    group = np.full(n, -1, dtype=np.int64) if star is None else np.asarray(star, dtype=np.int64)
    radius = np.linalg.norm(tri.max(axis=1) - tri.min(axis=1), axis=1) / 2.0
    plain = radius[group < 0] if np.any(group < 0) else radius
    floor = float(radius.max()) * 2.0 ** -30
    # stars' slivers down to the median triangle, others down to the 98th percentile
    limit = np.where(group >= 0, max(float(np.median(plain)), floor), max(float(np.quantile(plain, 0.98)), floor))
    while True:
        split = _bisect_large(tri, limit, 4 * n + 64)
        if split is not None:
            break
        limit = limit * 2.0
    pieces, parent = split
    lo, hi = pieces.min(axis=1), pieces.max(axis=1)
    centre, radius = (lo + hi) / 2.0, np.linalg.norm(hi - lo, axis=1) / 2.0
    top = float(radius.max())
    if top == 0.0:
        level = np.zeros(len(pieces), dtype=np.int64)
    else:
        level = np.clip(np.floor(np.log2(np.maximum(radius, top * 2.0 ** -30) / top)), -30, 0).astype(np.int64)
    piece_star = group[parent]
    # the trees: one per level of the pieces outside every star, one per star (never searched against itself)
    sets = [np.flatnonzero((level == k) & (piece_star < 0)) for k in np.unique(level[piece_star < 0])]
    stars = [np.flatnonzero(piece_star == g) for g in np.unique(piece_star[piece_star >= 0])]
    trees = [cKDTree(centre[idx]) for idx in sets + stars]
    rmax = [float(radius[idx].max()) for idx in sets + stars]
    sets += stars
    slack = 1.0 + 1e-9
    pairs = []
    for a, idx_a in enumerate(sets):
        if a < len(sets) - len(stars) and len(idx_a) > 1:
            found = trees[a].query_pairs(2.0 * rmax[a] * slack, output_type="ndarray").astype(np.int64)
            i, j = idx_a[found[:, 0]], idx_a[found[:, 1]]
            keep = parent[i] != parent[j]
            pairs.append(np.stack([i[keep], j[keep]], axis=1))
        for b in range(a):
            found = trees[a].sparse_distance_matrix(trees[b], (rmax[a] + rmax[b]) * slack, output_type="ndarray")
            if len(found):
                pairs.append(np.stack([idx_a[found["i"].astype(np.int64)], sets[b][found["j"].astype(np.int64)]],
                                      axis=1))
    pairs = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    for d in range(3):                          # one axis at a time, on what is left (fast on 10^6 pairs)
        lo_d, hi_d = np.ascontiguousarray(lo[:, d]), np.ascontiguousarray(hi[:, d])
        keep = (lo_d[i] <= hi_d[j]) & (lo_d[j] <= hi_d[i])
        i, j = i[keep], j[keep]
    i, j = parent[i], parent[j]
    key = np.unique(np.minimum(i, j) * n + np.maximum(i, j))    # sorted, each triangle pair once
    return np.stack([key // n, key % n], axis=1)


def _triangles_intersect(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) bool: triangle ``a[p]`` and triangle ``b[p]`` (each (P, 3, 3)) share a point.

    Separating-axis test over the 17 axes that decide it for two triangles in space (both
    normals, the 9 edge-edge cross products, and the 6 in-plane edge normals that decide
    coplanar pairs): the triangles are disjoint exactly when their projections onto one of the
    axes are strictly apart.  Touching counts as intersecting.  The two normals go first, on
    all pairs (a triangle wholly on one side of the other's plane); the other 15 axes only on
    the pairs that pass.  Coordinates are taken relative to ``a[p, 0]``, so that the rounding
    error stays relative to the triangles' size.
    """
    origin = a[:, :1]
    a, b = a - origin, b - origin
    ea, eb = a[:, [1, 2, 0]] - a, b[:, [1, 2, 0]] - b                     # (P, 3, 3) edges
    na, nb = np.cross(ea[:, 0], ea[:, 1]), np.cross(eb[:, 0], eb[:, 1])   # (P, 3) normals

    def apart(axes, p, q):                      # axes (R, K, 3), triangles (R, 3, 3) -> (R, K)
        pp, pq = axes @ p.transpose(0, 2, 1), axes @ q.transpose(0, 2, 1)
        return (pp.max(axis=2) < pq.min(axis=2)) | (pq.max(axis=2) < pp.min(axis=2))

    hit = ~apart(np.stack([na, nb], axis=1), a, b).any(axis=1)
    rest = np.flatnonzero(hit)
    if len(rest):
        a, b, ea, eb, na, nb = a[rest], b[rest], ea[rest], eb[rest], na[rest], nb[rest]
        axes = np.concatenate([np.cross(ea[:, :, None], eb[:, None, :]).reshape(-1, 9, 3),
                               np.cross(na[:, None], ea), np.cross(nb[:, None], eb)], axis=1)   # (R, 15, 3)
        hit[rest] = ~apart(axes, a, b).any(axis=1)
    return hit


def intersecting_pairs(mesh) -> np.ndarray:
    """The pairs of non-adjacent triangles of a mesh that intersect.

    Two triangles are *adjacent* when they share a vertex, vertices at bit-identical positions
    counted as one (so the copies that :func:`cap_holes` makes where two sheets meet at a point,
    and unwelded creases, are adjacent too).  A pair that shares no vertex and has a point in
    common -- crossing, one poking through the other, overlapping in one plane, or merely
    touching -- is a self-intersection.  Pairs that share a vertex are not tested (a fold
    through a shared vertex is not found).

    Broad phase: the triangles' axis-aligned boxes, paired through a KD-tree on their centres
    (:func:`_box_pairs`); narrow phase: a vectorised separating-axis test in float64
    (:func:`_triangles_intersect`), exact up to rounding relative to the triangles' size.
    A stitched chair (tens of thousands of faces) takes under two seconds
    (``benchmarks/README.md``, ``bench_assembly.py``).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        (V, 3) vertices, (F, 3) faces; open or closed, any winding.

    Returns
    -------
    (P, 2) int64 array
        Face index pairs ``i < j``, sorted.

    Raises
    ------
    ValueError
        ``mesh`` not a Trimesh, or with NaN or infinite vertices.
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
    verts = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if not np.all(np.isfinite(verts)):
        raise ValueError("mesh has NaN or infinite vertices")
    if len(faces) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    welded = lowest_copies(verts)[faces]
    tri = verts[faces]
    valence = np.bincount(welded.ravel(), minlength=len(verts))
    hub = np.argmax(valence[welded], axis=1)                # each face's vertex of most faces
    hub = welded[np.arange(len(faces)), hub]
    star = np.where(valence[hub] > _STAR, hub, -1)          # faces round a cap's centre: known adjacent
    pairs = _box_pairs(tri, star)
    shared = np.zeros(len(pairs), dtype=bool)
    for i in range(3):
        for j in range(3):
            shared |= welded[pairs[:, 0], i] == welded[pairs[:, 1], j]
    pairs = pairs[~shared]
    hit = np.zeros(len(pairs), dtype=bool)
    for s in range(0, len(pairs), _CHUNK):
        p = pairs[s:s + _CHUNK]
        hit[s:s + _CHUNK] = _triangles_intersect(tri[p[:, 0]], tri[p[:, 1]])
    return pairs[hit]


def self_intersections(mesh) -> int:
    """The number of intersecting pairs of non-adjacent triangles (:func:`intersecting_pairs`).

    Parameters
    ----------
    mesh : trimesh.Trimesh

    Returns
    -------
    int
        0 for a mesh whose surface does not cross or touch itself.

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box()
    >>> self_intersections(box)
    0
    >>> other = trimesh.creation.box().apply_translation([0.5, 0.5, 0.5])
    >>> self_intersections(trimesh.util.concatenate([box, other])) > 0
    True
    """
    return int(len(intersecting_pairs(mesh)))


# ----------------------------------------------------------------------------- (vii) uniting overlapping pieces

class _UnionFailed(RuntimeError):
    """manifold3d refused a piece or returned an errored or empty union (its status says why)."""


def _pieces(faces: np.ndarray, welded: np.ndarray):
    """(F,) piece label of every face (faces joined over shared welded edges, as ``piece_count``) and the count."""
    return MeshTopology.of(None, welded[faces]).face_components()


def _winding_number(point: np.ndarray, tri: np.ndarray) -> float:
    """Generalised winding number of a closed, outward triangle surface (F, 3, 3) around ``point``."""
    a, b, c = (tri[:, k] - point for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
           + np.einsum("ij,ij->i", c, a) * lb)
    return float(np.sum(2.0 * np.arctan2(det, den)) / (4.0 * np.pi))


def _to_manifold(verts: np.ndarray, faces: np.ndarray, face_index: np.ndarray):
    """One closed piece as a manifold3d.Manifold, its input face numbers as ``face_id``."""
    import manifold3d as mf

    used, local = np.unique(faces, return_inverse=True)
    solid = mf.Manifold(mf.Mesh64(vert_properties=np.ascontiguousarray(verts[used], dtype=np.float64),
                                  tri_verts=np.ascontiguousarray(local.reshape(-1, 3), dtype=np.uint64),
                                  face_id=np.ascontiguousarray(face_index, dtype=np.uint64)))
    if solid.status() != mf.Error.NoError or solid.is_empty():
        raise _UnionFailed(f"manifold3d refused it ({solid.status().name})")
    return solid


def _union(verts: np.ndarray, faces: np.ndarray, members: list, volumes: np.ndarray):
    """The exact union of closed pieces (each an array of face indices): (verts, faces, face origin, bodies).

    Raises :class:`_UnionFailed` when manifold3d refuses a piece, returns an errored or empty
    union, or one whose volume is not between the largest piece's and the sum of the pieces'
    (manifold3d's result is exact for pieces that do not cross themselves; this catches a union
    that a piece crossing itself has spoilt).
    """
    import manifold3d as mf

    solids = [_to_manifold(verts, faces[m], m) for m in members]
    union = mf.Manifold.batch_boolean(solids, mf.OpType.Add)
    if union.status() != mf.Error.NoError or union.is_empty():
        raise _UnionFailed(f"the union is {'empty' if union.is_empty() else union.status().name}")
    got, lo, hi = union.volume(), float(np.max(volumes)), float(np.sum(volumes))
    if not lo * (1 - 1e-6) <= got <= hi * (1 + 1e-6):
        raise _UnionFailed(f"the union's volume {got:.6g} is not between the largest piece's {lo:.6g} "
                           f"and the pieces' sum {hi:.6g}")
    # simplify() at the solid's own tolerance only drops the degenerate triangles a boolean can leave
    union = union.simplify()
    out = union.to_mesh64()
    v = np.asarray(out.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(out.tri_verts, dtype=np.int64).reshape(-1, 3)
    origin = np.asarray(out.face_id, dtype=np.int64).reshape(-1)
    if len(f) == 0 or len(origin) != len(f):
        raise _UnionFailed("manifold3d returned no triangles or no face ids")
    # a union can enclose empty space (a joint shell over a part, open only towards it): the
    # shells of such cavities wind inwards; the solid is filled, so they go
    labels, count = _pieces(f, lowest_copies(v))
    t = v[f]
    signed = np.bincount(labels, weights=np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])),
                         minlength=count)
    keep = np.isin(labels, np.flatnonzero(signed > 0))
    if not keep.any():
        raise _UnionFailed("the union has no outward shell")
    used, local = np.unique(f[keep], return_inverse=True)
    return v[used], local.reshape(-1, 3), origin[keep], int(np.sum(signed > 0)), int(np.sum(signed <= 0))


def unite_pieces(mesh, *, pairs=None):
    """Unite the closed pieces of a mesh that overlap, with exact booleans (manifold3d).

    Pieces are the faces joined over shared edges, vertices at bit-identical positions welded
    (as :func:`coalesce_lite.metrics.piece_count` counts them).  Two pieces *overlap* when a
    triangle of one intersects a triangle of the other (:func:`intersecting_pairs`) or one lies
    inside the other (a vertex of it has winding number > 1/2 about the other, tested where the
    boxes nest and the surfaces do not meet).  Every group of closed pieces linked by overlaps
    is replaced by its exact union (``manifold3d.Manifold.batch_boolean``, then ``simplify()``,
    as ``data_gen.solid.build_shape`` does), so that it becomes one solid whose surface does not
    cross itself.  Pieces that overlap nothing stay exactly as they are; so does every piece that
    cannot go through manifold3d: a piece that is not closed (an edge not in exactly two faces,
    opposite ways), encloses no positive volume (inside out), or that manifold3d refuses.
    Those that overlap another piece are named in the warnings (their overlap stays).  If a
    union fails, its pieces are kept un-united and a warning says so.  Never raises on geometry.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        (V, 3) vertices, (F, 3) faces, e.g. ``StitchResult.mesh`` before uniting.
    pairs : (P, 2) int array, optional
        ``intersecting_pairs(mesh)``, when the caller has it already.

    Returns
    -------
    mesh : trimesh.Trimesh
        ``process=False``.  Faces of the pieces left as they were first (in their input order,
        their vertices renumbered in input order, unused ones dropped), then each union's
        faces.  ``mesh`` itself (the same object) when nothing was united.
    info : dict
        ``pieces_before``, ``pieces_after`` (int): pieces of the input and of the output;
        ``groups`` (list of list of int): the pieces of each union, numbered by their lowest
        input face (piece 0 holds face 0); ``united`` (int): pieces that went into a union;
        ``failed`` (list of list of int): groups whose union failed and stay as they were;
        ``left_alone`` (dict of int to str): the pieces that cannot go through manifold3d and
        why (not closed, not a 2-manifold, no positive volume), whether they overlap or not;
        ``face_origin`` ((F',) int64): for every output face the input face it comes from (a
        union face lies on, and in the plane of, that input face);
        ``self_intersections_before``, ``self_intersections_after`` (int): intersecting
        non-adjacent triangle pairs of input and output; ``cavities_filled`` (int): closed
        shells of empty space inside a union (inward-wound, as a joint shell laid over a part
        can enclose), dropped so that the solid is filled; ``warnings`` (list of str).

    Raises
    ------
    ValueError
        ``mesh`` not a Trimesh, or with NaN or infinite vertices.

    Examples
    --------
    >>> import trimesh
    >>> a, b = trimesh.creation.box(), trimesh.creation.box().apply_translation([0.5, 0.5, 0.5])
    >>> out, info = unite_pieces(trimesh.util.concatenate([a, b]))
    >>> info["pieces_before"], info["pieces_after"], info["self_intersections_after"]
    (2, 1, 0)
    >>> round(float(out.volume), 6), out.is_watertight
    (1.875, True)
    """
    if pairs is None:
        pairs = intersecting_pairs(mesh)                 # validates the mesh
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    verts = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    info = {"pieces_before": 0, "pieces_after": 0, "groups": [], "united": 0, "failed": [], "left_alone": {},
            "face_origin": np.arange(len(faces), dtype=np.int64), "self_intersections_before": int(len(pairs)),
            "self_intersections_after": int(len(pairs)), "cavities_filled": 0, "warnings": []}
    if len(faces) == 0:
        return mesh, info
    labels, count = _pieces(faces, lowest_copies(verts))
    info["pieces_before"] = info["pieces_after"] = count
    members = [np.flatnonzero(labels == k) for k in range(count)]
    tri = verts[faces]
    lo = np.array([tri[m].reshape(-1, 3).min(axis=0) for m in members])
    hi = np.array([tri[m].reshape(-1, 3).max(axis=0) for m in members])
    solid = np.zeros(count, dtype=bool)                  # closed, outward: may go through manifold3d
    volume = np.zeros(count)
    for k, m in enumerate(members):
        closed, open_edges = _closed(faces[m])
        if not closed:
            info["left_alone"][k] = (f"not closed ({open_edges} edges in one face)" if open_edges
                                     else "not a 2-manifold (an edge in three or more faces, or wound inconsistently)")
            continue
        t = tri[m]
        volume[k] = float(np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0)   # signed, outward > 0
        solid[k] = volume[k] > 0
        if not solid[k]:
            info["left_alone"][k] = f"encloses no positive volume ({volume[k]:.3g}: flat or inside out)"
    # which pieces overlap: surfaces that meet, or one piece inside another
    links = {tuple(sorted(p)) for p in np.unique(labels[pairs], axis=0).tolist() if p[0] != p[1]}
    for i in range(count):
        for j in range(count):
            if i == j or not solid[j] or (min(i, j), max(i, j)) in links:
                continue
            if np.all(lo[j] <= lo[i]) and np.all(hi[i] <= hi[j]):           # i's box inside j's
                if _winding_number(verts[faces[members[i][0], 0]], tri[members[j]]) > 0.5:
                    links.add((min(i, j), max(i, j)))
    # groups of closed pieces linked by overlaps; overlaps with a piece that is not closed stay
    parent = list(range(count))

    def root(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    left_alone = set()
    for i, j in sorted(links):
        if solid[i] and solid[j]:
            parent[root(i)] = root(j)
        else:
            left_alone.update(k for k in (i, j) if not solid[k])
    for k in sorted(left_alone):
        others = sorted({j for i, j in links if i == k} | {i for i, j in links if j == k})
        info["warnings"].append(f"piece {k} ({len(members[k])} faces) overlaps piece(s) {others} but "
                                f"{info['left_alone'][k]}: left out of the union, the overlap stays")
    groups = {}
    for k in range(count):
        groups.setdefault(root(k), []).append(k)
    groups = [g for g in groups.values() if len(g) > 1]
    if not groups:
        return mesh, info
    out_verts, out_faces, origin, bodies, united = [], [], [], 0, set()
    for group in groups:
        try:
            v, f, o, n, cavities = _union(verts, faces, [members[k] for k in group], volume[group])
        except _UnionFailed as err:
            info["failed"].append(group)
            info["warnings"].append(f"uniting pieces {group} failed ({err}): they are kept as they were, "
                                    f"overlapping")
            continue
        info["groups"].append(group)
        info["cavities_filled"] += cavities
        united.update(group)
        v, f, _ = _split_fans(v, f)
        out_verts.append(v)
        out_faces.append(f)
        origin.append(o)
        bodies += n
    if not united:
        return mesh, info
    kept = np.flatnonzero(~np.isin(labels, sorted(united)))
    used, local = np.unique(faces[kept], return_inverse=True)
    new_verts, new_faces, offset = [verts[used]], [local.reshape(-1, 3)], len(used)
    for v, f in zip(out_verts, out_faces):
        new_verts.append(v)
        new_faces.append(f + offset)
        offset += len(v)
    result = trimesh.Trimesh(np.concatenate(new_verts), np.concatenate(new_faces), process=False)
    info["united"] = len(united)
    info["pieces_after"] = count - len(united) + bodies
    info["face_origin"] = np.concatenate([kept] + origin)
    info["self_intersections_after"] = _intersections_after(result, kept, pairs, labels, links, united)
    return result, info


def _intersections_after(result, kept: np.ndarray, pairs: np.ndarray, labels: np.ndarray,
                         links: set, united: set) -> int:
    """``self_intersections(result)`` of :func:`unite_pieces`' output, without testing the kept faces again.

    The kept faces (the first ``len(kept)`` of ``result``, input faces ``kept``) are unchanged, so their pairs
    among themselves are the input's.  A union face lies on an input face of its group, so it
    can only meet a kept face of a piece that overlapped that group and was left out of the
    union; only those pieces and the unions are tested.
    """
    inside = np.zeros(len(labels), dtype=bool)
    inside[kept] = True
    old = pairs[inside[pairs[:, 0]] & inside[pairs[:, 1]]]
    near = {i if j in united else j for i, j in links if (i in united) != (j in united)}
    extra = np.flatnonzero(np.isin(labels[kept], sorted(near)))       # positions among the kept faces
    faces = np.asarray(result.faces, dtype=np.int64)
    chosen = np.concatenate([extra, np.arange(len(kept), len(faces))])
    sub = trimesh.Trimesh(result.vertices, faces[chosen], process=False)
    found = intersecting_pairs(sub)
    with_union = (found[:, 0] >= len(extra)) | (found[:, 1] >= len(extra))
    return int(len(old) + with_union.sum())


# ----------------------------------------------------------------------------- all the steps

@dataclass(frozen=True)
class StitchResult:
    """Parts and joint stitched into one mesh.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        Parts (unchanged, in ``parts`` order), the blended joint and the seam
        rings, in that vertex order, then the caps (``process=False``).  With
        ``unite=True``, closed pieces that overlap are replaced by their exact
        union (:func:`unite_pieces`): the pieces left as they were come first
        (same faces, vertices renumbered), the unions' faces after them, so the
        vertex order above holds only where nothing was united.
    joint_mesh : trimesh.Trimesh
        The joint after cutting and blending (the input joint unchanged on
        a fallback).
    matching : LoopMatching
        The loop correspondence used.
    warnings : list of str
        Skipped loops and fallbacks, one line each.
    watertight : bool
        ``mesh`` is watertight and consistently wound (every edge in exactly
        two faces, opposite ways).  Self-intersections are counted apart
        (``stats["self_intersections"]``).
    stats : dict
        ``loops`` (part loops), ``matched``, ``stitched`` (loops closed by a
        ring), ``removed_faces``, ``ring_faces``, ``loop_distance_before`` and
        ``loop_distance_after`` (mean distance of the stitched joint-loop
        vertices to their part-loop vertices before/after blending, NaN when
        none), ``boundary_edges`` (edges of ``mesh`` in one face),
        ``fallback`` (True when the joint was left unstitched), ``manifold``
        (:func:`is_manifold` of ``mesh``); with ``cap=True`` also
        ``open_edges_before_caps``, ``caps`` (their number) and
        ``split_vertices`` (vertex copies made by :func:`cap_holes`);
        ``pieces`` (of ``mesh``, counted as :func:`coalesce_lite.metrics.piece_count`
        does), ``self_intersections`` (:func:`self_intersections` of ``mesh``)
        (``timings`` has the seconds); with ``unite=True`` also
        ``pieces_before_union`` (the pieces that seams and caps alone make),
        ``self_intersections_before_union``, ``united_pieces`` (pieces that went
        into a union), ``union_groups``, ``union_failed`` (groups kept un-united),
        ``cavities_filled`` (empty shells inside a union, dropped),
        and ``union_left_alone`` (pieces that are not closed solids).

        *Joined by seams* (:func:`coalesce_lite.metrics.is_joined`: one piece,
        every part sewn) means one piece *before* uniting:
        ``stats["pieces_before_union"] == 1``.  Uniting only merges pieces that
        overlap; it adds no seam.  A part closed by caps alone stays unjoined
        (its ``seams`` entry is empty) however it was united; but a part sewn to
        a joint island that merely overlaps the rest is one piece after uniting
        and two before, so ``is_joined`` of the united ``mesh`` would call it
        joined.  Ask ``is_joined`` about the seams with ``pieces_before_union``.
    caps : list of str
        One description per cap, e.g. ``"part 'leg', loop 2 (165 vertices)"``
        or ``"an open boundary of the joint mesh (40 vertices)"`` (loop
        numbers count the part's loops, as in :func:`match_loops`'s
        warnings); empty with ``cap=False``.
    seams : dict of str to list of int
        Per part (every part given, in ``parts`` order), the numbers of its loops that a
        seam ring closes (numbered as in ``caps`` and the warnings: the part's loops in
        :func:`~coalesce_lite.erosion.boundary_loops` order), ascending; empty for a part
        that no seam reaches, and for every part on a fallback. A part loop is either
        here or capped (or, with ``cap=False``, left open).
    timings : dict of str to float
        Wall seconds of the checks after capping (kept out of ``stats``, which
        are deterministic): ``"self_intersections"`` (:func:`intersecting_pairs`
        of the stitched mesh) and, with ``unite=True``, ``"union"``
        (:func:`unite_pieces`, its self-intersection count of the result included).
    """

    mesh: trimesh.Trimesh
    joint_mesh: trimesh.Trimesh
    matching: LoopMatching
    warnings: list
    watertight: bool
    stats: dict
    caps: list = field(default_factory=list)
    seams: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)


def _closed(faces) -> tuple:
    """(every edge in exactly two faces, opposite ways; number of edges in one face) for (F, 3) faces."""
    topo = MeshTopology.of(None, np.asarray(faces, dtype=np.int64).reshape(-1, 3))
    return topo.is_closed, topo.n_open_edges


def _combine(parts: dict, joint: trimesh.Trimesh, rings=()):
    verts = [np.asarray(m.vertices, dtype=np.float64) for m in parts.values()] + [joint.vertices]
    offsets = np.cumsum([0] + [len(v) for v in verts])
    faces = [np.asarray(m.faces, dtype=np.int64) + o for m, o in zip(list(parts.values()) + [joint], offsets)]
    return np.concatenate(verts), np.concatenate(faces + list(rings)), offsets


def _seam_numbers(cut_loops: list, matching: LoopMatching, parts: dict) -> dict:
    """Per part, the loop numbers (as in the warnings and caps) of the loops that were cut along."""
    number = _loop_numbers(matching)
    seams = {name: [] for name in parts}
    for m in cut_loops:
        for i, other in enumerate(matching.loops):
            if other.part == m.part and np.array_equal(other.part_loop, m.part_loop):
                seams[m.part].append(number[i])
                break
    return {name: sorted(numbers) for name, numbers in seams.items()}


def stitch(parts, joint_mesh, *, matching: LoopMatching | None = None, weight: float = 10.0,
           min_length: int = 7, starts: int = 4, max_distance: float = MAX_DISTANCE,
           cap: bool = True, unite: bool = True) -> StitchResult:
    """Stitch eroded parts and their synthesised joint into one mesh (all four steps).

    :func:`match_loops` (unless ``matching`` is given), :func:`cut_joint`,
    :func:`blend_joint`, then a :func:`ring_faces` ring per cut loop.  Part
    loops without a match are named in ``warnings``.  When no loop can be
    cut along (nothing matched, or every match conflicts), the joint is kept
    as it came, unstitched, next to the parts: that fallback is a result
    (``stats["fallback"]``, a warning), not an exception.  A hard shape never
    raises; bad input does, and so would a bug, with its traceback.  Then, with ``cap=True``, whatever is
    still open (part loops without a stitched seam, open boundaries of the
    joint) is closed by :func:`cap_holes`, one warning per cap, so that the
    result is watertight and manifold.  Then, with ``unite=True``, closed
    pieces of the result that overlap (a capped leg whose top runs into the
    seat or the joint) are replaced by their exact union
    (:func:`unite_pieces`), so that they become one solid; pieces that float
    apart stay apart, and pieces that are not closed solids are left as they
    are (a warning names those that overlap something).  Last, the
    self-intersections of the result are counted (:func:`self_intersections`,
    ``stats["self_intersections"]``, a warning when there are any: uniting
    removes those *between* pieces it unites, not those inside one piece, such
    as a cap across a joint that runs on into its part or a blended joint
    through the part next to its seam).  Deterministic.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Eroded parts, placed where they are assembled.
    joint_mesh : trimesh.Trimesh
        The synthesised joint, outward normals.
    matching : LoopMatching, optional
        A correspondence already computed on these meshes.
    weight : float, default 10.0
        See :func:`blend_joint`.
    min_length, starts, max_distance
        See :func:`match_loops`.
    cap : bool, default True
        Close what stays open with :func:`cap_holes` (``False``: leave it
        open, to see what the seams alone close).
    unite : bool, default True
        Unite overlapping closed pieces with :func:`unite_pieces` (``False``:
        keep what seams and caps made).

    Returns
    -------
    StitchResult

    Raises
    ------
    ValueError
        Bad input only (as :func:`match_loops`, plus ``weight``, ``matching``,
        ``cap`` and ``unite``).

    Examples
    --------
    >>> result = stitch(parts, joint)                                 # doctest: +SKIP
    >>> result.watertight, result.warnings                            # doctest: +SKIP
    """
    weight = check_positive_float(weight, "weight")
    if matching is not None and not isinstance(matching, LoopMatching):
        raise ValueError(f"matching must be a LoopMatching (from match_loops), got {type(matching).__name__}")
    if not isinstance(cap, (bool, np.bool_)):
        raise ValueError(f"cap must be True or False, got {cap!r}")
    if not isinstance(unite, (bool, np.bool_)):
        raise ValueError(f"unite must be True or False, got {unite!r}")
    joint = JointGraph(joint_mesh)               # validates the joint mesh; built once for matching and cutting
    if matching is None:
        matching = match_loops(parts, joint, min_length=min_length, starts=starts,
                               max_distance=max_distance)
    warnings = list(matching.warnings)
    stats = {"loops": len(matching.loops), "matched": len(matching.matched), "stitched": 0,
             "removed_faces": 0, "ring_faces": 0, "loop_distance_before": float("nan"),
             "loop_distance_after": float("nan"), "boundary_edges": 0, "fallback": False}
    # where each part's vertices start in the combined mesh; the joint's start at part_offsets[-1]
    part_offsets = np.cumsum([0] + [len(m.vertices) for m in parts.values()])
    cut = cut_joint(joint, matching)
    warnings.extend(cut.warnings)
    if cut.loops:
        blended = blend_joint(cut, parts, weight=weight)
        idx, target = _loop_targets(cut.loops, parts)
        before = np.linalg.norm(np.asarray(cut.mesh.vertices)[idx] - target, axis=1).mean()
        after = np.linalg.norm(np.asarray(blended.vertices)[idx] - target, axis=1).mean()
        offsets = dict(zip(parts, part_offsets))
        rings = [ring_faces(m.part_loop + offsets[m.part], m.joint_loop + part_offsets[-1], m.part_index)
                 for m in cut.loops]
        verts, faces, _ = _combine(parts, blended, rings)
        seams = _seam_numbers(cut.loops, matching, parts)
        stats.update(stitched=len(cut.loops), removed_faces=cut.removed_faces,
                     ring_faces=int(sum(len(r) for r in rings)),
                     loop_distance_before=float(before), loop_distance_after=float(after))
        joint_out = blended
    else:                                        # the fallback: nothing to sew along
        warnings.append("stitching fell back to the unstitched joint: no matched loop could be cut along")
        # exact duplicate vertices merged (as for matching), so that the joint's own seams do not look open
        verts, faces, _ = _combine(parts, trimesh.Trimesh(joint.vertices, joint.faces, process=False))
        stats.update(stitched=0, fallback=True)
        joint_out = joint_mesh
        seams = {name: [] for name in parts}
    caps = []
    if cap:
        open_before = _closed(faces)[1]
        owners = [(name, int(lo), int(hi)) for name, lo, hi in zip(parts, part_offsets, part_offsets[1:])]
        owners.append(("the joint", owners[-1][2], len(verts)))
        part_loops = {name: [m.part_loop for m in matching.loops if m.part == name] for name in parts}
        n_verts = len(verts)
        verts, faces, caps, left_over = cap_holes(verts, faces, owners=owners, part_loops=part_loops)
        warnings.extend(f"{c} capped with a fan to its centroid: no stitched seam closes it" for c in caps)
        if left_over:
            warnings.append(f"{left_over} open edges could not be chained into loops and stay open")
        stats.update(open_edges_before_caps=int(open_before), caps=len(caps),
                     split_vertices=int(len(verts) - n_verts - len(caps)))
    mesh = trimesh.Trimesh(verts, faces, process=False)
    clock = time.perf_counter()
    pairs = intersecting_pairs(mesh)
    timings = {"self_intersections": time.perf_counter() - clock}
    if unite:
        clock = time.perf_counter()
        mesh, info = unite_pieces(mesh, pairs=pairs)
        warnings.extend(info["warnings"])
        stats.update(pieces_before_union=info["pieces_before"], pieces=info["pieces_after"],
                     self_intersections_before_union=info["self_intersections_before"],
                     self_intersections=info["self_intersections_after"], united_pieces=info["united"],
                     union_groups=len(info["groups"]), union_failed=len(info["failed"]),
                     cavities_filled=info["cavities_filled"],
                     union_left_alone=len(info["left_alone"]))
        timings["union"] = time.perf_counter() - clock
        faces = np.asarray(mesh.faces, dtype=np.int64)
    else:
        stats.update(pieces=_pieces(faces, lowest_copies(verts))[1] if len(faces) else 0, self_intersections=int(len(pairs)))
    if stats["self_intersections"]:
        warnings.append(f"{stats['self_intersections']} pairs of non-adjacent triangles of the result intersect "
                        f"(inside a piece, or between pieces not united)")
    watertight, open_edges = _closed(faces)
    stats["boundary_edges"] = open_edges
    stats["manifold"] = bool(is_manifold(mesh))
    return StitchResult(mesh, joint_out, matching, warnings, watertight, stats, caps, seams, timings)
