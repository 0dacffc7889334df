"""Light field distance (Chen et al. 2003, "On visual similarity based 3D model retrieval").

Two shapes look alike when their silhouettes, seen from many directions,
look alike. The paper's tables report this *light field distance* (LFD) next
to the Chamfer distance; this module computes it from scratch.

How it works, top to bottom

1. :func:`normalize_for_views`: the mesh is centred on its surface centroid
   and scaled so that its farthest vertex lies on the unit sphere (the
   distance ignores position and size).
2. :func:`dodecahedron_views`: cameras sit on the 20 vertices of a regular
   dodecahedron. Opposite vertices see mirrored silhouettes, whose
   descriptors are equal, so 10 views are enough. :func:`view_permutations`
   lists, for each of the 60 rotations of the dodecahedron, where these
   10 views go (computed from the vertex coordinates).
3. :func:`camera_rotations`: 10 differently rotated dodecahedra give 10
   *light field descriptors* per shape (100 silhouettes in all).
4. :func:`render_silhouettes`: flat black mesh on white, orthographic
   projection, off-screen with PyVista (one plotter per mesh, the camera moves).
5. :func:`zernike_descriptor` (35 Zernike moment magnitudes, orders 1 to 10)
   and :func:`fourier_descriptor` (10 Fourier magnitudes of the contour's
   centroid distance) describe each silhouette.
6. :func:`light_field_distance`: for two light field descriptors, the L1
   distance of the per-view descriptors summed over the 10 views, minimised
   over the 60 rotations of the dodecahedron; for two shapes, the minimum
   over the 10 x 10 pairs of their light field descriptors.

Where this differs from Chen et al. (2003)

* Coefficients stay float64; the original quantises each to 8 bits and sums
  looked-up byte differences, so its numbers (the paper's ~200-3000) are on
  another scale than ours: compare values of this module with each other only.
* The 10 camera rotations are a seeded random set (the first is the
  identity), not the original's precomputed, evenly spread set.
* Only the two descriptors of the paper's text, Zernike moments and Fourier
  descriptors, summed 1:1 (:data:`FOURIER_WEIGHT`; at the best alignment of
  two different chairs the Fourier part is about a quarter of the total).
  The authors' released code is said to use an angular radial transform
  and further terms (eccentricity, circularity) instead; not reproduced.
* Silhouettes are 128 x 128 (the original used larger images); the Zernike
  unit disk is the projection of the normalising sphere, the same for every
  view, with no per-image re-centring or re-scaling.

>>> import trimesh
>>> from coalesce_lite.lightfield import light_field_descriptor, light_field_distance
>>> box = light_field_descriptor(trimesh.creation.box())
>>> box.zernike.shape, box.fourier.shape
((10, 10, 35), (10, 10, 10))
>>> light_field_distance(box, box)
0.0
"""
from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

import numpy as np
import trimesh

from ._checks import check_mesh, check_positive_int, check_seed
from .settings import N_LFD_ROTATIONS

__all__ = ["LightFieldDescriptor", "light_field_descriptor", "light_field_distance",
           "normalize_for_views", "dodecahedron_vertices", "dodecahedron_views",
           "dodecahedron_rotations", "view_permutations", "camera_rotations",
           "render_silhouettes", "zernike_descriptor", "fourier_descriptor",
           "N_VIEWS", "N_ROTATIONS", "ZERNIKE_ORDER", "N_FOURIER", "FOURIER_WEIGHT", "SIZE"]

N_VIEWS = 10            # one view per pair of opposite dodecahedron vertices
N_ROTATIONS = N_LFD_ROTATIONS   # rotated dodecahedra: light field descriptors per shape (10)
ZERNIKE_ORDER = 10      # Zernike moments up to this order: 35 magnitudes without Z_00
N_FOURIER = 10          # Fourier coefficients of the contour signature
FOURIER_WEIGHT = 1.0    # weight of the Fourier L1 term next to the Zernike L1 term
SIZE = 128              # silhouette side in pixels
_CONTOUR_SAMPLES = 128  # points of the resampled contour


@dataclass
class LightFieldDescriptor:
    """The light field descriptors of one shape (render once, compare often).

    Attributes
    ----------
    zernike : (R, 10, 35) float64
        Zernike moment magnitudes per camera rotation and view.
    fourier : (R, 10, 10) float64
        Fourier descriptors per camera rotation and view.
    silhouettes : (R, 10, S, S) bool
        The rendered silhouettes (True on the shape).
    rotations : (R, 3, 3) float64
        The camera rotations (:func:`camera_rotations`).
    """

    zernike: np.ndarray
    fourier: np.ndarray
    silhouettes: np.ndarray
    rotations: np.ndarray


# ----------------------------------------------------------------------------- geometry

def _as_mesh(mesh, name: str) -> trimesh.Trimesh:
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"{name} must be a trimesh.Trimesh, got {type(mesh).__name__}")
    return check_mesh(mesh, name)


def normalize_for_views(mesh) -> trimesh.Trimesh:
    """A copy of ``mesh`` centred on its surface centroid, farthest vertex at distance 1.

    The centroid is area weighted over the faces, so it moves with the mesh
    under any rotation (a bounding-box centre would not).

    Parameters
    ----------
    mesh : trimesh.Trimesh

    Returns
    -------
    trimesh.Trimesh
        Vertices (V, 3) float64 inside the closed unit ball.

    >>> import trimesh
    >>> m = normalize_for_views(trimesh.creation.box(extents=(2, 4, 6)))
    >>> round(float(abs(m.vertices).max(axis=0).max()), 3), round(float(m.vertices.mean()), 6)
    (0.802, 0.0)
    """
    mesh = _as_mesh(mesh, "mesh")
    area = mesh.area_faces
    if not np.isfinite(area.sum()) or area.sum() <= 0:
        raise ValueError("mesh has zero surface area: every face is degenerate")
    centre = (mesh.triangles_center * area[:, None]).sum(axis=0) / area.sum()
    v = mesh.vertices - centre
    radius = np.linalg.norm(v, axis=1).max()
    return trimesh.Trimesh(v / radius, mesh.faces.copy(), process=False)


def dodecahedron_vertices() -> np.ndarray:
    """The 20 vertices of a regular dodecahedron centred at the origin, on the unit sphere.

    Returns
    -------
    (20, 3) float64
    """
    phi = (1 + math.sqrt(5)) / 2
    cube = [(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    rest = []
    for a in (-1 / phi, 1 / phi):
        for b in (-phi, phi):
            rest += [(0, a, b), (a, b, 0), (b, 0, a)]
    v = np.array(cube + rest, dtype=np.float64)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def dodecahedron_views() -> np.ndarray:
    """The 10 camera directions: one vertex of each opposite pair of the dodecahedron.

    Returns
    -------
    (10, 3) float64
        Unit vectors; no two are opposite.
    """
    kept = []
    for v in dodecahedron_vertices():
        if not any(np.allclose(v, -k) for k in kept):
            kept.append(v)
    return np.array(kept)


def _frame(a, b):
    """Orthonormal frame (columns) from a direction ``a`` and a second vector ``b``."""
    e1 = a / np.linalg.norm(a)
    e2 = b - (b @ e1) * e1
    e2 /= np.linalg.norm(e2)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=1)


@functools.lru_cache(maxsize=1)
def _rotation_group() -> np.ndarray:
    verts = dodecahedron_vertices()
    d = np.linalg.norm(verts[:, None] - verts[None], axis=-1)
    edge = np.sort(d[0])[1]
    neighbours = [np.flatnonzero(np.isclose(row, edge)) for row in d]
    source = _frame(verts[0], verts[neighbours[0][0]])
    found = []
    for w in range(len(verts)):
        for m in neighbours[w]:
            rot = _frame(verts[w], verts[m]) @ source.T
            moved = verts @ rot.T
            if np.abs(moved[:, None] - verts[None]).sum(-1).min(axis=1).max() < 1e-9:
                found.append(rot)
    group = np.array(found)
    if len(group) != 60:  # the icosahedral rotation group has order 60
        raise RuntimeError(f"expected 60 rotations of the dodecahedron, found {len(group)}")
    return group


def dodecahedron_rotations() -> np.ndarray:
    """The 60 proper rotations mapping the dodecahedron onto itself (the first is the identity).

    Found from the geometry: a rotation is fixed by where it sends one vertex
    and one of its neighbours; each of the 20 x 3 candidates is kept when it
    maps every vertex onto a vertex.

    Returns
    -------
    (60, 3, 3) float64
    """
    group = _rotation_group().copy()
    first = np.argmin(np.abs(group - np.eye(3)).sum(axis=(1, 2)))
    return np.concatenate([group[first:first + 1], np.delete(group, first, axis=0)])


@functools.lru_cache(maxsize=1)
def _permutations() -> np.ndarray:
    views = dodecahedron_views()
    perms = []
    for rot in dodecahedron_rotations():
        cos = np.abs((views @ rot.T) @ views.T)  # |<R v_i, v_j>|: 1 where R v_i = +-v_j
        perm = cos.argmax(axis=1)
        if not np.allclose(cos[np.arange(N_VIEWS), perm], 1.0):
            raise RuntimeError("a dodecahedron rotation did not map the views onto views")
        perms.append(perm)
    return np.array(perms, dtype=np.int64)


def view_permutations() -> np.ndarray:
    """Where each of the 60 dodecahedron rotations sends the 10 views.

    Returns
    -------
    (60, 10) int64
        Row ``g`` is a permutation: rotation ``g`` takes view ``i`` to view
        ``perm[g, i]`` or to its opposite vertex. Row 0 is the identity.

    >>> p = view_permutations()
    >>> p.shape, len({tuple(r) for r in p}), bool((p[0] == range(10)).all())
    ((60, 10), 60, True)
    """
    return _permutations().copy()


def camera_rotations(n: int = N_ROTATIONS, seed: int = 0) -> np.ndarray:
    """Rotations of the camera dodecahedron, one per light field descriptor.

    Parameters
    ----------
    n : int
        How many (10 in Chen et al.).
    seed : int
        Seed of the random rotations after the first (the identity).

    Returns
    -------
    (n, 3, 3) float64
        Proper rotation matrices.
    """
    n = check_positive_int(n, "n")
    rng = np.random.default_rng(check_seed(seed))
    rots = [np.eye(3)]
    while len(rots) < n:
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))        # uniform (Haar) orthogonal matrix
        if np.linalg.det(q) < 0:
            q[:, 0] = -q[:, 0]
        rots.append(q)
    return np.array(rots)


# ----------------------------------------------------------------------------- rendering

def _up_vector(direction):
    axis = np.eye(3)[np.argmin(np.abs(direction))]
    up = axis - (axis @ direction) * direction
    return up / np.linalg.norm(up)


def render_silhouettes(mesh, directions, size: int = SIZE) -> np.ndarray:
    """Orthographic silhouettes of a normalised mesh, one per viewing direction.

    The camera looks at the origin from ``3 * direction``; the image spans
    [-1, 1] x [-1, 1], so a mesh inside the unit ball is never cut off.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Already inside the unit ball (:func:`normalize_for_views`).
    directions : (K, 3) array_like
        Unit viewing directions (from the origin towards the camera).
    size : int
        Image side in pixels.

    Returns
    -------
    (K, size, size) bool
        True where the mesh covers the pixel.
    """
    mesh = _as_mesh(mesh, "mesh")
    size = check_positive_int(size, "size", minimum=16, maximum=1024)
    dirs = np.asarray(directions, dtype=np.float64)
    if dirs.ndim != 2 or dirs.shape[1] != 3 or not np.all(np.isfinite(dirs)):
        raise ValueError(f"directions must be a finite (K, 3) array, got shape {dirs.shape}")
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    faces = np.hstack([np.full((len(mesh.faces), 1), 3), mesh.faces]).ravel()
    plotter = pv.Plotter(off_screen=True, window_size=(size, size))
    try:
        plotter.ren_win.SetMultiSamples(0)       # hard edges: a pixel is in or out
        plotter.set_background("white")
        plotter.add_mesh(pv.PolyData(np.asarray(mesh.vertices), faces), color="black",
                         lighting=False, show_edges=False)
        plotter.enable_parallel_projection()
        camera = plotter.camera
        out = np.empty((len(dirs), size, size), dtype=bool)
        for k, d in enumerate(dirs):
            camera.focal_point = (0.0, 0.0, 0.0)
            camera.position = tuple(3.0 * d)
            camera.up = tuple(_up_vector(d))
            camera.parallel_scale = 1.0
            camera.clipping_range = (0.5, 5.5)
            plotter.render()
            image = plotter.screenshot(return_img=True)
            out[k] = image[..., :3].min(axis=-1) < 128
    finally:
        plotter.close()
    return out


# ----------------------------------------------------------------------------- descriptors

def _zernike_indices(order: int):
    return [(n, m) for n in range(order + 1) for m in range(n % 2, n + 1, 2)]


@functools.lru_cache(maxsize=4)
def _zernike_basis(size: int, order: int) -> np.ndarray:
    """Conjugate Zernike polynomials on the pixel centres of the unit disk, times (n+1)/pi dA."""
    c = (np.arange(size) + 0.5 - size / 2) / (size / 2)
    x, y = np.meshgrid(c, -c)
    rho, theta = np.hypot(x, y), np.arctan2(y, x)
    inside = rho <= 1.0
    rows = []
    for n, m in _zernike_indices(order):
        radial = np.zeros_like(rho)
        for k in range((n - m) // 2 + 1):
            coef = ((-1) ** k * math.factorial(n - k)
                    / (math.factorial(k) * math.factorial((n + m) // 2 - k) * math.factorial((n - m) // 2 - k)))
            radial += coef * rho ** (n - 2 * k)
        v = radial * np.exp(-1j * m * theta) * inside
        rows.append((n + 1) / math.pi * (2 / size) ** 2 * v.ravel())
    return np.array(rows)


def _images(silhouettes):
    s = np.asarray(silhouettes)
    if s.ndim == 2:
        s = s[None]
    if s.ndim != 3 or s.shape[1] != s.shape[2] or s.shape[1] < 16:
        raise ValueError(f"silhouettes must be (K, S, S) images with S >= 16, got shape {s.shape}")
    return s.astype(bool)


def zernike_descriptor(silhouettes, order: int = ZERNIKE_ORDER) -> np.ndarray:
    """Magnitudes of the Zernike moments of binary images on their inscribed unit disk.

    ``|Z_nm|`` for ``1 <= n <= order``, ``0 <= m <= n``, ``n - m`` even
    (35 values for order 10; ``Z_00``, the area, is left out as in Chen et
    al.). Magnitudes do not change when the image is rotated or mirrored.

    Parameters
    ----------
    silhouettes : (K, S, S) or (S, S) bool array_like
    order : int

    Returns
    -------
    (K, n_moments) float64
    """
    images = _images(silhouettes)
    order = check_positive_int(order, "order", maximum=20)
    basis = _zernike_basis(images.shape[1], order)
    moments = images.reshape(len(images), -1).astype(np.float64) @ basis.T
    return np.abs(moments[:, 1:])


def _contour_signature(image) -> np.ndarray:
    from skimage import measure

    contours = measure.find_contours(np.pad(image, 1).astype(np.float64), 0.5)
    if not contours:
        return np.zeros(_CONTOUR_SAMPLES)
    contour = max(contours, key=len)
    step = np.linalg.norm(np.diff(contour, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(step)])
    if len(contour) < 3 or arc[-1] <= 0:
        return np.zeros(_CONTOUR_SAMPLES)
    s = np.linspace(0.0, arc[-1], _CONTOUR_SAMPLES, endpoint=False)
    pts = np.stack([np.interp(s, arc, contour[:, 0]), np.interp(s, arc, contour[:, 1])], axis=1)
    centre = np.argwhere(image).mean(axis=0) + 1.0     # +1: the padding
    return np.linalg.norm(pts - centre, axis=1)


def fourier_descriptor(silhouettes, n: int = N_FOURIER) -> np.ndarray:
    """Fourier descriptors of each image's outer contour.

    The longest contour is resampled at 128 points evenly spaced along its
    length; the signature is the distance of each point to the silhouette's
    centroid; the descriptor is ``|F_k| / |F_0|`` for ``k = 1..n`` of its
    discrete Fourier transform (invariant to rotation, mirroring, scale and
    the contour's starting point). An empty image gives zeros.

    Parameters
    ----------
    silhouettes : (K, S, S) or (S, S) bool array_like
    n : int

    Returns
    -------
    (K, n) float64
    """
    images = _images(silhouettes)
    n = check_positive_int(n, "n", maximum=_CONTOUR_SAMPLES // 2 - 1)
    out = np.zeros((len(images), n))
    for k, image in enumerate(images):
        if not image.any():
            continue
        spectrum = np.abs(np.fft.fft(_contour_signature(image)))
        if spectrum[0] > 0:
            out[k] = spectrum[1:n + 1] / spectrum[0]
    return out


def light_field_descriptor(mesh, *, size: int = SIZE, n_rotations: int = N_ROTATIONS,
                           seed: int = 0) -> LightFieldDescriptor:
    """Render a mesh from 10 rotated dodecahedra and describe its 100 silhouettes.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Any non-empty mesh with finite vertices (need not be watertight).
    size : int
        Silhouette side in pixels.
    n_rotations : int
        Rotated dodecahedra (light field descriptors).
    seed : int
        Seed of the camera rotations; compare only descriptors made with the same one.

    Returns
    -------
    LightFieldDescriptor

    >>> import trimesh
    >>> d = light_field_descriptor(trimesh.creation.icosphere(2), n_rotations=2)
    >>> d.silhouettes.shape
    (2, 10, 128, 128)
    """
    mesh = normalize_for_views(_as_mesh(mesh, "mesh"))
    rotations = camera_rotations(n_rotations, seed)
    views = dodecahedron_views()
    directions = np.einsum("rij,vj->rvi", rotations, views).reshape(-1, 3)
    sil = render_silhouettes(mesh, directions, size)
    r = len(rotations)
    return LightFieldDescriptor(zernike=zernike_descriptor(sil).reshape(r, N_VIEWS, -1),
                                fourier=fourier_descriptor(sil).reshape(r, N_VIEWS, -1),
                                silhouettes=sil.reshape(r, N_VIEWS, size, size),
                                rotations=rotations)


def _descriptor(x, name: str) -> LightFieldDescriptor:
    if isinstance(x, LightFieldDescriptor):
        return x
    if isinstance(x, trimesh.Trimesh):
        return light_field_descriptor(x)
    raise ValueError(f"{name} must be a trimesh.Trimesh or a LightFieldDescriptor, got {type(x).__name__}")


def light_field_distance(a, b) -> float:
    """Light field distance between two shapes (0 for identical ones; lower is more alike).

    ``min over (i, j, g) of sum_v |Z_a[i, v] - Z_b[j, p_g(v)]|_1 + w |F_a[i, v] - F_b[j, p_g(v)]|_1``:
    ``i, j`` run over the light field descriptors of ``a`` and ``b`` (10 x 10
    rotated dodecahedra), ``g`` over the 60 rotations of the dodecahedron
    (:func:`view_permutations`), ``v`` over the 10 views; ``Z`` are Zernike
    and ``F`` Fourier descriptors, ``w`` is :data:`FOURIER_WEIGHT`.

    Parameters
    ----------
    a, b : trimesh.Trimesh or LightFieldDescriptor
        Meshes are rendered here (about 0.5-1 s each); pass descriptors from
        :func:`light_field_descriptor` to render each shape only once.

    Returns
    -------
    float
        Not on the scale of the paper's tables (see the module notes).
    """
    da, db = _descriptor(a, "a"), _descriptor(b, "b")
    if da.rotations.shape != db.rotations.shape or not np.allclose(da.rotations, db.rotations):
        raise ValueError("a and b were described with different camera rotations: "
                         "use the same n_rotations and seed for both")
    if da.silhouettes.shape != db.silhouettes.shape:
        raise ValueError(f"a and b have silhouettes of different sizes: {da.silhouettes.shape[-1]} "
                         f"and {db.silhouettes.shape[-1]} pixels")
    fa = np.concatenate([da.zernike, FOURIER_WEIGHT * da.fourier], axis=-1)   # (R, V, C)
    fb = np.concatenate([db.zernike, FOURIER_WEIGHT * db.fourier], axis=-1)
    cost = np.abs(fa[:, None, :, None] - fb[None, :, None, :]).sum(-1)      # (Ra, Rb, V, V)
    perms = _permutations()                                                   # (60, V)
    per_alignment = cost[:, :, np.arange(N_VIEWS)[None, :], perms].sum(-1)   # (Ra, Rb, 60)
    return float(per_alignment.min())
