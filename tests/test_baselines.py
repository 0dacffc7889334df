"""The trained baselines: their datasets, their training switch and their test-time outputs."""
import numpy as np
import pytest
import torch

import data_gen
from coalesce_lite import baselines
from coalesce_lite.baselines import (build_baseline_dataset, latent_optimize, uneroded_joint, whole_shape,
                                     whole_shape_samples)
from coalesce_lite.cli import main
from coalesce_lite.erosion import erode_points
from coalesce_lite.evaluation import protocol_input
from coalesce_lite.metrics import chamfer_distance
from coalesce_lite.occupancy import contains
from coalesce_lite.pretrained import load_pretrained
from coalesce_lite.settings import KEPT_AREA
from coalesce_lite.train import train_joints


# ----------------------------------------------------------------------------- data

def test_whole_shape_samples_cover_the_shape():
    mug = data_gen.generate("mug", 4)
    p, occ, group = whole_shape_samples(mug.mesh, n=4000, seed=3)
    assert p.shape == (4000, 3) and p.dtype == np.float32 and occ.dtype == np.uint8
    assert np.array_equal(occ.astype(bool), contains(mug.mesh, p.astype(np.float64)))
    assert np.array_equal(np.bincount(group), [2000, 2000])
    assert np.abs(p[group == 1]).max() <= baselines.WHOLE_BOX
    # half near the surface: those are inside about half the time, the uniform ones seldom
    assert 0.3 < occ[group == 0].mean() < 0.7 and occ[group == 1].mean() < 0.3
    again = whole_shape_samples(mug.mesh, n=4000, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip((p, occ, group), again))


def test_tau_zero_keeps_the_points_near_the_joint():
    chair = data_gen.generate("chair", 4)
    kept = erode_points(chair.mesh, chair.face_labels, chair.part_names, tau=0)
    eroded = erode_points(chair.mesh, chair.face_labels, chair.part_names)
    diag = float(np.linalg.norm(np.ptp(chair.mesh.vertices, axis=0)))
    present = eroded.present
    assert np.array_equal(kept.present, present)
    assert eroded.joint_distance[present].min() >= 0.05 * diag
    assert kept.joint_distance[present, 0].max() < 0.005 * diag      # each part starts at its seam
    assert np.all(np.diff(kept.joint_distance[present], axis=1) >= 0)


@pytest.mark.parametrize("variant", baselines.VARIANTS)
def test_derived_datasets_change_only_their_arrays(tmp_path, mugs, variant):
    ds = build_baseline_dataset(variant, mugs, tmp_path / variant, progress=False)
    assert ds.category == "mug" and len(ds) == len(mugs) and ds.test_indices == mugs.test_indices
    assert ds.config_hash != mugs.config_hash
    assert ds.config["extras_config"]["baseline"] == variant
    a, b = ds.load(1), mugs.load(1)
    samples = ("sample_points", "sample_occupancy", "sample_group")
    points = ("part_points", "part_normals", "joint_distance")
    same, changed = (points, samples) if variant == "whole" else (samples, points)
    assert all(np.array_equal(a[k], b[k]) for k in same + ("match_points", "present"))
    assert not any(np.array_equal(a[k], b[k]) for k in changed)
    assert np.array_equal(a["vertices"], b["vertices"])
    # the same folder again resumes (every file kept)
    assert build_baseline_dataset(variant, mugs, tmp_path / variant, progress=False).config_hash == ds.config_hash


def test_a_joint_balanced_source_keeps_its_balance_in_uneroded_only(tmp_path):
    # The method's datasets are built with --balance joints; the erosion ablation keeps their
    # samples, so it must keep which joint each sample and match point is for (training reads
    # them), while the whole-shape samples belong to no joint.
    from coalesce_lite.data import build_training_dataset
    from coalesce_lite.training_data import JointData

    source = build_training_dataset("mug", 2, tmp_path / "src", n_samples=2048, resolution=64,
                                    balance="joints", progress=False)
    uneroded = build_baseline_dataset("uneroded", source, tmp_path / "u", progress=False)
    whole = build_baseline_dataset("whole", source, tmp_path / "w", progress=False)
    a, b = uneroded.load(0), source.load(0)
    assert all(np.array_equal(a[k], b[k]) for k in ("sample_joint", "match_joint", "joint_pairs"))
    assert uneroded.config["extras_config"]["balance"] == "joints"
    assert "balance" not in whole.config["extras_config"] and "sample_joint" not in whole.load(0)
    assert JointData(uneroded, "train").has_joints and not JointData(whole, "train").has_joints
    assert "sample_joint" in JointData(uneroded, "train")[0]


def test_a_source_of_other_families_derives_the_same_shapes(tmp_path, monkeypatch):
    # The method's datasets mix design families; each derived shape must be the source's own
    # (its part points and samples belong together), so the derivation regenerates the families.
    from coalesce_lite.data import build_training_dataset

    source = build_training_dataset("mug", 2, tmp_path / "src", n_samples=2048, resolution=64,
                                    families=("bowl", "conical"), progress=False)
    derived = build_baseline_dataset("uneroded", source, tmp_path / "u", progress=False)
    assert derived.config["families"] == ["bowl", "conical"]
    assert all(np.array_equal(derived.load(i)["vertices"], source.load(i)["vertices"]) for i in range(2))
    monkeypatch.setattr(source, "family_options", ("classic",))   # the bug this guards against
    with pytest.raises(ValueError, match="is not the shape stored"):
        build_baseline_dataset("whole", source, tmp_path / "w", progress=False)


def test_bad_derivations_are_named(tmp_path, mugs):
    with pytest.raises(ValueError, match="unknown baseline"):
        build_baseline_dataset("thin", mugs, tmp_path / "x", progress=False)
    with pytest.raises(ValueError, match="exceeds"):
        build_baseline_dataset("whole", mugs, tmp_path / "x", count=6, progress=False)
    derived = build_baseline_dataset("whole", mugs, tmp_path / "w", count=2, progress=False)
    with pytest.raises(ValueError, match="already a baseline"):
        build_baseline_dataset("uneroded", derived, tmp_path / "y", progress=False)
    assert main(["data", "derive", "--baseline", "whole", "--from", str(tmp_path / "none"),
                 "--out", str(tmp_path / "z")]) == 2


def test_alpha_zero_trains_on_mse_alone(tmp_path, mugs):
    run = train_joints(mugs, epochs=(0, 1, 1), alpha=0, frame="object", queries=512, progress=False,
                       out=tmp_path / "w.pt")
    full = run.history[-1]
    assert full["stage"] == "full" and full["train_match"] is None and full["train_loss"] == full["train_mse"]
    with pytest.raises(ValueError, match="alpha"):
        train_joints(mugs, epochs=(0, 1, 1), alpha=-1, progress=False)


# ----------------------------------------------------------------------------- shipped networks

@pytest.fixture(scope="module")
def mug4():
    return protocol_input("mug", 4, "gt")


def test_shipped_baselines_load_with_their_settings():
    for category in data_gen.CATEGORIES:
        whole, meta = load_pretrained("whole", category)
        assert whole.frame == "object" and meta["baseline"] == "whole" and meta["settings"]["alpha"] == 0
        uneroded, meta = load_pretrained("uneroded", category)
        assert uneroded.frame == "joint" and meta["baseline"] == "uneroded"
        # the same decoder and budget as the method's joint network with that decoder, on its data
        decoder = meta.get("decoder", "imnet")
        assert whole.decoder_kind == uneroded.decoder_kind == decoder
        joints, method = load_pretrained("joints", category, decoder=decoder)
        assert meta["settings"]["epochs"] == method["settings"]["epochs"]
        assert meta["data_folder"] == method["data_folder"] + "_uneroded"
    with pytest.raises(ValueError, match="kind must be one of .*'whole'"):
        load_pretrained("thin", "mug")


def test_whole_shape_is_closed_and_latent_optimisation_lowers_its_loss(mug4):
    net, _ = load_pretrained("whole", "mug")
    before = [p.detach().clone() for p in net.parameters()]
    mesh = whole_shape(net, mug4.parts, "mug", resolution=64)
    assert mesh.is_watertight
    cd = chamfer_distance(mesh, mug4.ground_truth) * 1e3
    assert cd < 0.7, cd              # measured 0.34 at 4096 points (the eroded parts: 0.33); margin 2x
    from coalesce_lite.baselines import _clouds
    points, normals, present = _clouds(mug4.parts, "mug", 0, KEPT_AREA["mug"])
    z, history = latent_optimize(net, points, normals, present, steps=10)
    assert z.shape == (1, net.z_dim) and len(history) == 11 and history[-1] < history[0]
    with torch.no_grad():
        z0 = net.encode(*(torch.as_tensor(np.asarray(a))[None] for a in (points, normals, present)))
    fixed = ~net.latent_mask()
    assert torch.equal(z[:, fixed], z0[:, fixed]) and not torch.equal(z, z0)   # codes move, positions do not
    assert all(torch.equal(a, b) for a, b in zip(before, net.parameters()))     # the network is untouched


def test_uneroded_joint_adds_a_joint_to_the_original_parts(mug4):
    net, _ = load_pretrained("uneroded", "mug")
    mesh = uneroded_joint(net, mug4.originals, "mug", resolution=64)
    n_parts = sum(len(m.faces) for m in mug4.originals.values())
    assert len(mesh.faces) > n_parts
    cd = chamfer_distance(mesh, mug4.ground_truth) * 1e3
    assert cd < 0.6, cd              # measured 0.31 at 4096 points; margin 1.9x


def test_wrong_networks_are_named(mug4):
    whole, _ = load_pretrained("whole", "mug")
    joints, _ = load_pretrained("joints", "mug")
    with pytest.raises(ValueError, match="object"):
        whole_shape(joints, mug4.parts, "mug")
    with pytest.raises(ValueError, match="joint"):
        uneroded_joint(whole, mug4.originals, "mug")
    with pytest.raises(ValueError, match="unknown part"):
        whole_shape(whole, {"lid": mug4.parts["body"]}, "mug")


def test_baselines_plug_into_the_evaluation():
    from coalesce_lite.baselines import baseline_methods
    from coalesce_lite.evaluation import BASELINES, METHODS, evaluate_protocol

    methods = baseline_methods("mug", resolution=64, latent_steps=10)
    assert tuple(methods) == BASELINES
    with pytest.raises(ValueError, match="latent_steps must be a positive integer"):
        baseline_methods("mug", latent_steps=0)
    result = evaluate_protocol("mug", "jitter", count=1, methods=methods, tto_rounds=2, resolution=64,
                               n_chamfer=4096, n_lfd_rotations=2, progress=False)
    assert result.methods == list(METHODS) + list(BASELINES)
    assert "--no-baselines" not in result.command
    by = {r["method"]: r for r in result.rows}
    assert by["whole_shape"]["watertight"] and by["whole_shape_latent"]["watertight"]
    assert all(np.isfinite(by[m]["chamfer_x1e3"]) and by[m]["seconds_method"] > 0 for m in BASELINES)
