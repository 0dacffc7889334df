"""Chamfer distance (coalesce_lite.metrics.chamfer_distance) against brute force and the paper's scale."""
import numpy as np
import pytest
import trimesh

import data_gen
from coalesce_lite.metrics import _chamfer_points, chamfer_distance
from conftest import sine_warped


def brute_force(a, b):
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    return d2.min(axis=1).mean() + d2.min(axis=0).mean()




def test_points_match_brute_force():
    rng = np.random.default_rng(0)
    for n, m in ((1, 7), (50, 80), (300, 200)):
        a, b = rng.normal(size=(n, 3)), rng.normal(size=(m, 3)) + 0.3
        # cKDTree is exact: agreement to rounding (measured relative difference below 1e-15)
        assert chamfer_distance(a, b) == pytest.approx(brute_force(a, b), rel=1e-12)


def test_mesh_samples_match_brute_force(chair):
    box = trimesh.creation.box(extents=(0.5, 0.4, 0.3))
    a, b = _chamfer_points(chair, "a", 500, 3), _chamfer_points(box, "b", 500, 3)
    assert chamfer_distance(chair, box, n_points=500, seed=3) == pytest.approx(brute_force(a, b), rel=1e-12)
    # the samples lie on the surface (distance 0 up to rounding) and are spread over it
    _, dist, _ = trimesh.proximity.closest_point(box, b)
    assert dist.max() < 1e-9
    assert np.ptp(b, axis=0) == pytest.approx([0.5, 0.4, 0.3], abs=0.05)


def test_identical_zero_symmetric_and_seeded(chair):
    other = data_gen.generate("chair", 1).mesh
    assert chamfer_distance(chair, chair.copy()) == 0.0
    assert chamfer_distance(chair, other) == chamfer_distance(other, chair)
    assert chamfer_distance(chair, other, seed=5) == chamfer_distance(chair, other, seed=5)


def test_magnitude_matches_the_paper(chair):
    # The paper's warp of amplitude 0.02 moves a chair by CD x 10^3 = 0.191 (measured);
    # the paper's chair numbers are 0.18-0.74: the same convention and scale.
    values = [chamfer_distance(chair, sine_warped(chair, a)) * 1e3 for a in (0.005, 0.01, 0.02, 0.05)]
    assert np.all(np.diff(values) > 0)  # measured 0.028, 0.076, 0.191, 0.576
    assert 0.12 < values[2] < 0.3
    # sampling floor: independent 4096-point samples of one chair, measured 0.146 (x 10^3)
    a, b = _chamfer_points(chair, "a", 4096, 1), _chamfer_points(chair, "b", 4096, 2)
    assert 0.07 < chamfer_distance(a, b) * 1e3 < 0.3
    # a different chair is far away (measured 8.7)
    assert chamfer_distance(chair, data_gen.generate("chair", 1).mesh) * 1e3 > 3.0


def test_bad_input(chair):
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    nan = chair.copy()
    nan.vertices[0] = np.nan
    with pytest.raises(ValueError, match="empty"):
        chamfer_distance(empty, chair)
    with pytest.raises(ValueError, match="NaN"):
        chamfer_distance(chair, nan)
    with pytest.raises(ValueError, match="trimesh.Trimesh"):
        chamfer_distance([[0, 0, 0]], chair)
    with pytest.raises(ValueError, match="n_points"):
        chamfer_distance(chair, chair, n_points=0)
    with pytest.raises(ValueError, match="shape"):
        chamfer_distance(np.zeros((4, 2)), chair)
    with pytest.raises(ValueError, match="no points"):
        chamfer_distance(np.zeros((0, 3)), chair)
