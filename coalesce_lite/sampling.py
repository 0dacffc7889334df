"""Joint-focused occupancy samples for the joint decoder (paper section 3.2).

The decoder only has to reconstruct the *joints*, the regions where parts
meet; the eroded parts themselves are given.  So its training points are
concentrated there.  For one shape :func:`joint_focused_samples`

1. lays a ``resolution``^3 voxel grid over the cube [-0.5, 0.5]^3 (shapes are
   normalised: bbox centred at the origin, bbox diagonal 1);
2. marks the *joint voxels*: voxels holding a surface point closer than
   ``tau`` to the segmentation boundary (the surface that erosion removes);
3. dilates them 5 times with a full 3x3x3 kernel: the *joint volume*;
4. draws ``n`` points in three groups, exactly the paper's 80/10/10 mix:

   * group 0 (80 %): inside the joint volume; half of them in joint-volume
     voxels the surface passes through, half uniform over the joint volume;
   * group 1 (10 %): outside the shape, within one voxel of its surface, and
     outside the joint volume;
   * group 2 (10 %): uniform in the cube, outside the shape and outside the
     joint volume;

5. labels every point with the exact whole-shape occupancy
   (:func:`coalesce_lite.occupancy.contains`): 1 inside, 0 outside.

It also returns the 1024 points of the eroded parts' surface nearest to the
joint, with outward normals, used by ``L_match`` and test-time optimisation.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.ndimage import label as _label_components
from scipy.ndimage import maximum_filter1d
from scipy.spatial import cKDTree

from ._checks import check_labels, check_mesh, check_seed, check_tau
from .occupancy import inside_test
from .settings import N_MATCH   # |N(J)|, the match points of L_match (paper: 1024)
from .surface import boundary_distance, sample_surface, segmentation_boundary
from .topology import MeshTopology, weld_vertices

__all__ = ["JointSamples", "joint_focused_samples", "group_sizes", "DILATION_STEPS", "N_MATCH",
           "BALANCE_MODES"]

VERSION = "1.0"         # bump when the samples change (it goes into dataset configuration hashes)

DILATION_STEPS = 5      # paper: "5 steps of volumetric inflation"
_N_SURFACE = 65536      # random surface samples for groups 0/1 and the match points
_MAX_ROUNDS = 50        # rejection-sampling rounds before giving up
_STRADDLE_STOP = 8.0    # straddling triangles this many lattice spacings across get a lattice
_JITTER_MARGIN = 1e-4   # fraction of a voxel kept clear of voxel faces
BALANCE_MODES = ("none", "joints")   # how the joint-volume budget is split (see joint_focused_samples)
_MIN_JOINT_FRACTION = 0.02   # seed components below this fraction of the largest are fragments


@dataclass
class JointSamples:
    """Occupancy samples focused on the joints of one shape.

    Attributes
    ----------
    points : (n, 3) float32
        Sample positions, in random order (any prefix keeps the mix in
        expectation).
    occupancy : (n,) uint8
        1 inside the whole shape, 0 outside.
    group : (n,) int8
        0 inside the joint volume, 1 outside the shape near its surface,
        2 random outside the shape; groups 1 and 2 avoid the joint volume.
    match_points : (1024, 3) float32
        Surface points of the eroded parts (boundary distance >= tau), the
        ones nearest to the joint, sorted by that distance.
    match_normals : (1024, 3) float32
        Outward unit normals at ``match_points``.
    match_distance : (1024,) float32
        Their distance to the segmentation boundary (ascending, >= tau).
    match_labels : (1024,) int64
        The part label of each match point (an index into ``part_names``).
    joint_voxels : (K, 3) int16
        Voxel indices (i, j, k along x, y, z) of the dilated joint volume.
    seed_voxels : (K0, 3) int16
        The joint voxels before dilation.
    resolution : int
    voxel_size : float
        ``1 / resolution``; voxel ``(i, j, k)`` spans ``-0.5 + [i, i+1) * voxel_size``
        along x, and so on.
    tau : float
    balance : str
        ``"none"`` or ``"joints"`` (see :func:`joint_focused_samples`).
    sample_joint : (n,) int16 or None
        With ``balance="joints"``: the joint each point was drawn for (an
        index into ``joint_pairs``), -1 for groups 1 and 2; ``None`` otherwise.
    match_joint : (1024,) int16 or None
        With ``balance="joints"``: the joint each match point was chosen for
        (it is among the eroded samples nearest to that joint's cut);
        ``None`` otherwise.
    seed_joint : (K0,) int16 or None
        With ``balance="joints"``: the joint of each seed voxel.
    joint_pairs : (J, 2) int64 or None
        With ``balance="joints"``: the two part labels (low, high) that meet
        at each joint.
    """

    points: np.ndarray
    occupancy: np.ndarray
    group: np.ndarray
    match_points: np.ndarray
    match_normals: np.ndarray
    match_distance: np.ndarray
    match_labels: np.ndarray
    joint_voxels: np.ndarray
    seed_voxels: np.ndarray
    resolution: int
    voxel_size: float
    tau: float
    balance: str = "none"
    sample_joint: Optional[np.ndarray] = None
    match_joint: Optional[np.ndarray] = None
    seed_joint: Optional[np.ndarray] = None
    joint_pairs: Optional[np.ndarray] = None

    @property
    def n_joints(self) -> Optional[int]:
        """Number of separate joints (``None`` unless ``balance="joints"``)."""
        return None if self.joint_pairs is None else len(self.joint_pairs)

    def __len__(self) -> int:
        return len(self.points)

    def voxel_index(self, points) -> np.ndarray:
        """(N, 3) int64 voxel indices of ``points`` (may fall outside the grid)."""
        return _voxel_index(np.asarray(points, dtype=np.float64), self.resolution)

    def in_joint_volume(self, points) -> np.ndarray:
        """(N,) bool: whether each point lies in a voxel of the joint volume."""
        return _member(self.voxel_index(points), self.joint_voxels, self.resolution)

    def group_counts(self) -> tuple:
        """Number of points in groups 0, 1, 2."""
        return tuple(int(c) for c in np.bincount(self.group, minlength=3))


def group_sizes(n: int) -> tuple:
    """Split ``n`` into the paper's 80/10/10 mix.

    ``n0 = round(0.8 n)``, ``n1 = round(0.1 n)``, ``n2 = n - n0 - n1``; for
    ``n = 16384`` that is 13107 / 1638 / 1639.

    >>> group_sizes(16384)
    (13107, 1638, 1639)
    """
    n0 = int(round(0.8 * n))
    n1 = int(round(0.1 * n))
    return n0, n1, n - n0 - n1


# ----------------------------------------------------------------- voxels
def _voxel_index(points: np.ndarray, resolution: int) -> np.ndarray:
    return np.floor((points + 0.5) * resolution).astype(np.int64)


def _keys(idx: np.ndarray, resolution: int) -> np.ndarray:
    idx = np.asarray(idx, dtype=np.int64)
    return (idx[:, 0] * resolution + idx[:, 1]) * resolution + idx[:, 2]


def _member(idx: np.ndarray, voxels: np.ndarray, resolution: int) -> np.ndarray:
    """Whether each voxel index in ``idx`` (N, 3) is one of ``voxels`` (K, 3)."""
    return _Volume.from_voxels(voxels, resolution).contains(idx)


class _Volume:
    """A set of voxels stored as a dense mask over its bounding box."""

    def __init__(self, lo: np.ndarray, mask: np.ndarray):
        self.lo, self.mask = lo, mask

    @classmethod
    def from_voxels(cls, voxels: np.ndarray, resolution: int) -> "_Volume":
        voxels = np.asarray(voxels, dtype=np.int64).reshape(-1, 3)
        if len(voxels) == 0:
            return cls(np.zeros(3, np.int64), np.zeros((0, 0, 0), bool))
        lo = voxels.min(axis=0)
        mask = np.zeros(voxels.max(axis=0) - lo + 1, dtype=bool)
        mask[tuple((voxels - lo).T)] = True
        return cls(lo, mask)

    def contains(self, idx: np.ndarray) -> np.ndarray:
        local = np.asarray(idx, dtype=np.int64) - self.lo
        ok = np.all((local >= 0) & (local < self.mask.shape), axis=1)
        out = np.zeros(len(local), dtype=bool)
        out[ok] = self.mask[tuple(local[ok].T)]
        return out

    def voxels(self) -> np.ndarray:
        return np.argwhere(self.mask) + self.lo


def _float32(points: np.ndarray) -> np.ndarray:
    """Round to float32 (the stored precision) so labels are computed for the stored points."""
    return points.astype(np.float32).astype(np.float64)


def _jitter(idx: np.ndarray, resolution: int, rng) -> np.ndarray:
    """A uniform random point inside each voxel of ``idx`` (N, 3).

    Kept 1e-4 voxel away from the voxel's faces, so rounding to float32 never
    moves a point into a neighbouring voxel.
    """
    u = _JITTER_MARGIN + (1 - 2 * _JITTER_MARGIN) * rng.random((len(idx), 3))
    return _float32((idx + u) / resolution - 0.5)


def _dilate(seed_idx: np.ndarray, resolution: int, steps: int) -> _Volume:
    """Dilate voxels ``steps`` times with a full 3x3x3 kernel, on a cropped grid.

    ``steps`` dilations by the 3x3x3 cube equal one dilation by a
    (2 steps + 1)^3 cube, which is separable: a running maximum along each
    axis (three fast 1-D filters instead of ``steps`` 3-D ones).
    """
    lo = np.maximum(seed_idx.min(axis=0) - steps, 0)
    hi = np.minimum(seed_idx.max(axis=0) + steps + 1, resolution)
    grid = np.zeros(hi - lo, dtype=np.uint8)
    grid[tuple((seed_idx - lo).T)] = 1
    for axis in range(3):
        grid = maximum_filter1d(grid, size=2 * steps + 1, axis=axis, mode="constant")
    return _Volume(lo, grid.astype(bool))


# ------------------------------------------------------ surface coverage
def _bisect(tri: np.ndarray) -> np.ndarray:
    """Split each triangle (T, 3, 3) at the midpoint of its longest edge -> (2T, 3, 3).

    Longest-edge bisection never makes shapes worse: triangles shrink along
    their longest side first, so the slivers of mesh booleans get shorter.
    """
    edge = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)       # edge k joins corners k, k+1
    roll = (edge.argmax(axis=1)[:, None] + np.arange(3)) % 3
    t = np.take_along_axis(tri, roll[:, :, None], axis=1)       # longest edge is now 0-1
    mid = 0.5 * (t[:, 0] + t[:, 1])
    return np.concatenate([np.stack([t[:, 0], mid, t[:, 2]], axis=1),
                           np.stack([mid, t[:, 1], t[:, 2]], axis=1)])


def _centre_radius(tri: np.ndarray):
    centre = tri.mean(axis=1)
    return centre, np.linalg.norm(tri - centre[:, None], axis=2).max(axis=1)


def _lattice(tri: np.ndarray, spacing: float, with_owner: bool = False):
    """Points covering triangles (T, 3, 3), neighbours at most ``spacing`` apart.

    Each triangle ``(a, b, c)`` is parametrised from the corner ``b`` between
    its longest and shortest edges, ``b + u (a - b) + v (c - b)``, with steps
    of at most ``spacing / sqrt(2)`` along both edges (plus points along the
    third edge ``a-c``), so thin slivers get few points and every point of a
    triangle lies within about half a ``spacing`` of a lattice point.

    Returns the points (M, 3) and, with ``with_owner``, the triangle of each.
    """
    if len(tri) == 0:
        return (np.zeros((0, 3)), np.zeros(0, np.int64)) if with_owner else np.zeros((0, 3))
    edge = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)       # edge k joins corners k, k+1
    longest, shortest = edge.argmax(axis=1), edge.argmin(axis=1)
    # the corner shared by the longest and shortest edge (k and k+1 share corner k+1)
    pivot = np.where((longest + 1) % 3 == shortest, (longest + 1) % 3, (shortest + 1) % 3)
    rows = np.arange(len(tri))
    b = tri[rows, pivot]
    a = tri[rows, (pivot + 2) % 3]
    c = tri[rows, (pivot + 1) % 3]
    step = spacing / np.sqrt(2.0)
    m1 = np.maximum(np.ceil(np.linalg.norm(a - b, axis=1) / step).astype(np.int64), 1)
    m2 = np.maximum(np.ceil(np.linalg.norm(c - b, axis=1) / step).astype(np.int64), 1)
    count = (m1 + 1) * (m2 + 1)
    owner = np.repeat(rows, count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    i, j = local // (m2[owner] + 1), local % (m2[owner] + 1)
    # keep the grid points inside the triangle (i / m1 + j / m2 <= 1, in integers),
    # plus the points of the hypotenuse's own lattice so the edge is covered too
    ok = i * m2[owner] + j * m1[owner] <= m1[owner] * m2[owner]
    u, v = i[ok] / m1[owner[ok]], j[ok] / m2[owner[ok]]
    o = owner[ok]
    pts = b[o] + u[:, None] * (a - b)[o] + v[:, None] * (c - b)[o]
    mh = np.maximum(np.ceil(np.linalg.norm(a - c, axis=1) / step).astype(np.int64), 1)
    owner_h = np.repeat(rows, mh + 1)
    t = (np.arange(len(owner_h)) - np.repeat(np.cumsum(mh + 1) - (mh + 1), mh + 1)) / mh[owner_h]
    edge_pts = a[owner_h] + t[:, None] * (c - a)[owner_h]
    pts = np.concatenate([pts, edge_pts])
    return (pts, np.concatenate([o, owner_h])) if with_owner else pts


class _Boundary:
    """Fast bounds on the distance to the segmentation boundary.

    Points are placed along every boundary segment at most ``step`` apart; a
    KD-tree gives the distance ``u`` to the nearest of them, and the exact
    distance ``d`` satisfies ``u - step / 2 <= d <= u``.  Two such trees are
    kept: a coarse one (cheap queries) and a fine one (8 times denser, tight
    bounds) asked only where the coarse bounds do not settle the comparison
    with ``tau``.  The exact :func:`coalesce_lite.surface.boundary_distance` is
    called only where even the fine bounds leave it open.
    """

    def __init__(self, segments: np.ndarray, tau: float, step: float):
        self.segments, self.tau = segments, tau
        self.trees = [self._tree(step), self._tree(step / 8)]
        self.slack = [0.5 * step, 0.5 * step / 8]

    def _tree(self, step: float) -> cKDTree:
        a, b = self.segments[:, 0], self.segments[:, 1]
        count = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(np.int64), 1) + 1
        seg = np.repeat(np.arange(len(a)), count)
        t = (np.arange(len(seg)) - np.repeat(np.cumsum(count) - count, count)) / (count[seg] - 1)
        return cKDTree(a[seg] + t[:, None] * (b - a)[seg])

    def bounds(self, points: np.ndarray, radius=0.0):
        """Lower and upper bounds (N,) on the distance of ``points``.

        They are tight (fine tree) wherever ``[lower - radius, upper + radius]``
        from the coarse tree contains ``tau``; ``radius`` (scalar or (N,)) is
        how far the caller will extend them (a triangle's size).
        """
        upper = self.trees[0].query(points)[0]
        lower = upper - self.slack[0]
        unsure = np.flatnonzero((upper + radius >= self.tau) & (lower - radius < self.tau))
        if len(unsure):
            fine = self.trees[1].query(points[unsure])[0]
            upper[unsure] = np.minimum(upper[unsure], fine)
            lower[unsure] = np.maximum(lower[unsure], fine - self.slack[1])
        return lower, upper

    def within(self, points: np.ndarray) -> np.ndarray:
        """Exact ``distance(points) < tau`` as (N,) bool."""
        lower, upper = self.bounds(points)
        out = upper < self.tau
        unsure = ~out & (lower < self.tau)
        if unsure.any():
            out[unsure] = boundary_distance(points[unsure], self.segments) < self.tau
        return out


def _joint_surface_points(tri: np.ndarray, boundary: _Boundary, tau: float,
                          spacing: float) -> np.ndarray:
    """Points covering the surface within ``tau`` of the boundary, < ``spacing`` apart.

    Distance to the boundary is 1-Lipschitz, so a triangle whose centroid has
    distance in ``[lo, hi]`` and whose corners are within ``r`` of the centroid
    lies entirely within ``tau`` when ``hi + r < tau`` (covered by a lattice),
    entirely beyond it when ``lo - r >= tau`` (dropped); otherwise it straddles
    ``tau`` and is bisected again.  Straddlers a few spacings across are
    covered by a lattice whose points are tested one by one.
    """
    keep = []
    while len(tri):
        centre, radius = _centre_radius(tri)
        lo, hi = boundary.bounds(centre, radius)
        inside = hi + radius < tau
        keep.append(_lattice(tri[inside], spacing))
        cross = ~inside & (lo - radius < tau)
        done = np.flatnonzero(cross & (radius < _STRADDLE_STOP * spacing))
        pts, owner = _lattice(tri[done], spacing, with_owner=True)
        # a lattice point's distance is within |p - centroid| of its triangle's
        gap = np.linalg.norm(pts - centre[done][owner], axis=1)
        near = hi[done][owner] + gap < tau
        unsure = ~near & (lo[done][owner] - gap < tau)
        near[unsure] = boundary.within(pts[unsure])
        keep.append(pts[near])
        cross[done] = False
        tri = _bisect(tri[cross])
    return np.concatenate(keep)


def _match_points(surf, boundary: _Boundary, tau: float):
    """Indices and exact distances of the ``N_MATCH`` eroded samples nearest the boundary.

    KD-tree bounds pick the candidates; :func:`boundary_distance` ranks them.
    """
    lower, upper = boundary.bounds(surf.points)
    sure = lower >= tau                         # surely eroded
    if sure.sum() >= N_MATCH:
        limit = np.partition(upper[sure], N_MATCH - 1)[N_MATCH - 1]
    else:
        limit = np.inf
    # an eroded sample with exact distance <= limit has lower <= limit
    cand = np.flatnonzero((upper >= tau) & (lower <= limit))
    dist = boundary_distance(surf.points[cand], boundary.segments)
    ok = dist >= tau
    if ok.sum() < N_MATCH:
        raise ValueError(f"only {int(ok.sum())} of {len(surf.points)} surface samples survive erosion "
                         f"with tau={tau}; need {N_MATCH}: use a smaller tau")
    cand, dist = cand[ok], dist[ok]
    order = np.lexsort((cand, dist))[:N_MATCH]  # ties broken by sample index: deterministic
    return cand[order], dist[order]


# ------------------------------------------------------------- joints
def _boundary_pairs(mesh, labels: np.ndarray):
    """:func:`segmentation_boundary` plus the label pair ``(lo, hi)`` of every segment.

    Same edges in the same order as :func:`segmentation_boundary`; an edge
    where three or more labels meet gets its smallest and largest label.
    """
    verts, faces, _ = weld_vertices(mesh.vertices, mesh.faces)
    topo = MeshTopology.of(verts, faces)       # as segmentation_boundary: welded, every face kept
    lo, hi = topo.edge_value_range(labels)
    chosen = lo != hi
    return verts[topo.edges[chosen]].reshape(-1, 2, 3), np.stack([lo[chosen], hi[chosen]], axis=1)


def _voxel_centres(idx: np.ndarray, resolution: int) -> np.ndarray:
    return (np.asarray(idx, dtype=np.float64) + 0.5) / resolution - 0.5


def _link_close(comp: np.ndarray, n_comp: int, centres: np.ndarray, link: float) -> np.ndarray:
    """Merge components (ids ``comp``) whose voxel centres come closer than ``link``.

    Returns new ids ``0..m-1``, numbered in order of each group's lowest old id.
    """
    parent = np.arange(n_comp)

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    trees = [cKDTree(centres[comp == i]) for i in range(n_comp)]
    for i in range(n_comp):
        for j in range(i + 1, n_comp):
            ri, rj = root(i), root(j)
            if ri != rj and np.isfinite(trees[i].query(centres[comp == j], distance_upper_bound=link)[0]).any():
                parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([root(i) for i in range(n_comp)])
    return np.unique(roots, return_inverse=True)[1].reshape(-1)[comp]


def _split_joints(seed_vox: np.ndarray, segments: np.ndarray, pairs: np.ndarray,
                  resolution: int, n_labels: int, link: float):
    """Split the joint (seed) voxels into separate joints.

    Each seed voxel takes the label pair of the boundary segment nearest to
    its centre; the voxels of one label pair are then split into connected
    components (26-neighbourhood), and components of one pair whose voxel
    centres come closer than ``link`` (tau) are one joint (the cuts on the
    outer and inner wall of a mug, where a handle end pierces it).
    Components with fewer than
    ``_MIN_JOINT_FRACTION`` (2 %) of the largest component's voxels are
    fragments: they join the joint holding most of their nearest other seed
    voxels.  Joints are numbered by label pair, then in raster order of the
    components (deterministic).

    Each boundary segment then belongs to the joint of the nearest seed
    voxel of its own label pair (of any pair if its pair has none).

    Returns ``seed_joint`` (K0,) int64, ``joint_pairs`` (J, 2) int64 and the
    boundary as points at most half a voxel apart, ``chain`` (M, 3), with
    the joint of each, ``chain_joint`` (M,) int64.
    """
    h = 1.0 / resolution
    a, b = segments[:, 0], segments[:, 1]
    count = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / (0.5 * h)).astype(np.int64), 1) + 1
    seg = np.repeat(np.arange(len(a)), count)
    t = (np.arange(len(seg)) - np.repeat(np.cumsum(count) - count, count)) / (count[seg] - 1)
    chain = a[seg] + t[:, None] * (b - a)[seg]
    centres = _voxel_centres(seed_vox, resolution)
    _, nearest = cKDTree(chain).query(centres)
    pair = pairs[seg[nearest]]
    code = pair[:, 0] * n_labels + pair[:, 1]
    seed_joint = np.full(len(seed_vox), -1, dtype=np.int64)
    joint_pairs = []
    for c in np.unique(code):
        sel = np.flatnonzero(code == c)
        vox = seed_vox[sel].astype(np.int64)
        lo = vox.min(axis=0)
        grid = np.zeros(vox.max(axis=0) - lo + 1, dtype=bool)
        grid[tuple((vox - lo).T)] = True
        comp, n_comp = _label_components(grid, structure=np.ones((3, 3, 3), dtype=bool))
        comp = comp[tuple((vox - lo).T)] - 1
        comp = _link_close(comp, n_comp, centres[sel], link)
        seed_joint[sel] = len(joint_pairs) + comp
        joint_pairs.extend([divmod(int(c), n_labels)] * (int(comp.max()) + 1))
    joint_pairs = np.asarray(joint_pairs, dtype=np.int64).reshape(-1, 2)
    # fragments (a few voxels where a third label's edge is nearest, near a
    # corner where parts meet) join the joint their voxels lie nearest to
    size = np.bincount(seed_joint, minlength=len(joint_pairs))
    small = size < _MIN_JOINT_FRACTION * size.max()
    if small.any() and not small.all():
        big = ~small[seed_joint]
        frag = np.flatnonzero(~big)
        _, near = cKDTree(seed_vox[big]).query(seed_vox[frag])
        target = seed_joint[big][near]
        for j in np.flatnonzero(small):
            votes = np.bincount(target[seed_joint[frag] == j], minlength=len(joint_pairs))
            seed_joint[frag[seed_joint[frag] == j]] = int(votes.argmax())    # ties: lowest id
        keep = np.flatnonzero(~small)
        renumber = np.full(len(joint_pairs), -1, dtype=np.int64)
        renumber[keep] = np.arange(len(keep))
        seed_joint, joint_pairs = renumber[seed_joint], joint_pairs[keep]
    seg_code = pairs[:, 0] * n_labels + pairs[:, 1]
    mid = 0.5 * (a + b)
    seg_joint = np.empty(len(segments), dtype=np.int64)
    for c in np.unique(seg_code):
        sel = np.flatnonzero(seg_code == c)
        own = np.flatnonzero(code == c)
        if len(own) == 0:
            own = np.arange(len(seed_vox))
        _, near = cKDTree(centres[own]).query(mid[sel])
        seg_joint[sel] = seed_joint[own[near]]
    return seed_joint, joint_pairs, chain, seg_joint[seg]


def _equal_shares(total: int, parts: int) -> np.ndarray:
    """``total`` split into ``parts`` integers differing by at most one (larger ones first)."""
    share = np.full(parts, total // parts, dtype=np.int64)
    share[: total % parts] += 1
    return share


def _match_points_balanced(surf, boundary: _Boundary, tau: float, chain: np.ndarray,
                           chain_joint: np.ndarray, n_joints: int):
    """Like :func:`_match_points`, but ``N_MATCH / J`` points for each joint.

    Joint ``j`` takes the eroded samples (exact boundary distance >= tau) nearest
    to *its own* part of the boundary (``chain`` points of joint ``j``; half a
    voxel apart, so the ranking is within a quarter voxel of exact), among
    those no earlier joint took.  Returns indices, exact distances to the
    whole boundary and joints, sorted by that distance (ties by index).
    """
    pts = surf.points
    lower, upper = boundary.bounds(pts)
    eroded = lower >= tau
    unsure = np.flatnonzero(~eroded & (upper >= tau))
    eroded[unsure] = boundary_distance(pts[unsure], boundary.segments) >= tau
    if eroded.sum() < N_MATCH:
        raise ValueError(f"only {int(eroded.sum())} of {len(pts)} surface samples survive erosion "
                         f"with tau={tau}; need {N_MATCH}: use a smaller tau")
    free = eroded.copy()
    share = _equal_shares(N_MATCH, n_joints)
    picks, owners = [], []
    for j in range(n_joints):
        own = chain[chain_joint == j]
        if len(own) == 0:             # a joint whose boundary went to others: rank by the seed voxels
            own = chain
        tree, lo, hi = cKDTree(own), own.min(axis=0), own.max(axis=0)
        radius = tau + 0.02
        while True:
            cand = np.flatnonzero(free)
            cand = cand[np.all((pts[cand] >= lo - radius) & (pts[cand] <= hi + radius), axis=1)]
            dist = tree.query(pts[cand], distance_upper_bound=radius)[0]
            ok = np.isfinite(dist)
            if ok.sum() >= share[j] or radius > 2.0:      # 2 > the cube's diagonal: all of them
                break
            radius *= 2
        cand, dist = cand[ok], dist[ok]
        take = cand[np.lexsort((cand, dist))[: share[j]]]
        free[take] = False
        picks.append(take)
        owners.append(np.full(len(take), j))
    pick, owner = np.concatenate(picks), np.concatenate(owners)
    dist = boundary_distance(pts[pick], boundary.segments)
    order = np.lexsort((pick, dist))
    return pick[order], dist[order], owner[order]


# ------------------------------------------------------------- checks
def _check_count(value, name: str, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def _fill(draw, count: int, what: str) -> np.ndarray:
    """Call ``draw()`` (returns (M, 3) accepted points) until ``count`` are collected."""
    got, total = [], 0
    for _ in range(_MAX_ROUNDS):
        pts = draw()
        got.append(pts)
        total += len(pts)
        if total >= count:
            return np.concatenate(got)[:count]
    raise ValueError(f"could not draw {count} {what} points in {_MAX_ROUNDS} rounds "
                     f"(got {total}): the joint volume may cover the whole shape; "
                     "try a smaller tau or a larger resolution")


# ------------------------------------------------------------- main
def joint_focused_samples(mesh, face_labels, part_names, *, n: int = 16384, resolution: int = 256,
                          tau: float = 0.05, seed: int = 0, balance: str = "none") -> JointSamples:
    """Occupancy samples concentrated around the joints of a part-labelled shape.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Watertight, normalised (inside the cube [-0.5, 0.5]^3, as from
        ``data_gen.generate``).
    face_labels : (F,) int array_like
        Part label per face, indexing ``part_names``.
    part_names : sequence of str
    n : int
        Number of samples (at least 10); split by :func:`group_sizes`.
    resolution : int
        Voxels per side of the cube (8 to 1024); the paper uses 256.
    tau : float
        Joint radius as a fraction of the bbox diagonal (0.05 for chairs and mugs).
    seed : int
    balance : {"none", "joints"}, default "none"
        How group 0 (the joint-volume samples) is spread.  ``"none"``: over
        the whole joint volume, so big joints get most samples (the paper's
        scheme; bit for bit the samples of sampling version 1.0).
        ``"joints"``: the joint volume is split into separate joints and each
        gets an equal share of group 0 (``round(0.8 n) / J``, half near the
        surface, half uniform in that joint's volume), and an equal share of
        the 1024 match points.  The 80/10/10 mix is unchanged; the extra
        arrays ``sample_joint``, ``match_joint``, ``seed_joint`` and
        ``joint_pairs`` are filled in.

    Returns
    -------
    JointSamples

    Raises
    ------
    ValueError
        Bad arguments, a mesh that is not watertight or does not fit in the
        cube, or a shape with a single part (it has no joint).

    Notes
    -----
    * Joint voxels are the voxels of lattice points covering the joint band of
      the surface, half a voxel apart, whose exact boundary distance is below
      ``tau``.  A voxel that the band only grazes (within a tenth of a voxel of
      one of its faces, or of the ``tau`` contour) can be missed: measured for
      0.16 % of joint surface samples; the 5-step dilation makes it immaterial.
    * "Surface voxels" for groups 0 and 1 are the voxels of random
      area-weighted surface samples, so a voxel is chosen with probability
      proportional to the surface area in it (the authors pick surface voxels
      uniformly; the two differ only for voxels the surface grazes).
    * Points are jittered uniformly inside their voxel.  Group 1 and 2 keep
      only points outside the shape and outside the joint volume (rejection).
    * A *joint* (``balance="joints"``): each seed voxel takes the label
      pair of the segmentation-boundary edge nearest to its centre (e.g.
      seat/leg, seat/back, back/arm); the seed voxels of one pair are split
      into connected components (26-neighbourhood); components of one pair
      closer than ``tau`` to each other are one joint (the cuts on the
      outer and inner wall of a mug where a handle end goes through it: 0.02
      to 0.044 apart in 14 mugs, while separate handle ends were at least
      0.051 apart and the leg tops of 20 chairs at least 0.07).  So the four leg tops
      of a chair are four joints (the seat/leg voxels of different legs do
      not touch) and are kept apart from the back's joints even where the
      dilated volumes merge (the rear legs next to a slab back).
      Components with fewer than 2 % of the largest component's seed voxels
      (a few voxels near a corner where three parts meet) are merged into
      the joint nearest to them.  A joint's
      volume is the 5-step dilation of its own seed voxels; volumes of
      neighbouring joints may overlap, and a point in an overlap belongs to
      the joint it was drawn for.  Every boundary edge belongs to the joint
      of the nearest seed voxel of its label pair; joint ``j`` gets the
      ``1024 / J`` eroded samples nearest to its own edges (among those no
      joint before it took), so a small joint next to a big one still gets
      its share.
    * Deterministic for a given ``seed``.  About 0.5 s of one CPU core per
      chair or mug at ``resolution=256`` (1.1 s for the slowest of 24 seen).
      ``balance="joints"`` costs about 0.1 s more (20 held-out classic chairs:
      mean 0.68 s against 0.58 s, on a loaded machine).

    Examples
    --------
    >>> import data_gen
    >>> shape = data_gen.generate("mug", seed=0)
    >>> s = joint_focused_samples(shape.mesh, shape.face_labels, shape.part_names, n=2000,
    ...                           resolution=64)
    >>> s.group_counts(), s.match_points.shape
    ((1600, 200, 200), (1024, 3))
    """
    mesh = check_mesh(mesh)
    labels = check_labels(face_labels, len(mesh.faces), part_names)
    tau = check_tau(tau)
    seed = check_seed(seed)
    if not isinstance(balance, str) or balance not in BALANCE_MODES:
        raise ValueError(f"balance must be one of {list(BALANCE_MODES)}, got {balance!r}")
    n = _check_count(n, "n", 10)
    resolution = _check_count(resolution, "resolution", 8)
    if resolution > 1024:
        raise ValueError(f"resolution must be at most 1024, got {resolution}")
    lo, hi = mesh.bounds
    if np.any(lo < -0.5) or np.any(hi > 0.5):
        raise ValueError(f"mesh does not fit in the cube [-0.5, 0.5]^3 (bounds {np.round(lo, 3).tolist()} "
                         f"to {np.round(hi, 3).tolist()}): normalise it first (centre the bounding box "
                         "at the origin and scale its diagonal to 1)")
    present = np.unique(labels)
    if len(present) < 2:
        raise ValueError(f"the shape has a single part ({part_names[present[0]]!r}): "
                         "there is no joint to sample around")
    inside = inside_test(mesh)          # raises for a non-watertight mesh
    segments = segmentation_boundary(mesh, labels)
    if len(segments) == 0:
        raise ValueError("the parts never touch (no mesh edge joins two labels): there is no joint")
    rng = np.random.default_rng(seed)
    h = 1.0 / resolution

    # 1-3. joint voxels and the dilated joint volume
    tri = np.asarray(mesh.vertices, dtype=np.float64)[mesh.faces]
    boundary = _Boundary(segments, tau, step=h)
    band = _joint_surface_points(tri, boundary, tau, spacing=0.5 * h)
    if len(band) == 0:
        raise ValueError("no surface point lies within tau of the segmentation boundary")
    key = np.unique(_keys(np.clip(_voxel_index(band, resolution), 0, resolution - 1), resolution))
    seed_vox = np.stack(np.unravel_index(key, (resolution,) * 3), axis=1)
    volume = _dilate(seed_vox, resolution, DILATION_STEPS)
    joint_vox = volume.voxels()
    balanced = balance == "joints"
    if balanced:
        segments_b, pairs = _boundary_pairs(mesh, labels)
        seed_joint, joint_pairs, chain, chain_joint = _split_joints(
            seed_vox, segments_b, pairs, resolution, len(part_names), link=tau)
        n_joints = len(joint_pairs)

    # Random surface samples: their voxels are the "surface voxels"; the
    # eroded ones nearest the boundary become the match points.
    surf = sample_surface(mesh, labels, n=_N_SURFACE, seed=int(rng.integers(2**31)))
    surf_vox = np.clip(_voxel_index(surf.points, resolution), 0, resolution - 1)
    surf_in_jv = volume.contains(surf_vox)

    # 4. the three groups
    n0, n1, n2 = group_sizes(n)
    if not balanced:
        n0a = n0 // 2
        near = surf_vox[surf_in_jv] if surf_in_jv.any() else seed_vox    # seed voxels hold surface too
        g0a = _jitter(near[rng.integers(len(near), size=n0a)], resolution, rng)
        g0b = _jitter(joint_vox[rng.integers(len(joint_vox), size=n0 - n0a)], resolution, rng)
        g0 = [g0a, g0b]
    else:
        share = _equal_shares(n0, n_joints)
        g0 = []
        for j in range(n_joints):
            own_seeds = seed_vox[seed_joint == j]
            own = _dilate(own_seeds, resolution, DILATION_STEPS)       # inside the joint volume
            own_vox = own.voxels()
            in_own = own.contains(surf_vox)
            near = surf_vox[in_own] if in_own.any() else own_seeds
            a = int(share[j]) // 2
            g0.append(_jitter(near[rng.integers(len(near), size=a)], resolution, rng))
            g0.append(_jitter(own_vox[rng.integers(len(own_vox), size=int(share[j]) - a)],
                              resolution, rng))

    far = surf_vox[~surf_in_jv]
    if len(far) == 0:
        raise ValueError("the joint volume covers the whole surface: no room for group 1; "
                         "try a smaller tau or a larger resolution")

    def draw_near_surface():
        p = _jitter(far[rng.integers(len(far), size=2 * n1)], resolution, rng)
        return p[~inside(p)]

    def draw_random():
        p = _float32(rng.random((2 * n2, 3)) - 0.5)
        p = p[~volume.contains(_voxel_index(p, resolution))]
        return p[~inside(p)]

    g1 = _fill(draw_near_surface, n1, "near-surface")
    g2 = _fill(draw_random, n2, "random outside")

    points = np.concatenate(g0 + [g1, g2])
    group = np.repeat(np.array([0, 1, 2], dtype=np.int8), [n0, n1, n2])
    occupancy = np.zeros(n, dtype=np.uint8)
    occupancy[:n0] = inside(points[:n0])                  # groups 1 and 2 are outside by construction
    order = rng.permutation(n)

    # match points: eroded surface samples nearest to the joint
    extra = {}
    if not balanced:
        pick, match_dist = _match_points(surf, boundary, tau)
    else:
        pick, match_dist, match_joint = _match_points_balanced(
            surf, boundary, tau, chain, chain_joint, n_joints)
        sample_joint = np.concatenate([np.repeat(np.arange(n_joints), share),
                                       np.full(n1 + n2, -1)]).astype(np.int16)
        extra = dict(balance=balance, sample_joint=sample_joint[order],
                     match_joint=match_joint.astype(np.int16), seed_joint=seed_joint.astype(np.int16),
                     joint_pairs=joint_pairs)
    normals = surf.normals[pick]
    if mesh.volume < 0:                                   # inward-wound mesh: flip to outward
        normals = -normals

    return JointSamples(
        points=points[order].astype(np.float32), occupancy=occupancy[order], group=group[order],
        match_points=surf.points[pick].astype(np.float32), match_normals=normals.astype(np.float32),
        match_distance=match_dist.astype(np.float32), match_labels=surf.labels[pick].astype(np.int64),
        joint_voxels=joint_vox.astype(np.int16),
        seed_voxels=seed_vox.astype(np.int16), resolution=resolution, voxel_size=h, tau=tau, **extra)
