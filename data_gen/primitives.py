"""Convex building blocks for the procedural generators.

Every function returns one *convex* :class:`manifold3d.Manifold` (or a list of
them), so that a part built as ``union(pieces) - union(holes)`` keeps an exact
inside test (see :mod:`data_gen.solid`).  Round things are polyhedra with
``segments`` sides around their axis; coordinates are in generator units with
y up.

>>> from data_gen import primitives as pr
>>> rod = pr.capsule((0, 0, 0), (0, 1, 0), 0.1)
>>> round(rod.volume(), 3)  # a bit less than pi r^2 h + 4/3 pi r^3 = 0.036
0.035
"""
from __future__ import annotations

from functools import lru_cache

import manifold3d as mf
import numpy as np

__all__ = ["SEGMENTS", "rotation", "box", "rounded_box", "hull", "cylinder", "capsule", "tube", "revolve"]

#: Default number of sides of round pieces.
SEGMENTS = 24


def rotation(axis, angle: float) -> np.ndarray:
    """Rotation matrix about ``axis`` by ``angle`` radians (right-handed).

    Returns
    -------
    R : (3, 3) float64
    """
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _frame(direction) -> np.ndarray:
    """Orthonormal (3, 3) matrix whose third column is ``direction``."""
    w = np.asarray(direction, dtype=np.float64)
    w = w / np.linalg.norm(w)
    helper = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(helper, w)
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    return np.stack([u, v, w], axis=1)


def hull(points) -> "mf.Manifold":
    """Convex hull of (N, 3) points (N >= 4, not coplanar)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    solid = mf.Manifold.hull_points(pts)
    if solid.is_empty():
        raise ValueError(f"hull of {len(pts)} points is empty: need 4 or more non-coplanar points")
    return solid


def box(size, center=(0.0, 0.0, 0.0), rot=None) -> "mf.Manifold":
    """Box of edge lengths ``size`` (3,) centred at ``center``, rotated by ``rot`` (3, 3).

    >>> round(box((1, 2, 3)).volume(), 6)
    6.0
    """
    size = np.asarray(size, dtype=np.float64)
    if size.shape != (3,) or np.any(size <= 0):
        raise ValueError(f"box size must be three positive lengths, got {size}")
    solid = mf.Manifold.cube(size.tolist(), center=True)
    r = np.eye(3) if rot is None else np.asarray(rot, dtype=np.float64)
    return solid.transform(np.concatenate([r, np.asarray(center, float).reshape(3, 1)], axis=1))


def rounded_box(size, radius: float, center=(0.0, 0.0, 0.0), rot=None, corners=(1, 1, 1, 1),
                segments: int = 8) -> "mf.Manifold":
    """Box whose four edges along its local y axis are rounded with ``radius``.

    Parameters
    ----------
    size : (3,) array_like
        Edge lengths along the local x, y, z axes.
    radius : float
        Corner radius, at most half of the x and z sizes.
    corners : four 0/1 flags
        Which corners (-x-z, +x-z, +x+z, -x+z) are rounded; the others stay square.
    segments : int
        Sides per quarter circle.

    >>> round(rounded_box((1, 1, 1), 0.5, segments=64).volume(), 2)  # a cylinder
    0.79
    """
    size = np.asarray(size, dtype=np.float64)
    if size.shape != (3,) or np.any(size <= 0):
        raise ValueError(f"rounded_box size must be three positive lengths, got {size}")
    if not 0 <= radius <= 0.5 * min(size[0], size[2]):
        raise ValueError(f"rounded_box radius {radius} must lie in [0, {0.5 * min(size[0], size[2])}]")
    hx, hy, hz = 0.5 * size
    outline = []
    for k, (sx, sz) in enumerate([(-1, -1), (1, -1), (1, 1), (-1, 1)]):
        if corners[k] and radius > 0:
            start = np.arctan2(sz, sx) - 0.25 * np.pi
            t = start + np.linspace(0.0, 0.5 * np.pi, segments + 1)
            cx, cz = sx * (hx - radius), sz * (hz - radius)
            outline += [(cx + radius * np.cos(a), cz + radius * np.sin(a)) for a in t]
        else:
            outline.append((sx * hx, sz * hz))
    outline = np.array(outline)
    pts = np.concatenate([np.stack([outline[:, 0], np.full(len(outline), y), outline[:, 1]], axis=1)
                          for y in (-hy, hy)])
    r = np.eye(3) if rot is None else np.asarray(rot, dtype=np.float64)
    return hull(pts @ r.T + np.asarray(center, dtype=np.float64))


def _circle(n: int) -> np.ndarray:
    """(n, 2) unit circle points, the first at angle 0 (so +-1 are extremes for even n)."""
    t = 2.0 * np.pi * np.arange(n) / n
    return np.stack([np.cos(t), np.sin(t)], axis=1)


def cylinder(a, b, radius: float, radius_b: float | None = None,
             segments: int = SEGMENTS) -> "mf.Manifold":
    """Cylinder (or frustum, when ``radius_b`` differs) from point ``a`` to ``b``.

    >>> round(cylinder((0, 0, 0), (0, 0, 1), 1.0, segments=64).volume(), 2)
    3.14
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    rb = radius if radius_b is None else radius_b
    if np.linalg.norm(b - a) <= 0 or radius <= 0 or rb <= 0:
        raise ValueError("cylinder needs two distinct end points and positive radii")
    f = _frame(b - a)
    ring = _circle(segments) @ f[:, :2].T
    return hull(np.concatenate([a + radius * ring, b + rb * ring]))


@lru_cache(maxsize=8)
def _hemisphere(segments: int, rings: int) -> np.ndarray:
    """Unit hemisphere points around +z (the pole included), in (M, 3)."""
    pts = [np.array([[0.0, 0.0, 1.0]])]
    circle = _circle(segments)
    for k in range(rings):
        phi = 0.5 * np.pi * k / rings  # 0 = equator
        pts.append(np.concatenate([np.cos(phi) * circle, np.full((segments, 1), np.sin(phi))], axis=1))
    return np.concatenate(pts)


def capsule(a, b, radius: float, segments: int = SEGMENTS) -> "mf.Manifold":
    """Capsule: the hull of two balls of ``radius`` centred at ``a`` and ``b``.

    The balls are polyhedral (``segments`` around the axis), aligned with the
    axis so that the cylindrical middle is a regular prism.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if radius <= 0:
        raise ValueError(f"capsule radius must be positive, got {radius}")
    d = b - a
    if np.linalg.norm(d) < 1e-12:
        d = np.array([0.0, 1.0, 0.0])
    f = _frame(d)
    cap = _hemisphere(segments, max(2, segments // 6)) @ f.T
    return hull(np.concatenate([b + radius * cap, a - radius * cap]))


def tube(points, radius: float, segments: int = SEGMENTS) -> list:
    """A tube along a polyline: one capsule per segment, (N-1) convex pieces.

    Parameters
    ----------
    points : (N, 3) array_like, N >= 2
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
        raise ValueError(f"tube needs an (N >= 2, 3) polyline, got shape {p.shape}")
    # Drop interior points where the path runs straight on: two collinear
    # capsules would share coplanar faces, which breed sliver triangles.
    keep = [0]
    for i in range(1, len(p) - 1):
        u, v = p[i] - p[keep[-1]], p[i + 1] - p[i]
        if np.linalg.norm(np.cross(u, v)) > 1e-9 * np.linalg.norm(u) * np.linalg.norm(v):
            keep.append(i)
    keep.append(len(p) - 1)
    p = p[keep]
    return [capsule(p[i], p[i + 1], radius, segments) for i in range(len(p) - 1)]


def revolve(heights, radii, segments: int = SEGMENTS, center=(0.0, 0.0, 0.0)) -> "mf.Manifold":
    """Solid of revolution about the vertical axis through ``center``.

    The radius profile ``radii[i]`` at height ``heights[i]`` (increasing)
    must be concave (no inward kinks), so that the convex hull of the rings is
    the solid of revolution itself.

    >>> round(revolve([0, 1], [1, 1], segments=64).volume(), 2)
    3.14
    """
    y = np.asarray(heights, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    if y.ndim != 1 or y.shape != r.shape or len(y) < 2 or np.any(np.diff(y) <= 0) or np.any(r < 0):
        raise ValueError("revolve needs increasing heights and as many non-negative radii")
    slopes = np.diff(r) / np.diff(y)
    if np.any(np.diff(slopes) > 1e-9 * max(1.0, np.abs(slopes).max())):
        raise ValueError("revolve profile must be concave (its slope may only decrease) to stay convex")
    circle = _circle(segments)
    c = np.asarray(center, dtype=np.float64)
    rings = [np.stack([ri * circle[:, 0], np.full(segments, yi), ri * circle[:, 1]], axis=1)
             for yi, ri in zip(y, r)]
    return hull(np.concatenate(rings) + c)
