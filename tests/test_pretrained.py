"""The shipped networks: present, small, loadable with weights_only, refusing what does not fit."""
import shutil

import numpy as np
import pytest
import torch

import data_gen
from coalesce_lite.checkpoint import CheckpointError, load_checkpoint
from coalesce_lite.nn.alignment import AlignmentNet
from coalesce_lite.nn.joint import JointSynthesisNet
from coalesce_lite.pretrained import (FOLDER, available, export_pretrained, load_pretrained,
                                      pretrained_path)

SHIPPED = [(k, c) for k in ("alignment", "joints", "uneroded", "whole") for c in ("chair", "mug")]
#: The joint networks shipped besides the default one, with the other decoder, and the default's decoder.
OTHER_DECODER = {"chair": ("imnet", "local"), "mug": ("imnet", "local")}


def test_every_model_ships_and_is_small():
    assert sorted(available()) == sorted([(k, c, "lite") for k, c in SHIPPED]
                                         + [("joints", c, "lite", d) for c, (d, _) in OTHER_DECODER.items()])
    for kind, category in SHIPPED:
        size = pretrained_path(kind, category).stat().st_size
        assert size < 20e6, (kind, category, size)          # measured 1.9-4.5 MB
    for category, (decoder, _) in OTHER_DECODER.items():
        assert pretrained_path("joints", category, decoder=decoder).stat().st_size < 20e6


@pytest.mark.parametrize("category", sorted(OTHER_DECODER))
def test_both_decoders_ship_and_the_default_is_named(category):
    other, default = OTHER_DECODER[category]
    net, meta = load_pretrained("joints", category)
    assert net.decoder_kind == default == meta.get("decoder", "imnet")
    for decoder in ("imnet", "local"):
        net, meta = load_pretrained("joints", category, decoder=decoder)
        assert net.decoder_kind == decoder and meta["category"] == category
    with pytest.raises(ValueError, match="decoder must be one of"):
        load_pretrained("joints", category, decoder="bsp")
    with pytest.raises(ValueError, match="joint networks only"):
        load_pretrained("alignment", category, decoder="imnet")


@pytest.mark.parametrize("kind,category", SHIPPED)
def test_shipped_models_load_with_their_metadata(kind, category):
    net, meta = load_pretrained(kind, category)
    cls = AlignmentNet if kind == "alignment" else JointSynthesisNet
    assert isinstance(net, cls) and not net.training
    assert meta["category"] == category and meta["config"] == "lite"
    assert meta["kind"] == kind or (meta["kind"] == "joints" and meta["baseline"] == kind)
    assert meta["part_names"] == list(data_gen.PART_NAMES[category])
    assert "resume" not in meta                               # exported: no optimizer state
    assert "/" not in meta.get("data_folder", "")               # no path of the training machine
    assert len(meta["history"]) == meta["epoch"] >= 1
    assert all(np.isfinite(row["train_loss"]) for row in meta["history"])
    # the weights are not an untrained network's: a fresh one with the same seed differs
    fresh = cls(category, "lite", seed=0)
    assert any(not torch.equal(a, b) for a, b in zip(net.state_dict().values(),
                                                     fresh.state_dict().values()))


def test_shipped_joint_models_use_the_joint_frame():
    for category in ("chair", "mug"):
        net, meta = load_pretrained("joints", category)
        assert net.frame == "joint" and meta["frame"] == "joint"


def test_unknown_or_missing_models_are_refused(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="kind must be one of"):
        load_pretrained("decoder", "chair")
    with pytest.raises(ValueError, match="category must be one of"):
        load_pretrained("joints", "table")
    with pytest.raises(ValueError, match="config must be one of"):
        load_pretrained("joints", "chair", "huge")
    with pytest.raises(CheckpointError, match="no pretrained joints network for 'chair' \\(paper\\)"):
        load_pretrained("joints", "chair", "paper")


def test_a_shipped_file_for_another_category_is_refused(tmp_path):
    wrong = tmp_path / "alignment_chair_lite.pt"
    shutil.copy(pretrained_path("alignment", "mug"), wrong)
    with pytest.raises(CheckpointError, match="category 'mug', expected 'chair'"):
        load_checkpoint(wrong, kind="alignment", category="chair")
    with pytest.raises(CheckpointError, match="kind 'alignment', expected 'joints'"):
        load_checkpoint(wrong, kind="joints")


def test_a_damaged_shipped_file_gives_a_clear_error(tmp_path):
    data = pretrained_path("joints", "mug").read_bytes()
    broken = tmp_path / "joints_mug_lite.pt"
    broken.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupted or not a coalesce_lite checkpoint"):
        load_checkpoint(broken)


def test_export_strips_the_training_state(tmp_path, mugs):
    from coalesce_lite.train import train_alignment
    run = train_alignment(mugs, epochs=1, out=tmp_path / "run.pt", progress=False)
    _, full = load_checkpoint(run.checkpoint)
    assert "resume" in full
    out = export_pretrained(run.checkpoint, tmp_path / "shipped.pt")
    net, meta = load_checkpoint(out, kind="alignment", category="mug")
    assert "resume" not in meta and meta["data_folder"] == full["data_folder"].rsplit("/", 1)[-1]
    assert out.stat().st_size < run.checkpoint.stat().st_size
    for a, b in zip(net.state_dict().values(), run.model.state_dict().values()):
        assert torch.equal(a, b)
    assert FOLDER.is_dir()


def test_cli_export(tmp_path, mugs, capsys):
    from coalesce_lite.cli import main
    from coalesce_lite.train import train_alignment
    run = train_alignment(mugs, epochs=1, out=tmp_path / "run.pt", progress=False)
    assert main(["export", str(run.checkpoint), "--out", str(tmp_path / "x.pt")]) == 0
    assert "x.pt" in capsys.readouterr().out
    assert "resume" not in load_checkpoint(tmp_path / "x.pt")[1]
    assert main(["export", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "y.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err and not (tmp_path / "y.pt").exists()


def test_shipped_training_times_are_within_the_budgets():
    """benchmarks/training_times.py sums each shipped network's logged epoch times; none is over
    its budget (measured 45.7 and 56.0 of 60 min for alignment; 154.2 and 63.1 of 240 for the
    default joint networks, 58.0 and 49.9 for the IM-NET ones, 25.9 to 54.2 for the baselines)."""
    import subprocess
    import sys
    from pathlib import Path
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "training_times.py"
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=True).stdout
    rows = [line for line in out.splitlines() if "(lite)" in line]
    assert len(rows) == len(SHIPPED) + len(OTHER_DECODER) and not any("(over)" in row for row in rows)


def test_the_method_network_is_not_taken_for_a_baseline(tmp_path, monkeypatch):
    import coalesce_lite.pretrained as pretrained
    shutil.copy(pretrained_path("joints", "mug"), tmp_path / "whole_mug_lite.pt")
    monkeypatch.setattr(pretrained, "FOLDER", tmp_path)
    with pytest.raises(CheckpointError, match="not the 'whole' baseline"):
        load_pretrained("whole", "mug")
    with pytest.raises(CheckpointError, match="no pretrained uneroded network"):
        load_pretrained("uneroded", "mug")


# measured with the shipped networks on held-out seeds 4, 9, ..., 79 (16 shapes), 2026-12-19: mean
# translation error and mean relative scale error, then the limits asserted (about 1.25-1.5x the
# measurement; the networks shipped before, trained on classic shapes only, measured 0.0144 / 3.7 %,
# 0.0386 / 11.4 %, 0.0109 / 2.9 % and 0.0303 / 4.9 % on the same shapes, and fail every translation limit)
ALIGNMENT_QUALITY = [
    ("chair", "classic", (0.0097, 0.028), (0.012, 0.040)),
    ("chair", "round_seat", (0.0078, 0.022), (0.012, 0.033)),
    ("mug", "classic", (0.0063, 0.020), (0.0090, 0.030)),
    ("mug", "conical", (0.0078, 0.015), (0.012, 0.023)),
]


@pytest.mark.parametrize("category, family, measured, limits", ALIGNMENT_QUALITY)
def test_shipped_alignment_places_held_out_parts(category, family, measured, limits):
    from coalesce_lite.erosion import erode_points
    from coalesce_lite.nn.alignment import normalize_parts
    net = load_pretrained("alignment", category)[0]
    t_err, s_err = [], []
    for seed in range(4, 80, 5):                       # seed % 5 == 4: in no training split
        shape = data_gen.generate(category, seed, family=family)
        pp = erode_points(shape.mesh, shape.face_labels, shape.part_names, seed=seed)
        x, t_true, s_true = normalize_parts(pp.points, pp.present)
        present = torch.from_numpy(pp.present)
        with torch.no_grad():
            t, s = net(x[None].float(), torch.from_numpy(pp.normals)[None], present[None])
        t_err.append(float((t[0] - t_true).norm(dim=-1)[present].mean()))
        s_err.append(float(((s[0] - s_true).abs() / s_true)[present].mean()))
    assert np.mean(t_err) < limits[0], f"{category} {family}: translation error {np.mean(t_err):.4f}"
    assert np.mean(s_err) < limits[1], f"{category} {family}: scale error {np.mean(s_err):.4f}"
