"""Training data, training loops, resume and the `coalesce-lite train` command (tiny datasets)."""
import csv
import json
import shutil

import numpy as np
import pytest
import torch

from coalesce_lite import losses
from coalesce_lite.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from coalesce_lite.cli import main
from coalesce_lite.data import build_training_dataset
from coalesce_lite.surface import boundary_distance, segmentation_boundary
from coalesce_lite.train import (full_lr, pretrain_lr, query_count, reconstruction_loss, train_alignment,
                                 train_joints)
from coalesce_lite.training_data import AlignmentData, JointData


def _losses(history, keys=("train_loss", "test_loss")):
    return [[row[k] for k in keys] for row in history]


# --------------------------------------------------------------------------- data

def test_alignment_items_place_back_exactly(chairs):
    data = AlignmentData(chairs, "train")
    for k in range(len(data)):
        item = data[k]
        present = item["present"]
        placed = item["points"] * item["scale"][:, None, None] + item["translation"][:, None]
        # float32 normalisation round trip: measured 3e-8, bound 1e-6
        assert torch.allclose(placed[present], item["target_points"][present], atol=1e-6)
        pts = item["points"][present]
        assert torch.allclose(pts.mean(1), torch.zeros(3), atol=1e-6)
        diag = torch.linalg.vector_norm(pts.amax(1) - pts.amin(1), dim=-1)
        assert torch.allclose(diag, torch.ones_like(diag), atol=1e-5)
        assert (item["points"][~present] == 0).all() and (item["scale"][~present] == 1).all()
    absent = [k for k in range(len(data)) if not data[k]["present"].all()]
    assert absent, "the fixture should hold a chair without arms"


def test_part_dropout_reframes_the_targets(chairs):
    plain = AlignmentData(chairs, "train")
    data = AlignmentData(chairs, "train", drop={"back": 1.0}, seed=2)
    back = plain.part_names.index("back")
    for k in range(len(data)):
        item, whole = data[k], plain[k]
        present = item["present"]
        assert not present[back] and present.sum() == whole["present"].sum() - 1
        # the parts left keep their inputs bit for bit (the index cache still hits)
        assert torch.equal(item["points"][present], whole["points"][present])
        assert (item["points"][back] == 0).all() and item["scale"][back] == 1
        placed = item["points"] * item["scale"][:, None, None] + item["translation"][:, None]
        assert torch.allclose(placed[present], item["target_points"][present], atol=1e-6)
        # the frame is the generator's: the remaining mesh's bbox, centred, unit diagonal
        mesh, labels, _ = chairs.shape(data.items[k])
        v = mesh.vertices[np.unique(mesh.faces[present.numpy()[labels]])]
        centre, diagonal = (v.min(0) + v.max(0)) / 2, np.linalg.norm(np.ptp(v, 0))
        expected = (whole["target_points"][present].numpy() - centre) / diagonal
        assert np.allclose(item["target_points"][present].numpy(), expected, atol=1e-6)
        # a chair without its back is taller in its parts' units: every scale grew
        assert (item["scale"][present] > whole["scale"][present]).all()


def test_part_dropout_draws_per_epoch_and_bad_rates(chairs):
    data = AlignmentData(chairs, "train", drop={"back": 0.5}, seed=1)
    def backs():
        return [bool(data[k]["present"][0]) for k in range(len(data))]
    first = backs()
    assert backs() == first                      # the same epoch draws the same
    data.set_epoch(1)
    assert backs() != first and 0 < sum(first) < len(first)
    assert AlignmentData(chairs, "test").drop == {}
    for drop, message in [({"bak": 0.1}, "drop names part 'bak'"), ({"back": 1.5}, r"probability in \[0, 1\]"),
                          (["back"], "dict of part name")]:
        with pytest.raises(ValueError, match=message):
            AlignmentData(chairs, "train", drop=drop)


def test_mirror_augmentation_reflects_inputs_and_targets(chairs, mugs, monkeypatch):
    for shapes, axis in [(chairs, 0), (mugs, 2)]:
        first = AlignmentData(shapes, "train").part_names[0]
        data = AlignmentData(shapes, "train", mirror=1.0, drop={first: 0.5}, seed=3)
        ref = AlignmentData(shapes, "train", drop={first: 0.5}, seed=3)
        flip = torch.ones(3)
        flip[axis] = -1
        for k in range(len(data)):
            item, plain = data[k], ref[k]
            # the mirror is drawn in a stream of its own: the parts dropped are the same
            assert torch.equal(item["present"], plain["present"])
            for key in ("points", "normals", "translation", "target_points"):
                assert torch.equal(item[key], plain[key] * flip), key
            assert torch.equal(item["scale"], plain["scale"])
            present = item["present"]
            placed = item["points"] * item["scale"][:, None, None] + item["translation"][:, None]
            assert torch.allclose(placed[present], item["target_points"][present], atol=1e-6)
    half, plain = AlignmentData(chairs, "train", mirror=0.5), AlignmentData(chairs, "train")
    flipped = [not torch.equal(half[k]["points"], plain[k]["points"]) for k in range(len(half))]
    assert 0 < sum(flipped) < len(flipped)
    half.set_epoch(1)
    assert [not torch.equal(half[k]["points"], plain[k]["points"]) for k in range(len(half))] != flipped
    for bad in (1.5, -0.1, True, "0.5"):
        with pytest.raises(ValueError, match=r"mirror must be a probability in \[0, 1\]"):
            AlignmentData(chairs, "train", mirror=bad)
    import coalesce_lite.training_data
    monkeypatch.setattr(coalesce_lite.training_data, "MIRROR_AXIS", {"chair": 0})   # a category without one
    with pytest.raises(ValueError, match="plane of symmetry"):
        AlignmentData(mugs, "train", mirror=0.5)
    assert AlignmentData(mugs, "train").mirror == 0.0                              # without mirroring: fine


def test_bar_chairs_repeated_in_train_only(chairs):
    bars = [i for i in chairs.train_indices if chairs.styles[i]["back"] == "bars"]
    assert bars, "the fixture should hold a bar-back chair"
    train = AlignmentData(chairs, "train")
    assert len(train) == len(chairs.train) + 3 * len(bars)
    assert all(train.items.count(i) == 4 for i in bars)
    assert len(JointData(chairs, "train")) == len(train)
    assert len(AlignmentData(chairs, "test")) == len(chairs.test)
    assert len(AlignmentData(chairs, "train", repeat_bars=1)) == len(chairs.train)


def test_joint_queries_redrawn_per_epoch(mugs):
    data = JointData(mugs, "train", n_queries=512, seed=3)
    stored = mugs.load(data.items[0])["sample_points"]
    first = data[0]["sample_points"]
    assert first.shape == (512, 3)
    rows = {tuple(p) for p in stored.tolist()}
    assert all(tuple(p) in rows for p in first.tolist())           # a subset of the stored ones
    assert torch.equal(data[0]["sample_points"], first)            # same epoch: same subset
    data.set_epoch(1)
    assert not torch.equal(data[0]["sample_points"], first)        # next epoch: another one
    data.set_queries(None)
    assert data[0]["sample_points"].shape == (2048, 3)
    with pytest.raises(ValueError, match="exceeds the 2048 occupancy samples"):
        data.set_queries(4096)


def test_joint_targets_are_the_uneroded_parts(chairs):
    data = JointData(chairs, "train", targets=True)
    item = data[0]
    assert "target_points" in item and "target_points" not in JointData(chairs)[0]
    d = chairs.load(data.items[0])
    segments = segmentation_boundary(_mesh(d), d["face_labels"])
    tau = chairs.config["extras_config"]["tau"]
    for i in np.flatnonzero(item["present"].numpy()):
        eroded = boundary_distance(item["part_points"][i].numpy(), segments)
        whole = boundary_distance(item["target_points"][i].numpy(), segments)
        # eroded points keep tau (0.05) from every seam; the whole part reaches them
        assert eroded.min() >= tau - 1e-6
        assert whole.min() < 0.2 * tau
    assert torch.equal(data[0]["target_points"], item["target_points"])    # cached, same


def _mesh(d):
    import trimesh
    return trimesh.Trimesh(d["vertices"], d["faces"], process=False)


def test_bad_datasets(tmp_path, mugs):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="empty"):
        AlignmentData(empty)
    with pytest.raises(ValueError, match="does not exist"):
        JointData(tmp_path / "missing")
    half = tmp_path / "half"
    shutil.copytree(mugs.folder, half)
    manifest = json.loads((half / "manifest.json").read_text())
    manifest["complete"] = False
    (half / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="incomplete"):
        AlignmentData(half)
    shapes = build_training_dataset("mug", 1, tmp_path / "shapes", shapes_only=True, progress=False)
    with pytest.raises(ValueError, match="holds shapes only"):
        train_alignment(shapes, epochs=1, progress=False)
    one = build_training_dataset("mug", 1, tmp_path / "one", n_samples=256, resolution=32,
                                 progress=False)
    with pytest.raises(ValueError, match="test split .* is empty"):
        AlignmentData(one, "test")
    with pytest.raises(ValueError, match="split must be"):
        AlignmentData(mugs, "validation")


# --------------------------------------------------------------------------- losses, schedules

def test_schedules_follow_the_paper():
    assert [pretrain_lr(e, 100) for e in (0, 19, 20, 39, 40, 60, 80, 99)] == \
        [1e-3, 1e-3, 5e-4, 5e-4, 2.5e-4, 1.25e-4, 1.25e-4, 1.25e-4]
    # coarse to fine: 512 queries per shape, doubled every quarter of stage ii, up to the final count
    assert [query_count(e, 80, 4096) for e in (0, 19, 20, 40, 60, 79)] == \
        [512, 512, 1024, 2048, 4096, 4096]
    assert [query_count(e, 4, 2048) for e in range(4)] == [512, 1024, 2048, 2048]
    # stage iii: 3e-4, then 1e-4 for the last quarter
    assert [full_lr(e, 8) for e in range(8)] == [3e-4] * 6 + [1e-4] * 2
    assert full_lr(0, 1) == 3e-4


def test_reconstruction_loss_is_chamfer():
    g = torch.Generator().manual_seed(0)
    a = (torch.rand(3, 300, 3, generator=g)).requires_grad_()
    b = torch.rand(3, 200, 3, generator=g)
    fast, slow = reconstruction_loss(a, b), losses.chamfer(a, b)
    ga, = torch.autograd.grad(fast, a)
    gb, = torch.autograd.grad(slow, a)
    # measured differences 0 and 1e-9 (float rounding); bounds 1e-6 relative
    assert abs(fast.item() - slow.item()) <= 1e-6 * slow.item()
    assert torch.allclose(ga, gb, rtol=1e-4, atol=1e-8)


# --------------------------------------------------------------------------- training

def test_alignment_deterministic_and_resumes_exactly(tmp_path, mugs):
    kw = dict(epochs=2, batch_size=2, seed=1, progress=False)
    ref = train_alignment(mugs, out=tmp_path / "ref.pt", **kw)
    assert [r["epoch"] for r in ref.history] == [1, 2]
    assert all(0 < r["train_loss"] < 1 and 0 < r["test_loss"] < 1 for r in ref.history)
    part = train_alignment(mugs, out=tmp_path / "run.pt", **dict(kw, epochs=1))
    assert _losses(part.history) == _losses(ref.history[:1])       # two runs: same losses
    done = train_alignment(mugs, out=tmp_path / "run.pt", resume=tmp_path / "run.pt", **kw)
    assert _losses(done.history) == _losses(ref.history)           # resumed: same as uninterrupted
    for p, q in zip(ref.model.parameters(), done.model.parameters()):
        assert torch.equal(p, q)
    with open(tmp_path / "run.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["train_loss"]) for r in rows] == [r["train_loss"] for r in ref.history]
    model, meta = load_checkpoint(tmp_path / "run.pt", kind="alignment", category="mug")
    assert meta["epoch"] == 2 and meta["data_config_hash"] == mugs.config_hash
    assert meta["settings"]["seed"] == 1 and meta["settings"]["loss"] == "point-to-point L2"
    with pytest.raises(CheckpointError, match="seed = 1, this run asks for 2"):
        train_alignment(mugs, resume=tmp_path / "run.pt", **dict(kw, seed=2))
    with pytest.raises(CheckpointError, match="already run 2 epochs"):
        train_alignment(mugs, resume=tmp_path / "run.pt", **dict(kw, epochs=1))
    with pytest.raises(CheckpointError, match="kind 'alignment', expected 'joints'"):
        train_joints(mugs, epochs=(0, 1, 0), resume=tmp_path / "run.pt", progress=False)
    bare = save_checkpoint(tmp_path / "bare.pt", model, metadata={
        k: meta[k] for k in ("kind", "category", "part_names", "config", "data_config_hash")})
    with pytest.raises(CheckpointError, match="no training state"):
        train_alignment(mugs, resume=bare, **kw)
    other = build_training_dataset("mug", 1, tmp_path / "other", n_samples=256, resolution=32,
                                   progress=False)
    with pytest.raises(CheckpointError, match=f"hash '{mugs.config_hash}', this dataset has"):
        train_alignment(other, resume=tmp_path / "run.pt", **kw)


def test_alignment_with_part_dropout_records_and_resumes_it(tmp_path, chairs, capsys):
    kw = dict(epochs=2, batch_size=4, seed=0, progress=False, drop={"back": 0.5}, mirror=0.5)
    ref = train_alignment(chairs, out=tmp_path / "ref.pt", **kw)
    settings = load_checkpoint(tmp_path / "ref.pt")[1]["settings"]
    assert settings["drop"] == {"back": 0.5} and settings["mirror"] == 0.5
    train_alignment(chairs, out=tmp_path / "run.pt", **dict(kw, epochs=1))
    done = train_alignment(chairs, out=tmp_path / "run.pt", resume=tmp_path / "run.pt", **kw)
    assert _losses(done.history) == _losses(ref.history)
    with pytest.raises(CheckpointError, match="drop"):
        train_alignment(chairs, resume=tmp_path / "run.pt", **dict(kw, drop=None))
    with pytest.raises(CheckpointError, match="mirror"):
        train_alignment(chairs, resume=tmp_path / "run.pt", **dict(kw, mirror=0.0))
    base = ["train", "alignment", "--category", "chair", "--data", str(chairs.folder),
            "--epochs", "1", "--out", str(tmp_path / "cli.pt")]
    assert main(base + ["--drop", "back0.5"]) == 2
    assert "PART=PROBABILITY" in capsys.readouterr().err
    assert main(base + ["--drop", "seat=2"]) == 2
    assert "probability in [0, 1]" in capsys.readouterr().err
    assert main(["evaluate", "joints", "--data", str(chairs.folder), "--drop", "back=1"]) == 2
    assert "alignment only" in capsys.readouterr().err


def test_alignment_step_schedule_drops_the_rate_for_the_last_quarter(tmp_path, mugs):
    kw = dict(epochs=4, batch_size=2, seed=1, progress=False)
    step = train_alignment(mugs, out=tmp_path / "step.pt", **kw)
    assert [r["lr"] for r in step.history] == [1e-3, 1e-3, 1e-3, 1e-4]
    flat = train_alignment(mugs, lr_schedule="constant", **kw)
    assert [r["lr"] for r in flat.history] == [1e-3] * 4
    assert _losses(flat.history[:3]) == _losses(step.history[:3])   # the same run until the drop
    assert flat.history[3]["train_loss"] != step.history[3]["train_loss"]
    with pytest.raises(CheckpointError, match="lr_schedule = 'step', this run asks for None"):
        train_alignment(mugs, resume=tmp_path / "step.pt", lr_schedule="constant", **kw)


def test_joints_three_stages_deterministic_and_resume(tmp_path, mugs, chairs):
    kw = dict(batch_size=2, seed=0, progress=False)
    ref = train_joints(mugs, epochs=(1, 1, 2), out=tmp_path / "ref.pt", **kw)
    assert [r["stage"] for r in ref.history] == ["pretrain", "mse", "full", "full"]
    assert [r["lr"] for r in ref.history] == [1e-3, 1e-3, 3e-4, 3e-4]
    assert [r["n_queries"] for r in ref.history] == [None, 512, 2048, 2048]
    first, mse, full = ref.history[0], ref.history[1], ref.history[2]
    assert first["train_mse"] is None and first["n_queries"] is None
    assert mse["train_match"] is None and mse["train_loss"] == mse["train_mse"]
    # L_joint = L_mse + 0.2 L_match (per-batch sums: float rounding only)
    assert abs(full["train_loss"] - full["train_mse"] - 0.2 * full["train_match"]) < 1e-6
    # an untrained sigmoid decoder says ~0.5 everywhere: mse near 0.25 (measured 0.24)
    assert 0.1 < mse["train_mse"] < 0.4
    keys = ("train_loss", "train_mse", "train_match", "test_loss")
    part = train_joints(mugs, epochs=(1, 1, 1), out=tmp_path / "run.pt", **kw)
    assert _losses(part.history, keys) == _losses(ref.history[:3], keys)
    done = train_joints(mugs, epochs=(1, 1, 2), out=tmp_path / "run.pt",
                        resume=tmp_path / "run.pt", **kw)
    assert _losses(done.history, keys) == _losses(ref.history, keys)
    for p, q in zip(ref.model.parameters(), done.model.parameters()):
        assert torch.equal(p, q)
    with pytest.raises(CheckpointError, match="cannot continue with epochs"):
        train_joints(mugs, epochs=(2, 1, 2), resume=tmp_path / "run.pt", **kw)
    with pytest.raises(CheckpointError, match="category 'mug', expected 'chair'"):
        train_joints(chairs, epochs=(1, 1, 2), resume=tmp_path / "ref.pt", **kw)


def test_index_cache_trains_bit_identically(mugs, chairs):
    """Cached sampling/grouping indices change the time only: same losses (==), same weights."""
    from coalesce_lite.nn import pointnet2
    keys = ("train_loss", "train_mse", "train_match", "test_loss")
    # one epoch a stage: the stages and the test pass share one cache
    kw = dict(epochs=(1, 1, 1), batch_size=2, seed=2, progress=False)
    cached = train_joints(mugs, index_cache=True, **kw)
    plain = train_joints(mugs, index_cache=False, **kw)
    assert _losses(cached.history, keys) == _losses(plain.history, keys)
    for p, q in zip(cached.model.parameters(), plain.model.parameters()):
        assert torch.equal(p, q)
    # chairs: a chair without arms (subsets of rows) and a bar back that comes 4 times an epoch
    kw = dict(epochs=1, batch_size=3, seed=2, progress=False)
    cached = train_alignment(chairs, index_cache=True, **kw)
    plain = train_alignment(chairs, index_cache=False, **kw)
    assert _losses(cached.history) == _losses(plain.history)
    for p, q in zip(cached.model.parameters(), plain.model.parameters()):
        assert torch.equal(p, q)
    assert pointnet2._MEMO is None                     # the cache is gone after training


def test_pretraining_learns(mugs):
    run = train_joints(mugs, epochs=(4, 0, 0), batch_size=2, progress=False)
    first, last = run.history[0]["train_loss"], run.history[-1]["train_loss"]
    # measured on these mugs: 0.046 -> 0.021 (ratio 0.47); asserted: ratio below 0.7
    assert last < 0.7 * first
    assert [r["lr"] for r in run.history] == [1e-3, 5e-4, 2.5e-4, 1.25e-4]
    assert run.checkpoint is None and len(run.point_decoder) == 2


@pytest.mark.parametrize("kwargs, message", [
    (dict(config="huge"), "config must be one of"),
    (dict(epochs=0), "epochs must be a positive integer"),
    (dict(batch_size=0), "batch_size must be"),
    (dict(lr=-1.0), "lr must be a positive number"),
    (dict(seed=-3), "seed"),
    (dict(device="toaster"), "device must be a torch device"),
    (dict(index_cache="yes"), "index_cache must be True or False"),
    (dict(lr_schedule="cosine"), "schedule must be one of"),
])
def test_bad_alignment_arguments(mugs, kwargs, message):
    with pytest.raises(ValueError, match=message):
        train_alignment(mugs, progress=False, **kwargs)


@pytest.mark.parametrize("epochs, message", [
    ((1, 1), "triple"), ((0, 0, 0), "all zero"), ((1, -1, 1), r"epochs\[1\] \(mse\)"), (3, "triple"),
])
def test_bad_joint_epochs(mugs, epochs, message):
    with pytest.raises(ValueError, match=message):
        train_joints(mugs, epochs=epochs, progress=False)


def test_out_must_be_a_file(tmp_path, mugs):
    with pytest.raises(ValueError, match="is a folder"):
        train_alignment(mugs, epochs=1, out=tmp_path, progress=False)


# --------------------------------------------------------------------------- CLI

def test_cli_train(tmp_path, mugs, capsys):
    out = tmp_path / "cli" / "mug.pt"
    base = ["train", "alignment", "--category", "mug", "--data", str(mugs.folder),
            "--batch-size", "4", "--out", str(out)]
    assert main(base + ["--epochs", "1"]) == 0
    assert "1 epochs" in capsys.readouterr().out
    assert load_checkpoint(out, kind="alignment")[1]["epoch"] == 1
    assert main(base + ["--epochs", "1"]) == 2                    # would overwrite: refused
    assert "--resume" in capsys.readouterr().err
    assert main(base + ["--epochs", "2", "--resume", str(out)]) == 0
    assert load_checkpoint(out)[1]["epoch"] == 2
    assert out.with_suffix(".csv").read_text().count("\n") == 3   # header + 2 epochs
    assert main(["train", "alignment", "--category", "chair", "--data", str(mugs.folder)]) == 2
    assert "holds mugs" in capsys.readouterr().err
    joints = ["train", "joints", "--category", "mug", "--data", str(mugs.folder),
              "--out", str(tmp_path / "j.pt"), "--batch-size", "4"]
    assert main(joints + ["--epochs", "1", "1"]) == 2
    assert "three counts" in capsys.readouterr().err
    assert main(joints + ["--epochs", "0", "1", "0"]) == 0
    assert load_checkpoint(tmp_path / "j.pt", kind="joints")[1]["history"][0]["stage"] == "mse"
    assert main(["train", "joints", "--category", "mug", "--data", str(tmp_path / "nowhere")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_joints_with_the_local_decoder(tmp_path, mugs, capsys):
    """The three stages with decoder="local" (one epoch each): finite losses, the kind in the
    checkpoint, the loaded network decodes as the trained one; resume and arguments checked."""
    from coalesce_lite.nn.joint import LocalDecoder
    kw = dict(batch_size=2, seed=0, progress=False)
    run = train_joints(mugs, epochs=(1, 1, 1), decoder="local", out=tmp_path / "local.pt", **kw)
    assert [r["stage"] for r in run.history] == ["pretrain", "mse", "full"]
    for row in run.history:
        values = [row[k] for k in ("train_loss", "train_mse", "train_match", "test_loss") if row[k] is not None]
        assert values and np.isfinite(values).all(), row
    assert isinstance(run.model.decoder, LocalDecoder)
    model, meta = load_checkpoint(tmp_path / "local.pt", kind="joints")
    assert meta["decoder"] == "local" and model.decoder_kind == "local"
    d = mugs.load(0)
    args = [torch.as_tensor(d[k])[None] for k in ("part_points", "part_normals", "present", "sample_points")]
    with torch.no_grad():
        assert torch.equal(model(*args), run.model(*args))
    with pytest.raises(CheckpointError, match="has the 'local' decoder, this run asks for 'imnet'"):
        train_joints(mugs, epochs=(1, 1, 2), out=tmp_path / "local.pt", resume=tmp_path / "local.pt", **kw)
    with pytest.raises(ValueError, match=r"decoder must be one of \['imnet', 'local'\]"):
        train_joints(mugs, epochs=(0, 1, 0), decoder="conv", **kw)
    out = tmp_path / "cli.pt"
    assert main(["train", "joints", "--category", "mug", "--data", str(mugs.folder), "--out", str(out),
                 "--batch-size", "4", "--epochs", "0", "1", "0", "--decoder", "local"]) == 0
    assert load_checkpoint(out)[1]["decoder"] == "local"
    assert main(["train", "alignment", "--category", "mug", "--data", str(mugs.folder),
                 "--out", str(tmp_path / "a.pt"), "--decoder", "local"]) == 2
    assert "--decoder apply to joints only" in capsys.readouterr().err
