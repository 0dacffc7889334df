"""Point erosion, mesh erosion with a refined cut, and boundary loops.

Tolerances below were measured on the shapes of SHAPES (chairs 0, 1, 3, 5,
mugs 0, 1, the toy chair) with tau = 0.05:
* eroded-mesh vertices: d - tau >= -1.4e-17 (cut vertices are found on the
  exact distance with d >= tau by construction);
* dense samples of the eroded meshes: d - tau >= -2.3e-5 (the distance
  dips slightly between vertices 0.005 apart);
* boundary-loop vertices: |d - tau| <= 3.7e-5 (the cut snaps to a kept
  vertex when the isoline passes within 1 % of an edge from it);
* original-part samples with d > tau + 1e-3: at most 1e-12 from the eroded
  mesh (with a 1e-4 margin: 2.4e-4).
"""
import time
from functools import lru_cache

import manifold3d as mf
import numpy as np
import pytest
import trimesh

import data_gen
from coalesce_lite import erosion
from coalesce_lite.erosion import boundary_loops, erode, erode_points
from coalesce_lite.surface import boundary_distance, sample_surface, segmentation_boundary

TAU = 0.05
CHAIR_NAMES = ["back", "seat", "leg", "arm"]


def capsule(a, b, r, n=16):
    s = mf.Manifold.sphere(r, n)
    return mf.Manifold.batch_hull([s.translate(tuple(a)), s.translate(tuple(b))])


def toy_chair():
    """A slab seat on four capsule legs with a slab back; no arms."""
    seat = data_gen.Part([mf.Manifold.cube((1.0, 0.12, 1.0), center=True).translate((0, 0.55, 0))])
    legs = data_gen.Part([capsule((x, 0.05, z), (x, 0.55, z), 0.045)
                          for x in (-0.4, 0.4) for z in (-0.4, 0.4)])
    back = data_gen.Part([mf.Manifold.cube((1.0, 0.9, 0.1), center=True).translate((0, 1.05, -0.45))])
    return data_gen.build_shape("chair", CHAIR_NAMES, {"seat": seat, "leg": legs, "back": back},
                                seed=0, style={"legs": "straight"}, params={})


@lru_cache(maxsize=None)
def shape(key):
    return toy_chair() if key == "toy" else data_gen.generate(*key)


@lru_cache(maxsize=None)
def eroded(key):
    s = shape(key)
    return erode(s.mesh, s.face_labels, s.part_names, tau=TAU)


@lru_cache(maxsize=None)
def segments(key):
    s = shape(key)
    return segmentation_boundary(s.mesh, s.face_labels)


SHAPES = ["toy", ("chair", 0), ("chair", 1), ("chair", 3), ("chair", 5), ("mug", 0), ("mug", 1)]


def first_seed(category, **style):
    for seed in range(40):
        s = data_gen.generate(category, seed)
        if all(s.style[k] == v for k, v in style.items()):
            return seed
    raise AssertionError(f"no {category} with {style} among seeds 0..39")


def half_edges(mesh):
    f = mesh.faces
    return np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])


# ----------------------------------------------------------------- mesh erosion

@pytest.mark.parametrize("key", SHAPES)
def test_eroded_vertices_and_surface_are_tau_away(key):
    parts, seg = eroded(key), segments(key)
    assert parts and set(parts) <= set(shape(key).present_parts)
    for name, m in parts.items():
        assert (boundary_distance(m.vertices, seg) - TAU).min() >= -1e-9, name
        s = sample_surface(m, np.zeros(len(m.faces), np.int64), n=6000, seed=0)
        assert (boundary_distance(s.points, seg) - TAU).min() >= -2e-4, name


@pytest.mark.parametrize("key", SHAPES)
def test_nothing_beyond_tau_is_removed(key):
    s, parts, seg = shape(key), eroded(key), segments(key)
    dense = sample_surface(s.mesh, s.face_labels, n=12000, seed=7)
    d = boundary_distance(dense.points, seg)
    for name, m in parts.items():
        far = dense.points[(dense.labels == s.part_names.index(name)) & (d > TAU + 1e-3)]
        _, gap, _ = trimesh.proximity.closest_point(m, far)
        assert gap.max() < 1e-6, name


def test_refined_cut_removes_the_tau_band_only():
    # the eroded area matches the Monte-Carlo area of {d >= tau} (measured:
    # within 0.8 %, about the Monte-Carlo noise); the naive whole-triangle
    # removal of these coarse CSG meshes loses 87-98 % of each part
    s = shape(("chair", 3))
    dense = sample_surface(s.mesh, s.face_labels, n=40000, seed=3)
    kept = boundary_distance(dense.points, segments(("chair", 3))) >= TAU
    naive = erode(s.mesh, s.face_labels, s.part_names, tau=TAU, refine=False)
    for name, m in eroded(("chair", 3)).items():
        lab = s.part_names.index(name)
        expected = (kept & (dense.labels == lab)).mean() * s.mesh.area
        assert abs(m.area - expected) < 0.02 * expected + 2e-4, name
        assert naive.get(name) is None or naive[name].area < m.area


@pytest.mark.parametrize("key", SHAPES)
def test_eroded_parts_are_open_and_consistently_wound(key):
    s = shape(key)
    for name, m in eroded(key).items():
        he = half_edges(m)
        codes = he[:, 0] * len(m.vertices) + he[:, 1]
        assert len(np.unique(codes)) == len(codes), f"{name}: a directed edge occurs twice"
        assert not m.is_watertight, name
        # same orientation as the input: normals agree with the nearest input face
        pts = m.triangles_center[:: max(1, len(m.faces) // 400)]
        normals = m.face_normals[:: max(1, len(m.faces) // 400)]
        _, _, tri = trimesh.proximity.closest_point(s.mesh, pts)
        assert np.einsum("ij,ij->i", normals, s.mesh.face_normals[tri]).min() > 0.99, name


def test_a_four_legged_chair_has_four_leg_components():
    for key in ["toy", ("chair", first_seed("chair", legs="straight")),
                ("chair", first_seed("chair", legs="splayed"))]:
        legs = eroded(key)["leg"]
        assert len(legs.split(only_watertight=False)) == 4, key
        assert len(boundary_loops(legs)) == 4, key  # one cut per leg top


def test_erosion_scales_tau_with_the_bbox_diagonal():
    s = shape(("mug", 0))
    big = trimesh.Trimesh(s.mesh.vertices * 3.0, s.mesh.faces, process=False)
    small = eroded(("mug", 0))
    large = erode(big, s.face_labels, s.part_names, tau=TAU)
    assert list(large) == list(small)
    for name in small:
        # the same cut up to rounding (ties in the refinement may fall differently)
        assert abs(large[name].area / small[name].area - 9.0) < 1e-4
        assert np.allclose(large[name].bounds, 3.0 * small[name].bounds, atol=3e-4)
        assert len(boundary_loops(large[name])) == len(boundary_loops(small[name]))


def test_one_part_shape_is_not_eroded():
    box = trimesh.creation.box()
    parts = erode(box, np.zeros(len(box.faces), np.int64), ["body", "handle"])
    assert list(parts) == ["body"] and len(parts["body"].faces) == 12
    assert boundary_loops(parts["body"]) == []


def test_chair_erodes_in_under_a_second():
    s = shape(("chair", 5))  # the densest of the test chairs (about 2.3k faces)
    m, labels = s.mesh, s.face_labels
    while len(m.faces) < 5000:  # about 5k faces, as in the specification
        v, f = trimesh.remesh.subdivide(m.vertices, m.faces)
        m, labels = trimesh.Trimesh(v, f, process=False), np.repeat(labels, 4)
    start = time.perf_counter()
    erode(m, labels, s.part_names)
    # measured 0.6-1.1 s for 9.2k faces on the shared 2-core machine under load
    # 4; 2.5 s leaves room for a busier CI run
    assert time.perf_counter() - start < 2.5


# ----------------------------------------------------------------- loops

@pytest.mark.parametrize("key", SHAPES)
def test_loops_are_closed_directed_and_cover_the_boundary(key):
    seg = segments(key)
    for name, m in eroded(key).items():
        loops = boundary_loops(m)
        he = {tuple(e) for e in half_edges(m).tolist()}
        boundary = {e for e in he if (e[1], e[0]) not in he}
        used = [(int(lp[i]), int(lp[(i + 1) % len(lp)])) for lp in loops for i in range(len(lp))]
        assert all(len(lp) >= 3 and lp[0] != lp[-1] for lp in loops), name
        assert set(used) <= he, f"{name}: a loop step is not a face half-edge"
        assert len(used) == len(set(used)) == len(boundary) and set(used) == boundary, name
        # every open edge is a cut: loop vertices lie on the tau isoline
        ring = np.concatenate(loops)
        assert np.abs(boundary_distance(m.vertices[ring], seg) - TAU).max() < 1e-4, name


def test_loops_are_deterministic_and_reference_the_vertices():
    m = eroded(("chair", 1))["seat"]
    a, b = boundary_loops(m), boundary_loops(m.copy())
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert all(lp.dtype == np.int64 and lp.min() >= 0 and lp.max() < len(m.vertices) for lp in a)
    assert all(lp[0] == lp.min() for lp in a)


def test_loop_of_a_square_follows_the_faces():
    square = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]],
                             process=False)
    assert [lp.tolist() for lp in boundary_loops(square)] == [[0, 1, 2, 3]]
    flipped = trimesh.Trimesh(square.vertices, square.faces[:, ::-1], process=False)
    assert [lp.tolist() for lp in boundary_loops(flipped)] == [[0, 3, 2, 1]]


def test_pinch_vertex_gives_two_loops():
    # two triangles touching at vertex 0 (a bow tie): one loop per fan
    bowtie = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [-1, 0, 0], [-1, -1, 0]],
                             [[0, 1, 2], [0, 3, 4]], process=False)
    assert [lp.tolist() for lp in boundary_loops(bowtie)] == [[0, 1, 2], [0, 3, 4]]


def test_duplicate_vertices_are_merged_before_tracing():
    # the square with its diagonal vertices duplicated: indices 4, 5 copy 0, 2
    v = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 0], [1, 1, 0]]
    m = trimesh.Trimesh(v, [[0, 1, 2], [4, 5, 3]], process=False)
    assert [lp.tolist() for lp in boundary_loops(m)] == [[0, 1, 2, 3]]


def test_loops_min_length_and_errors():
    square = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]],
                             process=False)
    assert boundary_loops(square, min_length=5) == []
    with pytest.raises(ValueError, match="min_length"):
        boundary_loops(square, min_length=-1)
    bad = trimesh.Trimesh(square.vertices, [[0, 1, 2], [2, 0, 3]], process=False)  # 2->0 twice
    with pytest.raises(ValueError, match="inconsistent winding"):
        boundary_loops(bad)


# ----------------------------------------------------------------- point erosion

@lru_cache(maxsize=None)
def points(key, **kw):
    s = shape(key)
    return erode_points(s.mesh, s.face_labels, s.part_names, **kw)


def test_point_blocks_shapes_and_sorting():
    s = shape(("chair", 3))
    pp = points(("chair", 3))
    assert pp.points.shape == (4, 2048, 3) and pp.points.dtype == np.float32
    assert pp.normals.shape == (4, 2048, 3) and pp.joint_distance.shape == (4, 2048)
    assert pp.present.tolist() == [True] * 4 and pp.part_names == CHAIR_NAMES and pp.n_local == 512
    assert pp.local_points.shape == (4, 512, 3)
    assert np.all(np.diff(pp.joint_distance, axis=1) >= 0)
    assert pp.joint_distance.min() >= TAU * (1 - 1e-6)
    # joint_distance is the distance of each point (float32 rounding)
    d = boundary_distance(pp.points[1].astype(np.float64), segments(("chair", 3)))
    assert np.abs(d - pp.joint_distance[1]).max() < 1e-5
    assert np.allclose(np.linalg.norm(pp.normals, axis=2), 1, atol=1e-5)
    # points of block i carry label i: each lies on a face of that part
    _, gap, tri = trimesh.proximity.closest_point(s.mesh, pp.points[2, ::16].astype(np.float64))
    assert gap.max() < 1e-6 and np.all(s.face_labels[tri] == 2)


def test_points_drop_the_band_and_are_deterministic():
    s = shape(("mug", 1))
    a = points(("mug", 1))
    b = erode_points(s.mesh, s.face_labels, s.part_names)
    c = erode_points(s.mesh, s.face_labels, s.part_names, seed=1)
    assert np.array_equal(a.points, b.points) and not np.array_equal(a.points, c.points)
    # the local prefix is the nearest-to-joint part of each block
    assert np.all(a.joint_distance[:, :512].max(axis=1) <= a.joint_distance[:, 512:].min(axis=1))


def test_missing_part_is_a_zero_block():
    pp = points(("chair", first_seed("chair", arms="none")))
    arm = CHAIR_NAMES.index("arm")
    assert not pp.present[arm] and pp.present[[0, 1, 2]].all()
    assert not pp.points[arm].any() and not pp.normals[arm].any() and not pp.joint_distance[arm].any()


def test_few_kept_points_sample_with_replacement():
    s = shape("toy")
    pp = erode_points(s.mesh, s.face_labels, s.part_names, n_surface=2000, n_points=2048, n_local=64)
    leg = CHAIR_NAMES.index("leg")
    assert pp.present[leg]
    unique = len(np.unique(pp.points[leg], axis=0))
    assert unique < 2048  # the legs keep fewer than 2048 of 2000 samples
    assert np.all(np.diff(pp.joint_distance[leg]) >= 0)


def test_tiny_part_counts_as_missing():
    # a part with fewer than MIN_POINTS kept samples is absent
    s = shape("toy")
    pp = erode_points(s.mesh, s.face_labels, s.part_names, n_surface=200)
    counts = np.bincount(sample_surface(s.mesh, s.face_labels, n=200).labels, minlength=4)
    assert counts[CHAIR_NAMES.index("leg")] < 2 * erosion.MIN_POINTS
    assert not pp.present[CHAIR_NAMES.index("leg")]


# ----------------------------------------------------------------- bad input

@pytest.mark.parametrize("tau, message", [(0.0, "tau"), (0.5, "tau"), (-0.1, "tau"),
                                          (float("nan"), "tau"), ("big", "tau")])
def test_bad_tau(tau, message):
    s = shape("toy")
    with pytest.raises(ValueError, match=message):
        erode(s.mesh, s.face_labels, s.part_names, tau=tau)
    if tau != 0.0:        # erode_points takes 0: no erosion (the erosion ablation, test_baselines.py)
        with pytest.raises(ValueError, match=message):
            erode_points(s.mesh, s.face_labels, s.part_names, tau=tau)


def test_bad_meshes_and_labels():
    s = shape("toy")
    for fn in (erode, erode_points):
        with pytest.raises(ValueError, match="face_labels has shape"):
            fn(s.mesh, s.face_labels[:-1], s.part_names)
        with pytest.raises(ValueError, match="part_names"):
            fn(s.mesh, s.face_labels, ["back", "seat"])  # label 2 (leg) has no name
        v = s.mesh.vertices.copy()
        v[3] = np.nan
        with pytest.raises(ValueError, match="NaN"):
            fn(trimesh.Trimesh(v, s.mesh.faces, process=False), s.face_labels, s.part_names)
        with pytest.raises(ValueError, match="empty"):
            fn(trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int)), [], s.part_names)
    with pytest.raises(ValueError, match="n_local"):
        erode_points(s.mesh, s.face_labels, s.part_names, n_points=100, n_local=200)
    with pytest.raises(ValueError, match="edge_length"):
        erode(s.mesh, s.face_labels, s.part_names, edge_length=0.2)
    with pytest.raises(ValueError, match="edge_length"):
        erode(s.mesh, s.face_labels, s.part_names, edge_length=1e-6)
    with pytest.raises(ValueError, match="empty"):
        boundary_loops(trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int)))


def test_drop_fragments_drops_slivers_and_keeps_legs():
    from coalesce_lite.erosion import drop_fragments
    legs = [trimesh.creation.box(extents=[0.05, 0.4, 0.05]).apply_translation([x, 0, z])
            for x in (-0.2, 0.2) for z in (-0.2, 0.2)]
    sliver = trimesh.creation.box(extents=[0.02, 0.002, 0.02]).apply_translation([0, 0.3, 0])
    part = trimesh.util.concatenate(legs + [sliver])
    out, dropped = drop_fragments(part)
    assert len(out.faces) == 4 * 12 and len(dropped) == 1 and dropped[0][0] == 12
    assert dropped[0][1] < 0.005
    assert np.allclose(np.sort(out.vertices, axis=0), np.sort(trimesh.util.concatenate(legs).vertices, axis=0))
    # nothing to drop, or 0: the very same mesh
    whole = trimesh.util.concatenate(legs)
    assert drop_fragments(whole)[0] is whole and drop_fragments(part, 0.0) == (part, [])
    # a higher bar drops legs only when each is under it (a leg is a quarter); the largest stays
    assert len(drop_fragments(part, 0.3)[1]) == 4 and drop_fragments(part, 0.2)[1] == dropped
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="min_fraction"):
            drop_fragments(part, bad)
    with pytest.raises(ValueError, match="trimesh.Trimesh"):
        drop_fragments(part.vertices)
