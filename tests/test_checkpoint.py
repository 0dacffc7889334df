"""Checkpoints: round trip, weights_only metadata, refusals, corrupted files."""
import pickle

import pytest
import torch

from coalesce_lite.checkpoint import (CheckpointError, load_checkpoint, read_checkpoint,
                                      save_checkpoint)
from coalesce_lite.nn.alignment import AlignmentNet
from coalesce_lite.nn.joint import JointSynthesisNet

MUG = ["body", "handle"]


def _meta(kind="alignment", category="mug", config="lite", **extra):
    return dict(kind=kind, category=category, part_names=list(MUG), config=config, **extra)


def _parts(seed=0, B=2):
    g = torch.Generator().manual_seed(seed)
    points = torch.rand(B, 2, 2048, 3, generator=g) - 0.5
    normals = torch.nn.functional.normalize(torch.randn(B, 2, 2048, 3, generator=g), dim=-1)
    present = torch.tensor([[True, True], [True, False]])[:B]
    return points, normals, present


@pytest.fixture(scope="module")
def alignment_file(tmp_path_factory):
    torch.manual_seed(0)
    net = AlignmentNet(MUG, "lite", seed=3)
    path = tmp_path_factory.mktemp("ckpt") / "sub" / "align.pt"     # the folder is created
    state = {"optimizer": torch.optim.Adam(net.parameters()).state_dict(),
             "tensor": torch.arange(4)}
    save_checkpoint(path, net, metadata=_meta(epoch=3, history=[{"epoch": 1, "loss": 0.5}],
                                              resume=state))
    return net, path


def test_alignment_round_trip_same_outputs(alignment_file):
    net, path = alignment_file
    loaded, meta = load_checkpoint(path, kind="alignment", category="mug", config="lite")
    assert isinstance(loaded, AlignmentNet) and not loaded.training
    points, normals, present = _parts()
    with torch.no_grad():
        t0, s0 = net(points, normals, present)
        t1, s1 = loaded(points, normals, present)
    assert torch.equal(t0, t1) and torch.equal(s0, s1)     # same weights: bit-identical
    assert meta["epoch"] == 3 and meta["history"] == [{"epoch": 1, "loss": 0.5}]
    assert meta["library_version"]                           # filled in by save_checkpoint
    assert torch.equal(meta["resume"]["tensor"], torch.arange(4))


def test_joint_round_trip_same_outputs(tmp_path):
    net = JointSynthesisNet(MUG, "lite", seed=1)
    path = save_checkpoint(tmp_path / "joints.pt", net, metadata=_meta(kind="joints"))
    loaded, meta = load_checkpoint(path, kind="joints")
    points, normals, present = _parts(1, B=1)
    queries = torch.rand(1, 200, 3) - 0.5
    with torch.no_grad():
        assert torch.equal(net(points, normals, present, queries),
                           loaded(points, normals, present, queries))
    assert meta["kind"] == "joints"


def test_file_is_plain_for_weights_only(alignment_file):
    _, path = alignment_file
    payload = torch.load(path, weights_only=True)           # raises on any non-plain object
    assert payload["format"] == "coalesce_lite-checkpoint"
    assert set(payload["metadata"]) >= {"kind", "category", "part_names", "config"}


@pytest.mark.parametrize("key, wanted", [("kind", "joints"), ("category", "chair"),
                                         ("config", "paper")])
def test_refuses_other_kind_category_config(alignment_file, key, wanted):
    _, path = alignment_file
    found = {"kind": "alignment", "category": "mug", "config": "lite"}[key]
    with pytest.raises(CheckpointError, match=f"{key} '{found}', expected '{wanted}'"):
        load_checkpoint(path, **{key: wanted})


def test_corrupted_files(tmp_path, alignment_file):
    _, good = alignment_file
    data = good.read_bytes()
    cases = {
        "truncated.pt": data[: len(data) // 2],
        "garbage.pt": b"this is not a checkpoint at all" * 10,
        "empty.pt": b"",
        # a pickle that would run code on a plain torch.load: weights_only refuses it
        "pickle.pt": pickle.dumps(_Evil(), protocol=2),
    }
    for name, raw in cases.items():
        path = tmp_path / name
        path.write_bytes(raw)
        with pytest.raises(CheckpointError, match="corrupted or not a coalesce_lite checkpoint") as err:
            load_checkpoint(path)
        assert err.value.__cause__ is None and err.value.__suppress_context__   # no pickle traceback
    # a valid torch file that is not ours
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(CheckpointError, match="not a coalesce_lite checkpoint"):
        load_checkpoint(other)
    assert not _Evil.ran


class _Evil:
    ran = False

    def __reduce__(self):
        return (_Evil._run, ())

    @staticmethod
    def _run():
        _Evil.ran = True
        return "ran"


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.pt")
    with pytest.raises(CheckpointError, match="is a folder"):
        load_checkpoint(tmp_path)


def test_weights_that_do_not_fit(tmp_path):
    # mug weights labelled as a chair checkpoint: the chair network has other shapes
    net = AlignmentNet(MUG, "lite", seed=0)
    path = save_checkpoint(tmp_path / "x.pt", net, metadata=dict(
        _meta(), category="chair", part_names=["back", "seat", "leg", "arm"]))
    with pytest.raises(CheckpointError, match="do not fit"):
        load_checkpoint(path)


def test_save_refuses_bad_metadata(tmp_path):
    import numpy as np
    net = AlignmentNet(MUG, "lite", seed=0)
    with pytest.raises(ValueError, match=r"metadata\['extra'\] is a ndarray"):
        save_checkpoint(tmp_path / "a.pt", net, metadata=_meta(extra=np.zeros(3)))
    with pytest.raises(ValueError, match="lacks"):
        save_checkpoint(tmp_path / "a.pt", net, metadata={"kind": "alignment"})
    with pytest.raises(ValueError, match="kind must be one of"):
        save_checkpoint(tmp_path / "a.pt", net, metadata=_meta(kind="other"))
    with pytest.raises(ValueError, match="config must be one of"):
        save_checkpoint(tmp_path / "a.pt", net, metadata=_meta(config="huge"))
    with pytest.raises(ValueError, match="nn.Module"):
        save_checkpoint(tmp_path / "a.pt", "not a model", metadata=_meta())
    assert not list(tmp_path.iterdir())          # nothing written by the refused calls


def test_device_argument(alignment_file):
    _, path = alignment_file
    with pytest.raises(ValueError, match="device"):
        read_checkpoint(path, device="not-a-device")
    net, _ = load_checkpoint(path, device=torch.device("cpu"))
    assert net.device.type == "cpu"


# ----------------------------------------------------------------------------- decoder kinds

def test_local_decoder_round_trip_same_outputs(tmp_path):
    net = JointSynthesisNet(MUG, "lite", decoder="local", seed=2)
    path = save_checkpoint(tmp_path / "local.pt", net, metadata=_meta(kind="joints"))
    loaded, meta = load_checkpoint(path, kind="joints")
    assert meta["decoder"] == "local" and loaded.decoder_kind == "local" and meta["frame"] == "joint"
    assert list(loaded.state_dict()) == list(net.state_dict())
    points, normals, present = _parts(2)
    queries = torch.rand(2, 300, 3) - 0.5
    with torch.no_grad():
        assert torch.equal(net(points, normals, present, queries), loaded(points, normals, present, queries))
    # the same weights in an IM-NET network do not fit, so the kind must come from the metadata
    payload = torch.load(path, weights_only=True)
    payload["metadata"]["decoder"] = "imnet"
    torch.save(payload, tmp_path / "mislabelled.pt")
    with pytest.raises(CheckpointError, match="do not fit"):
        load_checkpoint(tmp_path / "mislabelled.pt")


def test_checkpoints_without_a_decoder_field_load_as_imnet(tmp_path):
    net = JointSynthesisNet(MUG, "lite", seed=1)
    path = save_checkpoint(tmp_path / "j.pt", net, metadata=_meta(kind="joints"))
    payload = torch.load(path, weights_only=True)
    assert payload["metadata"].pop("decoder") == "imnet"          # filled in from the model
    torch.save(payload, tmp_path / "old.pt")                       # as written before the field
    loaded, meta = load_checkpoint(tmp_path / "old.pt")
    assert "decoder" not in meta and loaded.decoder_kind == "imnet"
    points, normals, present = _parts(1)
    queries = torch.rand(2, 100, 3) - 0.5
    with torch.no_grad():
        assert torch.equal(net(points, normals, present, queries), loaded(points, normals, present, queries))


def test_bad_or_contradicting_decoder_metadata(tmp_path):
    net = JointSynthesisNet(MUG, "lite", decoder="local", seed=0)
    with pytest.raises(ValueError, match="metadata decoder is 'imnet', but the model has the 'local'"):
        save_checkpoint(tmp_path / "a.pt", net, metadata=_meta(kind="joints", decoder="imnet"))
    align = AlignmentNet(MUG, "lite", seed=0)
    with pytest.raises(ValueError, match=r"decoder must be one of \['imnet', 'local'\]"):
        save_checkpoint(tmp_path / "a.pt", align, metadata=_meta(decoder="conv"))
    path = save_checkpoint(tmp_path / "b.pt", JointSynthesisNet(MUG, seed=0), metadata=_meta(kind="joints"))
    payload = torch.load(path, weights_only=True)
    payload["metadata"]["decoder"] = "conv"
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="invalid metadata.*decoder must be one of"):
        load_checkpoint(tmp_path / "bad.pt")


def test_decoder_kinds_agree_with_the_network():
    from coalesce_lite.checkpoint import DECODERS
    from coalesce_lite.nn.joint import DECODERS as NETWORK_DECODERS
    assert DECODERS == NETWORK_DECODERS
