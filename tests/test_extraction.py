"""Joint surface extraction: coarse to fine equals dense, with fewer evaluations; orientation; bad input.

Measured values quoted in the comments come from runs on this machine (2-core
CPU) with the shipped networks of 2026-12-14; the thresholds leave the margin
stated next to them.
"""
import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree

import data_gen
from coalesce_lite.erosion import erode_points
from coalesce_lite.extraction import (FieldGrid, evaluate_field, extract_joint, extract_surface,
                                      hausdorff_distance, joint_region, network_field)
from coalesce_lite.pretrained import load_pretrained


def occupancy(signed_distance, width):
    """Smoothed occupancy, 1 inside (negative distance) and 0 outside."""
    return (1.0 / (1.0 + np.exp(np.clip(signed_distance / width, -50, 50)))).astype(np.float32)


def sphere(p, radius=0.3, centre=(0.0, 0.0, 0.0), width=0.01):
    return occupancy(np.linalg.norm(p - np.asarray(centre), axis=1) - radius, width)


def thin_torus(p):
    """Ring of radius 0.25 around y with a tube of radius 0.03: the tube (0.06 across) is
    thinner than a coarse cell at 64^3 with step 4 (0.0625)."""
    ring = np.hypot(p[:, 0], p[:, 2]) - 0.25
    return occupancy(np.hypot(ring, p[:, 1]) - 0.03, 0.005)


def shell(p):
    """Hollow sphere: occupied between radii 0.2 and 0.35."""
    r = np.linalg.norm(p, axis=1)
    return occupancy(np.maximum(r - 0.35, 0.2 - r), 0.01)


def same_mesh(a, b):
    """The same triangles up to their order and float rounding: as many faces, no distance."""
    return len(a.faces) == len(b.faces) and hausdorff_distance(a, b) < 1e-6


class Counting:
    """A field that counts the points it is asked about (independently of FieldGrid.evaluated)."""

    def __init__(self, field):
        self.field, self.count = field, 0

    def __call__(self, points):
        assert points.dtype == np.float32 and points.ndim == 2 and points.shape[1] == 3
        self.count += len(points)
        return self.field(points)


# ----------------------------------------------------------------------------- analytic fields

@pytest.mark.parametrize("field, measured_ratio", [(sphere, 14.56), (thin_torus, 38.64)])
def test_coarse_to_fine_equals_dense_on_analytic_fields(field, measured_ratio):
    dense_field, fast_field = Counting(field), Counting(field)
    dense = evaluate_field(dense_field, 64, coarse=1)
    fast = evaluate_field(fast_field, 64)                       # coarse step 4
    assert dense.evaluated == dense_field.count == 63 ** 3 == dense.dense_equivalent   # border: 0
    assert fast.evaluated == fast_field.count == int(fast.evaluated_mask.sum())
    # measured 14.6x (sphere) and 38.6x (torus); the issue asks for 5x
    assert fast.ratio >= 5 and dense.evaluated >= 5 * fast.evaluated
    assert fast.ratio == pytest.approx(measured_ratio, rel=0.02)      # deterministic: pins the scheme
    # every node ends up on the same side of the level as the dense grid's (measured: 0 differ)
    assert np.array_equal(fast.values > 0.5, dense.values > 0.5)
    # evaluated values are the field's own
    assert np.array_equal(fast.values[fast.evaluated_mask], dense.values[fast.evaluated_mask])
    a, b = extract_surface(dense), extract_surface(fast)
    # one voxel is the bound; measured 0.0: the meshes are identical
    assert hausdorff_distance(a, b) <= dense.spacing
    assert same_mesh(a, b)


def test_a_coarse_step_that_does_not_divide_the_resolution():
    # 30 cells, step 4: coarse nodes 0, 4, ..., 28 and 30 (the last coarse cells are 2 wide, from
    # x = 0.433 to 0.5); the ball reaches x = 0.48, past node 29 (x = 0.467)
    ball = lambda p: sphere(p, centre=(0.18, 0.0, 0.0))
    dense, fast = evaluate_field(ball, 30, coarse=1), evaluate_field(ball, 30, coarse=4)
    assert (dense.values[29] > 0.5).any()
    assert np.array_equal(fast.values > 0.5, dense.values > 0.5)
    assert same_mesh(extract_surface(fast), extract_surface(dense))
    assert not fast.evaluated_mask[30, 30, 30] and fast.evaluated_mask[28, 28, 28]      # border: never


def test_same_input_same_grid():
    a, b = evaluate_field(thin_torus, 48), evaluate_field(thin_torus, 48)
    assert np.array_equal(a.values, b.values) and np.array_equal(a.evaluated_mask, b.evaluated_mask)


def test_a_region_restricts_the_evaluations():
    n = 33
    region = np.zeros((n, n, n), dtype=bool)
    region[:, :, :17] = True                                     # half the box, z <= 0
    counting = Counting(sphere)
    grid = evaluate_field(counting, 32, region=region, coarse=1)
    interior = np.zeros_like(region)
    interior[1:-1, 1:-1, 1:-1] = True                            # the outer layer is never evaluated
    assert counting.count == grid.dense_equivalent == (region & interior).sum()
    assert np.all(grid.values[~(region & interior)] == 0)        # outside the region: 0
    mesh = extract_surface(grid)
    # the ball cut by a cap halfway between the last region nodes (z = 0, value ~1) and the
    # first outside ones (0): at z = h / 2; the volume of the ball below that plane
    h, r = 1 / 32, 0.3
    cut = np.pi * (r ** 2 * h / 2 - (h / 2) ** 3 / 3 + 2 * r ** 3 / 3)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(cut, rel=0.03)              # measured 1.1 % below
    assert mesh.vertices[:, 2].max() == pytest.approx(h / 2, abs=1e-6)


def test_features_smaller_than_a_coarse_cell_can_be_missed():
    """The documented limitation: a ball of radius 0.05 centred in a coarse cell of side 0.125
    (32^3, step 4) touches no coarse node or edge (the edges are 0.088 from the centre)."""
    centre = np.full(3, -0.0625)                                 # centre of the coarse cell [-0.125, 0]^3
    ball = lambda p: sphere(p, radius=0.05, centre=centre)
    dense = evaluate_field(ball, 32, coarse=1)
    assert len(extract_surface(dense).faces) > 0
    with pytest.raises(ValueError, match="no surface"):
        extract_surface(evaluate_field(ball, 32, coarse=4))
    # a finer coarse step (edges 0.044 from the centre) finds it, and then exactly
    assert same_mesh(extract_surface(evaluate_field(ball, 32, coarse=2)), extract_surface(dense))


def test_band_finds_a_sheet_that_barely_crosses_the_level_between_coarse_planes():
    """Occupancy 0.55 exp(-(y - y0)^2 / (2 0.1^2)) with y0 midway between coarse planes (32^3, step 4):
    above 0.5 only for |y - y0| < 0.044, while the nearest coarse planes are 0.0625 away, where it is
    0.45, inside the default band (0.1) around the level."""
    y0 = -0.5 + 0.0625
    sheet = lambda p: (0.55 * np.exp(-(p[:, 1] - y0) ** 2 / (2 * 0.1 ** 2))).astype(np.float32)
    dense = extract_surface(evaluate_field(sheet, 32, coarse=1))
    with pytest.raises(ValueError, match="no surface"):
        extract_surface(evaluate_field(sheet, 32, band=0.0))
    found = evaluate_field(sheet, 32)
    assert same_mesh(extract_surface(found), dense)
    wider = evaluate_field(sheet, 32, dilation=1)                # more seeds, the same surface
    assert wider.evaluated > found.evaluated
    assert same_mesh(extract_surface(wider), dense)


# ----------------------------------------------------------------------------- orientation

def test_closed_sphere_has_positive_volume_and_outward_normals():
    mesh = extract_surface(evaluate_field(sphere, 64))
    assert mesh.is_watertight and mesh.is_winding_consistent
    # 4/3 pi 0.3^3 = 0.1131; measured 0.1129 (0.2 % low)
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * 0.3 ** 3, rel=0.01)
    outward = np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles_center)
    assert (outward > 0).all()
    radius = np.linalg.norm(mesh.vertices, axis=1)
    assert np.abs(radius - 0.3).max() < 0.1 / 64                  # measured 0.018 voxels off the sphere


def test_hollow_shape_normals_point_out_of_the_material():
    mesh = extract_surface(evaluate_field(shell, 64))
    centres = mesh.triangles_center
    radial = np.einsum("ij,ij->i", mesh.face_normals, centres) / np.linalg.norm(centres, axis=1)
    inner = np.linalg.norm(centres, axis=1) < 0.275
    assert inner.any() and (~inner).any()
    assert (radial[inner] < 0).all() and (radial[~inner] > 0).all()   # inner wall faces the cavity
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * (0.35 ** 3 - 0.2 ** 3), rel=0.005)   # measured 0.05 % low


def test_constant_field_has_no_surface():
    grid = evaluate_field(lambda p: np.zeros(len(p), np.float32), 16)
    with pytest.raises(ValueError, match="no surface"):
        extract_surface(grid)
    empty = extract_surface(grid, allow_empty=True)
    assert isinstance(empty, trimesh.Trimesh) and len(empty.faces) == 0


def test_field_inside_at_the_border_still_gives_a_closed_mesh():
    grid = evaluate_field(lambda p: np.ones(len(p), np.float32), 8)
    assert np.all(grid.values[0] == 0) and np.all(grid.values[1:-1, 1:-1, 1:-1] == 1)
    mesh = extract_surface(grid)            # a box, half a cell inside the grid's border
    assert mesh.is_watertight and mesh.volume > 0
    assert np.allclose(mesh.extents, 1 - 1 / 8)
    padded = FieldGrid(**{**grid.__dict__, "values": np.ones_like(grid.values)})
    closed = extract_surface(padded)        # border nodes inside: closed by the padding, outside the box
    assert closed.is_watertight and np.allclose(closed.extents, 1 + 1 / 8)


# ----------------------------------------------------------------------------- the joint region

def test_joint_region_is_exactly_the_nodes_near_the_local_points():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.4, 0.4, size=(3, 700, 3)).astype(np.float32)
    region = joint_region(points, [True, False, True], radius=0.1, resolution=40, n_local=100)
    centres = np.concatenate([points[0, :100], points[2, :100]])
    assert np.array_equal(region.centers, centres.astype(np.float64))
    n = 41
    idx = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    d, _ = cKDTree(centres).query(-0.5 + idx / 40.0)
    expected = (d < 0.1).reshape(n, n, n)
    # brute force, the same strict "closer than the radius" (the nearest node to the radius is 8.7e-8
    # from it, far above rounding, so no tie can flip)
    assert np.array_equal(region.mask, expected)
    assert 0 < region.n_nodes < n ** 3


# ----------------------------------------------------------------------------- the shipped mug network

@pytest.fixture(scope="module")
def held_out_mug():
    """Held-out mug (seed 9, 9 % 5 == 4) and the shipped mug joint network."""
    shape = data_gen.generate("mug", 9)
    parts = erode_points(shape.mesh, shape.face_labels, shape.part_names)
    net, _ = load_pretrained("joints", "mug")
    return net, parts


def test_network_field_matches_the_decoder(held_out_mug):
    net, parts = held_out_mug
    field = network_field(net, parts.points, parts.normals, parts.present)
    queries = np.random.default_rng(1).uniform(-0.3, 0.3, size=(300, 3)).astype(np.float32)
    values = field(queries)
    with torch.no_grad():
        z = net.encode(torch.from_numpy(parts.points[None]), torch.from_numpy(parts.normals[None]),
                       torch.from_numpy(parts.present[None]))
        direct = net.decode(z, torch.from_numpy(queries[None]))[0].numpy()
    assert values.dtype == np.float32 and values.shape == (300,)
    assert np.allclose(values, direct, atol=1e-6)
    assert not net.training


def test_shipped_mug_joint_coarse_to_fine_equals_dense(held_out_mug):
    net, parts = held_out_mug
    mesh, stats = extract_joint(net, parts.points, parts.normals, parts.present, resolution=64)
    field = network_field(net, parts.points, parts.normals, parts.present)
    dense = evaluate_field(field, 64, region=stats.region, coarse=1)
    assert dense.evaluated == stats.dense_equivalent == stats.region.n_nodes
    assert stats.evaluated == stats.grid.evaluated and stats.grid_nodes == 65 ** 3
    # measured 7.5x and 8.7x here with the two mug networks shipped while this was written (6.1-8.7x
    # on 5 test mugs at 64^3; 10-14x at 128^3, see the benchmark); 3x leaves room for retrained
    # weights with a larger joint
    assert stats.ratio >= 3
    assert np.array_equal(stats.grid.values > 0.5, dense.values > 0.5)    # measured: 0 nodes differ
    reference = extract_surface(dense)
    assert len(mesh.faces) > 100
    assert hausdorff_distance(mesh, reference) <= dense.spacing   # measured 0.0
    assert same_mesh(mesh, reference)
    # the joint mesh stays in the region: within the radius (plus a voxel) of the near-joint points
    d, _ = cKDTree(stats.region.centers).query(mesh.vertices)
    assert d.max() <= 0.1 + dense.spacing
    assert set(stats.seconds) == {"region", "encode", "field", "marching_cubes"}


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("resolution", [0, 1, 1000, 64.0, True, "64"])
def test_bad_resolution(resolution):
    with pytest.raises(ValueError, match="resolution"):
        evaluate_field(sphere, resolution)
    with pytest.raises(ValueError, match="resolution"):
        joint_region(np.zeros((1, 10, 3)), [True], resolution=resolution, n_local=5)


@pytest.mark.parametrize("level", [0.0, 1.0, -0.5, 1.5, float("nan"), "half"])
def test_bad_level(level):
    with pytest.raises(ValueError, match="level"):
        evaluate_field(sphere, 16, level=level)
    grid = evaluate_field(sphere, 16)
    with pytest.raises(ValueError, match="level"):
        extract_surface(grid, level)


@pytest.mark.parametrize("bad, message", [
    (lambda p: np.full(len(p), np.nan, np.float32), "NaN or infinite"),
    (lambda p: np.where(p[:, 0] > 0.2, np.inf, 0.0), "NaN or infinite"),
    (lambda p: np.zeros((len(p), 1), np.float32), r"shape \(\d+, 1\)"),
    (lambda p: np.zeros(len(p) - 1, np.float32), "one occupancy per point"),
    (lambda p: "nope", "must return numbers"),
])
def test_bad_field_values(bad, message):
    with pytest.raises(ValueError, match=message):
        evaluate_field(bad, 16)


def test_field_may_return_a_torch_tensor():
    grid = evaluate_field(lambda p: torch.from_numpy(sphere(p)), 16)
    assert grid.values.dtype == np.float32 and grid.values.max() > 0.5


def test_bad_arguments():
    with pytest.raises(ValueError, match="callable"):
        evaluate_field(np.zeros(3), 16)
    with pytest.raises(ValueError, match="coarse"):
        evaluate_field(sphere, 16, coarse=0)
    with pytest.raises(ValueError, match="coarse"):
        evaluate_field(sphere, 16, coarse=17)
    with pytest.raises(ValueError, match="band"):
        evaluate_field(sphere, 16, band=1.0)
    with pytest.raises(ValueError, match="bounds"):
        evaluate_field(sphere, 16, bounds=(0.5, -0.5))
    with pytest.raises(ValueError, match="region"):
        evaluate_field(sphere, 16, region=np.ones((16, 16, 16), bool))
    region = joint_region(np.zeros((1, 10, 3)), [True], resolution=32, n_local=5)
    with pytest.raises(ValueError, match="resolution 32"):
        evaluate_field(sphere, 16, region=region)
    with pytest.raises(ValueError, match="FieldGrid"):
        extract_surface(np.zeros((8, 8, 8)))


def test_bad_joint_region_input():
    points = np.zeros((2, 10, 3))
    with pytest.raises(ValueError, match="no part is present"):
        joint_region(points, [False, False], n_local=5)
    with pytest.raises(ValueError, match=r"shape \(P, N, 3\)"):
        joint_region(np.zeros((10, 3)), [True], n_local=5)
    with pytest.raises(ValueError, match="one flag per part"):
        joint_region(points, [True], n_local=5)
    with pytest.raises(ValueError, match="radius"):
        joint_region(points, [True, True], radius=-0.1, n_local=5)
    with pytest.raises(ValueError, match="n_local"):
        joint_region(points, [True, True], n_local=11)
    points[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        joint_region(points, [True, True], n_local=5)


def test_field_grid_is_what_evaluate_field_returns():
    grid = evaluate_field(sphere, 16)
    assert isinstance(grid, FieldGrid) and grid.values.shape == (17, 17, 17)
    assert grid.spacing == pytest.approx(1 / 16) and np.allclose(grid.origin, -0.5)


def test_hausdorff_distance_ignores_face_order_and_sees_a_shift():
    mesh = extract_surface(evaluate_field(sphere, 32))
    order = np.random.default_rng(0).permutation(len(mesh.faces))
    shuffled = trimesh.Trimesh(mesh.vertices, np.roll(mesh.faces[order], 1, axis=1), process=False)
    assert hausdorff_distance(mesh, shuffled) == 0.0
    # a shift by 0.01 (a third of a voxel here) moves no point farther than 0.01, and the poles about
    # that far; the lattice may add up to an edge / 4 (0.012); measured 0.0100
    moved = mesh.copy().apply_translation([0.01, 0.0, 0.0])
    assert 0.0097 <= hausdorff_distance(mesh, moved) <= 0.01 + mesh.edges_unique_length.max() / 4
