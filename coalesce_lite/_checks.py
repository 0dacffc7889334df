"""Input validation shared by every stage: clear ValueErrors, early."""
from __future__ import annotations

import numpy as np
import trimesh
from data_gen.generate import check_seed

__all__ = ["check_mesh", "check_labels", "check_tau", "check_seed", "check_points",
           "check_positive_int", "check_positive_float"]


def check_mesh(mesh, name: str = "mesh") -> trimesh.Trimesh:
    """Return ``mesh`` if it is a non-empty Trimesh with finite vertices."""
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(f"{name} must be a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"{name} is empty: it has no faces")
    if not np.all(np.isfinite(mesh.vertices)):
        bad = int((~np.isfinite(mesh.vertices)).any(axis=1).sum())
        raise ValueError(f"{name} has {bad} vertices with NaN or infinite coordinates")
    return mesh


def check_labels(face_labels, n_faces: int, part_names) -> np.ndarray:
    """Return ``face_labels`` as int64 after checking length and range."""
    labels = np.asarray(face_labels)
    if labels.ndim != 1 or len(labels) != n_faces:
        raise ValueError(f"face_labels has shape {labels.shape}, expected ({n_faces},): one label per face")
    if len(labels) and not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"face_labels must be integers, got dtype {labels.dtype}")
    names = list(part_names)
    if len(names) == 0:
        raise ValueError("part_names is empty")
    if len(labels) and (labels.min() < 0 or labels.max() >= len(names)):
        raise ValueError(
            f"face_labels must lie in [0, {len(names) - 1}] to index part_names {names}; "
            f"found values in [{labels.min()}, {labels.max()}]")
    return labels.astype(np.int64, copy=False)


def check_tau(tau) -> float:
    """Erosion radius as a fraction of the bounding-box diagonal, in (0, 0.5)."""
    try:
        t = float(tau)
    except (TypeError, ValueError):
        raise ValueError(f"tau must be a number, got {tau!r}") from None
    if not np.isfinite(t) or t <= 0 or t >= 0.5:
        raise ValueError(f"tau must lie in (0, 0.5) (a fraction of the bbox diagonal), got {tau!r}")
    return t


def check_points(points, name: str = "points") -> np.ndarray:
    """(N, 3) finite float64 array."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return p


def check_positive_int(value, name: str, minimum: int = 1, maximum: int | None = None) -> int:
    """``value`` as an int after checking it is an integer (not a bool) in [minimum, maximum]."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < minimum or (maximum is not None and value > maximum):
        if maximum is not None:
            what = f"an integer in [{minimum}, {maximum}]"
        else:
            what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return int(value)


def check_positive_float(value, name: str) -> float:
    """``value`` as a float after checking it is a finite number above 0 (not a bool)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if isinstance(value, (bool, np.bool_)) or not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return v


def check_nonnegative_float(value, name: str) -> float:
    """``value`` as a float after checking it is a finite number >= 0 (not a bool)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}") from None
    if isinstance(value, (bool, np.bool_)) or not np.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def check_device(device):
    """``device`` as a :class:`torch.device`, or a ValueError naming it (imports torch)."""
    import torch
    try:
        return torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device must be a torch device such as 'cpu' or 'cuda:0', "
                         f"got {device!r}") from None


def check_category(category) -> str:
    """``category`` if it is one of ``data_gen.CATEGORIES``, else a ValueError naming them."""
    import data_gen
    if category not in data_gen.CATEGORIES:
        raise ValueError(f"category must be one of {list(data_gen.CATEGORIES)}, got {category!r}")
    return category
