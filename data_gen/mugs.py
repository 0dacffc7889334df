"""Procedural mugs: a hollow body of revolution and a handle on its +x side.

Generator units are metres, y is up, the body's axis is the y axis and its
floor stands on y = 0.  The body is ``outer - cavity``, both convex solids of
revolution (the barrel's radius profile is a downward parabola, concave in
y, so its hull is exact).  The cavity starts at the floor and runs past the
rim, which leaves the top open.  The handle is a tube (a chain of capsules)
in the x-y plane whose two ends sink into the wall; a copy of the cavity,
widened by a third of the wall, is subtracted from it so that it never
reaches into the cup and its faces never touch the inner wall.

Design families (:data:`FAMILIES`, :data:`FAMILY_BUILDERS`; opt-in, each with
its own random stream, the classic generator above untouched):

* ``classic``: :func:`mug_parts`;
* ``rimmed``: straight or tapered bodies with a beaded lip ring at the rim,
  a foot ring (with a recess underneath), or both;
* ``conical``: strongly tapered bodies (one radius 45-70 % of the other),
  widening or narrowing upwards;
* ``bowl``: wider than tall, a curved (line-to-quarter-sine) profile,
  optional foot ring, a small loop or ear handle near the rim;
* ``slanted_handle``: handles whose connectors leave the wall at a slant
  (down from the top joint, up from the bottom one, or both);
* ``top_handle``: one joint only, near the rim: a flat tab (with or without
  a hole) or a hook whose lower end is free;
* ``flat_handle``: flat straps of rectangular cross-section (loop, square
  or short ear), mitred at their bends.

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


# =========================================================================== families
#
# Opt-in design families (``generate("mug", seed, family=...)``), each drawn
# from its own random generator: the classic generator above is untouched.
# A family picks its styles, then draws all of its dimensions in the order
# of its table; ``params`` holds every drawn dimension.  Bodies are solids
# of revolution given by a concave radius profile ``(ys, rs)`` (the rim at
# ``ys[-1]``), the cavity is that profile moved in by the wall, and the
# handle is kept out of the cavity widened by a third of the wall, as for
# classic mugs.

#: Mug design families; ``"classic"`` is :func:`mug_parts`.
FAMILIES = ("classic", "rimmed", "conical", "bowl", "slanted_handle", "top_handle", "flat_handle")

_HANDLE_DIMS = [("handle_radius", 0.005, 0.009), ("handle_top", 0.70, 0.86), ("handle_span", 0.45, 0.62),
                ("handle_reach", 0.025, 0.042)]


def _draw_table(rng, table):
    return {name: lo + (hi - lo) * rng.random() for name, lo, hi in table}


class _Body:
    """A body of revolution: outer radius function, wall, floor height, extra pieces and holes.

    ``radius_fn(y)`` is the (concave) outer radius on ``[y0, rim]``; the
    outer solid and the cavity sample it at ``rings`` heights each, as the
    classic generator does (the cavity from the floor to the rim, then on
    along its tangent).
    """

    def __init__(self, radius_fn, y0, rim, rings, wall, floor_y, pieces=(), holes=()):
        self.radius_fn, self.y0, self.rim, self.rings = radius_fn, float(y0), float(rim), int(rings)
        self.wall, self.floor_y = wall, floor_y
        self.extra, self.holes = list(pieces), list(holes)

    def radius(self, y):
        """Outer radius at heights ``y``."""
        return self.radius_fn(np.asarray(y, dtype=np.float64))

    def _revolved(self, y0, offset, extend=0.0):
        ys = np.linspace(y0, self.rim, self.rings)
        rs = self.radius(ys) - offset
        if extend > 0:  # continue along the tangent at the rim (keeps the profile concave)
            eps = 1e-4 * (self.rim - self.y0)
            slope = (self.radius(self.rim) - self.radius(self.rim - eps)) / eps
            ys = np.append(ys, self.rim + extend)
            rs = np.append(rs, rs[-1] + slope * extend)
        return pr.revolve(ys, rs, segments=BODY_SEGMENTS)

    def cavity(self, widen=0.0):
        return self._revolved(self.floor_y, self.wall - widen, extend=_RIM_EXTRA)

    def part(self):
        return Part([self._revolved(self.y0, 0.0)] + self.extra, holes=[self.cavity()] + self.holes)

    def handle_hole(self):
        return self.cavity(widen=self.wall / 3.0)


def _linear_body(y0, rim, r0, r1, wall, floor_y):
    def radius(y):
        return r0 + (r1 - r0) * (y - y0) / (rim - y0)
    return _Body(radius, y0, rim, 2, wall, floor_y)


def _classic_body(style, d):
    """A classic straight/tapered/barrel body as a :class:`_Body` (the same solids)."""
    rings = 2 if style in ("straight", "tapered") else _RINGS
    return _Body(lambda y: outer_radius(style, d, y), 0.0, d["height"], rings, d["wall"], d["floor"])


def _foot_ring(body, d):
    """Lift the body onto a foot ring: a short cylinder with a recess underneath."""
    fh = d["foot_height"]
    rf = d["foot_inset"] * float(body.radius(fh))
    body.extra.append(pr.cylinder((0.0, 0.0, 0.0), (0.0, fh + 0.002, 0.0), rf, segments=BODY_SEGMENTS))
    body.holes.append(pr.cylinder((0.0, -0.001, 0.0), (0.0, 0.7 * fh, 0.0), rf - d["foot_wall"],
                                  segments=BODY_SEGMENTS))


def _loop_path(body, y_bot, y_top, reach, square=False):
    """Classic loop/square handle path from the wall at ``y_top`` to the wall at ``y_bot``."""
    ys = np.linspace(y_bot, y_top, 17)
    x0 = float(body.radius(ys).max())  # clear the wall between the ends
    w = body.wall
    yc, b = 0.5 * (y_top + y_bot), 0.5 * (y_top - y_bot)
    if square:
        mid = [(x0 + reach, y_top), (x0 + reach, y_bot)]
    else:
        phi = np.linspace(0.5 * np.pi, -0.5 * np.pi, 11)[1:-1]
        mid = [(x0 + reach * np.cos(p), yc + b * np.sin(p)) for p in phi]
    path = [(float(body.radius(y_top)) - 0.5 * w, y_top), (x0, y_top)] + mid + \
           [(x0, y_bot), (float(body.radius(y_bot)) - 0.5 * w, y_bot)]
    return np.array([(x, y, 0.0) for x, y in path])


def _handle_range(body, d, top_limit):
    rh = d["handle_radius"]
    height = body.rim - body.y0
    y_top = min(body.y0 + d["handle_top"] * height, top_limit - 1.5 * rh - body.wall)
    y_bot = max(y_top - d["handle_span"] * height, body.y0 + rh + 0.1 * height, body.floor_y)
    return y_bot, y_top


def _tube_handle(body, path, rh):
    return Part(pr.tube(path, rh, segments=20), holes=[body.handle_hole()])


# --------------------------------------------------------------------------- (a) rims and foot rings

_RIMMED_STYLES = {"body": {"straight": 0.5, "tapered": 0.5}, "ring": {"lip": 0.4, "foot": 0.25, "both": 0.35},
                  "handle": {"loop": 0.5, "square": 0.5}}
_RIMMED_TABLE = [("height", 0.08, 0.12), ("radius", 0.035, 0.055), ("wall", 0.004, 0.007),
                 ("floor", 0.006, 0.012), ("taper", 0.72, 0.9), ("lip_out", 0.002, 0.005),
                 ("lip_height", 0.005, 0.010), ("lip_up", 0.0005, 0.0015), ("foot_height", 0.005, 0.011),
                 ("foot_inset", 0.75, 0.9), ("foot_wall", 0.003, 0.006)] + _HANDLE_DIMS


def _rimmed(rng):
    """A lip ring at the rim and/or a foot ring."""
    style = {k: _pick(rng, v) for k, v in _RIMMED_STYLES.items()}
    d = _draw_table(rng, _RIMMED_TABLE)
    foot = style["ring"] in ("foot", "both")
    lip = style["ring"] in ("lip", "both")
    y0 = d["foot_height"] if foot else 0.0
    H, r = y0 + d["height"], d["radius"]
    r0 = r * (d["taper"] if style["body"] == "tapered" else 1.0)
    body = _linear_body(y0, H, r0, r, d["wall"], y0 + d["floor"])
    if foot:
        _foot_ring(body, d)
    top_limit = H
    if lip:
        lo, lh = d["lip_out"], d["lip_height"]
        body.extra.append(pr.revolve([H - lh, H - 0.4 * lh, H + d["lip_up"]],
                                     [r + 0.3 * lo, r + lo, r + 0.5 * lo], segments=BODY_SEGMENTS))
        top_limit = H - lh
    y_bot, y_top = _handle_range(body, d, top_limit)
    path = _loop_path(body, y_bot, y_top, d["handle_reach"], square=style["handle"] == "square")
    return {"body": body.part(), "handle": _tube_handle(body, path, d["handle_radius"])}, style, d


# --------------------------------------------------------------------------- (b) conical bodies

_CONICAL_STYLES = {"taper": {"widening": 0.5, "narrowing": 0.5}, "handle": {"loop": 0.5, "square": 0.5}}
_CONICAL_TABLE = [("height", 0.08, 0.13), ("radius", 0.038, 0.058), ("ratio", 0.45, 0.7),
                  ("wall", 0.004, 0.007), ("floor", 0.006, 0.012)] + _HANDLE_DIMS


def _conical(rng):
    """A strongly tapered (conical) body."""
    style = {k: _pick(rng, v) for k, v in _CONICAL_STYLES.items()}
    d = _draw_table(rng, _CONICAL_TABLE)
    big, small = d["radius"], d["ratio"] * d["radius"]
    rs = [small, big] if style["taper"] == "widening" else [big, small]
    body = _linear_body(0.0, d["height"], rs[0], rs[1], d["wall"], d["floor"])
    y_bot, y_top = _handle_range(body, d, d["height"])
    path = _loop_path(body, y_bot, y_top, d["handle_reach"], square=style["handle"] == "square")
    return {"body": body.part(), "handle": _tube_handle(body, path, d["handle_radius"])}, style, d


# --------------------------------------------------------------------------- (c) bowls

_BOWL_STYLES = {"foot": {"none": 0.5, "ring": 0.5}, "handle": {"loop": 0.6, "ear": 0.4}}
_BOWL_TABLE = [("height", 0.05, 0.075), ("radius", 0.055, 0.075), ("base", 0.45, 0.65),
               ("curve", 0.6, 1.0), ("wall", 0.004, 0.007), ("floor", 0.006, 0.01),
               ("foot_height", 0.004, 0.009), ("foot_inset", 0.75, 0.9), ("foot_wall", 0.003, 0.006),
               ("handle_radius", 0.005, 0.008), ("handle_top", 0.72, 0.86), ("handle_span", 0.4, 0.55),
               ("handle_reach", 0.02, 0.034)]


def _bowl(rng):
    """A bowl: wider than tall, curved profile."""
    style = {k: _pick(rng, v) for k, v in _BOWL_STYLES.items()}
    d = _draw_table(rng, _BOWL_TABLE)
    foot = style["foot"] == "ring"
    y0 = d["foot_height"] if foot else 0.0
    H, R = y0 + d["height"], d["radius"]
    r0 = d["base"] * R
    def radius(y):
        # a blend of a line and a quarter sine: concave, steepest at the foot
        u = (y - y0) / d["height"]
        return r0 + (R - r0) * ((1 - d["curve"]) * u + d["curve"] * np.sin(0.5 * np.pi * u))
    body = _Body(radius, y0, H, _RINGS, d["wall"], y0 + d["floor"])
    if foot:
        _foot_ring(body, d)
    y_bot, y_top = _handle_range(body, d, H)
    reach = d["handle_reach"] * (0.7 if style["handle"] == "ear" else 1.0)
    path = _loop_path(body, y_bot, y_top, reach)
    return {"body": body.part(), "handle": _tube_handle(body, path, d["handle_radius"])}, style, d


# --------------------------------------------------------------------------- (d) slanted handles

_SLANTED_STYLES = {"body": dict(BODY_STYLES), "slant": {"down": 0.5, "up": 0.25, "both": 0.25}}
_SLANTED_TABLE = [name_range for name_range in _RANGES if name_range[0] in
                  ("height", "radius", "wall", "floor", "taper", "bulge", "handle_radius")] + \
                 [("handle_top", 0.78, 0.9), ("handle_span", 0.5, 0.68), ("handle_reach", 0.028, 0.045),
                  ("slant_angle", np.radians(25.0), np.radians(50.0)), ("rake", -0.35, 0.35)]


def _slanted(rng):
    """A handle whose connectors meet the wall at a slant."""
    style = {k: _pick(rng, v) for k, v in _SLANTED_STYLES.items()}
    d = _draw_table(rng, _SLANTED_TABLE)
    body = _classic_body(style["body"], d)
    rh, w = d["handle_radius"], d["wall"]
    y_bot, y_top = _handle_range(body, d, d["height"])
    x0 = float(body.radius(np.linspace(y_bot, y_top, 17)).max())
    reach = d["handle_reach"]
    top_reach, bot_reach = reach * (1 + d["rake"]), reach * (1 - d["rake"])
    span = y_top - y_bot
    tan = np.tan(d["slant_angle"])
    # connectors leave the wall at a slant: "down" drops from the top joint,
    # "up" rises from the bottom joint, "both" does both
    drop = min(top_reach * tan, 0.35 * span) if style["slant"] in ("down", "both") else 0.0
    rise = min(bot_reach * tan, 0.35 * span) if style["slant"] in ("up", "both") else 0.0
    path = [(float(body.radius(y_top)) - 0.5 * w, y_top), (x0 + top_reach, y_top - drop),
            (x0 + bot_reach, y_bot + rise), (float(body.radius(y_bot)) - 0.5 * w, y_bot)]
    path = np.array([(x, y, 0.0) for x, y in path])
    return {"body": body.part(), "handle": _tube_handle(body, path, rh)}, style, d


# --------------------------------------------------------------------------- (e) one joint at the top

_TOP_STYLES = {"body": dict(BODY_STYLES), "handle": {"tab": 0.35, "tab_hole": 0.3, "hook": 0.35}}
_TOP_TABLE = [name_range for name_range in _RANGES if name_range[0] in
              ("height", "radius", "wall", "floor", "taper", "bulge", "handle_radius")] + \
             [("tab_length", 0.024, 0.038), ("tab_width", 0.026, 0.04), ("tab_thickness", 0.005, 0.008),
              ("tab_round", 0.3, 1.0), ("tab_drop", 0.002, 0.008), ("hole_radius", 0.22, 0.32),
              ("hook_reach", 0.026, 0.04), ("hook_drop", 0.35, 0.55)]


def _top_handle(rng):
    """A handle with one joint near the rim: a tab or a hook."""
    style = {k: _pick(rng, v) for k, v in _TOP_STYLES.items()}
    d = _draw_table(rng, _TOP_TABLE)
    body = _classic_body(style["body"], d)
    H, w = d["height"], d["wall"]
    if style["handle"] in ("tab", "tab_hole"):
        th, L, W = d["tab_thickness"], d["tab_length"], d["tab_width"]
        y1 = H - d["tab_drop"]
        y0 = y1 - th
        r_in = float(body.radius(np.array([y0, y1])).min()) - 0.5 * w
        r_out = float(body.radius(np.array([y0, y1])).max()) + L
        size = (r_out - r_in, th, W)
        radius = d["tab_round"] * 0.5 * min(L, W)
        tab = pr.rounded_box(size, radius, (0.5 * (r_in + r_out), 0.5 * (y0 + y1), 0.0), corners=(0, 1, 1, 0))
        holes = [body.handle_hole()]
        if style["handle"] == "tab_hole":
            xc = r_out - max(radius, 0.5 * W)
            hr = d["hole_radius"] * min(L, W)
            xc = min(xc, r_out - hr - 0.004)
            xc = max(xc, r_out - L + hr + 0.004)
            holes.append(pr.cylinder((xc, y0 - 0.001, 0.0), (xc, y1 + 0.001, 0.0), hr, segments=24))
        handle = Part([tab], holes=holes)
    else:
        rh = d["handle_radius"]
        y_top = H - 1.5 * rh - w
        D, R = d["hook_drop"] * H, d["hook_reach"]
        x0 = float(body.radius(np.linspace(y_top - D - 2 * rh, y_top, 17)).max())
        xc = x0 + rh + 0.004  # the free end stays clear of the wall
        phi = np.linspace(0.5 * np.pi, -0.5 * np.pi, 11)
        # a hook: the right half of an ellipse from the top joint, its lower end free
        path = [(float(body.radius(y_top)) - 0.5 * w, y_top)] + \
               [(xc + (R - rh - 0.004) * np.cos(p), y_top - 0.5 * D + 0.5 * D * np.sin(p)) for p in phi]
        handle = _tube_handle(body, np.array([(x, y, 0.0) for x, y in path]), rh)
    return {"body": body.part(), "handle": handle}, style, d


# --------------------------------------------------------------------------- (f) flat handles

_FLAT_STYLES = {"body": dict(BODY_STYLES), "handle": {"loop": 0.4, "square": 0.35, "ear": 0.25}}
_FLAT_TABLE = [name_range for name_range in _RANGES if name_range[0] in
               ("height", "radius", "wall", "floor", "taper", "bulge")] + \
              [("strap_width", 0.012, 0.024), ("strap_thickness", 0.004, 0.008), ("handle_top", 0.72, 0.86),
               ("handle_span", 0.45, 0.62), ("handle_reach", 0.025, 0.042)]


def _strap(path, thickness, width):
    """A flat strap along a planar (x-y) polyline: mitred rectangular sections, hulled pairwise."""
    p = np.asarray(path, dtype=np.float64)[:, :2]
    n = len(p)
    sections = []
    for i in range(n):
        d_in = p[i] - p[i - 1] if i > 0 else p[1] - p[0]
        d_out = p[i + 1] - p[i] if i < n - 1 else p[-1] - p[-2]
        d_in, d_out = d_in / np.linalg.norm(d_in), d_out / np.linalg.norm(d_out)
        t = d_in + d_out
        t /= np.linalg.norm(t)
        normal = np.array([-t[1], t[0]]) / max(float(t @ d_in), 0.3)  # mitre: keep the thickness
        sec = [(*(p[i] + s * 0.5 * thickness * normal), zs * 0.5 * width) for s in (-1, 1) for zs in (-1, 1)]
        sections.append(np.array(sec))
    return [pr.hull(np.concatenate([sections[i], sections[i + 1]])) for i in range(n - 1)]


def _flat_handle(rng):
    """A flat strap handle of rectangular cross-section."""
    style = {k: _pick(rng, v) for k, v in _FLAT_STYLES.items()}
    d = _draw_table(rng, _FLAT_TABLE)
    body = _classic_body(style["body"], d)
    T, W = d["strap_thickness"], d["strap_width"]
    H = d["height"]
    span = d["handle_span"] * (0.6 if style["handle"] == "ear" else 1.0)
    y_top = min(d["handle_top"] * H, H - T - body.wall)
    y_bot = max(y_top - span * H, 0.5 * T + 0.1 * H)
    reach = d["handle_reach"] * (0.8 if style["handle"] == "ear" else 1.0)
    path = _loop_path(body, y_bot, y_top, reach, square=style["handle"] == "square")
    # sink the ends to the inner wall: the widened cavity trims them inside the wall
    path[0, 0] = float(body.radius(y_top)) - body.wall
    path[-1, 0] = float(body.radius(y_bot)) - body.wall
    handle = Part(_strap(path, T, W), holes=[body.handle_hole()])
    return {"body": body.part(), "handle": handle}, style, d


#: The builder of each family but "classic": ``rng -> (parts, style, dimensions)``.
FAMILY_BUILDERS = {"rimmed": _rimmed, "conical": _conical, "bowl": _bowl, "slanted_handle": _slanted,
                   "top_handle": _top_handle, "flat_handle": _flat_handle}
