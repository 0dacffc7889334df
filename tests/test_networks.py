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
    dec = IMNetDecoder(1024, CONFIGS[config].decoder)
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
    assert CONFIGS["paper"].decoder == (1024, 512, 256, 128)
    assert CONFIGS["paper"].n_local == 512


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


def test_mirrored_placement_is_the_mean_of_two_answers_and_mirror_equivariant(chairs, mugs):
    for shapes, axis in [(chairs, 0), (mugs, 2)]:
        category = shapes.category
        net = AlignmentNet(category, seed=1)
        points, normals, present = batch(shapes)
        x, _, _ = normalize_parts(points, present)
        flip = torch.ones(3)
        flip[axis] = -1
        with torch.no_grad():
            assert all(torch.equal(a, b) for a, b in zip(net.place(x, normals, present), net(x, normals, present)))
            t, s = net.place(x, normals, present, mirror=True)
            t1, s1 = net(x, normals, present)
            t2, s2 = net(x * flip, normals * flip, present)
            assert torch.allclose(t, (t1 + t2 * flip) / 2) and torch.allclose(s, (s1 * s2).sqrt())
            # the averaged answer for the reflected parts is the reflection of the answer
            tm, sm = net.place(x * flip, normals * flip, present, mirror=True)
            assert torch.allclose(tm, t * flip, atol=1e-7) and torch.allclose(sm, s, rtol=1e-6)
            assert t[~present].eq(0).all() and s[~present].eq(1).all()
    with pytest.raises(ValueError, match="mirror must be True or False"):
        net.place(x, normals, present, mirror="yes")
    odd = AlignmentNet(("a", "b"), category="thing", seed=0)
    with pytest.raises(ValueError, match="known plane of symmetry"):
        odd.place(x, normals, present, mirror=True)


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


# ----------------------------------------------------------------------------- the local decoder (beyond the paper)
#
# Measured (one torch thread, untrained lite networks):
# * split vs plain decoding of the local decoder: max difference 9e-8 (chairs); allowed 1e-5.
# * near/far: a query next to one of two balls 0.6 apart; moving the near ball's centres by 0.03
#   changed the output by 0.0027 to 0.0064 (weight seeds 0-7), moving the far one by exactly 0
#   (its attention weight exp(-36) underflows next to the near centres'). Asserted: near > 5e-4,
#   far < near / 100. A query midway in a 0.1 gap between two balls (nearest centres 0.053 and
#   0.054 away): moving either changed it by 2.5e-5 to 2.7e-3 (seeds 0-5); asserted > 1e-5.

from coalesce_lite.nn.joint import DECODERS, LocalDecoder  # noqa: E402

#: The last commit before the local decoder: its joint.py is the paper's network (decoder="imnet").
PREVIOUS = "9866f3f4c6e7bdeea6fb66d815c9a3ee7bb34f4d"


def _previous_joint_module():
    """coalesce_lite/nn/joint.py as of PREVIOUS, imported as a module of coalesce_lite.nn."""
    import importlib.util
    import subprocess
    from pathlib import Path
    try:
        src = subprocess.run(["git", "show", f"{PREVIOUS}:coalesce_lite/nn/joint.py"],
                             cwd=Path(__file__).resolve().parents[1], capture_output=True,
                             text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"the git history with commit {PREVIOUS[:7]} is not available")
    spec = importlib.util.spec_from_loader("coalesce_lite.nn._joint_previous", loader=None)
    module = importlib.util.module_from_spec(spec)
    module.__package__ = "coalesce_lite.nn"
    exec(compile(src, f"joint.py@{PREVIOUS[:7]}", "exec"), module.__dict__)
    return module


def test_default_network_is_bit_for_bit_the_previous_one(chairs):
    """decoder="imnet" (the default): same weights from the same seed, same state_dict keys, and
    torch.equal codes and occupancies, against the previous joint.py; the shipped chair network
    gives the outputs that the previous code gives with its weights."""
    from coalesce_lite.checkpoint import read_checkpoint
    from coalesce_lite.pretrained import load_pretrained, pretrained_path
    previous = _previous_joint_module()
    points, normals, present = batch(chairs)              # chair 0 has no arms
    q = torch.rand(2, 300, 3, generator=torch.Generator().manual_seed(0)) - 0.5
    for frame in ("joint", "object"):
        old = previous.JointSynthesisNet("chair", "lite", frame=frame, seed=0)
        new = JointSynthesisNet("chair", "lite", frame=frame, seed=0)
        assert new.decoder_kind == "imnet" and type(new.decoder) is IMNetDecoder
        assert list(old.state_dict()) == list(new.state_dict())
        assert all(torch.equal(a, b) for a, b in zip(old.state_dict().values(), new.state_dict().values()))
        with torch.no_grad():
            z_old, z_new = old.encode(points, normals, present), new.encode(points, normals, present)
            assert new.z_dim == old.z_dim and torch.equal(z_old, z_new)
            assert torch.equal(old.encode_parts(points, normals, present), new.encode_parts(points, normals, present))
            assert torch.equal(old.decode(z_old, q), new.decode(z_new, q))
            assert torch.equal(old.decode_plain(z_old, q[:, :50]), new.decode_plain(z_new, q[:, :50]))
        # test-time optimisation moves the parts along these gradients: they must agree to the bit too
        grads = []
        for net in (old, new):
            moved = points.clone().requires_grad_(True)
            net(moved, normals, present, q).sum().backward()
            grads.append(moved.grad)
        assert torch.equal(*grads)
    state, meta = read_checkpoint(pretrained_path("joints", "chair", decoder="imnet"))
    assert "decoder" not in meta                          # written before the field existed
    old = previous.JointSynthesisNet(meta["part_names"], meta["config"], frame=meta["frame"])
    old.load_state_dict(state)
    shipped, _ = load_pretrained("joints", "chair", decoder="imnet")
    assert shipped.decoder_kind == "imnet"
    with torch.no_grad():
        assert torch.equal(old.eval()(points, normals, present, q), shipped(points, normals, present, q))


def test_bad_decoder_kind_names_the_valid_kinds():
    assert DECODERS == ("imnet", "local")
    for bad in ("conv", "IMNET", None, 1):
        with pytest.raises(ValueError, match=r"unknown decoder .*'imnet', 'local'"):
            JointSynthesisNet("mug", decoder=bad)
    with pytest.raises(ValueError, match="radius"):
        LocalDecoder(8, 2, 4, (16,), radius=0)


def test_local_decoder_shapes_finite_and_split_equals_plain(chairs):
    points, normals, present = batch(chairs)              # chair 0: no arm (its centres are ignored)
    q = torch.rand(2, 700, 3, generator=torch.Generator().manual_seed(1)) - 0.5
    for frame in ("joint", "object"):
        net = JointSynthesisNet("chair", "lite", frame=frame, decoder="local", seed=0)
        assert isinstance(net.decoder, LocalDecoder) and net.decoder.k == 8 and net.decoder.local_dim == 32
        assert net.n_centres == 128 and net.point_features == 32
        assert net.z_dim == net.code_dim + (3 if frame == "joint" else 0) + 4 * (1 + 128 * 35)
        with torch.no_grad():
            z = net.encode(points, normals, present)
            assert z.shape == (2, net.z_dim) and torch.isfinite(z).all()
            code = net.unpack_code(z)
            assert torch.equal(code.present, present)
            assert code.centres.shape == (2, 4, 128, 3) and code.features.shape == (2, 4, 128, 32)
            assert code.centres[~present].eq(0).all() and code.features[~present].eq(0).all()
            # the global code is what the encoders give, as for the IM-NET decoder
            assert torch.allclose(code.codes, net.encode_parts(points, normals, present).flatten(1))
            # the point set: encoder C's first level, on the part in the network's frame
            b, i = 0, 1
            x = (points[b:b + 1, i, :512] - code.origin[b]).contiguous()
            _, levels = net.local_encoders[i].forward_levels(x, normals[b:b + 1, i, :512])
            assert torch.allclose(code.centres[b, i], levels[0][0][0], atol=1e-6)
            assert torch.allclose(code.features[b, i], levels[0][1][0], atol=1e-5)
            out = net.decode(z, q)
            assert out.shape == (2, 700) and torch.isfinite(out).all()
            assert (out - net.decode(z, q, chunk=333)).abs().max() < 1e-6
            assert (out - net.decode_plain(z, q)).abs().max() < 1e-5
            # no part at all: the local feature is zero, the output still finite
            none = torch.zeros(2, 4, dtype=torch.bool)
            assert torch.isfinite(net.decode(net.encode(points, normals, none), q[:, :20])).all()


def _two_balls(gap_centres, r=(0.1, 0.05)):
    g = torch.Generator().manual_seed(0)
    out = []
    for c, radius in zip(gap_centres, r):
        d = torch.nn.functional.normalize(torch.randn(2048, 3, generator=g), dim=-1)
        out.append((torch.tensor(c) + radius * d * torch.rand(2048, 1, generator=g) ** (1 / 3), d))
    return (torch.stack([p for p, _ in out])[None], torch.stack([n for _, n in out])[None],
            torch.ones(1, 2, dtype=torch.bool))


def test_local_feature_depends_on_near_points_not_on_far_ones():
    """Moving one part's centres inside z (the global code left as it is): next to the body,
    moving the far handle leaves the occupancy alone, moving the body changes it; midway
    between two parts, moving either changes it."""
    net = JointSynthesisNet("mug", decoder="local", frame="object", seed=0)
    v = torch.tensor([0.0, 0.03, 0.0])

    def changes(z, q):
        base = net.decode(z, q)
        out = []
        for part in (0, 1):
            moved = z.clone()
            net.unpack_code(moved).centres[0, part] += v        # a view into moved
            out.append((net.decode(moved, q) - base).abs().max().item())
        return out

    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        z = net.encode(*_two_balls([[-0.3, 0, 0], [0.3, 0, 0]]))
        near, far = changes(z, torch.tensor([-0.3, 0, 0]) + 0.05 * (torch.rand(1, 64, 3, generator=g) - 0.5))
        assert near > 5e-4 and far < near / 100
        z = net.encode(*_two_balls([[-0.15, 0, 0], [0.1, 0, 0]]))       # surfaces 0.1 apart
        body, handle = changes(z, torch.tensor([[[0.0, 0.0, 0.0]]]))
        assert body > 1e-5 and handle > 1e-5 and far < 1e-6


def test_local_decoder_gradients_reach_every_weight_and_the_points(mugs):
    net = JointSynthesisNet("mug", "lite", decoder="local", seed=1)
    points, normals, present = batch(mugs)
    points = points.clone().requires_grad_()
    queries, targets = stack(mugs, "sample_points")[:, :256], stack(mugs, "sample_occupancy")[:, :256]
    mq, mt = match_queries(stack(mugs, "match_points")[:, :128], stack(mugs, "match_normals")[:, :128])
    z = net.encode(points, normals, present)
    loss = mse_loss(net.decode(z, queries), targets) + ALPHA * match_loss(net.decode(z, mq), mt)
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    for module in (*net.global_encoders, *net.local_encoders, net.decoder, net.decoder.point_in,
                   net.decoder.rel_in, net.decoder.message, net.decoder.score):
        assert sum(p.grad.abs().sum() for p in module.parameters()) > 0
    assert torch.isfinite(points.grad).all() and points.grad.abs().sum() > 0


def test_local_decoder_through_tto_and_the_field(mugs):
    """Test-time optimisation moves the parts (their centres ride in z) and the IM-NET layers of a
    copy of the local decoder (its local-feature network stays fixed); the extraction field decodes
    the result through the same calls."""
    from coalesce_lite import tto
    from coalesce_lite.extraction import network_field
    net = JointSynthesisNet("mug", decoder="local", seed=0)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    d = mugs.load(0)
    r = tto.test_time_optimize(net, d["part_points"], d["part_normals"], d["present"], rounds=2,
                               progress=False)
    assert all(np.isfinite(h["objective"]) for h in r.history) and np.isfinite(r.objective_after)
    assert r.z.shape == (1, net.z_dim)
    assert not np.allclose(r.translation, 0) and not np.allclose(r.scale, 1)
    assert all(torch.equal(v, net.state_dict()[k]) for k, v in before.items())     # input untouched
    assert torch.equal(r.model.decoder.message.weight, net.decoder.message.weight)
    assert not torch.equal(r.model.decoder.hidden[0].weight, net.decoder.hidden[0].weight)
    field = network_field(r.model, r.points, r.normals, r.present, chunk=100)
    values = field(d["sample_points"][:250])
    assert values.shape == (250,) and np.isfinite(values).all()
    with torch.no_grad():
        assert np.allclose(values, r.model.decode(r.z, torch.from_numpy(d["sample_points"][None, :250]))[0].numpy(),
                           atol=1e-5)


def test_settings_part_names_are_the_generators():
    import data_gen
    from coalesce_lite.settings import PART_NAMES
    assert {k: tuple(v) for k, v in data_gen.PART_NAMES.items()} == PART_NAMES


def test_a_network_for_parts_no_table_lists():
    from coalesce_lite.nn.alignment import AlignmentNet
    net = JointSynthesisNet(("top", "leg"), category="table", seed=0)
    assert (net.category, net.part_names) == ("table", ("top", "leg"))
    assert AlignmentNet(["top", "leg"], category="table", seed=0).category == "table"
    with pytest.raises(ValueError, match="name the category"):
        JointSynthesisNet(("top", "leg"))
    with pytest.raises(ValueError, match="distinct non-empty"):
        JointSynthesisNet(("top", "top"), category="table")
    with pytest.raises(ValueError, match="disagree"):
        JointSynthesisNet("mug", category="chair")


def test_field_parameters_are_what_tto_adapts():
    imnet = JointSynthesisNet("mug", seed=0)
    assert [id(p) for p in imnet.field_parameters()] == [id(p) for p in imnet.decoder.parameters()]
    local = JointSynthesisNet("mug", decoder="local", seed=0)
    ids = {id(p) for p in local.field_parameters()}
    assert ids == {id(p) for p in [*local.decoder.hidden.parameters(), *local.decoder.out.parameters()]}
    assert not ids & {id(p) for p in local.decoder.point_in.parameters()}
