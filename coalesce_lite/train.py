"""Training loops: the part alignment network and the joint synthesis network.

:func:`train_alignment` (paper 3.1, supplement "Details of network training")
    Adam, learning rate 1e-3, batch size 8; the paper runs 200 epochs.
:func:`train_joints` (paper 3.2 and supplement), three stages:

    i.   ``pretrain`` - the two-branch part encoders with a fully connected
         :class:`~coalesce_lite.nn.joint.PointDecoder` that reconstructs each
         whole (un-eroded) part from its eroded points; chamfer loss; lr 1e-3
         halved after every fifth of the stage, down to 1.25e-4
         (paper: 100 epochs, halved every 20).
    ii.  ``mse`` - the IM-NET decoder alone (encoders frozen), L_mse,
         lr 1e-3; coarse to fine: 512 queries per shape, doubled after every
         quarter of the stage, up to ``queries`` (2048; paper: 80 epochs,
         growing to 32k queries).
    iii. ``full`` - encoders and decoder together, L_mse + ALPHA (0.2) *
         L_match, lr 3e-4 and 1e-4 for the last quarter (paper: 80 epochs,
         1e-4).

Where this differs from the paper (the measurements behind each choice are in
``coalesce_lite/pretrained/README.md``, "Training choices"):

* batches of 4 shapes with 2048 random queries each, redrawn every epoch, instead
  of one shape with all its queries: on a CPU a step of 4 x 2048 costs about what
  one of 1 x 16384 does, and sees four shapes;
* stage-iii lr 3e-4, with 1e-4 for the last quarter, instead of 1e-4 throughout;
* the joint frame of :class:`~coalesce_lite.nn.joint.JointSynthesisNet` (origin at
  the joint centre) by default;
* thousands of generated shapes rather than hundreds: procedural data is cheap,
  and with few shapes the test loss stops falling early.

Both loops compute the PointNet++ sampling and grouping indices of each
part cloud once and look them up in later epochs (``index_cache``;
:class:`~coalesce_lite.nn.pointnet2.IndexCache`): the same losses, bit for
bit, in less time (``benchmarks/bench_training.py``).

Both loops are seeded (the weights from ``torch.manual_seed(seed)``, each
epoch's shuffling and query subsets from ``(seed, epoch)``; ``num_workers=0``;
the caller's global random state is left as it was), show tqdm progress
bars, write one CSV row of losses per epoch next to the checkpoint
(``out.with_suffix(".csv")``) and save the checkpoint after every epoch
(atomically; :mod:`coalesce_lite.checkpoint`). ``resume=PATH`` continues
from a checkpoint: weights, optimizer state and the epoch counter come
back, and since every epoch's randomness depends only on ``(seed, epoch)``,
the resumed run computes the same losses as an uninterrupted one (on the
same device and thread count).

Default epoch counts are sized for a 2-core CPU, not for the paper. Use one
torch thread on a shared machine (two threads contend with whatever else runs;
``benchmarks/README.md`` has the timings). The shipped networks, their
commands and their measured times are listed in
``coalesce_lite/pretrained/README.md``; ``benchmarks/training_times.py``
prints the per-stage times from their logs.

>>> from coalesce_lite.train import train_alignment
>>> run = train_alignment("data/mug", epochs=2, out="runs/mug_alignment.pt")          # doctest: +SKIP
>>> run.history[-1]["train_loss"] < run.history[0]["train_loss"]                      # doctest: +SKIP
True
"""
from __future__ import annotations

import contextlib
import csv
import io
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from data_gen.io import atomic_write

from . import losses
from ._checks import check_nonnegative_float, check_positive_float, check_positive_int, check_seed
from .checkpoint import CONFIGS, CheckpointError, check_device, read_checkpoint, save_checkpoint
from .nn.pointnet2 import IndexCache, cache_indices
from .training_data import N_TARGET, REPEAT_BARS, AlignmentData, JointData, open_training_dataset

__all__ = ["train_alignment", "train_joints", "TrainResult", "alignment_loss",
           "reconstruction_loss", "mean_transform", "make_point_decoder", "pretrain_lr",
           "query_count", "full_lr", "alignment_lr", "ALIGNMENT_SCHEDULES", "DEFAULT_ALIGNMENT_EPOCHS", "DEFAULT_JOINT_EPOCHS", "TRAINING_STAGES", "STAGES",
           "INDEX_CACHE_BYTES"]

#: Alignment epochs by default (paper: 200); 14.9 min for 800 chairs here (pretrained/README.md).
DEFAULT_ALIGNMENT_EPOCHS = 20
#: Learning-rate schedules of :func:`train_alignment` (:func:`alignment_lr`).
ALIGNMENT_SCHEDULES = ("step", "constant")
#: (pretrain, mse, full) epochs by default (paper: 100, 80, 80): the shipped networks' first run,
#: 40 min for 800 chairs and 50 min for 2000 mugs here, on a shared machine (pretrained/README.md).
DEFAULT_JOINT_EPOCHS = (1, 2, 10)
#: The three training stages of the joint network, in order (paper 3.2 and supplement).
TRAINING_STAGES = STAGES = ("pretrain", "mse", "full")
PRETRAIN_LR, PRETRAIN_LR_MIN = 1e-3, 1.25e-4
DECODER_LR = 1e-3                  # stage ii, the decoder alone
FULL_LR, FULL_LR_MIN = 3e-4, 1e-4  # stage iii, everything: 3e-4, then 1e-4 for its last quarter
FIRST_QUERIES = 512                # stage ii starts with this many queries per shape
DEFAULT_QUERIES = 2048             # queries per shape per step at the end of stage ii and in stage iii
#: Most bytes of PointNet++ indices one training run caches (``index_cache=True``); clouds beyond
#: that are computed at every step. Sizes per shape in benchmarks/README.md ("Training steps").
INDEX_CACHE_BYTES = 4 * 2 ** 30


@dataclass
class TrainResult:
    """What a training run returns.

    Attributes
    ----------
    model : torch.nn.Module
        The trained network (AlignmentNet or JointSynthesisNet), eval mode.
    history : list of dict
        One row per epoch, the rows of the CSV.
    checkpoint : Path or None
        The checkpoint written after the last epoch (None without ``out``).
    point_decoder : torch.nn.Module or None
        Joints only: the stage-i point decoder.
    """

    model: torch.nn.Module
    history: list = field(default_factory=list)
    checkpoint: Path | None = None
    point_decoder: torch.nn.Module | None = None


# --------------------------------------------------------------------------- checks



def _check_common(config, batch_size, seed, device):
    if config not in CONFIGS:
        raise ValueError(f"config must be one of {list(CONFIGS)}, got {config!r}")
    batch_size = check_positive_int(batch_size, "batch_size")
    seed = check_seed(seed)
    device = check_device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {str(device)!r} asked for, but torch sees no CUDA GPU")
    return batch_size, seed, device


def _joint_epochs(epochs) -> tuple:
    if not isinstance(epochs, (tuple, list)) or len(epochs) != 3:
        raise ValueError(f"epochs must be a (pretrain, mse, full) triple of integers, got {epochs!r}")
    counts = tuple(check_positive_int(e, f"epochs[{i}] ({STAGES[i]})", minimum=0)
                   for i, e in enumerate(epochs))
    if sum(counts) == 0:
        raise ValueError("epochs are all zero: nothing to train")
    return counts


# --------------------------------------------------------------------------- schedules

def pretrain_lr(epoch: int, epochs: int) -> float:
    """Stage-i learning rate: 1e-3 halved after every fifth of ``epochs``, floor 1.25e-4.

    >>> [pretrain_lr(e, 100) for e in (0, 19, 20, 40, 60, 99)]
    [0.001, 0.001, 0.0005, 0.00025, 0.000125, 0.000125]
    """
    halvings = (5 * epoch) // max(1, epochs)
    return max(PRETRAIN_LR * 0.5 ** halvings, PRETRAIN_LR_MIN)


def query_count(epoch: int, epochs: int, final: int = DEFAULT_QUERIES) -> int:
    """Stage-ii queries per shape, coarse to fine: 512 doubled after every quarter of ``epochs``, at most ``final``.

    >>> [query_count(e, 80, 2048) for e in (0, 19, 20, 40, 60, 79)]
    [512, 512, 1024, 2048, 2048, 2048]
    """
    doublings = (4 * epoch) // max(1, epochs)
    return int(min(FIRST_QUERIES * 2 ** doublings, final))


def full_lr(epoch: int, epochs: int) -> float:
    """Stage-iii learning rate: 3e-4, then 1e-4 for the last quarter of ``epochs``.

    >>> [full_lr(e, 8) for e in (0, 5, 6, 7)]
    [0.0003, 0.0003, 0.0001, 0.0001]
    """
    return FULL_LR if 4 * epoch < 3 * max(1, epochs) else FULL_LR_MIN


def alignment_lr(epoch: int, epochs: int, lr: float = 1e-3, schedule: str = "step") -> float:
    """Alignment learning rate: ``lr``, a tenth of it for the last quarter of ``epochs`` (``"step"``).

    ``"constant"`` keeps ``lr`` throughout (the paper's Adam at 1e-3, and the
    networks trained before the step was added).

    >>> [alignment_lr(e, 8) for e in (0, 5, 6, 7)]
    [0.001, 0.001, 0.0001, 0.0001]
    >>> alignment_lr(7, 8, schedule="constant")
    0.001
    """
    if schedule not in ALIGNMENT_SCHEDULES:
        raise ValueError(f"schedule must be one of {list(ALIGNMENT_SCHEDULES)}, got {schedule!r}")
    if schedule == "constant" or 4 * epoch < 3 * max(1, epochs):
        return lr
    return lr / 10


def _epoch_seed(seed: int, epoch: int) -> int:
    return int(np.random.SeedSequence([seed, epoch]).generate_state(1)[0])


def _loader(data, batch_size: int, seed: int, epoch: int, shuffle: bool):
    generator = torch.Generator().manual_seed(_epoch_seed(seed, epoch))
    return torch.utils.data.DataLoader(data, batch_size=batch_size, shuffle=shuffle,
                                       generator=generator, num_workers=0)


def _to(batch: dict, device) -> dict:
    return {k: v.to(device) for k, v in batch.items()}


# --------------------------------------------------------------------------- files

def _write_csv(path: Path, history: list) -> None:
    columns = list(history[0]) if history else ["epoch"]
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in history:
        writer.writerow({k: ("" if v is None else v) for k, v in row.items()})
    atomic_write(path, lambda f: f.write(text.getvalue().encode("utf-8")))


def _out_path(out):
    if out is None:
        return None
    out = Path(out)
    if out.is_dir():
        raise ValueError(f"out must be a checkpoint file path, {str(out)!r} is a folder")
    return out


def _resume_state(resume, kind, category, config, data_hash, settings, device):
    """Metadata of the checkpoint to resume, checked against this run."""
    state, meta = read_checkpoint(resume, kind=kind, category=category, config=config,
                                  device=device)
    if meta.get("data_config_hash") != data_hash:
        raise CheckpointError(f"checkpoint {str(resume)!r} was trained on data with configuration "
                              f"hash {meta.get('data_config_hash')!r}, this dataset has "
                              f"{data_hash!r}")
    state_keys = {"alignment": ("optimizer",), "joints": ("stage", "optimizer", "point_decoder")}
    saved = meta.get("resume")
    if not isinstance(saved, dict) or any(k not in saved for k in state_keys[kind]) \
            or "epoch" not in meta:
        raise CheckpointError(f"checkpoint {str(resume)!r} holds no training state to resume "
                              f"(it was not written by coalesce_lite.train)")
    old = meta.get("settings", {})
    for key in sorted(set(settings) | set(old)):      # a key only one run has differs too
        want = settings.get(key)
        if key != "epochs" and old.get(key) != want:
            raise CheckpointError(f"checkpoint {str(resume)!r} was trained with {key} = "
                                  f"{old.get(key)!r}, this run asks for {want!r}; resume with "
                                  f"the same settings (or start afresh)")
    return state, meta


def _load_weights(module, state, path) -> None:
    try:
        module.load_state_dict(state)
    except (RuntimeError, KeyError, TypeError) as err:
        first = str(err).strip().splitlines()
        raise CheckpointError(f"the weights in {str(path)!r} do not fit the current network "
                              f"({first[0] if first else type(err).__name__})") from None


class _Log:
    """History, CSV and checkpoint of one run."""

    def __init__(self, out, metadata: dict, history: list):
        self.out = out
        self.csv = out.with_suffix(".csv") if out is not None else None
        self.metadata = metadata
        self.history = list(history)
        self.written = None

    def epoch_done(self, row: dict, model, resume_state: dict) -> None:
        self.history.append(row)
        if self.out is None:
            return
        meta = dict(self.metadata, epoch=int(row["epoch"]), history=self.history,
                    resume=resume_state)
        save_checkpoint(self.out, model, metadata=meta)
        _write_csv(self.csv, self.history)
        self.written = self.out


def _metadata(kind, dataset, config, settings) -> dict:
    from .versions import __version__
    meta = {"kind": kind, "category": dataset.category,
            "part_names": list(_part_names(dataset)), "config": config,
            "data_config_hash": dataset.config_hash, "data_folder": str(dataset.folder),
            "library_version": __version__, "settings": settings}
    baseline = dataset.config["extras_config"].get("baseline")
    if baseline is not None:               # a dataset of coalesce_lite.baselines
        meta["baseline"] = baseline
    return meta


def _part_names(dataset):
    import data_gen
    return data_gen.PART_NAMES[dataset.category]


def _fork_rng(device):
    devices = [device] if device.type == "cuda" else []
    return torch.random.fork_rng(devices=devices)


def _index_memo(index_cache):
    """A :func:`~coalesce_lite.nn.pointnet2.cache_indices` block with a fresh cache, or nothing for False."""
    if not isinstance(index_cache, (bool, np.bool_)):
        raise ValueError(f"index_cache must be True or False, got {index_cache!r}")
    if not index_cache:
        return contextlib.nullcontext()
    return cache_indices(IndexCache(max_bytes=INDEX_CACHE_BYTES))


# --------------------------------------------------------------------------- alignment

def alignment_loss(translation, scale, batch) -> torch.Tensor:
    """Point-to-point L2 between the placed parts and the ground truth.

    ``placed = points * scale + translation`` per part; the loss is the mean,
    over the present parts of the batch, of the mean squared distance between
    each placed point and *the same point* in its object.

    Why not the paper's EMD: the network's input is the ground-truth part
    itself (normalised), so the correspondence between placed and true
    points is known. The placed points are a scaled, shifted copy of the
    true ones (``s' q + t'`` against ``s q + t``), and for such a pair
    matching every point with itself is an optimal EMD matching (for squared
    distances by Cauchy-Schwarz, ``sum q_i . q_pi(i) <= sum |q_i|^2``; for
    plain distances it held to 1e-7 on random cases checked in notebook 04),
    so EMD needs no assignment solver here. The L2 with that matching is what
    the authors' code minimises, it is smooth, and for centred inputs it decomposes as
    ``|t - c|^2 + (s - d)^2 mean|q|^2`` (no cross term), a clean signal for
    both outputs. An exact EMD (``losses.emd``) costs about 0.3 s per part on
    this CPU, i.e. about 1 s per chair and more than 10 minutes per epoch of
    800 chairs: far more than the network itself.

    Parameters
    ----------
    translation : (B, P, 3) float tensor
    scale : (B, P) float tensor
    batch : dict
        With ``points`` (B,P,N,3) normalised parts, ``target_points``
        (B,P,N,3) and ``present`` (B,P) bool (an :class:`AlignmentData` batch).

    Returns
    -------
    () float tensor

    Examples
    --------
    >>> b = {"points": torch.ones(1, 1, 2, 3), "target_points": torch.ones(1, 1, 2, 3),
    ...      "present": torch.ones(1, 1, dtype=torch.bool)}
    >>> float(alignment_loss(torch.zeros(1, 1, 3), torch.ones(1, 1), b))
    0.0
    """
    placed = batch["points"] * scale[..., None, None] + translation[..., None, :]
    per_part = ((placed - batch["target_points"]) ** 2).sum(-1).mean(-1)      # (B, P)
    present = batch["present"]
    if not bool(present.any()):
        raise ValueError("the batch has no present part: nothing to align")
    return per_part[present].mean()


def mean_transform(dataset):
    """Mean target translation and scale of each part over the training shapes.

    An untrained :class:`~coalesce_lite.nn.alignment.AlignmentNet` starts
    there (``init_translation``, ``init_scale``), so the first epochs refine
    instead of travelling from the origin.

    Returns
    -------
    translation : (P, 3) float64
        Mean centroid of each part (0 for a part no training shape has).
    scale : (P,) float64
        Mean bbox diagonal (0.5 for a part no training shape has).
    """
    from .training_data import read_arrays
    P = len(_part_names(dataset))
    t_sum, s_sum, count = np.zeros((P, 3)), np.zeros(P), np.zeros(P)
    for i in dataset.train_indices:
        a = read_arrays(dataset, i, ("part_points", "present"))
        for p in np.flatnonzero(a["present"]):
            pts = a["part_points"][p].astype(np.float64)
            t_sum[p] += pts.mean(axis=0)
            s_sum[p] += np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))
            count[p] += 1
    seen = count > 0
    translation = np.where(seen[:, None], t_sum / np.maximum(count, 1)[:, None], 0.0)
    scale = np.where(seen, s_sum / np.maximum(count, 1), 0.5)
    return translation, scale


def _alignment_epoch(model, data, batch_size, seed, epoch, device, optimizer, bar_desc, progress):
    from tqdm.auto import tqdm
    train = optimizer is not None
    data.set_epoch(epoch)
    loader = _loader(data, batch_size, seed, epoch, shuffle=train)
    total, count = 0.0, 0
    with torch.set_grad_enabled(train):
        for batch in tqdm(loader, desc=bar_desc, leave=False, disable=not progress):
            batch = _to(batch, device)
            translation, scale = model(batch["points"], batch["normals"], batch["present"])
            loss = alignment_loss(translation, scale, batch)
            if train:
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
            n = len(batch["points"])
            total += loss.item() * n
            count += n
    return total / count


def train_alignment(data, *, config="lite", epochs=DEFAULT_ALIGNMENT_EPOCHS, batch_size=8, lr=1e-3,
                    seed=0, device="cpu", out=None, resume=None, progress=True,
                    repeat_bars=REPEAT_BARS, index_cache=True, lr_schedule="step",
                    drop=None, mirror=0.0) -> TrainResult:
    """Train the part alignment network on a training dataset.

    Parameters
    ----------
    data : str, Path or data_gen.Dataset
        Built by :func:`coalesce_lite.data.build_training_dataset`.
    config : {"lite", "paper"}
        Network sizes (:class:`~coalesce_lite.nn.alignment.AlignmentNet`).
    epochs : int
        Total epochs (paper: 200; default :data:`DEFAULT_ALIGNMENT_EPOCHS`).
        With ``resume``, the run continues up to this total.
    batch_size : int, default 8 (paper)
    lr : float, default 1e-3 (paper; Adam)
    seed : int
    device : str or torch.device
    lr_schedule : {"step", "constant"}, default "step"
        ``"step"``: ``lr`` and a tenth of it for the last quarter of the
        epochs (:func:`alignment_lr`); ``"constant"``: ``lr`` throughout,
        as in the paper.
    out : str or Path, optional
        Checkpoint file, rewritten after every epoch; the losses go to
        ``out.with_suffix(".csv")``. None: nothing is written.
    resume : str or Path, optional
        Checkpoint to continue from (same data, config, seed, batch size, lr).
    progress : bool
        tqdm progress bars.
    repeat_bars : int, default 4
        Copies of each bar-back chair in the training split.
    drop : dict of str to float, optional
        Part dropout of the training items, e.g. ``{"back": 0.25}``
        (:class:`~coalesce_lite.training_data.AlignmentData`): a chair that
        loses its back is re-framed to its remaining parts, the way a
        backless design is framed. The test loss is measured without it.
    mirror : float, default 0
        Mirror augmentation: the probability that a training item is reflected
        across the category's plane of symmetry (x for chairs, z for mugs;
        :class:`~coalesce_lite.training_data.AlignmentData`). The test loss is
        measured without it.
    index_cache : bool, default True
        Compute the PointNet++ sampling and grouping indices of every part
        cloud once and look them up in later epochs
        (:func:`~coalesce_lite.nn.pointnet2.cache_indices`; the parts never
        change between epochs), up to :data:`INDEX_CACHE_BYTES` (4 GiB) of
        indices. The losses and weights are bit-identical either way; False
        recomputes them at every step (the code before the cache, for
        ``benchmarks/bench_training.py``).

    The loss is :func:`alignment_loss` (point-to-point L2 against the
    ground-truth placement; its docstring says why not EMD). The network
    starts at the training set's mean transform (:func:`mean_transform`).

    Returns
    -------
    TrainResult
        History rows: ``epoch``, ``lr``, ``train_loss``, ``test_loss``
        (None when the test split is empty), ``seconds``.

    Raises
    ------
    ValueError
        Bad arguments or dataset (see :func:`~coalesce_lite.training_data.open_training_dataset`).
    CheckpointError
        ``resume`` is corrupted or belongs to another kind, category,
        config, dataset or settings.

    Examples
    --------
    >>> run = train_alignment("data/chair", epochs=20, out="runs/chair_alignment.pt")  # doctest: +SKIP
    """
    from tqdm.auto import tqdm
    from .nn.alignment import AlignmentNet
    batch_size, seed, device = _check_common(config, batch_size, seed, device)
    epochs = check_positive_int(epochs, "epochs")
    lr = check_positive_float(lr, "lr")
    alignment_lr(0, epochs, lr, lr_schedule)             # checks lr_schedule
    out = _out_path(out)
    dataset = open_training_dataset(data)
    train_data = AlignmentData(dataset, "train", repeat_bars=repeat_bars, drop=drop, mirror=mirror,
                               seed=seed)
    test_data = AlignmentData(dataset, "test") if dataset.test_indices else None
    settings = {"epochs": epochs, "batch_size": batch_size, "lr": lr, "seed": seed,
                "repeat_bars": int(repeat_bars), "loss": "point-to-point L2"}
    if train_data.drop:                    # absent without dropout: older runs still resume
        settings["drop"] = dict(train_data.drop)
    if train_data.mirror:                  # absent without mirroring: older runs still resume
        settings["mirror"] = train_data.mirror
    if lr_schedule != "constant":          # absent for the constant rate: older runs still resume
        settings["lr_schedule"] = lr_schedule

    with _fork_rng(device), _index_memo(index_cache):
        torch.manual_seed(seed)
        init_t, init_s = mean_transform(dataset)
        model = AlignmentNet(train_data.part_names, config=config, init_scale=init_s,
                             init_translation=init_t).to(device)
        optimizer = torch.optim.Adam(model.parameters(), lr=lr)
        history, start = [], 0
        if resume is not None:
            state, meta = _resume_state(resume, "alignment", dataset.category, config,
                                        dataset.config_hash, settings, device)
            _load_weights(model, state, resume)
            _load_weights(optimizer, meta["resume"]["optimizer"], resume)
            history, start = list(meta.get("history", [])), int(meta["epoch"])
            if start > epochs:
                raise CheckpointError(f"checkpoint {str(resume)!r} has already run {start} "
                                      f"epochs, more than epochs = {epochs}")
        log = _Log(out, _metadata("alignment", dataset, config, settings), history)

        bar = tqdm(range(start, epochs), desc=f"alignment {dataset.category}",
                   initial=start, total=epochs, unit="epoch", disable=not progress)
        for epoch in bar:
            t0 = time.perf_counter()
            torch.manual_seed(_epoch_seed(seed, epoch))
            epoch_lr = alignment_lr(epoch, epochs, lr, lr_schedule)
            for group in optimizer.param_groups:
                group["lr"] = epoch_lr
            model.train()
            train_loss = _alignment_epoch(model, train_data, batch_size, seed, epoch, device,
                                          optimizer, f"epoch {epoch + 1}", progress)
            model.eval()
            test_loss = None if test_data is None else _alignment_epoch(
                model, test_data, batch_size, seed, epoch, device, None, "test", progress)
            row = {"epoch": epoch + 1, "lr": epoch_lr, "train_loss": train_loss, "test_loss": test_loss,
                   "seconds": round(time.perf_counter() - t0, 3)}
            log.epoch_done(row, model, {"optimizer": optimizer.state_dict()})
            bar.set_postfix(loss=f"{train_loss:.3g}")
        bar.close()
    return TrainResult(model.eval(), log.history, log.written)


# --------------------------------------------------------------------------- joints

def _stage_of(epoch: int, epochs: tuple):
    """(stage index, epoch within the stage) of global ``epoch``."""
    for s, n in enumerate(epochs):
        if epoch < n:
            return s, epoch
        epoch -= n
    raise ValueError("epoch beyond the schedule")


def _fill(done: int, epochs) -> list:
    """Epochs of each stage that ``done`` global epochs cover under schedule ``epochs``."""
    out = []
    for n in epochs:
        out.append(min(done, n))
        done -= out[-1]
    return out


def _check_joint_resume(path, done: int, old_epochs, epochs) -> None:
    """The resumed schedule must agree with the stages already run.

    Stages that finished keep their length, the stage in progress may grow or
    shrink down to what it has run, later stages are free.
    """
    ran = _fill(done, old_epochs)
    if _fill(done, epochs) != ran or done > sum(epochs):
        raise CheckpointError(
            f"checkpoint {str(path)!r} ran {ran} epochs of the stages {list(STAGES)} "
            f"(schedule {list(old_epochs)}); it cannot continue with epochs {list(epochs)}")


def reconstruction_loss(a, b) -> torch.Tensor:
    """Chamfer distance of :func:`coalesce_lite.losses.chamfer`, with KD-tree neighbours.

    Same value and gradient as ``losses.chamfer(a, b)`` (mean squared
    nearest-neighbour distance both ways, summed, averaged over the batch):
    the nearest neighbours are found without gradient by
    :class:`scipy.spatial.cKDTree`, then the squared distances to them are
    computed in torch: for stage-i batches (about 24 pairs of 2048-point
    clouds) far cheaper than a full distance matrix with its gradient.

    Parameters
    ----------
    a : (B, N, 3) float tensor
    b : (B, M, 3) float tensor

    Returns
    -------
    () float tensor

    Examples
    --------
    >>> a = torch.zeros(1, 1, 3); b = torch.tensor([[[0.0, 0, 0], [0.0, 0, 2.0]]])
    >>> reconstruction_loss(a, b)
    tensor(2.)
    """
    from scipy.spatial import cKDTree
    a_np, b_np = a.detach().cpu().double().numpy(), b.detach().cpu().double().numpy()
    near_b = np.stack([cKDTree(y).query(x)[1] for x, y in zip(a_np, b_np)])   # (B, N) into b
    near_a = np.stack([cKDTree(x).query(y)[1] for x, y in zip(a_np, b_np)])   # (B, M) into a
    near_b = torch.as_tensor(near_b, device=a.device)[..., None].expand(-1, -1, 3)
    near_a = torch.as_tensor(near_a, device=a.device)[..., None].expand(-1, -1, 3)
    a_to_b = ((a - torch.gather(b, 1, near_b)) ** 2).sum(-1).mean(1)
    b_to_a = ((b - torch.gather(a, 1, near_a)) ** 2).sum(-1).mean(1)
    return (a_to_b + b_to_a).mean()


def _pretrain_loss(net, point_decoder, batch):
    """Chamfer between the decoded parts and the un-eroded part surfaces."""
    present = batch["present"]
    codes = net.encode_parts(batch["part_points"], batch["part_normals"], present)  # (B, P, C)
    # the targets in the network's frame (shifted to the joint centre, see JointSynthesisNet)
    targets = batch["target_points"] - net.origin(batch["part_points"], present)[:, None, None, :]
    recon, target = [], []
    for i, decoder in enumerate(point_decoder):      # one decoder per part label
        rows = present[:, i]
        if bool(rows.any()):
            recon.append(decoder(codes[rows, i]))
            target.append(targets[rows, i])
    return reconstruction_loss(torch.cat(recon), torch.cat(target))


def _joint_losses(net, batch, stage: int, alpha: float = losses.ALPHA):
    """(loss, mse, match) of stages ii (mse only) and iii (mse only too when ``alpha`` is 0)."""
    if stage == 1:
        with torch.no_grad():
            z = net.encode(batch["part_points"], batch["part_normals"], batch["present"])
        pred = net.decode(z, batch["sample_points"])
        mse = losses.mse_loss(pred, batch["sample_occupancy"])
        return mse, mse, None
    z = net.encode(batch["part_points"], batch["part_normals"], batch["present"])
    if alpha == 0:
        mse = losses.mse_loss(net.decode(z, batch["sample_points"]), batch["sample_occupancy"])
        return mse, mse, None
    mq, mt = losses.match_queries(batch["match_points"], batch["match_normals"])
    Q = batch["sample_points"].shape[1]
    pred = net.decode(z, torch.cat([batch["sample_points"], mq], dim=1))
    mse = losses.mse_loss(pred[:, :Q], batch["sample_occupancy"])
    match = losses.match_loss(pred[:, Q:], mt)
    return mse + alpha * match, mse, match


def _joint_epoch(net, point_decoder, data, stage, batch_size, seed, epoch, device, optimizer,
                 desc, progress, alpha=losses.ALPHA):
    from tqdm.auto import tqdm
    train = optimizer is not None
    loader = _loader(data, batch_size, seed, epoch, shuffle=train)
    sums, count = np.zeros(3), 0
    with torch.set_grad_enabled(train):
        for batch in tqdm(loader, desc=desc, leave=False, disable=not progress):
            batch = _to(batch, device)
            if stage == 0:
                loss = _pretrain_loss(net, point_decoder, batch)
                parts = (loss, None, None)
            else:
                parts = _joint_losses(net, batch, stage, alpha)
                loss = parts[0]
            if train:
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
            n = len(batch["present"])
            sums += [0.0 if v is None else v.item() * n for v in parts]
            count += n
    means = sums / count
    return (float(means[0]), None if stage == 0 else float(means[1]),
            float(means[2]) if stage == 2 and alpha != 0 else None)


def make_point_decoder(net, config: str = "lite") -> torch.nn.ModuleList:
    """The stage-i decoders: one :class:`~coalesce_lite.nn.joint.PointDecoder` per part label.

    Each maps a part code (``net.part_code`` numbers) to ``N_TARGET`` (2048)
    points of the whole, un-eroded part, in the object frame.
    """
    from .nn.joint import CONFIGS as JOINT_CONFIGS, PointDecoder
    widths = JOINT_CONFIGS[config].point_decoder
    return torch.nn.ModuleList([PointDecoder(net.part_code, N_TARGET, widths)
                                for _ in net.part_names])


def _stage_optimizer(net, point_decoder, stage: int, lr: float):
    if stage == 0:
        params = (list(net.global_encoders.parameters()) + list(net.local_encoders.parameters())
                  + list(point_decoder.parameters()))
    elif stage == 1:
        params = list(net.decoder.parameters())
    else:
        params = list(net.parameters())
    return torch.optim.Adam(params, lr=lr)


def train_joints(data, *, config="lite", epochs=DEFAULT_JOINT_EPOCHS, batch_size=4,
                 queries=DEFAULT_QUERIES, frame="joint", alpha=losses.ALPHA, seed=0, device="cpu",
                 out=None, resume=None, progress=True, repeat_bars=REPEAT_BARS,
                 index_cache=True, decoder="imnet") -> TrainResult:
    """Train the joint synthesis network in the paper's three stages.

    Parameters
    ----------
    data : str, Path or data_gen.Dataset
    config : {"lite", "paper"}
        Network sizes (:class:`~coalesce_lite.nn.joint.JointSynthesisNet`).
    epochs : (int, int, int)
        Epochs of stage i (``pretrain``), ii (``mse``) and iii (``full``);
        a stage may be 0. Paper: (100, 80, 80); default
        :data:`DEFAULT_JOINT_EPOCHS`.
    batch_size : int, default 4
        Shapes per step (paper: 1; see the module docstring).
    queries : int, default 2048
        Occupancy queries per shape per step, a fresh random subset of the
        stored samples every epoch; stage ii grows from 512 up to it.
    frame : {"joint", "object"}
        The network's coordinate frame (:class:`~coalesce_lite.nn.joint.JointSynthesisNet`).
    alpha : float, default 0.2
        Weight of L_match in stage iii (paper: 0.2); 0 trains with L_mse alone
        (the entire-shape baseline of :mod:`coalesce_lite.baselines`).
    decoder : {"imnet", "local"}, default "imnet"
        The decoder kind (:class:`~coalesce_lite.nn.joint.JointSynthesisNet`):
        the paper's IM-NET decoder, or the local decoder that also sees the
        encoder-C centres near each query. Same three stages either way (in
        stage ii the local decoder's point MLP trains with the decoder, the
        encoders frozen); recorded in the checkpoint's ``decoder`` metadata,
        and a resumed run must ask for the same kind.
    seed : int
    device : str or torch.device
    out : str or Path, optional
        Checkpoint file rewritten after every epoch (the stage-i point
        decoder and the optimizer state travel in its ``resume`` metadata);
        CSV of losses at ``out.with_suffix(".csv")``.
    resume : str or Path, optional
        Checkpoint to continue from. ``epochs`` may differ from the first
        run only in stages that have not finished yet.
    progress : bool
    repeat_bars : int, default 4
    index_cache : bool, default True
        As :func:`train_alignment`: the indices of the fixed part clouds are
        computed in their first epoch and looked up afterwards, in all three
        stages and the test passes (same losses, less time).

    Returns
    -------
    TrainResult
        History rows: ``epoch`` (global, from 1), ``stage``, ``stage_epoch``,
        ``lr``, ``n_queries`` (None in stage i), ``train_loss``,
        ``train_mse``, ``train_match`` (None where not computed),
        ``test_loss``, ``seconds``.

    Raises
    ------
    ValueError, CheckpointError
        As :func:`train_alignment`.

    Examples
    --------
    >>> run = train_joints("data/mug", epochs=(2, 2, 2), out="runs/mug_joints.pt")  # doctest: +SKIP
    >>> [row["stage"] for row in run.history]                                             # doctest: +SKIP
    ['pretrain', 'pretrain', 'mse', 'mse', 'full', 'full']
    """
    from tqdm.auto import tqdm
    from .nn.joint import DECODERS, JointSynthesisNet
    batch_size, seed, device = _check_common(config, batch_size, seed, device)
    if not isinstance(decoder, str) or decoder not in DECODERS:
        raise ValueError(f"decoder must be one of {list(DECODERS)}, got {decoder!r}")
    epochs = _joint_epochs(epochs)
    out = _out_path(out)
    dataset = open_training_dataset(data)
    train_data = JointData(dataset, "train", targets=epochs[0] > 0, seed=seed,
                           repeat_bars=repeat_bars)
    test_data = (JointData(dataset, "test", targets=epochs[0] > 0, seed=seed)
                 if dataset.test_indices else None)
    queries = check_positive_int(queries, "queries")
    if queries > train_data.n_stored:
        raise ValueError(f"queries = {queries} exceeds the {train_data.n_stored} occupancy samples "
                         f"stored per shape in {str(dataset.folder)!r}")
    alpha = check_nonnegative_float(alpha, "alpha")
    settings = {"epochs": list(epochs), "batch_size": batch_size, "queries": queries,
                "frame": frame, "alpha": alpha, "seed": seed, "repeat_bars": int(repeat_bars)}

    with _fork_rng(device), _index_memo(index_cache):
        torch.manual_seed(seed)
        net = JointSynthesisNet(train_data.part_names, config=config, frame=frame,
                                decoder=decoder).to(device)
        point_decoder = make_point_decoder(net, config).to(device)
        history, start, opt_state = [], 0, None
        if resume is not None:
            state, meta = _resume_state(resume, "joints", dataset.category, config,
                                        dataset.config_hash, settings, device)
            start = int(meta["epoch"])
            if meta.get("decoder", "imnet") != decoder:
                raise CheckpointError(f"checkpoint {str(resume)!r} has the "
                                      f"{meta.get('decoder', 'imnet')!r} decoder, this run asks "
                                      f"for {decoder!r}; resume with the same decoder")
            _check_joint_resume(resume, start, meta["settings"]["epochs"], epochs)
            _load_weights(net, state, resume)
            _load_weights(point_decoder, meta["resume"]["point_decoder"], resume)
            history = list(meta.get("history", []))
            opt_state = (meta["resume"]["stage"], meta["resume"]["optimizer"])
        log = _Log(out, dict(_metadata("joints", dataset, config, settings), frame=frame,
                             decoder=decoder), history)

        total = sum(epochs)
        bar = tqdm(range(start, total), desc=f"joints {dataset.category}", initial=start,
                   total=total, unit="epoch", disable=not progress)
        optimizer, opt_stage = None, None
        for epoch in bar:
            t0 = time.perf_counter()
            stage, e = _stage_of(epoch, epochs)
            lr = (pretrain_lr(e, epochs[0]) if stage == 0 else DECODER_LR if stage == 1
                  else full_lr(e, epochs[2]))
            if opt_stage != stage:
                optimizer = _stage_optimizer(net, point_decoder, stage, lr)
                if opt_state is not None and opt_state[0] == STAGES[stage]:
                    _load_weights(optimizer, opt_state[1], resume)
                opt_stage, opt_state = stage, None
            for group in optimizer.param_groups:
                group["lr"] = lr
            n_queries = (None if stage == 0 else query_count(e, epochs[1], queries) if stage == 1
                         else queries)
            for d in (train_data, test_data):
                if d is not None:
                    d.set_epoch(epoch)
                    d.set_queries(n_queries)
                    d.targets = stage == 0      # un-eroded parts: stage i only
            torch.manual_seed(_epoch_seed(seed, epoch))
            net.train()
            point_decoder.train()
            name = STAGES[stage]
            train_loss, mse, match = _joint_epoch(net, point_decoder, train_data, stage, batch_size,
                                                  seed, epoch, device, optimizer,
                                                  f"{name} {e + 1}/{epochs[stage]}", progress, alpha)
            net.eval()
            point_decoder.eval()
            test_loss = None if test_data is None else _joint_epoch(
                net, point_decoder, test_data, stage, batch_size, seed, epoch, device, None,
                "test", progress, alpha)[0]
            row = {"epoch": epoch + 1, "stage": name, "stage_epoch": e + 1, "lr": lr,
                   "n_queries": n_queries, "train_loss": train_loss, "train_mse": mse,
                   "train_match": match, "test_loss": test_loss,
                   "seconds": round(time.perf_counter() - t0, 3)}
            log.epoch_done(row, net, {"stage": name, "optimizer": optimizer.state_dict(),
                                      "point_decoder": point_decoder.state_dict()})
            bar.set_postfix(stage=name, loss=f"{train_loss:.3g}")
        bar.close()
    return TrainResult(net.eval(), log.history, log.written, point_decoder.eval())
