"""coalesce_lite.occupancy: exact ray-parity containment for watertight meshes.

The reference is ``LabeledShape.contains``, which tests the convex primitives
directly and never looks at the mesh.
"""
import time

import manifold3d as mf
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings, strategies as st

import data_gen
from coalesce_lite import occupancy
from coalesce_lite.occupancy import contains, inside_test
from data_gen.solid import Part, build_shape


def _capsule(a, b, r, segments=20):
    return mf.Manifold.batch_hull([mf.Manifold.sphere(r, segments).translate(a),
                                   mf.Manifold.sphere(r, segments).translate(b)])


def toy_chair():
    """Box seat, capsule legs, a back slab with a rectangular window."""
    seat = mf.Manifold.cube([1.0, 0.1, 1.0], True)
    legs = [_capsule((x, -0.6, z), (x, 0.0, z), 0.05) for x in (-0.4, 0.4) for z in (-0.4, 0.4)]
    back = mf.Manifold.cube([1.0, 1.0, 0.1], True).translate((0, 0.5, -0.45))
    window = mf.Manifold.cube([0.6, 0.5, 0.3], True).translate((0, 0.5, -0.45))
    return build_shape("chair", ["back", "seat", "leg", "arm"],
                       {"seat": Part([seat]), "leg": Part(legs), "back": Part([back], [window])},
                       seed=0, style={}, params={})


def toy_mug():
    """A cylinder with a cylindrical cavity (open at the top) and a bent handle."""
    body = mf.Manifold.cylinder(1.0, 0.4, 0.4, 48).translate((0, 0, -0.5))
    cavity = mf.Manifold.cylinder(1.0, 0.34, 0.34, 48).translate((0, 0, -0.4))
    handle = [_capsule((0.35, 0, 0.3), (0.65, 0, 0.2), 0.05),
              _capsule((0.65, 0, 0.2), (0.65, 0, -0.2), 0.05),
              _capsule((0.65, 0, -0.2), (0.35, 0, -0.3), 0.05)]
    return build_shape("mug", ["body", "handle"],
                       {"body": Part([body], [cavity]), "handle": Part(handle)},
                       seed=0, style={}, params={})


def near_and_far(mesh, n, seed):
    """Surface points pushed along the normal by +-U(0.0005, 0.005), and uniform cube points."""
    rng = np.random.default_rng(seed)
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    offset = rng.uniform(0.0005, 0.005, n) * rng.choice([-1.0, 1.0], n)
    near = pts + mesh.face_normals[face] * offset[:, None]
    far = rng.uniform(-0.55, 0.55, (n, 3))
    return near, far


TOYS = {"toy_chair": toy_chair, "toy_mug": toy_mug}
REAL = [("chair", 1), ("chair", 2), ("chair", 5), ("mug", 0), ("mug", 4)]


@pytest.mark.parametrize("name", sorted(TOYS))
def test_toy_shapes_agree_with_primitives(name):
    shape = TOYS[name]()
    assert shape.mesh.is_watertight
    near, far = near_and_far(shape.mesh, 20000, seed=1)
    for pts in (near, far):
        got = contains(shape.mesh, pts)
        agree = np.mean(got == shape.contains(pts))
        # measured 1.0 (every point) near and far; the brief's floor is 99.9 %
        assert agree >= 0.999, agree
    # both answers really occur near the surface (the offsets go both ways)
    assert 0.3 < contains(shape.mesh, near).mean() < 0.7


@pytest.mark.parametrize("category,seed", REAL)
def test_generated_shapes_agree_with_primitives(category, seed):
    shape = data_gen.generate(category, seed)
    near, far = near_and_far(shape.mesh, 16384, seed=seed + 10)
    inside = inside_test(shape.mesh)
    for pts in (near, far):
        agree = np.mean(inside(pts) == shape.contains(pts))
        assert agree >= 0.999, agree   # measured 1.0 on every chair and mug tried (seeds 0-7)


def test_rays_through_vertices_and_edges_count_once():
    """Points exactly below vertices / edge midpoints in the ray frame: the degenerate case."""
    shape = toy_chair()
    mesh = shape.mesh
    grid = occupancy._Grid(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    v = mesh.vertices @ occupancy._R.T
    bases = {"vertex": v, "edge": 0.5 * (v[mesh.edges_unique[:, 0]] + v[mesh.edges_unique[:, 1]])}
    for base in bases.values():
        for drop in (0.003, 0.02, 0.3):
            q = base.copy()
            q[:, 2] -= drop                      # the +z ray from q passes through the vertex
            parity = grid.crossings(q) % 2 == 1
            assert np.array_equal(parity, shape.contains(q @ occupancy._R))
    # The tie rule is what makes this work: without it the vertex rays go wrong
    # (measured 353 wrong of 468 with no edge owning its points).
    q = bases["vertex"].copy()
    q[:, 2] -= 0.02
    grid.tie[:] = False
    assert np.sum((grid.crossings(q) % 2 == 1) != shape.contains(q @ occupancy._R)) > 50


def test_sphere_matches_signed_distance():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    pts = np.random.default_rng(0).uniform(-1.1, 1.1, (3000, 3))
    got = contains(sphere, pts)
    r = np.linalg.norm(pts, axis=1)
    clear = np.abs(r - 1) > 0.02                 # the polyhedron differs from the ball near r = 1
    assert np.array_equal(got[clear], r[clear] < 1)
    unclear = ~clear
    sd = trimesh.proximity.signed_distance(sphere, pts[unclear])   # > 0 inside
    assert np.array_equal(got[unclear], sd > 0)


def test_winding_does_not_matter_and_box_example():
    box = trimesh.creation.box(extents=(1, 1, 1))
    pts = np.array([[0, 0, 0], [0.4, 0.4, 0.6], [0.49, -0.49, 0.49], [2, 0, 0]])
    expect = [True, False, True, False]
    assert contains(box, pts).tolist() == expect
    flipped = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    assert contains(flipped, pts).tolist() == expect


@settings(max_examples=25, deadline=None)
@given(extents=st.tuples(*[st.floats(0.05, 1.0)] * 3),
       angles=st.tuples(*[st.floats(0, 2 * np.pi)] * 3),
       seed=st.integers(0, 1000))
def test_rotated_boxes(extents, angles, seed):
    rot = trimesh.transformations.euler_matrix(*angles)
    box = trimesh.creation.box(extents=extents, transform=rot)
    pts = np.random.default_rng(seed).uniform(-0.8, 0.8, (500, 3))
    local = pts @ rot[:3, :3]                    # back into the box frame
    truth = np.all(np.abs(local) < np.array(extents) / 2, axis=1)
    margin = np.min(np.abs(np.abs(local) - np.array(extents) / 2), axis=1) > 1e-9
    assert np.array_equal(contains(box, pts)[margin], truth[margin])


def test_output_type_and_empty_input():
    box = trimesh.creation.box()
    out = contains(box, np.zeros((0, 3)))
    assert out.shape == (0,) and out.dtype == bool
    out = contains(box, [[0.0, 0.0, 0.0]])
    assert out.dtype == bool and out.tolist() == [True]


def test_speed():
    """16k points against a 5k-face mesh well under 0.5 s, 100k points about a second."""
    sphere = trimesh.creation.icosphere(subdivisions=4)         # 5120 faces
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1.1, 1.1, (16384, 3))
    start = time.process_time()
    contains(sphere, pts)
    assert time.process_time() - start < 0.5                    # measured 0.06 s CPU
    pts = rng.uniform(-1.1, 1.1, (100_000, 3))
    start = time.process_time()
    contains(sphere, pts)
    assert time.process_time() - start < 2.0                    # measured 0.3-0.5 s CPU


def test_errors():
    box = trimesh.creation.box()
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    with pytest.raises(ValueError, match="watertight"):
        contains(open_box, [[0, 0, 0]])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        contains(box, [0, 0, 0])
    with pytest.raises(ValueError, match="NaN"):
        contains(box, [[np.nan, 0, 0]])
    with pytest.raises(TypeError, match="Trimesh"):
        contains("box", [[0, 0, 0]])
    with pytest.raises(ValueError, match="empty"):
        contains(trimesh.Trimesh(), [[0, 0, 0]])
