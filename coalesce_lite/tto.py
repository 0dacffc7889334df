"""Test-time optimisation (paper 3.3): fit the part placements and the decoder to one input.

The feed-forward joint network rarely meets the open boundaries of the parts
exactly. For one test input, COALESCE therefore minimises the L1 version of
the part-joint matching term,

    h({s}, {t}, W) = 1 / (2 |N(J)|) sum_{p in N(J)} |f(p + lam n)| + |f(p - lam n) - 1|,

over a scale ``s_i`` and a translation ``t_i`` per part and the weights ``W``
of the IM-NET decoder. ``N(J)`` are 1024 part points near the joint
(:func:`match_points_from_parts`: shared evenly by the present parts, or with
``match="nearest"`` the 1024 nearest their parts' open boundaries, as the
training data chose them), ``n`` their unit normals, ``lam = 0.005``.
Just outside the part surface (``p + lam n``) the field should be empty,
just inside (``p - lam n``) full: the joint's 0.5 level set then runs into
the parts' open boundaries.

The two kinds of unknowns want very different step sizes, so the steps
alternate (the authors' code): even steps move the transforms (Adam, lr
0.002, decoder frozen), odd steps the decoder weights (Adam, lr 1e-4,
transforms frozen), both with ``betas = (0.5, 0.999)``; 25 rounds of two
steps by default. The encoders are never optimised.

Conventions of this module
--------------------------
- Transforms act about each part's own centroid ``c_i`` (the mean of its N
  input points, fixed at the start): ``x' = x + (s_i - 1)(x - c_i) + t_i``,
  i.e. ``c_i + s_i (x - c_i) + t_i``, written so that the identity
  (``s = 1, t = 0``, the start) returns the input bit for bit. About the
  centroid, a scale change does not also shift the part (about the origin a
  leg 0.4 away would slide 0.004 of the bbox diagonal per 1 % of scale).
- Normals are unchanged: translation and a positive scale keep them.
- The shape code is recomputed from the transformed part points at every
  step, so in the transform steps the gradient flows through the encoders
  too; in the joint frame the joint centre, part of ``z``, follows the parts.
  A common translation of all parts therefore leaves ``h`` unchanged (only
  the parts' relative placement is determined), so in the joint frame the
  mean translation of the present parts is reset to zero after every
  transform step. In exact arithmetic that changes no value of ``h`` and no
  gradient (in float32, the last digits); it only stops the drift that
  Adam's per-coordinate steps give the whole object (measured without it on
  test chairs 4 and 9: 0.022 and 0.010 in 25 rounds, the same h to 1e-4).
- The input network is never changed: the optimisation runs on a deep copy,
  in eval mode (there is no batch norm or dropout).
- Nothing is random; ``seed`` fixes torch's RNG inside the call anyway (the
  caller's RNG state is left as it was), so runs are identical.

Cost: one encoder pass per round (the code computed for a decoder step is
reused, with its graph, by the next transform step: the transforms do not change
in between), which is most of the time. The farthest-point picks of the encoders
are computed once (:func:`coalesce_lite.nn.pointnet2.reuse_farthest_points`: FPS
does not change under a part's scale and translation), and the Adam steps are
written out (:class:`_Adam`, the same numbers as ``torch.optim.Adam`` without the
seconds its first import takes). Timings are in ``benchmarks/README.md``
(``bench_assembly.py``).

Caveat: h falling does not mean the parts move toward their true placement. With
the lite networks the field reads about 0 at many inner matching queries, so
lowering h can pull parts into the joint, and Adam's normalised steps move every
unknown by about ``lr_transform`` per step even where h is nearly flat. The
paper's settings stay the defaults of this function;
:func:`coalesce_lite.assembly.assemble` uses smaller steps chosen on *training*
shapes (:data:`coalesce_lite.settings.LITE_TTO`, ``benchmarks/tto_validation.py``),
and ``tto_rounds=0`` there skips the stage. How far TTO moves parts, and how much
of a known displacement it removes, is measured in ``results/`` and by
:mod:`coalesce_lite.recovery`.

>>> import data_gen
>>> from coalesce_lite import erode_points
>>> from coalesce_lite.pretrained import load_pretrained
>>> from coalesce_lite import tto
>>> net, _ = load_pretrained("joints", "mug")
>>> s = data_gen.generate("mug", 4)                       # a held-out test mug
>>> pp = erode_points(s.mesh, s.face_labels, s.part_names)
>>> r = tto.test_time_optimize(net, pp.points, pp.normals, pp.present, rounds=2)
>>> len(r.history), [h["phase"] for h in r.history[:2]], r.scale.shape, r.translation.shape
(4, ['transform', 'decoder'], (2,), (2, 3))
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch

from ._checks import check_device, check_positive_float, check_positive_int, check_seed
from .nn import check_network
from .nn.pointnet2 import reuse_farthest_points
from .settings import PAPER_TTO

__all__ = ["N_MATCH", "ROUNDS", "LR_TRANSFORM", "LR_DECODER", "BETAS", "LAMBDA", "SCHEDULES", "STEP_RULES",
           "MATCH_RULES",
           "TTOResult", "match_points_from_parts", "tto_objective", "test_time_optimize"]

# The paper's settings (coalesce_lite.settings.PAPER_TTO), the defaults of this module's functions.
#: Size of N(J), the near-joint points of the matching objective (paper: 1024).
N_MATCH = PAPER_TTO.n
#: Rounds of (transform step, decoder step) (paper: 25).
ROUNDS = PAPER_TTO.rounds
#: Adam step sizes of the transforms and of the decoder weights (paper: 0.002 and 1e-4).
LR_TRANSFORM = PAPER_TTO.lr_transform
LR_DECODER = PAPER_TTO.lr_decoder
#: Adam's (beta1, beta2), as in the authors' code.
BETAS = PAPER_TTO.betas
#: Offset along the normal of the matching queries (paper: 0.005).
LAMBDA = PAPER_TTO.lam
#: Step-size schedules over the rounds: the paper's constant steps, or a cosine decay to 0.
SCHEDULES = ("constant", "cosine")
#: Step rules (``test_time_optimize(step_rule=...)``): every Adam step (the paper), or only those
#: that do not raise h.
STEP_RULES = ("adam", "monotone")
#: How N(J) is chosen (``match=``): ``n / K`` first points of each of the K present parts, or the
#: ``n`` points of all parts nearest their parts' open boundaries, as training chose them.
MATCH_RULES = ("even", "nearest")


# ----------------------------------------------------------------------------- checks

def _check_betas(betas) -> tuple:
    try:
        b = tuple(float(x) for x in betas)
    except (TypeError, ValueError):
        raise ValueError(f"betas must be two numbers in [0, 1), got {betas!r}") from None
    if len(b) != 2 or not all(np.isfinite(x) and 0 <= x < 1 for x in b):
        raise ValueError(f"betas must be two numbers in [0, 1), got {betas!r}")
    return b


def _to_numpy(x, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers, got {type(x).__name__}") from None
    return a


def _check_parts(points, normals, present, n_parts=None):
    """(P, N, 3) float64 points and normals, (P,) bool present, checked."""
    points = _to_numpy(points, "points")
    if points.ndim != 3 or points.shape[2] != 3 or points.shape[0] == 0 or points.shape[1] == 0:
        raise ValueError(f"points must have shape (P, N, 3): N points for each of P parts, got {points.shape}")
    if n_parts is not None and points.shape[0] != n_parts[0]:
        raise ValueError(n_parts[1].format(got=points.shape[0]))
    normals = _to_numpy(normals, "normals")
    if normals.shape != points.shape:
        raise ValueError(f"normals must have the shape of points {points.shape}, got {normals.shape}")
    present = np.asarray(present.detach().cpu() if isinstance(present, torch.Tensor) else present)
    if present.shape != (points.shape[0],):
        raise ValueError(f"present must have shape ({points.shape[0]},): one flag per part, got {present.shape}")
    if present.dtype != bool:
        if not np.issubdtype(present.dtype, np.integer) or not np.isin(present, (0, 1)).all():
            raise ValueError(f"present must be a bool (or 0/1) array, got {present.dtype} values "
                             f"{present.tolist()}")
        present = present == 1
    if not present.any():
        raise ValueError("no part is present (present is all False): there is nothing to optimise")
    for name, a in (("points", points), ("normals", normals)):
        bad = ~np.isfinite(a).all(axis=(1, 2))
        if bad.any():
            raise ValueError(f"{name} of part(s) {np.flatnonzero(bad).tolist()} contain NaN or infinite values")
    length = np.linalg.norm(normals[present], axis=-1)
    if (length < 1e-6).any():
        raise ValueError(f"normals of the present parts have {int((length < 1e-6).sum())} (near) zero vectors; "
                         "the matching objective needs a direction at every point")
    return points, normals, present


def _split_counts(present: np.ndarray, n: int, n_points: int) -> np.ndarray:
    """Match points per part: ``n`` shared evenly by the present parts (the first ones get the remainder)."""
    idx = np.flatnonzero(present)
    counts = np.zeros(len(present), dtype=np.int64)
    counts[idx] = n // len(idx)
    counts[idx[: n % len(idx)]] += 1
    if counts.max() > n_points:
        raise ValueError(f"n={n} match points over {len(idx)} present part(s) need {counts.max()} points per part, "
                         f"but each part has only {n_points}")
    return counts


def _check_match(match, distances, present: np.ndarray, n_points: int):
    """``distances`` as a (P, N) float64 array for ``match="nearest"``, None for ``"even"``; checked."""
    if match not in MATCH_RULES:
        raise ValueError(f"match must be one of {list(MATCH_RULES)}, got {match!r}")
    if match == "even":
        return None
    if distances is None:
        raise ValueError('match="nearest" needs distances, the distance of every point to the open boundary '
                         "of its part (part_clouds(..., distances=True), PartPoints.joint_distance)")
    d = _to_numpy(distances, "distances")
    if d.shape != (len(present), n_points):
        raise ValueError(f"distances must have shape {(len(present), n_points)}: one per point, got {d.shape}")
    rows = d[present]
    if np.isnan(rows).any() or (rows < 0).any():
        raise ValueError("distances of the present parts must be non-negative (inf where a part has no open "
                         "boundary), got NaN or negative values")
    return d


def _match_index(present: np.ndarray, n: int, n_points: int, distances=None):
    """(part index (n,), point index (n,)) of the match points, ascending by part, then point.

    ``distances`` None: the even split; a (P, N) array: the ``n`` present points of smallest
    distance (ties by part, then point; a part without open boundary has ``inf`` everywhere).
    """
    if distances is None:
        counts = _split_counts(present, n, n_points)
        part = np.repeat(np.arange(len(present)), counts)
        point = np.concatenate([np.arange(c) for c in counts])
        return part, point
    if n > int(present.sum()) * n_points:
        raise ValueError(f"n={n} match points, but the {int(present.sum())} present part(s) have only "
                         f"{int(present.sum()) * n_points} points")
    flat = np.flatnonzero(present.repeat(n_points))            # the present parts' points only
    pick = flat[np.argsort(distances.ravel()[flat], kind="stable")[:n]]
    pick.sort()
    return pick // n_points, pick % n_points


# ----------------------------------------------------------------------------- match points

def match_points_from_parts(points, normals, present, n: int = N_MATCH, *, match: str = "even",
                            distances=None):
    """The near-joint points N(J) of the present parts, found without ground truth.

    Every part's points come sorted by distance to the joint (the first ones
    are the nearest, as :func:`coalesce_lite.erosion.erode_points` stores
    them), so N(J) is taken from the first points of the present parts, by
    one of two rules (``match``):

    - ``"even"`` (default): the ``n`` points are shared *evenly* by the
      present parts (``n // K`` each for K present parts; the first ``n % K``
      present parts, in part order, get one more): the joint must meet every
      part, whatever its size. A part with a short boundary (a leg) then
      lends points far from its cut: on training chair 0 the legs' share
      reaches 0.12 from their boundary.
    - ``"nearest"``: the ``n`` points of all present parts nearest their
      parts' open boundaries (``distances``), as the training data chose the
      matching points (the 1024 eroded samples nearest the segmentation
      boundary). On training chair 0 they all lie within 0.027 of a boundary.

    Parameters
    ----------
    points : (P, N, 3) array_like
        Part point clouds, block ``i`` for part ``i``, each sorted by joint distance.
    normals : (P, N, 3) array_like
        Their outward normals (non-zero for present parts).
    present : (P,) bool array_like
    n : int, default 1024
        Size of N(J); at most ``K * N``.
    match : {"even", "nearest"}, default "even"
    distances : (P, N) array_like, optional
        Needed by ``"nearest"``: each point's distance to its part's open boundary, in the
        units of ``points`` (``part_clouds(..., distances=True)``, or
        ``PartPoints.joint_distance``); ``inf`` for a part without one.

    Returns
    -------
    points : (n, 3) float32
    normals : (n, 3) float32, unit length
    labels : (n,) int64, the part index of each point, ascending

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.random.default_rng(0).random((2, 600, 3)); nrm = np.ones((2, 600, 3))
    >>> p, nr, lab = match_points_from_parts(pts, nrm, [True, True], n=1024)
    >>> p.shape, np.bincount(lab).tolist(), bool(np.allclose(np.linalg.norm(nr, axis=1), 1))
    ((1024, 3), [512, 512], True)
    """
    n = check_positive_int(n, "n")
    points, normals, present = _check_parts(points, normals, present)
    distances = _check_match(match, distances, present, points.shape[1])
    part, point = _match_index(present, n, points.shape[1], distances)
    nrm = normals[part, point]
    nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
    return points[part, point].astype(np.float32), nrm.astype(np.float32), part.astype(np.int64)


# ----------------------------------------------------------------------------- the objective

def _match_l1(net, placed, z, normals, part, point, lam):
    """h: mean |f(q) - target| over the 2n matching queries of the placed points (1, P, N, 3), code z."""
    from .losses import match_queries

    queries, targets = match_queries(placed[:, part, point], normals[:, part, point], lam)
    return torch.mean(torch.abs(net.decode(z, queries) - targets))


def _check_net(net, category):
    check_network(net, "joints", category)
    names = ", ".join(net.part_names)
    return (len(net.part_names),
            f"points has {{got}} part blocks, but the {net.category!r} network expects {len(net.part_names)} "
            f"({names}): is the network of another category?")


def _inputs(net, points, normals, present, category, device):
    n_parts = _check_net(net, category)
    points, normals, present = _check_parts(points, normals, present, n_parts)
    if points.shape[1] < net.min_points:
        raise ValueError(f"each part needs at least {net.min_points} points (the encoders' minimum), "
                         f"got {points.shape[1]}")
    extent = points[present].max(axis=1) - points[present].min(axis=1)       # (K, 3)
    flat = np.flatnonzero(extent.max(axis=1) <= 1e-9)
    if len(flat):
        names = [net.part_names[i] for i in np.flatnonzero(present)[flat]]
        raise ValueError(f"part(s) {names} have all their points at one place: not a part to place")
    as_t = lambda a: torch.as_tensor(a, dtype=torch.float32, device=device)[None]   # noqa: E731
    return as_t(points), as_t(normals), torch.as_tensor(present, device=device)[None], present


def tto_objective(net, points, normals, present, *, n: int = N_MATCH, lam: float = LAMBDA,
                  match: str = "even", distances=None, category=None) -> float:
    """The matching objective h of parts placed as given, with the network as it is.

    Parameters
    ----------
    net : JointSynthesisNet
    points, normals : (P, N, 3) array_like
        Placed part points (sorted by joint distance) and their normals.
    present : (P,) bool array_like
    n : int, default 1024, size of N(J) (:func:`match_points_from_parts`)
    lam : float, default 0.005
    match : {"even", "nearest"}, default "even"; distances : (P, N) array_like, optional
        How N(J) is chosen (:func:`match_points_from_parts`).
    category : str, optional, checked against the network's category

    Returns
    -------
    float
        ``mean |f(p + lam n)| + |f(p - lam n) - 1|`` over the match points, halved (in [0, 1] up
        to the output clamp's leak).

    Examples
    --------
    >>> net, _ = load_pretrained("joints", "mug")                        # doctest: +SKIP
    >>> h = tto_objective(net, pp.points, pp.normals, pp.present)       # doctest: +SKIP
    >>> 0.0 <= h <= 1.0                                                  # doctest: +SKIP
    True
    """
    n = check_positive_int(n, "n")
    lam = check_positive_float(lam, "lam")
    device = net.device if hasattr(net, "device") else "cpu"
    placed, nrm, pres, present_np = _inputs(net, points, normals, present, category, device)
    distances = _check_match(match, distances, present_np, placed.shape[2])
    part, point = _match_index(present_np, n, placed.shape[2], distances)
    was_training = net.training
    net.eval()
    try:
        with torch.no_grad():
            return float(_match_l1(net, placed, net.encode(placed, nrm, pres), nrm, part, point, lam))
    finally:
        net.train(was_training)


# ----------------------------------------------------------------------------- optimisation

@dataclass
class TTOResult:
    """What :func:`test_time_optimize` returns.

    Attributes
    ----------
    model : JointSynthesisNet
        The optimised deep copy (eval mode); the input network is untouched.
    scale : (P,) float32
        Per-part scale about the part's centroid (1 for absent parts).
    translation : (P, 3) float32
        Per-part translation (zeros for absent parts).
    centers : (P, 3) float32
        The centroids the scales act about (mean of each part's input points).
    points : (P, N, 3) float32
        The transformed part points, ``points + (scale - 1)(points - centers) + translation``
        per part (absent parts as given).
    normals : (P, N, 3) float32
        The input normals (unchanged by the transforms).
    present : (P,) bool
    z : (1, z_dim) float32 tensor
        The shape code of the transformed parts (on the optimisation's device); decode with
        ``model.decode(z, queries)``.
    match_points, match_normals : (n, 3) float32
        N(J) after the transforms, and their normals.
    match_labels : (n,) int64
    history : list of dict
        One per step: ``step`` (0, 1, ...), ``round``, ``phase`` ("transform" on even steps,
        "decoder" on odd ones) and ``objective``, the value of h that step started from
        (before its update).
    objective_before : float
        h of the input placement and network (equals ``history[0]["objective"]``).
    objective_after : float
        h after the last step.
    undone : list of int
        Steps undone by ``step_rule="monotone"`` (empty for ``"adam"``).
    """

    model: object
    scale: np.ndarray
    translation: np.ndarray
    centers: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    present: np.ndarray
    z: torch.Tensor
    match_points: np.ndarray
    match_normals: np.ndarray
    match_labels: np.ndarray
    history: list
    objective_before: float
    objective_after: float
    undone: list = field(default_factory=list)

    def apply(self, mesh, part: int):
        """``mesh`` moved like part ``part``'s points: ``c + s (x - c) + t`` (a new Trimesh).

        Parameters
        ----------
        mesh : trimesh.Trimesh
            The part's mesh where its input points were (e.g. an eroded part).
        part : int
            The part's index in the network's part order (``model.part_names``).

        Returns
        -------
        trimesh.Trimesh
        """
        import trimesh

        part = check_positive_int(part, "part", minimum=0, maximum=len(self.scale) - 1)
        c = self.centers[part].astype(np.float64)
        moved = c + float(self.scale[part]) * (np.asarray(mesh.vertices, dtype=np.float64) - c) \
            + self.translation[part].astype(np.float64)
        return trimesh.Trimesh(moved, np.asarray(mesh.faces).copy(), process=False)

    @property
    def objectives(self) -> np.ndarray:
        """(2 * rounds,) float64: the ``objective`` column of :attr:`history`, for plotting."""
        return np.array([h["objective"] for h in self.history])


class _Adam:
    """Adam without weight decay, the update of ``torch.optim.Adam`` written out.

    The first ``torch.optim.Adam`` of a process imports ``torch._dynamo``, which takes
    seconds: most of a short assembly run from the command line.
    ``tests/test_tto.py`` checks this class against ``torch.optim.Adam`` step by step.
    """

    def __init__(self, params, lr: float, betas=(0.9, 0.999), eps: float = 1e-8):
        self.params = list(params)
        self.lr, (self.beta1, self.beta2), self.eps = float(lr), betas, float(eps)
        self.t = 0
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]

    def zero_grad(self, set_to_none: bool = True):
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self):
        self.t += 1
        c1 = 1.0 - self.beta1 ** self.t
        c2_sqrt = (1.0 - self.beta2 ** self.t) ** 0.5
        for p, m, v in zip(self.params, self.m, self.v):
            if p.grad is None:
                continue
            g = p.grad
            m.lerp_(g, 1.0 - self.beta1)
            v.mul_(self.beta2).addcmul_(g, g, value=1.0 - self.beta2)
            denom = (v.sqrt() / c2_sqrt).add_(self.eps)
            p.addcdiv_(m, denom, value=-self.lr / c1)


def _saved(opt: _Adam):
    """What undoing a step of ``opt`` needs: its parameters, moments and step count, copied."""
    return (opt, opt.t, [p.detach().clone() for p in opt.params], [m.clone() for m in opt.m],
            [v.clone() for v in opt.v])


@torch.no_grad()
def _restore(saved) -> None:
    """Put an optimiser and its parameters back as :func:`_saved` copied them."""
    opt, t, params, m, v = saved
    opt.t = t
    for dst, src in zip(opt.params, params):
        dst.copy_(src)
    for dst, src in zip(opt.m, m):
        dst.copy_(src)
    for dst, src in zip(opt.v, v):
        dst.copy_(src)


def _stalled(history: list, patience: int, tol: float) -> bool:
    """True when the last ``patience`` rounds' objectives came no lower than ``(1 - tol)`` x the best before.

    >>> h = [{"objective": v} for v in (1.0, 0.9, 0.8, 0.8, 0.8, 0.8)]
    >>> _stalled(h, 1, 1e-3), _stalled(h, 2, 1e-3), _stalled(h[:4], 2, 1e-3)
    (True, False, False)
    """
    values = [h["objective"] for h in history]
    if len(values) <= 2 * patience:
        return False
    before, recent = min(values[:-2 * patience]), min(values[-2 * patience:])
    return recent > (1.0 - tol) * before


def _lr_factor(schedule: str, k: int, rounds: int) -> float:
    """Step-size factor of round ``k`` of ``rounds``: 1 (``"constant"``) or a cosine from 1 to near 0.

    >>> [round(_lr_factor("cosine", k, 4), 3) for k in range(4)]
    [1.0, 0.854, 0.5, 0.146]
    """
    if schedule == "constant":
        return 1.0
    return 0.5 * (1.0 + np.cos(np.pi * k / rounds))


def _place(points, centers, scale, translation):
    """Transformed points (1, P, N, 3); exactly ``points`` at the identity."""
    return points + (scale - 1.0)[None, :, None, None] * (points - centers[None, :, None, :]) \
        + translation[None, :, None, :]


def test_time_optimize(net, points, normals, present, *, rounds: int = ROUNDS,
                       lr_transform: float = LR_TRANSFORM, lr_decoder: float = LR_DECODER,
                       betas=BETAS, lam: float = LAMBDA, n: int = N_MATCH, seed: int = 0,
                       schedule: str = "constant", patience=None, tol: float = 1e-3,
                       step_rule: str = "adam", match: str = "even", distances=None, category=None,
                       device="cpu", progress: bool = False) -> TTOResult:
    """Alternate Adam on the part transforms and on the decoder weights (paper 3.3).

    Step ``2k`` (phase "transform") moves the per-part scales and translations
    with the decoder frozen; step ``2k + 1`` (phase "decoder") moves the
    decoder's weights with the transforms frozen. Both minimise the L1
    matching objective h on the ``n`` near-joint points of
    :func:`match_points_from_parts`, which move with their part; the shape
    code is recomputed from the transformed parts at every step. See the
    module docstring for the conventions (transforms about each part's
    centroid, identity at the start).

    Parameters
    ----------
    net : JointSynthesisNet
        E.g. ``load_pretrained("joints", category)[0]``; never modified (a deep copy is optimised).
    points : (P, N, 3) array_like
        Aligned part points, block ``i`` for ``net.part_names[i]``, each sorted by joint
        distance (first ``n_local`` nearest), N >= ``net.min_points`` (512); finite everywhere
        (absent parts' blocks are ignored: zeros, as ``erode_points`` writes them, are fine).
    normals : (P, N, 3) array_like
        Their outward normals (non-zero for present parts).
    present : (P,) bool array_like
    rounds : int, default 25
        Rounds of one transform step and one decoder step (2 * rounds steps).
    lr_transform, lr_decoder : float, default 0.002 and 1e-4
        Adam step sizes.
    betas : (float, float), default (0.5, 0.999)
    lam : float, default 0.005
    n : int, default 1024, size of N(J)
    seed : int
        Seeds torch's RNG inside the call (nothing here draws from it; kept for safety).
    schedule : {"constant", "cosine"}, default "constant"
        Step sizes over the rounds: the paper's constant ones, or a cosine decay to near 0.
    patience : int >= 1, optional
        Stop early, after a decoder step, once the objective of the last ``patience`` rounds
        has come no lower than ``(1 - tol)`` times its best before them (default: run every
        round, as the paper does). ``history`` then has fewer than ``2 * rounds`` entries.
    tol : float > 0, default 1e-3
        The relative fall that counts as progress for ``patience``.
    step_rule : {"adam", "monotone"}, default "adam"
        ``"adam"``: every Adam step is taken (the paper). ``"monotone"``: a step after
        which h is higher than before it is undone (parameters and Adam's moments), and the
        step size of its kind of unknown is halved for the rest of the run; so h never
        rises. A transform step is judged by the objective that the following decoder step
        starts from (the same encoder pass), a decoder step by the one the following
        transform step starts from, and the last decoder step by the final objective: the
        rule costs an encoder pass only for a transform step it undoes.
        ``history`` records the objective each step starts from, after any undo, and
        ``TTOResult.undone`` the steps undone.
    match : {"even", "nearest"}, default "even"
        How N(J) is chosen (:func:`match_points_from_parts`): ``n / K`` points of each part,
        or the ``n`` nearest their parts' open boundaries, as in training.
    distances : (P, N) array_like, optional
        Each point's distance to its part's open boundary, in the units of ``points``; needed
        by ``match="nearest"``. The choice is made once, at the start (the points keep their
        order under the transforms).
    category : str, optional
        When given, the network must be of this category.
    device : str or torch.device, default "cpu"
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    TTOResult

    Raises
    ------
    ValueError
        ``rounds < 1``, non-positive step sizes, bad ``betas``, wrong shapes, non-finite points
        or normals, no present part, fewer points per part than the encoders need, a part whose
        points all coincide, a network that is not a JointSynthesisNet or is of another category,
        an unknown ``match`` or ``"nearest"`` without valid ``distances``.

    Examples
    --------
    >>> r = test_time_optimize(net, pp.points, pp.normals, pp.present, rounds=5)   # doctest: +SKIP
    >>> r.objective_after < r.objective_before                                      # doctest: +SKIP
    True
    """
    rounds = check_positive_int(rounds, "rounds")
    lr_transform = check_positive_float(lr_transform, "lr_transform")
    lr_decoder = check_positive_float(lr_decoder, "lr_decoder")
    betas = _check_betas(betas)
    lam = check_positive_float(lam, "lam")
    n = check_positive_int(n, "n")
    seed = check_seed(seed)
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {list(SCHEDULES)}, got {schedule!r}")
    if patience is not None:
        patience = check_positive_int(patience, "patience (None: every round)")
    if step_rule not in STEP_RULES:
        raise ValueError(f"step_rule must be one of {list(STEP_RULES)}, got {step_rule!r}")
    monotone = step_rule == "monotone"
    tol = check_positive_float(tol, "tol")
    device = check_device(device)
    x, nrm, pres, present_np = _inputs(net, points, normals, present, category, device)
    distances = _check_match(match, distances, present_np, x.shape[2])
    part, point = _match_index(present_np, n, x.shape[2], distances)

    from tqdm.auto import tqdm

    with torch.random.fork_rng(devices=[]), reuse_farthest_points():
        torch.manual_seed(seed)
        model = copy.deepcopy(net).to(device).eval()
        flags = [p.requires_grad for p in model.parameters()]
        for p in model.parameters():
            p.requires_grad_(False)
        decoder_params = model.field_parameters()   # IM-NET: the whole decoder

        P = x.shape[1]
        w = pres[0].to(x.dtype)
        centers = (x[0].mean(dim=1) * w[:, None]).detach()                       # (P, 3)
        scale = torch.ones(P, device=device, requires_grad=True)
        translation = torch.zeros(P, 3, device=device, requires_grad=True)
        opt_t = _Adam([scale, translation], lr=lr_transform, betas=betas)
        opt_d = _Adam(decoder_params, lr=lr_decoder, betas=betas)
        gauge = model.frame == "joint"

        def encode():
            """Placed points and their code, with the graph back to the transforms."""
            placed = _place(x, centers, scale, translation)
            return placed, model.encode(placed, nrm, pres)

        # One encoder pass per round: the code computed for a decoder step (transforms
        # frozen) is the code of the next transform step too, so its graph is kept for that
        # step's backward; only the decoder runs again (with the updated weights).
        placed, z = encode()
        history, undone = [], []
        shrink = {"transform": 1.0, "decoder": 1.0}      # halved for each undone step of that kind
        before_t = before_d = None                       # (h before the step, saved state) of the last steps
        bar = tqdm(range(2 * rounds), desc="test-time optimisation", leave=False, disable=not progress)
        for step in bar:
            factor = _lr_factor(schedule, step // 2, rounds)
            opt_t.lr = lr_transform * factor * shrink["transform"]
            opt_d.lr = lr_decoder * factor * shrink["decoder"]
            if step % 2 == 0:                    # transforms move, decoder frozen
                loss = _match_l1(model, placed, z, nrm, part, point, lam)
                if monotone and before_d is not None and float(loss.detach()) > before_d[0]:
                    _restore(before_d[1])        # the decoder step raised h: undo it
                    shrink["decoder"] *= 0.5
                    undone.append(step - 1)
                    loss = _match_l1(model, placed, z, nrm, part, point, lam)
                if monotone:
                    before_t = (float(loss.detach()), _saved(opt_t))
                opt_t.zero_grad(set_to_none=True)
                loss.backward()
                for g in (scale.grad, translation.grad):
                    g[~pres[0]] = 0.0            # absent parts stay at the identity
                opt_t.step()
                if gauge:                        # h cannot see a common translation: keep its mean at 0
                    with torch.no_grad():
                        translation[pres[0]] -= translation[pres[0]].mean(dim=0)
                phase = "transform"
            else:                                # decoder moves, transforms frozen
                placed, z = encode()
                for p in decoder_params:
                    p.requires_grad_(True)
                loss = _match_l1(model, placed.detach(), z.detach(), nrm, part, point, lam)
                if monotone and float(loss.detach()) > before_t[0]:
                    _restore(before_t[1])        # the transform step raised h: undo it
                    shrink["transform"] *= 0.5
                    undone.append(step - 1)
                    placed, z = encode()
                    loss = _match_l1(model, placed.detach(), z.detach(), nrm, part, point, lam)
                if monotone:
                    before_d = (float(loss.detach()), _saved(opt_d))
                opt_d.zero_grad(set_to_none=True)
                loss.backward()
                opt_d.step()
                for p in decoder_params:
                    p.requires_grad_(False)
                phase = "decoder"
            value = float(loss.detach())
            if not np.isfinite(value):
                raise ValueError(f"the objective became {value} at step {step}: the network or the "
                                 "inputs produce non-finite values")
            history.append({"step": step, "round": step // 2, "phase": phase, "objective": value})
            bar.set_postfix(objective=f"{value:.4f}")
            if patience is not None and phase == "decoder" and _stalled(history, patience, tol):
                break                            # after a decoder step, like the end of the last round

        placed, z = placed.detach(), z.detach()       # the last decoder step's: transforms unchanged since
        with torch.no_grad():
            after = float(_match_l1(model, placed, z, nrm, part, point, lam))
            if monotone and before_d is not None and after > before_d[0]:
                _restore(before_d[1])            # the last decoder step raised h: undo it
                undone.append(history[-1]["step"])
                after = float(_match_l1(model, placed, z, nrm, part, point, lam))
        for p, flag in zip(model.parameters(), flags):
            p.requires_grad_(flag)

    placed_np = placed[0].cpu().numpy().astype(np.float32)
    return TTOResult(
        model=model,
        scale=scale.detach().cpu().numpy().astype(np.float32),
        translation=translation.detach().cpu().numpy().astype(np.float32),
        centers=centers.cpu().numpy().astype(np.float32),
        points=placed_np,
        normals=nrm[0].cpu().numpy().astype(np.float32),
        present=present_np.copy(),
        z=z,
        match_points=placed_np[part, point].copy(),
        match_normals=(nrm[0, part, point] / torch.linalg.vector_norm(nrm[0, part, point], dim=-1,
                                                                       keepdim=True)).cpu().numpy(),
        match_labels=part.astype(np.int64),
        history=history,
        objective_before=history[0]["objective"],
        objective_after=after,
        undone=undone,
    )


test_time_optimize.__test__ = False     # not a pytest test, whatever imports it
