"""Checkpoints: trained weights plus what is needed to trust and resume them.

A checkpoint is one file written with :func:`torch.save` and read back with
``torch.load(weights_only=True)``, so loading never runs pickled code. It
holds a plain dict::

    {"format": "coalesce_lite-checkpoint", "format_version": 1,
     "metadata": {...}, "state_dict": {...}}

``metadata`` may only contain dicts, lists, tuples, str, int, float, bool,
None and tensors (checked on saving). The training loops of
:mod:`coalesce_lite.train` store:

=====================  =========================================================
key                    meaning
=====================  =========================================================
``kind``               ``"alignment"`` or ``"joints"``
``category``           ``"chair"`` or ``"mug"``
``part_names``         list of str, the network's part order
``config``             network size, ``"lite"`` or ``"paper"``
``data_config_hash``   configuration hash of the training dataset
``library_version``    ``__version__`` at saving time
``epoch``              completed epochs (all stages together for joints)
``settings``           training arguments (epochs, seed, batch size, ...)
``history``            list of per-epoch loss rows (the CSV, as dicts)
``resume``             optimizer state and other modules' weights for resuming
``frame``              joints: the network's frame, filled in from the model
                       (``"object"`` is assumed where it is missing)
``decoder``            joints: the decoder kind, ``"imnet"`` or ``"local"``
                       (:data:`DECODERS`), filled in from the model
                       (``"imnet"`` is assumed where it is missing: every
                       checkpoint written before the local decoder existed)
=====================  =========================================================

Only ``kind``, ``category``, ``part_names`` and ``config`` are required.
Writing is atomic (a temporary file in the same folder, then
:func:`os.replace`): a crash leaves the previous checkpoint or the new one,
never half a file.

>>> from coalesce_lite.nn.alignment import AlignmentNet             # doctest: +SKIP
>>> net = AlignmentNet(["body", "handle"])                           # doctest: +SKIP
>>> save_checkpoint("mug.pt", net, metadata={"kind": "alignment", "category": "mug",
...                 "part_names": ["body", "handle"], "config": "lite"})   # doctest: +SKIP
>>> net2, meta = load_checkpoint("mug.pt", kind="alignment", category="mug")  # doctest: +SKIP
"""
from __future__ import annotations

from pathlib import Path

import torch

from data_gen.io import atomic_write

from ._checks import check_device   # re-exported: checkpoint.check_device
from .settings import DECODERS      # re-exported: checkpoint.DECODERS

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint", "read_checkpoint",
           "make_model", "check_device", "FORMAT", "FORMAT_VERSION", "KINDS", "CONFIGS", "DECODERS"]

FORMAT = "coalesce_lite-checkpoint"
FORMAT_VERSION = 1
KINDS = ("alignment", "joints")
CONFIGS = ("lite", "paper")
# DECODERS: the decoder kinds of joint networks (metadata key ``decoder``), from coalesce_lite.settings.
REQUIRED = ("kind", "category", "part_names", "config")
_PLAIN = (str, int, float, bool, type(None))


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: corrupted, or made for something else."""


def _check_plain(value, where: str) -> None:
    """Refuse anything that ``torch.load(weights_only=True)`` would not read back."""
    if isinstance(value, _PLAIN) or isinstance(value, torch.Tensor):
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, (str, int)):
                raise ValueError(f"metadata key {where}[{k!r}] must be a str or int")
            _check_plain(v, f"{where}[{k!r}]")
        return
    if isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
        return
    raise ValueError(f"metadata {where} is a {type(value).__name__}; only dicts, lists, tuples, "
                     f"str, int, float, bool, None and tensors can be stored "
                     f"(convert numpy arrays to lists or tensors, paths to str)")


def _check_metadata(metadata) -> dict:
    if not isinstance(metadata, dict):
        raise ValueError(f"metadata must be a dict, got {type(metadata).__name__}")
    missing = [k for k in REQUIRED if k not in metadata]
    if missing:
        raise ValueError(f"metadata lacks {missing}: a checkpoint must say its kind, "
                         f"category, part_names and config")
    if metadata["kind"] not in KINDS:
        raise ValueError(f"metadata kind must be one of {list(KINDS)}, got {metadata['kind']!r}")
    if metadata["config"] not in CONFIGS:
        raise ValueError(f"metadata config must be one of {list(CONFIGS)}, "
                         f"got {metadata['config']!r}")
    names = metadata["part_names"]
    if not isinstance(names, (list, tuple)) or not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"metadata part_names must be a non-empty list of str, got {names!r}")
    if "decoder" in metadata and metadata["decoder"] not in DECODERS:
        raise ValueError(f"metadata decoder must be one of {list(DECODERS)}, got {metadata['decoder']!r}")
    _check_plain(metadata, "metadata")
    return metadata


def save_checkpoint(path, model, *, metadata) -> Path:
    """Write ``model``'s weights and ``metadata`` to ``path``, atomically.

    Parameters
    ----------
    path : str or Path
        Destination file (its folder is created if missing).
    model : torch.nn.Module
        Its ``state_dict()`` is stored (tensors are saved as they are, on
        their device; :func:`load_checkpoint` maps them to the one asked for).
    metadata : dict
        At least ``kind``, ``category``, ``part_names``, ``config`` (see the
        module docstring); plain values and tensors only.
        ``library_version`` is filled in when missing.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        Missing or invalid metadata, a value that ``weights_only`` loading
        could not read back, or a folder that cannot be created.

    Examples
    --------
    >>> save_checkpoint("net.pt", net, metadata=meta)   # doctest: +SKIP
    PosixPath('net.pt')
    """
    if not isinstance(model, torch.nn.Module):
        raise ValueError(f"model must be a torch.nn.Module, got {type(model).__name__}")
    metadata = dict(_check_metadata(metadata))
    if isinstance(getattr(model, "frame", None), str):       # joint networks: their coordinate frame
        metadata.setdefault("frame", model.frame)
    if isinstance(getattr(model, "decoder_kind", None), str):  # joint networks: their decoder kind
        metadata.setdefault("decoder", model.decoder_kind)
        if metadata["decoder"] != model.decoder_kind:
            raise ValueError(f"metadata decoder is {metadata['decoder']!r}, but the model has the "
                             f"{model.decoder_kind!r} decoder")
    metadata = _check_metadata(metadata)
    if "library_version" not in metadata:
        from .versions import __version__
        metadata["library_version"] = __version__
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"cannot create the folder of checkpoint {str(path)!r}: "
                         f"{err.strerror}") from None
    if path.is_dir():
        raise ValueError(f"checkpoint path {str(path)!r} is a folder")
    payload = {"format": FORMAT, "format_version": FORMAT_VERSION, "metadata": metadata,
               "state_dict": model.state_dict()}
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def read_checkpoint(path, *, kind=None, category=None, config=None, device="cpu"):
    """Read a checkpoint file without building a network.

    Same checks as :func:`load_checkpoint`.

    Returns
    -------
    state_dict : dict of str -> torch.Tensor
        On ``device``.
    metadata : dict
    """
    device = check_device(device)
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    if path.is_dir():
        raise CheckpointError(f"checkpoint {str(path)!r} is a folder, not a file")
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as err:  # truncated zip, garbage bytes, a pickle with code in it, ...
        raise CheckpointError(f"{str(path)!r} is corrupted or not a coalesce_lite checkpoint "
                              f"({type(err).__name__})") from None
    if (not isinstance(payload, dict) or payload.get("format") != FORMAT
            or not isinstance(payload.get("metadata"), dict)
            or not isinstance(payload.get("state_dict"), dict)):
        raise CheckpointError(f"{str(path)!r} is corrupted or not a coalesce_lite checkpoint "
                              f"(no {FORMAT} header)")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{str(path)!r} has checkpoint format version "
                              f"{payload.get('format_version')}, this code reads {FORMAT_VERSION}")
    metadata = payload["metadata"]
    for key, want in (("kind", kind), ("category", category), ("config", config)):
        got = metadata.get(key)
        if want is not None and got != want:
            raise CheckpointError(f"checkpoint {str(path)!r} has {key} {got!r}, expected {want!r}")
    return payload["state_dict"], metadata


def make_model(kind: str, part_names, config: str = "lite", frame: str = "joint", decoder: str = "imnet",
               category=None):
    """A fresh network of ``kind`` (``"alignment"`` or ``"joints"``) for these parts of
    ``category`` (``frame`` and ``decoder``: joints only)."""
    if kind == "alignment":
        from .nn.alignment import AlignmentNet
        return AlignmentNet(list(part_names), config=config, category=category)
    if kind == "joints":
        from .nn.joint import JointSynthesisNet
        return JointSynthesisNet(list(part_names), config=config, frame=frame, decoder=decoder,
                                 category=category)
    raise ValueError(f"kind must be one of {list(KINDS)}, got {kind!r}")


def load_checkpoint(path, *, kind=None, category=None, config=None, device="cpu"):
    """Rebuild the network saved in ``path`` and load its weights.

    Parameters
    ----------
    path : str or Path
    kind, category, config : str, optional
        When given, the checkpoint must have been made for them (for
        example ``kind="joints", category="mug", config="lite"``).
    device : str or torch.device, default "cpu"
        Where the network and the metadata tensors go.

    Returns
    -------
    model : AlignmentNet or JointSynthesisNet
        In eval mode, on ``device``.
    metadata : dict
        See the module docstring.

    Raises
    ------
    CheckpointError
        Missing file; a truncated or garbage file ("corrupted or not a
        coalesce_lite checkpoint"); another kind, category or config than
        asked for (the message names expected and found); weights that do
        not fit the network.

    Examples
    --------
    >>> net, meta = load_checkpoint("chair_alignment.pt", kind="alignment",
    ...                             category="chair")              # doctest: +SKIP
    >>> meta["epoch"], meta["config"]                              # doctest: +SKIP
    (20, 'lite')
    """
    state, metadata = read_checkpoint(path, kind=kind, category=category, config=config,
                                      device=device)
    try:
        _check_metadata(metadata)
    except ValueError as err:
        raise CheckpointError(f"checkpoint {str(path)!r} has invalid metadata: {err}") from None
    model = make_model(metadata["kind"], metadata["part_names"], metadata["config"],
                       frame=metadata.get("frame", "object"), decoder=metadata.get("decoder", "imnet"),
                       category=metadata["category"])
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        first = str(err).strip().splitlines()
        raise CheckpointError(f"the weights in {str(path)!r} do not fit the current "
                              f"{metadata['kind']} network ({first[0] if first else err})") from None
    return model.to(check_device(device)).eval(), metadata
