"""Procedural chairs: seat, back, legs and (sometimes) arms from convex pieces.

Generator units are metres, y is up, the chair faces +z (its back is at -z).
Every random number is drawn from the given generator in one fixed order:
first the three style choices, then *all* continuous dimensions (also those
that the chosen styles do not use), so that a seed's dimensions do not depend
on its styles.  ``params`` keeps only the dimensions that the shape uses.

Design families (:data:`FAMILIES`, :data:`FAMILY_BUILDERS`; opt-in, each with
its own random stream, the classic generator above untouched):

* ``classic``: :func:`chair_parts`;
* ``spindle_back``: round back posts and spindles (or ladder slats between
  the posts) that go down into the seat's top face, under a crest rail;
  straight or splayed legs, sometimes arm rails on short posts;
* ``round_seat``: disc or rounded-front seats, flat, dished or cushioned
  (bevelled), four round legs (straight or splayed, optional ring
  stretcher); discs get a back bent along the seat's rim;
* ``stool``: three splayed legs, round or square seat, optional stretcher
  ring and low back;
* ``panel_legs``: two side panels (optionally with a window) or a closed box
  base (optionally on a recessed plinth);
* ``resting_arms``: arm rests whose supports (spindles, a side panel or a
  forward-leaning post) stand on the seat's top face;
* ``cantilever``: tube frames, cantilever (run under the seat, front
  upright, floor runner and floor bar) or closed sled loops.

>>> import numpy as np
>>> parts, style, params = chair_parts(np.random.default_rng(0))
>>> sorted(parts) == sorted(["seat", "back", "leg", "arm"]) or style["arms"] == "none"
True
"""
from __future__ import annotations

import numpy as np

from . import primitives as pr
from .solid import Part

__all__ = ["LEG_STYLES", "BACK_STYLES", "ARM_STYLES", "chair_parts"]

#: Style options and how often each is drawn; barred backs are the rare style.
LEG_STYLES = {"straight": 0.35, "splayed": 0.20, "pedestal": 0.25, "sled": 0.20}
BACK_STYLES = {"slab": 0.49, "frame": 0.38, "bars": 0.13}
ARM_STYLES = {"none": 0.50, "slab": 0.25, "posts": 0.25}

# (name, low, high): continuous dimensions, drawn uniformly in this order.
_RANGES = [
    ("seat_width", 0.40, 0.60), ("seat_depth", 0.38, 0.55), ("seat_height", 0.38, 0.50),
    ("seat_thickness", 0.03, 0.08), ("seat_corner", 0.0, 0.07),
    ("back_height", 0.30, 0.60), ("back_tilt", 0.0, np.radians(20.0)),
    ("back_thickness", 0.025, 0.06), ("back_width", 0.80, 0.96), ("back_corner", 0.0, 0.12),
    ("post_width", 0.03, 0.06), ("top_rail_height", 0.05, 0.12),
    ("bar_count", 3.0, 8.0), ("bar_thickness", 0.012, 0.025), ("bar_round", 0.0, 2.0),
    ("rail_count", 1.0, 4.0), ("rail_height", 0.02, 0.05),
    ("leg_thickness", 0.025, 0.055), ("leg_inset", 0.006, 0.05), ("leg_round", 0.0, 2.0),
    ("splay_angle", np.radians(6.0), np.radians(16.0)), ("leg_taper", 0.6, 1.0),
    ("column_radius", 0.025, 0.045), ("spoke_count", 4.0, 6.0), ("base_radius", 0.75, 1.05),
    ("hub_height", 0.05, 0.11),
    ("arm_height", 0.18, 0.28), ("arm_thickness", 0.03, 0.06), ("arm_length", 0.7, 1.0),
    ("arm_width", 0.04, 0.08), ("arm_post_radius", 0.012, 0.025),
]
# Dimensions that are whole numbers or on/off switches (floored after drawing).
_INTEGER = {"bar_count", "bar_round", "rail_count", "leg_round", "spoke_count"}

_USES = {
    "seat": ["seat_width", "seat_depth", "seat_height", "seat_thickness", "seat_corner"],
    "slab": ["back_height", "back_tilt", "back_thickness", "back_width", "back_corner"],
    "frame": ["back_height", "back_tilt", "back_thickness", "back_width", "post_width",
              "top_rail_height", "rail_count", "rail_height"],
    "bars": ["back_height", "back_tilt", "back_thickness", "back_width", "post_width",
             "top_rail_height", "bar_count", "bar_thickness", "bar_round"],
    "straight": ["leg_thickness", "leg_inset", "leg_round"],
    "splayed": ["leg_thickness", "leg_inset", "splay_angle", "leg_taper"],
    "pedestal": ["leg_thickness", "column_radius", "spoke_count", "base_radius", "hub_height"],
    "sled": ["leg_thickness", "leg_inset"],
    "none": [],
    "arm_slab": ["arm_height", "arm_thickness", "arm_length"],
    "arm_posts": ["arm_height", "arm_thickness", "arm_length", "arm_width", "arm_post_radius"],
}


def _pick(rng, options: dict) -> str:
    names = list(options)
    cumulative = np.cumsum(list(options.values()))
    return names[min(int(np.searchsorted(cumulative, rng.random() * cumulative[-1])), len(names) - 1)]


def _draw(rng) -> dict:
    d = {}
    for name, lo, hi in _RANGES:
        d[name] = lo + (hi - lo) * rng.random()
        if name in _INTEGER:
            d[name] = float(np.floor(d[name]))
    return d


def _constrain(d):
    """Clamp the few dimensions that depend on others (in place)."""
    d["leg_inset"] = max(d["leg_inset"], 0.35 * d["seat_corner"])  # legs stay under rounded corners
    d["bar_thickness"] = min(d["bar_thickness"], 0.9 * d["back_thickness"])
    # arms end below the top of the back
    d["arm_height"] = min(d["arm_height"], 0.8 * d["back_height"] * np.cos(d["back_tilt"]))
    return d


def _legs(style, d):
    w, dep, h, t = d["seat_width"], d["seat_depth"], d["seat_height"], d["seat_thickness"]
    lt, inset = d["leg_thickness"], d["leg_inset"]
    top = h - 0.5 * t  # leg tops end half-way into the seat
    cx, cz = 0.5 * w - inset - 0.5 * lt, 0.5 * dep - inset - 0.5 * lt
    corners = [(sx * cx, sz * cz, sx, sz) for sx in (-1, 1) for sz in (-1, 1)]
    pieces = []
    if style == "straight":
        for x, z, _, _ in corners:
            if d["leg_round"]:
                pieces.append(pr.cylinder((x, 0.0, z), (x, top, z), 0.5 * lt))
            else:
                pieces.append(pr.box((lt, top, lt), (x, 0.5 * top, z)))
    elif style == "splayed":
        reach = (h - t) * np.tan(d["splay_angle"])
        for x, z, sx, sz in corners:
            foot = (x + sx * reach, 0.0, z + sz * 0.8 * reach)
            pieces.append(pr.cylinder(foot, (x, top, z), 0.5 * lt * d["leg_taper"], 0.5 * lt))
    elif style == "pedestal":
        cr, hub = d["column_radius"], d["hub_height"]
        sr = 0.35 * lt + 0.006  # spoke radius
        radius = d["base_radius"] * 0.5 * max(w, dep)
        pieces.append(pr.cylinder((0.0, hub, 0.0), (0.0, top, 0.0), cr, segments=32))
        pieces.append(pr.cylinder((0.0, hub - 1.2 * sr, 0.0), (0.0, hub + 1.5 * sr, 0.0), 1.5 * cr,
                                  segments=32))
        plate = 0.035
        pieces.append(pr.box((0.45 * w, plate, 0.45 * dep), (0.0, h - t - 0.5 * plate + 0.01, 0.0)))
        n = int(d["spoke_count"])
        for k in range(n):
            a = 2.0 * np.pi * k / n
            foot = (radius * np.sin(a), sr, radius * np.cos(a))
            pieces.append(pr.capsule((0.0, hub, 0.0), foot, sr, segments=16))
    elif style == "sled":
        rr = 0.45 * lt  # tube radius
        x = 0.5 * w - 0.5 * inset - rr
        zf, zb = 0.5 * dep - inset - rr, -(0.5 * dep - inset - rr)
        up = h - t  # uprights end at the seat's underside, their balls inside the seat
        for sx in (-1, 1):
            path = [(sx * x, up, zf), (sx * x, rr, zf + 0.05), (sx * x, rr, zb - 0.03),
                    (sx * x, up, zb)]
            pieces += pr.tube(path, rr, segments=20)
    else:
        raise ValueError(f"unknown leg style {style!r}")
    return Part(pieces)


def _back_frame(d):
    """Pivot (3,), rotation (3, 3) and length of the back's tilted local frame."""
    dep, h, t, tb = d["seat_depth"], d["seat_height"], d["seat_thickness"], d["back_thickness"]
    # 6 mm in front of the seat's rear edge: no face of the back lies in the seat's rear plane
    pivot = np.array([0.0, h - 0.5 * t, -0.5 * dep + 0.5 * tb + 0.006])
    rot = pr.rotation((1.0, 0.0, 0.0), -d["back_tilt"])  # local +y leans towards -z
    return pivot, rot, d["back_height"] + 0.5 * t


def _back(style, d):
    pivot, rot, length = _back_frame(d)
    wb, tb = d["back_width"] * d["seat_width"], d["back_thickness"]

    def local_box(size, centre):
        return pr.box(size, pivot + rot @ np.asarray(centre, float), rot)

    def local_point(p):
        return pivot + rot @ np.asarray(p, float)

    if style == "slab":
        # a box rounded at its two top corners: swap local y and z for rounded_box
        swap = rot @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
        radius = min(d["back_corner"], 0.45 * wb, 0.45 * length)
        return Part([pr.rounded_box((wb, tb, length), radius, pivot + rot @ np.array([0, 0.5 * length, 0]),
                                    swap, corners=(0, 0, 1, 1))])
    # Side posts, 6 mm inside the ends of a slightly thicker top rail and ending
    # half-way into it, so that no two pieces share a face plane.
    pw, trh = d["post_width"], d["top_rail_height"]
    post_len = length - 0.5 * trh
    pieces = [local_box((pw, post_len, 0.9 * tb), (s * (0.5 * wb - 0.5 * pw - 0.006), 0.5 * post_len, 0.0))
              for s in (-1, 1)]
    pieces.append(local_box((wb, trh, tb), (0.0, length - 0.5 * trh, 0.0)))
    inner = wb - 2 * pw - 0.012
    if style == "frame":
        n, rh = int(d["rail_count"]), d["rail_height"]
        low, high = 0.5 * d["seat_thickness"], length - trh
        for k in range(n):
            s = low + (high - low) * (k + 1) / (n + 1)
            pieces.append(local_box((inner + pw, rh, 0.7 * tb), (0.0, s, 0.0)))
    elif style == "bars":
        n, bt = int(d["bar_count"]), d["bar_thickness"]
        for k in range(n):
            x = -0.5 * inner + inner * (k + 1) / (n + 1)
            if d["bar_round"]:
                pieces.append(pr.cylinder(local_point((x, 0.0, 0.0)),
                                          local_point((x, length - 0.5 * trh, 0.0)), 0.5 * bt,
                                          segments=16))
            else:
                pieces.append(local_box((bt, length - 0.5 * trh, 0.6 * tb),
                                        (x, 0.5 * (length - 0.5 * trh), 0.0)))
    else:
        raise ValueError(f"unknown back style {style!r}")
    return Part(pieces)


def _arms(style, d):
    if style == "none":
        return None
    dep, h, t = d["seat_depth"], d["seat_height"], d["seat_thickness"]
    pivot, rot, _ = _back_frame(d)
    wb = d["back_width"] * d["seat_width"]
    ha, at = d["arm_height"], d["arm_thickness"]
    top = h + ha
    # z of the back's mid plane at height y (the arms end there, inside the back).
    def back_z(y):
        return pivot[2] - (y - pivot[1]) * np.tan(d["back_tilt"])
    z_front = -0.5 * dep + d["arm_length"] * dep
    pieces = []
    if style == "slab":
        for s in (-1, 1):
            x0, x1 = s * (0.5 * wb - at - 0.003), s * (0.5 * wb - 0.003)  # just inside the back
            pts = [(x, y, z) for x in (x0, x1)
                   for (y, z) in [(pivot[1], back_z(pivot[1])), (top, back_z(top)),
                                  (top, z_front), (pivot[1], z_front)]]
            pieces.append(pr.hull(pts))
    elif style == "posts":
        aw, prad = d["arm_width"], d["arm_post_radius"]
        z_rear = back_z(top)
        for s in (-1, 1):
            x = s * (0.5 * wb - 0.25 * aw)  # the rest overhangs the back a little
            pieces.append(pr.box((aw, at, z_front - z_rear), (x, top - 0.5 * at, 0.5 * (z_front + z_rear))))
            zp = z_front - max(1.5 * prad, 0.03)
            pieces.append(pr.cylinder((x, h - 0.5 * t, zp), (x, top - 0.5 * at, zp), prad, segments=20))
    else:
        raise ValueError(f"unknown arm style {style!r}")
    return Part(pieces)


def chair_parts(rng):
    """Draw one chair.

    Parameters
    ----------
    rng : numpy.random.Generator

    Returns
    -------
    parts : dict of str to Part
        ``seat``, ``back``, ``leg`` and, unless ``style["arms"] == "none"``, ``arm``.
    style : dict of str to str
        ``{"legs": ..., "back": ..., "arms": ...}``.
    params : dict of str to float
        The dimensions (metres, radians, counts) that this chair uses.
    """
    style = {"legs": _pick(rng, LEG_STYLES), "back": _pick(rng, BACK_STYLES),
             "arms": _pick(rng, ARM_STYLES)}
    d = _constrain(_draw(rng))
    w, dep, h, t = d["seat_width"], d["seat_depth"], d["seat_height"], d["seat_thickness"]
    parts = {"back": _back(style["back"], d),
             "seat": Part([pr.rounded_box((w, t, dep), d["seat_corner"], (0.0, h - 0.5 * t, 0.0))]),
             "leg": _legs(style["legs"], d)}
    arms = _arms(style["arms"], d)
    if arms is not None:
        parts["arm"] = arms
    used = _USES["seat"] + _USES[style["back"]] + _USES[style["legs"]]
    used += _USES["arm_" + style["arms"]] if style["arms"] != "none" else []
    params = {k: float(d[k]) for k in dict.fromkeys(used)}
    return parts, style, params


# =========================================================================== families
#
# Every family below is opt-in (``generate("chair", seed, family=...)``) and
# draws from its own random generator: the classic generator above, its
# tables and its draw order are untouched.  A family first picks its styles,
# then draws *all* of its dimensions (uniformly, in the order of its table),
# so a seed's dimensions do not depend on its styles; ``params`` holds every
# drawn dimension of the family.

#: Chair design families; ``"classic"`` is :func:`chair_parts`.
FAMILIES = ("classic", "spindle_back", "round_seat", "stool", "panel_legs", "resting_arms",
            "cantilever")

_DEG = np.pi / 180.0
_CLASSIC = {name: (lo, hi) for name, lo, hi in _RANGES}


def _table(*entries):
    """A family's dimension table: classic names (str) or (name, low, high) tuples."""
    return [(e, *_CLASSIC[e]) if isinstance(e, str) else e for e in entries]


def _draw_table(rng, table, integer=()):
    d = {}
    for name, lo, hi in table:
        d[name] = lo + (hi - lo) * rng.random()
        if name in _INTEGER or name in integer:
            d[name] = float(np.floor(d[name]))
    return d


def _seat_box(d):
    w, dep, h, t = d["seat_width"], d["seat_depth"], d["seat_height"], d["seat_thickness"]
    return Part([pr.rounded_box((w, t, dep), d["seat_corner"], (0.0, h - 0.5 * t, 0.0))])


def _tilted(d, z0):
    """``local(p)``: map back-local coordinates (pivot at mid-seat height, ``z = z0``) to the chair."""
    pivot = np.array([0.0, d["seat_height"] - 0.5 * d["seat_thickness"], z0])
    rot = pr.rotation((1.0, 0.0, 0.0), -d["back_tilt"])

    def local(p):
        return pivot + rot @ np.asarray(p, dtype=np.float64)
    return local, rot


def _round_legs(d, spots, top, splay):
    """Round legs from the floor to ``top`` at ``spots`` ((x, z) under the seat).

    ``splay`` > 0 moves each foot outwards (away from the seat centre) by
    ``(top) * tan(splay)``; the feet are thinner by ``leg_taper``.
    Returns the pieces and the (foot, top) axis end points.
    """
    lt = d["leg_thickness"]
    pieces, axes = [], []
    for x, z in spots:
        out = np.array([x, z]) / max(np.hypot(x, z), 1e-9)
        reach = top * np.tan(splay)
        foot = np.array([x + reach * out[0], 0.0, z + reach * out[1]])
        head = np.array([x, top, z])
        taper = d.get("leg_taper", 1.0) if splay > 0 else 1.0
        pieces.append(pr.cylinder(foot, head, 0.5 * lt * taper, 0.5 * lt, segments=20))
        axes.append((foot, head))
    return pieces, axes


def _stretcher_ring(axes, y, radius):
    """Capsules joining consecutive leg axes (a closed ring) at height ``y``."""
    pts = []
    for foot, head in axes:
        u = (y - foot[1]) / (head[1] - foot[1])
        pts.append(foot + u * (head - foot))
    return [pr.capsule(pts[k], pts[(k + 1) % len(pts)], radius, segments=16) for k in range(len(pts))]


def _curved_back(d, radius, span, height, seg_deg=9.0):
    """A back bent along the seat's rear arc: overlapping convex segments.

    The arc (radius ``radius`` at mid-seat height, centred on the seat's
    axis, ``|angle from -z| <= span``) leans outwards by ``back_tilt``; its
    foot is half-way into the seat and it rises ``height`` above the seat.
    """
    h, t, tb = d["seat_height"], d["seat_thickness"], d["back_thickness"]
    y0 = h - 0.5 * t
    y1 = h + height
    lean = (y1 - y0) * np.tan(d["back_tilt"])
    n = max(3, int(np.ceil(2 * span / (seg_deg * _DEG))))
    edges = np.linspace(np.pi - span, np.pi + span, n + 1)
    pad = 0.2 * (edges[1] - edges[0])
    pieces = []
    for a0, a1 in zip(edges[:-1], edges[1:]):
        pts = [((rc + s) * np.sin(a), y, (rc + s) * np.cos(a))
               for a in (a0 - pad, a1 + pad) for (y, rc) in ((y0, radius), (y1, radius + lean))
               for s in (-0.5 * tb, 0.5 * tb)]
        pieces.append(pr.hull(pts))
    return Part(pieces)


# --------------------------------------------------------------------------- (a) spindle back

_SPINDLE_STYLES = {"legs": {"straight": 0.5, "splayed": 0.5},
                   "back": {"spindles": 0.6, "ladder": 0.4},
                   "arms": {"none": 0.65, "rail": 0.35}}
_SPINDLE_TABLE = _table(
    "seat_width", "seat_depth", "seat_height", "seat_thickness", ("seat_corner", 0.0, 0.035),
    ("back_height", 0.35, 0.60), ("back_tilt", 0.0, 16.0 * _DEG), ("back_thickness", 0.025, 0.05),
    ("back_width", 0.72, 0.90), ("top_rail_height", 0.05, 0.12), ("crest_round", 0.0, 1.0),
    ("post_radius", 0.012, 0.022), ("spindle_count", 3.0, 8.0), ("spindle_radius", 0.006, 0.012),
    ("slat_count", 2.0, 5.0), ("slat_height", 0.03, 0.07),
    "leg_thickness", "leg_inset", "leg_round", "splay_angle", "leg_taper",
    ("arm_height", 0.18, 0.26), ("arm_thickness", 0.025, 0.045), ("arm_width", 0.04, 0.07),
    ("arm_length", 0.65, 0.9), ("arm_post_radius", 0.012, 0.02))


def _spindle_back(rng):
    """Posts and spindles (or slats) that go down into the seat's top, a crest rail on top."""
    style = {k: _pick(rng, v) for k, v in _SPINDLE_STYLES.items()}
    d = _draw_table(rng, _SPINDLE_TABLE, integer={"spindle_count", "slat_count"})
    d["leg_inset"] = max(d["leg_inset"], 0.35 * d["seat_corner"])
    w, dep, h, t = d["seat_width"], d["seat_depth"], d["seat_height"], d["seat_thickness"]
    pr_, tb, tilt = d["post_radius"], d["back_thickness"], d["back_tilt"]
    d["spindle_radius"] = min(d["spindle_radius"], 0.8 * pr_, 0.4 * tb)
    # the posts leave the seat through its top face, not its rear face
    margin = pr_ / np.cos(tilt) + 0.5 * t * np.tan(tilt) + 0.008
    local, rot = _tilted(d, -0.5 * dep + margin)
    wb = d["back_width"] * w
    length = d["back_height"] + 0.5 * t
    trh = d["top_rail_height"]
    xp = 0.5 * wb - pr_ - 0.006
    swap = rot @ np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
    radius = d["crest_round"] * 0.45 * trh
    pieces = [pr.rounded_box((wb, tb, trh), radius, local((0.0, length - 0.5 * trh, 0.0)), swap)]
    post_top = length - 0.5 * trh
    for s in (-1, 1):
        pieces.append(pr.cylinder(local((s * xp, 0.0, 0.0)), local((s * xp, post_top, 0.0)), pr_,
                                  segments=20))
    if style["back"] == "spindles":
        n, sr = int(d["spindle_count"]), d["spindle_radius"]
        for k in range(n):
            x = -xp + 2 * xp * (k + 1) / (n + 1)
            pieces.append(pr.cylinder(local((x, 0.0, 0.0)), local((x, post_top, 0.0)), sr, segments=12))
    else:
        n, sh = int(d["slat_count"]), d["slat_height"]
        low, high = 0.5 * t + 0.06, length - trh
        sh = min(sh, 0.5 * (high - low) / n)
        for k in range(n):
            y = low + (high - low) * (k + 0.5) / n
            pieces.append(pr.box((2 * xp, sh, 1.4 * pr_), local((0.0, y, 0.0)), rot))
    parts = {"back": Part(pieces), "seat": _seat_box(d), "leg": _legs(style["legs"], d)}
    if style["arms"] == "rail":
        d["arm_height"] = min(d["arm_height"], 0.7 * d["back_height"] * np.cos(tilt))
        ya, at, aw = h + d["arm_height"], d["arm_thickness"], d["arm_width"]
        # z of the post axis at height ya
        z_post = local((0.0, 0.0, 0.0))[2] - (ya - (h - 0.5 * t)) * np.tan(tilt)
        z_front = -0.5 * dep + d["arm_length"] * dep
        prad = d["arm_post_radius"]
        zp = min(z_front - 1.5 * prad, 0.5 * dep - prad - 0.35 * d["seat_corner"] - 0.012)
        arm = []
        for s in (-1, 1):
            arm.append(pr.box((aw, at, z_front - z_post), (s * xp, ya - 0.5 * at, 0.5 * (z_front + z_post))))
            arm.append(pr.cylinder((s * xp, h - 0.5 * t, zp), (s * xp, ya - 0.5 * at, zp), prad, segments=16))
        parts["arm"] = Part(arm)
    return parts, style, d


# --------------------------------------------------------------------------- (b) round seat

_ROUND_STYLES = {"seat": {"disc": 0.55, "rounded_front": 0.45},
                 "profile": {"flat": 0.3, "dished": 0.4, "cushion": 0.3},
                 "legs": {"straight": 0.5, "splayed": 0.5},
                 "stretcher": {"none": 0.5, "ring": 0.5},
                 "back": {"slab": 0.5, "frame": 0.5}}
_ROUND_TABLE = _table(
    ("seat_width", 0.40, 0.56), ("depth_ratio", 0.95, 1.15), "seat_height",
    ("seat_thickness", 0.03, 0.07), ("dish_depth", 0.004, 0.012), ("bevel", 0.006, 0.02),
    ("back_height", 0.25, 0.50), ("back_tilt", 0.0, 15.0 * _DEG), ("back_thickness", 0.02, 0.045),
    ("back_span", 50.0 * _DEG, 85.0 * _DEG), ("back_width", 0.80, 0.95), ("back_corner", 0.0, 0.12),
    "post_width", "top_rail_height", "rail_count", "rail_height",
    ("leg_thickness", 0.025, 0.05), ("leg_inset", 0.02, 0.05), ("splay_angle", 5.0 * _DEG, 12.0 * _DEG),
    "leg_taper", ("stretcher_height", 0.25, 0.45), ("stretcher_radius", 0.3, 0.45))


def _outline(kind, w, dep, offset, n=48):
    """(N, 2) x-z outline of a disc or rounded-front seat, shrunk by ``offset``."""
    if kind == "disc":
        a = 2 * np.pi * np.arange(n) / n
        return (0.5 * w - offset) * np.stack([np.cos(a), np.sin(a)], 1)
    zc, r = 0.5 * dep - 0.5 * w, 0.5 * w - offset
    a = np.linspace(0.0, np.pi, n // 2 + 1)  # front half circle, from +x through +z
    front = np.stack([r * np.cos(a), zc + r * np.sin(a)], 1)
    rear = np.array([[-(0.5 * w - offset), -(0.5 * dep - offset)], [0.5 * w - offset, -(0.5 * dep - offset)]])
    return np.concatenate([front, rear])


def _profiled_seat(kind, profile, d, w, dep):
    h, t = d["seat_height"], d["seat_thickness"]
    if profile == "cushion":
        levels = [(h - t, d["bevel"]), (h - 0.55 * t, 0.0), (h, 0.5 * d["bevel"])]
    else:
        levels = [(h - t, 0.0), (h, 0.0)]
    pts = np.concatenate([np.insert(_outline(kind, w, dep, off), 1, y, axis=1) for y, off in levels])
    holes = []
    if profile == "dished":
        dish = min(d["dish_depth"], 0.35 * t)
        rd = 0.68 * 0.5 * min(w, dep)
        rs = (rd * rd + dish * dish) / (2 * dish)  # sphere through the dish rim, ``dish`` deep
        yc = h - dish + rs
        ys = np.linspace(h - dish, h + 0.2 * dish, 9)
        radii = np.sqrt(np.maximum(rs * rs - (ys - yc) ** 2, 0.0))
        holes.append(pr.revolve(ys, radii, segments=48))
    return Part([pr.hull(pts)], holes=holes)


def _round_seat(rng):
    """Disc or rounded-front seat (flat, dished or cushioned) on four round legs."""
    style = {k: _pick(rng, v) for k, v in _ROUND_STYLES.items()}
    d = _draw_table(rng, _ROUND_TABLE)
    kind = style["seat"]
    w = d["seat_width"]
    dep = w if kind == "disc" else w * d["depth_ratio"]
    d["seat_depth"] = dep
    h, t, lt = d["seat_height"], d["seat_thickness"], d["leg_thickness"]
    splay = d["splay_angle"] if style["legs"] == "splayed" else 0.0
    bevel = d["bevel"] if style["profile"] == "cushion" else 0.0
    inset = max(d["leg_inset"], bevel + 0.5 * t * np.tan(splay) + 0.01)
    top = h - 0.5 * t
    if kind == "disc":
        rl = 0.5 * w - inset - 0.5 * lt
        spots = [(rl * np.sin(a), rl * np.cos(a)) for a in np.radians([45.0, 135.0, 225.0, 315.0])]
    else:
        zc, rl = 0.5 * dep - 0.5 * w, 0.5 * w - inset - 0.5 * lt
        xr, zr = 0.5 * w - inset - 0.5 * lt, -(0.5 * dep - inset - 0.5 * lt)
        a = np.radians(40.0)
        front = [(s * rl * np.sin(a), zc + rl * np.cos(a)) for s in (-1, 1)]
        spots = [(-xr, zr), front[0], front[1], (xr, zr)]  # around the seat, for the ring
    pieces, axes = _round_legs(d, spots, top, splay)
    if style["stretcher"] == "ring":
        y = d["stretcher_height"] * top
        radius = d["stretcher_radius"] * lt * min(1.0, d["leg_taper"] if splay else 1.0)
        pieces += _stretcher_ring(axes, y, radius)
    parts = {"seat": _profiled_seat(kind, style["profile"], d, w, dep), "leg": Part(pieces)}
    if kind == "disc":
        margin = 0.5 * t * np.tan(d["back_tilt"]) + 0.5 * d["back_thickness"] + bevel + 0.006
        parts["back"] = _curved_back(d, 0.5 * w - margin, d["back_span"], d["back_height"])
        style["back"] = "curved"
    else:
        parts["back"] = _back(style["back"], d)
    return parts, style, d


# --------------------------------------------------------------------------- (c) stool

_STOOL_STYLES = {"seat": {"round": 0.55, "square": 0.45}, "back": {"none": 0.6, "low": 0.4},
                 "stretcher": {"none": 0.4, "ring": 0.6}}
_STOOL_TABLE = _table(
    ("seat_width", 0.30, 0.42), ("depth_ratio", 0.9, 1.1), ("seat_height", 0.45, 0.75),
    ("seat_thickness", 0.03, 0.06), ("seat_corner", 0.0, 0.05),
    ("leg_thickness", 0.025, 0.045), ("leg_inset", 0.015, 0.04), ("splay_angle", 6.0 * _DEG, 14.0 * _DEG),
    "leg_taper", ("stretcher_height", 0.25, 0.45), ("stretcher_radius", 0.3, 0.45),
    ("back_height", 0.10, 0.20), ("back_tilt", 0.0, 12.0 * _DEG), ("back_thickness", 0.02, 0.04),
    ("back_span", 35.0 * _DEG, 70.0 * _DEG), ("back_width", 0.6, 0.85), ("back_corner", 0.0, 0.06))


def _stool(rng):
    """Three splayed legs under a round or square seat; maybe stretchers and a low back."""
    style = {k: _pick(rng, v) for k, v in _STOOL_STYLES.items()}
    d = _draw_table(rng, _STOOL_TABLE)
    w = d["seat_width"]
    dep = w if style["seat"] == "round" else w * d["depth_ratio"]
    d["seat_depth"] = dep
    h, t, lt = d["seat_height"], d["seat_thickness"], d["leg_thickness"]
    splay = d["splay_angle"]
    top = h - 0.5 * t
    inset = d["leg_inset"] + 0.5 * t * np.tan(splay)
    rl = 0.5 * min(w, dep) - inset - 0.5 * lt
    # three legs: two at the front corners, one at the rear (under a back)
    spots = [(rl * np.sin(a), rl * np.cos(a)) for a in np.radians([60.0, 180.0, 300.0])]
    pieces, axes = _round_legs(d, spots, top, splay)
    if style["stretcher"] == "ring":
        y = d["stretcher_height"] * top
        pieces += _stretcher_ring(axes, y, d["stretcher_radius"] * lt * d["leg_taper"])
    if style["seat"] == "round":
        seat = Part([pr.cylinder((0.0, h - t, 0.0), (0.0, h, 0.0), 0.5 * w, segments=48)])
    else:
        seat = _seat_box(d)
    parts = {"seat": seat, "leg": Part(pieces)}
    if style["back"] == "low":
        if style["seat"] == "round":
            margin = 0.5 * t * np.tan(d["back_tilt"]) + 0.5 * d["back_thickness"] + 0.006
            parts["back"] = _curved_back(d, 0.5 * w - margin, d["back_span"], d["back_height"])
        else:
            parts["back"] = _back("slab", d)
    return parts, style, d


# --------------------------------------------------------------------------- (d) panel and box legs

_PANEL_STYLES = {"legs": {"panels": 0.3, "window_panels": 0.25, "box": 0.25, "plinth_box": 0.2},
                 "back": dict(BACK_STYLES), "arms": {"none": 0.6, "slab": 0.4}}
_PANEL_TABLE = _table(
    "seat_width", "seat_depth", "seat_height", "seat_thickness", "seat_corner",
    "back_height", "back_tilt", "back_thickness", "back_width", "back_corner",
    "post_width", "top_rail_height", "bar_count", "bar_thickness", "bar_round", "rail_count", "rail_height",
    ("panel_thickness", 0.02, 0.05), ("leg_inset", 0.006, 0.04), ("panel_depth", 0.75, 1.0),
    ("window_margin", 0.035, 0.07), ("window_round", 0.0, 1.0), ("box_inset", 0.01, 0.05),
    ("plinth_height", 0.04, 0.09), ("plinth_inset", 0.02, 0.045),
    "arm_height", "arm_thickness", "arm_length")


def _panel_legs(rng):
    """Two side panels (maybe with windows) or a closed box base (maybe on a plinth)."""
    style = {k: _pick(rng, v) for k, v in _PANEL_STYLES.items()}
    d = _constrain(_draw_table(rng, _PANEL_TABLE))
    w, dep, h, t = d["seat_width"], d["seat_depth"], d["seat_height"], d["seat_thickness"]
    inset = d["leg_inset"]
    pieces, holes = [], []
    if style["legs"] in ("panels", "window_panels"):
        pt = d["panel_thickness"]
        top = h - 0.5 * t
        zlen = d["panel_depth"] * (dep - 2 * inset)
        for s in (-1, 1):
            x = s * (0.5 * w - inset - 0.5 * pt)
            pieces.append(pr.box((pt, top, zlen), (x, 0.5 * top, 0.0)))
            if style["legs"] == "window_panels":
                m = d["window_margin"]
                wh, wd = top - 0.5 * t - m - 1.5 * m, zlen - 2 * m
                radius = d["window_round"] * 0.45 * min(wh, wd)
                # rounded_box rounds the edges along its local y: turn local y to x
                turn = pr.rotation((0.0, 0.0, 1.0), 0.5 * np.pi)
                holes.append(pr.rounded_box((wh, pt + 0.02, wd), radius, (x, 1.5 * m + 0.5 * wh, 0.0), turn))
    else:
        bi = d["box_inset"] + 0.35 * d["seat_corner"]
        top = h - 0.6 * t
        y0 = 0.0
        if style["legs"] == "plinth_box":
            ph, pi = d["plinth_height"], d["plinth_inset"]
            pieces.append(pr.box((w - 2 * (bi + pi), ph + 0.01, dep - 2 * (bi + pi)),
                                 (0.0, 0.5 * (ph + 0.01), 0.0)))
            y0 = ph
        pieces.append(pr.box((w - 2 * bi, top - y0, dep - 2 * bi), (0.0, 0.5 * (top + y0), 0.0)))
    parts = {"back": _back(style["back"], d), "seat": _seat_box(d), "leg": Part(pieces, holes=holes)}
    arms = _arms(style["arms"], d)
    if arms is not None:
        parts["arm"] = arms
    return parts, style, d


# --------------------------------------------------------------------------- (e) arms resting on the seat

_RESTING_STYLES = {"legs": {"straight": 0.4, "splayed": 0.3, "sled": 0.3}, "back": dict(BACK_STYLES),
                   "arms": {"spindles": 0.35, "panel": 0.35, "slanted": 0.3}}
_RESTING_TABLE = _table(
    "seat_width", "seat_depth", "seat_height", "seat_thickness", ("seat_corner", 0.0, 0.05),
    ("back_height", 0.35, 0.60), "back_tilt", "back_thickness", ("back_width", 0.85, 0.96), "back_corner",
    "post_width", "top_rail_height", "bar_count", "bar_thickness", "bar_round", "rail_count", "rail_height",
    "leg_thickness", "leg_inset", "leg_round", "splay_angle", "leg_taper",
    ("arm_height", 0.16, 0.26), ("arm_thickness", 0.025, 0.05), ("arm_length", 0.7, 0.95),
    ("arm_width", 0.045, 0.08), ("support_count", 2.0, 5.0), ("support_radius", 0.008, 0.016),
    ("panel_thickness", 0.015, 0.03), ("panel_gap", 0.04, 0.12), ("slant", 10.0 * _DEG, 30.0 * _DEG))


def _resting_arms(rng):
    """Arm rests from the back, their supports standing on the seat's top face."""
    style = {k: _pick(rng, v) for k, v in _RESTING_STYLES.items()}
    d = _constrain(_draw_table(rng, _RESTING_TABLE, integer={"support_count"}))
    w, dep, h, t = d["seat_width"], d["seat_depth"], d["seat_height"], d["seat_thickness"]
    pivot, _, _ = _back_frame(d)
    wb = d["back_width"] * w
    d["arm_height"] = min(d["arm_height"], 0.75 * d["back_height"] * np.cos(d["back_tilt"]))
    ya, at, aw = h + d["arm_height"], d["arm_thickness"], d["arm_width"]
    z_rear = pivot[2] - (ya - pivot[1]) * np.tan(d["back_tilt"])
    # the supports stand on the seat: inside its outline, away from the rounded corners
    z_max = 0.5 * dep - 0.35 * d["seat_corner"] - 0.02
    z_front = min(-0.5 * dep + d["arm_length"] * dep, z_max + 0.03)
    foot = h - 0.4 * t  # supports start inside the seat and leave it through its top face
    pieces = []
    for s in (-1, 1):
        x = s * (0.5 * wb - 0.5 * aw - 0.004)
        pieces.append(pr.box((aw, at, z_front - z_rear), (x, ya - 0.5 * at, 0.5 * (z_front + z_rear))))
        under = ya - 0.5 * at
        if style["arms"] == "spindles":
            n, sr = int(d["support_count"]), d["support_radius"]
            z0, z1 = pivot[2] + 0.06, min(z_front - 0.02, z_max) - sr
            for k in range(n):
                z = z1 if n == 1 else z0 + (z1 - z0) * k / (n - 1)
                pieces.append(pr.cylinder((x, foot, z), (x, under, z), sr, segments=12))
        elif style["arms"] == "panel":
            pt = min(d["panel_thickness"], 0.8 * aw)
            z0, z1 = pivot[2] + 0.5 * d["back_thickness"] + d["panel_gap"], min(z_front - 0.01, z_max)
            pieces.append(pr.box((pt, under - foot, z1 - z0), (x, 0.5 * (foot + under), 0.5 * (z0 + z1))))
        else:  # one support leaning forwards, from the seat to the front of the rest
            sr = 1.4 * d["support_radius"]
            zt = min(z_front - 0.02, z_max + 0.02)
            zb = min(zt - (under - foot) * np.tan(d["slant"]), z_max - sr)
            zt = max(zt, zb)
            pieces.append(pr.cylinder((x, foot, zb), (x, under, zt), sr, segments=16))
    parts = {"back": _back(style["back"], d), "seat": _seat_box(d), "leg": _legs(style["legs"], d),
             "arm": Part(pieces)}
    return parts, style, d


# --------------------------------------------------------------------------- (f) cantilever and sled

_CANTILEVER_STYLES = {"frame": {"cantilever": 0.55, "sled": 0.45}, "back": {"slab": 0.5, "frame": 0.5},
                      "cross": {"none": 0.5, "under_seat": 0.5}}
_CANTILEVER_TABLE = _table(
    "seat_width", "seat_depth", ("seat_height", 0.36, 0.52), ("seat_thickness", 0.03, 0.07),
    ("seat_corner", 0.0, 0.06),
    "back_height", "back_tilt", "back_thickness", "back_width", "back_corner",
    "post_width", "top_rail_height", "rail_count", "rail_height",
    ("tube_radius", 0.009, 0.02), ("frame_width", 0.7, 0.98), ("frame_inset", 0.02, 0.07),
    ("front_lean", -0.04, 0.10), ("rear_lean", -0.04, 0.10), ("runner_back", -0.05, 0.12),
    ("seat_run", 0.55, 1.0))


def _cantilever(rng):
    """Tube frames: cantilever (front upright, floor runner) or closed sled loops."""
    style = {k: _pick(rng, v) for k, v in _CANTILEVER_STYLES.items()}
    d = _draw_table(rng, _CANTILEVER_TABLE)
    w, dep, h, t = d["seat_width"], d["seat_depth"], d["seat_height"], d["seat_thickness"]
    rr = d["tube_radius"]
    inset = d["frame_inset"] + 0.35 * d["seat_corner"]
    x = 0.5 * d["frame_width"] * w - rr
    x = min(x, 0.5 * w - inset - rr)
    zf = 0.5 * dep - inset - rr
    zb = -zf
    yu = h - t - 0.55 * rr  # under the seat, the tube's top inside it
    pieces = []
    for sx in (-1, 1):
        if style["frame"] == "cantilever":
            z_run = zf - d["seat_run"] * (zf - zb)  # how far back the run under the seat goes
            floor_back = zb - d["runner_back"]
            path = [(sx * x, yu, z_run), (sx * x, yu, zf), (sx * x, rr, zf + d["front_lean"]),
                    (sx * x, rr, floor_back)]
        else:  # a closed sled loop: uprights, floor runner and a run under the seat
            path = [(sx * x, yu, zf), (sx * x, rr, zf + d["front_lean"]), (sx * x, rr, zb - d["rear_lean"]),
                    (sx * x, yu, zb), (sx * x, yu, zf)]
        pieces += pr.tube(path, rr, segments=16)
    if style["frame"] == "cantilever":
        floor_back = zb - d["runner_back"]
        pieces.append(pr.capsule((-x, rr, floor_back), (x, rr, floor_back), rr, segments=16))
    if style["cross"] == "under_seat":
        z = 0.5 * (zf + zb) if style["frame"] == "sled" else zf - 0.5 * d["seat_run"] * (zf - zb)
        pieces.append(pr.capsule((-x, yu, z), (x, yu, z), 0.8 * rr, segments=16))
    parts = {"back": _back(style["back"], d), "seat": _seat_box(d), "leg": Part(pieces)}
    return parts, style, d


#: The builder of each family but "classic": ``rng -> (parts, style, dimensions)``.
FAMILY_BUILDERS = {"spindle_back": _spindle_back, "round_seat": _round_seat, "stool": _stool,
                   "panel_legs": _panel_legs, "resting_arms": _resting_arms, "cantilever": _cantilever}
