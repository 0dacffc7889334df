"""Poisson mesh stitching of eroded parts and a synthesised joint (the paper's supplement).

Stitching has four steps:

1. **Loop correspondence** (:func:`match_loop`, :func:`match_loops`): for each
   directed boundary loop ``S`` of each eroded part, a closed edge path ``T``
   on the joint mesh that follows it.
2. **Cutting** (:func:`cut_joint`): the joint mesh is split along the
   matched joint loops and the side inside the parts is dropped (below).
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
   where the joint runs on into a part, the cap and the joint intersect
   (self-intersections are not checked).

On the 20 + 20 held-out shapes of ``benchmarks/bench_stitching.py`` (shipped
networks, 128^3 joints) all 40 outputs are watertight, manifold and enclose a
positive volume; seams close 115 of the mugs' 126 part loops and 172 of the
chairs' 248, the rest are capped.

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
followed over a fine joint mesh too).  Every vertex moved to is appended to
the walk, so consecutive walk vertices share a joint edge.  The walk is given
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

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ._checks import check_mesh, check_positive_float, check_positive_int
from .erosion import boundary_loops

__all__ = ["LoopMatch", "LoopMatching", "match_loop", "match_loops", "loop_cost",
           "CutJoint", "cut_joint", "blend_joint", "ring_faces", "StitchResult", "stitch",
           "is_manifold", "cap_holes", "MAX_DISTANCE", "MIN_COVERAGE"]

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

class _Joint:
    """Joint-mesh vertices with duplicates merged, outward vertex normals, 1-rings and a KD-tree."""

    def __init__(self, mesh):
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(f"joint_mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
        check_mesh(mesh, "joint_mesh")
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        # merge exact duplicates onto their lowest index, so indices still address mesh.vertices
        _, first, inverse = np.unique(verts, axis=0, return_index=True, return_inverse=True)
        self.rep = rep = first[inverse.reshape(-1)]      # (V,) each vertex's lowest-index copy
        faces = rep[np.asarray(mesh.faces, dtype=np.int64)]
        faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])]
        if len(faces) == 0:
            raise ValueError("joint_mesh has only degenerate faces once duplicate vertices are merged")
        tri = verts[faces]
        weighted = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])   # face normal * 2 area
        normals = np.zeros_like(verts)
        for k in range(3):
            np.add.at(normals, faces[:, k], weighted)
        length = np.linalg.norm(normals, axis=1, keepdims=True)
        self.normals = np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)
        edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
        edges = np.unique(np.sort(edges, axis=1), axis=0)
        both = np.concatenate([edges, edges[:, ::-1]])
        both = both[np.lexsort((both[:, 1], both[:, 0]))]
        self.indptr = np.searchsorted(both[:, 0], np.arange(len(verts) + 1))
        self.neighbours = both[:, 1]
        self.edges = {(int(a), int(b)) for a, b in edges}
        used = np.unique(faces)
        self.faces = faces
        self.used = used
        self.vertices = verts
        self.tree = cKDTree(verts[used])

    def adjacent(self, a: int, b: int) -> bool:
        return (min(a, b), max(a, b)) in self.edges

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


def _walk(sv, sn, joint: _Joint, r: int, max_distance: float):
    """One walk from part-loop position ``r``: (cycle vertices, part indices) or a reason string."""
    n = len(sv)
    current = joint.closest(sv[r], sn[r])
    dist = float(np.linalg.norm(joint.vertices[current] - sv[r]))
    if dist > max_distance:
        return f"the joint vertex closest to part-loop vertex {r} is {dist:.3g} away (> max_distance {max_distance:g})"
    walk, targets = [current], [r]
    verts, normals, indptr, neighbours = joint.vertices, joint.normals, joint.indptr, joint.neighbours
    max_moves = len(verts)
    for step in range(1, n + 1):
        t = (r + step) % n
        p, pn = sv[t], sn[t]
        # loop_cost inlined (same arithmetic): this loop is most of the stitching time
        best = float(np.sqrt(np.sum((verts[current] - p) ** 2)) * (2.0 - np.sum(normals[current] * pn)))
        for _ in range(max_moves):
            ring = neighbours[indptr[current]:indptr[current + 1]]
            cost = np.sqrt(np.sum((verts[ring] - p) ** 2, axis=1)) * (2.0 - np.sum(normals[ring] * pn, axis=1))
            k = int(np.argmin(cost))            # first of the lowest; staying put wins ties
            if not cost[k] < best:
                break
            best, current = float(cost[k]), int(ring[k])
            walk.append(current)
            targets.append(t)
        dist = float(np.sqrt(np.sum((verts[current] - p) ** 2)))
        if dist > max_distance:
            return (f"the walk from part-loop vertex {r} ended {dist:.3g} away from part-loop vertex {t} "
                    f"(> max_distance {max_distance:g})")
    if walk[-1] == walk[0] and len(walk) > 1:
        walk, targets = walk[:-1], targets[:-1]
    elif not joint.adjacent(walk[-1], walk[0]):
        return f"the walk from part-loop vertex {r} did not come back to its first joint vertex"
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


def _match(sv, sn, joint: _Joint, starts: int, max_distance: float) -> LoopMatch:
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
    joint_mesh : trimesh.Trimesh
        The synthesised joint, vertex normals pointing outward (face winding
        counter-clockwise seen from outside).  Exact duplicate vertices are
        merged (onto the lowest index) before walking.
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
    return _match(sv, sn, _Joint(joint_mesh), starts, max_distance)


def match_loops(parts, joint_mesh, *, min_length: int = 7, starts: int = 4,
                max_distance: float = MAX_DISTANCE, _joint=None) -> LoopMatching:
    """Match every boundary loop of every eroded part to a loop on the joint mesh.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Eroded parts (values of :func:`~coalesce_lite.erosion.erode`, placed
        where they are assembled), open along their cuts.
    joint_mesh : trimesh.Trimesh
        The synthesised joint, outward normals (see :func:`match_loop`).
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
    if isinstance(min_length, (bool, np.bool_)) or not isinstance(min_length, (int, np.integer)) \
            or min_length < 0:
        raise ValueError(f"min_length must be a non-negative integer, got {min_length!r}")
    starts = check_positive_int(starts, "starts")
    max_distance = check_positive_float(max_distance, "max_distance")
    joint = _joint if _joint is not None else _Joint(joint_mesh)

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


def _half_edge_faces(faces: np.ndarray, n: int) -> dict:
    """Directed edge ``a * n + b`` -> the (first) face holding the half-edge ``a -> b``."""
    keys = np.concatenate([faces[:, 0] * n + faces[:, 1], faces[:, 1] * n + faces[:, 2],
                           faces[:, 2] * n + faces[:, 0]])
    owner = np.tile(np.arange(len(faces)), 3)
    out = {}
    for k, f in zip(keys.tolist(), owner.tolist()):
        out.setdefault(k, f)
    return out


def _components(faces: np.ndarray, n: int, cut: set) -> np.ndarray:
    """Face components where faces meet over an edge that is not in ``cut`` (sorted vertex pairs)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    owner = np.tile(np.arange(len(faces)), 3)
    key = np.minimum(e[:, 0], e[:, 1]) * n + np.maximum(e[:, 0], e[:, 1])
    if cut:
        keep = ~np.isin(key, np.fromiter((a * n + b for a, b in cut), dtype=np.int64))
        key, owner = key[keep], owner[keep]
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    same = key[1:] == key[:-1]
    rows, cols = owner[:-1][same], owner[1:][same]
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(faces), len(faces)))
    return connected_components(graph, directed=False)[1]


def _sides(loop: np.ndarray, half: dict, n: int):
    """Faces left (inside the part: ``u -> v``) and right (kept: ``v -> u``) of a directed loop; None if open."""
    inside, outside = [], []
    for u, v in zip(loop.tolist(), np.roll(loop, -1).tolist()):
        a, b = half.get(u * n + v), half.get(v * n + u)
        if a is None or b is None:
            return None
        inside.append(a)
        outside.append(b)
    return inside, outside


def _loop_numbers(matching: LoopMatching) -> list:
    """For each loop of ``matching`` its index among its part's loops (as in the warnings of match_loops)."""
    seen, out = {}, []
    for m in matching.loops:
        out.append(seen.get(m.part, 0))
        seen[m.part] = out[-1] + 1
    return out


def _cut_conflict(faces: np.ndarray, n: int, loops: list, sides: list):
    """Face components after cutting along ``loops``, and the loops touching a component on both sides."""
    cut = {(min(a, b), max(a, b)) for _, _, loop in loops
           for a, b in zip(loop.tolist(), np.roll(loop, -1).tolist())}
    comp = _components(faces, n, cut)
    inner = [set(comp[s[0]].tolist()) for s in sides]
    outer = [set(comp[s[1]].tolist()) for s in sides]
    both = set().union(*inner) & set().union(*outer) if sides else set()
    return comp, [k for k in range(len(loops)) if (inner[k] | outer[k]) & both]


def cut_joint(joint_mesh, matching: LoopMatching, *, _joint=None) -> CutJoint:
    """Cut the joint mesh along the matched loops and drop the side inside the parts.

    A joint loop runs the same way as its part loop, and a part's faces lie
    to the left of its loops (:func:`~coalesce_lite.erosion.boundary_loops`),
    so the joint faces holding a loop's half-edges ``u -> v`` are on the
    part's side (they overlap the part) and those holding ``v -> u`` close
    the hole.  The faces are flood-filled over every edge that is not a loop
    edge; a component reached from a ``v -> u`` face is kept, one reached
    only from ``u -> v`` faces is removed, and one reached from no loop at
    all (a stray piece, not connected to any seam) is removed too.

    Loops are taken closest match first (lowest ``mean_distance``, then
    matching order).  A loop sharing a vertex with one taken before it, or
    with a loop edge lacking a face on one side, is skipped with a warning.
    The joint is then cut along all the others at once; while some component
    lies on both sides (the cuts do not separate the mesh), the farthest
    loop touching such a component is dropped.  Each dropped loop then gets
    a second chance, closest first: it is put back if the cut stays clean
    with it (fewer cuts can make a loop clean that was not), and otherwise
    skipped with a warning.  Adding a cut only splits components, so the
    loops kept before stay clean.

    Parameters
    ----------
    joint_mesh : trimesh.Trimesh
        The joint mesh that ``matching`` was computed on.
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
    joint = _joint if _joint is not None else _Joint(joint_mesh)
    faces, n = joint.faces, len(joint.vertices)
    half = _half_edge_faces(faces, n)
    warnings, loops, sides, claimed = [], [], [], set()
    order = sorted((m.mean_distance, i) for i, m in enumerate(matching.loops) if m.matched)
    number = _loop_numbers(matching)
    for _, i in order:
        m = matching.loops[i]
        loop = np.asarray(m.joint_loop, dtype=np.int64)
        if loop.min() < 0 or loop.max() >= n:
            raise ValueError(f"loop {i} of matching indexes joint vertices outside the joint mesh ({n} vertices)")
        label = f"part {m.part!r}, loop {number[i]}"
        if claimed.intersection(loop.tolist()):
            warnings.append(f"{label} not stitched: its joint loop shares vertices with a loop already cut along")
            continue
        side = _sides(loop, half, n)
        if side is None:
            warnings.append(f"{label} not stitched: its joint loop runs along an open edge of the joint mesh")
            continue
        claimed.update(loop.tolist())
        loops.append((i, m, loop))
        sides.append(side)
    # all loops at once; while some component is on both sides, drop the farthest loop touching one
    dropped = []
    while True:
        comp, conflict = _cut_conflict(faces, n, loops, sides)
        if not conflict:
            break
        bad = max(conflict, key=lambda k: (loops[k][1].mean_distance, loops[k][0]))
        dropped.append((loops.pop(bad), sides.pop(bad)))
    # then give every dropped loop a second chance, closest first: fewer cuts may have made it clean
    for (i, m, loop), side in sorted(dropped, key=lambda d: (d[0][1].mean_distance, d[0][0])):
        trial_comp, conflict = _cut_conflict(faces, n, loops + [(i, m, loop)], sides + [side])
        if conflict:
            warnings.append(f"part {m.part!r}, loop {number[i]} not stitched: cutting along it does not "
                            "separate the joint mesh (both sides stay connected)")
            continue
        loops.append((i, m, loop))
        sides.append(side)
        comp = trial_comp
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
    without sharing vertices pass.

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
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return False
    if np.any((faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])):
        return False
    centre, fan, spoke_faces = _fans(faces)
    if spoke_faces.max() > 2:
        return False                               # an edge in three or more faces
    return bool(len(np.unique(fan)) == len(np.unique(centre)))     # one fan per vertex


# ----------------------------------------------------------------------------- (v) the fallback: caps

def _fans(faces: np.ndarray):
    """Each corner's fan: (corner vertex (3F,), fan id (3F,), spoke face counts (S,))."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n = int(faces.max()) + 1
    # each corner (v; a, b) links the spoke v-a to the spoke v-b in v's fan
    centre = faces.reshape(-1)
    left = np.roll(faces, -1, axis=1).reshape(-1)
    right = np.roll(faces, -2, axis=1).reshape(-1)
    spokes, inverse = np.unique(np.concatenate([centre * n + left, centre * n + right]), return_inverse=True)
    inverse = inverse.reshape(-1)
    a, b = inverse[:len(centre)], inverse[len(centre):]
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(len(spokes), len(spokes)))
    fan = connected_components(graph, directed=False)[1][a]
    return centre, fan, np.bincount(np.concatenate([a, b]), minlength=len(spokes))


def _open_loops(faces: np.ndarray):
    """Closed chains of boundary half-edges (``a -> b`` with no face holding ``b -> a``), and leftovers.

    At a vertex with several boundary half-edges leaving it the chain takes
    the lowest-numbered free one.  Returns (list of (K,) vertex arrays, the
    number of boundary half-edges that closed no chain).
    """
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    n = int(faces.max()) + 1
    key = directed[:, 0] * n + directed[:, 1]
    open_ = directed[~np.isin(directed[:, 1] * n + directed[:, 0], key)]
    open_ = np.unique(open_, axis=0)                      # sorted by start vertex: deterministic
    leaving = {}
    for a, b in open_.tolist():
        leaving.setdefault(a, []).append(b)
    loops, left_over = [], 0
    for start in sorted(leaving):
        while leaving.get(start):
            chain, v = [start], leaving[start].pop(0)
            while v != start and leaving.get(v):
                chain.append(v)
                v = leaving[v].pop(0)
            if v == start and len(chain) >= 3:
                loops.append(np.asarray(chain, dtype=np.int64))
            else:
                left_over += len(chain)
    return loops, left_over


def _split_fans(verts: np.ndarray, faces: np.ndarray):
    """Give every extra fan of a vertex its own copy of the vertex (same position): (verts, faces, copies)."""
    centre, fan, _ = _fans(faces)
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
    lowest-numbered free one).  Then a vertex whose faces form several fans
    (two sheets meeting at one point) gets one copy per extra fan, so that
    every vertex is manifold.  A cap is a topological patch: it may cut
    through other faces (self-intersections are not checked).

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
    loops, left_over = _open_loops(faces)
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


# ----------------------------------------------------------------------------- all four steps

@dataclass(frozen=True)
class StitchResult:
    """Parts and joint stitched into one mesh.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        Parts (unchanged, in ``parts`` order), the blended joint and the seam
        rings, in that vertex order (``process=False``).
    joint_mesh : trimesh.Trimesh
        The joint after cutting and blending (the input joint unchanged on
        a fallback).
    matching : LoopMatching
        The loop correspondence used.
    warnings : list of str
        Skipped loops and fallbacks, one line each.
    watertight : bool
        ``mesh`` is watertight and consistently wound (every edge in exactly
        two faces, opposite ways).  Self-intersections are not checked.
    stats : dict
        ``loops`` (part loops), ``matched``, ``stitched`` (loops closed by a
        ring), ``removed_faces``, ``ring_faces``, ``loop_distance_before`` and
        ``loop_distance_after`` (mean distance of the stitched joint-loop
        vertices to their part-loop vertices before/after blending, NaN when
        none), ``boundary_edges`` (edges of ``mesh`` in one face),
        ``fallback`` (True when the joint was left unstitched), ``manifold``
        (:func:`is_manifold` of ``mesh``); with ``cap=True`` also
        ``open_edges_before_caps``, ``caps`` (their number) and
        ``split_vertices`` (vertex copies made by :func:`cap_holes`).
    caps : list of str
        One description per cap, e.g. ``"part 'leg', loop 2 (165 vertices)"``
        or ``"an open boundary of the joint mesh (40 vertices)"`` (loop
        numbers count the part's loops, as in :func:`match_loops`'s
        warnings); empty with ``cap=False``.
    """

    mesh: trimesh.Trimesh
    joint_mesh: trimesh.Trimesh
    matching: LoopMatching
    warnings: list
    watertight: bool
    stats: dict
    caps: list = field(default_factory=list)


def _closed(faces) -> tuple:
    """(every edge in exactly two faces, opposite ways; number of edges in one face) for (F, 3) faces."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return False, 0
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    n = int(faces.max()) + 1
    undirected = np.unique(np.minimum(directed[:, 0], directed[:, 1]) * n + np.maximum(directed[:, 0], directed[:, 1]),
                           return_counts=True)[1]
    once = len(np.unique(directed[:, 0] * n + directed[:, 1])) == len(directed)
    return bool(np.all(undirected == 2) and once), int(np.sum(undirected == 1))


def _combine(parts: dict, joint: trimesh.Trimesh, rings=()):
    verts = [np.asarray(m.vertices, dtype=np.float64) for m in parts.values()] + [joint.vertices]
    offsets = np.cumsum([0] + [len(v) for v in verts])
    faces = [np.asarray(m.faces, dtype=np.int64) + o for m, o in zip(list(parts.values()) + [joint], offsets)]
    return np.concatenate(verts), np.concatenate(faces + list(rings)), offsets


def stitch(parts, joint_mesh, *, matching: LoopMatching | None = None, weight: float = 10.0,
           min_length: int = 7, starts: int = 4, max_distance: float = MAX_DISTANCE,
           cap: bool = True) -> StitchResult:
    """Stitch eroded parts and their synthesised joint into one mesh (all four steps).

    :func:`match_loops` (unless ``matching`` is given), :func:`cut_joint`,
    :func:`blend_joint`, then a :func:`ring_faces` ring per cut loop.  Part
    loops without a match are named in ``warnings``.  If a step fails on
    the geometry, or no loop can be cut along, the joint is kept as it came,
    unstitched, next to the parts, and ``warnings`` says so.  Never raises
    on a hard case, only on bad input.  Then, with ``cap=True``, whatever is
    still open (part loops without a stitched seam, open boundaries of the
    joint) is closed by :func:`cap_holes`, one warning per cap, so that the
    result is watertight and manifold; self-intersections (a cap across a
    joint that runs on into the part) are not checked.  Deterministic.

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

    Returns
    -------
    StitchResult

    Raises
    ------
    ValueError
        Bad input only (as :func:`match_loops`, plus ``weight``, ``matching``
        and ``cap``).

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
    joint = _Joint(joint_mesh)                   # validates the joint mesh; built once for matching and cutting
    if matching is None:
        matching = match_loops(parts, joint_mesh, min_length=min_length, starts=starts,
                               max_distance=max_distance, _joint=joint)
    warnings = list(matching.warnings)
    stats = {"loops": len(matching.loops), "matched": len(matching.matched), "stitched": 0,
             "removed_faces": 0, "ring_faces": 0, "loop_distance_before": float("nan"),
             "loop_distance_after": float("nan"), "boundary_edges": 0, "fallback": False}
    # where each part's vertices start in the combined mesh; the joint's start at part_offsets[-1]
    part_offsets = np.cumsum([0] + [len(m.vertices) for m in parts.values()])
    try:
        cut = cut_joint(joint_mesh, matching, _joint=joint)
        warnings.extend(cut.warnings)
        if not cut.loops:
            raise RuntimeError("no matched loop could be cut along")
        blended = blend_joint(cut, parts, weight=weight)
        idx, target = _loop_targets(cut.loops, parts)
        before = np.linalg.norm(np.asarray(cut.mesh.vertices)[idx] - target, axis=1).mean()
        after = np.linalg.norm(np.asarray(blended.vertices)[idx] - target, axis=1).mean()
        offsets = dict(zip(parts, part_offsets))
        rings = [ring_faces(m.part_loop + offsets[m.part], m.joint_loop + part_offsets[-1], m.part_index)
                 for m in cut.loops]
        verts, faces, _ = _combine(parts, blended, rings)
        stats.update(stitched=len(cut.loops), removed_faces=cut.removed_faces,
                     ring_faces=int(sum(len(r) for r in rings)),
                     loop_distance_before=float(before), loop_distance_after=float(after))
        joint_out = blended
    except Exception as err:  # noqa: BLE001 - stitching trouble is a warning, never a crash
        warnings.append(f"stitching fell back to the unstitched joint: {err}")
        # exact duplicate vertices merged (as for matching), so that the joint's own seams do not look open
        verts, faces, _ = _combine(parts, trimesh.Trimesh(joint.vertices, joint.faces, process=False))
        stats.update(stitched=0, fallback=True)
        joint_out = joint_mesh
    caps = []
    if cap:
        open_before = _closed(faces)[1]
        owners = [(name, int(lo), int(hi)) for name, lo, hi in zip(parts, part_offsets, part_offsets[1:])]
        owners.append(("the joint", owners[-1][2], len(verts)))
        part_loops = {name: [m.part_loop for m in matching.loops if m.part == name] for name in parts}
        n_verts = len(verts)
        try:
            verts, faces, caps, left_over = cap_holes(verts, faces, owners=owners, part_loops=part_loops)
        except Exception as err:  # noqa: BLE001 - a failed cap leaves the mesh open, never a crash
            warnings.append(f"capping failed ({type(err).__name__}: {err}); the open boundaries stay open")
            caps, left_over = [], 0
        warnings.extend(f"{c} capped with a fan to its centroid: no stitched seam closes it" for c in caps)
        if left_over:
            warnings.append(f"{left_over} open edges could not be chained into loops and stay open")
        stats.update(open_edges_before_caps=int(open_before), caps=len(caps),
                     split_vertices=int(len(verts) - n_verts - len(caps)))
    mesh = trimesh.Trimesh(verts, faces, process=False)
    watertight, open_edges = _closed(faces)
    stats["boundary_edges"] = open_edges
    stats["manifold"] = bool(is_manifold(mesh))
    return StitchResult(mesh, joint_out, matching, warnings, watertight, stats, caps)
