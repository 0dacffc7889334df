"""Test-time optimisation (coalesce_lite.tto).

Measured values behind the thresholds (one torch thread). The shipped networks changed
while this was written (2-epoch placeholders, then 13-epoch ones): nothing here depends
on their weights beyond "the objective falls".

* Shipped networks, 5 rounds, held-out shapes (seed 4): h 0.3743 -> 0.3302 on the mug
  (-11.8 %), 0.4571 -> 0.4476 on the chair (-2.1 %); with the placeholders -1.9 % and
  -0.24 %. Asserted: a fall of at least 0.01 % (24x below the smallest fall seen).
* The shipped networks do *not* reliably bring a perturbed part back. Perturbing the
  mug's handle or a chair's back or seat by 0.02 along x, y or z, or scaling it by 5 %,
  then 25 rounds: the placement error relative to where TTO puts the unperturbed input
  changed by factors 0.18 to 14 (13-epoch networks); from the ground-truth placement
  itself TTO moves parts by 0.013 to 0.029 (mugs 4, 9, 14, 19) and 0.015 to 0.045
  (chairs 4, 9, 14), relative placement RMS. So placement recovery is tested with a
  network whose field is known: an untrained JointSynthesisNet whose decoder is set to
  the half-space field ``f = clamp(0.5 - k y)`` in the joint frame, and two flat
  half-patches (the mug's two part slots) that are coplanar at the truth. One patch
  lifted by ``dy``, 8 rounds:
  - lam 0.005 (the default), k 100, dy -0.015: offset 0.015 -> 0.0021 (0.14x);
  - lam 0.02, k 25, dy +0.02: offset 0.02 -> 0.00044 (0.02x).
  Asserted: at most 0.4x (about 3x margin on the first).
* ``history[0]["objective"]`` equals ``tto_objective`` of the input (measured: equal);
  asserted to a relative 1e-6; h of the result recomputed from scratch matches
  ``objective_after`` to a relative 1e-4.
"""
import numpy as np
import pytest
import torch
import trimesh

import data_gen
from coalesce_lite import erode_points, tto
from coalesce_lite.nn.joint import JointSynthesisNet
from coalesce_lite.pretrained import load_pretrained


@pytest.fixture(scope="module")
def shipped():
    """The shipped joint networks and the network inputs of one held-out shape each (seed 4)."""
    out = {}
    for category in ("mug", "chair"):
        net, _ = load_pretrained("joints", category)
        shape = data_gen.generate(category, 4)               # 4 % 5 == 4: the test split
        out[category] = net, erode_points(shape.mesh, shape.face_labels, shape.part_names)
    return out


def state(net):
    return {k: v.detach().clone() for k, v in net.state_dict().items()}


# ----------------------------------------------------------------------------- match points

def test_match_points_are_the_first_points_of_each_present_part_shared_evenly():
    rng = np.random.default_rng(0)
    pts = rng.random((4, 600, 3))
    nrm = rng.normal(size=(4, 600, 3))
    p, n, lab = tto.match_points_from_parts(pts, nrm, [True, False, True, True], n=1000)
    assert p.shape == (1000, 3) and n.shape == (1000, 3) and lab.dtype == np.int64
    assert np.bincount(lab, minlength=4).tolist() == [334, 0, 333, 333]    # remainder to the first
    np.testing.assert_allclose(p[lab == 2], pts[2, :333], rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=1e-5)
    with pytest.raises(ValueError, match="only 600"):
        tto.match_points_from_parts(pts, nrm, [True, False, False, False], n=1024)


def test_nearest_match_points_are_those_nearest_their_parts_boundaries():
    """match="nearest": the n present points of smallest distance, whatever part they are on."""
    rng = np.random.default_rng(1)
    pts = rng.random((3, 50, 3))
    nrm = rng.normal(size=(3, 50, 3))
    dist = np.sort(rng.random((3, 50)), axis=1)
    dist[0] += 0.5                                       # part 0 lies far from every boundary
    dist[1, :10] = 0.0                                   # ties: broken by part, then point
    present = [True, True, False]
    p, n, lab = tto.match_points_from_parts(pts, nrm, present, n=30, match="nearest", distances=dist)
    flat = np.concatenate([dist[0], dist[1]])
    expected = np.sort(np.argsort(flat, kind="stable")[:30])
    assert lab.tolist() == (expected // 50).tolist() and np.all(np.diff(lab) >= 0)
    assert np.bincount(lab, minlength=3)[2] == 0         # an absent part lends no point
    np.testing.assert_allclose(p, np.concatenate([pts[0], pts[1]])[expected], rtol=1e-6)
    # the even rule ignores the distances: 15 points of each present part
    even = tto.match_points_from_parts(pts, nrm, present, n=30)
    assert np.bincount(even[2]).tolist() == [15, 15]
    bad = [(dict(match="closest"), "match must be one of"),
           (dict(match="nearest"), "needs distances"),
           (dict(match="nearest", distances=dist[:, :10]), r"distances must have shape \(3, 50\)"),
           (dict(match="nearest", distances=np.where(dist > 0.9, np.nan, dist)), "non-negative"),
           (dict(match="nearest", distances=-dist), "non-negative"),
           (dict(match="nearest", distances=dist, n=101), "only 100")]
    for kwargs, message in bad:
        with pytest.raises(ValueError, match=message):
            tto.match_points_from_parts(pts, nrm, present, **{"n": 30, **kwargs})


def test_optimisation_and_objective_use_the_nearest_rule_when_asked(shipped):
    net, pp = shipped["mug"]
    dist = pp.joint_distance
    r = tto.test_time_optimize(net, pp.points, pp.normals, pp.present, rounds=1, match="nearest",
                               distances=dist)
    again = tto.match_points_from_parts(pp.points, pp.normals, pp.present, match="nearest", distances=dist)
    np.testing.assert_array_equal(again[2], r.match_labels)
    assert np.bincount(r.match_labels).tolist() != [512, 512]           # not the even split
    start = tto.tto_objective(net, pp.points, pp.normals, pp.present, match="nearest", distances=dist)
    assert r.objective_before == pytest.approx(start, rel=1e-6)
    assert start != pytest.approx(tto.tto_objective(net, pp.points, pp.normals, pp.present), rel=1e-3)


# ----------------------------------------------------------------------------- the shipped networks

@pytest.mark.parametrize("category", ["mug", "chair"])
def test_objective_falls_on_a_held_out_shape(shipped, category):
    net, pp = shipped[category]
    r = tto.test_time_optimize(net, pp.points, pp.normals, pp.present, rounds=5)
    start = tto.tto_objective(net, pp.points, pp.normals, pp.present)
    assert r.objective_before == pytest.approx(start, rel=1e-6)           # transforms start at identity
    assert r.objective_after < r.objective_before * (1 - 1e-4)
    # the reported placement is the documented transform of the input, and N(J) moved with it
    x, c = pp.points.astype(np.float64), r.centers[:, None, :]
    moved = x + (r.scale[:, None, None] - 1) * (x - c) + r.translation[:, None, :]
    np.testing.assert_allclose(r.points[pp.present], moved[pp.present], atol=1e-5)
    again = tto.match_points_from_parts(r.points, r.normals, r.present)
    np.testing.assert_array_equal(again[0], r.match_points)
    np.testing.assert_array_equal(again[2], r.match_labels)
    # joint frame: the mean translation is kept at zero (h cannot see it; without the reset the
    # chair's drifted by 0.0047 in these 5 rounds)
    np.testing.assert_allclose(r.translation[pp.present].mean(axis=0), 0, atol=1e-6)
    # the result's code decodes the result's field: h of the result recomputed from scratch
    assert tto.tto_objective(r.model, r.points, r.normals, r.present) == pytest.approx(r.objective_after,
                                                                                       rel=1e-4)


def test_input_net_unchanged_history_alternates_and_runs_repeat(shipped):
    net, pp = shipped["mug"]
    before, flags, training = state(net), [p.requires_grad for p in net.parameters()], net.training
    rng_before = torch.random.get_rng_state()
    runs = [tto.test_time_optimize(net, pp.points, pp.normals, pp.present, rounds=3, seed=7) for _ in range(2)]
    after = state(net)
    assert after.keys() == before.keys() and all(torch.equal(before[k], after[k]) for k in before)
    assert [p.requires_grad for p in net.parameters()] == flags and net.training == training
    assert torch.equal(torch.random.get_rng_state(), rng_before)
    a, b = runs
    assert a.model is not net and not a.model.training
    tuned = state(a.model)
    changed = [k for k in before if not torch.equal(before[k], tuned[k])]
    assert changed and all(k.startswith("decoder.") for k in changed)   # only the decoder was optimised
    assert [h["step"] for h in a.history] == list(range(6))
    assert [h["phase"] for h in a.history] == ["transform", "decoder"] * 3
    assert [h["round"] for h in a.history] == [0, 0, 1, 1, 2, 2]
    assert a.objectives.shape == (6,) and np.isfinite(a.objectives).all()
    assert a.history == b.history and a.objective_after == b.objective_after
    for name in ("scale", "translation", "points", "match_points"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert torch.equal(a.z, b.z)
    assert all(torch.equal(v, state(b.model)[k]) for k, v in tuned.items())


# ----------------------------------------------------------------------------- a known field

def plane_net(k):
    """Untrained mug-slot network with the decoder set to f(q) = clamp(0.5 - k (q - c)_y).

    One hidden unit of the last layer, ``lrelu(1 - y)``, is positive wherever the patches
    are (|y| < 1), so f is exactly linear before the clamp: ``0.5 + k (lrelu(1 - y) - 1)``.
    """
    net = JointSynthesisNet("mug", "lite", seed=0).eval()
    with torch.no_grad():
        for p in net.decoder.parameters():
            p.zero_()
        last, n_h = net.decoder.hidden[-1], net.decoder.hidden[-2].out_features
        last.weight[0, n_h + 1] = -1.0           # the y column of W^p
        last.bias[0] = 1.0
        net.decoder.out.weight[0, 0] = k
        net.decoder.out.bias.fill_(0.5 - k)
    return net


def patches(n=2048, seed=0):
    """Two flat patches in the plane y = 0, x < 0 and x > 0, sorted by distance to the seam x = 0."""
    rng = np.random.default_rng(seed)
    pts = np.zeros((2, n, 3))
    for i, sign in enumerate((-1, 1)):
        x = sign * rng.uniform(0, 0.3, n)
        pts[i, :, 0] = x[np.argsort(np.abs(x))]
        pts[i, :, 2] = rng.uniform(-0.2, 0.2, n)
    nrm = np.zeros_like(pts)
    nrm[..., 1] = 1.0                            # outward: the field is full below the plane
    return pts, nrm


def test_objective_is_the_l1_matching_term():
    # f = 0.5 - 25 y: at p + lam n (y = 0.005) f = 0.375, at p - lam n f = 0.625, so
    # h = (|0.375| + |0.625 - 1|) / 2 = 0.375 (the squared L_match would be 0.1406)
    truth, nrm = patches()
    assert tto.tto_objective(plane_net(25.0), truth, nrm, [True, True]) == pytest.approx(0.375, abs=1e-5)
    lifted = truth + [0.0, 0.003, 0.0]          # a common lift changes nothing in the joint frame
    assert tto.tto_objective(plane_net(25.0), lifted, nrm, [True, True]) == pytest.approx(0.375, abs=1e-5)


@pytest.mark.parametrize("lam, k, dy", [(0.005, 100.0, -0.015), (0.02, 25.0, 0.02)])
def test_perturbed_part_is_moved_back_with_a_known_field(lam, k, dy):
    net = plane_net(k)
    truth, nrm = patches()
    q = torch.tensor([[[0.1, 0.002, 0.0], [0.1, -0.002, 0.0]]])
    z = net.encode(torch.as_tensor(truth, dtype=torch.float32)[None], torch.as_tensor(nrm, dtype=torch.float32)[None],
                   torch.tensor([[True, True]]))
    np.testing.assert_allclose(net.decode(z, q).detach().numpy(), [[0.5 - 0.002 * k, 0.5 + 0.002 * k]], atol=1e-4)
    assert tto.tto_objective(net, truth, nrm, [True, True], lam=lam) < 1e-3   # the truth fits the field
    lifted = truth.copy()
    lifted[1, :, 1] += dy
    r = tto.test_time_optimize(net, lifted, nrm, [True, True], rounds=8, lam=lam)
    offset = r.points[1, :, 1].mean() - r.points[0, :, 1].mean()
    assert abs(offset) < 0.4 * abs(dy)
    assert r.objective_after < r.objective_before


# ----------------------------------------------------------------------------- bad input

def _bad_cases(pp, mug, chair):
    nan = pp.points.copy()
    nan[1, 5, 0] = np.nan
    zero_normals = pp.normals.copy()
    zero_normals[0, :10] = 0
    one_place = pp.points.copy()
    one_place[1] = one_place[1, :1]
    ok = dict(points=pp.points, normals=pp.normals, present=pp.present)
    return [
        (mug, dict(ok, rounds=0), "rounds must be a positive integer"),
        (mug, dict(ok, rounds=2.5), "rounds must be a positive integer"),
        (mug, dict(ok, rounds=True), "rounds must be a positive integer"),
        (mug, dict(ok, points=nan), "NaN or infinite"),
        (mug, dict(ok, points=pp.points[:, :, 0]), r"shape \(P, N, 3\)"),
        (mug, dict(ok, normals=pp.normals[:, :100]), "normals must have the shape"),
        (mug, dict(ok, present=[True]), "present must have shape"),
        (mug, dict(ok, present=[False, False]), "no part is present"),
        (mug, dict(ok, points=pp.points[:, :256], normals=pp.normals[:, :256]), "at least 512 points"),
        (mug, dict(ok, normals=zero_normals), "zero vectors"),
        (mug, dict(ok, points=one_place), r"\['handle'\] have all their points at one place"),
        (chair, ok, "'chair' network expects 4 .*another category"),
        (mug, dict(ok, category="chair"), "'mug' joints network, but the parts are 'chair'"),
        ("not a net", ok, "must be a JointSynthesisNet"),
        (mug, dict(ok, lr_transform=0.0), "lr_transform must be a positive"),
        (mug, dict(ok, lr_decoder=float("nan")), "lr_decoder must be a positive"),
        (mug, dict(ok, betas=(1.0, 0.999)), "betas"),
        (mug, dict(ok, lam=-0.005), "lam must be a positive"),
        (mug, dict(ok, schedule="linear"), "schedule must be one of"),
    ]


def test_bad_input_is_a_value_error_naming_the_problem(shipped):
    mug, pp = shipped["mug"]
    chair, _ = shipped["chair"]
    before = state(mug)
    for net, kwargs, message in _bad_cases(pp, mug, chair):
        with pytest.raises(ValueError, match=message):
            tto.test_time_optimize(net, **kwargs)
    with pytest.raises(ValueError, match="another category"):
        tto.tto_objective(chair, pp.points, pp.normals, pp.present)
    assert all(torch.equal(v, state(mug)[k]) for k, v in before.items())


def test_written_out_adam_matches_torch_adam():
    """tto._Adam (no torch._dynamo import) takes the same steps as torch.optim.Adam."""
    from coalesce_lite.tto import _Adam
    torch.manual_seed(0)
    target = torch.randn(5, 3)
    ours = torch.zeros(5, 3, requires_grad=True)
    theirs = torch.zeros(5, 3, requires_grad=True)
    opt_a = _Adam([ours], lr=0.01, betas=(0.5, 0.999))
    opt_b = torch.optim.Adam([theirs], lr=0.01, betas=(0.5, 0.999))
    for _ in range(30):
        for p, opt in ((ours, opt_a), (theirs, opt_b)):
            opt.zero_grad(set_to_none=True)
            ((p - target) ** 3).abs().sum().backward()
            opt.step()
    assert torch.allclose(ours, theirs, atol=1e-6, rtol=0)     # measured: equal to the last bit
    assert not torch.allclose(ours, torch.zeros(5, 3))


def test_result_apply_moves_a_mesh_like_its_points(shipped):
    mug, pp = shipped["mug"]
    r = tto.test_time_optimize(mug, pp.points, pp.normals, pp.present, rounds=2)
    cloud = trimesh.Trimesh(pp.points[1].astype(np.float64), np.zeros((0, 3), np.int64), process=False)
    moved = r.apply(cloud, 1)
    assert np.allclose(moved.vertices, r.points[1], atol=1e-5)              # float32 points, float64 mesh
    with pytest.raises(ValueError, match="part"):
        r.apply(cloud, 2)


def test_cosine_schedule_shrinks_the_steps_and_constant_is_the_default(shipped):
    net, pp = shipped["mug"]
    args = (net, pp.points, pp.normals, pp.present)
    plain = tto.test_time_optimize(*args, rounds=3)
    constant = tto.test_time_optimize(*args, rounds=3, schedule="constant")
    cosine = tto.test_time_optimize(*args, rounds=3, schedule="cosine")
    assert [h["objective"] for h in plain.history] == [h["objective"] for h in constant.history]
    # the first round has the full step, so the first transform step is the same ...
    assert cosine.history[1]["objective"] == plain.history[1]["objective"]
    # ... and the later, smaller steps move the parts less
    assert np.abs(cosine.translation).sum() < np.abs(plain.translation).sum()
    assert [round(tto._lr_factor("cosine", k, 4), 6) for k in range(4)] == [1.0, 0.853553, 0.5, 0.146447]


def test_patience_stops_after_a_decoder_step_once_the_objective_stalls(shipped):
    net, pp = shipped["mug"]
    args = (net, pp.points, pp.normals, pp.present)
    full = tto.test_time_optimize(*args, rounds=6)
    # a fall of 90 % per round is never reached: stop as soon as there is a round to judge
    quick = tto.test_time_optimize(*args, rounds=6, patience=1, tol=0.9)
    assert len(quick.history) == 4 and quick.history[-1]["phase"] == "decoder"
    assert [h["objective"] for h in quick.history] == [h["objective"] for h in full.history[:4]]
    # no patience: every round, as before
    assert len(tto.test_time_optimize(*args, rounds=6, patience=None).history) == 12
    with pytest.raises(ValueError, match="patience"):
        tto.test_time_optimize(*args, rounds=2, patience=0)
    with pytest.raises(ValueError, match="tol must be a positive"):
        tto.test_time_optimize(*args, rounds=2, patience=1, tol=0.0)


def test_monotone_step_rule_never_raises_the_objective(shipped):
    net, pp = shipped["mug"]
    args = (net, pp.points, pp.normals, pp.present)
    # ten times the paper's transform step: plain Adam overshoots, and h rises on some step
    wild = {"rounds": 8, "lr_transform": 0.02, "lr_decoder": 1e-3}
    adam = tto.test_time_optimize(*args, **wild)
    values = [h["objective"] for h in adam.history] + [adam.objective_after]
    assert max(np.diff(values)) > 0 and adam.undone == []
    mono = tto.test_time_optimize(*args, **wild, step_rule="monotone")
    values = [h["objective"] for h in mono.history] + [mono.objective_after]
    assert max(np.diff(values)) <= 0.0
    assert mono.undone and all(0 <= s < 16 for s in mono.undone)
    assert mono.objective_after <= mono.objective_before
    # the first step is judged like any other: the same start as plain Adam
    assert mono.history[0]["objective"] == adam.history[0]["objective"]
    with pytest.raises(ValueError, match="step_rule"):
        tto.test_time_optimize(*args, rounds=2, step_rule="line search")
