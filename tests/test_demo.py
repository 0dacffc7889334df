"""Tests for the ``coalesce-lite demo`` main job (coalesce_lite.demo.run_demo)."""
import json

import numpy as np
import pytest
import trimesh
from PIL import Image

import data_gen
from coalesce_lite import viz
from coalesce_lite.cli import main
from coalesce_lite.assembly import ASSEMBLY_STAGES
from coalesce_lite.demo import run_demo


@pytest.fixture(scope="module")
def cli_out(tmp_path_factory):
    """One chair and one mug through the command line (about 8 s here)."""
    out = tmp_path_factory.mktemp("demo") / "out"
    rc = main(["demo", "--chairs", "1", "--mugs", "1", "--out", str(out)])
    return rc, out


def test_cli_demo_returns_zero_and_writes_files(cli_out):
    rc, out = cli_out
    assert rc == 0
    names = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert "gallery.png" in names and "index.json" in names and "README.txt" in names
    assert "meshes/chair_000.ply" in names and "meshes/mug_000.ply" in names
    assert not [n for n in names if n.split("/")[-1].startswith(".")]  # no temporary files left
    index = json.loads((out / "index.json").read_text())
    listed = sorted([f for shape in index["shapes"] for files in shape["files"].values() for f in files]
                    + [f for mix in index["assemblies"] for f in mix["files"]])
    assert listed == sorted(n for n in names if n.startswith("meshes/"))
    assert [s["name"] for s in index["shapes"]] == ["chair_000", "mug_000"]
    assert index["tau"] == 0.05
    # one eroded file per present part, named <shape>_<part>_eroded.ply
    for shape in index["shapes"]:
        assert sorted(shape["files"]["erode"]) == sorted(
            f"meshes/{shape['name']}_{p}_eroded.ply" for p in shape["parts"])
    gallery = Image.open(out / "gallery.png")
    assert gallery.size[0] >= 300 and gallery.size[1] >= 4 * 250  # 4 rows: shapes and parts per category


def test_cli_demo_assembles_mixes(cli_out):
    """The main job: a chair and a mug from parts of different held-out objects."""
    _, out = cli_out
    index = json.loads((out / "index.json").read_text())
    assert [a["category"] for a in index["assemblies"]] == ["chair", "mug"]
    for a in index["assemblies"]:
        assert a["files"] == [f"meshes/assembled_{a['category']}.ply", f"meshes/assembled_{a['category']}.glb"]
        mesh = trimesh.load(out / a["files"][0], process=False)
        assert len(mesh.faces) == a["faces"] > 5000
        assert set(a["timings"]) == set(ASSEMBLY_STAGES) | {"total"}
        assert a["timings"]["total"] >= a["timings"]["tto"] > 0
        assert len(set(a["sources"].values())) == len(a["sources"])     # parts of different objects
    mug = index["assemblies"][1]
    assert mug["watertight"] and trimesh.load(out / mug["files"][0], process=True).is_watertight
    picture = Image.open(out / "assembly.png")
    assert picture.size[0] > 1.5 * picture.size[1]                         # two rows of four panels
    assert "Assembled from parts of different" in (out / "README.txt").read_text()


@pytest.mark.parametrize("category", ["chair", "mug"])
def test_labelled_ply_loads_back_watertight_with_colours(cli_out, category):
    _, out = cli_out
    shape = data_gen.generate(category, 0)
    mesh = trimesh.load(out / "meshes" / f"{category}_000.ply", process=False)
    assert isinstance(mesh, trimesh.Trimesh)
    assert len(mesh.faces) == len(shape.mesh.faces)
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.vertices, shape.mesh.vertices, atol=1e-6)  # float32 in the file
    expected = np.round(np.array([viz.part_color(n) for n in shape.part_names]) * 255).astype(np.uint8)
    assert np.array_equal(mesh.visual.face_colors[:, :3], expected[shape.face_labels])
    raw = mesh.metadata["_ply_raw"]["face"]["data"]["label"]
    assert np.array_equal(np.asarray(raw).ravel(), shape.face_labels)


def test_eroded_parts_load_open_and_coloured(cli_out):
    _, out = cli_out
    files = sorted((out / "meshes").glob("*_eroded.ply"))
    assert len(files) >= 4  # chair 0: back, seat, leg; mug 0: body, handle (measured 5)
    for f in files:
        part = f.stem.split("_")[-2]
        mesh = trimesh.load(f, process=False)
        assert len(mesh.faces) > 100 and not mesh.is_watertight  # eroded parts are open
        rgb = np.round(np.asarray(viz.part_color(part)) * 255).astype(np.uint8)
        assert (mesh.visual.face_colors[:, :3] == rgb).all()


def test_run_demo_result_and_summary(tmp_path, capsys):
    result = run_demo(tmp_path / "mugs", n_chairs=0, n_mugs=1, seed=2, mixes={}, progress=False)
    printed = capsys.readouterr().out
    assert "0 chairs, 1 mug" in printed and "took" in printed
    assert [p.name for p in result["meshes"]] == ["mug_000.ply"]
    assert sorted(p.name for p in result["parts"]) == ["mug_000_body_eroded.ply", "mug_000_handle_eroded.ply"]
    assert all(p.is_file() for p in result["meshes"] + result["parts"] + [result["gallery"], result["readme"]])
    assert result["shapes"][0]["seed"] == 2 and result["shapes"][0]["style"] == data_gen.generate("mug", 2).style
    assert set(result["timings"]) >= {"generate", "shape", "erode", "gallery", "total"}
    assert result["timings"]["total"] >= result["timings"]["erode"] > 0
    assert Image.open(result["gallery"]).size[1] >= 2 * 250  # only the two mug rows
    assert "mug_000" in result["readme"].read_text()


def test_run_demo_rejects_bad_arguments(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    with pytest.raises(ValueError, match="a_file.*is a file"):
        run_demo(a_file, n_chairs=1, n_mugs=0)
    with pytest.raises(ValueError, match="not writable"):
        run_demo(a_file / "below", n_chairs=1, n_mugs=0)
    with pytest.raises(ValueError, match="n_chairs"):
        run_demo(tmp_path / "x", n_chairs=-1)
    with pytest.raises(ValueError, match="n_mugs"):
        run_demo(tmp_path / "x", n_mugs=-2)
    with pytest.raises(ValueError, match="n_mugs"):
        run_demo(tmp_path / "x", n_mugs=1.5)
    with pytest.raises(ValueError, match="both 0"):
        run_demo(tmp_path / "x", n_chairs=0, n_mugs=0, mixes={})
    with pytest.raises(ValueError, match="mixes must map"):
        run_demo(tmp_path / "x", mixes={"sofa": {"seat": 4}})
    with pytest.raises(ValueError, match="has no 'arm'"):
        run_demo(tmp_path / "x", n_chairs=0, n_mugs=0, mixes={"chair": {"arm": 19}}, progress=False)
    with pytest.raises(ValueError, match="seed"):
        run_demo(tmp_path / "x", seed=-1)
    assert not (tmp_path / "x").exists()  # arguments are checked before anything is written


def test_cli_demo_bad_out_dir_exit_code(tmp_path, capsys):
    a_file = tmp_path / "taken"
    a_file.write_text("")
    assert main(["demo", "--chairs", "1", "--mugs", "0", "--out", str(a_file)]) == 2
    assert "is a file" in capsys.readouterr().err
