"""Light field distance (coalesce_lite.lightfield): geometry, descriptors, and the distance's behaviour."""
import numpy as np
import pytest
import trimesh

import data_gen
from coalesce_lite import lightfield as lf
from coalesce_lite.metrics import light_field_distance
from conftest import sine_warped


def transformed(mesh, rotation=np.eye(3), scale=1.0, shift=(0.0, 0.0, 0.0)):
    out = mesh.copy()
    out.vertices = scale * out.vertices @ np.asarray(rotation).T + np.asarray(shift)
    return out




@pytest.fixture(scope="module")
def chair_lfd(chair):
    return lf.light_field_descriptor(chair)


def test_dodecahedron_geometry():
    verts, views = lf.dodecahedron_vertices(), lf.dodecahedron_views()
    assert verts.shape == (20, 3) and np.allclose(np.linalg.norm(verts, axis=1), 1)
    assert views.shape == (10, 3)
    cos = views @ views.T
    assert cos[~np.eye(10, dtype=bool)].min() > -0.99  # no two views opposite
    rots = lf.dodecahedron_rotations()
    assert rots.shape == (60, 3, 3) and np.allclose(rots[0], np.eye(3))
    assert np.allclose(rots @ rots.transpose(0, 2, 1), np.eye(3)) and np.allclose(np.linalg.det(rots), 1)
    # a group: every product is again one of the 60 rotations
    prod = np.einsum("aij,bjk->abik", rots, rots).reshape(-1, 1, 9)
    assert np.abs(prod - rots.reshape(1, 60, 9)).max(-1).min(-1).max() < 1e-9
    perms = lf.view_permutations()
    assert perms.shape == (60, 10) and len({tuple(p) for p in perms}) == 60
    assert all(sorted(p) == list(range(10)) for p in perms)
    # rotation g sends view i to +-view perm[g, i]
    moved = np.einsum("gij,vj->gvi", rots, views)
    assert np.allclose(np.abs(np.einsum("gvi,gvi->gv", moved, views[perms])), 1)


def test_descriptor_invariances():
    c = (np.arange(128) + 0.5 - 64) / 64
    x, y = np.meshgrid(c, c)
    disk, square = np.hypot(x, y) <= 1, (np.abs(x) < 0.5) & (np.abs(y) < 0.5)
    triangle = np.tril(square)
    # a full disk is orthogonal to every Zernike polynomial but Z_00 (measured max 0.019);
    # its contour has constant radius (Fourier max measured 4e-4)
    assert lf.zernike_descriptor(disk).max() < 0.04
    assert lf.fourier_descriptor(disk).max() < 0.005
    # a square's centroid distance repeats four times: F_4 dominates (measured 0.075, next 0.016)
    f = lf.fourier_descriptor(square)[0]
    assert f.argmax() == 3 and f[3] > 3 * np.delete(f, 3).max()
    rnd = np.random.default_rng(0).random((128, 128)) < 0.3
    z = lf.zernike_descriptor(rnd)
    assert z.shape == (1, 35)
    # rotation by 90 degrees and mirroring map pixel centres onto pixel centres: equal to rounding
    assert np.allclose(z, lf.zernike_descriptor(np.rot90(rnd)), atol=1e-12)
    assert np.allclose(z, lf.zernike_descriptor(rnd[:, ::-1]), atol=1e-12)
    # contour resampling starts elsewhere after a rotation (measured 2e-6)
    assert np.abs(lf.fourier_descriptor(triangle) - lf.fourier_descriptor(np.rot90(triangle))).max() < 1e-4
    assert np.all(lf.fourier_descriptor(np.zeros((32, 32), bool)) == 0)


def test_identical_and_deterministic(chair, chair_lfd):
    again = lf.light_field_descriptor(chair.copy())
    assert np.array_equal(again.silhouettes, chair_lfd.silhouettes)  # renders are bit-identical
    assert chair_lfd.silhouettes.shape == (10, 10, 128, 128)
    area = chair_lfd.silhouettes.mean(axis=(2, 3))
    assert 0.05 < area.min() and area.max() < 0.5  # never empty, never cut off (measured 0.127-0.236)
    assert lf.light_field_distance(chair_lfd, again) == 0.0
    # scale and translation are normalised away exactly (measured 0.0)
    moved = lf.light_field_descriptor(transformed(chair, scale=2.5, shift=(0.3, -1.0, 2.0)))
    assert lf.light_field_distance(chair_lfd, moved) < 1e-6


def test_dodecahedron_symmetry_leaves_it_almost_unchanged(chair, chair_lfd):
    rots = lf.dodecahedron_rotations()
    near = [lf.light_field_distance(chair_lfd, lf.light_field_descriptor(transformed(chair, rots[k])))
            for k in (7, 20, 45)]
    # measured 0.82, 0.23, 0.85 (in-plane rasterisation differences); the paper's smallest
    # warp gives 1.8 and another chair 12-14
    assert max(near) < 1.3
    assert light_field_distance(chair_lfd, sine_warped(chair, 0.02)) > 1.5 * max(near)


def test_grows_with_deformation(chair, chair_lfd):
    values = [lf.light_field_distance(chair_lfd, lf.light_field_descriptor(sine_warped(chair, a)))
              for a in (0.02, 0.05, 0.1, 0.2)]
    # measured 1.81, 4.01, 6.71, 11.32: each step at least 1.5x the previous
    assert np.all(np.array(values[1:]) > 1.5 * np.array(values[:-1]))
    other = lf.light_field_distance(chair_lfd, data_gen.generate("chair", 1).mesh)
    mug = lf.light_field_distance(chair_lfd, data_gen.generate("mug", 0).mesh)
    assert values[-1] < other < mug  # measured 11.3 < 14.0 < 18.0


def test_bad_input(chair, chair_lfd):
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    nan = chair.copy()
    nan.vertices[3] = np.nan
    with pytest.raises(ValueError, match="empty"):
        lf.light_field_descriptor(empty)
    with pytest.raises(ValueError, match="NaN"):
        light_field_distance(chair_lfd, nan)
    with pytest.raises(ValueError, match="Trimesh"):
        light_field_distance(chair_lfd, trimesh.PointCloud(chair.vertices))
    with pytest.raises(ValueError, match="Trimesh"):
        lf.light_field_descriptor("chair.obj")
    flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(ValueError, match="zero surface area"):
        lf.light_field_descriptor(flat)
    other_seed = lf.light_field_descriptor(trimesh.creation.box(), n_rotations=10, seed=1)
    with pytest.raises(ValueError, match="camera rotations"):
        lf.light_field_distance(chair_lfd, other_seed)
    with pytest.raises(ValueError, match="silhouettes"):
        lf.zernike_descriptor(np.zeros((3, 8, 8)))
