"""The joint synthesis network, the IM-NET decoder and the alignment network.

Measured values behind the thresholds (lite config, one torch thread):
* decode vs decode_plain: max difference 1.2e-7 (lite and paper widths, float32); allowed 1e-5.
* joint overfit (codes of 2 mugs, synthetic occupancy at 512 queries, 300 Adam steps on the
  decoder, lr 1e-3): L_mse 0.230 -> 0.0028 (mean of the last 20 steps), 81x, and 8.6x below
  the 0.0244 that a decoder ignoring the code can reach; with weight seeds 1-4: 16x to 66x and
  1.8x to 7.2x below. Asserted: 10x, and below the code-blind value.
* alignment overfit (2 chairs, 128 points per part, 60 steps): placement error 0.052 -> 1.0e-4
  (540x; 650x and 270x with weight seeds 1 and 2); asserted 10x.
* an untrained AlignmentNet predicts its init_scale to 0.9 % (asserted 10 %).
"""
import itertools

import numpy as np
import pytest
import torch

import data_gen
from coalesce_lite.losses import ALPHA, match_loss, match_queries, mse_loss
from coalesce_lite.nn.alignment import AlignmentNet, normalize_parts
from coalesce_lite.nn.joint import CONFIGS, IMNetDecoder, JointSynthesisNet, PointDecoder


def stack(ds, key, n=2):
    return torch.as_tensor(np.stack([ds.load(i)[key] for i in range(n)]))


@pytest.fixture(scope="module")
def chair_net():
    """In the paper's object frame: a part's code depends on that part alone."""
    return JointSynthesisNet("chair", "lite", frame="object", seed=0)


def batch(ds, n=2):
    return stack(ds, "part_points", n), stack(ds, "part_normals", n), stack(ds, "present", n)


# ----------------------------------------------------------------------------- IM-NET decoder

@pytest.mark.parametrize("config", ["lite", "paper"])
def test_split_decoding_equals_plain_decoding(config):
    torch.manual_seed(0)
    dec = IMNetDecoder(1024, CONFIGS[config]["decoder"])
    z = torch.randn(2, 1024) * 0.1
    q = torch.rand(2, 1500, 3) - 0.5
    plain = dec.decode_plain(z, q)
    for chunk in (700, 32768):                          # ragged chunks and one piece
        assert (dec.decode(z, q, chunk=chunk) - plain).abs().max().item() < 1e-5
    zs, zp = z.clone().requires_grad_(), z.clone().requires_grad_()
    dec.decode(zs, q[:, :300]).sum().backward()
    dec.decode_plain(zp, q[:, :300]).sum().backward()
    assert torch.allclose(zs.grad, zp.grad, atol=1e-5)


def test_decoder_layers_see_point_and_code_again():
    dec = IMNetDecoder(16, (32, 8))
    assert [layer.in_features for layer in dec.hidden] == [3 + 16, 32 + 3 + 16]
    assert dec.out.in_features == 8 and dec.out.out_features == 1


def test_paper_config_has_the_papers_widths():
    assert CONFIGS["paper"]["decoder"] == (1024, 512, 256, 128)
    assert CONFIGS["paper"]["n_local"] == 512


def test_point_decoder_shape_and_gradient():
    dec = PointDecoder(256, 2048)
    code = torch.randn(3, 256, requires_grad=True)
    out = dec(code)
    assert out.shape == (3, 2048, 3)
    out.square().mean().backward()
    assert torch.isfinite(code.grad).all() and code.grad.abs().sum() > 0


# ----------------------------------------------------------------------------- joint synthesis net

def test_codes_have_the_fixed_layout_and_missing_parts_are_zero(chairs, chair_net):
    points, normals, present = batch(chairs)
    points, normals = points[:, :, :1024], normals[:, :, :1024]     # more than n_local, less work
    assert not present.all()                             # these chairs have no arms
    parts = chair_net.encode_parts(points, normals, present)
    assert parts.shape == (2, 4, 256) and chair_net.code_dim == 1024
    assert parts[~present].eq(0).all() and (parts[present].abs().sum(-1) > 0).all()
    # part i's code is [B(all points), C(first 512 points)] of that part alone
    b, c = chair_net.global_encoders[1], chair_net.local_encoders[1]
    expected = torch.cat([b(points[:1, 1], normals[:1, 1]), c(points[:1, 1, :512], normals[:1, 1, :512])], 1)
    assert torch.allclose(parts[0, 1], expected[0], atol=1e-6)
    # z concatenates the part codes in part order; what a missing part's block holds does not matter
    junk = points.clone()
    junk[~present] = torch.rand_like(junk[~present])
    z = chair_net.encode(junk, normals, present)
    assert z.shape == (2, 1024) and torch.allclose(z, parts.flatten(1), atol=1e-6)


def test_joint_frame_is_a_change_of_origin(chairs):
    """In the joint frame z ends with the joint centre (mean of the present parts' first 512
    points), codes see the parts shifted by it, and moving parts and queries together by any
    vector leaves the occupancy unchanged (measured difference ~1e-7; allowed 1e-5)."""
    net = JointSynthesisNet("chair", "lite", seed=0)
    assert net.frame == "joint" and net.z_dim == net.code_dim + 3
    points, normals, present = batch(chairs)
    points, normals = points[:, :, :1024], normals[:, :, :1024]
    z = net.encode(points, normals, present)
    centre = torch.stack([points[b, present[b], :512].mean(dim=1).mean(dim=0) for b in range(2)])
    assert z.shape == (2, 1027) and torch.allclose(z[:, -3:], centre, atol=1e-6)
    shifted = JointSynthesisNet("chair", "lite", frame="object", seed=0)
    local = (points - centre[:, None, None]) * present[..., None, None]
    assert torch.allclose(z[:, :-3], shifted.encode(local, normals, present), atol=1e-5)
    q = torch.rand(2, 200, 3) - 0.5
    v = torch.tensor([0.07, -0.03, 0.05])
    moved = net.encode((points + v) * present[..., None, None], normals, present)
    gap = (net.decode(moved, q + v) - net.decode(z, q)).abs().max().item()
    assert gap < 1e-5
    assert torch.allclose(net.decode(z, q), net.decode_plain(z, q), atol=1e-5)
    with pytest.raises(ValueError, match="frame"):
        JointSynthesisNet("chair", frame="world")


def test_forward_works_with_any_subset_of_parts(chairs, chair_net):
    """All 16 subsets of the four chair parts at once, one per batch row (all but one missing included)."""
    points, normals, _ = batch(chairs, 1)
    points, normals = points[:, :, :512].clone(), normals[:, :, :512].clone()   # the fewest allowed
    points[:, 3] = points[:, 1] + 0.01                   # a stand-in for the missing arm
    normals[:, 3] = normals[:, 1]
    present = torch.tensor(list(itertools.product([False, True], repeat=4)))
    points, normals = points.expand(16, -1, -1, -1), normals.expand(16, -1, -1, -1)
    parts = chair_net.encode_parts(points, normals, present)
    full = parts[-1]                                     # the last row has every part
    assert (full.abs().sum(-1) > 0).all()
    assert torch.allclose(parts[present], full.expand(16, -1, -1)[present], atol=1e-6)
    assert parts[~present].eq(0).all() and parts[0].eq(0).all()
    occupancy = chair_net.decode(parts.flatten(1), torch.rand(16, 64, 3) - 0.5)
    assert occupancy.shape == (16, 64) and torch.isfinite(occupancy).all()


def test_gradients_reach_every_weight(mugs):
    torch.manual_seed(0)
    net = JointSynthesisNet("mug", "lite", seed=1)
    points, normals, present = batch(mugs)
    queries, targets = stack(mugs, "sample_points")[:, :256], stack(mugs, "sample_occupancy")[:, :256]
    mq, mt = match_queries(stack(mugs, "match_points")[:, :128], stack(mugs, "match_normals")[:, :128])
    z = net.encode(points, normals, present)
    loss = mse_loss(net.decode(z, queries), targets) + ALPHA * match_loss(net.decode(z, mq), mt)
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    for module in (*net.global_encoders, *net.local_encoders, net.decoder):
        assert sum(p.grad.abs().sum() for p in module.parameters()) > 0


def test_overfitting_two_shapes_drives_mse_down(mugs):
    """Decoder only on the codes of two mugs (stage ii), synthetic occupancy: a ball in one
    shape, a box in the other, at the same 512 queries, so fitting both needs the code."""
    torch.manual_seed(0)
    net = JointSynthesisNet("mug", "lite", seed=0)
    with torch.no_grad():
        z = net.encode(*batch(mugs))
    g = torch.Generator().manual_seed(0)
    q = (torch.rand(1, 512, 3, generator=g) - 0.5).expand(2, -1, -1)
    ball = (torch.linalg.vector_norm(q[0] - torch.tensor([0.25, 0, 0]), dim=-1) < 0.2).float()
    box = ((q[1] - torch.tensor([-0.25, 0, 0])).abs().amax(-1) < 0.2).float()
    occ = torch.stack([ball, box])
    code_blind = 0.25 * (ball != box).float().mean().item()   # best loss without using z: 0.0244
    opt = torch.optim.Adam(net.decoder.parameters(), lr=1e-3)
    history = []
    for _ in range(400):
        opt.zero_grad()
        loss = mse_loss(net.decode(z, q), occ)
        loss.backward()
        opt.step()
        history.append(loss.item())
    final = np.mean(history[-20:])                       # Adam's last steps wobble: average them
    assert final < history[0] / 10
    assert final < code_blind


# ----------------------------------------------------------------------------- alignment net

def test_normalize_parts_round_trip(chairs):
    points, _, present = batch(chairs)
    x, t, s = normalize_parts(points, present)
    assert x.shape == points.shape and t.shape == (2, 4, 3) and s.shape == (2, 4)
    assert torch.allclose(x * s[..., None, None] + t[..., None, :], points * present[..., None, None], atol=1e-6)
    xp = x[present]
    assert xp.mean(1).abs().max() < 1e-6
    assert torch.allclose(torch.linalg.vector_norm(xp.amax(1) - xp.amin(1), dim=-1), torch.ones(len(xp)))
    assert s[~present].eq(1).all() and t[~present].eq(0).all() and x[~present].eq(0).all()
    single = normalize_parts(points[0], present[0])
    assert torch.equal(single[0], x[0]) and torch.equal(single[2], s[0])


def test_alignment_outputs_and_missing_parts(chairs):
    net = AlignmentNet("chair", init_scale=[0.5, 0.6, 0.7, 0.5], seed=0)
    points, normals, present = batch(chairs)
    x, _, _ = normalize_parts(points, present)
    t, s = net(x, normals, present)
    assert t.shape == (2, 4, 3) and s.shape == (2, 4)
    assert (s > 0).all()
    assert t[~present].eq(0).all() and s[~present].eq(1).all()
    # untrained, it predicts about the initial scales (last layer at a tenth of the usual init)
    assert torch.allclose(s[present], torch.tensor([0.5, 0.6, 0.7])[None].expand(2, -1).flatten(), rtol=0.1)
    junk = x.clone()
    junk[~present] = torch.rand_like(junk[~present])
    assert torch.equal(net(junk, normals, present)[0], t)
    nothing = torch.zeros(2, 4, dtype=torch.bool)
    t0, s0 = net(x, normals, nothing)
    assert t0.eq(0).all() and s0.eq(1).all()


def test_alignment_overfits_a_tiny_batch(chairs):
    torch.manual_seed(0)
    points, normals, present = batch(chairs)
    points, normals = points[:, :, ::16], normals[:, :, ::16]       # 128 points per part
    x, _, _ = normalize_parts(points, present)
    net = AlignmentNet("chair", seed=0)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    history = []
    for _ in range(60):
        opt.zero_grad()
        t, s = net(x, normals, present)
        placed = x * s[..., None, None] + t[..., None, :]
        loss = (placed - points).square().sum(-1).mean(-1)[present].mean()
        loss.backward()
        opt.step()
        history.append(loss.item())
    assert history[-1] < history[0] / 10


# ----------------------------------------------------------------------------- validation, device, seeds

@pytest.mark.parametrize("make", [
    lambda: JointSynthesisNet(("seat", "back", "leg", "arm")),     # wrong order
    lambda: JointSynthesisNet(("body", "lid")),
    lambda: JointSynthesisNet("table"),
    lambda: JointSynthesisNet("mug", config="huge"),
    lambda: AlignmentNet("sofa"),
    lambda: AlignmentNet("mug", config="tiny"),
    lambda: AlignmentNet("mug", init_scale=-1),
    lambda: AlignmentNet("mug", init_scale=[1, 2, 3]),
    lambda: AlignmentNet("mug", init_translation=np.zeros((3, 3))),
])
def test_bad_construction_raises_value_error(make):
    with pytest.raises(ValueError):
        make()


def test_bad_inputs_raise_value_error():
    joint = JointSynthesisNet("mug", seed=0)
    align = AlignmentNet("mug", seed=0)
    ok = torch.zeros(1, 2, 512, 3)
    yes = torch.ones(1, 2, dtype=torch.bool)
    nan = ok.clone()
    nan[0, 0, 0, 0] = float("nan")
    bad_calls = [
        lambda: joint.encode(torch.zeros(1, 2, 512, 2), torch.zeros(1, 2, 512, 2), yes),
        lambda: joint.encode(torch.zeros(1, 3, 512, 3), torch.zeros(1, 3, 512, 3), yes),
        lambda: joint.encode(ok, torch.zeros(1, 2, 500, 3), yes),
        lambda: joint.encode(nan, ok, yes),
        lambda: joint.encode(ok, nan, yes),
        lambda: joint.encode(torch.zeros(1, 2, 511, 3), torch.zeros(1, 2, 511, 3), yes),   # < n_local
        lambda: joint.encode(ok, ok, torch.ones(1, 3, dtype=torch.bool)),
        lambda: joint.encode(ok, ok, torch.full((1, 2), 0.5)),
        lambda: joint.decode(torch.zeros(1, 100), torch.zeros(1, 5, 3)),
        lambda: joint.decode(torch.zeros(1, 512), torch.zeros(1, 5, 3)),          # z without its centre
        lambda: joint.decode(torch.zeros(1, 515), torch.zeros(2, 5, 3)),
        lambda: joint.decode(torch.zeros(1, 515), torch.full((1, 5, 3), float("inf"))),
        lambda: align(torch.zeros(1, 2, 100, 3), torch.zeros(1, 2, 100, 3), yes),          # < 128 points
        lambda: align(ok[0], ok[0], yes[0]),
        lambda: normalize_parts(torch.zeros(2, 10, 3), [True, False]),                    # a point, not a part
    ]
    for call in bad_calls:
        with pytest.raises(ValueError):
            call()


def test_device_and_numpy_inputs(mugs):
    joint = JointSynthesisNet("mug", device="cpu", seed=0)
    align = AlignmentNet("mug", device=torch.device("cpu"), seed=0)
    assert all(p.device.type == "cpu" for p in (*joint.parameters(), *align.parameters()))
    assert joint.device == torch.device("cpu") and align.device == torch.device("cpu")
    # no GPU here: the "meta" device (shapes only, no data) shows the weights go where device= says
    for net in (JointSynthesisNet("mug", device="meta"), AlignmentNet("mug", device="meta")):
        assert all(p.device.type == "meta" for p in net.parameters()) and net.device.type == "meta"
    d = mugs.load(0)
    args = (d["part_points"][None], d["part_normals"][None], d["present"][None])     # numpy float32/bool
    z = joint.encode(*args)
    assert z.device.type == "cpu" and z.dtype == torch.float32
    occupancy = joint.decode(z, d["sample_points"][None, :10].astype(np.float64))
    assert occupancy.shape == (1, 10) and occupancy.dtype == torch.float32
    t, s = align(*args)
    assert t.shape == (1, 2, 3)


def test_seeds_fix_the_weights_and_leave_the_global_rng_alone():
    torch.manual_seed(123)
    expected = torch.rand(1)
    torch.manual_seed(123)
    a, b = JointSynthesisNet("mug", seed=5), JointSynthesisNet("mug", seed=5)
    assert torch.rand(1).item() == expected.item()
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    c = AlignmentNet("mug", seed=5)
    d = AlignmentNet("mug", seed=5)
    assert all(torch.equal(p, q) for p, q in zip(c.parameters(), d.parameters()))
    assert not torch.equal(JointSynthesisNet("mug", seed=6).decoder.out.weight, a.decoder.out.weight)


def test_category_name_and_part_tuple_give_the_same_network():
    a = JointSynthesisNet(data_gen.PART_NAMES["chair"], seed=0)
    b = JointSynthesisNet("chair", seed=0)
    assert a.part_names == b.part_names == ("back", "seat", "leg", "arm") and a.category == "chair"
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
