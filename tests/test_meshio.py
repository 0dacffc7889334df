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
