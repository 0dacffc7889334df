"""Torch datasets over the training folders of :mod:`coalesce_lite.data`.

:class:`AlignmentData` feeds the part alignment network (paper 3.1),
:class:`JointData` the joint synthesis network (paper 3.2). Both read only
the arrays they need from each ``shape_XXXXX.npz`` and return dicts of
tensors that :class:`torch.utils.data.DataLoader` stacks into batches.

Oversampling (paper, supplement): in the ``"train"`` split every chair whose
style has ``back == "bars"`` appears ``repeat_bars`` times (default 4), so
that the rare bar backs weigh as much as the common styles. Test splits are
never repeated, and mugs have no such style.

>>> import data_gen
>>> ds = data_gen.load_dataset("data/mug")                 # doctest: +SKIP
>>> item = AlignmentData(ds)[0]                                   # doctest: +SKIP
>>> item["points"].shape, item["translation"].shape               # doctest: +SKIP
(torch.Size([2, 2048, 3]), torch.Size([2, 3]))
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import torch

import data_gen

from ._checks import check_positive_int, check_seed
from .nn.alignment import normalize_parts
from .settings import MIRROR_AXIS

__all__ = ["AlignmentData", "JointData", "open_training_dataset", "part_surface_points", "read_arrays",
           "REPEAT_BARS", "N_TARGET"]

#: How often a bar-back chair appears in the training split (paper: 4).
REPEAT_BARS = 4
#: Points per part of the un-eroded reconstruction targets of stage i.
N_TARGET = 2048
_PART_KEYS = ("part_points", "part_normals", "present")
_JOINT_KEYS = _PART_KEYS + ("sample_points", "sample_occupancy", "match_points", "match_normals")
# stored only by datasets built with balance="joints" (extras_config["balance"])
_BALANCE_KEYS = ("sample_joint", "match_joint")
_NEEDED_CONFIG = ("n_points", "n_samples", "tau")


def open_training_dataset(data) -> "data_gen.Dataset":
    """``data`` (a folder or a :class:`data_gen.Dataset`) as a checked training dataset.

    Raises
    ------
    ValueError
        The folder is missing, empty, not a dataset or incomplete (from
        :func:`data_gen.load_dataset`), holds shapes only or was built with
        another configuration than :func:`coalesce_lite.data.build_training_dataset`
        writes, or is of an unknown category.
    """
    if isinstance(data, (str, Path)):
        folder = Path(data)
        if folder.is_dir() and not any(folder.iterdir()):
            raise ValueError(f"dataset folder {str(folder)!r} is empty: build it first with "
                             f"coalesce-lite data build")
        data = data_gen.load_dataset(folder)
    if not isinstance(data, data_gen.Dataset):
        raise ValueError(f"data must be a dataset folder or a data_gen.Dataset, "
                         f"got {type(data).__name__}")
    where = str(data.folder)
    if data.category not in data_gen.CATEGORIES:
        raise ValueError(f"the dataset in {where!r} has unknown category {data.category!r}")
    extras = data.config.get("extras_config")
    if extras is None:
        raise ValueError(f"the dataset in {where!r} holds shapes only (no part points or "
                         f"occupancy samples); build it with coalesce_lite.data."
                         f"build_training_dataset (coalesce-lite data build without --shapes-only)")
    missing = [k for k in _NEEDED_CONFIG if not isinstance(extras, dict) or k not in extras]
    if missing:
        raise ValueError(f"the dataset in {where!r} was built with another configuration "
                         f"(extras_config lacks {missing}); rebuild it with "
                         f"coalesce_lite.data.build_training_dataset")
    return data


def _read(path: Path, keys, expected_hash: str) -> dict:
    """Only ``keys`` of one shape file (npz members are read lazily)."""
    try:
        with np.load(path, allow_pickle=False) as f:
            absent = [k for k in keys if k not in f.files]
            if absent:
                raise ValueError(f"{path.name} lacks {absent}: the dataset was built with "
                                 f"another configuration")
            if str(f["config_hash"]) != expected_hash:
                raise ValueError(f"{path.name} carries configuration hash {f['config_hash']}, "
                                 f"its manifest {expected_hash}: rebuild the dataset")
            return {k: f[k] for k in keys}
    except (OSError, EOFError, zipfile.BadZipFile) as err:
        raise ValueError(f"cannot read {str(path)!r} ({type(err).__name__}: {err}); "
                         f"run the dataset build again to repair it") from None


def read_arrays(dataset, index: int, keys) -> dict:
    """Some arrays of one shape file of a training dataset, checked against its configuration.

    Parameters
    ----------
    dataset : data_gen.Dataset
        A dataset built by :func:`coalesce_lite.data.build_training_dataset`.
    index : int
        Position of the shape in the dataset (``dataset.paths[index]``).
    keys : sequence of str
        Names of the ``.npz`` members to read (only these are loaded).

    Returns
    -------
    dict of str to ndarray

    Raises
    ------
    ValueError
        A member is missing, the file's configuration hash is not the manifest's, or the file
        cannot be read (the message says to rebuild).
    """
    return _read(dataset.paths[index], tuple(keys), dataset.config_hash)


def _check_drop(drop, part_names) -> dict:
    """``drop`` (part name -> probability, or None) checked against ``part_names``."""
    if drop is None:
        return {}
    if not isinstance(drop, dict):
        raise ValueError(f"drop must be a dict of part name to probability, got {type(drop).__name__}")
    out = {}
    for name, rate in drop.items():
        if name not in part_names:
            raise ValueError(f"drop names part {name!r}; the parts are {list(part_names)}")
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0.0 <= rate <= 1.0:
            raise ValueError(f"drop[{name!r}] must be a probability in [0, 1], got {rate!r}")
        if rate > 0:
            out[str(name)] = float(rate)
    return out


def _items(dataset, split: str, repeat_bars: int) -> list:
    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {split!r}")
    check_positive_int(repeat_bars, "repeat_bars")
    indices = dataset.train_indices if split == "train" else dataset.test_indices
    if not indices:
        raise ValueError(f"the {split} split of the dataset in {str(dataset.folder)!r} is empty "
                         f"({len(dataset)} shapes; generator seeds with seed % 5 == 4 are test "
                         f"shapes)")
    items = []
    for i in indices:
        bars = split == "train" and dataset.styles[i].get("back") == "bars"
        items.extend([i] * (int(repeat_bars) if bars else 1))
    return items


class AlignmentData(torch.utils.data.Dataset):
    """Inputs and targets of the part alignment network.

    Parameters
    ----------
    dataset : str, Path or data_gen.Dataset
        A folder built by :func:`coalesce_lite.data.build_training_dataset`.
    split : {"train", "test"}
    repeat_bars : int, default 4
        Copies of each bar-back chair in the train split.
    drop : dict of str to float, optional
        Part dropout, e.g. ``{"back": 0.25}``: the probability that an item
        loses the named part (only where it is present and two other parts
        stay). The remaining parts keep their inputs; their targets are
        re-framed as the generator frames a shape, centred on the bounding
        box of the remaining parts' mesh and scaled to its unit diagonal, so
        a chair that loses its back is placed as a backless design would
        be. Drawn from ``(seed, epoch, item)``; see :meth:`set_epoch`.
    mirror : float, default 0
        Mirror augmentation: the probability that an item is reflected across
        its category's plane of symmetry (:data:`coalesce_lite.settings.MIRROR_AXIS`:
        x for chairs, z for mugs), inputs and targets alike. Every generated
        shape is its own mirror image, so a reflected item is the same shape
        with its points drawn again (a sampling the network has not seen).
        Drawn from ``(seed, epoch, item)`` in a stream of its own, after any dropout.
    seed : int, default 0
        Seed of the dropout and mirror draws.

    Item (dict of tensors; P parts, N = 2048 points)
    -------------------------------------------------
    ``points`` (P,N,3) float32
        Eroded part points, each part normalised on its own (centroid at
        the origin, unit bbox diagonal;
        :func:`coalesce_lite.nn.alignment.normalize_parts`); zeros for
        absent parts.
    ``normals`` (P,N,3) float32
        Their unit normals (unchanged by translation and positive scaling).
    ``present`` (P,) bool
    ``translation`` (P,3) float32
        Target: the part's centroid (mean point) in its object; 0 for
        absent parts.
    ``scale`` (P,) float32
        Target: the part's bbox diagonal in its object; 1 for absent parts
        (the identity, what the network predicts for them).
    ``target_points`` (P,N,3) float32
        The eroded points as they lie in the object:
        ``points * scale + translation``.
    ``index`` int64
        Shape index in the dataset.

    Examples
    --------
    >>> data = AlignmentData("data/chair")                   # doctest: +SKIP
    >>> len(data) > len(data.dataset.train)     # bar backs repeated   # doctest: +SKIP
    True
    """

    def __init__(self, dataset, split: str = "train", *, repeat_bars: int = REPEAT_BARS,
                 drop=None, mirror: float = 0.0, seed: int = 0):
        self.dataset = open_training_dataset(dataset)
        self.split = split
        self.items = _items(self.dataset, split, repeat_bars)
        self.part_names = list(data_gen.PART_NAMES[self.dataset.category])
        self.drop = _check_drop(drop, self.part_names)
        if isinstance(mirror, bool) or not isinstance(mirror, (int, float)) or not 0.0 <= mirror <= 1.0:
            raise ValueError(f"mirror must be a probability in [0, 1], got {mirror!r}")
        self.mirror = float(mirror)
        self.mirror_axis = MIRROR_AXIS.get(self.dataset.category)
        if self.mirror and self.mirror_axis is None:
            raise ValueError(f"mirror augmentation needs a category with a known plane of symmetry "
                             f"({sorted(MIRROR_AXIS)}); this dataset is of {self.dataset.category!r}")
        self.seed = check_seed(seed)
        self.epoch = 0
        self._frames = {}                            # (shape index, parts kept) -> (centre, diagonal)

    def __len__(self) -> int:
        return len(self.items)

    def set_epoch(self, epoch: int) -> None:
        """Draw the part dropout and mirroring of epoch ``epoch`` (a no-op without either)."""
        self.epoch = int(epoch)

    def _dropped(self, k: int, present: np.ndarray) -> list:
        if not self.drop:
            return []
        rng = np.random.default_rng([self.seed, self.epoch, k])
        out = []
        for name, rate in self.drop.items():
            p = self.part_names.index(name)
            draw = rng.random()                      # drawn for every item: the stream stays aligned
            if present[p] and present.sum() - len(out) >= 3 and draw < rate:
                out.append(p)
        return out

    def __getitem__(self, k: int) -> dict:
        i = self.items[k]
        a = _read(self.dataset.paths[i], _PART_KEYS, self.dataset.config_hash)
        present = a["present"].astype(bool)
        try:
            normalized, translation, scale = normalize_parts(a["part_points"], present)
        except ValueError as err:
            raise ValueError(f"{self.dataset.paths[i].name}: {err}") from None
        target = a["part_points"].astype(np.float32)
        dropped = self._dropped(k, present)
        if dropped:
            present = present.copy()
            present[dropped] = False
            centre, diagonal = self._frame(i, present)
            keep = torch.from_numpy(present)
            normalized = torch.where(keep[:, None, None], normalized, 0.0)
            translation = torch.where(keep[:, None], (translation - centre) / diagonal, 0.0)
            scale = torch.where(keep, scale / diagonal, 1.0)
            target = np.where(present[:, None, None], (target - centre.numpy()) / diagonal, 0.0)
            target = target.astype(np.float32)
        normals = a["part_normals"].astype(np.float32)
        normals[~present] = 0.0
        normalized = normalized.float()
        translation = translation.float()
        if self.mirror and np.random.default_rng([self.seed, self.epoch, k, 1]).random() < self.mirror:
            ax = self.mirror_axis
            normalized[..., ax] *= -1
            normals[..., ax] *= -1
            translation[..., ax] *= -1
            target[..., ax] *= -1
        return {
            "points": normalized,
            "normals": torch.from_numpy(normals),
            "present": torch.from_numpy(present),
            "translation": translation,
            "scale": scale.float(),
            "target_points": torch.from_numpy(target),
            "index": torch.tensor(i, dtype=torch.int64),
        }

    def _frame(self, i: int, present: np.ndarray):
        """Bounding-box centre (3,) and diagonal of the mesh of the ``present`` parts of shape ``i``.

        Computed once per shape and set of parts (the mesh is read only then): an epoch with
        dropout asks for the same few frames again and again.
        """
        key = (i, present.tobytes())
        if key not in self._frames:
            m = _read(self.dataset.paths[i], ("vertices", "faces", "face_labels"), self.dataset.config_hash)
            used = np.unique(m["faces"][present[m["face_labels"]]])
            v = m["vertices"][used]
            lo, hi = v.min(axis=0), v.max(axis=0)
            self._frames[key] = (torch.from_numpy((lo + hi) / 2), float(np.linalg.norm(hi - lo)))
        centre, diagonal = self._frames[key]
        return centre.clone(), diagonal


def part_surface_points(vertices, faces, face_labels, present, n: int = N_TARGET,
                        seed: int = 0) -> np.ndarray:
    """``n`` points on each whole (un-eroded) part surface, the stage-i targets.

    Parameters
    ----------
    vertices : (V, 3) float, faces : (F, 3) int, face_labels : (F,) int
        The labelled shape.
    present : (P,) bool
        Parts to sample (others are zeros).
    n : int
    seed : int

    Returns
    -------
    (P, n, 3) float32
        Drawn with :func:`coalesce_lite.surface.sample_surface` on the faces
        of each part (area-weighted, stratified; seed ``[seed, part]``).
    """
    import trimesh
    from .surface import sample_surface
    out = np.zeros((len(present), n, 3), dtype=np.float32)
    for i in np.flatnonzero(present):
        part_faces = faces[face_labels == i]
        if len(part_faces) == 0:
            continue
        mesh = trimesh.Trimesh(vertices, part_faces, process=False)
        s = sample_surface(mesh, np.zeros(len(part_faces), dtype=np.int64), n=n,
                           seed=int(np.random.SeedSequence([seed, int(i)]).generate_state(1)[0]))
        out[i] = s.points
    return out


class JointData(torch.utils.data.Dataset):
    """Inputs and targets of the joint synthesis network.

    Parameters
    ----------
    dataset : str, Path or data_gen.Dataset
    split : {"train", "test"}
    n_queries : int, optional
        Occupancy samples per item, a random subset of the stored ones
        (default: all of them, 16384 in the course datasets); redrawn every
        epoch (:meth:`set_epoch`), seeded by ``(seed, epoch, item)``.
    targets : bool, default False
        Also return ``target_points``, the un-eroded part surfaces
        (encoder pretraining, stage i); computed once per shape and cached
        in memory.
    seed : int, default 0
    repeat_bars : int, default 4

    Item (dict of tensors; P parts, N = 2048, Q = n_queries, M = 1024)
    -------------------------------------------------------------------
    ``part_points`` (P,N,3) float32
        Eroded part points in the object frame (the parts are already
        aligned), sorted by distance to the joint; zeros for absent parts.
    ``part_normals`` (P,N,3) float32
    ``present`` (P,) bool
    ``sample_points`` (Q,3) float32, ``sample_occupancy`` (Q,) float32
        Joint-focused occupancy queries and their 0/1 targets.
    ``match_points`` (M,3) float32, ``match_normals`` (M,3) float32
        Surface points near the joints for L_match.
    ``sample_joint`` (Q,) int64, ``match_joint`` (M,) int64
        Only for datasets built with ``balance="joints"``
        (:func:`coalesce_lite.data.build_training_dataset`): the joint of each
        query (-1 outside the joint volume) and of each match point; the same
        subset as ``sample_points``.  :attr:`has_joints` says whether they are there.
    ``target_points`` (P,N_TARGET,3) float32
        Only with ``targets=True``.
    ``index`` int64

    Examples
    --------
    >>> data = JointData("data/mug", n_queries=2048)         # doctest: +SKIP
    >>> data.set_epoch(3)                                          # doctest: +SKIP
    >>> data[0]["sample_points"].shape                             # doctest: +SKIP
    torch.Size([2048, 3])
    """

    def __init__(self, dataset, split: str = "train", n_queries=None, *, targets: bool = False,
                 seed: int = 0, repeat_bars: int = REPEAT_BARS):
        self.dataset = open_training_dataset(dataset)
        self.split = split
        self.items = _items(self.dataset, split, repeat_bars)
        self.part_names = list(data_gen.PART_NAMES[self.dataset.category])
        self.n_stored = int(self.dataset.config["extras_config"]["n_samples"])
        #: whether items carry ``sample_joint`` and ``match_joint``
        self.has_joints = self.dataset.config["extras_config"].get("balance", "none") != "none"
        self._keys = _JOINT_KEYS + (_BALANCE_KEYS if self.has_joints else ())
        self.seed = check_seed(seed)
        self.targets = bool(targets)
        self.epoch = 0
        self._cache = {}
        self.set_queries(n_queries)

    def set_queries(self, n_queries) -> None:
        """Change the number of occupancy queries per item (``None``: all stored)."""
        if n_queries is None:
            n_queries = self.n_stored
        n_queries = check_positive_int(n_queries, "n_queries")
        if n_queries > self.n_stored:
            raise ValueError(f"n_queries = {n_queries} exceeds the {self.n_stored} occupancy "
                             f"samples stored per shape in {str(self.dataset.folder)!r}")
        self.n_queries = int(n_queries)

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose query subsets the items draw."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def _targets(self, i: int, present: np.ndarray) -> np.ndarray:
        if i not in self._cache:
            m = _read(self.dataset.paths[i], ("vertices", "faces", "face_labels", "seed"),
                      self.dataset.config_hash)
            self._cache[i] = part_surface_points(m["vertices"], m["faces"], m["face_labels"],
                                                 present, n=N_TARGET, seed=int(m["seed"]))
        return self._cache[i]

    def __getitem__(self, k: int) -> dict:
        i = self.items[k]
        a = _read(self.dataset.paths[i], self._keys, self.dataset.config_hash)
        points, occupancy = a["sample_points"], a["sample_occupancy"]
        joint = a.get("sample_joint")
        if self.n_queries < len(points):
            rng = np.random.default_rng([self.seed, self.epoch, k])
            pick = rng.choice(len(points), size=self.n_queries, replace=False)
            points, occupancy = points[pick], occupancy[pick]
            joint = None if joint is None else joint[pick]
        present = a["present"].astype(bool)
        item = {
            "part_points": torch.from_numpy(a["part_points"].astype(np.float32)),
            "part_normals": torch.from_numpy(a["part_normals"].astype(np.float32)),
            "present": torch.from_numpy(present),
            "sample_points": torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32)),
            "sample_occupancy": torch.from_numpy(occupancy.astype(np.float32)),
            "match_points": torch.from_numpy(a["match_points"].astype(np.float32)),
            "match_normals": torch.from_numpy(a["match_normals"].astype(np.float32)),
            "index": torch.tensor(i, dtype=torch.int64),
        }
        if self.has_joints:
            item["sample_joint"] = torch.from_numpy(joint.astype(np.int64))
            item["match_joint"] = torch.from_numpy(a["match_joint"].astype(np.int64))
        if self.targets:
            item["target_points"] = torch.from_numpy(self._targets(i, present))
        return item
