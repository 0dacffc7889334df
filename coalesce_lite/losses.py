"""Losses of COALESCE (paper 3.1 and 3.2) and the point-set distances used to evaluate it.

mse_loss      : IM-NET's occupancy loss L_mse, mean squared error
match_queries : the 2M query points of L_match (each point pushed out and in along its normal)
match_loss    : the paper's part-joint matching loss L_match on those queries
ALPHA         : the weight of L_match in L_joint = L_mse + ALPHA * L_match (paper: 0.2)
emd           : exact earth mover's distance between equal-size point sets (optimal matching)
chamfer       : symmetric chamfer distance (mean squared nearest distances, both ways, summed)

Every function takes and returns ``torch`` tensors (numpy arrays are accepted and
converted to float32 on the device of the first tensor argument, or the CPU), is
differentiable with respect to its point/prediction inputs, and raises
``ValueError`` on wrong shapes or NaN/infinite values.

>>> import torch
>>> from coalesce_lite import losses
>>> p = torch.rand(2, 1024, 3); n = torch.nn.functional.normalize(torch.randn(2, 1024, 3), dim=-1)
>>> queries, targets = losses.match_queries(p, n)
>>> queries.shape, targets.shape
(torch.Size([2, 2048, 3]), torch.Size([2, 2048]))
>>> float(losses.match_loss(targets, targets))   # a perfect indicator
0.0
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from .settings import ALPHA, LAMBDA   # the weight of L_match (0.2); its queries' offset along the normal

__all__ = ["mse_loss", "match_queries", "match_loss", "ALPHA", "LAMBDA", "emd", "chamfer"]

_REDUCTIONS = ("mean", "none")
_CHUNK = 1 << 24  # distance-matrix entries computed at once by chamfer


def _tensor(x, name: str, device=None) -> torch.Tensor:
    """``x`` as a floating tensor (numpy input: float32 on ``device``), finite."""
    if not isinstance(x, torch.Tensor):
        try:
            x = torch.as_tensor(np.asarray(x, dtype=np.float32), device=device)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a tensor or an array of numbers, got {type(x).__name__}") from None
    if not torch.is_floating_point(x):
        x = x.float()
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} contains NaN or infinite values")
    return x


def _points(x, name: str, device=None) -> torch.Tensor:
    x = _tensor(x, name, device)
    if x.ndim != 3 or x.shape[-1] != 3 or x.shape[1] == 0:
        raise ValueError(f"{name} must have shape (B, N, 3) with N >= 1, got {tuple(x.shape)}")
    return x


def _reduction(reduction: str) -> str:
    if reduction not in _REDUCTIONS:
        raise ValueError(f"reduction must be one of {_REDUCTIONS}, got {reduction!r}")
    return reduction


def mse_loss(pred, target) -> torch.Tensor:
    """L_mse = mean over all samples of ``(pred - target)^2`` (IM-NET's loss).

    Parameters
    ----------
    pred : (B, Q) float tensor
        Predicted occupancy ``f(p)`` in [0, 1].
    target : (B, Q) tensor, any numeric dtype
        Ground-truth occupancy ``F(p)``: 1 inside, 0 outside (uint8 is fine).

    Returns
    -------
    () float tensor
        ``1/(B Q) sum (f(p) - F(p))^2``; for batch size 1 exactly the paper's
        ``1/|S| sum_{p in S} |f(p) - F(p)|^2``, otherwise its mean over shapes.

    Examples
    --------
    >>> mse_loss(torch.tensor([[0.5, 1.0]]), torch.tensor([[0, 1]], dtype=torch.uint8))
    tensor(0.1250)
    """
    pred = _tensor(pred, "pred")
    target = _tensor(target, "target", pred.device).to(pred.dtype)
    if pred.shape != target.shape or pred.ndim != 2 or pred.numel() == 0:
        raise ValueError(f"pred and target must have the same shape (B, Q), got "
                         f"{tuple(pred.shape)} and {tuple(target.shape)}")
    return torch.mean((pred - target) ** 2)


def match_queries(points, normals, lam: float = LAMBDA):
    """Query points and targets of L_match: ``p + lam n`` (target 0), ``p - lam n`` (target 1).

    Parameters
    ----------
    points : (B, M, 3) float tensor
        Surface points of the (aligned) input parts near the joint, N(J) in
        the paper (M = 1024 there). Gradients flow back to them, so test-time
        optimisation can move the parts.
    normals : (B, M, 3) float tensor
        Outward normals at ``points``; normalised here to unit length (a
        normal shorter than 1e-6 is an error).
    lam : float
        Offset along the normal, > 0 (paper: 0.005 of the bbox diagonal).

    Returns
    -------
    queries : (B, 2M, 3) tensor
        ``[p + lam n for every p, then p - lam n for every p]``.
    targets : (B, 2M) tensor
        0 for the first M queries (just outside), 1 for the last M (just inside).

    Examples
    --------
    >>> q, t = match_queries(torch.zeros(1, 1, 3), torch.tensor([[[0.0, 2.0, 0.0]]]), lam=0.1)
    >>> q[0, :, 1].tolist(), t.tolist()
    ([0.10000000149011612, -0.10000000149011612], [[0.0, 1.0]])
    """
    points = _points(points, "points")
    normals = _points(normals, "normals", points.device).to(points.dtype)
    if normals.shape != points.shape:
        raise ValueError(f"normals must have the shape of points {tuple(points.shape)}, "
                         f"got {tuple(normals.shape)}")
    try:
        lam = float(lam)
    except (TypeError, ValueError):
        raise ValueError(f"lam must be a number, got {lam!r}") from None
    if not np.isfinite(lam) or lam <= 0:
        raise ValueError(f"lam must be a positive number, got {lam!r}")
    length = torch.linalg.vector_norm(normals, dim=-1, keepdim=True)
    if bool((length < 1e-6).any()):
        raise ValueError(f"normals has {int((length < 1e-6).sum())} (near) zero vectors; "
                         "L_match needs a direction at every point")
    step = lam * normals / length
    queries = torch.cat([points + step, points - step], dim=1)
    B, M = points.shape[:2]
    targets = torch.cat([points.new_zeros(B, M), points.new_ones(B, M)], dim=1)
    return queries, targets


def match_loss(pred, targets) -> torch.Tensor:
    """The paper's L_match on the predictions at :func:`match_queries` points.

    ``L_match = 1/(2|N(J)|) sum_{p in N(J)} |f(p + lam n)|^2 + |f(p - lam n) - 1|^2``,
    averaged over the batch. With the targets of :func:`match_queries` (0 for
    the outer, 1 for the inner half) this is the mean of ``(pred - targets)^2``
    over the 2M queries.

    Parameters
    ----------
    pred : (B, 2M) float tensor
        Decoder output at the queries of :func:`match_queries`.
    targets : (B, 2M) tensor
        The targets that :func:`match_queries` returned (0 then 1).

    Returns
    -------
    () float tensor

    Examples
    --------
    >>> match_loss(torch.tensor([[0.0, 0.5]]), torch.tensor([[0.0, 1.0]]))
    tensor(0.1250)
    """
    pred = _tensor(pred, "pred")
    targets = _tensor(targets, "targets", pred.device).to(pred.dtype)
    if pred.shape != targets.shape or pred.ndim != 2 or pred.shape[1] % 2 or pred.shape[1] == 0:
        raise ValueError(f"pred and targets must have the same shape (B, 2M), got "
                         f"{tuple(pred.shape)} and {tuple(targets.shape)}")
    return torch.mean((pred - targets) ** 2)


def emd(a, b, reduction: str = "mean") -> torch.Tensor:
    """Exact earth mover's distance: mean Euclidean distance under the optimal matching.

    For every batch item the one-to-one matching ``sigma`` of ``a`` to ``b``
    that minimises the sum of *Euclidean* (not squared) distances is found
    exactly with ``scipy.optimize.linear_sum_assignment`` on the detached
    float64 distance matrix; the value ``1/N sum_i |a_i - b_sigma(i)|`` is then
    recomputed in torch, so gradients flow to ``a`` and ``b`` through the
    matched distances (the matching itself is piecewise constant).

    Parameters
    ----------
    a, b : (B, N, 3) float tensors
        Point sets of the same size N (an exact assignment per item: seconds for a
        batch of 2048-point sets).
    reduction : {"mean", "none"}
        ``"mean"``: a scalar, the mean over the batch; ``"none"``: (B,) values.

    Returns
    -------
    () or (B,) float tensor

    Examples
    --------
    >>> a = torch.tensor([[[0.0, 0, 0], [1.0, 0, 0]]])
    >>> emd(a, a.flip(1) + torch.tensor([0.0, 0.5, 0]))   # match each point to its shifted copy
    tensor(0.5000)
    """
    reduction = _reduction(reduction)
    a = _points(a, "a")
    b = _points(b, "b", a.device).to(a.dtype)
    if a.shape != b.shape:
        raise ValueError(f"emd needs point sets of equal size: a is {tuple(a.shape)}, b is {tuple(b.shape)}")
    cost = torch.cdist(a.detach().double(), b.detach().double(),
                       compute_mode="donot_use_mm_for_euclid_dist").cpu().numpy()
    match = np.stack([linear_sum_assignment(c)[1] for c in cost])          # (B, N)
    index = torch.as_tensor(match, device=a.device)[..., None].expand(-1, -1, 3)
    diff = a - torch.gather(b, 1, index)
    # sqrt with a floor far below any meaningful distance keeps the gradient finite at 0
    dist = torch.sqrt(torch.clamp((diff ** 2).sum(-1), min=1e-24))
    per_item = dist.mean(dim=1)
    return per_item.mean() if reduction == "mean" else per_item


def chamfer(a, b, reduction: str = "mean") -> torch.Tensor:
    """Symmetric chamfer distance with squared distances.

    Convention: ``CD(a, b) = 1/N sum_i min_j |a_i - b_j|^2 + 1/M sum_j min_i |a_i - b_j|^2``,
    the mean of the squared nearest-neighbour distances from ``a`` to ``b``
    plus the same from ``b`` to ``a`` (not halved). Shapes normalised to a
    unit bbox diagonal give values of order 1e-4..1e-3 (the paper reports
    ``CD x 10^3``). Distances are exact differences (no ``|a|^2 + |b|^2 - 2ab``
    cancellation); the distance matrix is built in row chunks, so large sets fit in memory.

    Parameters
    ----------
    a : (B, N, 3) float tensor
    b : (B, M, 3) float tensor
        N and M may differ.
    reduction : {"mean", "none"}
        ``"mean"``: the mean over the batch; ``"none"``: (B,) values.

    Returns
    -------
    () or (B,) float tensor

    Examples
    --------
    >>> a = torch.zeros(1, 1, 3); b = torch.tensor([[[0.0, 0, 0], [0.0, 0, 2.0]]])
    >>> chamfer(a, b)        # a->b: 0; b->a: (0 + 4) / 2
    tensor(2.)
    """
    reduction = _reduction(reduction)
    a = _points(a, "a")
    b = _points(b, "b", a.device).to(a.dtype)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"a and b must have the same batch size, got {a.shape[0]} and {b.shape[0]}")
    B, N, M = a.shape[0], a.shape[1], b.shape[1]
    rows = max(1, _CHUNK // max(1, B * M))
    a_to_b, b_to_a = [], None
    for start in range(0, N, rows):
        d = torch.cdist(a[:, start:start + rows], b, compute_mode="donot_use_mm_for_euclid_dist") ** 2
        a_to_b.append(d.min(dim=2).values)
        col = d.min(dim=1).values
        b_to_a = col if b_to_a is None else torch.minimum(b_to_a, col)
    per_item = torch.cat(a_to_b, dim=1).mean(dim=1) + b_to_a.mean(dim=1)
    return per_item.mean() if reduction == "mean" else per_item
