"""``generate(category, seed, family="classic")``: one procedural, part-labelled shape.

Design families (:data:`FAMILIES`) widen the generator; each keeps the
category's part names.  ``"classic"`` is the original generator, bit for bit.

Chairs (back, seat, leg, arm)
    ``classic``       slab/frame/bars backs, straight/splayed/pedestal/sled legs, slab/post arms;
    ``spindle_back``  round posts and spindles (or ladder slats) that go down into the seat's top;
    ``round_seat``    disc or rounded-front seats, flat, dished or cushioned, round legs
                      (straight or splayed, optional ring stretcher), curved back on discs;
    ``stool``         three splayed legs, round or square seat, optional stretchers and low back;
    ``panel_legs``    two side panels (optionally with a window) or a closed box base (optionally
                      on a recessed plinth);
    ``resting_arms``  arm rests whose supports (spindles, a panel or a slanted post) stand on
                      the seat's top face;
    ``cantilever``    tube frames: cantilever (runner under the seat, front upright, floor runner)
                      or closed sled loops, in many proportions.

Mugs (body, handle)
    ``classic``         straight/tapered/barrel bodies, loop/square/ear handles;
    ``rimmed``          a beaded lip ring at the rim and/or a foot ring;
    ``conical``         strongly tapered bodies, widening or narrowing upwards;
    ``bowl``            wider than tall, curved profile, optional foot ring;
    ``slanted_handle``  handles whose connectors leave the wall at a slant;
    ``top_handle``      one joint only, near the rim: a flat tab (with or without a hole) or a hook;
    ``flat_handle``     flat straps of rectangular cross-section (loop, square or ear).

The family is stored in :attr:`LabeledShape.family` (``"classic"`` by
default), not in ``style``: classic shapes keep today's ``style`` dicts.
Classic shapes draw from ``numpy.random.default_rng(seed)``; any other
family draws from its own stream, ``default_rng([seed, key])`` with ``key``
a fixed CRC-32 of ``"category/family"`` (see :func:`family_rng`).

>>> shape = generate("mug", seed=1)
>>> shape.part_names, shape.mesh.is_watertight, shape.family
(['body', 'handle'], True, 'classic')
>>> generate("chair", 3, family="stool").family
'stool'
"""
from __future__ import annotations

import zlib

import numpy as np

from . import chairs, mugs
from .chairs import chair_parts
from .mugs import mug_parts
from .solid import LabeledShape, build_shape

__all__ = ["CATEGORIES", "PART_NAMES", "FAMILIES", "generate", "family_rng", "check_family"]

CATEGORIES = ("chair", "mug")
PART_NAMES = {"chair": ("back", "seat", "leg", "arm"), "mug": ("body", "handle")}
#: Design families of each category; the first, ``"classic"``, is the default.
FAMILIES = {"chair": chairs.FAMILIES, "mug": mugs.FAMILIES}
_BUILDERS = {"chair": chair_parts, "mug": mug_parts}
_FAMILY_BUILDERS = {"chair": chairs.FAMILY_BUILDERS, "mug": mugs.FAMILY_BUILDERS}


def check_seed(seed) -> int:
    """An integer seed >= 0 (bool and float are refused). coalesce_lite reuses this check."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer, got {seed!r} ({type(seed).__name__})")
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    return int(seed)


def check_family(category: str, family) -> str:
    """``family`` if it is one of ``FAMILIES[category]``, else a ValueError naming the valid ones."""
    if not isinstance(family, str) or family not in FAMILIES[category]:
        raise ValueError(f"unknown {category} family {family!r}: expected one of {FAMILIES[category]}")
    return family


def family_rng(category: str, family: str, seed: int) -> np.random.Generator:
    """The random generator of shape ``seed`` of a family.

    ``"classic"`` gives ``default_rng(seed)`` (the original stream); any
    other family ``default_rng([seed, crc32("category/family")])``, a stream
    of its own that does not depend on the other families.

    >>> a = family_rng("chair", "stool", 5).random()
    >>> bool(a == family_rng("chair", "stool", 5).random())
    True
    """
    if family == "classic":
        return np.random.default_rng(seed)
    key = zlib.crc32(f"{category}/{family}".encode("ascii"))
    return np.random.default_rng([int(seed), key])


def generate(category: str, seed: int, family: str = "classic") -> LabeledShape:
    """Generate the shape number ``seed`` of ``category`` (and ``family``).

    Parameters
    ----------
    category : str
        One of :data:`CATEGORIES` (``"chair"`` or ``"mug"``).
    seed : int
        Non-negative integer; the same seed (and family) gives the same
        mesh, bit for bit.
    family : str, default "classic"
        One of :data:`FAMILIES` ``[category]`` (see the module docstring);
        ``"classic"`` is the original generator, unchanged.

    Returns
    -------
    LabeledShape
        Watertight, one body, y up, bbox centred at the origin with diagonal
        1; ``face_labels`` index :data:`PART_NAMES` ``[category]``;
        ``family`` says which family made it.

    Raises
    ------
    ValueError
        For an unknown category or family, or a seed that is not a
        non-negative integer.

    Examples
    --------
    >>> chair = generate("chair", 7)
    >>> sorted(chair.style)
    ['arms', 'back', 'legs']
    >>> sorted(generate("mug", 7, family="bowl").style)
    ['foot', 'handle']
    """
    if not isinstance(category, str) or category not in _BUILDERS:
        raise ValueError(f"unknown category {category!r}: expected one of {CATEGORIES}")
    seed = check_seed(seed)
    family = check_family(category, family)
    if family == "classic":
        parts, style, params = _BUILDERS[category](np.random.default_rng(seed))
    else:
        parts, style, dims = _FAMILY_BUILDERS[category][family](family_rng(category, family, seed))
        params = {k: float(v) for k, v in dims.items()}  # every dimension the family draws
    return build_shape(category, PART_NAMES[category], parts, seed=seed, style=style, params=params,
                       family=family)
