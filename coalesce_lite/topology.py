"""Mesh topology: how the triangles of a mesh hang together, worked out once per mesh.

Several stages ask the same combinatorial questions about a triangle mesh.  Erosion
refines and cuts along edges (which faces hold each edge), the open boundary of an
eroded part is a set of loops that stitching closes, stitching cuts the joint mesh
along loops (which face holds a half-edge, which faces stay connected), caps close
whatever stays open, and the result is checked for being closed and manifold.
:class:`MeshTopology` answers all of them for one mesh; each answer is computed the
first time it is asked for and then kept, so a stage builds the structure once and
passes it along.

Words used here
---------------
half-edge
    The directed edge ``faces[f, k] -> faces[f, (k + 1) % 3]`` of face ``f``,
    numbered ``3 f + k``.  A face ``(a, b, c)`` has the half-edges ``a -> b``,
    ``b -> c`` and ``c -> a``.
edge
    An undirected vertex pair ``(a, b)`` with ``a < b``; every half-edge lies on one.
boundary half-edge
    A half-edge ``a -> b`` such that no face holds ``b -> a``: the surface lies to its
    left only.  A closed, consistently wound mesh has none.
boundary loop
    A closed chain of boundary half-edges, each starting where the one before ends.
pinch vertex
    A vertex that several boundary half-edges leave (two sheets meeting at one point,
    or two cut lines touching).  There the chain has a choice, settled by one of the
    two rules of :data:`PINCH_RULES` (:meth:`MeshTopology.boundary_loops`).
fan
    The faces round a vertex chained over the edges through it that they share.  A
    vertex is manifold when its faces form one fan.

Welding
-------
Meshes often store one point several times (a vertex per face corner, or per part).
Exact-coordinate welding merges vertices whose coordinates are equal, in two ways
(:data:`WELD_MODES`):

* ``"unique"`` (:func:`weld_vertices`): the vertices are renumbered to the distinct
  positions, in the order ``np.unique`` sorts them (lexicographically by coordinates);
  ``MeshTopology.representative`` gives, for each, the lowest input index of its copies.
* ``"lowest"`` (:func:`lowest_copies`): every vertex is replaced by its lowest-index
  copy, so the indices still address the input vertices (the other copies are left
  unused).

A welded topology drops the faces that welding leaves degenerate (a corner repeated);
``MeshTopology.face_index`` says which input faces it kept.  Without welding
(``weld=None``) the faces are taken as they are, degenerate ones included.

Examples
--------
>>> import trimesh
>>> box = trimesh.creation.box()
>>> open_box = MeshTopology.of(box.vertices, box.faces[2:])     # one side (two faces) removed
>>> open_box.is_closed, open_box.n_open_edges, open_box.is_manifold
(False, 4, True)
>>> [loop.tolist() for loop in open_box.boundary_loops()]
[[0, 3, 1, 4]]
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

__all__ = ["MeshTopology", "Fans", "topology", "weld_vertices", "lowest_copies", "WELD_MODES",
           "PINCH_RULES"]

#: How :meth:`MeshTopology.of` may weld: not at all, onto the distinct positions, onto the lowest copy.
WELD_MODES = (None, "unique", "lowest")
#: How :meth:`MeshTopology.boundary_loops` goes on at a pinch vertex (see there).
PINCH_RULES = ("fan", "lowest")

_INT64_MAX = np.iinfo(np.int64).max
_INT64_MIN = np.iinfo(np.int64).min


# ----------------------------------------------------------------------------- welding

def weld_vertices(vertices, faces):
    """Merge vertices with identical coordinates, renumbering them to the distinct positions.

    Parameters
    ----------
    vertices : (V, 3) array_like of float
    faces : (F, 3) array_like of int
        Indices into ``vertices``.

    Returns
    -------
    unique_vertices : (V', 3) float64
        The distinct positions, sorted lexicographically (``np.unique(..., axis=0)``).
    welded_faces : (F, 3) int64
        ``faces`` re-indexed into ``unique_vertices`` (same order and winding; a face may
        become degenerate).
    inverse : (V,) int64
        ``unique_vertices[inverse[i]] == vertices[i]``.

    Examples
    --------
    >>> v = [[1.0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 1, 0]]
    >>> unique, faces, inverse = weld_vertices(v, [[0, 1, 3], [2, 3, 1]])
    >>> len(unique), faces.tolist(), inverse.tolist()
    (3, [[2, 0, 1], [2, 1, 0]], [2, 0, 2, 1])
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1).astype(np.int64)
    return unique, inverse[np.asarray(faces, dtype=np.int64)], inverse


def lowest_copies(vertices) -> np.ndarray:
    """For each vertex, the lowest index of a vertex at the bit-identical position.

    Parameters
    ----------
    vertices : (V, 3) array_like of float

    Returns
    -------
    (V,) int64
        ``copies[i] <= i`` and ``vertices[copies[i]] == vertices[i]``; ``faces`` indexed
        through it (``copies[faces]``) are welded yet still address ``vertices``.

    Examples
    --------
    >>> lowest_copies([[1.0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]]).tolist()
    [0, 1, 0, 1]
    """
    verts = np.asarray(vertices, dtype=np.float64)
    if len(verts) == 0:
        return np.zeros(0, dtype=np.int64)
    _, first, inverse = np.unique(verts, axis=0, return_index=True, return_inverse=True)
    return first[inverse.reshape(-1)].astype(np.int64)


def _degenerate(faces: np.ndarray) -> np.ndarray:
    return (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])


# ----------------------------------------------------------------------------- the structure

class Fans(NamedTuple):
    """The fans of a mesh's vertices (:meth:`MeshTopology.fans`).

    Attributes
    ----------
    vertex : (3F,) int64
        The vertex of each face corner, ``faces.reshape(-1)``.
    fan : (3F,) int
        The fan that corner belongs to: corners of one vertex with the same ``fan`` are
        faces chained round the vertex over shared edges.  Fan ids are global (two
        vertices never share one).
    spoke_faces : (S,) int64
        For each spoke (a vertex and an edge through it) the number of faces holding the
        edge; above 2 for a non-manifold edge.
    """

    vertex: np.ndarray
    fan: np.ndarray
    spoke_faces: np.ndarray


@dataclass(frozen=True, eq=False)
class MeshTopology:
    """Edges, half-edges, boundary loops and fans of one triangle mesh.

    Build it with :meth:`MeshTopology.of` (or :func:`topology` for a Trimesh), once per
    mesh: the fields below are fixed at construction, everything else is computed when
    first asked for and kept.  The mesh is never changed.

    Attributes
    ----------
    faces : (F, 3) int64
        The faces described, as indices of this topology's vertices: the input faces
        without welding, the welded non-degenerate faces with it.
    n_vertices : int
        Number of vertices (``V'`` after ``"unique"`` welding, otherwise ``V``, or
        ``faces.max() + 1`` when no vertices were given); some may be unused.
    representative : (n_vertices,) int64
        For each vertex, the lowest input index it stands for (``arange`` unless welded
        with ``"unique"``).  Loops are reported in these input indices.
    vertex_map : (V,) int64
        For each input vertex, the vertex it became (``arange`` without welding).
    face_index : (F,) int64
        The input face each face comes from (``arange`` unless welding dropped faces).
    vertices : (n_vertices, 3) float64 or None
        Their coordinates, when vertices were given.
    weld : {None, "unique", "lowest"}
        How the input was welded.
    """

    faces: np.ndarray
    n_vertices: int
    representative: np.ndarray
    vertex_map: np.ndarray
    face_index: np.ndarray
    vertices: np.ndarray | None = None
    weld: str | None = None

    @classmethod
    def of(cls, vertices, faces, *, weld: str | None = None) -> "MeshTopology":
        """The topology of a mesh given as arrays.

        Parameters
        ----------
        vertices : (V, 3) array_like of float, or None
            Needed for welding; may be None without it (the vertex count is then
            ``faces.max() + 1``).
        faces : (F, 3) array_like of int
            Indices into ``vertices``.
        weld : {None, "unique", "lowest"}, default None
            Exact-coordinate welding first (module docstring, *Welding*); a welded
            topology drops the faces that welding leaves degenerate.

        Returns
        -------
        MeshTopology

        Raises
        ------
        ValueError
            ``faces`` not of shape (F, 3), an index outside the vertices, an unknown
            ``weld``, or ``vertices`` missing for welding.

        Examples
        --------
        >>> v = [[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0]]        # vertex 3 repeats vertex 1
        >>> MeshTopology.of(v, [[0, 1, 2], [1, 3, 2]], weld="lowest").faces.tolist()
        [[0, 1, 2]]
        """
        if weld not in WELD_MODES:
            raise ValueError(f"weld must be one of {list(WELD_MODES)}, got {weld!r}")
        faces = np.asarray(faces, dtype=np.int64)
        if faces.size == 0:
            faces = faces.reshape(0, 3)
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"faces must have shape (F, 3), got {faces.shape}")
        verts = None if vertices is None else np.asarray(vertices, dtype=np.float64)
        if verts is not None and (verts.ndim != 2 or verts.shape[1] != 3):
            raise ValueError(f"vertices must have shape (V, 3), got {verts.shape}")
        if len(faces) and (faces.min() < 0 or (verts is not None and faces.max() >= len(verts))):
            raise ValueError(f"faces index vertices outside [0, {len(verts) if verts is not None else 'inf'})")
        if weld is None:
            n = len(verts) if verts is not None else (int(faces.max()) + 1 if len(faces) else 0)
            identity = np.arange(n, dtype=np.int64)
            return cls(faces, n, identity, identity, np.arange(len(faces), dtype=np.int64), verts, None)
        if verts is None:
            raise ValueError(f"weld={weld!r} needs the vertices")
        if weld == "unique":
            unique, welded, inverse = weld_vertices(verts, faces)
            rep = np.full(len(unique), _INT64_MAX)
            np.minimum.at(rep, inverse, np.arange(len(inverse)))   # the lowest input index of each
            n, out_verts, vertex_map = len(unique), unique, inverse
        else:
            vertex_map = lowest_copies(verts)
            welded = vertex_map[faces]
            n, out_verts = len(verts), verts
            rep = np.arange(n, dtype=np.int64)
        keep = ~_degenerate(welded)
        return cls(welded[keep], n, rep, vertex_map, np.flatnonzero(keep), out_verts, weld)

    # ------------------------------------------------------------------ edges

    @cached_property
    def _edge_table(self):
        faces = self.faces
        nxt = np.roll(faces, -1, axis=1)
        n = int(faces.max()) + 1 if faces.size else 1
        key = (np.minimum(faces, nxt) * n + np.maximum(faces, nxt)).reshape(-1)
        order = np.argsort(key)
        skey = key[order]
        new = np.ones(len(skey), dtype=bool)
        new[1:] = skey[1:] != skey[:-1]
        ukey = skey[new]
        inverse = np.empty(len(key), dtype=np.int64)
        inverse[order] = np.cumsum(new) - 1
        edges = np.stack([ukey // n, ukey % n], axis=1)
        return edges, inverse.reshape(len(faces), 3), order

    @property
    def edges(self) -> np.ndarray:
        """(E, 2) int64: the distinct undirected edges ``(a, b)``, ``a < b``, rows sorted."""
        return self._edge_table[0]

    @property
    def edge_of(self) -> np.ndarray:
        """(F, 3) int64: ``edge_of[f, k]`` is the edge of half-edge ``3 f + k``, ``faces[f, k] -> faces[f, (k+1)%3]``."""
        return self._edge_table[1]

    @property
    def half_edge_order(self) -> np.ndarray:
        """(3F,) int: the half-edges ``3 f + k`` grouped by edge, edges in ``edges`` order.

        The half-edges of edge ``e`` are ``half_edge_order[edge_start[e]:edge_start[e] + edge_face_count[e]]``
        (their order within an edge is arbitrary but fixed).
        """
        return self._edge_table[2]

    @cached_property
    def edge_face_count(self) -> np.ndarray:
        """(E,) int64: how many half-edges (faces) lie on each edge: 1 on the boundary, 2 inside."""
        return np.bincount(self.edge_of.reshape(-1), minlength=len(self.edges))

    @cached_property
    def edge_start(self) -> np.ndarray:
        """(E,) int64: where each edge's half-edges start in :attr:`half_edge_order`."""
        count = self.edge_face_count
        return np.cumsum(count) - count

    def edge_faces(self, edge: int) -> np.ndarray:
        """The faces holding edge number ``edge`` (an index into :attr:`edges`), ascending.

        Examples
        --------
        >>> t = MeshTopology.of(None, [[0, 1, 2], [2, 1, 3]])
        >>> t.edges.tolist()
        [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
        >>> t.edge_faces(2).tolist(), t.edge_face_count.tolist()
        ([0, 1], [1, 1, 2, 1, 1])
        """
        start = int(self.edge_start[edge])
        return np.sort(self.half_edge_order[start:start + int(self.edge_face_count[edge])] // 3)

    @cached_property
    def boundary_edges(self) -> np.ndarray:
        """(B,) int64: the edges held by exactly one face (indices into :attr:`edges`)."""
        return np.flatnonzero(self.edge_face_count == 1)

    @property
    def n_open_edges(self) -> int:
        """Number of edges held by exactly one face."""
        return int(len(self.boundary_edges))

    def edge_value_range(self, face_values):
        """Smallest and largest per-face integer value over the faces of each edge.

        Parameters
        ----------
        face_values : (F,) array_like of int
            For example part labels.

        Returns
        -------
        lo, hi : (E,) int64
            ``lo != hi`` where faces of different values meet.
        """
        flat = np.repeat(np.asarray(face_values, dtype=np.int64), 3)
        flat_edge = self.edge_of.reshape(-1)
        lo = np.full(len(self.edges), _INT64_MAX)
        hi = np.full(len(self.edges), _INT64_MIN)
        np.minimum.at(lo, flat_edge, flat)
        np.maximum.at(hi, flat_edge, flat)
        return lo, hi

    # ------------------------------------------------------------------ half-edges

    @cached_property
    def _directed(self):
        """Half-edge tails, heads, keys ``tail * n + head``, their stable sort order and the sorted keys."""
        tail = self.faces.reshape(-1)
        head = np.roll(self.faces, -1, axis=1).reshape(-1)
        n = max(self.n_vertices, 1)
        key = tail * n + head
        order = np.argsort(key, kind="stable")
        return n, tail, head, order, key[order]

    @cached_property
    def _repeated_half_edge(self):
        """The lowest key of a half-edge that several faces hold, or None."""
        _, _, _, _, skey = self._directed
        same = skey[1:] == skey[:-1]
        return int(skey[1:][same][0]) if np.any(same) else None

    @cached_property
    def half_edge_twin(self) -> np.ndarray:
        """(3F,) int64: for each half-edge ``a -> b`` the half-edge ``b -> a``, or -1 on the boundary.

        Raises
        ------
        ValueError
            When twins are ambiguous: a half-edge held by two faces (inconsistent
            winding, or an edge with two faces running the same way) or an edge with
            more than two faces.
        """
        n, tail, head, order, skey = self._directed
        dup = self._repeated_half_edge
        if dup is not None:
            rep = self.representative
            raise ValueError(f"inconsistent winding or non-manifold edge: the directed edge "
                             f"{rep[dup // n]} -> {rep[dup % n]} occurs in more than one face")
        if np.any(self.edge_face_count > 2):
            raise ValueError(f"non-manifold mesh: {int((self.edge_face_count > 2).sum())} edges have "
                             "more than two faces")
        wanted = head * n + tail
        pos = np.minimum(np.searchsorted(skey, wanted), len(skey) - 1)
        return np.where(skey[pos] == wanted, order[pos], -1)

    @cached_property
    def _half_edge_owner(self):
        faces = self.faces
        n = max(self.n_vertices, 1)
        # corner-major (all corners 0, then 1, then 2): the first holder is the lowest corner, then face
        keys = np.concatenate([faces[:, 0] * n + faces[:, 1], faces[:, 1] * n + faces[:, 2],
                               faces[:, 2] * n + faces[:, 0]])
        owner = np.tile(np.arange(len(faces), dtype=np.int64), 3)
        ukeys, first = np.unique(keys, return_index=True)
        return n, ukeys, owner[first]

    def half_edge_faces(self, tails, heads) -> np.ndarray:
        """The face holding each half-edge ``tails[i] -> heads[i]``, -1 where no face does.

        Where several faces hold one half-edge (inconsistent winding) the one where it
        is corner ``k`` of the lowest ``k``, then the lowest face, is given.

        Parameters
        ----------
        tails, heads : (K,) array_like of int
            Vertex indices in ``[0, n_vertices)``.

        Returns
        -------
        (K,) int64

        Examples
        --------
        >>> t = MeshTopology.of(None, [[0, 1, 2], [2, 1, 3]])
        >>> t.half_edge_faces([1, 2, 1], [2, 1, 0]).tolist()
        [0, 1, -1]
        """
        n, ukeys, owner = self._half_edge_owner
        k = np.asarray(tails, dtype=np.int64) * n + np.asarray(heads, dtype=np.int64)
        if len(ukeys) == 0:
            return np.full(k.shape, -1, dtype=np.int64)
        pos = np.minimum(np.searchsorted(ukeys, k), len(ukeys) - 1)
        return np.where(ukeys[pos] == k, owner[pos], -1)

    # ------------------------------------------------------------------ loops

    def boundary_loops(self, pinch: str = "fan", *, min_length: int = 0, return_left_over: bool = False):
        """The boundary half-edges chained into closed, directed loops.

        Every loop runs the same way as the faces' half-edges: for consecutive vertices
        ``(a, b)`` of a loop (last to first included) some face holds ``a -> b`` and
        none holds ``b -> a``, so the surface lies to the left of the loop.  Each loop
        starts at its lowest vertex index (in input indices: :attr:`representative`)
        and loops are ordered by their first two vertices.  Each boundary half-edge is
        used by at most one loop, once.

        At a pinch vertex the ``pinch`` rule decides how a loop goes on:

        * ``"fan"`` (erosion's and the part loops' rule): with the outgoing boundary
          half-edge of the face fan it arrived in (rotate round the vertex through the
          faces, from twin to twin, until the next boundary half-edge).  The successor
          of every boundary half-edge is then fixed, the loops are the cycles of that
          permutation, and sheets that meet at a point stay apart; a vertex may appear
          in several loops, or twice in one.  Needs unambiguous twins
          (:attr:`half_edge_twin`: raises ValueError otherwise) and uses every boundary
          half-edge.
        * ``"lowest"`` (the caps' rule, for any faces): with the free outgoing boundary
          half-edge of the lowest head vertex.  Loops are grown from the lowest start
          vertex with free half-edges, and a loop ends the first time it comes back to
          its start vertex.  Here a boundary half-edge is a vertex pair ``a -> b`` that
          some face holds while none holds ``b -> a`` (a pair that several faces hold
          counts once), so any mesh can be traced; chains that do not close into a loop
          of at least three vertices are counted as left over.

        On a consistently wound mesh with at most two faces per edge and no pinch
        vertex the two rules give the same loops.

        Parameters
        ----------
        pinch : {"fan", "lowest"}, default "fan"
        min_length : int, default 0
            Loops with fewer vertices are left out (not counted as left over).
        return_left_over : bool, default False
            Also return the number of boundary half-edges in no loop (always 0 with ``"fan"``).

        Returns
        -------
        loops : list of (k,) int64 arrays
            Vertex indices (input indices: :attr:`representative` of this topology's
            vertices), the first vertex not repeated at the end; empty for a closed mesh.
        left_over : int
            Only with ``return_left_over``.

        Raises
        ------
        ValueError
            An unknown ``pinch``; with ``"fan"``, ambiguous twins.

        Examples
        --------
        Two squares touching at vertex 4, the pinch vertex:

        >>> t = MeshTopology.of(None, [[0, 1, 4], [0, 4, 5], [4, 2, 3], [4, 3, 6]])
        >>> [loop.tolist() for loop in t.boundary_loops("fan")]
        [[0, 1, 4, 5], [2, 3, 6, 4]]
        >>> [loop.tolist() for loop in t.boundary_loops("lowest")]
        [[0, 1, 4, 2, 3, 6, 4, 5]]
        """
        if pinch not in PINCH_RULES:
            raise ValueError(f"pinch must be one of {list(PINCH_RULES)}, got {pinch!r}")
        if pinch == "fan":
            loops, left_over = self._fan_loops(), 0
        else:
            loops, left_over = self._lowest_loops()
        loops = [lp for lp in loops if len(lp) >= min_length]
        return (loops, left_over) if return_left_over else loops

    def _fan_loops(self) -> list:
        twin = self.half_edge_twin
        _, tail, head, _, _ = self._directed
        rep = self.representative
        boundary = np.flatnonzero(twin < 0)  # half-edge ids, in face order
        if len(boundary) == 0:
            return []

        def next_in_face(h):
            return (h // 3) * 3 + (h % 3 + 1) % 3

        # successor of each boundary half-edge: rotate around its head through the fan
        cur = next_in_face(boundary)
        for _ in range(len(tail) + 1):
            tw = twin[cur]
            inner = tw >= 0
            if not inner.any():
                break
            cur = np.where(inner, next_in_face(np.maximum(tw, 0)), cur)
        pos_of = np.full(len(tail), -1, dtype=np.int64)
        pos_of[boundary] = np.arange(len(boundary))
        succ = pos_of[cur]

        # succ is a permutation of the boundary half-edges; its cycles are the loops
        start_order = np.lexsort((rep[head[boundary]], rep[tail[boundary]]))
        seen = np.zeros(len(boundary), dtype=bool)
        loops = []
        for s in start_order:
            if seen[s]:
                continue
            cycle = []
            j = s
            while not seen[j]:
                seen[j] = True
                cycle.append(j)
                j = succ[j]
            if j != s:  # pragma: no cover - impossible with unambiguous twins
                raise ValueError("boundary edges do not form closed loops")
            loop = rep[tail[boundary[np.array(cycle)]]]
            first = int(np.argmin(loop))
            loops.append(np.roll(loop, -first).astype(np.int64))
        loops.sort(key=lambda lp: (int(lp[0]), int(lp[1])))
        return loops

    def _lowest_loops(self):
        faces = self.representative[self.faces] if self.weld == "unique" else self.faces
        if len(faces) == 0:
            return [], 0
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

    # ------------------------------------------------------------------ fans, manifold, closed

    @cached_property
    def _fan_table(self) -> Fans:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        faces = self.faces
        if len(faces) == 0:
            empty = np.zeros(0, dtype=np.int64)
            return Fans(empty, empty, empty)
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
        return Fans(centre, fan, np.bincount(np.concatenate([a, b]), minlength=len(spokes)))

    def fans(self) -> Fans:
        """Which fan of its vertex every face corner belongs to (see :class:`Fans`).

        Examples
        --------
        >>> t = MeshTopology.of(None, [[0, 1, 2], [0, 3, 4]])      # two triangles sharing vertex 0
        >>> f = t.fans()
        >>> len(set(f.fan[f.vertex == 0].tolist()))
        2
        """
        return self._fan_table

    @cached_property
    def is_manifold(self) -> bool:
        """Every edge in at most two faces and every used vertex in a single fan of faces.

        False also without faces or with a degenerate face (a vertex repeated in a
        face).  Vertices at the same position but with different indices are different
        vertices here (weld first to treat them as one).  Self-intersections are not
        looked at.
        """
        faces = self.faces
        if len(faces) == 0 or np.any(_degenerate(faces)):
            return False
        centre, fan, spoke_faces = self.fans()
        if spoke_faces.max() > 2:
            return False                               # an edge in three or more faces
        return bool(len(np.unique(fan)) == len(np.unique(centre)))     # one fan per vertex

    @cached_property
    def is_closed(self) -> bool:
        """Every edge in exactly two faces, held once each way (closed and consistently wound).

        False without faces.  Says nothing about fans (two closed sheets sharing a
        vertex are closed).
        """
        if len(self.faces) == 0:
            return False
        return bool(np.all(self.edge_face_count == 2) and self._repeated_half_edge is None)

    # ------------------------------------------------------------------ components

    def face_components(self, cut_edges=None):
        """Faces joined over shared edges into connected pieces, optionally not across some edges.

        Parameters
        ----------
        cut_edges : (K, 2) array_like of int, optional
            Vertex pairs (either order) of edges that do not join their faces; pairs
            that are no edge are ignored.

        Returns
        -------
        labels : (F,) int64
            Piece of every face; pieces are numbered by their lowest face.
        count : int

        Examples
        --------
        >>> t = MeshTopology.of(None, [[0, 1, 2], [2, 1, 3], [4, 5, 6]])
        >>> labels, count = t.face_components()
        >>> labels.tolist(), count
        ([0, 0, 1], 2)
        >>> t.face_components([[1, 2]])[0].tolist()
        [0, 1, 2]
        """
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        rows, cols, _ = self.face_adjacency(cut_edges)
        F = len(self.faces)
        graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(F, F))
        count, labels = connected_components(graph, directed=False)
        return labels.astype(np.int64), int(count)

    def face_adjacency(self, cut_edges=None):
        """Pairs of faces that share an edge, optionally not across some edges.

        Parameters
        ----------
        cut_edges : (K, 2) array_like of int, optional
            Vertex pairs (either order) of edges that do not join their faces.

        Returns
        -------
        a, b : (P,) int64
            Face indices, ``a[p]`` and ``b[p]`` sharing edge ``edge[p]``, in either order (an
            edge of ``k`` faces gives ``k - 1`` pairs, a chain through them).
        edge : (P, 2) int64
            The shared edge's vertices, lower first.

        Examples
        --------
        >>> t = MeshTopology.of(None, [[0, 1, 2], [2, 1, 3], [4, 5, 6]])
        >>> a, b, edge = t.face_adjacency()
        >>> sorted(a.tolist() + b.tolist()), edge.tolist()
        ([0, 1], [[1, 2]])
        """
        faces = self.faces
        n = max(self.n_vertices, 1)
        e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
        owner = np.tile(np.arange(len(faces)), 3)
        key = e[:, 0] * n + e[:, 1]
        if cut_edges is not None and len(cut_edges):
            cut = np.sort(np.asarray(cut_edges, dtype=np.int64).reshape(-1, 2), axis=1)
            keep = ~np.isin(key, cut[:, 0] * n + cut[:, 1])
            key, owner, e = key[keep], owner[keep], e[keep]
        order = np.argsort(key, kind="stable")
        key, owner, e = key[order], owner[order], e[order]
        same = np.flatnonzero(key[1:] == key[:-1])
        return owner[same].astype(np.int64), owner[same + 1].astype(np.int64), e[same].astype(np.int64)


def topology(mesh, weld: str | None = None) -> MeshTopology:
    """:meth:`MeshTopology.of` a Trimesh's vertices and faces.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    weld : {None, "unique", "lowest"}, default None

    Returns
    -------
    MeshTopology

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box()
    >>> soup = trimesh.Trimesh(box.triangles.reshape(-1, 3), np.arange(36).reshape(-1, 3), process=False)
    >>> topology(soup).n_open_edges, topology(soup, weld="unique").is_closed
    (36, True)
    >>> topology(soup, weld="unique").n_vertices, topology(soup, weld="lowest").n_vertices
    (8, 36)
    """
    return MeshTopology.of(mesh.vertices, mesh.faces, weld=weld)
