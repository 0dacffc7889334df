"""Training data: generated shapes plus the network inputs and occupancy samples.

:func:`build_training_dataset` runs :func:`data_gen.build_dataset` with an
``extras`` function that adds, to every shape file, the eroded part point
clouds (:func:`coalesce_lite.erosion.erode_points`) and the joint-focused
occupancy samples (:func:`coalesce_lite.sampling.joint_focused_samples`).
The extra arrays of each ``shape_XXXXX.npz`` (P = number of part names of
the category, 4 for chairs, 2 for mugs):

====================  ==================  ========================================
key                   dtype, shape        meaning
====================  ==================  ========================================
``part_points``       float32 (P,2048,3)  eroded surface points of each part,
                                          sorted by distance to the joint
                                          (the first 512 feed the local branch)
``part_normals``      float32 (P,2048,3)  their unit normals
``joint_distance``    float32 (P,2048)    distance of each point to the joint
``present``           bool (P,)           whether the shape has that part
``sample_points``     float32 (n,3)       occupancy queries (n = ``n_samples``)
``sample_occupancy``  uint8 (n,)          1 inside the shape, 0 outside
``sample_group``      int8 (n,)           0 joint volume, 1 near outside,
                                          2 far outside
``match_points``      float32 (1024,3)    eroded-part surface near the joints
                                          (for L_match)
``match_normals``     float32 (1024,3)    their normals
``sample_joint``      int16 (n,)          only with ``balance="joints"``: the
                                          joint each sample was drawn for (an
                                          index into ``joint_pairs``), -1 for
                                          groups 1 and 2
``match_joint``       int16 (1024,)       only with ``balance="joints"``: the
                                          joint of each match point
``joint_pairs``       int64 (J,2)         only with ``balance="joints"``: the
                                          two part labels meeting at each joint
====================  ==================  ========================================

Everything that changes these arrays (tau, sample count, voxel resolution,
point counts, the erosion and sampling code versions, and the ``balance``
mode of the samples) is in ``extras_config`` and so in the configuration
hash: a folder built with other settings is refused instead of being mixed.
``balance`` enters ``extras_config`` only when it is not ``"none"``, so the
datasets built before the option existed keep their hash.

>>> from coalesce_lite.data import build_training_dataset
>>> ds = build_training_dataset("mug", 5, "/tmp/mug_train", progress=False)   # doctest: +SKIP
>>> ds.load(0)["sample_points"].shape                                        # doctest: +SKIP
(16384, 3)
"""
from __future__ import annotations

import numpy as np

import data_gen

from ._checks import check_positive_int, check_tau
from .settings import DEFAULT_TAU, N_LOCAL, N_POINTS, N_SURFACE

__all__ = ["build_training_dataset", "DEFAULT_TAU", "N_POINTS", "N_LOCAL", "N_SURFACE"]

# Re-exported from coalesce_lite.settings: DEFAULT_TAU (erosion radius per category, a fraction
# of the bbox diagonal), N_POINTS (points per part), N_LOCAL (of them, the ones nearest the
# joint, for the local branch), N_SURFACE (the dense samples erode_points draws from).


def _version(module) -> str:
    from .versions import __version__
    return str(getattr(module, "VERSION", None) or getattr(module, "__version__", None)
               or __version__)


def training_extras(tau: float, n_samples: int, resolution: int, balance: str = "none"):
    """The ``(extras, extras_config)`` pair that :func:`build_training_dataset` uses.

    ``balance`` is passed to :func:`coalesce_lite.sampling.joint_focused_samples`;
    it is added to ``extras_config`` (and the joint arrays to the extras) only
    when it is not ``"none"``.

    Returns
    -------
    extras : callable
        ``extras(shape) -> dict[str, np.ndarray]`` (keys in the module docstring),
        seeded by ``shape.seed``.
    extras_config : dict
        JSON-serialisable settings, hashed into the dataset configuration.
    """
    from . import erosion, sampling
    if not isinstance(balance, str) or balance not in sampling.BALANCE_MODES:
        raise ValueError(f"balance must be one of {list(sampling.BALANCE_MODES)}, got {balance!r}")

    def extras(shape) -> dict:
        pp = erosion.erode_points(shape.mesh, shape.face_labels, shape.part_names,
                                  n_surface=N_SURFACE, n_points=N_POINTS, n_local=N_LOCAL,
                                  tau=tau, seed=shape.seed)
        js = sampling.joint_focused_samples(shape.mesh, shape.face_labels, shape.part_names,
                                            n=n_samples, resolution=resolution, tau=tau,
                                            seed=shape.seed, balance=balance)
        out = {
            "part_points": np.asarray(pp.points, dtype=np.float32),
            "part_normals": np.asarray(pp.normals, dtype=np.float32),
            "joint_distance": np.asarray(pp.joint_distance, dtype=np.float32),
            "present": np.asarray(pp.present, dtype=bool),
            "sample_points": np.asarray(js.points, dtype=np.float32),
            "sample_occupancy": np.asarray(js.occupancy, dtype=np.uint8),
            "sample_group": np.asarray(js.group, dtype=np.int8),
            "match_points": np.asarray(js.match_points, dtype=np.float32),
            "match_normals": np.asarray(js.match_normals, dtype=np.float32),
        }
        if balance != "none":
            out["sample_joint"] = np.asarray(js.sample_joint, dtype=np.int16)
            out["match_joint"] = np.asarray(js.match_joint, dtype=np.int16)
            out["joint_pairs"] = np.asarray(js.joint_pairs, dtype=np.int64).reshape(-1, 2)
        return out

    config = {"tau": tau, "n_samples": n_samples, "resolution": resolution,
              "n_points": N_POINTS, "n_local": N_LOCAL, "n_surface": N_SURFACE,
              "erosion_version": _version(erosion), "sampling_version": _version(sampling)}
    if balance != "none":           # absent for the default: older datasets keep their hash
        config["balance"] = balance
    return extras, config


def build_training_dataset(category, count, out, *, seed=0, tau=None, n_samples=16384,
                           resolution=256, shapes_only=False, progress=True,
                           overwrite=False, families=data_gen.dataset.DEFAULT_FAMILIES,
                           balance="none") -> "data_gen.Dataset":
    """Build (or resume) a training dataset: shapes, part points, occupancy samples.

    Parameters
    ----------
    category : str
        ``"chair"`` or ``"mug"``.
    count : int
        Number of shapes; shape ``i`` uses seed ``seed + i``.
    out : str or Path
        Dataset folder (see :mod:`data_gen.dataset` for the format).
    seed : int, default 0
    tau : float, optional
        Erosion radius as a fraction of the bbox diagonal; default
        ``DEFAULT_TAU[category]`` (0.05 for chairs and mugs).
    n_samples : int, default 16384
        Occupancy samples per shape (paper: 16384).
    resolution : int, default 256
        Voxel grid of the joint volume (paper: 256).
    shapes_only : bool, default False
        Store only the labelled meshes (same files and hash as
        ``python -m data_gen build``).
    progress : bool, default True
    overwrite : bool, default False
        Rebuild a folder that holds a dataset of another configuration.
    families : tuple of str, default ("classic",)
        Design families to draw the shapes from (``data_gen.FAMILIES[category]``);
        each shape's family follows from its seed (:func:`data_gen.dataset.family_of`),
        so the split is the same whatever the families. Leave one out to hold it out.
    balance : {"none", "joints"}, default "none"
        ``"joints"``: every joint gets an equal share of the joint-volume
        samples and match points, and the shape files also hold
        ``sample_joint``, ``match_joint`` and ``joint_pairs`` (see
        :func:`coalesce_lite.sampling.joint_focused_samples`).  Part of the
        configuration hash when not ``"none"``.

    Returns
    -------
    data_gen.Dataset

    Raises
    ------
    ValueError
        Bad category, count, tau, n_samples, resolution, balance, families or folder (see
        :func:`data_gen.build_dataset`).
    """
    if category not in data_gen.CATEGORIES:
        raise ValueError(f"unknown category {category!r}: expected one of {list(data_gen.CATEGORIES)}")
    if shapes_only:
        return data_gen.build_dataset(category, count, out, seed=seed, progress=progress,
                                      overwrite=overwrite, families=families)
    tau = check_tau(DEFAULT_TAU[category] if tau is None else tau)
    n_samples = check_positive_int(n_samples, "n_samples")
    resolution = check_positive_int(resolution, "resolution")
    extras, extras_config = training_extras(tau, n_samples, resolution, balance)
    return data_gen.build_dataset(category, count, out, seed=seed, extras=extras,
                                  extras_config=extras_config, progress=progress,
                                  overwrite=overwrite, families=families)
