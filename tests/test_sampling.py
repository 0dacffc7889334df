"""coalesce_lite.sampling: joint-focused occupancy samples (paper section 3.2)."""
import time

import numpy as np
import pytest
import trimesh
from scipy.ndimage import binary_dilation

import data_gen
from coalesce_lite.occupancy import contains
from coalesce_lite.sampling import JointSamples, group_sizes, joint_focused_samples
from coalesce_lite.surface import boundary_distance, sample_surface, segmentation_boundary

SHAPES = [("chair", 2), ("mug", 0)]      # a chair with post arms, a mug with a loop handle


@pytest.fixture(scope="module", params=SHAPES, ids=lambda p: f"{p[0]}{p[1]}")
def case(request):
    shape = data_gen.generate(*request.param)
    start = time.process_time()
    samples = joint_focused_samples(shape.mesh, shape.face_labels, shape.part_names)
    seconds = time.process_time() - start
    return shape, samples, seconds


def test_types_and_shapes(case):
    _, s, _ = case
    assert isinstance(s, JointSamples)
    assert s.points.shape == (16384, 3) and s.points.dtype == np.float32
    assert s.occupancy.shape == (16384,) and s.occupancy.dtype == np.uint8
    assert s.group.dtype == np.int8 and set(np.unique(s.group)) == {0, 1, 2}
    assert s.match_points.shape == (1024, 3) and s.match_normals.shape == (1024, 3)
    assert s.joint_voxels.ndim == 2 and s.joint_voxels.shape[1] == 3
    assert s.resolution == 256 and s.voxel_size == 1 / 256
    assert np.all((s.joint_voxels >= 0) & (s.joint_voxels < 256))


def test_group_mix_is_exactly_80_10_10(case):
    _, s, _ = case
    assert s.group_counts() == (13107, 1638, 1639)
    # the points come shuffled: a prefix keeps roughly the same mix
    head = np.bincount(s.group[:2000], minlength=3) / 2000
    assert abs(head[0] - 0.8) < 0.04


def test_group_sizes_rounding():
    assert group_sizes(16384) == (13107, 1638, 1639)
    for n in (10, 999, 2048, 32768):
        n0, n1, n2 = group_sizes(n)
        assert n0 + n1 + n2 == n and abs(n0 - 0.8 * n) <= 0.5 and abs(n1 - 0.1 * n) <= 0.5


def test_occupancy_is_exact(case):
    shape, s, _ = case
    truth = shape.contains(s.points.astype(np.float64))   # from the primitives, not the mesh
    assert np.array_equal(s.occupancy.astype(bool), truth)


def test_groups_1_and_2_outside_shape_and_joint_volume(case):
    _, s, _ = case
    outer = s.group > 0
    assert np.all(s.occupancy[outer] == 0)
    assert not s.in_joint_volume(s.points[outer]).any()
    assert s.in_joint_volume(s.points[s.group == 0]).all()


def test_group_0_has_both_labels(case):
    _, s, _ = case
    inside = s.occupancy[s.group == 0].mean()
    assert 0.2 < inside < 0.8          # measured 0.44 (chair 2) and 0.50 (mug 0)


def test_group_1_hugs_the_surface_and_group_2_fills_the_cube(case):
    shape, s, _ = case
    g1 = s.points[s.group == 1][:300].astype(np.float64)
    _, dist, _ = trimesh.proximity.closest_point(shape.mesh, g1)
    assert dist.max() <= np.sqrt(3) / 256 + 1e-6         # within one voxel diagonal
    g2 = s.points[s.group == 2]
    assert np.all(g2.min(axis=0) < -0.45) and np.all(g2.max(axis=0) > 0.45)


def test_joint_volume_is_5_step_dilation_of_seed_voxels(case):
    _, s, _ = case
    lo = s.seed_voxels.min(axis=0).astype(int) - 6
    hi = s.seed_voxels.max(axis=0).astype(int) + 7
    grid = np.zeros(hi - lo, dtype=bool)
    grid[tuple((s.seed_voxels - lo).T)] = True
    grown = binary_dilation(grid, structure=np.ones((3, 3, 3), bool), iterations=5)
    expect = np.argwhere(grown) + lo
    expect = expect[np.all((expect >= 0) & (expect < s.resolution), axis=1)]
    assert np.array_equal(np.unique(expect, axis=0), np.unique(s.joint_voxels.astype(int), axis=0))


def test_seed_voxels_are_the_voxels_of_joint_surface_points(case):
    shape, s, _ = case
    seg = segmentation_boundary(shape.mesh, shape.face_labels)
    surf = sample_surface(shape.mesh, shape.face_labels, n=40000, seed=7)
    joint = boundary_distance(surf.points, seg) < s.tau
    vox = np.floor((surf.points[joint] + 0.5) * s.resolution).astype(int)
    seeds = {tuple(v) for v in s.seed_voxels.astype(int)}
    miss = np.array([tuple(v) not in seeds for v in vox])
    assert miss.mean() < 0.005              # measured 0.0016 (chair 2) and 0.0016 (mug 0)
    # The few misses are voxels the band only grazes: the sample lies within a
    # tenth of a voxel of a voxel face, or within a tenth of a voxel of the tau contour.
    frac = (surf.points[joint][miss] + 0.5) * s.resolution - vox[miss]
    to_face = np.minimum(frac, 1 - frac).min(axis=1)           # measured max 0.07
    to_contour = (s.tau - boundary_distance(surf.points[joint][miss], seg)) * s.resolution
    assert np.all((to_face < 0.1) | (to_contour < 0.1))
    # and no seed voxel is far from the joint: its centre is within tau + half a diagonal
    centre = (s.seed_voxels + 0.5) / s.resolution - 0.5
    assert boundary_distance(centre, seg).max() < s.tau + np.sqrt(3) / 2 / s.resolution + 1e-9


def test_joint_focus_beats_uniform_sampling(case):
    _, s, _ = case
    uniform = np.random.default_rng(0).uniform(-0.5, 0.5, (20000, 3))
    share = s.in_joint_volume(uniform).mean()
    assert share < 0.1                      # measured 0.015 (chair 2) / 0.009 (mug 0) vs 0.8 in ours


def test_match_points_on_eroded_surface_nearest_to_joint(case):
    shape, s, _ = case
    seg = segmentation_boundary(shape.mesh, shape.face_labels)
    pts = s.match_points.astype(np.float64)
    dist = boundary_distance(pts, seg)
    assert dist.min() >= s.tau - 1e-6                           # on the eroded parts
    assert np.all(np.diff(s.match_distance) >= 0)               # sorted by distance
    np.testing.assert_allclose(dist, s.match_distance, atol=1e-6)
    _, gap, face = trimesh.proximity.closest_point(shape.mesh, pts[:200])
    assert gap.max() < 1e-6                                     # on the surface
    assert np.array_equal(s.match_labels[:200], shape.face_labels[face])   # of that part
    assert len(np.unique(s.match_labels)) >= 2                  # around the joint, on both sides
    # nearest: an independent sample of the eroded surface rarely gets closer
    other = sample_surface(shape.mesh, shape.face_labels, n=20000, seed=3)
    d_other = boundary_distance(other.points, seg)
    eroded = d_other[d_other >= s.tau]
    assert np.mean(eroded < s.match_distance[-1]) < 0.05       # measured 0.023 / 0.016 (1024 of 65536 kept)
    assert s.match_distance[-1] < s.tau + 0.02                  # measured tau + 0.003 / tau + 0.0065


def test_match_normals_are_outward_unit(case):
    shape, s, _ = case
    n = s.match_normals.astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    p = s.match_points.astype(np.float64)
    out = contains(shape.mesh, p + 1e-3 * n)
    inn = contains(shape.mesh, p - 1e-3 * n)
    assert out.mean() == 0.0 and inn.mean() > 0.99               # measured 1.0 both


def test_time_per_shape(case):
    _, _, seconds = case
    assert seconds < 3.0                    # measured 0.5-1.0 s CPU per chair or mug at 256^3


def test_deterministic_for_a_seed():
    shape = data_gen.generate("mug", 1)
    args = (shape.mesh, shape.face_labels, shape.part_names)
    a = joint_focused_samples(*args, n=2000, resolution=64, seed=3)
    b = joint_focused_samples(*args, n=2000, resolution=64, seed=3)
    c = joint_focused_samples(*args, n=2000, resolution=64, seed=4)
    for field in ("points", "occupancy", "group", "match_points", "match_normals", "joint_voxels"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert not np.array_equal(a.points, c.points)
    assert np.array_equal(a.joint_voxels, c.joint_voxels)      # the volume does not depend on the seed
    assert a.group_counts() == (1600, 200, 200)


def test_errors():
    shape = data_gen.generate("mug", 1)
    mesh, labels, names = shape.mesh, shape.face_labels, shape.part_names
    with pytest.raises(ValueError, match="single part"):
        joint_focused_samples(mesh, np.zeros_like(labels), names, n=100, resolution=32)
    big = trimesh.Trimesh(mesh.vertices * 2, mesh.faces, process=False)
    with pytest.raises(ValueError, match="normalise"):
        joint_focused_samples(big, labels, names, n=100, resolution=32)
    open_mesh = trimesh.Trimesh(mesh.vertices, mesh.faces[1:], process=False)
    with pytest.raises(ValueError, match="watertight"):
        joint_focused_samples(open_mesh, labels[1:], names, n=100, resolution=32)
    with pytest.raises(ValueError, match="tau"):
        joint_focused_samples(mesh, labels, names, tau=0.0)
    with pytest.raises(ValueError, match="face_labels"):
        joint_focused_samples(mesh, labels[:-1], names)
    with pytest.raises(ValueError, match="face_labels"):
        joint_focused_samples(mesh, labels + 5, names)
    with pytest.raises(ValueError, match="n must"):
        joint_focused_samples(mesh, labels, names, n=5)
    with pytest.raises(ValueError, match="resolution"):
        joint_focused_samples(mesh, labels, names, resolution=4)
    with pytest.raises(ValueError, match="resolution"):
        joint_focused_samples(mesh, labels, names, resolution=64.0)
    with pytest.raises(ValueError, match="seed"):
        joint_focused_samples(mesh, labels, names, seed=-1)


# ----------------------------------------------------------------- balance="joints"
import hashlib  # noqa: E402

_SAMPLE_FIELDS = ("points", "occupancy", "group", "match_points", "match_normals", "match_distance",
                  "match_labels", "joint_voxels", "seed_voxels")
# sha256 (first 32 hex digits) of the committed (sampling 1.0) samples, n=2000, resolution=64,
# seed=3, recorded before balance= existed (under .ci/cpu.env)
_HEAD_DIGESTS = {("chair", 2): "e3e81549908a65ea8ba3f039774d3339",
                 ("mug", 1): "b6d8a7be9ceaffa66c7130d811307e83"}


def _digest(s):
    h = hashlib.sha256()
    for f in _SAMPLE_FIELDS:
        x = np.ascontiguousarray(getattr(s, f))
        h.update(f.encode()); h.update(str(x.dtype).encode()); h.update(x.tobytes())
    return h.hexdigest()[:32]


@pytest.mark.parametrize("key", sorted(_HEAD_DIGESTS))
def test_default_balance_is_bit_identical_to_before(key):
    shape = data_gen.generate(*key)
    args = (shape.mesh, shape.face_labels, shape.part_names)
    plain = joint_focused_samples(*args, n=2000, resolution=64, seed=3)
    named = joint_focused_samples(*args, n=2000, resolution=64, seed=3, balance="none")
    assert _digest(plain) == _digest(named) == _HEAD_DIGESTS[key]
    assert plain.balance == "none" and plain.sample_joint is None and plain.match_joint is None
    assert plain.joint_pairs is None and plain.n_joints is None


@pytest.fixture(scope="module")
def four_legs():
    """Chair 44: straight legs, slab back, no arms; default and balanced samples."""
    shape = data_gen.generate("chair", 44)
    args = (shape.mesh, shape.face_labels, shape.part_names)
    start = time.process_time()
    bal = joint_focused_samples(*args, seed=44, balance="joints")
    seconds = time.process_time() - start
    return shape, joint_focused_samples(*args, seed=44), bal, seconds


def _attribute(s_bal, points):
    """Joint of each point: that of its nearest seed voxel (independent of how it was drawn)."""
    from scipy.spatial import cKDTree
    centres = (s_bal.seed_voxels + 0.5) / s_bal.resolution - 0.5
    return s_bal.seed_joint[cKDTree(centres).query(points.astype(np.float64))[1]]


def test_balance_gives_every_leg_its_share(four_legs):
    shape, plain, bal, _ = four_legs
    names = shape.part_names
    pairs = [(names[a], names[b]) for a, b in bal.joint_pairs]
    assert pairs == [("back", "seat")] + [("seat", "leg")] * 4
    n0 = bal.group_counts()[0]
    assert bal.group_counts() == plain.group_counts() == (13107, 1638, 1639)   # the mix is kept
    # by construction: exactly n0 / J drawn for each joint, -1 exactly for groups 1 and 2
    assert bal.sample_joint.dtype == np.int16
    assert np.array_equal(bal.sample_joint < 0, bal.group > 0)
    counts = np.bincount(bal.sample_joint[bal.sample_joint >= 0], minlength=5)
    assert counts.max() - counts.min() <= 1 and counts.sum() == n0
    # attributed independently (nearest seed voxel): every leg gets at least 60 % of an
    # equal share (measured 0.73, the rear legs share their volume with the back), where
    # the default sampling gave the smallest leg 0.36 of it
    legs = np.flatnonzero(bal.joint_pairs[:, 1] == names.index("leg"))
    share = n0 / bal.n_joints
    after = np.bincount(_attribute(bal, bal.points[bal.group == 0]), minlength=5)[legs]
    before = np.bincount(_attribute(bal, plain.points[plain.group == 0]), minlength=5)[legs]
    assert after.min() >= 0.6 * share and after.min() > 1.5 * before.min()
    # each joint's points lie in its own dilated seed voxels
    for j in range(bal.n_joints):
        seeds = bal.seed_voxels[bal.seed_joint == j].astype(int)
        vox = bal.voxel_index(bal.points[bal.sample_joint == j])
        assert np.all(vox >= seeds.min(axis=0) - 5) and np.all(vox <= seeds.max(axis=0) + 5)
    # and the samples stay valid: groups 1 and 2 outside, group 0 inside the joint volume
    assert bal.in_joint_volume(bal.points[bal.group == 0]).all()
    assert not bal.in_joint_volume(bal.points[bal.group > 0]).any()
    assert np.all(bal.occupancy[bal.group > 0] == 0)
    truth = shape.contains(bal.points[:3000].astype(np.float64))
    assert np.array_equal(bal.occupancy[:3000].astype(bool), truth)
    assert np.array_equal(bal.joint_voxels, plain.joint_voxels)          # same joint volume


def test_balanced_match_points(four_legs):
    shape, plain, bal, _ = four_legs
    counts = np.bincount(bal.match_joint, minlength=bal.n_joints)
    assert counts.max() - counts.min() <= 1 and counts.sum() == 1024
    seg = segmentation_boundary(shape.mesh, shape.face_labels)
    dist = boundary_distance(bal.match_points.astype(np.float64), seg)
    assert dist.min() >= bal.tau - 1e-6                                  # on the eroded parts
    np.testing.assert_allclose(dist, bal.match_distance, atol=1e-6)
    assert np.all(np.diff(bal.match_distance) >= 0)
    # each joint's points are near its own cut: within the joint's seed voxels' box + 2 tau
    for j in range(bal.n_joints):
        box = (bal.seed_voxels[bal.seed_joint == j] + 0.5) / 256 - 0.5
        p = bal.match_points[bal.match_joint == j]
        assert np.all(p >= box.min(axis=0) - 2 * bal.tau) and np.all(p <= box.max(axis=0) + 2 * bal.tau)
    assert bal.match_distance[-1] < bal.tau + 0.03     # measured tau + 0.005 (chair 44)


def test_balance_time(four_legs):
    *_, seconds = four_legs
    assert seconds < 4.0        # measured 0.4-0.6 s CPU (default 0.2-0.4 s) for chair 44


@pytest.mark.parametrize("category,seed,expected", [
    ("mug", 0, [("body", "handle")] * 2),     # loop handle: two ends (each cut on both walls)
    ("mug", 6, [("body", "handle")] * 2),     # square handle
    ("chair", 44, [("back", "seat")] + [("seat", "leg")] * 4),           # slab back, no arms
    ("chair", 54, [("back", "seat")] * 2 + [("seat", "leg")] * 4),       # frame back: 2 posts
    ("chair", 4, [("back", "seat")] * 2 + [("back", "arm")] * 2 + [("seat", "leg")] * 4
     + [("seat", "arm")] * 2),                                             # post arms, sled legs
])
def test_joint_count_is_plausible(category, seed, expected):
    shape = data_gen.generate(category, seed)
    s = joint_focused_samples(shape.mesh, shape.face_labels, shape.part_names, n=500,
                              balance="joints")
    names = shape.part_names
    assert [(names[a], names[b]) for a, b in s.joint_pairs] == expected
    assert s.n_joints == len(expected) and s.seed_joint.shape == (len(s.seed_voxels),)
    assert set(np.unique(s.seed_joint)) == set(range(s.n_joints))    # fragments merged away
    # the joints partition the seed voxels into pieces far apart for the same pair
    sizes = np.bincount(s.seed_joint)
    assert sizes.min() >= 0.02 * sizes.max()


def test_balance_deterministic_and_errors():
    shape = data_gen.generate("mug", 1)
    args = (shape.mesh, shape.face_labels, shape.part_names)
    a = joint_focused_samples(*args, n=2000, resolution=64, seed=3, balance="joints")
    b = joint_focused_samples(*args, n=2000, resolution=64, seed=3, balance="joints")
    c = joint_focused_samples(*args, n=2000, resolution=64, seed=4, balance="joints")
    for field in _SAMPLE_FIELDS + ("sample_joint", "match_joint", "seed_joint", "joint_pairs"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert not np.array_equal(a.points, c.points)
    assert np.array_equal(a.seed_joint, c.seed_joint)        # the joints do not depend on the seed
    assert a.group_counts() == (1600, 200, 200)
    for bad in ("legs", "None", None, 1, ["joints"]):
        with pytest.raises(ValueError, match=r"balance must be one of \['none', 'joints'\]"):
            joint_focused_samples(*args, n=100, resolution=32, balance=bad)
