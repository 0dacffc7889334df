"""Reading and writing meshes (coalesce_lite.meshio): round trips, soups merged, clear errors."""
import numpy as np
import pytest
import trimesh

import data_gen
from coalesce_lite import boundary_loops, erode
from coalesce_lite.meshio import WRITE_FORMATS, load_mesh, save_mesh


@pytest.fixture(scope="module")
def handle():
    mug = data_gen.generate("mug", 4)
    return erode(mug.mesh, mug.face_labels, mug.part_names)["handle"]


@pytest.mark.parametrize("ext", WRITE_FORMATS)
def test_round_trip_keeps_an_open_part(tmp_path, handle, ext):
    path = save_mesh(handle, tmp_path / f"handle.{ext}")
    back = load_mesh(path)
    assert len(back.faces) == len(handle.faces)
    assert len(back.vertices) == len(handle.vertices)          # STL's soup is merged again
    assert len(boundary_loops(back)) == len(boundary_loops(handle)) >= 1
    assert np.abs(np.sort(back.vertices, axis=0) - np.sort(handle.vertices, axis=0)).max() < 1e-5
    assert [p.name for p in tmp_path.iterdir()] == [f"handle.{ext}"]    # no temporary file left


def test_save_creates_the_folder(tmp_path):
    path = save_mesh(trimesh.creation.box(), tmp_path / "new" / "box.ply")
    assert path.is_file() and load_mesh(path).is_watertight


def test_load_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="part 'seat': no such file"):
        load_mesh(tmp_path / "missing.obj", "part 'seat'")
    with pytest.raises(ValueError, match="is a folder"):
        load_mesh(tmp_path)
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(ValueError, match=r"unknown mesh format '\.txt'.*readable formats: .*obj"):
        load_mesh(tmp_path / "notes.txt")
    (tmp_path / "noext").write_text("hello")
    with pytest.raises(ValueError, match="no extension"):
        load_mesh(tmp_path / "noext")
    (tmp_path / "broken.ply").write_bytes(b"ply\nformat nonsense\n\x00\x01")
    with pytest.raises(ValueError, match="could not read 'broken.ply' as PLY|holds no triangles"):
        load_mesh(tmp_path / "broken.ply")
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(ValueError, match="holds no triangles"):
        load_mesh(tmp_path / "points.obj")
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match="NaN or infinite|holds no triangles"):
        load_mesh(tmp_path / "nan.obj")


def test_save_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match=r"unknown output format '\.dae'.*\.glb"):
        save_mesh(trimesh.creation.box(), tmp_path / "box.dae")
    with pytest.raises(ValueError, match="no faces"):
        save_mesh(trimesh.Trimesh(), tmp_path / "empty.ply")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- labelled shapes

from coalesce_lite.meshio import (PLY_LABEL_PROPERTIES, LabeledMesh, MeshFileError,  # noqa: E402
                                  load_labeled_mesh, load_parts)


@pytest.fixture(scope="module")
def chair():
    return data_gen.generate("chair", 4)


def _face_names(labeled):
    """The part name of every face, in face order."""
    return np.asarray(labeled.part_names)[labeled.face_labels]


def _expected_counts(shape):
    return {n: int(c) for n, c in zip(shape.part_names, np.bincount(shape.face_labels,
                                                                     minlength=len(shape.part_names)))}


def _write_obj(path, mesh, labels, names, key="g", style="plain"):
    """Faces in the mesh's order, a ``g``/``o`` line wherever the part changes (groups repeat)."""
    n = len(mesh.vertices)
    lines = ["# written by the test", "mtllib none.mtl"]
    lines += [f"v {x!r} {y!r} {z!r}" for x, y, z in mesh.vertices.tolist()]
    lines += ["vt 0 0", "vn 0 0 1", "s off"]
    previous = None
    for (a, b, c), label in zip(mesh.faces.tolist(), labels.tolist()):
        if label != previous:
            lines.append(f"{key} {names[label]}")
            previous = label
        if style == "slashes":
            lines.append(f"f {a + 1}/1/1 {b + 1}//1 {c + 1}/1")
        elif style == "negative":
            lines.append(f"f {a - n} {b - n} {c - n}")
        else:
            lines.append(f"f {a + 1} {b + 1} {c + 1}")
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_ply(path, vertices, polygons, values, encoding="ascii", prop="label", kind="int"):
    """A PLY with double vertices, list faces and one integer face property."""
    codes = {"uchar": "u1", "short": "i2", "int": "i4", "int64": "i8", "float": "f4"}
    fmt = {"ascii": "ascii", "little": "binary_little_endian", "big": "binary_big_endian"}[encoding]
    header = (f"ply\nformat {fmt} 1.0\ncomment labelled by part\nelement vertex {len(vertices)}\n"
              "property double x\nproperty double y\nproperty double z\n"
              f"element face {len(polygons)}\nproperty list uchar int vertex_indices\n"
              f"property {kind} {prop}\nend_header\n").encode()
    if encoding == "ascii":
        body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(vertices).tolist())
        body += "".join(f"{len(p)} {' '.join(map(str, p))} {v}\n" for p, v in zip(polygons, values))
        path.write_bytes(header + body.encode())
        return path
    e = "<" if encoding == "little" else ">"
    data = np.asarray(vertices, dtype=e + "f8").tobytes()
    for p, v in zip(polygons, values):
        data += np.uint8(len(p)).tobytes() + np.asarray(p, dtype=e + "i4").tobytes()
        data += np.asarray([v], dtype=e + codes[kind]).tobytes()
    path.write_bytes(header + data)
    return path


def _write_label_file(path, labels, names, one_based=True):
    lines = []
    for k, name in enumerate(names):
        faces = np.flatnonzero(np.asarray(labels) == k) + (1 if one_based else 0)
        if len(faces):
            lines += [name, " ".join(map(str, faces.tolist()))]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("key, style", [("g", "plain"), ("o", "slashes"), ("g", "negative")])
def test_obj_groups_round_trip(tmp_path, chair, key, style):
    path = _write_obj(tmp_path / "chair.obj", chair.mesh, chair.face_labels, chair.part_names, key, style)
    back = load_labeled_mesh(path)
    assert isinstance(back, LabeledMesh) and back.face_labels.dtype == np.int64
    assert np.array_equal(back.mesh.faces, chair.mesh.faces)
    assert np.array_equal(back.mesh.vertices, chair.mesh.vertices)
    assert np.array_equal(_face_names(back), np.asarray(chair.part_names)[chair.face_labels])
    assert back.face_counts() == {n: c for n, c in _expected_counts(chair).items() if c}
    fixed = load_labeled_mesh(path, part_names=chair.part_names)
    assert fixed.part_names == list(chair.part_names)
    assert np.array_equal(fixed.face_labels, chair.face_labels)


def test_obj_polygons_are_fanned_and_collapsed_faces_dropped(tmp_path):
    """A cube of quads: seat on top, the rest legs; a duplicate vertex merges, its sliver goes."""
    path = tmp_path / "cube.obj"
    path.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
        "v 1 0 0   # a copy of vertex 2\n"
        "g arm\n"                                   # a group without faces: no part
        "g seat\nf 5 6 7 8\n"
        "g leg\nf 1 4 3 2\nf 1 2 6 5\nf 2 3 \\\n 7 6\n"  # a continued line
        "f 3/1 4/1 8/1 7/1\nf -9 -5 -2 -6\n"            # 1 5 8 4, relative
        "g back\nf 2 9 6\n")                        # collapses once 9 merges into 2
    back = load_labeled_mesh(path)
    assert back.part_names == ["seat", "leg", "back"]
    assert back.face_counts() == {"seat": 2, "leg": 10, "back": 0}
    assert len(back.mesh.faces) == len(back.face_labels) == 12
    assert len(back.mesh.vertices) == 8 and back.mesh.is_watertight
    assert abs(back.mesh.volume - 1.0) < 1e-12
    top = back.mesh.triangles_center[:, 2] == 1.0
    assert np.array_equal(top, back.face_labels == 0)


@pytest.mark.parametrize("encoding, prop, kind", [
    ("ascii", "label", "int"), ("little", "part", "uchar"), ("big", "Segment", "short"),
    ("little", "face_label", "int64"), ("ascii", "seg", "float")])
def test_ply_label_property_round_trip(tmp_path, chair, encoding, prop, kind):
    path = _write_ply(tmp_path / "chair.ply", chair.mesh.vertices, chair.mesh.faces.tolist(),
                      chair.face_labels.tolist(), encoding, prop, kind)
    named = load_labeled_mesh(path, part_names=chair.part_names)
    assert np.array_equal(named.mesh.faces, chair.mesh.faces)
    assert np.array_equal(named.mesh.vertices, chair.mesh.vertices)
    assert np.array_equal(named.face_labels, chair.face_labels)
    assert named.face_counts() == _expected_counts(chair)
    numbers = load_labeled_mesh(path)                      # no names: the numbers
    assert numbers.part_names == ["0", "1", "2", "3"]
    assert np.array_equal(numbers.face_labels, chair.face_labels)
    renamed = load_labeled_mesh(path, part_names={0: "back", 1: "seat", 2: "leg", 3: "leg"})
    assert renamed.part_names == ["back", "seat", "leg"]
    assert renamed.face_counts()["leg"] == _expected_counts(chair)["leg"] + _expected_counts(chair)["arm"]


@pytest.mark.parametrize("encoding", ["ascii", "little", "big"])
def test_ply_mixed_polygons(tmp_path, encoding):
    """A pyramid: a square base (body) and four triangles (handle); polygons of two sizes."""
    vertices = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 1]]
    polygons = [[0, 3, 2, 1], [0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]]
    path = _write_ply(tmp_path / "pyramid.ply", vertices, polygons, [0, 1, 1, 1, 1], encoding)
    back = load_labeled_mesh(path, part_names=["body", "handle"])
    assert back.face_counts() == {"body": 2, "handle": 4}
    assert back.mesh.is_watertight and abs(back.mesh.volume - 1 / 3) < 1e-12
    assert np.array_equal(back.face_labels, [0, 0, 1, 1, 1, 1])


def test_trimesh_face_attributes_ply(tmp_path, chair):
    """What trimesh itself writes (float32 vertices, an int64 'segment' property) reads back."""
    mesh = chair.mesh.copy()
    mesh.face_attributes["segment"] = chair.face_labels
    path = tmp_path / "chair.ply"
    path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary", include_attributes=True))
    back = load_labeled_mesh(path, part_names=chair.part_names)
    assert np.array_equal(back.face_labels, chair.face_labels)
    assert back.face_counts() == _expected_counts(chair)
    assert len(back.mesh.vertices) == len(chair.mesh.vertices)


def test_folder_of_part_files(tmp_path, chair):
    """One file per part, of different formats and precisions; the seams join again."""
    folder = tmp_path / "parts"
    for name, ext in zip(chair.part_names, ["obj", "stl", "ply", "off"]):
        save_mesh(chair.part_mesh(name), folder / f"{name}.{ext}")
    (folder / "README.txt").write_text("not a mesh: ignored")
    back = load_labeled_mesh(folder)
    assert back.part_names == sorted(chair.part_names)             # by file name
    assert back.face_counts() == {n: _expected_counts(chair)[n] for n in sorted(chair.part_names)}
    assert len(back.mesh.vertices) == len(chair.mesh.vertices)     # seams welded
    assert back.mesh.is_watertight
    fixed = load_labeled_mesh(folder, part_names=chair.part_names)
    assert fixed.part_names == list(chair.part_names)
    assert fixed.face_counts() == _expected_counts(chair)


def test_label_file_sidecar_and_argument(tmp_path, chair):
    """A mesh (OFF, as the benchmarks ship) with a name / face-numbers label file."""
    mesh_path = save_mesh(chair.mesh, tmp_path / "chair.off")
    _write_label_file(tmp_path / "chair_labels.txt", chair.face_labels, chair.part_names)
    for back in (load_labeled_mesh(mesh_path),                       # the sidecar is found
                 load_labeled_mesh(mesh_path, labels=tmp_path / "chair_labels.txt")):
        assert np.array_equal(_face_names(back), np.asarray(chair.part_names)[chair.face_labels])
        assert back.face_counts() == {n: c for n, c in _expected_counts(chair).items() if c}
    # a label file wins over the OBJ's own groups; numbering follows the file's polygons
    obj = _write_obj(tmp_path / "other.obj", chair.mesh, np.zeros_like(chair.face_labels), ["seat"])
    back = load_labeled_mesh(obj, labels=tmp_path / "chair_labels.txt", part_names=chair.part_names)
    assert np.array_equal(back.face_labels, chair.face_labels)
    # a .seg file and an array: one number per face
    (tmp_path / "chair.seg").write_text("\n".join(map(str, chair.face_labels.tolist())) + "\n")
    back = load_labeled_mesh(mesh_path, labels=tmp_path / "chair.seg", part_names=chair.part_names)
    assert np.array_equal(back.face_labels, chair.face_labels)
    back = load_labeled_mesh(tmp_path / "chair.off", labels=chair.face_labels.tolist(),
                             part_names=chair.part_names)
    assert np.array_equal(back.face_labels, chair.face_labels)


def test_label_file_counts_polygons(tmp_path):
    """Face numbers count the file's polygons, before triangulation."""
    mesh = tmp_path / "cube.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
                    "f 5 6 7 8\nf 1 4 3 2\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 1 5 8 4\n")
    (tmp_path / "cube_labels.txt").write_text("seat\n1\nleg\n2 3 4 5 6\n")
    back = load_labeled_mesh(mesh)
    assert back.face_counts() == {"seat": 2, "leg": 10}
    with pytest.raises(MeshFileError, match="has no groups"):
        (tmp_path / "cube_labels.txt").unlink()
        load_labeled_mesh(mesh)


def test_load_parts_erodes_like_the_generator(tmp_path, chair):
    path = _write_obj(tmp_path / "chair.obj", chair.mesh, chair.face_labels, chair.part_names)
    parts = load_parts(path, "chair")
    expected = erode(chair.mesh, chair.face_labels, chair.part_names)
    assert list(parts) == list(expected) == list(chair.part_names)
    for name in expected:
        assert len(parts[name].faces) == len(expected[name].faces)
        assert np.allclose(np.sort(parts[name].vertices, axis=0), np.sort(expected[name].vertices, axis=0))
        assert len(boundary_loops(parts[name])) >= 1


def test_load_parts_of_a_ply_and_a_labelled_mesh(tmp_path):
    """PLY label numbers are the category's names by default; parts= picks; tau= is passed on."""
    mug = data_gen.generate("mug", 4)
    expected = erode(mug.mesh, mug.face_labels, mug.part_names)
    ply = _write_ply(tmp_path / "mug.ply", mug.mesh.vertices, mug.mesh.faces.tolist(),
                     mug.face_labels.tolist(), "little")
    assert {n: len(m.faces) for n, m in load_parts(ply, "mug").items()} \
        == {n: len(m.faces) for n, m in expected.items()}
    handle = load_parts(ply, "mug", parts=["handle"])
    assert list(handle) == ["handle"] and len(handle["handle"].faces) == len(expected["handle"].faces)
    thinner = load_parts(load_labeled_mesh(ply, part_names=mug.part_names), "mug", tau=0.1)
    assert thinner["handle"].area < 0.95 * expected["handle"].area


def test_load_parts_refuses_names_outside_the_category(tmp_path, chair):
    names = ["back", "seat", "legs", "arm"]
    path = _write_obj(tmp_path / "chair.obj", chair.mesh, chair.face_labels, names)
    with pytest.raises(MeshFileError, match=r"'chair.obj': unknown part name\(s\) \['legs'\] "
                                            r"\(did you mean 'leg'\?\).*'back', 'seat', 'leg', 'arm'"):
        load_parts(path, "chair")
    with pytest.raises(MeshFileError, match=r"unknown part name.*'legs'.*for a chair"):
        load_parts(load_labeled_mesh(path), "chair")
    good = _write_obj(tmp_path / "good.obj", chair.mesh, chair.face_labels, chair.part_names)
    with pytest.raises(ValueError, match="category must be one of"):
        load_parts(good, "table")
    with pytest.raises(ValueError, match="unknown part 'legs'"):
        load_parts(good, "chair", parts=["legs"])
    with pytest.raises(ValueError, match="tau must lie in"):
        load_parts(good, "chair", tau=0.7)
    mug = data_gen.generate("mug", 4)
    body_only = _write_obj(tmp_path / "body.obj", mug.mesh, np.zeros_like(mug.face_labels), ["body"])
    with pytest.raises(MeshFileError, match="'body.obj' has no part 'handle'"):
        load_parts(body_only, "mug", parts=["handle"])


def _obj(tmp_path, text, name="bad.obj"):
    path = tmp_path / name
    path.write_text(text)
    return path


TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"


@pytest.mark.parametrize("text, message", [
    (TRIANGLE + "f 1 2 3\n", r"'bad.obj' has no groups: no 'g NAME' or 'o NAME' line"),
    (TRIANGLE + "f 1 2 3\ng seat\nf 1 2 4\n", r"'bad.obj': 1 face\(s\) \(the first on line 5\) come "
                                             r"before the first 'g NAME' line"),
    (TRIANGLE + "g seat\nf 1 2 9\n", r"'bad.obj' line 6: face index 9 is out of range: the file has 4"),
    (TRIANGLE + "g seat\nf -1 -2 -5\n", r"line 6: face index -5 is out of range"),
    (TRIANGLE + "g seat\nf 0 1 2\n", r"line 6: vertex index 0: OBJ counts vertices from 1"),
    (TRIANGLE + "g seat\nf 1 2\n", r"line 6: a face needs at least three vertices"),
    (TRIANGLE + "g seat\nf 1 2 x\n", r"line 6: 'x' is not a vertex index"),
    ("v 0 0\n", r"line 1: a vertex needs three numbers"),
    (TRIANGLE + "g seat leg\nf 1 2 3\n", r"several groups"),
    (TRIANGLE, r"'bad.obj' holds no triangles"),
    ("v 0 0 0\nv nan 0 0\nv 0 1 0\ng seat\nf 1 2 3\n", r"NaN or infinite"),
    ("v 0 0 0\nv 0 0 0\nv 0 0 0\ng seat\nf 1 2 3\n", r"every face collapses"),
])
def test_bad_obj_files(tmp_path, text, message):
    with pytest.raises(MeshFileError, match=message):
        load_labeled_mesh(_obj(tmp_path, text))


def test_bad_ply_files(tmp_path, chair):
    v, f, lab = chair.mesh.vertices, chair.mesh.faces.tolist(), chair.face_labels.tolist()
    path = _write_ply(tmp_path / "nolabel.ply", v, f, lab, "little", prop="quality")
    with pytest.raises(MeshFileError, match=r"'nolabel.ply' has no per-face label property: looked for "
                                            r"label, .*segment.*its face properties are \['quality'\]"):
        load_labeled_mesh(path)
    path = _write_ply(tmp_path / "chair.ply", v, f, lab, "little")
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(MeshFileError, match=r"'chair.ply': the PLY data ended early \(element 'face'\)"):
        load_labeled_mesh(path)
    path = _write_ply(tmp_path / "chair.ply", v, f, lab, "ascii")
    with pytest.raises(MeshFileError, match=r"'chair.ply': label value 3 \(face \d+\) names no part: "
                                            r"part_names has 3 names"):
        load_labeled_mesh(path, part_names=["back", "seat", "leg"])
    with pytest.raises(MeshFileError, match=r"label value 3 \(face \d+\) is not in part_names"):
        load_labeled_mesh(path, part_names={0: "back", 1: "seat", 2: "leg"})
    with pytest.raises(MeshFileError, match="face property 'seg' must be whole numbers"):
        load_labeled_mesh(_write_ply(tmp_path / "frac.ply", v, f, [x + 0.5 for x in lab],
                                     prop="seg", kind="float"))
    bad_face = [list(p) for p in f]
    bad_face[7][1] = len(v) + 3
    with pytest.raises(MeshFileError, match=rf"'oob.ply' face 8: face index {len(v) + 3} is out of "
                                            rf"range: the file has {len(v)} vertices"):
        load_labeled_mesh(_write_ply(tmp_path / "oob.ply", v, bad_face, lab, "big"))
    (tmp_path / "junk.ply").write_bytes(b"\x00\x01 not a ply")
    with pytest.raises(MeshFileError, match="'junk.ply' is not a PLY file"):
        load_labeled_mesh(tmp_path / "junk.ply")
    (tmp_path / "header.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\n"
                                          b"property quad x\nend_header\n")
    with pytest.raises(MeshFileError, match="cannot read the PLY header line 'property quad x'"):
        load_labeled_mesh(tmp_path / "header.ply")


@pytest.mark.parametrize("labels, message", [
    ("seat\n1 2 3\nleg\n4 5\n", r"'labels.txt' does not label every face of 'cube.obj': 1 of its 6 faces "
                                r"are in no part \(faces 6\)"),
    ("seat\n1 2 3\nleg\n3 4 5 6\n", r"face 3 is listed twice: in part 'seat' and in part 'leg'"),
    ("seat\n1 2 3 3\nleg\n4 5 6\n", r"face 3 is listed twice in part 'seat'"),
    ("seat\n1 2 3\nleg\n4 5 6 7\n", r"part 'leg' lists face 7, out of range: 'cube.obj' has 6 faces, "
                                    r"numbered from 1"),
    ("seat\n0 1 2 3\nleg\n4 5 6\n", r"part 'seat' lists face 0, out of range"),
    ("seat\n1 2 3 4 5 6\narm\n", r"'labels.txt' line 3: part 'arm' lists no faces \(an empty part\)"),
    ("seat\narm\n1 2 3 4 5 6\n", r"line 1: part 'seat' lists no faces \(an empty part\)"),
    ("1 2 3\nseat\n4 5 6\n", r"line 1: face numbers before any part name"),
    ("seat\n1 2 x\n", r"line 2: 'x' is not a face number"),
    ("\n\n", r"'labels.txt' names no parts"),
    ("seat\n1 2 3\nlegs\n4 5 6\n", r"'labels.txt': unknown part name\(s\) \['legs'\] \(did you mean "
                                   r"'leg'\?\); the parts are \['back', 'seat', 'leg', 'arm'\]"),
])
def test_bad_label_files(tmp_path, labels, message):
    mesh = _obj(tmp_path, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
                          "f 5 6 7 8\nf 1 4 3 2\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 1 5 8 4\n", "cube.obj")
    (tmp_path / "labels.txt").write_text(labels)
    with pytest.raises(MeshFileError, match=message):
        load_labeled_mesh(mesh, labels=tmp_path / "labels.txt", part_names=["back", "seat", "leg", "arm"])


def test_bad_label_counts_and_files(tmp_path, chair):
    path = save_mesh(chair.mesh, tmp_path / "chair.stl")
    n = len(chair.mesh.faces)
    with pytest.raises(MeshFileError, match=rf"'chair.stl': labels has shape \({n - 1},\) but the file has "
                                            rf"{n} faces: the label count must match"):
        load_labeled_mesh(path, labels=chair.face_labels[:-1])
    (tmp_path / "short.seg").write_text("0\n1\n")
    with pytest.raises(MeshFileError, match=rf"'short.seg' has 2 labels but 'chair.stl' has {n} faces"):
        load_labeled_mesh(path, labels=tmp_path / "short.seg")
    with pytest.raises(MeshFileError, match="label file .*missing.txt.*no such file"):
        load_labeled_mesh(path, labels=tmp_path / "missing.txt")
    with pytest.raises(MeshFileError, match=r"'chair.stl' carries no part labels: give a label file "
                                            r"\(labels=..., or chair_labels.txt next to it\)"):
        load_labeled_mesh(path)
    with pytest.raises(MeshFileError, match="no such file"):
        load_labeled_mesh(tmp_path / "missing.obj")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(MeshFileError, match=r"unknown mesh format '\.txt' of 'notes.txt'"):
        load_labeled_mesh(tmp_path / "notes.txt")
    with pytest.raises(ValueError, match="part_names must be a list of names"):
        load_labeled_mesh(path, labels=chair.face_labels, part_names="seat")
    with pytest.raises(ValueError, match="part_names lists a name twice"):
        load_labeled_mesh(path, labels=chair.face_labels, part_names=["seat", "seat"])


def test_bad_folders(tmp_path, chair):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("hello")
    with pytest.raises(MeshFileError, match=r"folder .*empty.* holds no mesh files"):
        load_labeled_mesh(empty)
    twice = tmp_path / "twice"
    save_mesh(chair.part_mesh("seat"), twice / "seat.obj")
    save_mesh(chair.part_mesh("seat"), twice / "seat.stl")
    with pytest.raises(MeshFileError, match=r"part 'seat' has two files, 'seat.obj' and 'seat.stl'"):
        load_labeled_mesh(twice)
    wrong = tmp_path / "wrong"
    save_mesh(chair.part_mesh("seat"), wrong / "seat.obj")
    save_mesh(chair.part_mesh("leg"), wrong / "legs.obj")
    with pytest.raises(MeshFileError, match=r"unknown part name\(s\) \['legs'\]"):
        load_parts(wrong, "chair")
    (wrong / "legs.obj").write_text("v 0 0 0\n")
    with pytest.raises(MeshFileError, match="'legs.obj' holds no triangles"):
        load_labeled_mesh(wrong)
    with pytest.raises(MeshFileError, match="labels= is for a single mesh file"):
        load_labeled_mesh(wrong, labels=[0])


def test_load_mesh_errors_are_mesh_file_errors(tmp_path):
    assert issubclass(MeshFileError, ValueError)
    with pytest.raises(MeshFileError, match="no such file"):
        load_mesh(tmp_path / "missing.obj")
    assert "segment" in PLY_LABEL_PROPERTIES


@pytest.mark.parametrize("ext", ["obj", "ply"])
def test_save_labeled_mesh_round_trips(tmp_path, ext):
    from coalesce_lite.meshio import save_labeled_mesh
    s = data_gen.generate("chair", 4)
    # shuffle the faces so that the OBJ's grouping has to regroup them
    order = np.random.default_rng(0).permutation(len(s.mesh.faces))
    mesh = trimesh.Trimesh(s.mesh.vertices, s.mesh.faces[order], process=False)
    labels = s.face_labels[order]
    path = save_labeled_mesh(mesh, labels, s.part_names, tmp_path / f"chair.{ext}")
    back = load_labeled_mesh(path, part_names=list(s.part_names) if ext == "ply" else None)
    assert back.part_names == list(s.part_names)
    got = {tuple(sorted(f)): int(l) for f, l in zip(back.mesh.faces.tolist(), back.face_labels)}
    want = {tuple(sorted(f)): int(l) for f, l in zip(mesh.faces.tolist(), labels)}
    assert got == want
    assert np.array_equal(back.mesh.vertices, mesh.vertices)
    if ext == "ply":                                   # PLY keeps the face order
        assert np.array_equal(back.mesh.faces, mesh.faces)


@pytest.mark.parametrize("kwargs, message", [
    (dict(path="chair.stl"), "written as .obj or .ply"),
    (dict(labels=np.zeros(3, int)), "face_labels must be"),
    (dict(labels="max"), "face_labels must be"),
    (dict(names=["back", "back", "leg", "arm"]), "distinct non-empty"),
    (dict(names=["a back", "seat", "leg", "arm"]), "without spaces"),
])
def test_save_labeled_mesh_refuses_bad_input(tmp_path, kwargs, message):
    from coalesce_lite.meshio import save_labeled_mesh
    s = data_gen.generate("chair", 4)
    labels = kwargs.get("labels", s.face_labels)
    if isinstance(labels, str):
        labels = np.full(len(s.mesh.faces), len(s.part_names))
    path = tmp_path / kwargs.get("path", "chair.obj")
    with pytest.raises(ValueError, match=message):
        save_labeled_mesh(s.mesh, labels, kwargs.get("names", s.part_names), path)
    assert not path.exists()
