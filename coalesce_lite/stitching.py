"""Poisson mesh stitching of eroded parts and a synthesised joint (the paper's supplement).

Stitching has four steps; this module holds the first so far:

1. **Loop correspondence** (:func:`match_loop`, :func:`match_loops`): for each
   directed boundary loop ``S`` of each eroded part, a closed edge path ``T``
   on the joint mesh that follows it.
2. Cutting the joint mesh along the matched loops and removing the
   components inside the parts (not written yet).
3. Poisson (gradient-domain) blending of the joint towards the part loops
   (not written yet).
4. A ring of triangles between corresponding loops (not written yet).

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

__all__ = ["LoopMatch", "LoopMatching", "match_loop", "match_loops", "loop_cost"]

_EMPTY = np.zeros(0, dtype=np.int64)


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
        rep = first[inverse.reshape(-1)]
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
    max_moves = len(joint.vertices)
    for step in range(1, n + 1):
        t = (r + step) % n
        p, pn = sv[t], sn[t]
        best = float(loop_cost(p, pn, joint.vertices[current], joint.normals[current]))
        for _ in range(max_moves):
            ring = joint.ring(current)
            cost = loop_cost(p, pn, joint.vertices[ring], joint.normals[ring])
            k = int(np.argmin(cost))
            if not cost[k] < best:
                break
            best, current = float(cost[k]), int(ring[k])
            walk.append(current)
            targets.append(t)
        dist = float(np.linalg.norm(joint.vertices[current] - p))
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
    return best


def match_loop(part_vertices, part_normals, joint_mesh, *, starts: int = 4,
               max_distance: float = 0.05) -> LoopMatch:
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
    max_distance : float, default 0.05
        A walk is given up when a part vertex ends farther than this
        (Euclidean, shape units) from its joint vertex.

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
                max_distance: float = 0.05) -> LoopMatching:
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
    joint = _Joint(joint_mesh)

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
