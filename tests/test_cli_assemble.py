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


def test_distinct_samples_flag_reaches_assemble(tmp_path, part_files, monkeypatch):
    import coalesce_lite.assembly
    seen = []
    real = coalesce_lite.assembly.assemble

    def spy(*args, **kwargs):
        seen.append(kwargs["training_density"])
        return real(*args, **kwargs)

    monkeypatch.setattr(coalesce_lite.assembly, "assemble", spy)
    for flag in ([], ["--distinct-samples"]):
        rc = main(["assemble", f"body={part_files['body']}", f"handle={part_files['handle']}",
                   "--category", "mug", "-o", str(tmp_path / "mug.ply")] + FAST + flag)
        assert rc == 0
    assert seen == [True, False]


def _assert_refused(tmp_path, capsys, args, message):
    """``coalesce-lite assemble ARGS`` exits 2 with ``message`` on stderr and writes no output."""
    out = tmp_path / "out.ply"
    rc = main(["assemble"] + args + ["--category", "mug", "-o", str(out)] + FAST)
    err = capsys.readouterr().err
    assert rc == 2 and "coalesce-lite: error:" in err
    assert re.search(message, err), err
    assert not out.exists()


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
    _assert_refused(tmp_path, capsys, args, message)


def test_bad_outputs_exit_2_before_any_work(tmp_path, part_files, capsys):
    for extra in (["-o", str(tmp_path / "out.dae")], ["-o", str(tmp_path / "out.ply"), "--png", "x.jpg"]):
        rc = main(["assemble", f"body={part_files['body']}", "--category", "mug"] + extra + FAST)
        err = capsys.readouterr().err
        assert rc == 2 and ("unknown output format" in err or "output format follows" in err
                            or "--png must name a .png" in err), err
    assert list(tmp_path.iterdir()) == []
    rc = main(["assemble", f"body={part_files['body']}", "--category", "mug", "-o", str(tmp_path / "o.ply"),
               "--align-samples", "0"] + FAST)
    assert rc == 2 and "align_samples" in capsys.readouterr().err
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


# --------------------------------------------------------------------------- labelled shapes: FILE#LABEL

def _write_grouped_obj(path, shape):
    """The whole shape as an OBJ with one group per part (a 'g' line wherever the part changes)."""
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in shape.mesh.vertices.tolist()]
    previous = None
    for (a, b, c), label in zip(shape.mesh.faces.tolist(), shape.face_labels.tolist()):
        if label != previous:
            lines.append(f"g {shape.part_names[label]}")
            previous = label
        lines.append(f"f {a + 1} {b + 1} {c + 1}")
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_labelled_ply(path, shape):
    """The whole shape as an ASCII PLY with a per-face 'label' property (the category's numbering)."""
    header = (f"ply\nformat ascii 1.0\nelement vertex {len(shape.mesh.vertices)}\n"
              "property double x\nproperty double y\nproperty double z\n"
              f"element face {len(shape.mesh.faces)}\nproperty list uchar int vertex_indices\n"
              "property int label\nend_header\n")
    body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in shape.mesh.vertices.tolist())
    body += "".join(f"3 {a} {b} {c} {k}\n" for (a, b, c), k in zip(shape.mesh.faces.tolist(),
                                                                   shape.face_labels.tolist()))
    path.write_text(header + body)
    return path


@pytest.fixture(scope="module")
def labelled_files(tmp_path_factory):
    """Mug 4 as a grouped OBJ, mug 9 as a labelled PLY, and their parts eroded as the method does."""
    folder = tmp_path_factory.mktemp("labelled")
    mug4, mug9 = data_gen.generate("mug", 4), data_gen.generate("mug", 9)
    return {"obj": _write_grouped_obj(folder / "mug4.obj", mug4),
            "ply": _write_labelled_ply(folder / "mug9.ply", mug9),
            "eroded4": erode(mug4.mesh, mug4.face_labels, mug4.part_names),
            "eroded9": erode(mug9.mesh, mug9.face_labels, mug9.part_names)}


class _Captured(Exception):
    pass


@pytest.fixture
def captured_parts(monkeypatch):
    """Replace assemble() by a recorder: which parts would the command assemble?"""
    import coalesce_lite.assembly

    seen = {}

    def fake_assemble(parts, category, **kwargs):
        seen.update(parts=parts, category=category)
        raise _Captured

    monkeypatch.setattr(coalesce_lite.assembly, "assemble", fake_assemble)
    return seen


def _same(a, b):
    return len(a.faces) == len(b.faces) and np.allclose(np.sort(a.vertices, axis=0),
                                                        np.sort(b.vertices, axis=0))


def test_label_parts_come_eroded_and_whole_parts_as_given(tmp_path, labelled_files, part_files,
                                                          captured_parts):
    with pytest.raises(_Captured):
        main(["assemble", f"body={labelled_files['obj']}#body", f"handle={labelled_files['ply']}#handle",
              "--category", "mug", "-o", str(tmp_path / "out.obj")] + FAST)
    parts = captured_parts["parts"]
    assert sorted(parts) == ["body", "handle"] and captured_parts["category"] == "mug"
    assert _same(parts["body"], labelled_files["eroded4"]["body"])
    assert _same(parts["handle"], labelled_files["eroded9"]["handle"])
    # --from takes every part; a PART=FILE next to it replaces that part, used as it is (not eroded again)
    with pytest.raises(_Captured):
        main(["assemble", "--from", str(labelled_files["ply"]), f"body={part_files['body']}",
              "--category", "mug", "-o", str(tmp_path / "out.obj")] + FAST)
    parts = captured_parts["parts"]
    assert sorted(parts) == ["body", "handle"]
    assert _same(parts["handle"], labelled_files["eroded9"]["handle"])
    assert _same(parts["body"], trimesh.load(part_files["body"], force="mesh"))
    assert list(tmp_path.iterdir()) == []


def test_assemble_from_labelled_files(tmp_path, labelled_files, capsys):
    out = tmp_path / "mix.ply"
    rc = main(["assemble", f"body={labelled_files['obj']}#body", f"handle={labelled_files['ply']}#handle",
               "--category", "mug", "-o", str(out), "--tto-rounds", "0", "--resolution", "32"])
    printed = capsys.readouterr()
    assert rc == 0, printed.err
    assert "assembled 2 part(s) of a mug" in printed.out
    assert len(trimesh.load(out, force="mesh").faces) > 1000
    assert [p.name for p in tmp_path.iterdir()] == ["mix.ply"]


@pytest.mark.parametrize("args, message", [
    (["body=OBJ#"], r"NAME=FILE#LABEL needs a file before the '#' and a part label after it"),
    (["body=OBJ#bodies"], r"unknown part label 'bodies' for a mug: its parts are \['body', 'handle'\]"),
    (["body=NOGROUPS#body"], r"'nogroups.obj' has no groups"),
    (["body=CHAIR#body"], r"'chair\.obj': unknown part name\(s\) \[.*'seat'.*\].*the parts are "
                          r"\['body', 'handle'\]"),
    (["body=missing.obj#body"], r"no such file"),
    (["--from", "NOGROUPS"], r"'nogroups.obj' has no groups"),
    ([], r"no parts: give them as PART=FILE or PART=FILE#LABEL, or .* --from FILE"),
])
def test_bad_labelled_parts_exit_2_and_write_nothing(tmp_path, labelled_files, capsys, args, message):
    (tmp_path / "nogroups.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    _write_grouped_obj(tmp_path / "chair.obj", data_gen.generate("chair", 1))
    args = [a.replace("OBJ", str(labelled_files["obj"])).replace("NOGROUPS", str(tmp_path / "nogroups.obj"))
            .replace("CHAIR", str(tmp_path / "chair.obj")).replace("=missing", f"={tmp_path}/missing")
            for a in args]
    _assert_refused(tmp_path, capsys, args, message)
