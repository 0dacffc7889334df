"""Joint surface extraction: the implicit field on a grid, coarse to fine, then marching cubes.

After test-time optimisation the joints exist only as the 0.5 level set of
the decoder's occupancy (paper 3.4). To mesh them, the field is sampled on a
regular grid and scikit-image's marching cubes turns the samples into
triangles. A dense 128^3 grid is 129^3 = 2.1 million decoder evaluations;
most of them are wasted, because the joints fill a small part of the box and
the surface a far smaller one. Two savings, both exact in the usual case:

1. **Only where joints can be** (:func:`joint_region`). The joints fill the
   gaps that erosion cut next to the parts' open boundaries, so they lie close
   to each part's ``n_local = 512`` points nearest the joint (the first ones of
   every part, as :func:`coalesce_lite.erosion.erode_points` sorts them). The
   region is every grid node within ``radius`` (default ``2 tau = 0.1``) of
   those points; nodes outside it, and the grid's outermost layer, are never
   evaluated and hold 0 (outside). On three test chairs and three test mugs
   the ground-truth joint volume lay within 0.084 of these points (99 % of it
   within 0.058-0.070, depending on the shape), so 0.1 leaves a margin. Where
   the region cuts through a predicted joint, the surface is closed by a cap
   along the region's border (stitching removes the parts of the joint mesh
   that lie inside the parts). At 128^3 the region held 8.6-14.8 % of the grid.
2. **Coarse to fine** (:func:`evaluate_field`), in the spirit of IM-NET's and
   Occupancy Networks' (MISE) extraction:

   a. evaluate every ``coarse``-th node (default 4: 33^3 nodes at 128^3);
   b. evaluate the fine nodes along every coarse edge whose two end values lie
      on different sides of the level, or one of them within ``band``
      (default 0.1) of it: a surface crosses such an edge, or may (a sheet
      that only just reaches the level between two coarse nodes); with
      ``dilation`` d > 0 also along every edge of the cells within d cells of
      those (a safety margin, default 0);
   c. follow the surface through the fine grid: every fine cell that has an
      edge whose two (known) end values straddle the level gets all 8 of its
      nodes evaluated; repeat with the newly evaluated nodes until no cell is
      added. A marching-cubes surface passes from one cell into the next only
      through a face with such an edge, so this walks every connected piece of
      the surface that step b touched, however far it reaches;
   d. every node that was never evaluated takes the side of the evaluated
      nodes next to it (connected groups of unevaluated nodes, 26-neighbours,
      vote with their 6-neighbours): 1.0 inside, 0.0 outside.

   Every cell that marching cubes meshes then has all 8 values exact, so the
   mesh is *identical* to the dense grid's. The assumption: every connected
   piece of the surface crosses at least one coarse edge found in step b. A
   piece that does not - a blob or a sheet smaller than a coarse cell (4
   voxels, 0.031 at 128^3) lying between the coarse nodes and edges, whose
   field stays farther than ``band`` from the level at the coarse nodes - is
   missed (``tests/test_extraction.py`` shows one). ``coarse=1`` is dense
   evaluation of the same grid. How many decoder evaluations it saves, and that
   it gave the same triangles as dense evaluation on the test shapes, is in
   ``benchmarks/README.md`` (``bench_extraction.py``).

:func:`extract_surface` runs marching cubes on the result (outward normals,
positive volume), :func:`network_field` wraps a :class:`JointSynthesisNet`
as a field (encode once, decode in chunks without autograd) and
:func:`extract_joint` does all of it for one shape.

The grid: ``resolution`` R cells per axis over the cube ``bounds`` (default
[-0.5, 0.5]^3, the normalised shapes' box), i.e. (R+1)^3 nodes at
``origin + index * spacing``.

>>> import numpy as np
>>> sphere = lambda p: (np.linalg.norm(p, axis=1) < 0.3).astype(np.float32)
>>> grid = evaluate_field(sphere, 64)
>>> grid.evaluated < grid.dense_equivalent // 5
True
>>> mesh = extract_surface(grid)
>>> bool(mesh.is_watertight), round(float(mesh.volume), 2)             # 4/3 pi 0.3^3 = 0.113
(True, 0.11)
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field as dataclass_field

import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree

from ._checks import check_mesh, check_positive_int

__all__ = ["JointRegion", "FieldGrid", "ExtractionStats", "joint_region", "evaluate_field",
           "extract_surface", "network_field", "extract_joint", "hausdorff_distance",
           "MAX_RESOLUTION"]

#: Largest grid accepted: (R+1)^3 float32 values are 0.5 GB at 512.
MAX_RESOLUTION = 512


# ----------------------------------------------------------------------------- checks

def _resolution(resolution) -> int:
    return check_positive_int(resolution, "resolution (grid cells per axis)", 2, MAX_RESOLUTION)


def _level(level) -> float:
    try:
        value = float(level)
    except (TypeError, ValueError):
        raise ValueError(f"level must be a number in (0, 1), got {level!r}") from None
    if not 0.0 < value < 1.0:
        raise ValueError(f"level must lie strictly between 0 and 1 (occupancies are in [0, 1]), got {level!r}")
    return value


def _band(band) -> float:
    try:
        value = float(band)
    except (TypeError, ValueError):
        raise ValueError(f"band must be a number in [0, 1), got {band!r}") from None
    if not 0.0 <= value < 1.0:
        raise ValueError(f"band must lie in [0, 1), got {band!r}")
    return value


def _bounds(bounds) -> tuple[float, float]:
    try:
        lo, hi = (float(b) for b in bounds)
    except (TypeError, ValueError):
        raise ValueError(f"bounds must be a pair (lo, hi) of numbers, got {bounds!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"bounds must be finite with lo < hi, got {bounds!r}")
    return lo, hi


# ----------------------------------------------------------------------------- where joints can be

@dataclass
class JointRegion:
    """Grid nodes where joints can be.

    Attributes
    ----------
    mask : (R+1, R+1, R+1) bool
        True at the nodes closer than ``radius`` to a near-joint point.
    origin : (3,) float64, the position of node (0, 0, 0)
    spacing : float, the distance between neighbouring nodes
    resolution : int, R (cells per axis)
    radius : float
    centers : (M, 3) float64, the near-joint points the region is built around
    """
    mask: np.ndarray
    origin: np.ndarray
    spacing: float
    resolution: int
    radius: float
    centers: np.ndarray

    @property
    def n_nodes(self) -> int:
        """Number of nodes in the region."""
        return int(self.mask.sum())


def _near_mask(tree, radius, n, origin, spacing, block=4):
    """(n, n, n) bool: grid nodes within ``radius`` of the points in ``tree``.

    Blocks of ``block^3`` nodes are classified first by the distance from
    their centre (whole block in or out when that decides it); only the nodes
    of the blocks the region's border passes through are queried one by one.
    """
    starts = np.arange(0, n, block)
    corner = np.stack(np.meshgrid(starts, starts, starts, indexing="ij"), axis=-1).reshape(-1, 3)
    size = np.minimum(corner + block, n) - corner                      # nodes per axis, (K, 3)
    centre = origin + (corner + (size - 1) / 2) * spacing
    half = 0.5 * np.linalg.norm((size - 1) * spacing, axis=1)
    dist, _ = tree.query(centre, distance_upper_bound=radius + half.max())
    mask = np.zeros((n, n, n), dtype=bool)
    for c, s in zip(corner[dist <= radius - half], size[dist <= radius - half]):
        mask[c[0]:c[0] + s[0], c[1]:c[1] + s[1], c[2]:c[2] + s[2]] = True
    partial = (dist > radius - half) & (dist <= radius + half)
    offsets = np.stack(np.meshgrid(*[np.arange(block)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    for chunk in np.array_split(np.flatnonzero(partial), max(1, int(partial.sum()) // 256)):
        idx = (corner[chunk, None, :] + offsets[None]).reshape(-1, 3)
        idx = idx[(idx < n).all(axis=1)]
        d, _ = tree.query(origin + idx * spacing, distance_upper_bound=radius)
        near = idx[np.isfinite(d)]
        mask[near[:, 0], near[:, 1], near[:, 2]] = True
    return mask


def joint_region(part_points, present, *, radius: float = 0.1, resolution: int = 128,
                 n_local: int = 512, bounds=(-0.5, 0.5)) -> JointRegion:
    """The grid nodes within ``radius`` of the present parts' near-joint points.

    Parameters
    ----------
    part_points : (P, N, 3) array_like of float
        Part point clouds sorted by distance to the joint, as
        :func:`coalesce_lite.erosion.erode_points` returns them (``.points``).
    present : (P,) array_like of bool
    radius : float, default 0.1 (2 tau)
        How far from a near-joint point a joint may reach.
    resolution : int, default 128
        Cells per axis of the grid over ``bounds``.
    n_local : int, default 512
        The first ``n_local`` points of each present part are its near-joint points.
    bounds : (lo, hi), default (-0.5, 0.5)
        The grid covers the cube [lo, hi]^3.

    Returns
    -------
    JointRegion

    Examples
    --------
    >>> pts = np.zeros((2, 600, 3), np.float32); pts[1] += 0.2
    >>> region = joint_region(pts, [True, False], resolution=32)
    >>> region.mask.shape, bool(region.mask[16, 16, 16]), bool(region.mask[0, 0, 0])
    ((33, 33, 33), True, False)
    """
    resolution = _resolution(resolution)
    lo, hi = _bounds(bounds)
    pts = np.asarray(part_points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[1] == 0:
        raise ValueError(f"part_points must have shape (P, N, 3), got {pts.shape}")
    flags = np.asarray(present)
    if flags.shape != pts.shape[:1]:
        raise ValueError(f"present must have shape ({pts.shape[0]},): one flag per part, got {flags.shape}")
    if flags.dtype != bool:
        if not np.issubdtype(flags.dtype, np.integer) or not np.isin(flags, (0, 1)).all():
            raise ValueError(f"present must be bool (or 0/1), got dtype {flags.dtype}")
        flags = flags == 1
    if not flags.any():
        raise ValueError("no part is present: a joint region needs at least one part")
    n_local = check_positive_int(n_local, "n_local", 1, pts.shape[1])
    try:
        radius = float(radius)
    except (TypeError, ValueError):
        raise ValueError(f"radius must be a positive number, got {radius!r}") from None
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a positive number, got {radius!r}")
    centers = pts[flags, :n_local].reshape(-1, 3)
    if not np.isfinite(centers).all():
        raise ValueError("part_points contains NaN or infinite values")

    spacing = (hi - lo) / resolution
    origin = np.full(3, lo)
    mask = _near_mask(cKDTree(centers), radius, resolution + 1, origin, spacing)
    return JointRegion(mask=mask, origin=origin, spacing=float(spacing), resolution=resolution,
                       radius=radius, centers=centers)


# ----------------------------------------------------------------------------- the field on a grid

@dataclass
class FieldGrid:
    """An implicit field sampled on the nodes of a regular grid.

    Attributes
    ----------
    values : (R+1, R+1, R+1) float32
        The field at every node: exact where ``evaluated_mask`` is set, 0.0
        outside ``region``, and elsewhere 1.0 or 0.0, the side of the level the
        node is known to lie on (see the module docstring).
    evaluated_mask : (R+1, R+1, R+1) bool, the nodes the field was called on
    region : (R+1, R+1, R+1) bool, the nodes that could be evaluated (the given region
        without the grid's outermost layer)
    origin : (3,) float64; spacing : float; resolution : int (R)
    level : float, the level the refinement followed
    coarse : int, the coarse step (1: dense)
    evaluated : int, field (decoder) evaluations made
    dense_equivalent : int, evaluations that dense sampling of the same region would make
    rounds : int, rounds of surface following (step c)
    seconds : float, wall time of :func:`evaluate_field`
    """
    values: np.ndarray
    evaluated_mask: np.ndarray
    region: np.ndarray
    origin: np.ndarray
    spacing: float
    resolution: int
    level: float
    coarse: int
    evaluated: int
    dense_equivalent: int
    rounds: int = 0
    seconds: float = 0.0

    @property
    def ratio(self) -> float:
        """``dense_equivalent / evaluated`` (how many times fewer evaluations than dense)."""
        return self.dense_equivalent / max(self.evaluated, 1)


class _Sampler:
    """Evaluates the field at flat node indices in batches, checking what it returns."""

    def __init__(self, field, values, known, evaluated, origin, spacing, batch):
        self.field, self.values, self.known, self.evaluated = field, values, known, evaluated
        self.origin, self.spacing, self.batch = origin, spacing, batch
        self.count = 0

    def __call__(self, flat):
        flat = flat[~self.known.flat[flat]]
        for start in range(0, len(flat), self.batch):
            part = flat[start:start + self.batch]
            idx = np.stack(np.unravel_index(part, self.values.shape), axis=1)
            points = (self.origin + idx * self.spacing).astype(np.float32)
            self.values.flat[part] = self._call(points)
            self.count += len(part)
        self.known.flat[flat] = True
        self.evaluated.flat[flat] = True
        return flat

    def _call(self, points):
        out = self.field(points)
        if hasattr(out, "detach"):                      # a torch tensor
            out = out.detach().cpu().numpy()
        try:
            out = np.asarray(out, dtype=np.float32)
        except (TypeError, ValueError):
            raise ValueError(f"the field must return numbers, got {type(out).__name__}") from None
        if out.shape != (len(points),):
            raise ValueError(f"the field returned shape {out.shape} for {len(points)} points; "
                             f"expected ({len(points)},), one occupancy per point")
        bad = int((~np.isfinite(out)).sum())
        if bad:
            raise ValueError(f"the field returned {bad} NaN or infinite values (of {len(points)})")
        return out


def _any_corner(nodes: np.ndarray) -> np.ndarray:
    """(a-1, b-1, c-1) bool: the cells of a grid of node flags (a, b, c) with a flagged corner."""
    a, b, c = (s - 1 for s in nodes.shape)
    out = np.zeros((a, b, c), dtype=bool)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                out |= nodes[dx:dx + a, dy:dy + b, dz:dz + c]
    return out


def _seed_nodes(values_coarse, level, band, index, n, dilation):
    """Flat indices of the fine nodes on the coarse edges that step b refines.

    An edge is refined when its two end values lie on different sides of the
    level or one of them lies within ``band`` of it; with ``dilation`` d > 0
    also every edge of the cells within d cells of a cell with such a corner.
    """
    nc = len(index)
    inside = values_coarse > level
    near = np.abs(values_coarse - level) < band
    cells = None
    if dilation:
        cells = (_any_corner(inside) & _any_corner(~inside)) | _any_corner(near)
        if cells.any():
            cells = ndimage.binary_dilation(cells, structure=np.ones((3, 3, 3), bool), iterations=dilation)
    edge_of = np.minimum(np.searchsorted(index, np.arange(n), side="right") - 1, nc - 2)
    seeds = []
    for axis in range(3):
        lo, hi = [slice(None)] * 3, [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, nc - 1), slice(1, nc)
        flag = (inside[tuple(lo)] != inside[tuple(hi)]) | near[tuple(lo)] | near[tuple(hi)]
        if cells is not None:                       # the 4 cells around an edge share it
            others = [a for a in range(3) if a != axis]
            for d0 in (0, 1):
                for d1 in (0, 1):
                    part = [slice(None)] * 3
                    part[others[0]] = slice(d0, d0 + nc - 1)
                    part[others[1]] = slice(d1, d1 + nc - 1)
                    flag[tuple(part)] |= cells
        pick = [np.arange(nc)] * 3
        pick[axis] = edge_of                         # every fine node along the axis -> its coarse edge
        hit = np.nonzero(flag[np.ix_(*pick)])
        coords = [hit[a] if a == axis else index[hit[a]] for a in range(3)]
        seeds.append(np.ravel_multi_index(coords, (n, n, n)))
    return np.unique(np.concatenate(seeds))


def _crossed_cells(nodes, values, known, level, n):
    """Flat indices (in the (n-1)^3 cells) of the cells around every known edge at ``nodes`` that
    straddles the level."""
    coords = np.stack(np.unravel_index(nodes, (n, n, n)), axis=1)
    side = values.flat[nodes] > level
    strides = (n * n, n, 1)
    cells = []
    for axis in range(3):
        for step in (-1, 1):
            ok = (coords[:, axis] + step >= 0) & (coords[:, axis] + step <= n - 1)
            u, cu = nodes[ok], coords[ok]
            v = u + step * strides[axis]
            cross = known.flat[v] & ((values.flat[v] > level) != side[ok])
            if not cross.any():
                continue
            low = cu[cross].copy()
            low[:, axis] += min(step, 0)                   # the edge's lower end
            others = [a for a in range(3) if a != axis]
            for d0 in (-1, 0):
                for d1 in (-1, 0):
                    c = low.copy()
                    c[:, others[0]] += d0
                    c[:, others[1]] += d1
                    inside = ((c >= 0) & (c <= n - 2)).all(axis=1)
                    cells.append(c[inside])
    if not cells:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.ravel_multi_index(np.concatenate(cells).T, (n - 1,) * 3))


def _cell_nodes(cells, n):
    """Flat node indices of the 8 corners of the cells with flat indices ``cells``."""
    ijk = np.stack(np.unravel_index(cells, (n - 1,) * 3), axis=1)
    corners = np.array([(dx, dy, dz) for dx in (0, 1) for dy in (0, 1) for dz in (0, 1)])
    nodes = (ijk[:, None, :] + corners[None]).reshape(-1, 3)
    return np.unique(np.ravel_multi_index(nodes.T, (n, n, n)))


def _fill_unknown(values, known, level):
    """Give every unknown node the side of the known nodes next to it (1.0 inside, 0.0 outside)."""
    unknown = ~known
    if not unknown.any():
        return
    labels, count = ndimage.label(unknown, structure=np.ones((3, 3, 3), bool))
    votes_in = np.zeros(count + 1)
    votes = np.zeros(count + 1)
    inside = values > level
    for axis in range(3):
        for shift in (-1, 1):
            a = [slice(None)] * 3
            b = [slice(None)] * 3
            a[axis] = slice(max(shift, 0), values.shape[axis] + min(shift, 0))      # the unknown node
            b[axis] = slice(max(-shift, 0), values.shape[axis] + min(-shift, 0))    # its neighbour
            pair = unknown[tuple(a)] & known[tuple(b)]
            lab = labels[tuple(a)][pair]
            votes += np.bincount(lab, minlength=count + 1)
            votes_in += np.bincount(lab, weights=inside[tuple(b)][pair], minlength=count + 1)
    side = np.where(votes_in * 2 > votes, 1.0, 0.0).astype(np.float32)
    values[unknown] = side[labels[unknown]]


def evaluate_field(field, resolution: int = 128, *, region=None, coarse: int = 4, dilation: int = 0,
                   band: float = 0.1, level: float = 0.5, bounds=(-0.5, 0.5), batch: int = 65536) -> FieldGrid:
    """Sample an implicit field on a grid, coarse to fine near the level set.

    Parameters
    ----------
    field : callable
        Maps (Q, 3) float32 points (a numpy array) to (Q,) occupancies (numpy
        array or torch tensor), about 1 inside and 0 outside.
    resolution : int, default 128
        Cells per axis (the grid has ``resolution + 1`` nodes per axis).
    region : JointRegion or (R+1, R+1, R+1) bool array, optional
        Evaluate only there (nodes outside hold 0.0); default: every node.
        A :class:`JointRegion` must have the same resolution and grid. The
        grid's outermost layer of nodes is never evaluated either: it holds
        0.0, so that the surface is closed and the cap where a shape meets
        the border of the box is the same as with dense evaluation.
    coarse : int, default 4
        Step of the coarse grid in fine cells (1: dense evaluation of the region).
    dilation : int, default 0
        Also refine every edge of the coarse cells within this many cells of
        one whose corners straddle the level or come within ``band`` of it (a
        safety margin for small pieces next to the surface; costs more seeds).
    band : float in [0, 1), default 0.1
        Refine a coarse edge when one of its ends lies within ``band`` of the
        level, even if both ends are on the same side (0: only edges whose
        ends straddle it).
    level : float in (0, 1), default 0.5
        The level set the refinement follows.
    bounds : (lo, hi), default (-0.5, 0.5)
        The grid covers [lo, hi]^3.
    batch : int, default 65536
        Most points passed to ``field`` per call.

    Returns
    -------
    FieldGrid

    Raises
    ------
    ValueError
        A bad resolution, level, coarse step, band, dilation, bounds or
        region, or a field that returns the wrong shape or non-finite values.

    Examples
    --------
    >>> ball = lambda p: 1 / (1 + np.exp((np.linalg.norm(p, axis=1) - 0.25) / 0.01))
    >>> dense = evaluate_field(ball, 48, coarse=1)
    >>> fast = evaluate_field(ball, 48)
    >>> dense.evaluated == 47 ** 3, fast.evaluated < dense.evaluated / 5   # 49^3 nodes less the border
    (True, True)
    """
    start = time.perf_counter()
    if not callable(field):
        raise ValueError(f"field must be a callable mapping (Q, 3) points to (Q,) values, got {type(field).__name__}")
    resolution = _resolution(resolution)
    level = _level(level)
    lo, hi = _bounds(bounds)
    coarse = check_positive_int(coarse, "coarse (the coarse step in cells)", 1, resolution)
    dilation = check_positive_int(dilation, "dilation", 0)
    band = _band(band)
    batch = check_positive_int(batch, "batch", 1)
    n = resolution + 1
    origin, spacing = np.full(3, lo), (hi - lo) / resolution

    if region is None:
        mask = np.ones((n, n, n), dtype=bool)
    elif isinstance(region, JointRegion):
        if region.resolution != resolution or not (np.allclose(region.origin, origin)
                                                   and np.isclose(region.spacing, spacing)):
            raise ValueError(f"the region was built for resolution {region.resolution} with origin "
                             f"{region.origin[0]:g} and spacing {region.spacing:g}; this grid has "
                             f"resolution {resolution}, origin {lo:g}, spacing {spacing:g}")
        mask = region.mask
    else:
        mask = np.asarray(region)
        if mask.dtype != bool or mask.shape != (n, n, n):
            raise ValueError(f"region must be a JointRegion or a bool array of shape {(n, n, n)}, "
                             f"got {mask.dtype} {mask.shape}")

    mask = mask.copy()
    for axis in range(3):                            # the grid's outer layer stays outside (closed meshes)
        border = [slice(None)] * 3
        for end in (0, -1):
            border[axis] = end
            mask[tuple(border)] = False
    values = np.zeros((n, n, n), dtype=np.float32)
    known = ~mask                                    # outside the region: known, value 0
    evaluated = np.zeros((n, n, n), dtype=bool)
    sample = _Sampler(field, values, known, evaluated, origin, spacing, batch)

    # a. the coarse grid (every node when coarse == 1)
    index = np.unique(np.r_[np.arange(0, n, coarse), n - 1])
    coarse_nodes = np.ravel_multi_index(np.meshgrid(index, index, index, indexing="ij"), (n, n, n)).ravel()
    sample(coarse_nodes)
    rounds = 0
    if coarse > 1:
        # b. fine nodes along the coarse edges the level crosses or comes near
        new = _seed_nodes(values[np.ix_(index, index, index)], level, band, index, n, dilation)
        sample(new)
        # c. follow the surface: cells with a straddling known edge get all their nodes
        visited = np.zeros((n - 1) ** 3, dtype=bool)
        while len(new):
            cells = _crossed_cells(new, values, known, level, n)
            cells = cells[~visited[cells]]
            visited[cells] = True
            new = sample(_cell_nodes(cells, n)) if len(cells) else cells
            rounds += 1
        # d. nodes never evaluated take the side of their evaluated neighbours
        _fill_unknown(values, known, level)

    return FieldGrid(values=values, evaluated_mask=evaluated, region=mask, origin=origin,
                     spacing=float(spacing), resolution=resolution, level=level, coarse=coarse,
                     evaluated=sample.count, dense_equivalent=int(mask.sum()), rounds=rounds,
                     seconds=time.perf_counter() - start)


# ----------------------------------------------------------------------------- marching cubes

def extract_surface(grid: FieldGrid, level: float | None = None, *, allow_empty: bool = False) -> trimesh.Trimesh:
    """Marching cubes (scikit-image, Lewiner) on a :class:`FieldGrid`, normals pointing outward.

    The values are padded with one layer of 0.0 (outside) first, so the mesh
    is closed even for a grid whose border nodes are inside (one that
    :func:`evaluate_field` did not make: there they are always 0.0).
    scikit-image orients the triangles of a field that is larger inside
    towards the inside; they are flipped, so that the face normals point out
    of the occupied region and a closed mesh has a positive volume.

    Parameters
    ----------
    grid : FieldGrid
    level : float in (0, 1), optional
        Default: ``grid.level`` (the only level a coarse-to-fine grid is exact for).
    allow_empty : bool, default False
        When the field never crosses the level: return an empty ``Trimesh``
        instead of raising.

    Returns
    -------
    trimesh.Trimesh
        Vertices (V, 3) float64 in the grid's coordinates, faces (F, 3) int64.

    Raises
    ------
    ValueError
        Not a FieldGrid, a level outside (0, 1), or (unless ``allow_empty``)
        no surface: the field is on one side of the level everywhere.

    Examples
    --------
    >>> grid = evaluate_field(lambda p: (np.abs(p).max(axis=1) < 0.25).astype(np.float32), 32)
    >>> box = extract_surface(grid)
    >>> bool(box.volume > 0), bool(box.is_watertight)
    (True, True)
    """
    from skimage.measure import marching_cubes

    if not isinstance(grid, FieldGrid):
        raise ValueError(f"grid must be a FieldGrid (from evaluate_field), got {type(grid).__name__}")
    level = grid.level if level is None else _level(level)
    values = np.pad(grid.values, 1, mode="constant", constant_values=0.0)
    if not (values.max() > level and values.min() < level):
        if allow_empty:
            return trimesh.Trimesh()
        raise ValueError(f"no surface: the field lies in [{grid.values.min():.3g}, {grid.values.max():.3g}] "
                         f"and never crosses the level {level:g} on this grid")
    verts, faces, _, _ = marching_cubes(values, level=level, spacing=(grid.spacing,) * 3,
                                        allow_degenerate=False)
    verts = verts.astype(np.float64) + (grid.origin - grid.spacing)
    return trimesh.Trimesh(verts, faces[:, ::-1].astype(np.int64), process=True)


# ----------------------------------------------------------------------------- the network as a field

def network_field(net, points, normals, present, *, device="cpu", chunk: int = 4096):
    """The occupancy of a joint synthesis network for one shape, as a field.

    Encodes the parts once; the returned callable decodes (Q, 3) query
    points (object frame) in chunks, without autograd.

    Parameters
    ----------
    net : coalesce_lite.nn.joint.JointSynthesisNet
    points, normals : (P, N, 3) array_like of float, one shape's part point clouds
    present : (P,) array_like of bool
    device : str or torch.device, default "cpu"
        Where the network runs (it is moved there). The parts are encoded in
        eval mode; the network's mode is restored afterwards (the decoder has
        no layer that depends on it).
    chunk : int, default 4096, queries per decoder slice

    Returns
    -------
    callable
        ``field(queries (Q, 3) float32) -> (Q,) float32`` numpy occupancies;
        its attribute ``z`` is the (1, z_dim) shape code.

    Examples
    --------
    >>> from coalesce_lite.nn.joint import JointSynthesisNet
    >>> net = JointSynthesisNet("mug", seed=0)
    >>> pts = np.random.default_rng(0).random((2, 2048, 3), dtype=np.float32) - 0.5
    >>> f = network_field(net, pts, pts, [True, True])
    >>> f(np.zeros((5, 3), np.float32)).shape
    (5,)
    """
    import torch

    chunk = check_positive_int(chunk, "chunk", 1)
    net = net.to(device)
    pts = np.asarray(points, dtype=np.float32)
    nrm = np.asarray(normals, dtype=np.float32)
    if pts.ndim != 3 or nrm.shape != pts.shape:
        raise ValueError(f"points and normals must have the same shape (P, N, 3) for one shape, "
                         f"got {pts.shape} and {nrm.shape}")
    training = net.training
    net.eval()                                      # the encoders in inference mode, then as they were
    try:
        with torch.no_grad():
            z = net.encode(torch.from_numpy(pts[None]), torch.from_numpy(nrm[None]),
                           torch.as_tensor(np.asarray(present))[None])
    finally:
        net.train(training)

    def field(queries):
        q = torch.as_tensor(np.asarray(queries, dtype=np.float32), device=net.device)
        with torch.no_grad():
            return net.decode(z, q[None], chunk=chunk)[0].cpu().numpy()

    field.z = z
    return field


@dataclass
class ExtractionStats:
    """What :func:`extract_joint` did and how long it took.

    Attributes
    ----------
    grid : FieldGrid; region : JointRegion
    evaluated : int, decoder evaluations
    dense_equivalent : int, evaluations of dense sampling of the region
    grid_nodes : int, (R+1)^3, evaluations of dense sampling of the whole grid
    seconds : dict of str to float, wall time of "region", "encode", "field", "marching_cubes"
    """
    grid: FieldGrid
    region: JointRegion
    evaluated: int
    dense_equivalent: int
    grid_nodes: int
    seconds: dict = dataclass_field(default_factory=dict)

    @property
    def ratio(self) -> float:
        """``dense_equivalent / evaluated``."""
        return self.dense_equivalent / max(self.evaluated, 1)


def extract_joint(net, points, normals, present, *, resolution: int = 128, radius: float = 0.1,
                  coarse: int = 4, dilation: int = 0, band: float = 0.1, level: float = 0.5,
                  bounds=(-0.5, 0.5), device="cpu", allow_empty: bool = False):
    """The joint mesh of one shape: region, coarse-to-fine field, marching cubes.

    Parameters
    ----------
    net : JointSynthesisNet
    points, normals : (P, N, 3) array_like of float; present : (P,) bool
        One shape's (aligned) part point clouds, sorted by distance to the
        joint (``erode_points``).
    resolution, coarse, dilation, band, level, bounds
        See :func:`evaluate_field`.
    radius : float, default 0.1, see :func:`joint_region`
    device : str or torch.device, default "cpu"
    allow_empty : bool, see :func:`extract_surface`

    Returns
    -------
    mesh : trimesh.Trimesh
    stats : ExtractionStats

    Examples
    --------
    >>> import data_gen                                             # doctest: +SKIP
    >>> from coalesce_lite.erosion import erode_points              # doctest: +SKIP
    >>> from coalesce_lite.pretrained import load_pretrained        # doctest: +SKIP
    >>> mug = data_gen.generate("mug", 4)                           # doctest: +SKIP
    >>> pp = erode_points(mug.mesh, mug.face_labels, mug.part_names)  # doctest: +SKIP
    >>> net, _ = load_pretrained("joints", "mug")                   # doctest: +SKIP
    >>> mesh, stats = extract_joint(net, pp.points, pp.normals, pp.present)  # doctest: +SKIP
    """
    seconds = {}
    t = time.perf_counter()
    region = joint_region(points, present, radius=radius, resolution=resolution,
                          n_local=getattr(net, "n_local", 512), bounds=bounds)
    seconds["region"] = time.perf_counter() - t
    t = time.perf_counter()
    field = network_field(net, points, normals, present, device=device)
    seconds["encode"] = time.perf_counter() - t
    grid = evaluate_field(field, resolution, region=region, coarse=coarse, dilation=dilation,
                          band=band, level=level, bounds=bounds)
    seconds["field"] = grid.seconds
    t = time.perf_counter()
    mesh = extract_surface(grid, allow_empty=allow_empty)
    seconds["marching_cubes"] = time.perf_counter() - t
    return mesh, ExtractionStats(grid=grid, region=region, evaluated=grid.evaluated,
                                 dense_equivalent=grid.dense_equivalent,
                                 grid_nodes=(resolution + 1) ** 3, seconds=seconds)


# ----------------------------------------------------------------------------- comparing surfaces

def _lattice_points(mesh: trimesh.Trimesh, k: int) -> np.ndarray:
    """(F * (k+1)(k+2)/2, 3): on every triangle, the points of barycentric coordinates (i, j, k-i-j) / k.

    The set depends only on the triangles, not on the order of the faces or
    of their corners, so the same surface always gives the same points.
    """
    bary = np.array([(i, j, k - i - j) for i in range(k + 1) for j in range(k + 1 - i)], dtype=np.float64) / k
    return np.einsum("mc,fcd->fmd", bary, mesh.triangles).reshape(-1, 3)


def hausdorff_distance(a: trimesh.Trimesh, b: trimesh.Trimesh, *, subdivisions: int = 4) -> float:
    """Symmetric Hausdorff distance between two triangle surfaces, estimated on point lattices.

    Each surface is represented by a barycentric lattice of points on every
    triangle (``subdivisions`` steps per edge: the corners, points along the
    edges and inside); the result is the larger of the two directed maxima
    of nearest-point distances (scipy ``cKDTree``). It is 0 for the same
    triangles in any order and over-estimates the true distance by at most
    about the longest edge divided by ``subdivisions`` (about a quarter of a
    voxel for marching-cubes meshes with the default 4).

    Parameters
    ----------
    a, b : trimesh.Trimesh, non-empty
    subdivisions : int, default 4

    Returns
    -------
    float

    Examples
    --------
    >>> box = trimesh.creation.box()
    >>> shuffled = trimesh.Trimesh(box.vertices, np.roll(box.faces[::-1], 1, axis=1))
    >>> hausdorff_distance(box, shuffled), round(hausdorff_distance(box, box.copy().apply_scale(1.1)), 3)
    (0.0, 0.087)
    """
    k = check_positive_int(subdivisions, "subdivisions", 1)
    pa, pb = (_lattice_points(check_mesh(m, name), k) for m, name in ((a, "a"), (b, "b")))
    d_ab = cKDTree(pb).query(pa)[0].max()
    d_ba = cKDTree(pa).query(pb)[0].max()
    return float(max(d_ab, d_ba))
