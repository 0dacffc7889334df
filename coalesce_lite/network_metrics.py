"""How good the trained networks are on a dataset split: alignment errors and joint IoU.

Alignment (:func:`evaluate_alignment`)
    From parts normalised one by one, the mean distance between predicted
    and true part centroids (in units of the unit-diagonal shape) and the
    mean relative scale error ``|s_pred - s| / s``, over the present parts
    of the test shapes; next to the baseline that puts every part at its
    label's average training placement (:func:`coalesce_lite.train.mean_transform`).

Joints (:func:`evaluate_joints`)
    The dilated joint volume of each test shape is probed at its voxel centres
    (:func:`coalesce_lite.metrics.joint_volume_points`). Three occupancies are
    compared there with the true one: ``eroded`` (the eroded parts alone, the
    predictor that fills nothing), ``network`` (the network's field alone,
    thresholded at 0.5) and ``assembled`` (the union of the two, what the
    assembled shape holds). IoU is pooled over the points of all shapes (sum of
    intersections over sum of unions); the per-shape mean is reported too.

``coalesce-lite evaluate alignment|joints --data DIR`` prints both.
"""
from __future__ import annotations

import numpy as np

from ._checks import check_positive_int
from .metrics import joint_volume_points

__all__ = ["evaluate_joints", "evaluate_alignment"]


def _shape_of(dataset, i: int):
    import trimesh
    from .training_data import read_arrays
    a = read_arrays(dataset, i, ("vertices", "faces", "face_labels", "seed", "part_points",
                                 "part_normals", "present"))
    mesh = trimesh.Trimesh(a["vertices"], a["faces"], process=False)
    return a, mesh


def evaluate_joints(model, data, *, split: str = "test", limit: int | None = None,
                    resolution: int = 256, max_points: int | None = 32768, device="cpu",
                    progress: bool = True) -> dict:
    """Joint-volume IoU of a joint synthesis network on a dataset split.

    Parameters
    ----------
    model : coalesce_lite.nn.joint.JointSynthesisNet
    data : str, Path or data_gen.Dataset
        A training dataset (:func:`coalesce_lite.data.build_training_dataset`);
        its eroded, ground-truth-placed part points are the network's input.
    split : {"test", "train"}
    limit : int, optional
        Only the first ``limit`` shapes of the split.
    resolution, max_points
        See :func:`joint_volume_points`.
    device : str or torch.device
    progress : bool
        A tqdm bar over the shapes.

    Returns
    -------
    dict
        ``iou_network``, ``iou_assembled``, ``iou_eroded`` (pooled over all
        probe points), the same with a ``mean_`` prefix (mean of per-shape
        IoUs), ``n_shapes``, ``n_points``, and ``per_shape`` (list of dicts
        with ``index`` and the three per-shape IoUs).
    """
    import torch
    from tqdm.auto import tqdm

    import data_gen
    from .training_data import open_training_dataset
    dataset = open_training_dataset(data)
    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {split!r}")
    indices = list(dataset.test_indices if split == "test" else dataset.train_indices)
    if limit is not None:
        indices = indices[:check_positive_int(limit, "limit (None: every shape)")]
    if not indices:
        raise ValueError(f"the {split} split of {str(dataset.folder)!r} is empty")
    tau = float(dataset.config["extras_config"]["tau"])
    part_names = list(data_gen.PART_NAMES[dataset.category])
    if list(getattr(model, "part_names", ())) != part_names:
        raise ValueError(f"the model is for parts {list(getattr(model, 'part_names', ()))}, the "
                         f"dataset has {part_names}")
    sums = {k: np.zeros(2) for k in ("network", "assembled", "eroded")}
    per_shape, n_points = [], 0
    model.eval()
    for i in tqdm(indices, desc=f"joint IoU ({split})", disable=not progress):
        a, mesh = _shape_of(dataset, i)
        jv = joint_volume_points(mesh, a["face_labels"], part_names, tau=tau,
                                 resolution=resolution, max_points=max_points, seed=int(a["seed"]))
        with torch.no_grad():
            t = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float32), device=device)[None]
            pred = model(t(a["part_points"]), t(a["part_normals"]),
                         torch.as_tensor(a["present"].astype(bool), device=device)[None],
                         t(jv.points))[0].cpu().numpy() > 0.5
        row = {"index": int(i)}
        for key, occ in (("network", pred), ("assembled", pred | jv.eroded), ("eroded", jv.eroded)):
            inter, union = np.count_nonzero(occ & jv.inside), np.count_nonzero(occ | jv.inside)
            sums[key] += (inter, union)
            row[f"iou_{key}"] = 1.0 if union == 0 else inter / union
        per_shape.append(row)
        n_points += len(jv.points)
    out = {}
    for key, (inter, union) in sums.items():
        out[f"iou_{key}"] = float(inter / union) if union else 1.0
        out[f"mean_iou_{key}"] = float(np.mean([r[f"iou_{key}"] for r in per_shape]))
    out.update(n_shapes=len(per_shape), n_points=int(n_points), per_shape=per_shape)
    return out


def evaluate_alignment(model, data, *, split: str = "test", device="cpu", batch_size: int = 16,
                       progress: bool = True, drop=None, mirror: bool = False) -> dict:
    """Translation and scale errors of an alignment network, and of the mean-placement baseline.

    Parameters
    ----------
    model : coalesce_lite.nn.alignment.AlignmentNet
    data : str, Path or data_gen.Dataset
        A training dataset; the baseline's mean placement comes from its train split.
    split : {"test", "train"}
    device : str or torch.device
    batch_size : int
    progress : bool
    drop : dict of str to float, optional
        Remove parts first, as the training's part dropout does
        (:class:`~coalesce_lite.training_data.AlignmentData`); ``{"back": 1.0}``
        measures every shape with its back taken away, the rest re-framed.
    mirror : bool, default False
        Place with :meth:`~coalesce_lite.nn.alignment.AlignmentNet.place`'s mirrored second
        opinion (as :func:`coalesce_lite.assembly.assemble` does by default).

    Returns
    -------
    dict
        ``translation_error`` (mean centroid distance, unit-diagonal shape
        units) and ``scale_error`` (mean ``|s_pred - s| / s``) over the
        present parts, ``baseline_translation_error``,
        ``baseline_scale_error``, ``n_shapes``, ``n_parts``, and
        ``per_part`` (the same four errors per part label).
    """
    import torch
    from tqdm.auto import tqdm

    from .train import mean_transform
    from .training_data import AlignmentData
    items = AlignmentData(data, split, repeat_bars=1, drop=drop)
    names = items.part_names
    if list(getattr(model, "part_names", ())) != list(names):
        raise ValueError(f"the model is for parts {list(getattr(model, 'part_names', ()))}, the "
                         f"dataset has {list(names)}")
    mean_t, mean_s = (torch.as_tensor(x, dtype=torch.float32) for x in mean_transform(items.dataset))
    loader = torch.utils.data.DataLoader(items, batch_size=batch_size, shuffle=False, num_workers=0)
    errs = {k: [] for k in ("t", "s", "bt", "bs", "label")}
    model.eval()
    with torch.no_grad():
        for batch in tqdm(loader, desc=f"alignment errors ({split})", disable=not progress):
            t, s = model.place(batch["points"].to(device), batch["normals"].to(device),
                               batch["present"].to(device), mirror=mirror)
            t, s = t.cpu(), s.cpu()
            present = batch["present"]
            true_t, true_s = batch["translation"], batch["scale"]
            labels = torch.arange(len(names)).expand_as(present)
            errs["t"].append((t - true_t).norm(dim=-1)[present])
            errs["s"].append(((s - true_s).abs() / true_s)[present])
            errs["bt"].append((mean_t - true_t).norm(dim=-1)[present])
            errs["bs"].append(((mean_s - true_s).abs() / true_s)[present])
            errs["label"].append(labels[present])
    e = {k: torch.cat(v).numpy() for k, v in errs.items()}
    keys = (("translation_error", "t"), ("scale_error", "s"),
            ("baseline_translation_error", "bt"), ("baseline_scale_error", "bs"))
    out = {name: float(e[k].mean()) for name, k in keys}
    out["per_part"] = {names[p]: {name: float(e[k][e["label"] == p].mean()) for name, k in keys}
                       for p in range(len(names)) if np.any(e["label"] == p)}
    out.update(n_shapes=len(items), n_parts=int(len(e["t"])))
    return out
