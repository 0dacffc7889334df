"""Reading part meshes and writing assembled ones, with errors that say what was wrong.

:func:`load_mesh` reads any single-mesh format trimesh reads (OBJ, PLY, STL,
OFF, GLB/GLTF, ...) into one ``trimesh.Trimesh`` and merges coincident
vertices, so that a triangle soup (STL) gets the shared vertices that boundary
loops need. :func:`save_mesh` writes OBJ, PLY, STL, OFF or GLB, chosen by the
file's extension, atomically: the file appears complete or not at all.

>>> import trimesh, tempfile, os
>>> folder = tempfile.mkdtemp()
>>> path = save_mesh(trimesh.creation.box(), os.path.join(folder, "box.stl"))
>>> box = load_mesh(path)
>>> len(box.vertices), len(box.faces), box.is_watertight     # the soup's vertices merged
(8, 12, True)
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from data_gen.io import atomic_write

__all__ = ["WRITE_FORMATS", "load_mesh", "save_mesh"]

#: Extensions :func:`save_mesh` writes (trimesh's exporters).
WRITE_FORMATS = ("obj", "ply", "stl", "off", "glb")


def _extension(path: Path) -> str:
    return path.suffix.lower().lstrip(".")


def load_mesh(path, name: str = "mesh") -> trimesh.Trimesh:
    """Read one triangle mesh from a file.

    Parameters
    ----------
    path : str or Path
        Any format trimesh reads (``trimesh.available_formats()``). A scene
        (GLB with several nodes, OBJ with several objects) is flattened into
        one mesh with its transforms applied.
    name : str
        How errors call the mesh (e.g. ``"part 'seat'"``).

    Returns
    -------
    trimesh.Trimesh
        Vertices (V, 3) float64 with coincident vertices merged, faces (F, 3) int64.

    Raises
    ------
    ValueError
        The file does not exist or is a folder, the extension is not a mesh
        format, the file cannot be parsed, or it holds no triangles or
        non-finite coordinates.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{name}: no such file {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"{name}: {str(path)!r} is a folder, not a mesh file")
    ext = _extension(path)
    readable = sorted(trimesh.available_formats())
    if ext not in readable:
        raise ValueError(f"{name}: unknown mesh format {('.' + ext) if ext else '(no extension)'!r} "
                         f"of {path.name!r}; readable formats: {', '.join(readable)}")
    try:
        loaded = trimesh.load(path, file_type=ext, force="mesh", process=False)
    except Exception as err:  # noqa: BLE001 - every parser error becomes one clear message
        raise ValueError(f"{name}: could not read {path.name!r} as {ext.upper()}: "
                         f"{type(err).__name__}: {err}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"{name}: {path.name!r} holds no triangles")
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    if not np.isfinite(vertices).all():
        raise ValueError(f"{name}: {path.name!r} has vertices with NaN or infinite coordinates")
    mesh = trimesh.Trimesh(vertices, np.asarray(loaded.faces, dtype=np.int64), process=False)
    mesh.merge_vertices()
    return mesh


def save_mesh(mesh, path) -> Path:
    """Write ``mesh`` to ``path`` in the format its extension names, atomically.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Colours (``mesh.visual``) are written where the format has them (PLY, OBJ, GLB).
    path : str or Path
        Ends in one of :data:`WRITE_FORMATS`; the folder is created if missing.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        An extension that is not one of :data:`WRITE_FORMATS`, a mesh without faces,
        or a folder that cannot be created.
    """
    path = Path(path)
    ext = _extension(path)
    if ext not in WRITE_FORMATS:
        shown = ("." + ext) if ext else "(no extension)"
        raise ValueError(f"cannot write {path.name!r}: unknown output format {shown!r}; use one of "
                         + ", ".join("." + f for f in WRITE_FORMATS))
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"cannot write {path.name!r}: the mesh has no faces")
    data = mesh.export(file_type=ext)
    if isinstance(data, str):
        data = data.encode("utf-8")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"cannot create the folder of {str(path)!r}: {err.strerror or err}") from None
    atomic_write(path, lambda f: f.write(data))
    return path
