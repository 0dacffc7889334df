"""Datasets of generated shapes on disk: build, resume, load.

A dataset is a folder with one ``.npz`` file per shape and a
``manifest.json`` that says how the shapes were made::

    DIR/
        manifest.json
        shape_00000.npz      shape 0, generator seed = seed + 0
        shape_00001.npz      shape 1, generator seed = seed + 1
        ...

Shape files (``numpy.savez``, uncompressed, no pickles)
-------------------------------------------------------
==================  ==============  ==============================================
key                 dtype, shape    meaning
==================  ==============  ==============================================
``vertices``        float64 (V, 3)  normalised mesh (bbox centre 0, diagonal 1)
``faces``           int64 (F, 3)    watertight triangle mesh
``face_labels``     int64 (F,)      part index of each face
``part_names``      str (P,)        every part name of the category, label order
``category``        str ()          ``"chair"`` or ``"mug"``
``index``           int64 ()        position ``i`` in the dataset
``seed``            int64 ()        generator seed, ``seed + i``
``style``           str ()          JSON object of the discrete style choices
``family``          str ()          design family (``"classic"``, ``"stool"``, ...)
``params``          str ()          JSON object of the continuous parameters
``config_hash``     str ()          hash of the configuration (see below)
*extras*            any numeric     arrays returned by ``extras(shape)``
==================  ==============  ==============================================

:meth:`Dataset.load` decodes the scalar entries (``style`` and ``params`` to
dicts, ``part_names`` to a list, ...) and returns the arrays as they are.
Files written before families existed have no ``family`` entry: they load
as ``"classic"``.

Manifest
--------
``manifest.json`` holds ``format`` (``"coalesce_lite-dataset"``),
``format_version`` (1), ``config`` (``category``, ``count``, ``seed``,
``generator``, ``generator_version``, ``extras_config`` and, only when it is
not the default ``("classic",)``, ``families``), ``config_hash``,
``complete`` (false while a build runs or after an interrupt), ``split`` (the
rule and the ``train``/``test`` index lists) and ``shapes`` (per shape: file,
seed, split, style and, only with non-default ``families``, ``family``).

Families
--------
``build_dataset(..., families=("classic", "stool"))`` mixes design families
(``data_gen.FAMILIES``).  Shape ``i`` gets the family
``families[k]`` with ``k`` drawn from ``default_rng([FAMILY_STREAM, seed + i])``
(:func:`family_of`): a stream of its own, so the split (by seed) is the same
as without families, and a shape's family depends only on its seed and the
``families`` tuple (in its order).  The tuple is part of the configuration
hash; the default ``("classic",)`` leaves ``config`` (and so the hash) and
the manifest exactly as they were before families existed, so that older
datasets stay valid.  To hold one family out, build it into another folder
(``families=("stool",)``) and train on a dataset without it.

Configuration hash
------------------
The first 16 hex digits of the sha256 of the canonical JSON (sorted keys, no
spaces) of everything that decides a shape file's content: format version,
category, first seed, generator name and version, ``extras_config`` and
(when not the default) ``families``.
``count`` is *not* hashed: shape ``i`` depends only on ``seed + i``, so a
dataset can grow (build 64, later 128) and keep its first files.  Building
into a folder whose manifest (or whose shape files) carry a different hash is
refused with a ValueError that shows both hashes; pass ``overwrite=True``
(``--overwrite`` on the command line) to delete the old shapes and rebuild.

Split
-----
The shape with generator seed ``s`` is a test shape when ``s % 5 == 4`` and a
training shape otherwise: exactly 20 % of any five consecutive seeds (the
paper's 80/20 split), fixed for a shape whatever ``count`` is, so a grown
dataset keeps its test set, and two datasets that share seeds agree on them.
A dataset of fewer than five shapes can have an empty test set.

Writing is atomic: each file is written to ``NAME.tmp`` in the same folder and
moved into place with :func:`os.replace`, so an interrupted build leaves
complete files only, and running the same build again resumes it (shapes
whose file loads and carries the right hash are kept, not rewritten).  One
build per folder at a time.

>>> ds = build_dataset("chair", 5, "/tmp/chairs", progress=False)   # doctest: +SKIP
>>> len(ds), ds.train_indices, ds.test_indices                      # doctest: +SKIP
(5, [0, 1, 2, 3], [4])
>>> mesh, face_labels, part_names = ds.shape(0)                     # doctest: +SKIP
"""
from __future__ import annotations

import hashlib
import importlib
import json
import os
from pathlib import Path

import numpy as np

from .io import atomic_write

__all__ = ["Dataset", "build_dataset", "load_dataset", "config_hash", "split_of", "family_of",
           "FORMAT_VERSION", "DEFAULT_FAMILIES"]

FORMAT = "coalesce_lite-dataset"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
SPLIT_RULE = "test if generator seed % 5 == 4, else train"
_RESERVED = ("vertices", "faces", "face_labels", "part_names", "category", "index", "seed",
             "style", "params", "config_hash")
#: Keys that extras may not use: the reserved ones and ``family`` (optional in
#: a shape file: files from before families existed lack it).
_NOT_EXTRAS = _RESERVED + ("family",)
#: The families of a dataset unless told otherwise (the original generator).
DEFAULT_FAMILIES = ("classic",)
#: Entropy word of the family stream (``"FAMI"``), apart from every generator stream.
FAMILY_STREAM = 0x46414D49


def shape_file(i: int) -> str:
    """File name of shape ``i``: ``shape_{i:05d}.npz``."""
    return f"shape_{i:05d}.npz"


def split_of(seed: int) -> str:
    """``"test"`` for generator seeds with ``seed % 5 == 4``, else ``"train"``.

    >>> [split_of(s) for s in range(6)]
    ['train', 'train', 'train', 'train', 'test', 'train']
    """
    return "test" if int(seed) % 5 == 4 else "train"


def family_of(seed: int, families) -> str:
    """The family of the shape with generator seed ``seed`` in a dataset of ``families``.

    One family: that one.  Several: ``families[k]`` with ``k`` uniform,
    drawn from ``numpy.random.default_rng([FAMILY_STREAM, seed])``.

    >>> family_of(7, ("classic",))
    'classic'
    >>> family_of(7, ("classic", "stool")) == family_of(7, ("classic", "stool"))
    True
    """
    families = tuple(families)
    if len(families) == 1:
        return families[0]
    k = int(np.random.default_rng([FAMILY_STREAM, int(seed)]).integers(len(families)))
    return families[k]


def _check_families(category, families) -> tuple:
    from .generate import FAMILIES
    if isinstance(families, str) or not isinstance(families, (tuple, list)):
        raise ValueError(f"families must be a tuple of family names, got {families!r}")
    families = tuple(families)
    valid = FAMILIES.get(category, ())
    if not families:
        raise ValueError(f"families must name at least one family: expected some of {valid}")
    for f in families:
        if not isinstance(f, str) or f not in valid:
            raise ValueError(f"unknown {category} family {f!r}: expected some of {valid}")
    if len(set(families)) != len(families):
        raise ValueError(f"families lists a family twice: {families}")
    return families


def config_hash(config: dict) -> str:
    """First 16 hex digits of the sha256 of ``config`` as canonical JSON.

    ``count`` is left out (see the module docstring).
    """
    hashed = {k: v for k, v in config.items() if k != "count"}
    text = json.dumps(hashed, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


# --------------------------------------------------------------------------- checks

def _check_args(category, count, seed, extras, extras_config):
    from .generate import CATEGORIES
    if category not in CATEGORIES:
        raise ValueError(f"unknown category {category!r}: expected one of {list(CATEGORIES)}")
    if isinstance(count, (bool, np.bool_)) or not isinstance(count, (int, np.integer)):
        raise ValueError(f"count must be an integer, got {count!r}")
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if extras is not None and not callable(extras):
        raise ValueError(f"extras must be a callable shape -> dict of arrays, got {type(extras).__name__}")
    if extras is not None and extras_config is None:
        raise ValueError("extras_config is required with extras: it describes them in the "
                         "configuration hash, so that datasets built differently are not mixed")
    if extras_config is not None:
        if not isinstance(extras_config, dict):
            raise ValueError(f"extras_config must be a dict, got {type(extras_config).__name__}")
        try:
            json.dumps(extras_config, sort_keys=True, allow_nan=False)
        except (TypeError, ValueError) as err:
            raise ValueError(f"extras_config must be JSON-serialisable: {err}") from None


def _prepare_folder(out) -> Path:
    """Create ``out`` if needed and prove that a file can be written there."""
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"dataset folder {str(folder)!r} is an existing file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise ValueError(f"cannot create dataset folder {str(folder)!r}: "
                         f"a part of the path is a file") from None
    except OSError as err:
        raise ValueError(f"cannot create dataset folder {str(folder)!r}: {err.strerror}") from None
    # Permission bits do not stop root; only an actual write proves writability.
    probe = folder / ".write_test.tmp"
    try:
        with open(probe, "wb") as f:
            f.write(b"ok")
        os.remove(probe)
    except OSError as err:
        raise ValueError(f"dataset folder {str(folder)!r} is not writable: {err.strerror}") from None
    return folder


# --------------------------------------------------------------------------- writing

def _write_manifest(folder: Path, manifest: dict) -> None:
    # One top-level key per line, one shape per line: readable, and diffs stay small.
    def value(key, v):
        if key == "shapes" and v:
            return "[\n" + ",\n".join("  " + json.dumps(s, sort_keys=True) for s in v) + "\n ]"
        return json.dumps(v, sort_keys=True)
    body = ",\n".join(f" {json.dumps(k)}: {value(k, v)}" for k, v in manifest.items())
    text = "{\n" + body + "\n}\n"
    atomic_write(folder / MANIFEST, lambda f: f.write(text.encode("utf-8")))


def _shape_arrays(shape, i: int, chash: str, extras, family: str = "classic") -> dict:
    arrays = {
        "vertices": np.asarray(shape.mesh.vertices, dtype=np.float64),
        "faces": np.asarray(shape.mesh.faces, dtype=np.int64),
        "face_labels": np.asarray(shape.face_labels, dtype=np.int64),
        "part_names": np.array([str(n) for n in shape.part_names]),
        "category": np.array(str(shape.category)),
        "index": np.array(i, dtype=np.int64),
        "seed": np.array(int(shape.seed), dtype=np.int64),
        "style": np.array(json.dumps(shape.style, sort_keys=True)),
        "params": np.array(json.dumps(shape.params, sort_keys=True)),
        "config_hash": np.array(chash),
        "family": np.array(str(family)),
    }
    if extras is not None:
        extra = extras(shape)
        if not isinstance(extra, dict):
            raise ValueError(f"extras must return a dict of arrays, got {type(extra).__name__}")
        for key, value in extra.items():
            if not isinstance(key, str) or not key.isidentifier():
                raise ValueError(f"extras key {key!r} is not a valid array name")
            if key in _NOT_EXTRAS:
                raise ValueError(f"extras key {key!r} clashes with a reserved key {_NOT_EXTRAS}")
            value = np.asarray(value)
            if value.dtype == object:
                raise ValueError(f"extras[{key!r}] has dtype object; only numeric or string arrays "
                                 f"can be stored without pickles")
            arrays[key] = value
    return arrays


def _existing_shape(path: Path):
    """(config_hash, index, style dict) of a readable shape file, or None."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if any(k not in data.files for k in _RESERVED):
                return None
            return str(data["config_hash"]), int(data["index"]), json.loads(str(data["style"]))
    except Exception:  # unreadable or truncated: build it again
        return None


def _generator_version(generator) -> tuple[str, str]:
    if generator is None:
        module = importlib.import_module("data_gen.generate")
        package = importlib.import_module("data_gen")
        version = getattr(module, "GENERATOR_VERSION", None) or getattr(package, "__version__", "0")
        return "data_gen.generate", str(version)
    name = f"{getattr(generator, '__module__', '?')}.{getattr(generator, '__qualname__', repr(generator))}"
    return name, str(getattr(generator, "version", "custom"))


def build_dataset(category, count, out, *, seed=0, extras=None, extras_config=None, progress=True,
                  overwrite=False, generator=None, families=DEFAULT_FAMILIES) -> "Dataset":
    """Generate ``count`` shapes into folder ``out`` (or resume an earlier build).

    Parameters
    ----------
    category : str
        One of ``data_gen.CATEGORIES``.
    count : int
        Number of shapes, at least 1. Shape ``i`` uses generator seed ``seed + i``.
    out : str or Path
        Dataset folder; created if missing.
    seed : int, default 0
        Seed of the first shape.
    extras : callable, optional
        ``extras(shape) -> dict[str, np.ndarray]``: more arrays to store with
        each shape (``coalesce_lite.data`` passes its points and samples here).
    extras_config : dict, optional
        JSON-serialisable description of ``extras``; required with ``extras``;
        part of the configuration hash.
    progress : bool, default True
        Show a tqdm progress bar.
    overwrite : bool, default False
        If the folder holds a dataset of another configuration, delete its
        shape files and build anew instead of refusing.
    generator : callable, optional
        ``generator(category, seed) -> LabeledShape``; default
        :func:`data_gen.generate`. Its name goes into the hash (for tests).
        With non-default ``families`` it is called as
        ``generator(category, seed, family=name)``.
    families : tuple of str, default ("classic",)
        Design families (``data_gen.FAMILIES[category]``) to draw from; each
        shape's family is :func:`family_of` its seed.  Part of the hash
        unless it is the default.

    Returns
    -------
    Dataset

    Raises
    ------
    ValueError
        Unknown category or family, count < 1, bad seed, ``out`` is a file
        or not writable, or ``out`` holds a dataset with a different
        configuration (other families included).

    Examples
    --------
    >>> ds = build_dataset("mug", 3, "/tmp/mugs", progress=False)   # doctest: +SKIP
    >>> ds.config_hash                                              # doctest: +SKIP
    '...16 hex digits...'
    """
    _check_args(category, count, seed, extras, extras_config)
    families = _check_families(category, families)
    count, seed = int(count), int(seed)
    folder = _prepare_folder(out)
    gen_name, gen_version = _generator_version(generator)
    if generator is None:
        from .generate import generate as generator
    config = {"format_version": FORMAT_VERSION, "category": category, "count": count, "seed": seed,
              "generator": gen_name, "generator_version": gen_version, "extras_config": extras_config}
    mixed = families != DEFAULT_FAMILIES
    if mixed:  # the default adds nothing: older datasets keep their hash
        config["families"] = list(families)
    chash = config_hash(config)

    _check_existing(folder, chash, overwrite)
    for stale in folder.glob("*.tmp"):  # left by a process that was killed outright
        stale.unlink()

    records = []
    manifest = {"format": FORMAT, "format_version": FORMAT_VERSION, "config": config,
                "config_hash": chash, "complete": False, "split": None, "shapes": records}
    _write_manifest(folder, manifest)

    from tqdm.auto import tqdm
    bar = tqdm(total=count, desc=f"{category} dataset", unit="shape", disable=not progress)
    kept = 0
    try:
        for i in range(count):
            path = folder / shape_file(i)
            family = family_of(seed + i, families)
            found = _existing_shape(path) if path.exists() else None
            if found is not None and found[:2] == (chash, i):
                style = found[2]
                kept += 1
            else:
                try:
                    if mixed:
                        shape = generator(category, seed + i, family=family)
                    else:
                        shape = generator(category, seed + i)
                except ValueError as err:
                    raise ValueError(f"shape {i} ({category}, seed {seed + i}) failed: {err}") from err
                arrays = _shape_arrays(shape, i, chash, extras, family)
                atomic_write(path, lambda f: np.savez(f, **arrays))
                style = dict(shape.style)
            record = {"file": path.name, "seed": seed + i, "split": split_of(seed + i), "style": style}
            if mixed:
                record["family"] = family
            records.append(record)
            bar.update(1)
            if kept:
                bar.set_postfix(kept=kept, refresh=False)
    finally:
        bar.close()

    manifest["complete"] = True
    manifest["split"] = {"rule": SPLIT_RULE,
                         "train": [i for i, r in enumerate(records) if r["split"] == "train"],
                         "test": [i for i, r in enumerate(records) if r["split"] == "test"]}
    _write_manifest(folder, manifest)
    return load_dataset(folder)


def _check_existing(folder: Path, chash: str, overwrite: bool) -> None:
    """Refuse (or, with overwrite, clear) a folder built with another configuration."""
    old = None
    manifest_path = folder / MANIFEST
    if manifest_path.exists():
        try:
            old = json.loads(manifest_path.read_text()).get("config_hash")
        except (OSError, ValueError, AttributeError):
            old = "unreadable"
    if old is None:
        # No manifest: the shape files themselves must agree.
        for path in sorted(folder.glob("shape_*.npz")):
            found = _existing_shape(path)
            if found is not None and found[0] != chash:
                old = found[0]
                break
    if old is None or old == chash:
        return
    if not overwrite:
        raise ValueError(
            f"dataset folder {str(folder)!r} was built with another configuration (hash {old}, "
            f"this build {chash}); use another folder, or overwrite=True (--overwrite) to rebuild it")
    for path in folder.glob("shape_*.npz"):
        path.unlink()
    if manifest_path.exists():
        manifest_path.unlink()


# --------------------------------------------------------------------------- reading

class Dataset:
    """A built dataset folder (see the module docstring for the format).

    Attributes
    ----------
    folder : Path
    manifest : dict
        The parsed ``manifest.json``.
    config : dict
        ``category``, ``count``, ``seed``, ``generator``, ``generator_version``,
        ``extras_config``, ``format_version``.
    config_hash : str
    paths : list of Path
        Shape files, in index order.
    train, test : list of Path
        Shape files of each split.
    train_indices, test_indices : list of int
    seeds : list of int
        Generator seed of each shape.
    styles : list of dict
        Style choices of each shape, read from the manifest (no file opened),
        e.g. to oversample ``back == "bars"`` chairs.
    families : list of str
        Design family of each shape, from the manifest (``"classic"`` for
        every shape of a dataset built with the default families).
    family_options : tuple of str
        The ``families`` the dataset was built with (``("classic",)`` by default).

    Examples
    --------
    >>> ds = load_dataset("/tmp/chairs")                               # doctest: +SKIP
    >>> bars = [i for i in ds.train_indices if ds.styles[i]["back"] == "bars"]   # doctest: +SKIP
    >>> ds.load(0)["vertices"].shape                                   # doctest: +SKIP
    (1234, 3)
    """

    def __init__(self, folder, manifest: dict):
        self.folder = Path(folder)
        self.manifest = manifest
        self.config = manifest["config"]
        self.config_hash = manifest["config_hash"]
        shapes = manifest["shapes"]
        self.paths = [self.folder / s["file"] for s in shapes]
        self.seeds = [int(s["seed"]) for s in shapes]
        self.styles = [dict(s["style"]) for s in shapes]
        self.families = [str(s.get("family", "classic")) for s in shapes]
        self.family_options = tuple(self.config.get("families", DEFAULT_FAMILIES))
        self.train_indices = list(manifest["split"]["train"])
        self.test_indices = list(manifest["split"]["test"])
        self.train = [self.paths[i] for i in self.train_indices]
        self.test = [self.paths[i] for i in self.test_indices]

    @property
    def category(self) -> str:
        return self.config["category"]

    def __len__(self) -> int:
        return len(self.paths)

    def __repr__(self) -> str:
        return (f"Dataset({self.category!r}, {len(self)} shapes, train {len(self.train)}, "
                f"test {len(self.test)}, hash {self.config_hash})")

    def _index(self, i) -> int:
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"shape index must be an integer, got {i!r}")
        if not -len(self) <= i < len(self):
            raise IndexError(f"shape index {i} out of range for a dataset of {len(self)} shapes")
        return int(i) % len(self)

    def load(self, i) -> dict:
        """All arrays of shape ``i``.

        Returns
        -------
        dict
            ``vertices`` (V,3) float64, ``faces`` (F,3) int64, ``face_labels``
            (F,) int64, the extras arrays as stored; decoded: ``part_names``
            list of str, ``category`` str, ``index`` and ``seed`` int,
            ``style`` and ``params`` dicts, ``config_hash`` str, ``family``
            str (``"classic"`` for files written before families existed).
        """
        i = self._index(i)
        with np.load(self.paths[i], allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
        if str(out["config_hash"]) != self.config_hash:
            raise ValueError(f"{self.paths[i].name} carries hash {out['config_hash']}, "
                             f"the manifest {self.config_hash}: rebuild the dataset")
        out["part_names"] = [str(n) for n in out["part_names"]]
        out["family"] = str(out.get("family", "classic"))
        for key in ("category", "config_hash"):
            out[key] = str(out[key])
        for key in ("index", "seed"):
            out[key] = int(out[key])
        for key in ("style", "params"):
            out[key] = json.loads(str(out[key]))
        return out

    def shape(self, i):
        """``(mesh, face_labels, part_names)`` of shape ``i``.

        Returns
        -------
        mesh : trimesh.Trimesh
        face_labels : (F,) int64
        part_names : list of str
        """
        import trimesh
        data = self.load(i)
        mesh = trimesh.Trimesh(data["vertices"], data["faces"], process=False)
        return mesh, data["face_labels"], data["part_names"]


def load_dataset(folder) -> Dataset:
    """Open a dataset folder written by :func:`build_dataset`.

    Raises
    ------
    ValueError
        The folder or its manifest is missing or unreadable, the build was
        not finished (run it again to resume), or shape files are missing.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"dataset folder {str(folder)!r} does not exist or is not a folder")
    path = folder / MANIFEST
    if not path.is_file():
        raise ValueError(f"{str(folder)!r} is not a dataset: it has no {MANIFEST}")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"cannot read {str(path)!r}: {err}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ValueError(f"{str(path)!r} is not a {FORMAT} manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{str(path)!r} has format version {manifest.get('format_version')}, "
                         f"this code reads version {FORMAT_VERSION}: rebuild the dataset")
    if not manifest.get("complete"):
        raise ValueError(f"the dataset in {str(folder)!r} is incomplete (its build was interrupted); "
                         f"run the same build again to resume it")
    missing = [s["file"] for s in manifest["shapes"] if not (folder / s["file"]).is_file()]
    if missing:
        raise ValueError(f"the dataset in {str(folder)!r} lacks {len(missing)} shape files "
                         f"(first: {missing[0]}); run the build again")
    return Dataset(folder, manifest)
