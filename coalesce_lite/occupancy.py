"""Exact inside/outside tests for watertight triangle meshes.

Method: ray parity with a rasterisation fill rule
-------------------------------------------------
A point is inside a closed surface when a ray leaving it crosses the surface
an odd number of times.  :func:`contains` shoots every ray along one fixed
*generic* direction (no axis, no face normal of a box is parallel to it).
Points and vertices are rotated so that this direction becomes +z; then

1. the triangles are binned by their xy bounding boxes into a 2-D grid;
2. every point is paired with the triangles of its grid cell (a CSR table
   expanded with ``np.repeat``, no Python loop over points);
3. for each pair an exact-in-sign 2-D point-in-triangle test decides whether
   the vertical line through the point meets the triangle, and the plane of
   the triangle tells whether the meeting is above the point;
4. the parity of the count is the answer.

The only way ray parity goes wrong is a ray through an edge or a vertex,
counted twice or not at all.  Here it cannot: every edge function is computed
from the edge's two vertices in a canonical order (lower vertex index first),
so the two triangles beside an edge see bit-identical numbers with opposite
signs, and a point exactly on a projected edge goes to exactly one of them by
the "top-left" tie rule used by GPU rasterisers.  So the xy plane is tiled
exactly once by every layer of the surface, whatever the rounding.  That makes
one direction enough; no majority vote over several directions is needed.
Compared with a generalised winding number (exact too, but a sum over all
triangles per point unless one builds a BVH with far-field expansions), the
parity test costs only the few triangles above each point.

Points exactly on the surface (to rounding) may come out either way.
"""
from __future__ import annotations

import numpy as np
import trimesh

from ._checks import check_mesh, check_points

__all__ = ["contains", "inside_test"]

# A fixed rotation taking the unit vector _DIRECTION to +z.  The direction has
# no simple relation to the axes, so rays are never parallel to box faces.
_DIRECTION = np.array([0.3511876, 0.5728411, 0.7407305])
_DIRECTION = _DIRECTION / np.linalg.norm(_DIRECTION)
_PAIR_CHUNK = 2_000_000  # (point, triangle) pairs evaluated at once


def _rotation_to_z(d: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix R with R @ d = +z."""
    z = d / np.linalg.norm(d)
    x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


_R = _rotation_to_z(_DIRECTION)


class _Grid:
    """Triangles of a rotated mesh binned by their xy bounding boxes."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        v = vertices @ _R.T
        tri = v[faces]                                   # (F, 3, 3)
        # Signed doubled area of each projected triangle; zero-area ones
        # (edge-on or degenerate) cover no open set and are dropped.
        e1 = tri[:, 1, :2] - tri[:, 0, :2]
        e2 = tri[:, 2, :2] - tri[:, 0, :2]
        area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        keep = area != 0
        faces, tri, area = faces[keep], tri[keep], area[keep]
        self.zmax = v[:, 2].max()

        # Canonical edges: edge k of a triangle joins corners k and k+1; its
        # coordinates are taken from the lower-indexed vertex first.
        a_idx = faces
        b_idx = np.roll(faces, -1, axis=1)
        swap = a_idx > b_idx
        lo = np.where(swap, b_idx, a_idx)
        hi = np.where(swap, a_idx, b_idx)
        self.ux, self.uy = v[lo, 0], v[lo, 1]            # (F, 3)
        self.dx = v[hi, 0] - self.ux
        self.dy = v[hi, 1] - self.uy
        # Orientation: k * E(p) > 0 means p is strictly on the inner side.
        # Walking the triangle counter-clockwise the edge runs along k * (dx, dy).
        k = np.where(swap, -1.0, 1.0) * np.sign(area)[:, None]
        self.k = k
        cdx, cdy = k * self.dx, k * self.dy
        # Top-left rule: an edge owns the points on it when its
        # counter-clockwise direction points "down", or exactly "left".
        self.tie = (cdy < 0) | ((cdy == 0) & (cdx < 0))
        # Plane of each triangle: z = z0 + gx * (x - x0) + gy * (y - y0).
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self.x0, self.y0, self.z0 = tri[:, 0, 0], tri[:, 0, 1], tri[:, 0, 2]
        self.gx = -n[:, 0] / n[:, 2]
        self.gy = -n[:, 1] / n[:, 2]

        # 2-D grid over the xy bounding box: about eight cells per triangle.
        lo_xy = v[:, :2].min(axis=0)
        hi_xy = v[:, :2].max(axis=0)
        size = int(np.clip(np.sqrt(8.0 * len(faces)), 4, 512))
        self.lo, self.size = lo_xy, size
        self.cell = (hi_xy - lo_xy) / size * (1 + 1e-9) + 1e-300
        tmin = self._cells(tri[:, :, :2].min(axis=1))
        tmax = self._cells(tri[:, :, :2].max(axis=1))
        nx = tmax[:, 0] - tmin[:, 0] + 1
        ny = tmax[:, 1] - tmin[:, 1] + 1
        count = nx * ny
        owner = np.repeat(np.arange(len(faces)), count)
        local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        cx = tmin[owner, 0] + local % nx[owner]
        cy = tmin[owner, 1] + local // nx[owner]
        cell_id = cx * size + cy
        order = np.argsort(cell_id, kind="stable")
        self.tri_of_entry = owner[order]
        self.start = np.searchsorted(cell_id[order], np.arange(size * size + 1))

    def _cells(self, xy: np.ndarray) -> np.ndarray:
        c = np.floor((xy - self.lo) / self.cell).astype(np.int64)
        return np.clip(c, 0, self.size - 1)

    def crossings(self, p: np.ndarray) -> np.ndarray:
        """Number of triangles above each rotated point ``p`` (M, 3)."""
        cells = self._cells(p[:, :2])
        cid = cells[:, 0] * self.size + cells[:, 1]
        first, n_cand = self.start[cid], self.start[cid + 1] - self.start[cid]
        count = np.zeros(len(p), dtype=np.int64)
        # Process points in chunks so that the pair arrays stay bounded.
        ends = np.cumsum(n_cand)
        i = 0
        while i < len(p):
            j = int(np.searchsorted(ends, ends[i] - n_cand[i] + _PAIR_CHUNK, side="right"))
            j = max(j, i + 1)
            nc = n_cand[i:j]
            pt = np.repeat(np.arange(i, j), nc)
            offs = np.arange(nc.sum()) - np.repeat(np.cumsum(nc) - nc, nc)
            t = self.tri_of_entry[np.repeat(first[i:j], nc) + offs]
            hit = self._hits(p[pt], t)
            count += np.bincount(pt[hit], minlength=len(p))
            i = j
        return count

    def _hits(self, p: np.ndarray, t: np.ndarray) -> np.ndarray:
        px, py = p[:, 0:1], p[:, 1:2]
        e = self.dx[t] * (py - self.uy[t]) - self.dy[t] * (px - self.ux[t])   # (M, 3)
        ke = self.k[t] * e
        inside = np.all((ke > 0) | ((e == 0) & self.tie[t]), axis=1)
        t_in = t[inside]
        q = p[inside]
        z = self.z0[t_in] + self.gx[t_in] * (q[:, 0] - self.x0[t_in]) + self.gy[t_in] * (q[:, 1] - self.y0[t_in])
        hit = np.zeros(len(p), dtype=bool)
        hit[np.flatnonzero(inside)] = z > q[:, 2]
        return hit


def contains(mesh: trimesh.Trimesh, points) -> np.ndarray:
    """Exact inside test for a watertight triangle mesh.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        A closed (watertight) mesh; the winding of its faces does not matter.
    points : (N, 3) array_like
        Query points, in the mesh's frame.

    Returns
    -------
    inside : (N,) bool
        True for points strictly inside the solid.  Points on the surface
        (to floating-point rounding) may be reported either way.

    Raises
    ------
    ValueError
        If the mesh is empty, has non-finite vertices or is not watertight
        (inside is undefined for an open surface), or if ``points`` is not a
        finite (N, 3) array.

    Notes
    -----
    Ray parity along one fixed generic direction with a rasterisation tie
    rule, so rays through edges and vertices are counted exactly once (see
    the module docstring).  About 0.05 s for 16k points against a 5k-face mesh,
    0.3 s for 100k (one core).

    Examples
    --------
    >>> import trimesh
    >>> box = trimesh.creation.box(extents=(1, 1, 1))
    >>> contains(box, [[0, 0, 0], [0.4, 0.4, 0.6]]).tolist()
    [True, False]
    """
    check_mesh(mesh)
    p = check_points(points)
    return inside_test(mesh)(p)


def inside_test(mesh: trimesh.Trimesh):
    """Prepare a mesh once and return ``f(points) -> (N,) bool``.

    Use it when one mesh is queried many times (rejection sampling): the
    triangle grid is built once.  Same checks and answers as :func:`contains`.

    Examples
    --------
    >>> import trimesh
    >>> inside = inside_test(trimesh.creation.box())
    >>> inside([[0.1, 0.2, 0.3]]).tolist()
    [True]
    """
    check_mesh(mesh)
    if not mesh.is_watertight:
        raise ValueError("mesh is not watertight: inside/outside is undefined for an open surface "
                         "(fill holes or use a closed mesh)")
    lo, hi = np.array(mesh.bounds, dtype=np.float64)
    grid = _Grid(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))

    def inside_fn(points) -> np.ndarray:
        p = check_points(points)
        inside = np.zeros(len(p), dtype=bool)
        cand = np.flatnonzero(np.all((p >= lo) & (p <= hi), axis=1))
        if len(cand) == 0:
            return inside
        q = p[cand] @ _R.T
        below = q[:, 2] < grid.zmax
        cand, q = cand[below], q[below]
        inside[cand] = grid.crossings(q) % 2 == 1
        return inside

    return inside_fn
