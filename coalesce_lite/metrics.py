"""How good the learned stages are: alignment errors and joint IoU (paper section 4, in miniature).

Alignment (:func:`evaluate_alignment`)
    From parts normalised one by one, the mean distance between predicted
    and true part centroids (in units of the unit-diagonal shape) and the
    mean relative scale error ``|s_pred - s| / s``, over the present parts
    of the test shapes; next to the baseline that puts every part at its
    label's average training placement (:func:`coalesce_lite.train.mean_transform`).

Joints (:func:`evaluate_joints`)
    The dilated joint volume of each test shape (the voxels the samples of
    :func:`coalesce_lite.sampling.joint_focused_samples` call group 0) is
    probed at its voxel centres (:func:`joint_volume_points`). Three
    occupancies are compared there with the true one:

    * ``eroded``: the eroded parts alone, the predictor that fills nothing;
      a point inside the shape counts as eroded-part material when the
      surface point nearest to it survives erosion (boundary distance at
      least ``tau``, :func:`eroded_occupancy`);
    * ``network``: the network's field alone, thresholded at 0.5;
    * ``assembled``: the union of the two, what the assembled shape holds
      (the eroded parts are kept as they are, the network fills the joint).

    IoU is pooled over the points of all shapes (sum of intersections over
    sum of unions); the per-shape mean is reported too.

>>> import data_gen
>>> from coalesce_lite.metrics import joint_volume_points, iou
>>> s = data_gen.generate("mug", 0)
>>> jv = joint_volume_points(s.mesh, s.face_labels, s.part_names, resolution=64)
>>> jv.points.shape[1], 0.0 < iou(jv.eroded, jv.inside) < 1.0
(3, True)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ._checks import check_labels, check_mesh, check_points, check_seed, check_tau
from .occupancy import contains
from .sampling import joint_focused_samples
from .surface import boundary_distance, sample_surface, segmentation_boundary

__all__ = ["JointVolume", "joint_volume_points", "eroded_occupancy", "iou",
           "evaluate_joints", "evaluate_alignment", "chamfer_distance", "light_field_distance"]

N_SURFACE = 65536        # surface samples that decide which interior points are eroded-part material


@dataclass
class JointVolume:
    """Voxel-centre probes of one shape's dilated joint volume.

    Attributes
    ----------
    points : (K, 3) float32
        Centres of the joint-volume voxels (all of them, or a seeded subset
        of ``max_points``).
    inside : (K,) bool
        True occupancy of the whole shape.
    eroded : (K,) bool
        Occupancy of the eroded parts alone (:func:`eroded_occupancy`).
    n_voxels : int
        Voxels in the joint volume before any subsetting.
    """

    points: np.ndarray
    inside: np.ndarray
    eroded: np.ndarray
    n_voxels: int


def iou(pred, truth) -> float:
    """Intersection over union of two boolean occupancies of the same points.

    Parameters
    ----------
    pred, truth : (K,) bool array_like

    Returns
    -------
    float
        1.0 when both are empty.

    >>> iou([True, True, False], [True, False, False])
    0.5
    """
    a, b = np.asarray(pred, dtype=bool), np.asarray(truth, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"pred and truth must have the same shape, got {a.shape} and {b.shape}")
    union = int(np.count_nonzero(a | b))
    return 1.0 if union == 0 else int(np.count_nonzero(a & b)) / union


def eroded_occupancy(mesh, face_labels, part_names, points, *, tau: float = 0.05,
                     inside=None, seed: int = 0, n_surface: int = N_SURFACE) -> np.ndarray:
    """Which points lie inside the eroded parts (the shape minus what erosion removes).

    A point counts when it is inside the shape and the surface sample
    nearest to it lies at least ``tau`` from the segmentation boundary, i.e.
    the solid is cut where its nearest surface was eroded away. Deep inside
    a thick part this keeps everything; in a wall or a leg near a joint it
    removes the slab whose surface erosion took.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Watertight, part-labelled shape.
    face_labels : (F,) int array_like
    part_names : sequence of str
    points : (K, 3) array_like
    tau : float
        The erosion radius the parts were eroded with.
    inside : (K,) bool array_like, optional
        Known occupancy of ``points`` (saves the inside test).
    seed : int
        Seed of the surface samples.
    n_surface : int
        Surface samples (65536 by default: about 0.004 apart on a unit-diagonal shape).

    Returns
    -------
    (K,) bool
    """
    mesh = check_mesh(mesh)
    labels = check_labels(face_labels, len(mesh.faces), part_names)
    tau = check_tau(tau)
    points = check_points(points)
    inside = contains(mesh, points) if inside is None else np.asarray(inside, dtype=bool)
    if inside.shape != (len(points),):
        raise ValueError(f"inside must have shape ({len(points)},), got {inside.shape}")
    surf = sample_surface(mesh, labels, n=n_surface, seed=check_seed(seed))
    kept = boundary_distance(surf.points, segmentation_boundary(mesh, labels)) >= tau
    _, nearest = cKDTree(surf.points).query(points)
    return inside & kept[nearest]


def joint_volume_points(mesh, face_labels, part_names, *, tau: float = 0.05, resolution: int = 256,
                        max_points: int | None = 32768, seed: int = 0) -> JointVolume:
    """Probe points of the dilated joint volume with true and eroded-part occupancy.

    Parameters
    ----------
    mesh, face_labels, part_names
        A normalised, watertight, part-labelled shape (``data_gen.generate``).
    tau : float
        Erosion radius (0.05 for chairs and mugs).
    resolution : int
        Voxel grid of the joint volume (256: the one the training samples use).
    max_points : int or None
        Keep at most this many voxel centres (a seeded uniform subset; None: all).
    seed : int

    Returns
    -------
    JointVolume
    """
    seed = check_seed(seed)
    if max_points is not None and (isinstance(max_points, bool) or not isinstance(max_points, (int, np.integer))
                                   or max_points < 1):
        raise ValueError(f"max_points must be a positive integer or None, got {max_points!r}")
    js = joint_focused_samples(mesh, face_labels, part_names, n=10, resolution=resolution,
                               tau=tau, seed=seed)
    voxels = js.joint_voxels.astype(np.int64)
    n_voxels = len(voxels)
    if max_points is not None and n_voxels > max_points:
        pick = np.random.default_rng(seed).choice(n_voxels, size=int(max_points), replace=False)
        voxels = voxels[np.sort(pick)]
    points = -0.5 + (voxels + 0.5) * js.voxel_size
    inside = contains(mesh, points)
    eroded = eroded_occupancy(mesh, face_labels, part_names, points, tau=tau, inside=inside, seed=seed)
    return JointVolume(points=points.astype(np.float32), inside=inside, eroded=eroded,
                       n_voxels=int(n_voxels))


def _shape_of(dataset, i: int):
    import trimesh
    from .training_data import _read
    a = _read(dataset.paths[i], ("vertices", "faces", "face_labels", "seed", "part_points",
                                 "part_normals", "present"), dataset.config_hash)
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
        if isinstance(limit, bool) or not isinstance(limit, (int, np.integer)) or limit < 1:
            raise ValueError(f"limit must be a positive integer or None, got {limit!r}")
        indices = indices[:int(limit)]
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
                       progress: bool = True) -> dict:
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
    items = AlignmentData(data, split, repeat_bars=1)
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
            t, s = model(batch["points"].to(device), batch["normals"].to(device),
                         batch["present"].to(device))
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


# ----------------------------------------------------------------------------- shape metrics (paper tables)

N_CHAMFER = 4096         # surface samples per shape for chamfer_distance


def _chamfer_points(x, name: str, n_points: int, seed: int) -> np.ndarray:
    """Area-uniform surface samples of a mesh, or a point array checked as it is."""
    import trimesh

    if isinstance(x, trimesh.Trimesh):
        mesh = check_mesh(x, name)
        area = mesh.area_faces
        if not np.isfinite(area.sum()) or area.sum() <= 0:
            raise ValueError(f"{name} has zero surface area: every face is degenerate")
        rng = np.random.default_rng(seed)
        face = rng.choice(len(area), size=n_points, p=area / area.sum())
        u, v = rng.random(n_points), rng.random(n_points)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        tri = mesh.triangles[face]
        return tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    if isinstance(x, np.ndarray):
        points = check_points(x, name)
        if len(points) == 0:
            raise ValueError(f"{name} has no points")
        return points
    raise ValueError(f"{name} must be a trimesh.Trimesh or an (N, 3) array, got {type(x).__name__}")


def chamfer_distance(mesh_a, mesh_b, n_points: int = N_CHAMFER, seed: int = 0) -> float:
    """Symmetric Chamfer distance between two surfaces, in the convention of the paper's tables.

    ``CD = mean_i min_j |a_i - b_j|^2 + mean_j min_i |a_i - b_j|^2``: squared
    Euclidean distances, the mean over the points of each direction, the two
    directions summed (not halved), as in IM-NET/BSP-Net evaluation and
    :func:`coalesce_lite.losses.chamfer`. Each mesh is sampled at ``n_points``
    area-uniform surface points (4096 by default; seeded, the same seed for
    both, so identical meshes give exactly 0); nearest neighbours are exact
    (``scipy.spatial.cKDTree``). The paper reports ``CD x 10^3`` for shapes
    normalised to a unit bounding-box diagonal: multiply by 1000 to compare.

    Sampling alone puts a floor under the value: two independent 4096-point
    samples of the same unit-diagonal chair are 0.10e-3 to 0.15e-3 apart
    (a mug, with more surface, 0.25e-3); the floor falls as ``1 / n_points``
    (16384 points: 0.025e-3 to 0.04e-3 for chairs). For scale: the paper's
    sine warp ``y += 0.02 sin(4 pi z)`` moves a chair by 0.19e-3.

    Parameters
    ----------
    mesh_a, mesh_b : trimesh.Trimesh or (N, 3) float array
        Meshes are sampled; point arrays are used as they are.
    n_points : int
        Surface samples per mesh.
    seed : int
        Seed of the surface sampling.

    Returns
    -------
    float
        In squared units of the input (unit-diagonal shapes: ~1e-4 .. 1e-3 for close shapes).

    >>> import numpy as np
    >>> chamfer_distance(np.zeros((1, 3)), np.array([[0.0, 0, 0], [0, 0, 2.0]]))  # 0 + (0 + 4) / 2
    2.0
    """
    from ._checks import check_positive_int
    n_points = check_positive_int(n_points, "n_points")
    seed = check_seed(seed)
    a = _chamfer_points(mesh_a, "mesh_a", n_points, seed)
    b = _chamfer_points(mesh_b, "mesh_b", n_points, seed)
    a_to_b, _ = cKDTree(b).query(a)
    b_to_a, _ = cKDTree(a).query(b)
    return float(np.mean(a_to_b ** 2) + np.mean(b_to_a ** 2))


def light_field_distance(mesh_a, mesh_b) -> float:
    """Light field distance (Chen et al. 2003) between two meshes or their descriptors.

    A thin entry point to :func:`coalesce_lite.lightfield.light_field_distance`
    (read that module for the method and where it differs from the original);
    to evaluate many shapes, compute each one's
    :func:`coalesce_lite.lightfield.light_field_descriptor` once and pass those.

    Parameters
    ----------
    mesh_a, mesh_b : trimesh.Trimesh or coalesce_lite.lightfield.LightFieldDescriptor

    Returns
    -------
    float
        0 for identical shapes; not on the scale of the paper's tables.
    """
    from .lightfield import light_field_distance as _lfd
    return _lfd(mesh_a, mesh_b)
