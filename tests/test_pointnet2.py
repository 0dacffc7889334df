"""PointNet++ building blocks against brute force, and the encoders' contracts."""
import math

import numpy as np
import pytest
import torch

from coalesce_lite.nn.pointnet2 import (
    ENCODER_SPECS, PointNet2Encoder, SASpec, SetAbstraction, ball_query, farthest_point_sample,
    group_points, make_encoder)


def cloud(b, n, seed=0, dtype=torch.float32):
    g = torch.Generator().manual_seed(seed)
    xyz = torch.rand(b, n, 3, generator=g, dtype=dtype) - 0.5
    normals = torch.nn.functional.normalize(torch.randn(b, n, 3, generator=g, dtype=dtype), dim=-1)
    return xyz, normals


def fps_numpy(x, m):
    """Textbook farthest point sampling of one (N, 3) array, starting at point 0."""
    idx, nearest = [0], np.full(len(x), np.inf, dtype=x.dtype)
    for _ in range(m - 1):
        nearest = np.minimum(nearest, ((x - x[idx[-1]]) ** 2).sum(-1))
        idx.append(int(np.argmax(nearest)))
    return idx


def ball_numpy(x, c, r, k):
    """Per centre: the k lowest indices with distance <= r, padded with the first; nearest if none."""
    out = []
    for ci in c:
        d = np.sqrt(((x - ci) ** 2).sum(-1))
        inside = list(np.flatnonzero(d <= r)[:k]) or [int(np.argmin(d))]
        out.append(inside + [inside[0]] * (k - len(inside)))
    return np.array(out)


# --- farthest point sampling -------------------------------------------------------------

@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fps_matches_brute_force(dtype):
    xyz, _ = cloud(3, 700, seed=1, dtype=dtype)
    got = farthest_point_sample(xyz, 64)
    assert got.shape == (3, 64) and got.dtype == torch.long
    for b in range(3):
        assert got[b].tolist() == fps_numpy(xyz[b].numpy(), 64)


def test_fps_spreads_points_more_than_random():
    xyz, _ = cloud(1, 2048, seed=2)
    pick = farthest_point_sample(xyz, 128)[0]
    assert len(set(pick.tolist())) == 128 and pick[0] == 0
    rand = torch.randperm(2048, generator=torch.Generator().manual_seed(0))[:128]

    def min_gap(i):
        d = torch.cdist(xyz[0, i], xyz[0, i]) + torch.eye(len(i)) * 10
        return d.min().item()
    # measured: FPS 0.174, random subset 0.0215 (8.1x); require 5x
    assert min_gap(pick) > 5 * min_gap(rand)


def test_fps_all_points_and_duplicates():
    xyz = torch.tensor([[[0., 0, 0], [1, 0, 0], [1, 0, 0], [0, 1, 0]]])
    assert sorted(farthest_point_sample(xyz, 4)[0].tolist()) == [0, 1, 2, 3]
    assert farthest_point_sample(xyz, 2)[0].tolist() == [0, 1]     # tie -> lowest index


@pytest.mark.parametrize("m, match", [(5, "need n_points >= m"), (0, "positive int"), (2.0, "positive int")])
def test_fps_bad_m(m, match):
    with pytest.raises(ValueError, match=match):
        farthest_point_sample(torch.rand(1, 4, 3), m)


# --- ball query and grouping --------------------------------------------------------------

@pytest.mark.parametrize("r, k", [(0.1, 16), (0.25, 32), (math.inf, 8)])
def test_ball_query_matches_brute_force(r, k):
    xyz, _ = cloud(2, 500, seed=3, dtype=torch.float64)
    centers = torch.cat([xyz[:, :20], torch.rand(2, 5, 3, dtype=torch.float64) - 0.5], dim=1)
    got = ball_query(xyz, centers, r, k)
    assert got.shape == (2, 25, k) and got.dtype == torch.long
    for b in range(2):
        np.testing.assert_array_equal(got[b].numpy(), ball_numpy(xyz[b].numpy(), centers[b].numpy(), r, k))


def test_ball_query_neighbour_sets_and_padding():
    xyz, _ = cloud(1, 400, seed=4, dtype=torch.float64)
    got = ball_query(xyz, xyz[:, :50], 0.12, 64)[0]
    d = torch.cdist(xyz[0, :50], xyz[0])
    for i in range(50):
        inside = set(torch.nonzero(d[i] <= 0.12).flatten().tolist())
        row = got[i].tolist()
        assert i in inside and set(row) <= inside
        if len(inside) <= 64:      # every neighbour kept, the rest of the row repeats the first
            n_in = len(inside)
            assert set(row) == inside and row[n_in:] == [row[0]] * (64 - n_in)
            assert row[:n_in] == sorted(inside)


def test_ball_query_empty_ball_and_k_over_n():
    xyz = torch.tensor([[[0., 0, 0], [0.1, 0, 0], [1, 0, 0]]])
    far = torch.tensor([[[5., 0, 0]]])
    assert ball_query(xyz, far, 0.5, 2).tolist() == [[[2, 2]]]            # none inside: nearest point
    assert ball_query(xyz, xyz[:, :1], 0.5, 5).tolist() == [[[0, 1, 0, 0, 0]]]


def test_ball_query_bad_input():
    xyz = torch.rand(2, 10, 3)
    with pytest.raises(ValueError, match="radius"):
        ball_query(xyz, xyz, 0.0, 4)
    with pytest.raises(ValueError, match="k must"):
        ball_query(xyz, xyz, 0.1, 0)
    with pytest.raises(ValueError, match="batch size"):
        ball_query(xyz, xyz[:1], 0.1, 4)
    with pytest.raises(ValueError, match="centers must have shape"):
        ball_query(xyz, xyz[..., :2], 0.1, 4)


def test_group_points_gathers_per_batch_and_passes_gradients():
    pts = torch.rand(2, 7, 4, requires_grad=True)
    idx = torch.tensor([[[6, 0], [6, 6]], [[1, 2], [3, 3]]])
    out = group_points(pts, idx)
    assert out.shape == (2, 2, 2, 4)
    assert torch.equal(out[1, 0, 1], pts[1, 2]) and torch.equal(out[0, 1, 0], pts[0, 6])
    out.sum().backward()
    assert pts.grad[0, 6].tolist() == [3.0] * 4 and pts.grad[1, 3].tolist() == [2.0] * 4


# --- set abstraction and encoders ---------------------------------------------------------

def test_set_abstraction_shapes_and_centres():
    torch.manual_seed(0)
    xyz, normals = cloud(2, 300, seed=5)
    sa = SetAbstraction(40, 0.2, 16, [8, 12], in_features=3)
    new_xyz, feats = sa(xyz, normals)
    assert new_xyz.shape == (2, 40, 3) and feats.shape == (2, 40, 12)
    assert torch.equal(new_xyz, group_points(xyz, farthest_point_sample(xyz, 40)))
    assert (feats >= 0).all()                                   # max-pooled ReLU outputs
    g_xyz, g = SetAbstraction(None, math.inf, None, [16], in_features=12)(new_xyz, feats)
    assert g_xyz.shape == (2, 1, 3) and g.shape == (2, 1, 16)
    _, f0 = SetAbstraction(10, 0.3, 8, [5], in_features=0)(xyz, None)
    assert f0.shape == (2, 10, 5)


def test_set_abstraction_is_translation_invariant_locally():
    torch.manual_seed(0)
    xyz, normals = cloud(1, 200, seed=6, dtype=torch.float64)
    sa = SetAbstraction(20, 0.3, 16, [8, 8], in_features=3).double()
    _, a = sa(xyz, normals)
    _, b = sa(xyz + torch.tensor([0.5, -2.0, 1.0], dtype=torch.float64), normals)
    assert torch.allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("config", ["lite", "paper"])
def test_specs_and_encoder_shapes(config):
    for kind, n in (("A", 2048), ("B", 2048), ("C", 512)):
        enc = make_encoder(kind, config, seed=0)
        assert enc.out_dim == 128 and enc.specs == ENCODER_SPECS[config][kind]
        xyz, normals = cloud(1, n, seed=7)
        with torch.no_grad():
            out = enc(xyz, normals)
        assert out.shape == (1, 128) and out.dtype == torch.float32 and torch.isfinite(out).all()


def test_paper_specs_are_the_supplement():
    p = ENCODER_SPECS["paper"]
    assert p["A"][:2] == (SASpec(256, 0.2, 128, (64, 64, 128)), SASpec(128, 0.4, 128, (128, 128, 128)))
    assert [s.radius for s in p["B"][:2]] == [0.1, 0.2] and p["B"][0].widths == (64, 64, 128)
    assert p["C"][:2] == (SASpec(256, 0.05, 128, (32, 32, 64)), SASpec(128, 0.1, 128, (64, 64, 128)))
    for kind in "ABC":
        assert p[kind][2] == SASpec(None, math.inf, None, (128, 128, 128))
        assert [s.radius for s in ENCODER_SPECS["lite"][kind]] == [s.radius for s in p[kind]]


def test_encoder_deterministic_and_seeded_without_touching_global_rng():
    xyz, normals = cloud(2, 600, seed=8)
    torch.manual_seed(123)
    before = torch.rand(3)
    torch.manual_seed(123)
    a, b = make_encoder("C", "lite", seed=4), make_encoder("C", "lite", seed=4)
    assert torch.equal(torch.rand(3), before)                   # seed= forks the generator
    with torch.no_grad():
        out = a(xyz, normals)
        assert torch.equal(out, a(xyz, normals)) and torch.equal(out, b(xyz, normals))
        assert not torch.equal(out, make_encoder("C", "lite", seed=5)(xyz, normals))


def test_encoder_gradients_reach_every_weight_and_the_input():
    xyz, normals = cloud(2, 512, seed=9)
    xyz.requires_grad_(True)
    normals.requires_grad_(True)
    enc = make_encoder("C", "lite", seed=0)
    enc(xyz, normals).pow(2).sum().backward()
    for name, p in enc.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert xyz.grad.abs().sum() > 0 and normals.grad.abs().sum() > 0


def test_encoder_float64_and_device():
    enc = make_encoder("C", "lite", seed=0, device="cpu").double()
    assert all(p.device.type == "cpu" for p in enc.parameters())
    xyz, normals = cloud(1, 512, seed=10, dtype=torch.float64)
    assert enc(xyz, normals).dtype == torch.float64


def test_encoder_errors():
    enc = make_encoder("C", "lite", seed=0)
    xyz, normals = cloud(2, 512, seed=11)
    with pytest.raises(ValueError, match="at least 128 points"):
        enc(xyz[:, :100], normals[:, :100])
    with pytest.raises(ValueError, match=r"xyz must have shape \(B, N, 3\)"):
        enc(xyz[0], normals[0])
    with pytest.raises(ValueError, match="normals must have shape"):
        enc(xyz, normals[:, :10])
    with pytest.raises(ValueError, match="normals must have shape"):
        enc(xyz, None)
    bad = xyz.clone()
    bad[1, 3, 0] = float("nan")
    with pytest.raises(ValueError, match="xyz contains NaN"):
        enc(bad, normals)
    bad = normals.clone()
    bad[0, 0, 2] = float("inf")
    with pytest.raises(ValueError, match="normals contains NaN"):
        enc(xyz, bad)
    with pytest.raises(ValueError, match="unknown encoder kind"):
        make_encoder("D")
    with pytest.raises(ValueError, match="unknown encoder config"):
        make_encoder("A", "huge")
    with pytest.raises(ValueError, match="end with a global layer"):
        PointNet2Encoder([SASpec(16, 0.1, 8, (8,))])
    with pytest.raises(ValueError, match="must not grow"):
        PointNet2Encoder([SASpec(16, 0.1, 8, (8,)), SASpec(32, 0.2, 8, (8,)), SASpec(None, math.inf, None, (8,))])
    with pytest.raises(ValueError, match="n_centers=32 points"):
        SetAbstraction(32, 0.1, 8, [8], in_features=0)(xyz[:, :20], None)


def test_encoder_on_degenerate_cloud_is_finite():
    # a missing part may reach the encoder as all-zero points: FPS must still pick distinct
    # indices and the output must stay finite
    enc = make_encoder("B", "lite", seed=0)
    xyz = torch.zeros(1, 2048, 3)
    assert len(set(farthest_point_sample(xyz, 128)[0].tolist())) == 128
    with torch.no_grad():
        assert torch.isfinite(enc(xyz, torch.zeros(1, 2048, 3))).all()


def test_reuse_farthest_points_is_exact_under_scale_and_translation():
    """FPS picks do not change under a uniform scale and a translation: reusing them changes nothing."""
    from coalesce_lite.nn.pointnet2 import PointNet2Encoder, ENCODER_SPECS, farthest_point_sample, \
        reuse_farthest_points
    torch.manual_seed(0)
    enc = PointNet2Encoder(ENCODER_SPECS["lite"]["A"])
    xyz, nrm = torch.rand(1, 2048, 3), torch.rand(1, 2048, 3)
    moved = 1.07 * xyz + torch.tensor([0.02, -0.01, 0.03])
    assert torch.equal(farthest_point_sample(xyz, 512), farthest_point_sample(moved, 512))
    with reuse_farthest_points():
        enc(xyz, nrm)
        reused = enc(moved, nrm)
    assert torch.equal(reused, enc(moved, nrm))
    # a different cloud is not a scaled copy: inside the block it gets the first cloud's picks
    other = torch.rand(1, 2048, 3)
    with reuse_farthest_points():
        enc(xyz, nrm)
        wrong = enc(other, nrm)
    assert not torch.allclose(wrong, enc(other, nrm))


def _encode_with_grads(enc, xyz, nrm):
    """Output and weight gradients of one forward/backward (for exact comparisons)."""
    enc.zero_grad()
    out = enc(xyz, nrm)
    (out ** 2).sum().backward()
    return out.detach(), [p.grad.clone() for p in enc.parameters()]


def test_index_cache_is_exact_in_any_batch():
    """Cached indices give bit-identical outputs and gradients, whatever the batch composition."""
    from coalesce_lite.nn.pointnet2 import IndexCache, cache_indices
    g = torch.Generator().manual_seed(0)
    enc = make_encoder("B", "lite", seed=0)
    xyz = torch.rand(5, 2048, 3, generator=g) - 0.5
    nrm = torch.nn.functional.normalize(torch.randn(5, 2048, 3, generator=g), dim=-1)
    batches = [[0, 1, 2], [2, 0], [4, 1, 3, 2], [3, 3]]       # hits, new rows, a row twice
    want = [_encode_with_grads(enc, xyz[b], nrm[b]) for b in batches]
    cache = IndexCache()
    with cache_indices(cache) as active:
        assert active is cache
        got = [_encode_with_grads(enc, xyz[b], nrm[b]) for b in batches]
    for (out_w, grads_w), (out_g, grads_g) in zip(want, got):
        assert torch.equal(out_w, out_g)
        assert all(torch.equal(a, b) for a, b in zip(grads_w, grads_g))
    # two local layers; rows 0-2, then 4 and 3 computed once each, everything else looked up
    assert (cache.misses, cache.hits, len(cache)) == (2 * 5, 2 * (2 + 4 + 2 - 2), 2 * 5)
    # lite B: 128 x (1 + 32) + 32 x (1 + 32) numbers per cloud, int16 (2 bytes)
    assert cache.nbytes == 5 * 2 * (128 * 33 + 32 * 33)
    xyz64, nrm64 = xyz[:2].double(), nrm[:2].double()        # another dtype: its own entries
    with cache_indices(cache):
        out64 = enc.double()(xyz64, nrm64)
    assert torch.equal(out64, enc(xyz64, nrm64)) and len(cache) == 2 * 7


def test_index_cache_never_serves_stale_indices():
    """A changed cloud (even by one ulp, in place, same tensor and shape) is a miss, never a stale hit."""
    from coalesce_lite.nn.pointnet2 import IndexCache, cache_indices
    g = torch.Generator().manual_seed(1)
    enc = make_encoder("C", "lite", seed=0)
    xyz = torch.rand(2, 512, 3, generator=g) - 0.5
    nrm = torch.nn.functional.normalize(torch.randn(2, 512, 3, generator=g), dim=-1)
    other = torch.rand(2, 512, 3, generator=g) - 0.5            # same shape, other clouds
    with torch.no_grad():
        want = enc(other, nrm)
    cache = IndexCache()
    with cache_indices(cache), torch.no_grad():
        enc(xyz, nrm)
        assert torch.equal(enc(other, nrm), want)
        misses = cache.misses
        xyz[1, 7, 0] = torch.nextafter(xyz[1, 7, 0], torch.tensor(1.0))   # in place, one ulp
        reused = enc(xyz, nrm)
        assert cache.misses > misses
    with torch.no_grad():
        assert torch.equal(reused, enc(xyz, nrm))
    # the sampling parameters are part of the key: another layer spec never shares entries
    layer = SetAbstraction(64, 0.05, 32, [16], in_features=0)
    with cache_indices(cache), torch.no_grad():
        _, f = layer(xyz)
    assert torch.equal(f, layer(xyz)[1])


def test_index_cache_limit_and_bad_arguments():
    from coalesce_lite.nn.pointnet2 import IndexCache, cache_indices
    enc = make_encoder("C", "lite", seed=0)
    xyz, nrm = torch.rand(2, 512, 3), torch.rand(2, 512, 3)
    full = IndexCache(max_bytes=0)                 # stores nothing, still computes right
    with cache_indices(full), torch.no_grad():
        out = enc(xyz, nrm)
        assert torch.equal(enc(xyz, nrm), out)
    assert len(full) == 0 and full.nbytes == 0 and full.misses == 8
    full.clear()
    assert (full.hits, full.misses) == (0, 0)
    for bad in (-1, 1.5, True, "1GB"):
        with pytest.raises(ValueError, match=r"max_bytes \(None: no limit\) must be an integer >= 0"):
            IndexCache(max_bytes=bad)
    with pytest.raises(ValueError, match="cache must be an IndexCache or None, got dict"):
        with cache_indices({}):
            pass
