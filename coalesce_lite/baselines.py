"""The trained baselines of the paper's comparisons (section 4 and its ablations).

Two baselines get their own networks, trained with the same recipe, the same
shapes and the same epochs as the method's joint network
(:func:`coalesce_lite.train.train_joints`):

``uneroded`` (the erosion ablation)
    The joint network trained and tested on *un-eroded* parts: the part
    points are every surface sample of the part, not only those farther than
    tau from the joints; the occupancy samples, the match points and
    everything else are the method's. At test time its joint is extracted
    around the original parts and simply added to them.
``whole`` (the entire-shape baseline)
    The same two-branch encoders and decoder (IM-NET or local), fed the same eroded
    parts, but trained to output the occupancy of the *entire* shape
    (:func:`whole_shape_samples`: half near the surface, half uniform in the
    box), with L_mse alone (``alpha=0``) and in the object frame: no joint
    focus anywhere. At test time the whole shape is extracted by marching
    cubes; :func:`latent_optimize` adds the variant whose latent code is
    optimised against a whole-shape matching loss.

Their datasets are derived from the method's (:func:`build_baseline_dataset`):
the same generator seeds, design families and arrays, with only the ones that
define the baseline recomputed, so that the comparison differs in nothing else.

>>> build_baseline_dataset("whole", "data/mugF", "data/mugF_whole")   # doctest: +SKIP
"""
from __future__ import annotations

import numpy as np

import data_gen

from ._checks import check_positive_int, check_seed
from .settings import KEPT_AREA

__all__ = ["VARIANTS", "whole_shape_samples", "baseline_extras", "build_baseline_dataset",
           "uneroded_joint", "latent_optimize", "whole_shape", "baseline_methods",
           "N_WHOLE", "WHOLE_SIGMAS", "WHOLE_BOX", "LATENT_STEPS", "LATENT_LR", "N_LATENT_MATCH"]

#: The baselines that need their own dataset and network.
VARIANTS = ("uneroded", "whole")
#: Whole-shape occupancy samples per shape (as many as the method's joint-focused ones).
N_WHOLE = 16384
#: Standard deviations of the near-surface samples, a quarter of them at each
#: (fractions of the bbox diagonal, which is 1 for the normalised shapes).
WHOLE_SIGMAS = (0.005, 0.02)
#: Half side of the cube of the uniform samples (shapes lie in [-0.5, 0.5]^3).
WHOLE_BOX = 0.55
_COPIED = ("part_points", "part_normals", "joint_distance", "present", "sample_points",
           "sample_occupancy", "sample_group", "match_points", "match_normals")
# of a joint-balanced source (``balance="joints"``): which joint each sample and match point is for
_BALANCE_COPIED = ("sample_joint", "match_joint", "joint_pairs")


def whole_shape_samples(mesh, n: int = N_WHOLE, seed: int = 0):
    """Occupancy samples of an entire shape, with no joint focus.

    Half of the points are surface samples moved by Gaussian noise (a quarter
    of all at each of :data:`WHOLE_SIGMAS`), half are uniform in the cube
    ``[-WHOLE_BOX, WHOLE_BOX]^3``: the usual IM-NET / occupancy-network mix.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        A watertight, normalised shape (bbox centre 0, diagonal 1).
    n : int, default 16384
    seed : int, default 0

    Returns
    -------
    points : (n, 3) float32
    occupancy : (n,) uint8
        1 inside, 0 outside (:func:`coalesce_lite.occupancy.contains`).
    group : (n,) int8
        0 near the surface, 1 uniform.

    Examples
    --------
    >>> import data_gen
    >>> s = data_gen.generate("mug", 0)
    >>> p, occ, g = whole_shape_samples(s.mesh, n=1000)
    >>> p.shape, occ.dtype.name, int((g == 0).sum())
    ((1000, 3), 'uint8', 500)
    """
    from .occupancy import contains
    from .surface import sample_surface

    n = check_positive_int(n, "n", minimum=4)
    seed = check_seed(seed)
    n_near = n // 2
    rng = np.random.default_rng([seed, 7])
    surface = sample_surface(mesh, np.zeros(len(mesh.faces), dtype=np.int64), n=n_near, seed=seed)
    sigma = np.where(np.arange(n_near) < n_near // 2, WHOLE_SIGMAS[0], WHOLE_SIGMAS[1])
    near = surface.points + rng.normal(size=(n_near, 3)) * sigma[:, None]
    uniform = rng.uniform(-WHOLE_BOX, WHOLE_BOX, size=(n - n_near, 3))
    points = np.concatenate([near, uniform]).astype(np.float32)
    occupancy = contains(mesh, points.astype(np.float64)).astype(np.uint8)
    group = np.concatenate([np.zeros(n_near, np.int8), np.ones(n - n_near, np.int8)])
    return points, occupancy, group


def _variant(variant) -> str:
    if variant not in VARIANTS:
        raise ValueError(f"unknown baseline {variant!r}: expected one of {list(VARIANTS)}")
    return variant


def baseline_extras(variant: str, source):
    """The ``(extras, extras_config)`` pair of a baseline dataset derived from ``source``.

    Parameters
    ----------
    variant : {"uneroded", "whole"}
    source : data_gen.Dataset
        A training dataset of :func:`coalesce_lite.data.build_training_dataset`.

    Returns
    -------
    extras : callable
        ``extras(shape) -> dict``: the source file's arrays, with ``part_points``,
        ``part_normals`` and ``joint_distance`` re-drawn without erosion
        (``uneroded``), or ``sample_points``, ``sample_occupancy`` and
        ``sample_group`` replaced by :func:`whole_shape_samples` (``whole``).
    extras_config : dict
        The source's ``extras_config`` plus ``baseline`` and ``source_hash``.

    A joint-balanced source (``balance="joints"``, ``coalesce-lite data build --balance
    joints``) keeps its balance in ``uneroded``: its samples are the source's, so the
    joint index of every sample and match point is copied too. ``whole`` replaces the
    samples by whole-shape ones, which belong to no joint, so its ``balance`` is ``"none"``.
    """
    from . import erosion
    from .data import N_LOCAL, N_POINTS, N_SURFACE
    from .training_data import read_arrays

    variant = _variant(variant)
    families = source.family_options
    base = dict(source.config["extras_config"])
    first = int(source.config["seed"])
    balanced = base.get("balance", "none") != "none"
    copied = _COPIED + (_BALANCE_COPIED if balanced and variant == "uneroded" else ())

    def extras(shape) -> dict:
        i = int(shape.seed) - first
        if not 0 <= i < len(source):
            raise ValueError(f"shape seed {shape.seed} is not in the source dataset "
                             f"{str(source.folder)!r} (seeds {first} to {first + len(source) - 1})")
        out = read_arrays(source, i, copied + ("vertices",))
        stored = out.pop("vertices")
        vertices = np.asarray(shape.mesh.vertices)
        if stored.shape != vertices.shape or not np.array_equal(stored, vertices):
            raise ValueError(f"shape seed {shape.seed} generated now is not the shape stored in "
                             f"{str(source.folder)!r} (families {list(families)}): the derived "
                             "arrays would not belong to the source's samples")
        if variant == "uneroded":
            pp = erosion.erode_points(shape.mesh, shape.face_labels, shape.part_names,
                                      n_surface=N_SURFACE, n_points=N_POINTS, n_local=N_LOCAL,
                                      tau=0.0, seed=shape.seed)
            out.update(part_points=np.asarray(pp.points, np.float32),
                       part_normals=np.asarray(pp.normals, np.float32),
                       joint_distance=np.asarray(pp.joint_distance, np.float32),
                       present=np.asarray(pp.present, bool))
        else:
            points, occupancy, group = whole_shape_samples(shape.mesh, int(base["n_samples"]),
                                                           seed=shape.seed)
            out.update(sample_points=points, sample_occupancy=occupancy, sample_group=group)
        return out

    config = dict(base, baseline=variant, source_hash=source.config_hash)
    if variant == "whole":
        config.update(whole_sigmas=list(WHOLE_SIGMAS), whole_box=WHOLE_BOX)
        config.pop("balance", None)          # whole-shape samples: no joint to balance
    return extras, config


def build_baseline_dataset(variant, source, out, *, count=None, progress=True,
                           overwrite=False) -> "data_gen.Dataset":
    """Build (or resume) a baseline's training dataset from the method's.

    Parameters
    ----------
    variant : {"uneroded", "whole"}
        See the module docstring.
    source : str, Path or data_gen.Dataset
        The method's training dataset (``coalesce-lite data build``).
    out : str or Path
        The new dataset folder (same format, its own configuration hash).
    count : int, optional
        Only the first ``count`` shapes (default: all of the source's).
    progress : bool, default True
    overwrite : bool, default False

    Returns
    -------
    data_gen.Dataset
        Same category, seeds, design families and split as ``source``: every shape is
        generated again from its seed and family, and must be the stored one.

    Raises
    ------
    ValueError
        An unknown variant, a source that is not a training dataset, a count
        beyond the source's, a folder of another configuration, or a shape that the
        generator makes differently from the source's stored mesh.
    """
    from .training_data import open_training_dataset

    variant = _variant(variant)
    source = open_training_dataset(source)
    if source.config["extras_config"].get("baseline"):
        raise ValueError(f"the dataset in {str(source.folder)!r} is already a baseline dataset "
                         f"({source.config['extras_config']['baseline']!r}); derive from the "
                         f"method's dataset")
    count = len(source) if count is None else check_positive_int(count, "count")
    if count > len(source):
        raise ValueError(f"count = {count} exceeds the {len(source)} shapes of {str(source.folder)!r}")
    extras, config = baseline_extras(variant, source)
    return data_gen.build_dataset(source.category, count, out, seed=int(source.config["seed"]),
                                  extras=extras, extras_config=config, progress=progress,
                                  overwrite=overwrite, families=source.family_options)


# ----------------------------------------------------------------------------- test time

#: Latent optimisation of the entire-shape baseline: Adam steps and learning rate on z.
LATENT_STEPS = 50
LATENT_LR = 1e-3
#: Input surface points in the whole-shape matching loss.
N_LATENT_MATCH = 2048


def _clouds(parts, category: str, seed: int, kept: float):
    """(P, N, 3) points and normals, (P,) present of placed part meshes (``assembly.part_clouds``,
    at the training density of parts that are ``kept`` of their shape's surface)."""
    from .assembly import part_clouds

    names = data_gen.PART_NAMES[category]
    unknown = [k for k in parts if k not in names]
    if unknown:
        raise ValueError(f"unknown part name(s) {unknown} for a {category}: its parts are {list(names)}")
    if not parts:
        raise ValueError("no parts given")
    return part_clouds(parts, names, seed, kept=kept)[:3]


def _check_baseline_net(net, want_frame: str, what: str):
    from .nn.joint import JointSynthesisNet
    if not isinstance(net, JointSynthesisNet):
        raise ValueError(f"{what} needs a JointSynthesisNet, got {type(net).__name__}")
    if net.frame != want_frame:
        raise ValueError(f"{what} needs a network in the {want_frame!r} frame, got {net.frame!r}")
    return net


def uneroded_joint(net, originals, category: str, *, resolution: int = 128, seed: int = 0):
    """The erosion ablation's output: the un-eroded parts plus the joint its network adds.

    Parameters
    ----------
    net : JointSynthesisNet
        Trained on un-eroded parts (``load_pretrained("uneroded", category)``).
    originals : dict of str to trimesh.Trimesh
        The placed, un-eroded parts.
    category : {"chair", "mug"}
    resolution : int, default 128
        Cells per axis of the joint extraction (:func:`~coalesce_lite.extraction.extract_joint`).
    seed : int, default 0
        Seeds the point sampling.

    Returns
    -------
    trimesh.Trimesh
        The parts and the joint concatenated (nothing is cut or stitched: un-eroded
        parts have no cut for a joint to meet). The parts alone when the joint is empty.
    """
    import trimesh

    from .extraction import extract_joint

    net = _check_baseline_net(net, "joint", "uneroded_joint")
    points, normals, present = _clouds(originals, category, check_seed(seed), 1.0)   # un-eroded: the whole surface
    joint, _ = extract_joint(net, points, normals, present, resolution=resolution, allow_empty=True)
    meshes = list(originals.values()) + ([joint] if len(joint.faces) else [])
    return trimesh.util.concatenate(meshes)


def latent_optimize(net, points, normals, present, *, steps: int = LATENT_STEPS, lr: float = LATENT_LR,
                    n: int = N_LATENT_MATCH, seed: int = 0):
    """Optimise the entire-shape baseline's shape code so that its surface passes through the parts.

    The code ``z`` of the encoders is the start; Adam (``lr``) then lowers the
    whole-shape matching loss, the paper's L_match (:func:`coalesce_lite.losses.match_loss`)
    on ``n`` points drawn from *all* the input part points rather than from near
    the joints: ``f(p + lam n)`` should be 0 and ``f(p - lam n)`` 1. The network
    itself is not changed, and only the code entries of
    :meth:`~coalesce_lite.nn.joint.JointSynthesisNet.latent_mask` move: with the local
    decoder the centre positions packed in ``z`` stay where the parts are.

    Parameters
    ----------
    net : JointSynthesisNet (object frame)
    points, normals : (P, N, 3) array_like; present : (P,) bool
    steps : int >= 0, default 50
    lr : float, default 1e-3
    n : int, default 2048
    seed : int, default 0
        Picks the ``n`` points.

    Returns
    -------
    z : (1, z_dim) torch.Tensor
        The optimised code (no gradient).
    history : (steps + 1,) numpy array
        The loss before each step and after the last.
    """
    import torch

    from ._checks import check_positive_float
    from .losses import match_loss, match_queries

    steps = check_positive_int(steps, "steps", minimum=0)
    lr = check_positive_float(lr, "lr")
    n = check_positive_int(n, "n")
    seed = check_seed(seed)
    pts = np.asarray(points, np.float32)
    nrm = np.asarray(normals, np.float32)
    present = np.asarray(present, bool)
    rows = np.flatnonzero(present)
    rng = np.random.default_rng([seed, 11])
    pick = rng.choice(len(rows) * pts.shape[1], size=n, replace=n > len(rows) * pts.shape[1])
    part, point = rows[pick // pts.shape[1]], pick % pts.shape[1]
    device = net.device
    with torch.no_grad():
        z0 = net.encode(torch.from_numpy(pts[None]).to(device), torch.from_numpy(nrm[None]).to(device),
                        torch.from_numpy(present[None]).to(device))
    queries, targets = match_queries(torch.from_numpy(pts[part, point][None]).to(device),
                                     torch.from_numpy(nrm[part, point][None]).to(device))
    free = net.latent_mask()[None]              # the codes move; joint centre and point positions do not
    z_free = z0.clone().requires_grad_(True)
    optimizer = torch.optim.Adam([z_free], lr=lr)
    history = []
    for _ in range(steps + 1):
        z = torch.where(free, z_free, z0)
        loss = match_loss(net.decode(z, queries), targets)
        history.append(loss.item())
        if len(history) > steps:
            break
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return torch.where(free, z_free, z0).detach(), np.asarray(history)


def whole_shape(net, parts, category: str, *, resolution: int = 128, latent_steps: int = 0,
                seed: int = 0):
    """The entire-shape baseline's output: the whole shape decoded from the parts' codes.

    Parameters
    ----------
    net : JointSynthesisNet
        Trained on whole-shape occupancy (``load_pretrained("whole", category)``), object frame.
    parts : dict of str to trimesh.Trimesh
        The placed eroded parts (the method's input).
    category : {"chair", "mug"}
    resolution : int, default 128
        Cells per axis of the grid over ``[-WHOLE_BOX, WHOLE_BOX]^3``, sampled coarse to fine
        (:func:`~coalesce_lite.extraction.evaluate_field`; the same surface as dense evaluation).
    latent_steps : int, default 0
        0: the code as the encoders give it; more: :func:`latent_optimize` first.
    seed : int, default 0

    Returns
    -------
    trimesh.Trimesh
        The marching-cubes surface (closed: the grid's border holds 0).

    Raises
    ------
    ValueError
        A network of another frame, bad parts, or an output with no surface at all.
    """
    import torch

    from .extraction import evaluate_field, extract_surface

    net = _check_baseline_net(net, "object", "whole_shape")
    seed = check_seed(seed)
    points, normals, present = _clouds(parts, category, seed, KEPT_AREA[category])
    net.eval()
    if latent_steps:
        z, _ = latent_optimize(net, points, normals, present, steps=latent_steps, seed=seed)
    else:
        with torch.no_grad():
            z = net.encode(torch.from_numpy(points[None]).to(net.device),
                           torch.from_numpy(normals[None]).to(net.device),
                           torch.from_numpy(present[None]).to(net.device))

    def field(queries):
        q = torch.as_tensor(np.asarray(queries, np.float32), device=net.device)
        with torch.no_grad():
            return net.decode(z, q[None])[0].cpu().numpy()

    grid = evaluate_field(field, resolution, bounds=(-WHOLE_BOX, WHOLE_BOX))
    mesh = extract_surface(grid, allow_empty=True)
    if len(mesh.faces) == 0:
        raise ValueError("the entire-shape network's field never reaches 0.5: no surface")
    return mesh


def baseline_methods(category: str, *, models=None, resolution: int = 128, latent_steps: int = LATENT_STEPS,
                     seed: int = 0) -> dict:
    """The trained baselines as methods for :func:`coalesce_lite.evaluation.evaluate_protocol`.

    Parameters
    ----------
    category : {"chair", "mug"}
    models : dict, optional
        ``{"whole": net, "uneroded": net}``; default: the shipped networks
        (``load_pretrained``). A missing key leaves that baseline out.
    resolution, seed : int
        As in :func:`whole_shape` and :func:`uneroded_joint`.
    latent_steps : int >= 1, default 50
        Steps of :func:`latent_optimize` for ``whole_shape_latent`` (the committed tables
        use the default; fewer are quicker: about 0.35 s a step for a chair on one CPU thread).

    Returns
    -------
    dict of str to callable
        ``whole_shape``, ``whole_shape_latent`` and ``uneroded_joint``, each
        ``fn(parts, originals, inp) -> trimesh.Trimesh``.
    """
    latent_steps = check_positive_int(latent_steps, "latent_steps")
    if models is None:
        from .pretrained import load_pretrained
        models = {kind: load_pretrained(kind, category)[0] for kind in VARIANTS}
    methods = {}
    if "whole" in models:
        whole = models["whole"]
        methods["whole_shape"] = lambda parts, originals, inp: whole_shape(
            whole, parts, category, resolution=resolution, seed=seed)
        methods["whole_shape_latent"] = lambda parts, originals, inp: whole_shape(
            whole, parts, category, resolution=resolution, latent_steps=latent_steps, seed=seed)
    if "uneroded" in models:
        uneroded = models["uneroded"]
        methods["uneroded_joint"] = lambda parts, originals, inp: uneroded_joint(
            uneroded, originals, category, resolution=resolution, seed=seed)
    return methods
