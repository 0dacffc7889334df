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

Whole shapes labelled by part
-----------------------------
:func:`load_labeled_mesh` reads a shape whose faces say which part they belong
to, in the forms such shapes come in:

* an OBJ whose groups (``g seat``) or, without groups, objects (``o seat``)
  are the parts;
* a PLY with an integer face property (``label``, ``part``, ``segment``,
  ``face_label``, ... see :data:`PLY_LABEL_PROPERTIES`); PLY stores numbers
  only, so ``part_names`` names them;
* a folder with one mesh file per part (``seat.obj``, ``leg.stl``): the file's
  stem is the part's name;
* any mesh file with a label file in the format of the mesh segmentation
  benchmarks: a part name on one line, the 1-based numbers of its faces on the
  next (``labels=``, or found next to ``chair.off`` as ``chair_labels.txt``), or
  a ``.seg`` file with one label number per face.

:func:`load_parts` reads such a shape, checks its part names against the
category and erodes it: the parts dict :func:`~coalesce_lite.assembly.assemble`
takes. Every problem with a file raises :class:`MeshFileError`, a
``ValueError`` whose message names the file and what is wrong with it.
"""
from __future__ import annotations

import difflib
import os
import struct
from pathlib import Path
from typing import NamedTuple

import numpy as np
import trimesh

from data_gen.io import atomic_write

__all__ = ["WRITE_FORMATS", "PLY_LABEL_PROPERTIES", "SEAM_TOLERANCE", "MeshFileError", "LabeledMesh",
           "LABELED_WRITE_FORMATS", "load_mesh", "save_mesh", "load_labeled_mesh", "save_labeled_mesh",
           "load_parts"]

#: Extensions :func:`save_mesh` writes (trimesh's exporters).
WRITE_FORMATS = ("obj", "ply", "stl", "off", "glb")

#: Face properties of a PLY that :func:`load_labeled_mesh` takes as part labels, first match
#: wins (compared without regard to case).
PLY_LABEL_PROPERTIES = ("label", "labels", "face_label", "face_labels", "part", "part_id",
                        "part_label", "segment", "segment_id", "seg", "segmentation")

#: Folder parts: vertices closer than this fraction of the bbox diagonal are one vertex
#: (files of different precision, float32 STL next to text OBJ, still meet at their seams).
SEAM_TOLERANCE = 1e-6


class MeshFileError(ValueError):
    """A mesh file, label file or folder that cannot be used; the message names it and says why."""


class LabeledMesh(NamedTuple):
    """A mesh whose faces carry part labels: what :func:`~coalesce_lite.erosion.erode` takes.

    A tuple, so ``erode(*labeled)`` and ``mesh, face_labels, part_names = labeled`` work.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        Vertices (V, 3) float64, coincident vertices merged; faces (F, 3) int64.
    face_labels : (F,) int64 ndarray
        ``part_names[face_labels[i]]`` is the part of face ``i``.
    part_names : list of str
        One name per label value; a name may label no face (a part the shape lacks).
    """

    mesh: trimesh.Trimesh
    face_labels: np.ndarray
    part_names: list

    def face_counts(self) -> dict:
        """Faces per part, ``{name: count}`` in ``part_names`` order."""
        counts = np.bincount(self.face_labels, minlength=len(self.part_names))
        return {name: int(c) for name, c in zip(self.part_names, counts)}


def _extension(path: Path) -> str:
    return path.suffix.lower().lstrip(".")


def _check_file(path: Path, name: str) -> str:
    """The extension of a mesh file that exists and has a format trimesh reads."""
    if not path.exists():
        raise MeshFileError(f"{name}: no such file {str(path)!r}")
    if path.is_dir():
        raise MeshFileError(f"{name}: {str(path)!r} is a folder, not a mesh file")
    ext = _extension(path)
    readable = sorted(trimesh.available_formats())
    if ext not in readable:
        raise MeshFileError(f"{name}: unknown mesh format {('.' + ext) if ext else '(no extension)'!r} "
                            f"of {path.name!r}; readable formats: {', '.join(readable)}")
    return ext


def _load_trimesh(path: Path, name: str, ext: str) -> trimesh.Trimesh:
    """One mesh through trimesh's loaders, faces in the file's order, vertices not merged."""
    try:
        loaded = trimesh.load(path, file_type=ext, force="mesh", process=False)
    except Exception as err:  # noqa: BLE001 - every parser error becomes one clear message
        raise MeshFileError(f"{name}: could not read {path.name!r} as {ext.upper()}: "
                            f"{type(err).__name__}: {err}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshFileError(f"{name}: {path.name!r} holds no triangles")
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    if not np.isfinite(vertices).all():
        raise MeshFileError(f"{name}: {path.name!r} has vertices with NaN or infinite coordinates")
    return trimesh.Trimesh(vertices, np.asarray(loaded.faces, dtype=np.int64), process=False)


def _write_file(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically, creating its folder (a ValueError if that fails)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"cannot create the folder of {str(path)!r}: {err.strerror or err}") from None
    atomic_write(path, lambda f: f.write(data))
    return path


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
    MeshFileError
        (a ``ValueError``) The file does not exist or is a folder, the extension
        is not a mesh format, the file cannot be parsed, or it holds no triangles
        or non-finite coordinates.
    """
    path = Path(path)
    mesh = _load_trimesh(path, name, _check_file(path, name))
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
    return _write_file(path, data)


LABELED_WRITE_FORMATS = ("obj", "ply")


def save_labeled_mesh(mesh, face_labels, part_names, path) -> Path:
    """Write a part-labelled mesh that :func:`load_labeled_mesh` (and other tools) read back.

    OBJ: one group per part (``g seat``), named; PLY (binary little-endian): a ``label``
    face property, the index into ``part_names`` (PLY has no names: read it back with
    ``part_names=``; a header comment lists them). The OBJ lists the faces part by part, so
    their order changes unless they were sorted by label; a PLY keeps it. Parts without
    faces are left out of an OBJ. Written atomically.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        (V, 3) vertices, (F, 3) faces.
    face_labels : (F,) int array_like
        ``part_names[face_labels[i]]`` is the part of face ``i``.
    part_names : sequence of str
    path : str or Path
        Ends in ``.obj`` or ``.ply``.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        Another extension, a mesh without faces, labels that do not match the faces or
        name no part, part names that are not distinct non-empty strings without spaces.

    Examples
    --------
    >>> import data_gen, tempfile, os
    >>> s = data_gen.generate("mug", 0)
    >>> path = save_labeled_mesh(s.mesh, s.face_labels, s.part_names,
    ...                          os.path.join(tempfile.mkdtemp(), "mug.obj"))
    >>> back = load_labeled_mesh(path)
    >>> back.part_names, bool((back.face_labels == s.face_labels).all())
    (['body', 'handle'], True)
    """
    path = Path(path)
    ext = _extension(path)
    if ext not in LABELED_WRITE_FORMATS:
        raise ValueError(f"cannot write {path.name!r}: labelled meshes are written as "
                         + " or ".join("." + f for f in LABELED_WRITE_FORMATS))
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"cannot write {path.name!r}: the mesh has no faces")
    names = [str(n) for n in part_names]
    if not names or len(set(names)) != len(names) or any(not n or n.split() != [n] for n in names):
        raise ValueError(f"part_names must be distinct non-empty names without spaces, got {names}")
    labels = np.asarray(face_labels)
    if labels.shape != (len(mesh.faces),) or not np.issubdtype(labels.dtype, np.integer) \
            or labels.min() < 0 or labels.max() >= len(names):
        raise ValueError(f"face_labels must be {len(mesh.faces)} integers in [0, {len(names) - 1}], "
                         f"got shape {labels.shape}, dtype {labels.dtype}")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if ext == "obj":
        lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
        for k, name in enumerate(names):
            mine = faces[labels == k] + 1
            if len(mine):
                lines.append(f"g {name}")
                lines += [f"f {a} {b} {c}" for a, b, c in mine.tolist()]
        data = ("\n".join(lines) + "\n").encode("ascii")
    else:
        header = ("ply\nformat binary_little_endian 1.0\n"
                  f"comment part labels: {' '.join(f'{k}={n}' for k, n in enumerate(names))}\n"
                  f"element vertex {len(vertices)}\nproperty double x\nproperty double y\nproperty double z\n"
                  f"element face {len(faces)}\nproperty list uchar int vertex_indices\nproperty int label\n"
                  "end_header\n").encode("ascii")
        face_rows = np.zeros(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,)), ("label", "<i4")])
        face_rows["n"], face_rows["v"], face_rows["label"] = 3, faces, labels
        data = header + vertices.astype("<f8").tobytes() + face_rows.tobytes()
    return _write_file(path, data)


# --------------------------------------------------------------------------- polygon readers
#
# The readers below keep every face of a file, in the file's order, as a polygon, so that
# labels given per face of the file (a label file, a PLY property) stay with their faces;
# fan triangulation comes after, each triangle keeping the label of its polygon.

class _Polygons(NamedTuple):
    vertices: np.ndarray        # (V, 3) float64
    sizes: np.ndarray           # (F,) int64: corners of each face, >= 3
    corners: np.ndarray         # (sizes.sum(),) int64: 0-based vertex indices, face after face
    groups: dict | None = None  # OBJ: {"g" | "o": ((F,) int64 index into names or -1, names)}
    face_lines: list | None = None   # OBJ: line of each face
    properties: dict | None = None   # PLY: {name: (F,) array} of the face element's scalar properties


def _q(path: Path) -> str:
    return repr(path.name)


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as err:
        raise MeshFileError(f"cannot read {_q(path)}: {err.strerror or err}") from None


def _check_corners(path: Path, vertices: np.ndarray, sizes: np.ndarray, corners: np.ndarray,
                   face_lines=None) -> None:
    bad = np.flatnonzero((corners < 0) | (corners >= len(vertices)))
    if len(bad):
        face = int(np.searchsorted(np.cumsum(sizes), bad[0], side="right"))
        where = f"line {face_lines[face]}" if face_lines is not None else f"face {face + 1}"
        shown = int(corners[bad[0]]) + (1 if face_lines is not None else 0)
        raise MeshFileError(f"{_q(path)} {where}: face index {shown} is out of range: the file has "
                            f"{len(vertices)} vertices")
    if not np.isfinite(vertices).all():
        raise MeshFileError(f"{_q(path)} has vertices with NaN or infinite coordinates")


def _obj_lines(text: str):
    """``(line number, content)`` of an OBJ: comments cut, backslash continuations joined."""
    pending, start = None, 0
    for number, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].rstrip()
        if pending is None:
            start, pending = number, ""
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        yield start, pending + line
        pending = None
    if pending:
        yield start, pending


def _read_obj(path: Path) -> _Polygons:
    text = _read_bytes(path).decode("utf-8", errors="replace")
    where = _q(path)
    vertices, sizes, corners, face_lines = [], [], [], []
    names = {"g": {}, "o": {}}
    current = {"g": -1, "o": -1}
    owners = {"g": [], "o": []}
    for number, line in _obj_lines(text):
        tokens = line.split()
        if not tokens:
            continue
        key = tokens[0]
        if key == "v":
            try:
                xyz = [float(t) for t in tokens[1:4]]
            except ValueError:
                xyz = []
            if len(xyz) != 3:
                raise MeshFileError(f"{where} line {number}: a vertex needs three numbers, "
                                    f"got {line.strip()!r}")
            vertices.append(xyz)
        elif key == "f":
            if len(tokens) < 4:
                raise MeshFileError(f"{where} line {number}: a face needs at least three vertices, "
                                    f"got {line.strip()!r}")
            for token in tokens[1:]:
                try:
                    index = int(token.split("/", 1)[0])
                except ValueError:
                    raise MeshFileError(f"{where} line {number}: {token!r} is not a vertex "
                                        "index") from None
                if index == 0:
                    raise MeshFileError(f"{where} line {number}: vertex index 0: OBJ counts "
                                        "vertices from 1 (or from -1 backwards)")
                if index < 0:            # relative: -1 is the latest vertex
                    if -index > len(vertices):
                        raise MeshFileError(f"{where} line {number}: face index {index} is out of "
                                            f"range: only {len(vertices)} vertices come before it")
                    index += len(vertices)
                else:
                    index -= 1
                corners.append(index)
            sizes.append(len(tokens) - 1)
            face_lines.append(number)
            for kind in owners:
                owners[kind].append(current[kind])
        elif key in ("g", "o"):
            if key == "g" and len(tokens) > 2:
                raise MeshFileError(f"{where} line {number}: {line.strip()!r} puts the faces that "
                                    "follow in several groups, but a face belongs to one part only")
            name = line.split(None, 1)[1].strip() if len(tokens) > 1 else None
            if name is None:
                current[key] = -1
            else:
                current[key] = names[key].setdefault(name, len(names[key]))
    groups = {kind: (np.asarray(owners[kind], dtype=np.int64), list(names[kind])) for kind in owners}
    poly = _Polygons(np.asarray(vertices, dtype=np.float64).reshape(-1, 3),
                     np.asarray(sizes, dtype=np.int64), np.asarray(corners, dtype=np.int64),
                     groups=groups, face_lines=face_lines)
    _check_corners(path, poly.vertices, poly.sizes, poly.corners, face_lines)
    return poly


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4",
              "uint32": "u4", "int64": "i8", "uint64": "u8", "float": "f4", "float32": "f4",
              "double": "f8", "float64": "f8"}      # int64/uint64: not in the standard, trimesh writes them
_STRUCT = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I", "i8": "q", "u8": "Q",
           "f4": "f", "f8": "d"}


def _ply_header(path: Path, data: bytes):
    where = _q(path)
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshFileError(f"{where} is not a PLY file: it lacks the 'ply' ... 'end_header' header")
    newline = data.find(b"\n", end)
    body = len(data) if newline < 0 else newline + 1
    fmt, elements = None, []
    for line in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        t = line.split()
        if not t or t[0] in ("comment", "obj_info"):
            continue
        try:
            if t[0] == "format" and len(t) == 3:
                fmt = t[1]
            elif t[0] == "element" and len(t) == 3:
                elements.append((t[1], int(t[2]), []))
            elif t[0] == "property" and elements and len(t) == 5 and t[1] == "list":
                elements[-1][2].append((t[4], _PLY_TYPES[t[3]], _PLY_TYPES[t[2]]))
            elif t[0] == "property" and elements and len(t) == 3:
                elements[-1][2].append((t[2], _PLY_TYPES[t[1]], None))
            else:
                raise ValueError
        except (KeyError, ValueError):
            raise MeshFileError(f"{where}: cannot read the PLY header line {line.strip()!r}") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshFileError(f"{where}: unknown PLY format {fmt!r} (ascii, binary_little_endian or "
                            "binary_big_endian)")
    return fmt, elements, body


def _ply_ascii(path: Path, data: bytes, elements, body: int) -> dict:
    tokens = data[body:].split()
    pos, out = 0, {}
    try:
        for name, count, props in elements:
            if all(p[2] is None for p in props):
                n = count * len(props)
                if pos + n > len(tokens):
                    raise IndexError
                table = np.asarray(tokens[pos:pos + n]).astype(np.float64).reshape(count, len(props))
                out[name] = {p[0]: table[:, i] for i, p in enumerate(props)}
                pos += n
                continue
            columns = {p[0]: [] for p in props}
            for _ in range(count):
                for prop, _, count_type in props:
                    if count_type is None:
                        columns[prop].append(float(tokens[pos]))
                        pos += 1
                    else:
                        k = int(tokens[pos])
                        if pos + 1 + k > len(tokens):
                            raise IndexError
                        columns[prop].append([int(float(x)) for x in tokens[pos + 1:pos + 1 + k]])
                        pos += 1 + k
            out[name] = {p[0]: (columns[p[0]] if p[2] is not None else np.asarray(columns[p[0]]))
                         for p in props}
    except IndexError:
        raise MeshFileError(f"{_q(path)}: the PLY data ended early (element {name!r})") from None
    except ValueError as err:
        raise MeshFileError(f"{_q(path)}: bad number in the PLY data of element {name!r}: "
                            f"{err}") from None
    return out


def _ply_binary(path: Path, data: bytes, elements, body: int, endian: str) -> dict:
    pos, out = body, {}
    for name, count, props in elements:
        lists = [i for i, p in enumerate(props) if p[2] is not None]
        try:
            if count and lists:
                # fast path: every row's lists as long as the first row's
                fields, offset = [], pos
                for i, (prop, kind, count_type) in enumerate(props):
                    if count_type is None:
                        fields.append((f"p{i}", endian + kind))
                        offset += np.dtype(kind).itemsize
                    else:
                        k = int(np.frombuffer(data, endian + count_type, 1, offset)[0])
                        fields += [(f"n{i}", endian + count_type), (f"p{i}", endian + kind, (k,))]
                        offset += np.dtype(count_type).itemsize + k * np.dtype(kind).itemsize
                row = np.dtype(fields)
                uniform = len(data) - pos >= row.itemsize * count
                if uniform:
                    table = np.frombuffer(data, row, count, pos)
                    uniform = all((table[f"n{i}"] == row[f"p{i}"].shape[0]).all() for i in lists)
                if uniform:
                    out[name] = {p[0]: (table[f"p{i}"].astype(np.int64) if p[2] is not None
                                        else table[f"p{i}"]) for i, p in enumerate(props)}
                    pos += row.itemsize * count
                    continue
                columns = {p[0]: [] for p in props}
                for _ in range(count):
                    for prop, kind, count_type in props:
                        if count_type is None:
                            columns[prop].append(struct.unpack_from(endian + _STRUCT[kind], data, pos)[0])
                            pos += np.dtype(kind).itemsize
                        else:
                            k = struct.unpack_from(endian + _STRUCT[count_type], data, pos)[0]
                            pos += np.dtype(count_type).itemsize
                            columns[prop].append(struct.unpack_from(f"{endian}{k}{_STRUCT[kind]}",
                                                                    data, pos))
                            pos += k * np.dtype(kind).itemsize
                out[name] = {p[0]: (columns[p[0]] if p[2] is not None else np.asarray(columns[p[0]]))
                             for p in props}
            else:
                row = np.dtype([(f"p{i}", endian + p[1]) for i, p in enumerate(props)])
                if len(data) - pos < row.itemsize * count:
                    raise struct.error
                table = np.frombuffer(data, row, count, pos)
                out[name] = {p[0]: table[f"p{i}"] for i, p in enumerate(props)}
                pos += row.itemsize * count
        except (struct.error, ValueError):
            raise MeshFileError(f"{_q(path)}: the PLY data ended early (element {name!r})") from None
    return out


def _read_ply(path: Path) -> _Polygons:
    where = _q(path)
    data = _read_bytes(path)
    fmt, elements, body = _ply_header(path, data)
    if fmt == "ascii":
        table = _ply_ascii(path, data, elements, body)
    else:
        table = _ply_binary(path, data, elements, body, "<" if fmt == "binary_little_endian" else ">")
    vertex = table.get("vertex", {})
    if not all(axis in vertex for axis in "xyz"):
        raise MeshFileError(f"{where}: the PLY has no vertex element with x, y and z")
    vertices = np.stack([np.asarray(vertex[a], dtype=np.float64) for a in "xyz"], axis=1)
    face = table.get("face", {})
    key = next((k for k in ("vertex_indices", "vertex_index") if k in face), None)
    if key is None:
        raise MeshFileError(f"{where} holds no triangles: no face element with vertex_indices")
    polygons = face[key]
    if isinstance(polygons, np.ndarray):        # (F, k): every face has k corners
        sizes = np.full(len(polygons), polygons.shape[1] if polygons.ndim == 2 else 0, dtype=np.int64)
        corners = polygons.reshape(-1).astype(np.int64)
    else:
        sizes = np.asarray([len(p) for p in polygons], dtype=np.int64)
        corners = np.asarray([i for p in polygons for i in p], dtype=np.int64)
    small = np.flatnonzero(sizes < 3)
    if len(small):
        raise MeshFileError(f"{where} face {small[0] + 1}: a face needs at least three vertices, "
                            f"it has {sizes[small[0]]}")
    _check_corners(path, vertices, sizes, corners)
    properties = {k: np.asarray(v) for k, v in face.items()
                  if k != key and isinstance(v, np.ndarray) and v.ndim == 1}
    return _Polygons(vertices, sizes, corners, properties=properties)


def _read_off(path: Path) -> _Polygons:
    where = _q(path)
    lines = [line.split("#", 1)[0].split()
             for line in _read_bytes(path).decode("utf-8", errors="replace").splitlines()]
    lines = [t for t in lines if t]
    if not lines or not lines[0][0].upper().endswith("OFF"):
        raise MeshFileError(f"{where} is not an OFF file: it does not start with 'OFF'")
    head, rest = lines[0][1:], lines[1:]
    if any(t.upper() == "BINARY" for t in head):
        raise MeshFileError(f"{where}: binary OFF is not read; write it as text OFF, OBJ or PLY")
    if not head and rest:
        head, rest = rest[0], rest[1:]
    try:
        nv, nf = int(head[0]), int(head[1])
        vertices = np.asarray([[float(x) for x in t[:3]] for t in rest[:nv]], dtype=np.float64)
        faces = [[int(x) for x in t[1:1 + int(t[0])]] for t in rest[nv:nv + nf]]
    except (ValueError, IndexError):
        raise MeshFileError(f"{where}: cannot read it as OFF: bad counts, vertex or face line") from None
    if len(vertices) != nv or vertices.shape[1:] != (3,) or len(faces) != nf:
        raise MeshFileError(f"{where}: the OFF data ended early ({nv} vertices and {nf} faces "
                            "announced)")
    sizes = np.asarray([len(f) for f in faces], dtype=np.int64)
    small = np.flatnonzero(sizes < 3)
    if len(small):
        raise MeshFileError(f"{where} face {small[0] + 1}: a face needs at least three vertices")
    corners = np.asarray([i for f in faces for i in f], dtype=np.int64)
    _check_corners(path, vertices.reshape(-1, 3), sizes, corners)
    return _Polygons(vertices.reshape(-1, 3), sizes, corners)


def _read_polygons(path: Path) -> _Polygons:
    """Every face of a mesh file in file order; OBJ, PLY and OFF keep their polygons."""
    ext = _check_file(path, "mesh file")
    reader = {"obj": _read_obj, "ply": _read_ply, "off": _read_off}.get(ext)
    if reader is None:
        mesh = _load_trimesh(path, "mesh file", ext)
        poly = _Polygons(np.asarray(mesh.vertices), np.full(len(mesh.faces), 3, dtype=np.int64),
                         np.asarray(mesh.faces, dtype=np.int64).reshape(-1))
    else:
        poly = reader(path)
    if len(poly.sizes) == 0:
        raise MeshFileError(f"{_q(path)} holds no triangles")
    return poly


def _fan(sizes: np.ndarray, corners: np.ndarray):
    """Fan triangles ``(c0, ci, ci+1)`` of every polygon, and the polygon each one comes from."""
    n_tri = sizes - 2
    owner = np.repeat(np.arange(len(sizes)), n_tri)
    start = (np.cumsum(sizes) - sizes)[owner]
    k = np.arange(len(owner)) - (np.cumsum(n_tri) - n_tri)[owner] + 1
    triangles = np.stack([corners[start], corners[start + k], corners[start + k + 1]], axis=1)
    return triangles, owner


# --------------------------------------------------------------------------- labels

def _hint(name: str, allowed) -> str:
    close = difflib.get_close_matches(name, list(allowed), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_part_names(part_names):
    if part_names is None:
        return None
    if isinstance(part_names, dict):
        out = {}
        for key, name in part_names.items():
            if isinstance(key, (bool, np.bool_)) or not isinstance(key, (int, np.integer)) \
                    or not isinstance(name, str) or not name:
                raise ValueError("part_names as a dict maps integer label values to part names, "
                                 f"got {key!r}: {name!r}")
            out[int(key)] = name
        return out
    if isinstance(part_names, (str, bytes)):
        raise ValueError(f"part_names must be a list of names (or a dict), got the string {part_names!r}")
    names = list(part_names)
    if not names or not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"part_names must be a non-empty list of names, got {part_names!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"part_names lists a name twice: {names}")
    return names


def _named(owner: np.ndarray, names: list, part_names, where: str):
    """Labels and names of a file that names its parts, checked against ``part_names``."""
    if part_names is None:
        return owner, list(names)
    if isinstance(part_names, dict):
        raise MeshFileError(f"{where} names its parts ({', '.join(names)}): part_names as a dict of "
                            "label values is for files that number them (PLY, .seg)")
    unknown = [n for n in names if n not in part_names]
    if unknown:
        raise MeshFileError(f"{where}: unknown part name(s) {unknown}{_hint(unknown[0], part_names)}; "
                            f"the parts are {part_names}")
    remap = np.asarray([part_names.index(n) for n in names], dtype=np.int64)
    return remap[owner], list(part_names)


def _numbered(values, part_names, where: str, what: str):
    """Labels and names of per-face label numbers, named by ``part_names``."""
    values = np.asarray(values)
    if values.dtype.kind not in "iub":
        if values.dtype.kind != "f" or not np.isfinite(values).all() \
                or (values != np.round(values)).any():
            raise MeshFileError(f"{where}: the {what} must be whole numbers, got {values.dtype} values")
    values = values.astype(np.int64)
    if part_names is None:
        unique, labels = np.unique(values, return_inverse=True)
        return labels.reshape(-1).astype(np.int64), [str(v) for v in unique]
    if isinstance(part_names, dict):
        unnamed = np.flatnonzero(~np.isin(values, list(part_names)))
        if len(unnamed):
            i = unnamed[0]
            raise MeshFileError(f"{where}: label value {values[i]} (face {i + 1}) is not in part_names "
                                f"{part_names}")
        names = list(dict.fromkeys(part_names[k] for k in sorted(part_names)))
        lookup = {k: names.index(v) for k, v in part_names.items()}
        return np.asarray([lookup[v] for v in values.tolist()], dtype=np.int64), names
    bad = np.flatnonzero((values < 0) | (values >= len(part_names)))
    if len(bad):
        i = bad[0]
        raise MeshFileError(f"{where}: label value {values[i]} (face {i + 1}) names no part: part_names "
                            f"has {len(part_names)} names {part_names} for the values 0 to "
                            f"{len(part_names) - 1}")
    return values, list(part_names)


def _read_label_file(path: Path, n_faces: int, mesh_name: str):
    """A benchmark label file: part name lines, each followed by its 1-based face numbers."""
    where = _q(path)
    if not path.is_file():
        raise MeshFileError(f"label file {str(path)!r}: no such file")
    text = _read_bytes(path).decode("utf-8", errors="replace")
    names, lists, open_part = [], {}, None        # open_part: (name, line) still without faces
    current = None
    for number, line in enumerate(text.splitlines(), 1):
        tokens = line.split()
        if not tokens:
            continue
        if tokens[0].lstrip("+-").isdigit():
            if current is None:
                raise MeshFileError(f"{where} line {number}: face numbers before any part name; the "
                                    "file alternates a line with a part name and a line with its faces")
            try:
                lists[current].append(np.asarray([int(t) for t in tokens], dtype=np.int64))
            except ValueError:
                bad = next(t for t in tokens if not t.lstrip("+-").isdigit())
                raise MeshFileError(f"{where} line {number}: {bad!r} is not a face number") from None
            open_part = None
        else:
            if open_part is not None:
                raise MeshFileError(f"{where} line {open_part[1]}: part {open_part[0]!r} lists no "
                                    "faces (an empty part)")
            current = line.strip()
            open_part = (current, number)
            if current not in lists:
                names.append(current)
                lists[current] = []
    if open_part is not None:
        raise MeshFileError(f"{where} line {open_part[1]}: part {open_part[0]!r} lists no faces "
                            "(an empty part)")
    if not names:
        raise MeshFileError(f"{where} names no parts: expected a part name line, then a line with "
                            "its face numbers (from 1), for every part")
    owner = np.full(n_faces, -1, dtype=np.int64)
    for k, name in enumerate(names):
        faces = np.concatenate(lists[name])
        out = faces[(faces < 1) | (faces > n_faces)]
        if len(out):
            raise MeshFileError(f"{where}: part {name!r} lists face {out[0]}, out of range: "
                                f"{mesh_name} has {n_faces} faces, numbered from 1")
        unique, counts = np.unique(faces, return_counts=True)
        if (counts > 1).any():
            raise MeshFileError(f"{where}: face {unique[counts > 1][0]} is listed twice in part {name!r}")
        taken = owner[faces - 1]
        if (taken >= 0).any():
            i = int(np.flatnonzero(taken >= 0)[0])
            raise MeshFileError(f"{where}: face {faces[i]} is listed twice: in part "
                                f"{names[taken[i]]!r} and in part {name!r}")
        owner[faces - 1] = k
    missing = np.flatnonzero(owner < 0)
    if len(missing):
        shown = ", ".join(str(i + 1) for i in missing[:5]) + (", ..." if len(missing) > 5 else "")
        raise MeshFileError(f"{where} does not label every face of {mesh_name}: {len(missing)} of "
                            f"its {n_faces} faces are in no part (faces {shown})")
    return owner, names


def _read_seg(path: Path, n_faces: int, mesh_name: str) -> np.ndarray:
    """A ``.seg`` file: one integer label per face, one per line."""
    where = _q(path)
    if not path.is_file():
        raise MeshFileError(f"label file {str(path)!r}: no such file")
    tokens = _read_bytes(path).decode("utf-8", errors="replace").split()
    try:
        values = np.asarray([int(t) for t in tokens], dtype=np.int64)
    except ValueError:
        bad = next(t for t in tokens if not t.lstrip("+-").isdigit())
        raise MeshFileError(f"{where}: {bad!r} is not a label number") from None
    if len(values) != n_faces:
        raise MeshFileError(f"{where} has {len(values)} labels but {mesh_name} has {n_faces} faces: "
                            "the label count must match the faces, one label per face")
    return values


def _build(vertices, sizes, corners, face_labels, names, where: str) -> LabeledMesh:
    """Triangulate, merge coincident vertices, drop collapsed faces with their labels."""
    triangles, owner = _fan(sizes, corners)
    labels = np.asarray(face_labels, dtype=np.int64)[owner]
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    mesh.merge_vertices()
    f = mesh.faces
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    if not keep.any():
        raise MeshFileError(f"{where} holds no triangles: every face collapses to a line or a point")
    if not keep.all():
        mesh.update_faces(keep)
        labels = labels[keep]
    mesh.remove_unreferenced_vertices()
    return LabeledMesh(mesh, labels, list(names))


def _load_folder(folder: Path, part_names) -> LabeledMesh:
    where = f"folder {str(folder)!r}"
    readable = set(trimesh.available_formats())
    files = sorted(p for p in folder.iterdir()
                   if p.is_file() and not p.name.startswith(".") and _extension(p) in readable)
    if not files:
        raise MeshFileError(f"{where} holds no mesh files: put one file per part in it, named by "
                            "the part (seat.obj, leg.stl, ...)")
    seen = {}
    for p in files:
        if p.stem in seen:
            raise MeshFileError(f"{where}: part {p.stem!r} has two files, {seen[p.stem].name!r} and "
                                f"{p.name!r}")
        seen[p.stem] = p
    polys = [_read_polygons(p) for p in files]
    offsets = np.cumsum([0] + [len(p.vertices) for p in polys])
    vertices = np.concatenate([p.vertices for p in polys])
    sizes = np.concatenate([p.sizes for p in polys])
    corners = np.concatenate([p.corners + o for p, o in zip(polys, offsets)])
    owner = np.repeat(np.arange(len(polys)), [len(p.sizes) for p in polys])
    labels, names = _named(owner, [p.stem for p in files], part_names, where)
    return _build(_snap_seams(vertices), sizes, corners, labels, names, where)


def _snap_seams(vertices: np.ndarray) -> np.ndarray:
    """Move every cluster of vertices within ``SEAM_TOLERANCE`` onto its first vertex."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    if not np.isfinite(vertices).all() or len(vertices) < 2:
        return vertices
    diag = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    pairs = cKDTree(vertices).query_pairs(SEAM_TOLERANCE * diag, output_type="ndarray")
    if diag == 0 or len(pairs) == 0:
        return vertices
    n = len(vertices)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, cluster = connected_components(graph, directed=False)
    first = np.full(cluster.max() + 1, n, dtype=np.int64)
    np.minimum.at(first, cluster, np.arange(n))
    return vertices[first[cluster]]


def load_labeled_mesh(path, *, labels=None, part_names=None) -> LabeledMesh:
    """Read a shape whose faces are labelled by part.

    Where the labels come from, first found wins:

    1. ``labels``: a label file (see below) or one label number per face;
    2. a label file next to the mesh, ``<stem>_labels.txt`` (``chair.off`` ->
       ``chair_labels.txt``);
    3. the file itself: the groups of an OBJ (``g seat``; without any ``g``
       line, its objects, ``o seat``), or the first face property of a PLY
       named in :data:`PLY_LABEL_PROPERTIES` (``label``, ``part``, ...);
    4. ``path`` is a folder: one mesh file per part, its stem the part's name
       (``seat.obj``, ``leg.stl``; files of other extensions are ignored).

    A label file in the benchmarks' format has a part name on one line and the
    numbers of its faces (from 1, in the mesh file's face order, separated by
    spaces) on the next, for every part; every face must be listed exactly
    once. A ``.seg`` label file holds one label number per face instead.

    Polygons (OBJ, PLY, OFF) are fan-triangulated, each triangle keeping its
    polygon's label; OBJ faces may be written ``v``, ``v/vt``, ``v//vn`` or
    ``v/vt/vn`` with negative (relative) indices. Coincident vertices are merged
    as in :func:`load_mesh`, and faces that collapse in doing so are dropped with
    their labels. The part files of a folder join at their seams: there,
    vertices closer than :data:`SEAM_TOLERANCE` times the bbox diagonal are
    merged too.

    Parameters
    ----------
    path : str or Path
        A mesh file (any format trimesh reads; OBJ, PLY and OFF are parsed here
        to keep their polygons) or a folder of part files.
    labels : str or Path or (F_file,) int array_like, optional
        A label file (``.seg``: numbers; anything else: the benchmark format),
        or one label number per face of the file, in file order.
    part_names : list of str or dict of int to str, optional
        For labels that are numbers (a PLY property, a ``.seg`` file, an array):
        a list names the value ``i`` ``part_names[i]``; a dict names any values
        (``{2: "seat", 7: "leg"}``; two values may name the same part). Without
        it the parts are called by their numbers (``"0"``, ``"1"``, ...). For
        files that name their parts (OBJ, a folder, a benchmark label file), a
        list is the set of allowed names, any other name is an error, and it
        fixes the label order.

    Returns
    -------
    LabeledMesh
        ``(mesh, face_labels, part_names)``: mesh with (V, 3) float64 vertices
        and (F, 3) int64 faces, face_labels (F,) int64 indices into part_names.
        Names come in ``part_names`` order, else in order of first appearance
        in the file (a folder: by file name; numbers: ascending).

    Raises
    ------
    MeshFileError
        (a ``ValueError``) naming the file: missing or unreadable, no labels (an
        OBJ without groups, a PLY without a label property), faces before the
        first group, a face index out of range, a label file that lists a face
        twice, leaves faces out or has an empty part, a label count that does
        not match the faces, an unknown part name or an unnamed label value.
    ValueError
        A malformed ``part_names``.

    Examples
    --------
    >>> import os, tempfile
    >>> path = os.path.join(tempfile.mkdtemp(), "stool.obj")
    >>> _ = open(path, "w").write(
    ...     "v 0 0 0\\nv 1 0 0\\nv 1 1 0\\nv 0 1 0\\nv 0 0 -1\\n"
    ...     "g seat\\nf 1 2 3 4\\n"              # a quad: two triangles
    ...     "g leg\\nf 1/1/1 2/2/2 -1/3/3\\n")   # v/vt/vn and a relative index
    >>> mesh, face_labels, names = load_labeled_mesh(path)
    >>> mesh.faces.shape, face_labels.tolist(), names
    ((3, 3), [0, 0, 1], ['seat', 'leg'])
    >>> load_labeled_mesh(path, part_names=["back", "seat", "leg"]).face_counts()
    {'back': 0, 'seat': 2, 'leg': 1}
    """
    path = Path(path)
    part_names = _check_part_names(part_names)
    if path.is_dir():
        if labels is not None:
            raise MeshFileError(f"folder {str(path)!r}: its file names name the parts; labels= is for "
                                "a single mesh file")
        return _load_folder(path, part_names)
    poly = _read_polygons(path)
    where, n_faces = _q(path), len(poly.sizes)
    if labels is None:
        sidecar = path.with_name(path.stem + "_labels.txt")
        if sidecar.is_file():
            labels = sidecar
    if isinstance(labels, (str, os.PathLike)):
        label_path = Path(labels)
        if label_path.suffix.lower() == ".seg":
            values = _read_seg(label_path, n_faces, where)
            face_labels, names = _numbered(values, part_names, _q(label_path), "labels")
        else:
            owner, file_names = _read_label_file(label_path, n_faces, where)
            face_labels, names = _named(owner, file_names, part_names, _q(label_path))
    elif labels is not None:
        values = np.asarray(labels)
        if values.ndim != 1 or len(values) != n_faces:
            raise MeshFileError(f"{where}: labels has shape {values.shape} but the file has {n_faces} "
                                f"faces: the label count must match the faces, one label per face")
        face_labels, names = _numbered(values, part_names, where, "labels")
    elif poly.groups is not None:
        for kind in ("g", "o"):
            owner, file_names = poly.groups[kind]
            if (owner >= 0).any():
                break
        else:
            raise MeshFileError(f"{where} has no groups: no 'g NAME' or 'o NAME' line names the part of "
                                "its faces; write 'g seat' before the seat's faces, or give a label "
                                f"file ({path.stem}_labels.txt next to it, or labels=...)")
        outside = np.flatnonzero(owner < 0)
        if len(outside):
            raise MeshFileError(f"{where}: {len(outside)} face(s) (the first on line "
                                f"{poly.face_lines[outside[0]]}) come before the first '{kind} NAME' "
                                f"line, so they belong to no part")
        used = np.unique(owner)                 # a group without faces is no part
        face_labels, names = _named(np.searchsorted(used, owner), [file_names[i] for i in used],
                                    part_names, where)
    elif poly.properties is not None:
        lower = {k.lower(): k for k in poly.properties}
        key = next((lower[k] for k in PLY_LABEL_PROPERTIES if k in lower), None)
        if key is None:
            raise MeshFileError(f"{where} has no per-face label property: looked for "
                                f"{', '.join(PLY_LABEL_PROPERTIES)}; its face properties are "
                                f"{sorted(poly.properties) or 'none'}")
        face_labels, names = _numbered(poly.properties[key], part_names, where,
                                       f"face property {key!r}")
    else:
        raise MeshFileError(f"{where} carries no part labels: give a label file (labels=..., or "
                            f"{path.stem}_labels.txt next to it), or use an OBJ with groups, a PLY "
                            "with a face label property, or a folder with one file per part")
    return _build(poly.vertices, poly.sizes, poly.corners, face_labels, names, where)


def load_parts(source, category: str, *, tau=None, labels=None, part_names=None, parts=None) -> dict:
    """Read a labelled shape and erode it: the parts :func:`~coalesce_lite.assembly.assemble` takes.

    Parameters
    ----------
    source : str or Path or LabeledMesh
        What :func:`load_labeled_mesh` reads, or its result (or any
        ``(mesh, face_labels, part_names)`` triple).
    category : str
        ``"chair"`` or ``"mug"``: every part name must be one of
        ``data_gen.PART_NAMES[category]`` (chair: back, seat, leg, arm; mug:
        body, handle), spelt exactly so.
    tau : float, optional
        Erosion radius, a fraction of the shape's bbox diagonal; default the
        category's ``coalesce_lite.data.DEFAULT_TAU`` (0.05), as the training
        shapes were eroded.
    labels : optional
        As in :func:`load_labeled_mesh`.
    part_names : list or dict, optional
        As in :func:`load_labeled_mesh`; by default the category's names, so
        that PLY label ``i`` is ``data_gen.PART_NAMES[category][i]`` (the
        generator's and the datasets' numbering).
    parts : iterable of str, optional
        Keep only these parts; each must be in the shape and survive erosion.

    Returns
    -------
    dict of str to trimesh.Trimesh
        The eroded parts that are present (see :func:`~coalesce_lite.erosion.erode`),
        in the category's order. Erosion cuts at the seams between parts; a
        part that shares no edge with another comes back whole.

    Raises
    ------
    MeshFileError
        Everything :func:`load_labeled_mesh` raises; a part name that is not one
        of the category's; a requested part the shape lacks or erosion removes.
    ValueError
        An unknown category or a bad ``tau``.

    Examples
    --------
    >>> import os, tempfile, data_gen
    >>> s = data_gen.generate("mug", 4)
    >>> folder = tempfile.mkdtemp()
    >>> for name in s.present_parts:
    ...     _ = save_mesh(s.part_mesh(name), os.path.join(folder, name + ".stl"))
    >>> sorted(load_parts(folder, "mug"))
    ['body', 'handle']
    """
    import data_gen

    from ._checks import check_tau
    from .data import DEFAULT_TAU
    from .erosion import erode

    if category not in data_gen.PART_NAMES:
        raise ValueError(f"category must be one of {list(data_gen.PART_NAMES)}, got {category!r}")
    allowed = list(data_gen.PART_NAMES[category])
    if isinstance(source, (str, os.PathLike)):
        where = _q(Path(source)) if not Path(source).is_dir() else f"folder {str(source)!r}"
        shape = load_labeled_mesh(source, labels=labels,
                                  part_names=allowed if part_names is None else part_names)
    else:
        if labels is not None or part_names is not None:
            raise ValueError("labels and part_names are for reading a file; the labelled mesh given "
                             "has its own")
        where = "the labelled mesh"
        try:
            shape = LabeledMesh(*source)
        except TypeError:
            raise ValueError("source must be a path or a (mesh, face_labels, part_names) triple, "
                             f"got {type(source).__name__}") from None
    used = [shape.part_names[i] for i in np.unique(shape.face_labels)]
    unknown = [n for n in used if n not in allowed]
    if unknown:
        raise MeshFileError(f"{where}: unknown part name(s) {unknown}{_hint(unknown[0], allowed)} for "
                            f"a {category}: its parts are {allowed}")
    wanted = None if parts is None else list(parts)
    for name in wanted or []:
        if name not in allowed:
            raise ValueError(f"unknown part {name!r}{_hint(name, allowed)} for a {category}: its parts "
                             f"are {allowed}")
        if name not in used:
            raise MeshFileError(f"{where} has no part {name!r}: its parts are {used}")
    tau = check_tau(DEFAULT_TAU[category] if tau is None else tau)
    try:
        eroded = erode(shape.mesh, shape.face_labels, shape.part_names, tau=tau)
    except ValueError as err:
        raise MeshFileError(f"{where}: cannot erode it: {err}") from None
    for name in wanted or []:
        if name not in eroded:
            raise MeshFileError(f"{where}: part {name!r} is too small to survive erosion with "
                                f"tau={tau}")
    eroded = {n: m for n, m in eroded.items() if wanted is None or n in wanted}
    return {n: eroded[n] for n in allowed if n in eroded}
