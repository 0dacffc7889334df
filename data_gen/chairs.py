"""Procedural chairs: seat, back, legs and (sometimes) arms from convex pieces.

Generator units are metres, y is up, the chair faces +z (its back is at -z).
Every random number is drawn from the given generator in one fixed order:
first the three style choices, then *all* continuous dimensions (also those
that the chosen styles do not use), so that a seed's dimensions do not depend
on its styles.  ``params`` keeps only the dimensions that the shape uses.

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
