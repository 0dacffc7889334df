"""data_gen.build_dataset / load_dataset, the two CLIs, and coalesce_lite.data."""
import json
import os
from pathlib import Path

import manifold3d as mf
import numpy as np
import pytest
import trimesh

import data_gen
from data_gen import build_dataset, load_dataset
from data_gen.dataset import config_hash, split_of
from data_gen.solid import Part, build_shape


def toy(category, seed):
    """Two overlapping boxes labelled body/handle: milliseconds per shape."""
    w = 1.0 + 0.1 * seed
    body = mf.Manifold.cube([w, 1, 1], center=True)
    handle = mf.Manifold.cube([0.4, 0.4, 0.4], center=True).translate([w / 2 + 0.1, 0, 0])
    return build_shape("mug", ["body", "handle"], {"body": Part([body]), "handle": Part([handle])},
                       seed=seed, style={"body": "straight", "handle": "loop" if seed % 3 else "square"},
                       params={"width": w})


class Counting:
    """A generator that records which seeds it was asked for."""

    def __init__(self):
        self.seeds = []
        self.__qualname__ = "toy"  # same hash for every instance

    def __call__(self, category, seed):
        self.seeds.append(seed)
        return toy(category, seed)


def centroid_extras(shape):
    return {"centroid": shape.mesh.vertices.mean(axis=0).astype(np.float32),
            "labels_per_part": np.bincount(shape.face_labels, minlength=2).astype(np.int32)}


def build(out, count, **kw):
    kw.setdefault("generator", toy)
    kw.setdefault("progress", False)
    return build_dataset("mug", count, out, **kw)


def stamps(folder):
    return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in sorted(folder.glob("shape_*.npz"))}


# ----------------------------------------------------------------------------- format

def test_round_trip_shapes_only(tmp_path):
    ds = build(tmp_path / "ds", 4, seed=7)
    assert len(ds) == 4 and sorted(os.listdir(tmp_path / "ds")) == [
        "manifest.json", "shape_00000.npz", "shape_00001.npz", "shape_00002.npz", "shape_00003.npz"]
    again = load_dataset(tmp_path / "ds")
    assert again.config == ds.config and again.config_hash == ds.config_hash
    assert len(ds.config_hash) == 16 and int(ds.config_hash, 16) >= 0
    for i in range(4):
        ref = toy("mug", 7 + i)
        d = again.load(i)
        assert d["vertices"].dtype == np.float64 and d["vertices"].shape == ref.mesh.vertices.shape
        assert d["faces"].dtype == np.int64 and d["face_labels"].dtype == np.int64
        np.testing.assert_array_equal(d["vertices"], ref.mesh.vertices)
        np.testing.assert_array_equal(d["faces"], ref.mesh.faces)
        np.testing.assert_array_equal(d["face_labels"], ref.face_labels)
        assert d["part_names"] == ["body", "handle"] and d["category"] == "mug"
        assert d["seed"] == 7 + i and d["index"] == i and d["config_hash"] == ds.config_hash
        assert d["style"] == ref.style and d["params"] == ref.params
        mesh, labels, names = again.shape(i)
        assert isinstance(mesh, trimesh.Trimesh) and mesh.is_watertight
        assert len(labels) == len(mesh.faces) and names == ["body", "handle"]
    assert again.styles == [toy("mug", s).style for s in range(7, 11)]
    assert again.seeds == [7, 8, 9, 10]
    assert repr(again) == f"Dataset('mug', 4 shapes, train 3, test 1, hash {ds.config_hash})"


def test_manifest_documents_the_configuration(tmp_path):
    ds = build(tmp_path, 3, extras=centroid_extras, extras_config={"what": "centroid", "v": 1})
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["format"] == "coalesce_lite-dataset" and m["format_version"] == 1 and m["complete"]
    assert m["config"]["category"] == "mug" and m["config"]["count"] == 3 and m["config"]["seed"] == 0
    assert m["config"]["extras_config"] == {"what": "centroid", "v": 1}
    assert "generator_version" in m["config"]
    assert m["config_hash"] == config_hash(m["config"]) == ds.config_hash
    assert [s["file"] for s in m["shapes"]] == ["shape_00000.npz", "shape_00001.npz", "shape_00002.npz"]
    assert m["split"]["train"] == [0, 1, 2] and m["split"]["test"] == []


def test_extras_are_stored(tmp_path):
    ds = build(tmp_path, 3, extras=centroid_extras, extras_config={"what": "centroid"})
    for i in range(3):
        d = ds.load(i)
        ref = toy("mug", i)
        np.testing.assert_array_equal(d["centroid"], ref.mesh.vertices.mean(axis=0).astype(np.float32))
        assert d["centroid"].dtype == np.float32 and d["labels_per_part"].dtype == np.int32
        assert d["labels_per_part"].sum() == len(ref.mesh.faces)


def test_hash_changes_with_what_matters_only():
    base = {"format_version": 1, "category": "mug", "count": 5, "seed": 0, "generator": "g",
            "generator_version": "1", "extras_config": None}
    h = config_hash(base)
    assert config_hash({**base, "count": 500}) == h        # growing keeps the hash
    for key, value in [("seed", 1), ("category", "chair"), ("generator_version", "2"),
                       ("extras_config", {"tau": 0.05})]:
        assert config_hash({**base, key: value}) != h, key
    assert config_hash(dict(reversed(list(base.items())))) == h   # canonical: key order is irrelevant


# ----------------------------------------------------------------------------- split

def test_split_is_80_20_and_deterministic():
    splits = [split_of(s) for s in range(100)]
    assert splits.count("test") == 20 and splits.count("train") == 80
    assert splits == [split_of(s) for s in range(100)]
    # every window of 5 consecutive seeds holds exactly one test shape
    for start in range(96):
        assert [split_of(s) for s in range(start, start + 5)].count("test") == 1


def test_split_is_stable_when_the_dataset_grows(tmp_path):
    small = build(tmp_path, 6)
    assert small.train_indices == [0, 1, 2, 3, 5] and small.test_indices == [4]
    big = build(tmp_path, 11)
    assert big.test_indices == [4, 9] and set(small.test_indices) <= set(big.test_indices)
    assert set(small.train_indices) <= set(big.train_indices)
    assert big.test == [tmp_path / "shape_00004.npz", tmp_path / "shape_00009.npz"]
    assert sorted(big.train + big.test) == big.paths


# ----------------------------------------------------------------------------- resume

def test_resume_keeps_existing_files(tmp_path):
    gen = Counting()
    build(tmp_path, 3, generator=gen)
    before = stamps(tmp_path)
    ds = build(tmp_path, 5, generator=gen)
    after = stamps(tmp_path)
    assert gen.seeds == [0, 1, 2, 3, 4]                   # 0-2 were not generated again
    assert all(after[name] == stamp for name, stamp in before.items())
    assert len(ds) == 5 and ds.config["count"] == 5
    build(tmp_path, 5, generator=gen)                    # nothing left to do
    assert gen.seeds == [0, 1, 2, 3, 4] and stamps(tmp_path) == after


def test_interrupt_leaves_only_complete_files_and_resumes(tmp_path):
    def flaky(shape):
        if shape.seed == 2:
            raise KeyboardInterrupt
        return centroid_extras(shape)

    config = {"what": "centroid"}
    with pytest.raises(KeyboardInterrupt):
        build(tmp_path, 5, extras=flaky, extras_config=config)
    assert sorted(os.listdir(tmp_path)) == ["manifest.json", "shape_00000.npz", "shape_00001.npz"]
    assert json.loads((tmp_path / "manifest.json").read_text())["complete"] is False
    with pytest.raises(ValueError, match="incomplete"):
        load_dataset(tmp_path)
    before = stamps(tmp_path)
    gen = Counting()
    ds = build(tmp_path, 5, extras=centroid_extras, extras_config=config, generator=gen)
    assert gen.seeds == [2, 3, 4] and len(ds) == 5
    assert all(stamps(tmp_path)[n] == s for n, s in before.items())
    assert not list(tmp_path.glob("*.tmp"))
    np.testing.assert_array_equal(ds.load(3)["centroid"], centroid_extras(toy("mug", 3))["centroid"])


def test_a_damaged_or_stale_file_is_rebuilt(tmp_path):
    build(tmp_path, 3)
    (tmp_path / "shape_00001.npz").write_bytes(b"PK\x03\x04 truncated")
    (tmp_path / "shape_00002.npz.tmp").write_bytes(b"left by a killed process")
    gen = Counting()
    ds = build(tmp_path, 3, generator=gen)
    assert gen.seeds == [1] and not list(tmp_path.glob("*.tmp"))
    np.testing.assert_array_equal(ds.load(1)["vertices"], toy("mug", 1).mesh.vertices)


# ----------------------------------------------------------------------------- cache key

def test_other_configuration_is_refused(tmp_path):
    ds = build(tmp_path, 3)
    with pytest.raises(ValueError, match=f"hash {ds.config_hash}") as err:
        build(tmp_path, 3, seed=1)
    assert "overwrite" in str(err.value)
    with pytest.raises(ValueError, match="another configuration"):
        build(tmp_path, 3, extras=centroid_extras, extras_config={"what": "centroid"})
    assert load_dataset(tmp_path).config_hash == ds.config_hash    # untouched
    new = build(tmp_path, 2, seed=1, overwrite=True)
    assert new.config_hash != ds.config_hash and len(new) == 2
    assert sorted(p.name for p in tmp_path.glob("shape_*")) == ["shape_00000.npz", "shape_00001.npz"]
    assert new.load(0)["seed"] == 1


def test_foreign_shape_files_without_manifest_are_refused(tmp_path):
    build(tmp_path, 2, seed=3)
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(ValueError, match="another configuration"):
        build(tmp_path, 2, seed=0)


def test_shrinking_lists_fewer_shapes(tmp_path):
    build(tmp_path, 5)
    ds = build(tmp_path, 2)
    assert len(ds) == 2 and ds.config["count"] == 2 and ds.test == []


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("count", [0, -3, 2.5, True, "3"])
def test_bad_count(tmp_path, count):
    with pytest.raises(ValueError, match="count"):
        build(tmp_path, count)
    assert not list(tmp_path.iterdir())


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown category 'table'"):
        build_dataset("table", 2, tmp_path, generator=toy)
    with pytest.raises(ValueError, match="seed"):
        build(tmp_path, 2, seed=-1)
    with pytest.raises(ValueError, match="extras_config is required"):
        build(tmp_path, 2, extras=centroid_extras)
    with pytest.raises(ValueError, match="JSON"):
        build(tmp_path, 2, extras=centroid_extras, extras_config={"f": centroid_extras})
    assert not list(tmp_path.iterdir())


def test_bad_extras(tmp_path):
    with pytest.raises(ValueError, match="reserved"):
        build(tmp_path / "a", 2, extras=lambda s: {"vertices": np.zeros(3)}, extras_config={})
    with pytest.raises(ValueError, match="object"):
        build(tmp_path / "b", 2, extras=lambda s: {"x": np.array([None])}, extras_config={})
    with pytest.raises(ValueError, match="dict"):
        build(tmp_path / "c", 2, extras=lambda s: [1, 2], extras_config={})
    for sub in "abc":
        assert not list((tmp_path / sub).glob("shape_*")) and not list((tmp_path / sub).glob("*.tmp"))


def test_bad_folders(tmp_path):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    with pytest.raises(ValueError, match="existing file"):
        build(a_file, 2)
    with pytest.raises(ValueError, match="a part of the path is a file"):
        build(a_file / "sub", 2)
    assert a_file.read_text() == "x"
    # Tests run as root, which ignores permission bits: use a folder the kernel refuses
    # to write into (/proc/self) as root, a chmod 555 folder otherwise.
    if os.geteuid() == 0:
        readonly = Path("/proc/self")
    else:
        readonly = tmp_path / "ro"
        readonly.mkdir(mode=0o555)
    with pytest.raises(ValueError, match="not writable"):
        build(readonly, 2)


def test_load_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_dataset(tmp_path / "missing")
    with pytest.raises(ValueError, match="no manifest.json"):
        load_dataset(tmp_path)
    ds = build(tmp_path, 3)
    with pytest.raises(IndexError, match="out of range"):
        ds.load(3)
    assert ds.load(-1)["index"] == 2
    (tmp_path / "shape_00001.npz").unlink()
    with pytest.raises(ValueError, match="lacks 1 shape files"):
        load_dataset(tmp_path)


# ----------------------------------------------------------------------------- real generator, CLIs

def test_data_gen_cli_with_the_real_generator(tmp_path, capsys):
    from data_gen.__main__ import main
    assert main(["build", "--category", "chair", "--count", "2", "--out", str(tmp_path / "c"),
                 "--seed", "4", "--quiet"]) == 0
    assert "2 chair shapes" in capsys.readouterr().out
    ds = load_dataset(tmp_path / "c")
    assert ds.config["generator"] == "data_gen.generate" and ds.test_indices == [0]
    d = ds.load(1)
    ref = data_gen.generate("chair", 5)
    np.testing.assert_array_equal(d["vertices"], ref.mesh.vertices)
    np.testing.assert_array_equal(d["face_labels"], ref.face_labels)
    assert d["style"] == ref.style and d["part_names"] == list(data_gen.PART_NAMES["chair"])
    assert ds.shape(1)[0].is_watertight
    assert main(["build", "--category", "chair", "--count", "2", "--out", str(tmp_path / "c"),
                 "--seed", "5", "--quiet"]) == 2
    assert "another configuration" in capsys.readouterr().err


def test_coalesce_lite_data_build_cli(tmp_path, capsys):
    from coalesce_lite.cli import main
    out = tmp_path / "mugs"
    assert main(["data", "build", "--category", "mug", "--count", "2", "--out", str(out),
                 "--samples", "512", "--resolution", "32"]) == 0
    ds = load_dataset(out)
    extras = ds.config["extras_config"]
    assert extras["tau"] == 0.05 and extras["n_samples"] == 512 and extras["resolution"] == 32
    d = ds.load(0)
    assert d["part_points"].shape == (2, 2048, 3) and d["part_points"].dtype == np.float32
    assert d["part_normals"].shape == (2, 2048, 3) and d["joint_distance"].shape == (2, 2048)
    assert d["present"].dtype == bool and d["present"].all()
    assert d["sample_points"].shape == (512, 3) and d["sample_occupancy"].shape == (512,)
    assert set(np.unique(d["sample_occupancy"])) <= {0, 1} and set(np.unique(d["sample_group"])) <= {0, 1, 2}
    assert d["match_points"].shape == (1024, 3) and d["match_normals"].shape == (1024, 3)
    # the same build elsewhere gives the same bytes (everything is seeded by the shape seed)
    from coalesce_lite.data import build_training_dataset
    twin = build_training_dataset("mug", 1, tmp_path / "twin", n_samples=512, resolution=32,
                                  progress=False)
    assert twin.config_hash == ds.config_hash
    t = twin.load(0)
    assert sorted(t) == sorted(d)
    for key in d:
        np.testing.assert_array_equal(t[key], d[key], err_msg=key)
    # other settings into the same folder: refused with exit code 2 and the hash shown
    assert main(["data", "build", "--category", "mug", "--count", "2", "--out", str(out),
                 "--samples", "256", "--resolution", "32"]) == 2
    assert ds.config_hash in capsys.readouterr().err
    # shapes-only from both CLIs share one hash
    from data_gen.__main__ import main as dg_main
    assert main(["data", "build", "--category", "mug", "--count", "1", "--out", str(tmp_path / "s"),
                 "--shapes-only"]) == 0
    assert dg_main(["build", "--category", "mug", "--count", "1", "--out", str(tmp_path / "s"),
                    "--quiet"]) == 0
    assert "part_points" not in load_dataset(tmp_path / "s").load(0)


def test_training_dataset_bad_settings(tmp_path):
    from coalesce_lite.data import build_training_dataset
    with pytest.raises(ValueError, match="tau"):
        build_training_dataset("mug", 1, tmp_path, tau=0.7, progress=False)
    with pytest.raises(ValueError, match="n_samples"):
        build_training_dataset("mug", 1, tmp_path, n_samples=0, progress=False)
    with pytest.raises(ValueError, match="resolution"):
        build_training_dataset("mug", 1, tmp_path, resolution=2.5, progress=False)
    with pytest.raises(ValueError, match="unknown category"):
        build_training_dataset("table", 1, tmp_path, progress=False)
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- design families

def toy_family(category, seed, family="classic"):
    """toy() whose style says which family was asked for."""
    shape = toy(category, seed)
    shape.style = {**shape.style, "asked": family}
    shape.family = family
    return shape


toy_family.__qualname__ = "toy"


def test_default_families_keep_config_manifest_and_hash(tmp_path):
    plain = build(tmp_path / "a", 6, seed=2)
    explicit = build(tmp_path / "b", 6, seed=2, families=("classic",))
    assert explicit.config == plain.config and explicit.config_hash == plain.config_hash
    assert "families" not in plain.config
    # the hash of the default configuration is what it was before families existed
    config = {"format_version": 1, "category": "mug", "count": 6, "seed": 2,
              "generator": f"{__name__}.toy", "generator_version": "custom", "extras_config": None}
    assert plain.config == config and plain.config_hash == config_hash(config)
    m = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert all(sorted(s) == ["file", "seed", "split", "style"] for s in m["shapes"])
    assert plain.families == ["classic"] * 6 and plain.family_options == ("classic",)
    assert plain.load(0)["family"] == "classic"
    # a list is the same configuration as a tuple
    assert build(tmp_path / "b", 6, seed=2, families=["classic"]).config_hash == plain.config_hash


def test_families_are_drawn_from_the_seed(tmp_path):
    from data_gen.dataset import family_of
    fams = ("classic", "rimmed", "bowl")
    ds = build(tmp_path, 30, seed=5, families=fams, generator=toy_family)
    assert ds.config["families"] == list(fams) and ds.family_options == fams
    assert ds.families == [family_of(5 + i, fams) for i in range(30)]
    assert set(ds.families) == set(fams)
    for i in (0, 7, 29):
        d = ds.load(i)
        assert d["family"] == ds.families[i] and d["style"]["asked"] == ds.families[i]
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert [s["family"] for s in m["shapes"]] == ds.families
    # the split is the one of the plain dataset (by seed)
    plain = build(tmp_path / "plain", 30, seed=5)
    assert ds.test_indices == plain.test_indices and ds.train_indices == plain.train_indices
    assert ds.config_hash != plain.config_hash
    # a shape's family depends on its seed only: a grown dataset keeps them
    grown = build(tmp_path, 40, seed=5, families=fams, generator=toy_family)
    assert grown.families[:30] == ds.families
    assert [family_of(s, ("bowl",)) for s in range(5)] == ["bowl"] * 5


def test_other_families_are_refused(tmp_path):
    ds = build(tmp_path, 3, families=("classic", "bowl"), generator=toy_family)
    for other in [("classic",), ("bowl", "classic"), ("classic", "bowl", "rimmed")]:
        with pytest.raises(ValueError, match="another configuration"):
            build(tmp_path, 3, families=other, generator=toy_family)
    assert load_dataset(tmp_path).config_hash == ds.config_hash
    new = build(tmp_path, 3, families=("bowl",), generator=toy_family, overwrite=True)
    assert new.families == ["bowl"] * 3 and new.config_hash != ds.config_hash


@pytest.mark.parametrize("families,match", [(("stool",), "unknown mug family 'stool'"), ((), "at least one"),
                                            ("classic", "tuple"), (("bowl", "bowl"), "twice"),
                                            ((None,), "unknown mug family")])
def test_bad_families(tmp_path, families, match):
    with pytest.raises(ValueError, match=match):
        build(tmp_path, 2, families=families, generator=toy_family)
    assert not list(tmp_path.iterdir())


def test_files_without_family_load_as_classic(tmp_path):
    ds = build(tmp_path, 1)
    with np.load(ds.paths[0]) as f:
        arrays = {k: f[k] for k in f.files if k != "family"}  # as written before families existed
    np.savez(ds.paths[0], **arrays)
    assert load_dataset(tmp_path).load(0)["family"] == "classic"
    gen = Counting()
    build(tmp_path, 1, generator=gen)
    assert gen.seeds == []  # the older file is still valid: not rebuilt
    with pytest.raises(ValueError, match="reserved"):
        build(tmp_path / "x", 1, extras=lambda s: {"family": np.zeros(1)}, extras_config={})


def test_data_gen_cli_with_families(tmp_path, capsys):
    from data_gen.__main__ import main
    out = tmp_path / "c"
    assert main(["build", "--category", "chair", "--count", "3", "--out", str(out), "--seed", "10",
                 "--families", "stool,cantilever", "--quiet"]) == 0
    assert "stool,cantilever" in capsys.readouterr().out
    ds = load_dataset(out)
    assert ds.config["families"] == ["stool", "cantilever"] and set(ds.families) <= {"stool", "cantilever"}
    for i in range(3):
        d = ds.load(i)
        ref = data_gen.generate("chair", 10 + i, family=ds.families[i])
        assert d["family"] == ds.families[i]
        np.testing.assert_array_equal(d["vertices"], ref.mesh.vertices)
        np.testing.assert_array_equal(d["face_labels"], ref.face_labels)
        assert d["style"] == ref.style and d["params"] == ref.params
    assert main(["build", "--category", "chair", "--count", "3", "--out", str(out), "--seed", "10",
                 "--quiet"]) == 2
    assert "another configuration" in capsys.readouterr().err
    assert main(["build", "--category", "chair", "--count", "1", "--out", str(tmp_path / "d"),
                 "--families", "classic,teapot", "--quiet"]) == 2
    assert "teapot" in capsys.readouterr().err
    # the real generator's default configuration and hash are those of datasets built before families
    assert main(["build", "--category", "chair", "--count", "2", "--out", str(tmp_path / "e"), "--seed", "4",
                 "--quiet"]) == 0
    plain = load_dataset(tmp_path / "e")
    assert plain.config == {"format_version": 1, "category": "chair", "count": 2, "seed": 4,
                            "generator": "data_gen.generate", "generator_version": "0.1.0",
                            "extras_config": None}
    assert plain.config_hash == "254f990631154275" and plain.families == ["classic", "classic"]


def test_training_dataset_mixes_families_and_refuses_unknown_ones(tmp_path):
    """coalesce-lite data build --families: each shape's family follows from its seed, the arrays are there."""
    from coalesce_lite.cli import main
    from data_gen.dataset import family_of

    families = ("classic", "bowl", "top_handle")
    assert main(["data", "build", "--category", "mug", "--count", "5", "--out", str(tmp_path / "mix"),
                 "--samples", "256", "--resolution", "32", "--families", ",".join(families)]) == 0
    ds = load_dataset(tmp_path / "mix")
    assert ds.families == [family_of(s, families) for s in range(5)]
    assert len(set(ds.families)) > 1
    item = ds.load(0)
    assert item["sample_points"].shape == (256, 3) and item["part_points"].shape == (2, 2048, 3)
    assert main(["data", "build", "--category", "mug", "--count", "2", "--out", str(tmp_path / "bad"),
                 "--samples", "256", "--resolution", "32", "--families", "classic,teapot"]) == 2
    assert not (tmp_path / "bad" / "shape_00000.npz").exists()


# ----------------------------------------------------------------------------- balance="joints"

def test_default_balance_keeps_extras_config_and_hash():
    from coalesce_lite import erosion, sampling
    from coalesce_lite.data import _version, training_extras
    _, plain = training_extras(0.05, 512, 32)
    _, named = training_extras(0.05, 512, 32, balance="none")
    # exactly the keys (and so the hash) of the datasets built before balance= existed
    before = {"tau": 0.05, "n_samples": 512, "resolution": 32, "n_points": 2048, "n_local": 512,
              "n_surface": 16384, "erosion_version": _version(erosion),
              "sampling_version": _version(sampling)}
    assert plain == named == before
    assert config_hash({"extras_config": plain}) == config_hash({"extras_config": before})
    _, joints = training_extras(0.05, 512, 32, balance="joints")
    assert joints == {**before, "balance": "joints"}
    with pytest.raises(ValueError, match=r"balance must be one of \['none', 'joints'\]"):
        training_extras(0.05, 512, 32, balance="legs")


def test_balanced_training_dataset_and_joint_data(tmp_path):
    from coalesce_lite.data import build_training_dataset
    from coalesce_lite.training_data import JointData
    with pytest.raises(ValueError, match="balance must be one of"):
        build_training_dataset("mug", 1, tmp_path / "bad", balance="yes", progress=False)
    assert not (tmp_path / "bad").exists()
    ds = build_training_dataset("mug", 1, tmp_path / "j", n_samples=512, resolution=32,
                                progress=False, balance="joints")
    assert ds.config["extras_config"]["balance"] == "joints"
    plain = build_training_dataset("mug", 1, tmp_path / "p", n_samples=512, resolution=32,
                                   progress=False)
    assert plain.config_hash != ds.config_hash and "balance" not in plain.config["extras_config"]
    d, p = ds.load(0), plain.load(0)
    assert "sample_joint" not in p and "match_joint" not in p and "joint_pairs" not in p
    assert d["sample_joint"].dtype == np.int16 and d["sample_joint"].shape == (512,)
    assert d["match_joint"].dtype == np.int16 and d["match_joint"].shape == (1024,)
    assert d["joint_pairs"].shape[1] == 2 and d["joint_pairs"].dtype == np.int64
    assert np.array_equal(d["sample_joint"] < 0, d["sample_group"] > 0)
    J = len(d["joint_pairs"])
    assert d["sample_joint"].max() == J - 1 and d["match_joint"].max() == J - 1
    # JointData exposes the joints when stored, with the same query subset
    full = JointData(ds)[0]
    assert full["sample_joint"].dtype == torch_long() and full["match_joint"].shape == (1024,)
    np.testing.assert_array_equal(full["sample_joint"].numpy(), d["sample_joint"])
    sub = JointData(ds, n_queries=100)
    item = sub[0]
    rows = {tuple(r): j for r, j in zip(d["sample_points"].tolist(), d["sample_joint"].tolist())}
    assert [rows[tuple(r)] for r in item["sample_points"].tolist()] == item["sample_joint"].tolist()
    assert sub.has_joints and not JointData(plain).has_joints
    assert "sample_joint" not in JointData(plain)[0]        # datasets without it still load


def torch_long():
    import torch
    return torch.int64
