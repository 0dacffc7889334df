"""``coalesce-lite assemble``: part files in, one mesh (and a picture) out; nothing written on failure."""
import re

import numpy as np
import pytest
import trimesh
from PIL import Image

import data_gen
from coalesce_lite import erode
from coalesce_lite.cli import main
from coalesce_lite.meshio import save_mesh

FAST = ["--tto-rounds", "2", "--resolution", "64"]


@pytest.fixture(scope="module")
def part_files(tmp_path_factory):
    """The body of held-out mug 4 as OBJ, the handle of held-out mug 9 as STL."""
    folder = tmp_path_factory.mktemp("parts")
    body = erode(*(lambda s: (s.mesh, s.face_labels, s.part_names))(data_gen.generate("mug", 4)))["body"]
    handle = erode(*(lambda s: (s.mesh, s.face_labels, s.part_names))(data_gen.generate("mug", 9)))["handle"]
    return {"body": save_mesh(body, folder / "body.obj"), "handle": save_mesh(handle, folder / "handle.stl")}


def test_assemble_writes_mesh_and_picture(tmp_path, part_files, capsys):
    out, png = tmp_path / "mug.glb", tmp_path / "mug.png"
    rc = main(["assemble", f"body={part_files['body']}", f"handle={part_files['handle']}",
               "--category", "mug", "-o", str(out), "--png", str(png)] + FAST)
    printed = capsys.readouterr().out
    assert rc == 0
    mesh = trimesh.load(out, force="mesh")
    assert len(mesh.faces) > 1000
    assert "assembled 2 part(s) of a mug" in printed and "tto" in printed and "total" in printed
    image = np.asarray(Image.open(png).convert("RGB"))
    assert image.shape[1] > 3 * image.shape[0]                         # four panels in a row
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mug.glb", "mug.png"]


@pytest.mark.parametrize("args, message", [
    (["seat=PART"], "unknown part name.*'seat'.*body"),
    (["body"], "NAME=FILE"),
    (["body=PART", "body=PART"], "given twice"),
    (["body=missing.obj"], "part 'body': no such file"),
    (["body=notes.txt"], "unknown mesh format '.txt'"),
])
def test_bad_parts_exit_2_and_write_nothing(tmp_path, part_files, capsys, args, message):
    (tmp_path / "notes.txt").write_text("not a mesh")
    args = [a.replace("PART", str(part_files["body"])).replace("=missing", f"={tmp_path}/missing")
            .replace("=notes", f"={tmp_path}/notes") for a in args]
    out = tmp_path / "out.ply"
    rc = main(["assemble"] + args + ["--category", "mug", "-o", str(out)] + FAST)
    err = capsys.readouterr().err
    assert rc == 2 and "coalesce-lite: error:" in err
    assert re.search(message, err), err
    assert not out.exists()


def test_bad_outputs_exit_2_before_any_work(tmp_path, part_files, capsys):
    for extra in (["-o", str(tmp_path / "out.dae")], ["-o", str(tmp_path / "out.ply"), "--png", "x.jpg"]):
        rc = main(["assemble", f"body={part_files['body']}", "--category", "mug"] + extra + FAST)
        err = capsys.readouterr().err
        assert rc == 2 and ("unknown output format" in err or "output format follows" in err
                            or "--png must name a .png" in err), err
    assert list(tmp_path.iterdir()) == []


def test_failed_assembly_writes_nothing(tmp_path, part_files, capsys):
    """--no-align with parts far outside the normalised frame is refused by assemble(): no output."""
    far = trimesh.load(part_files["handle"], force="mesh")
    far.apply_translation([50.0, 0, 0])
    far_file = save_mesh(far, tmp_path / "far.ply")
    out = tmp_path / "out.obj"
    rc = main(["assemble", f"body={part_files['body']}", f"handle={far_file}", "--category", "mug",
               "--no-align", "-o", str(out), "--png", str(tmp_path / "out.png")] + FAST)
    err = capsys.readouterr().err
    assert rc == 2 and "outside the normalised frame" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["far.ply"]
