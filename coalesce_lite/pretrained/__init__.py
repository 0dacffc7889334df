"""The pretrained networks shipped with the package, and how to make your own.

Files (``<kind>_<category>_<config>.pt`` in this folder), each produced by
the commands in ``README.md`` of this folder from a dataset that
``coalesce-lite data build`` makes, then stripped of its training state by
:func:`export_pretrained` (weights, metadata and the loss history stay;
optimizer state and the stage-i point decoder go).

>>> from coalesce_lite.pretrained import load_pretrained, available
>>> sorted(available())                                       # doctest: +SKIP
[('alignment', 'chair', 'lite'), ('alignment', 'mug', 'lite'), ('joints', 'chair', 'lite'), ('joints', 'mug', 'lite')]
>>> net, meta = load_pretrained("alignment", "mug")            # doctest: +SKIP
>>> meta["category"], meta["part_names"]                       # doctest: +SKIP
('mug', ['body', 'handle'])
"""
from __future__ import annotations

from pathlib import Path

from ..checkpoint import KINDS, CheckpointError, load_checkpoint, save_checkpoint

__all__ = ["FOLDER", "BASELINE_KINDS", "available", "pretrained_path", "load_pretrained",
           "export_pretrained"]

#: Folder holding the shipped ``.pt`` files.
FOLDER = Path(__file__).resolve().parent
#: The trained baselines (:mod:`coalesce_lite.baselines`): joint synthesis networks whose
#: checkpoints carry ``baseline`` in their metadata, shipped as ``<baseline>_<category>_<config>.pt``.
BASELINE_KINDS = ("uneroded", "whole")


def _check(kind, category, config):
    import data_gen
    from ..checkpoint import CONFIGS
    if kind not in KINDS + BASELINE_KINDS:
        raise ValueError(f"kind must be one of {list(KINDS + BASELINE_KINDS)}, got {kind!r}")
    if category not in data_gen.CATEGORIES:
        raise ValueError(f"category must be one of {list(data_gen.CATEGORIES)}, got {category!r}")
    if config not in CONFIGS:
        raise ValueError(f"config must be one of {list(CONFIGS)}, got {config!r}")


def pretrained_path(kind: str, category: str, config: str = "lite", decoder=None) -> Path:
    """Path of the shipped file for ``(kind, category, config)`` (it may not exist).

    ``decoder`` (``"imnet"`` or ``"local"``, joint networks only) names the file of the joint
    network with that decoder that ships *besides* the default one,
    ``joints_<category>_<config>_<decoder>.pt``; :func:`load_pretrained` looks there when the
    default file has the other decoder.
    """
    _check(kind, category, config)
    if decoder is None:
        return FOLDER / f"{kind}_{category}_{config}.pt"
    from ..checkpoint import DECODERS
    if kind != "joints":
        raise ValueError(f"decoder applies to the joint networks only (kind 'joints'), got kind {kind!r}")
    if decoder not in DECODERS:
        raise ValueError(f"decoder must be one of {list(DECODERS)} or None, got {decoder!r}")
    return FOLDER / f"{kind}_{category}_{config}_{decoder}.pt"


def available() -> list:
    """``(kind, category, config)`` of every shipped file; ``(kind, category, config, decoder)``
    for a joint network shipped besides the default one (:func:`pretrained_path`)."""
    out = []
    for path in sorted(FOLDER.glob("*.pt")):
        parts = path.stem.split("_")
        if len(parts) in (3, 4):
            out.append(tuple(parts))
    return out


def load_pretrained(kind: str, category: str, config: str = "lite", *, decoder=None, device="cpu"):
    """Load a shipped network.

    Parameters
    ----------
    kind : {"alignment", "joints", "uneroded", "whole"}
        The method's networks, or a trained baseline's joint network
        (:data:`BASELINE_KINDS`).
    category : {"chair", "mug"}
    config : {"lite", "paper"}
        Only ``"lite"`` networks are shipped.
    decoder : {None, "imnet", "local"}
        Joint networks only. None: the default joint network (the decoder that connects
        better on held-out shapes, ``README.md`` of this folder); ``"imnet"``: the paper's
        IM-NET decoder, ``"local"``: the decoder that also sees local part features,
        whichever of the two files holds it.
    device : str or torch.device

    Returns
    -------
    model : AlignmentNet or JointSynthesisNet, eval mode
    metadata : dict
        Category, part names, configuration, training settings and history,
        data configuration hash, library version.

    Raises
    ------
    ValueError
        Unknown kind, category or config.
    CheckpointError
        No shipped file for this combination (names the ones there are), or
        a damaged file.
    """
    path = pretrained_path(kind, category, config)
    if decoder is not None:                  # the file shipped besides the default, else the default
        other = pretrained_path(kind, category, config, decoder)   # checks kind and decoder
        if other.exists():
            path = other
    if not path.exists():
        have = ", ".join("/".join(k) for k in available()) or "none"
        how = (f"'coalesce-lite train {kind} --category {category}'" if kind in KINDS else
               "the commands in coalesce_lite/pretrained/README.md")
        what = kind if decoder is None else f"{kind} ({decoder} decoder)"
        raise CheckpointError(f"no pretrained {what} network for {category!r} ({config}) ships "
                              f"with this package (shipped: {have}); train one with {how}")
    if kind in KINDS:
        model, meta = load_checkpoint(path, kind=kind, category=category, config=config, device=device)
        if decoder is not None and meta.get("decoder", "imnet") != decoder:
            raise CheckpointError(f"{str(path)!r} holds a network with the {meta.get('decoder', 'imnet')!r} "
                                  f"decoder, not {decoder!r}")
        return model, meta
    model, meta = load_checkpoint(path, kind="joints", category=category, config=config, device=device)
    if meta.get("baseline") != kind:
        raise CheckpointError(f"{str(path)!r} holds the {meta.get('baseline') or 'method'!r} "
                              f"network, not the {kind!r} baseline")
    return model, meta


def export_pretrained(checkpoint, out=None) -> Path:
    """Copy a training checkpoint without its resume state (optimizer, point decoder).

    Parameters
    ----------
    checkpoint : str or Path
        Written by :mod:`coalesce_lite.train`.
    out : str or Path, optional
        Destination (default: the shipped file for its kind, category and config).

    Returns
    -------
    Path
    """
    model, meta = load_checkpoint(checkpoint)
    meta = {k: v for k, v in meta.items() if k != "resume"}
    if "data_folder" in meta:                  # only the folder's name: no path of the training machine
        meta["data_folder"] = Path(str(meta["data_folder"])).name
    if out is None:
        out = pretrained_path(meta.get("baseline") or meta["kind"], meta["category"], meta["config"])
    return save_checkpoint(out, model, metadata=meta)
