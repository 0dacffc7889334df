"""Surface samples, segmentation boundaries and exact boundary distances."""
import numpy as np
import pytest
import trimesh

import data_gen
from coalesce_lite import surface
from coalesce_lite.surface import (boundary_distance, point_segment_distance, sample_surface,
                                   segmentation_boundary)


def brute(points, segments):
    """Reference: every point against every segment, one point at a time."""
    return np.array([point_segment_distance(q[None], segments[:, 0], segments[:, 1]).min()
                     for q in np.asarray(points, dtype=float)])


@pytest.fixture(scope="module")
def chair():
    return data_gen.generate("chair", 3)


def halves_box():
    box = trimesh.creation.box((2.0, 1.0, 1.0))
    return box, (box.triangles_center[:, 0] > 0).astype(np.int64)


# ----------------------------------------------------------------- sampling

def test_samples_are_deterministic_and_seeded(chair):
    a = sample_surface(chair.mesh, chair.face_labels, n=5000, seed=4)
    b = sample_surface(chair.mesh, chair.face_labels, n=5000, seed=4)
    c = sample_surface(chair.mesh, chair.face_labels, n=5000, seed=5)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.face_index, b.face_index)
    assert not np.allclose(a.points, c.points)
    assert a.points.shape == (5000, 3) and a.normals.shape == (5000, 3)
    assert a.labels.shape == (5000,) and a.labels.dtype == np.int64 and a.points.dtype == np.float64
    assert len(sample_surface(chair.mesh, chair.face_labels).points) == 16384  # the default


def test_samples_lie_on_their_faces_with_their_labels_and_normals(chair):
    m = chair.mesh
    s = sample_surface(m, chair.face_labels, n=4000, seed=0)
    assert np.array_equal(s.labels, chair.face_labels[s.face_index])
    assert np.allclose(s.normals, m.face_normals[s.face_index])
    # distance to the face's plane ~ 0 and barycentric coordinates in [0, 1]
    tri = m.triangles[s.face_index]
    plane = np.einsum("ij,ij->i", s.points - tri[:, 0], m.face_normals[s.face_index])
    assert np.abs(plane).max() < 1e-12
    bary = trimesh.triangles.points_to_barycentric(tri, s.points)
    assert bary.min() > -1e-9 and bary.max() < 1 + 1e-9


def test_samples_are_area_weighted(chair):
    m, labels = chair.mesh, chair.face_labels
    s = sample_surface(m, labels, n=20000, seed=1)
    area = np.bincount(labels, weights=m.area_faces, minlength=4) / m.area
    frac = np.bincount(s.labels, minlength=4) / len(s.labels)
    # stratified sampling: per-label fractions match the area fractions closely
    # (measured max error 3.4e-5 over parts; a plain multinomial would give ~3e-3)
    assert np.abs(frac - area).max() < 2e-3


def test_sample_surface_rejects_bad_input(chair):
    with pytest.raises(ValueError, match="n must be a positive integer"):
        sample_surface(chair.mesh, chair.face_labels, n=0)
    with pytest.raises(ValueError, match="seed"):
        sample_surface(chair.mesh, chair.face_labels, seed=-1)
    with pytest.raises(ValueError, match="one label per face"):
        sample_surface(chair.mesh, chair.face_labels[:-1])


# ----------------------------------------------------------------- boundary

def test_boundary_of_a_box_cut_in_halves():
    box, labels = halves_box()
    seg = segmentation_boundary(box, labels)
    # reference: trimesh's own face adjacency (a closed box: 2 faces per edge)
    pairs = box.face_adjacency
    expected = int((labels[pairs[:, 0]] != labels[pairs[:, 1]]).sum())
    assert seg.shape == (expected, 2, 3) and expected > 0
    assert segmentation_boundary(box, np.zeros(len(box.faces), np.int64)).shape == (0, 2, 3)


def test_boundary_edges_separate_labels_on_a_chair(chair):
    m, labels = chair.mesh, chair.face_labels
    seg = segmentation_boundary(m, labels)
    assert seg.ndim == 3 and seg.shape[1:] == (2, 3) and len(seg) > 10
    # every segment is a mesh edge whose faces carry different labels
    lookup = {tuple(v): i for i, v in enumerate(m.vertices)}
    edge_labels = {}
    for fi, face in enumerate(m.faces):
        for k in range(3):
            e = tuple(sorted((int(face[k]), int(face[(k + 1) % 3]))))
            edge_labels.setdefault(e, set()).add(int(labels[fi]))
    found = {tuple(sorted((lookup[tuple(a)], lookup[tuple(b)]))) for a, b in seg}
    assert len(found) == len(seg)
    assert found == {e for e, labs in edge_labels.items() if len(labs) > 1}


def test_boundary_ignores_duplicated_seam_vertices():
    box, labels = halves_box()
    split = trimesh.Trimesh(box.triangles.reshape(-1, 3), np.arange(3 * len(box.faces)).reshape(-1, 3),
                            process=False)  # every face with its own three vertices
    a = segmentation_boundary(box, labels)
    b = segmentation_boundary(split, labels)
    assert len(a) == len(b)
    assert np.allclose(np.sort(a.reshape(len(a), -1), axis=0), np.sort(b.reshape(len(b), -1), axis=0))


# ----------------------------------------------------------------- distances

@pytest.mark.parametrize("n_seg", [1, 40, 3000])
@pytest.mark.parametrize("brute_limit", [0, 10 ** 6])
def test_boundary_distance_equals_brute_force(n_seg, brute_limit, monkeypatch):
    # both code paths: the KD-tree candidates (limit 0) and the chunked brute force
    monkeypatch.setattr(surface, "BRUTE_FORCE_SEGMENTS", brute_limit)
    rng = np.random.default_rng(n_seg)
    start = rng.random((n_seg, 3))
    seg = np.stack([start, start + rng.normal(scale=rng.choice([0.01, 0.3], n_seg)[:, None],
                                              size=(n_seg, 3))], axis=1)
    seg[0, 1] = seg[0, 0]  # a zero-length segment is a point
    on = seg[:20]
    q = np.concatenate([rng.random((1500, 3)) * 3 - 1,       # near and far
                        on[:, 0], 0.5 * (on[:, 0] + on[:, 1])])  # on segments
    d = boundary_distance(q, seg)
    ref = brute(q, seg)
    assert np.abs(d - ref).max() < 1e-12   # measured 0 to 1e-16
    assert np.all(d[-2 * len(on):] < 1e-12)


def test_boundary_distance_on_real_boundary_points(chair, monkeypatch):
    monkeypatch.setattr(surface, "BRUTE_FORCE_SEGMENTS", 0)
    seg = segmentation_boundary(chair.mesh, chair.face_labels)
    s = sample_surface(chair.mesh, chair.face_labels, n=1500, seed=2)
    assert np.abs(boundary_distance(s.points, seg) - brute(s.points, seg)).max() < 1e-12


def test_boundary_distance_edge_cases():
    seg = np.array([[[0.0, 0, 0], [1, 0, 0]]])
    assert np.allclose(boundary_distance([[0.5, 2, 0], [-3, 0, 4], [2, 0, 0]], seg), [2, 5, 1])
    assert np.all(np.isinf(boundary_distance(np.ones((4, 3)), np.zeros((0, 2, 3)))))
    assert boundary_distance(np.zeros((0, 3)), seg).shape == (0,)
    with pytest.raises(ValueError, match="segments must have shape"):
        boundary_distance(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        boundary_distance([[np.nan, 0, 0]], seg)
    with pytest.raises(ValueError, match="segments contain NaN"):
        boundary_distance([[0, 0, 0]], np.full((1, 2, 3), np.inf))
