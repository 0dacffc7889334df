"""``generate(category, seed)``: one procedural, part-labelled shape.

>>> shape = generate("mug", seed=1)
>>> shape.part_names, shape.mesh.is_watertight
(['body', 'handle'], True)
"""
from __future__ import annotations

import numpy as np

from .chairs import chair_parts
from .mugs import mug_parts
from .solid import LabeledShape, build_shape

__all__ = ["CATEGORIES", "PART_NAMES", "generate"]

CATEGORIES = ("chair", "mug")
PART_NAMES = {"chair": ("back", "seat", "leg", "arm"), "mug": ("body", "handle")}
_BUILDERS = {"chair": chair_parts, "mug": mug_parts}


def check_seed(seed) -> int:
    """An integer seed >= 0 (bool and float are refused). coalesce_lite reuses this check."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer, got {seed!r} ({type(seed).__name__})")
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    return int(seed)


def generate(category: str, seed: int) -> LabeledShape:
    """Generate the shape number ``seed`` of ``category``.

    Parameters
    ----------
    category : str
        One of :data:`CATEGORIES` (``"chair"`` or ``"mug"``).
    seed : int
        Non-negative integer; the same seed gives the same mesh, bit for bit.

    Returns
    -------
    LabeledShape
        Watertight, one body, y up, bbox centred at the origin with diagonal
        1; ``face_labels`` index :data:`PART_NAMES` ``[category]``.

    Raises
    ------
    ValueError
        For an unknown category or a seed that is not a non-negative integer.

    Examples
    --------
    >>> chair = generate("chair", 7)
    >>> sorted(chair.style)
    ['arms', 'back', 'legs']
    """
    if not isinstance(category, str) or category not in _BUILDERS:
        raise ValueError(f"unknown category {category!r}: expected one of {CATEGORIES}")
    seed = check_seed(seed)
    parts, style, params = _BUILDERS[category](np.random.default_rng(seed))
    return build_shape(category, PART_NAMES[category], parts, seed=seed, style=style, params=params)
