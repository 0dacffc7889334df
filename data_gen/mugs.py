"""Procedural mugs: a hollow body of revolution and a handle on its +x side.

Generator units are metres, y is up, the body's axis is the y axis and its
floor stands on y = 0.  The body is ``outer - cavity``, both convex solids of
revolution (the barrel's radius profile is a downward parabola, concave in
y, so its hull is exact).  The cavity starts at the floor and runs past the
rim, which leaves the top open.  The handle is a tube (a chain of capsules)
in the x-y plane whose two ends sink into the wall; a copy of the cavity,
widened by a third of the wall, is subtracted from it so that it never
reaches into the cup and its faces never touch the inner wall.

>>> import numpy as np
>>> parts, style, params = mug_parts(np.random.default_rng(0))
>>> sorted(parts)
['body', 'handle']
"""
from __future__ import annotations

import numpy as np

from . import primitives as pr
from .solid import Part

__all__ = ["BODY_STYLES", "HANDLE_STYLES", "BODY_SEGMENTS", "mug_parts", "outer_radius",
           "cavity", "handle_hole", "generator_frame"]

BODY_STYLES = {"straight": 1 / 3, "tapered": 1 / 3, "barrel": 1 / 3}
HANDLE_STYLES = {"loop": 1 / 3, "square": 1 / 3, "ear": 1 / 3}
#: Sides of the body's polygonal cross-section.
BODY_SEGMENTS = 48
_RINGS = 9          # profile samples of a barrel body
_RIM_EXTRA = 0.01   # how far the cavity runs past the rim

_RANGES = [
    ("height", 0.08, 0.12), ("radius", 0.035, 0.055), ("wall", 0.004, 0.008),
    ("floor", 0.006, 0.014), ("taper", 0.70, 0.88), ("bulge", 0.78, 0.90),
    ("handle_radius", 0.005, 0.009), ("handle_top", 0.70, 0.86), ("handle_span", 0.45, 0.62),
    ("handle_reach", 0.025, 0.042), ("ear_span", 0.25, 0.34), ("ear_reach", 2.6, 3.8),
]
_USES = {
    "straight": [], "tapered": ["taper"], "barrel": ["bulge"],
    "loop": ["handle_span", "handle_reach"], "square": ["handle_span", "handle_reach"],
    "ear": ["ear_span", "ear_reach"],
}


def _pick(rng, options: dict) -> str:
    names = list(options)
    cumulative = np.cumsum(list(options.values()))
    return names[min(int(np.searchsorted(cumulative, rng.random() * cumulative[-1])), len(names) - 1)]


def outer_radius(style: str, params: dict, y):
    """Outer radius of the body at heights ``y`` (array_like, generator units)."""
    y = np.asarray(y, dtype=np.float64)
    r, height = params["radius"], params["height"]
    if style == "straight":
        return np.full_like(y, r)
    if style == "tapered":
        # narrow at the foot, widening linearly to the rim
        return r * (params["taper"] + (1.0 - params["taper"]) * y / height)
    if style == "barrel":
        # widest at mid height, ``bulge * radius`` at foot and rim
        u = 2.0 * y / height - 1.0
        return r * (1.0 - (1.0 - params["bulge"]) * u * u)
    raise ValueError(f"unknown body style {style!r}")


def _profile(style, params, y0, y1, offset):
    """Heights and radii ``outer_radius - offset`` of a concave profile on [y0, y1]."""
    n = 2 if style in ("straight", "tapered") else _RINGS
    ys = np.linspace(y0, y1, n)
    return ys, outer_radius(style, params, ys) - offset


def _revolved(style, params, y0, y1, offset, extend=0.0):
    ys, rs = _profile(style, params, y0, y1, offset)
    if extend > 0:  # continue along the tangent at y1 (keeps the profile concave)
        eps = 1e-4 * params["height"]
        slope = (outer_radius(style, params, y1) - outer_radius(style, params, y1 - eps)) / eps
        ys = np.append(ys, y1 + extend)
        rs = np.append(rs, rs[-1] + slope * extend)
    return pr.revolve(ys, rs, segments=BODY_SEGMENTS)


def cavity(style: str, params: dict, widen: float = 0.0):
    """The (convex) inside of the cup, from the floor to past the rim.

    ``widen`` grows it radially (the handle's hole uses ``wall / 3``).
    """
    return _revolved(style, params, params["floor"], params["height"], params["wall"] - widen,
                     extend=_RIM_EXTRA)


def handle_hole(style: str, params: dict):
    """What is cut from the handle: the cavity widened by a third of the wall."""
    return cavity(style, params, widen=params["wall"] / 3.0)


def generator_frame(shape):
    """Centre and scale of the normalisation of a generated mug.

    A mug spans y in [0, height] (the handle stays between floor and rim),
    its body's far side is at x = -max outer radius and it is symmetric in z,
    so the normalised mesh's bounds give the map back to generator units:
    ``normalised = (generator - centre) * scale``.

    Parameters
    ----------
    shape : LabeledShape
        A mug from :func:`data_gen.generate`.

    Returns
    -------
    centre : (3,) float64
        Bounding-box centre in generator units (metres).
    scale : float
        One over the generator-unit bounding-box diagonal.

    Examples
    --------
    >>> import data_gen
    >>> mug = data_gen.generate("mug", 0)
    >>> centre, scale = generator_frame(mug)
    >>> bool(abs(1 / scale - 0.17) < 0.1)  # a mug's diagonal is some 17 cm
    True
    """
    if shape.category != "mug":
        raise ValueError(f"generator_frame needs a mug, got a {shape.category}")
    lo, hi = shape.mesh.bounds
    params, body = shape.params, shape.style["body"]
    scale = (hi[1] - lo[1]) / params["height"]
    r_max = float(outer_radius(body, params, np.linspace(0.0, params["height"], 65)).max())
    centre = np.array([-r_max - lo[0] / scale, 0.5 * params["height"], 0.0])
    return centre, float(scale)


def _handle_path(style, body, params):
    height, wall, rh = params["height"], params["wall"], params["handle_radius"]
    y_top = min(params["handle_top"] * height, height - 1.5 * rh - wall)
    if style == "ear":
        y_bot = y_top - params["ear_span"] * height
        reach = params["ear_reach"] * rh  # in handle radii
    else:
        y_bot = y_top - params["handle_span"] * height
        reach = params["handle_reach"]
    y_bot = max(y_bot, rh + 0.1 * height)  # the handle stays above the floor
    ys = np.linspace(y_bot, y_top, 17)
    x0 = float(outer_radius(body, params, ys).max())  # clear the wall between the ends
    wall_top = float(outer_radius(body, params, y_top)) - 0.5 * wall
    wall_bot = float(outer_radius(body, params, y_bot)) - 0.5 * wall
    yc, b = 0.5 * (y_top + y_bot), 0.5 * (y_top - y_bot)
    if style == "square":
        mid = [(x0 + reach, y_top), (x0 + reach, y_bot)]
    else:  # loop and ear: half an ellipse
        phi = np.linspace(0.5 * np.pi, -0.5 * np.pi, 11)[1:-1]
        mid = [(x0 + reach * np.cos(p), yc + b * np.sin(p)) for p in phi]
    path = [(wall_top, y_top), (x0, y_top)] + mid + [(x0, y_bot), (wall_bot, y_bot)]
    return np.array([(x, y, 0.0) for x, y in path])


def mug_parts(rng):
    """Draw one mug.

    Parameters
    ----------
    rng : numpy.random.Generator

    Returns
    -------
    parts : dict of str to Part
        ``body`` (outer minus cavity) and ``handle`` (capsules minus the
        widened cavity).
    style : dict of str to str
        ``{"body": ..., "handle": ...}``.
    params : dict of str to float
        The dimensions (metres) that this mug uses.
    """
    style = {"body": _pick(rng, BODY_STYLES), "handle": _pick(rng, HANDLE_STYLES)}
    d = {name: lo + (hi - lo) * rng.random() for name, lo, hi in _RANGES}
    outer = _revolved(style["body"], d, 0.0, d["height"], 0.0)
    body = Part([outer], holes=[cavity(style["body"], d)])
    path = _handle_path(style["handle"], style["body"], d)
    handle = Part(pr.tube(path, d["handle_radius"], segments=20),
                  holes=[handle_hole(style["body"], d)])
    used = ["height", "radius", "wall", "floor", "handle_radius", "handle_top"]
    used += _USES[style["body"]] + _USES[style["handle"]]
    return {"body": body, "handle": handle}, style, {k: d[k] for k in used}
