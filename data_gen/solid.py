"""Labelled constructive solids: the common ground of every generator.

A generator describes each part of a shape as a small CSG expression over
*convex* pieces (boxes, capsules, cylinders, frusta):

    part = (piece_1 | piece_2 | ...) - (hole_1 | hole_2 | ...)

and the whole shape is the union of its parts.  :func:`build_shape` evaluates
that expression with manifold3d (exact mesh booleans), labels every output
triangle with the part it came from, normalises the result (centre of the
bounding box at the origin, bounding-box diagonal 1) and keeps the convex
pieces' plane equations so that :meth:`LabeledShape.contains` can answer
inside/outside *exactly* for the polyhedral solid, independently of the mesh.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import manifold3d as mf
import numpy as np
import trimesh

__all__ = ["Part", "LabeledShape", "build_shape", "convex_planes"]


@dataclass
class Part:
    """One semantic part as convex pieces minus convex holes.

    Parameters
    ----------
    pieces : list of manifold3d.Manifold
        Convex solids whose union forms the part.
    holes : list of manifold3d.Manifold, optional
        Convex solids removed from the part (for example a mug's cavity).
    """

    pieces: list
    holes: list = field(default_factory=list)


def convex_planes(solid: "mf.Manifold") -> np.ndarray:
    """Outward face planes of a convex manifold.

    Returns
    -------
    planes : (K, 4) float64
        Rows ``(nx, ny, nz, d)`` with unit normals; a point ``x`` is inside
        when ``planes[:, :3] @ x <= planes[:, 3]`` for every row.
    """
    mesh = solid.to_mesh64()
    v = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(mesh.tri_verts, dtype=np.int64)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    length = np.linalg.norm(n, axis=1)
    keep = length > 1e-14
    n = n[keep] / length[keep, None]
    d = np.einsum("ij,ij->i", n, v[f[keep, 0]])
    planes = np.concatenate([n, d[:, None]], axis=1)
    # Coplanar triangles give (nearly) identical rows; keep one of each.
    key = np.round(planes, 9)
    _, first = np.unique(key, axis=0, return_index=True)
    return planes[np.sort(first)]


def _inside_convex(planes: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.all(points @ planes[:, :3].T <= planes[:, 3], axis=1)


@dataclass
class LabeledShape:
    """A watertight, part-labelled solid.

    Attributes
    ----------
    mesh : trimesh.Trimesh
        The union of all parts: watertight, consistently wound, one body,
        y up, bounding box centred at the origin with diagonal 1.
    face_labels : (F,) int64
        ``face_labels[i]`` is the part index of ``mesh.faces[i]``.
    part_names : list of str
        Label ``i`` is ``part_names[i]``; every name of the category is listed,
        even when a shape lacks that part (a chair without arms).
    category : str
        ``"chair"`` or ``"mug"``.
    seed : int
        The seed that generated the shape.
    style : dict of str to str
        Discrete style choices (``{"legs": "pedestal", "back": "bars", ...}``).
    params : dict of str to float
        The continuous dimensions that were drawn (in generator units, before
        normalisation).
    family : str
        The design family of the generator (``data_gen.FAMILIES``); default
        ``"classic"``.  It is kept here and not in :attr:`style`, so that
        classic shapes' ``style`` dicts stay as they always were.
    """

    mesh: trimesh.Trimesh
    face_labels: np.ndarray
    part_names: list
    category: str
    seed: int
    style: dict
    params: dict
    family: str = "classic"
    _pieces: list = field(default_factory=list, repr=False)  # (label, planes)
    _holes: list = field(default_factory=list, repr=False)   # (label, planes)

    @property
    def present_parts(self) -> list:
        """Names of the parts that own at least one face."""
        return [self.part_names[i] for i in np.unique(self.face_labels)]

    def part_mesh(self, name: str) -> trimesh.Trimesh:
        """The faces of part ``name`` as an open mesh (not eroded)."""
        if name not in self.part_names:
            raise ValueError(f"unknown part {name!r}; this {self.category} has {self.part_names}")
        label = self.part_names.index(name)
        return self.mesh.submesh([np.flatnonzero(self.face_labels == label)], append=True)

    def contains(self, points) -> np.ndarray:
        """Exact inside test against the convex pieces (not the mesh).

        Parameters
        ----------
        points : (N, 3) array_like
            Query points in the normalised frame of :attr:`mesh`.

        Returns
        -------
        inside : (N,) bool
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        inside = np.zeros(len(p), dtype=bool)
        labels = sorted({lab for lab, _ in self._pieces})
        for lab in labels:
            part_in = np.zeros(len(p), dtype=bool)
            for plab, planes in self._pieces:
                if plab == lab:
                    part_in |= _inside_convex(planes, p)
            for hlab, planes in self._holes:
                if hlab == lab:
                    part_in &= ~_inside_convex(planes, p)
            inside |= part_in
        return inside


def _part_solid(part: Part) -> "mf.Manifold":
    solid = mf.Manifold.batch_boolean(list(part.pieces), mf.OpType.Add)
    if part.holes:
        solid = solid - mf.Manifold.batch_boolean(list(part.holes), mf.OpType.Add)
    return solid


def build_shape(category: str, part_names, parts: dict, *, seed: int, style: dict,
                params: dict, family: str = "classic") -> LabeledShape:
    """Union labelled parts into one normalised :class:`LabeledShape`.

    Parameters
    ----------
    category : str
    part_names : sequence of str
        All part names of the category, in label order.
    parts : dict of str to Part
        The parts that this shape has (a subset of ``part_names``).
    seed : int
    style, params : dict
        Stored on the result for later use (oversampling rare styles).
    family : str, default "classic"
        Stored as :attr:`LabeledShape.family`.

    Raises
    ------
    ValueError
        If a part name is unknown or the union is not a single solid.
    """
    part_names = list(part_names)
    solids, ids, labels = [], [], []
    for name, part in parts.items():
        if name not in part_names:
            raise ValueError(f"unknown part {name!r} for {category}: expected one of {part_names}")
        s = _part_solid(part).as_original()
        solids.append(s)
        ids.append(s.original_id())
        labels.append(part_names.index(name))
    # simplify() at the solid's own tolerance (~1e-13) only drops degenerate
    # (zero-area) triangles that the boolean can leave; vertices stay a subset.
    union = mf.Manifold.batch_boolean(solids, mf.OpType.Add).simplify()
    out = union.to_mesh64()
    verts = np.asarray(out.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(out.tri_verts, dtype=np.int64)
    run_index = np.asarray(out.run_index, dtype=np.int64) // 3
    run_id = np.asarray(out.run_original_id, dtype=np.int64)
    face_labels = np.empty(len(faces), dtype=np.int64)
    id_to_label = dict(zip(ids, labels))
    for k, oid in enumerate(run_id):
        face_labels[run_index[k]:run_index[k + 1]] = id_to_label[int(oid)]

    lo, hi = verts.min(axis=0), verts.max(axis=0)
    centre = (lo + hi) / 2.0
    scale = 1.0 / np.linalg.norm(hi - lo)
    verts = (verts - centre) * scale
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if union.decompose().__len__() != 1:
        raise ValueError(f"{category} seed {seed}: parts do not form one connected solid")

    def transformed(solid):
        planes = convex_planes(solid)
        # n.x <= d  with x = (y/scale) + centre  ->  n.y <= (d - n.centre) * scale
        return np.concatenate([planes[:, :3], ((planes[:, 3] - planes[:, :3] @ centre) * scale)[:, None]], 1)

    pieces, holes = [], []
    for name, part in parts.items():
        lab = part_names.index(name)
        pieces += [(lab, transformed(s)) for s in part.pieces]
        holes += [(lab, transformed(s)) for s in part.holes]
    return LabeledShape(mesh=mesh, face_labels=face_labels, part_names=part_names,
                        category=category, seed=int(seed), style=dict(style),
                        params={k: float(v) for k, v in params.items()}, family=str(family),
                        _pieces=pieces, _holes=holes)
