"""PointNet++ encoders in pure PyTorch: sampling, grouping, set abstraction.

A PointNet++ encoder (Qi et al. 2017) turns a point cloud into one feature
vector by repeating a *set abstraction* (SA) step: pick well-spread centres
with farthest point sampling, gather up to ``k`` neighbours of each centre
within a ball of radius ``r``, run a small shared MLP on every neighbour
(its coordinates relative to the centre plus its features) and max-pool over
the neighbours. A final *global* SA pools the whole remaining set into one
vector.

COALESCE uses three such encoders (paper supplement, "Details of network
architecture"), written ``SA(M, r, N, [l_1, ..., l_d])``:

- A (part alignment):        SA(256, 0.2, 128, [64, 64, 128]) -> SA(128, 0.4, 128, [128, 128, 128]) -> SA(1, inf, inf, [128, 128, 128])
- B (joint synthesis, whole part): radii 0.1 / 0.2, widths as A
- C (joint synthesis, local): SA(256, 0.05, 128, [32, 32, 64]) -> SA(128, 0.1, 128, [64, 64, 128]) -> SA(1, inf, inf, [128, 128, 128])

``ENCODER_SPECS["paper"]`` holds these exactly; ``ENCODER_SPECS["lite"]``
keeps the radii and the 128-number output but uses fewer centres, fewer
neighbours and narrower MLPs so that training fits a 2-core CPU (see
``benchmarks/bench_pointnet2.py`` for the timings). Inputs are xyz plus
normals, no batch norm (as in the authors' code).

Example
-------
>>> import torch
>>> from coalesce_lite.nn.pointnet2 import make_encoder
>>> enc = make_encoder("B", "lite", seed=0)
>>> xyz = torch.rand(2, 2048, 3) - 0.5
>>> normals = torch.nn.functional.normalize(torch.randn(2, 2048, 3), dim=-1)
>>> enc(xyz, normals).shape
torch.Size([2, 128])
"""
from __future__ import annotations

import contextvars
import hashlib
import math
from contextlib import contextmanager
from typing import NamedTuple, Sequence

import torch
from torch import nn

from .._checks import check_positive_int, check_seed

__all__ = [
    "SASpec", "ENCODER_SPECS", "farthest_point_sample", "ball_query", "group_points",
    "SetAbstraction", "PointNet2Encoder", "make_encoder", "reuse_farthest_points",
    "IndexCache", "cache_indices",
]


class SASpec(NamedTuple):
    """Parameters of one set abstraction layer, the paper's ``SA(M, r, N, [l_1..l_d])``.

    ``n_centers=None`` (with ``radius=inf``, ``k=None``) is the global layer SA(1, inf, inf, ...).
    """

    n_centers: int | None
    radius: float
    k: int | None
    widths: tuple[int, ...]


def _global(widths) -> SASpec:
    return SASpec(None, math.inf, None, tuple(widths))


ENCODER_SPECS: dict[str, dict[str, tuple[SASpec, ...]]] = {
    "paper": {
        "A": (SASpec(256, 0.2, 128, (64, 64, 128)),
              SASpec(128, 0.4, 128, (128, 128, 128)),
              _global((128, 128, 128))),
        "B": (SASpec(256, 0.1, 128, (64, 64, 128)),
              SASpec(128, 0.2, 128, (128, 128, 128)),
              _global((128, 128, 128))),
        "C": (SASpec(256, 0.05, 128, (32, 32, 64)),
              SASpec(128, 0.1, 128, (64, 64, 128)),
              _global((128, 128, 128))),
    },
    # Same radii and output width as the paper; 128/32 centres, 32 neighbours, narrower MLPs.
    "lite": {
        "A": (SASpec(128, 0.2, 32, (32, 32, 64)),
              SASpec(32, 0.4, 32, (64, 64, 128)),
              _global((128, 128))),
        "B": (SASpec(128, 0.1, 32, (32, 32, 64)),
              SASpec(32, 0.2, 32, (64, 64, 128)),
              _global((128, 128))),
        "C": (SASpec(128, 0.05, 32, (16, 16, 32)),
              SASpec(32, 0.1, 32, (32, 32, 64)),
              _global((128, 128))),
    },
}


#: True while an encoder runs its layers on inputs it has checked already: the layers then skip
#: the finiteness test, a device synchronisation per call on a GPU (shapes are still checked).
_CHECKED = contextvars.ContextVar("pointnet2_inputs_checked", default=False)


def _check_xyz(xyz, name: str = "xyz") -> torch.Tensor:
    if not isinstance(xyz, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor of shape (B, N, 3), got {type(xyz).__name__}")
    if xyz.ndim != 3 or xyz.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (B, N, 3), got {tuple(xyz.shape)}")
    if not xyz.is_floating_point():
        raise ValueError(f"{name} must be a floating point tensor, got dtype {xyz.dtype}")
    if xyz.shape[0] == 0 or xyz.shape[1] == 0:
        raise ValueError(f"{name} is empty: shape {tuple(xyz.shape)}")
    if not _CHECKED.get() and not torch.isfinite(xyz).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return xyz


def farthest_point_sample(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """Indices of ``m`` well-spread points, chosen greedily farthest-first.

    The first pick is always point 0 of every cloud; each next pick is the point
    farthest (Euclidean) from all picks so far, ties going to the lowest index.
    A point already picked is never picked again, so with duplicate points the
    result still has ``m`` distinct indices. Deterministic, no gradient.

    Parameters
    ----------
    xyz : (B, N, 3) float tensor
    m : int, 1 <= m <= N

    Returns
    -------
    (B, m) int64 tensor on ``xyz.device``; row ``b`` indexes ``xyz[b]``, starts with 0,
    and has no repeats.

    Example
    -------
    >>> xyz = torch.tensor([[[0., 0, 0], [0.1, 0, 0], [1, 0, 0]]])
    >>> farthest_point_sample(xyz, 2).tolist()
    [[0, 2]]
    """
    _check_xyz(xyz)
    b, n, _ = xyz.shape
    m = check_positive_int(m, "m")
    if m > n:
        raise ValueError(f"cannot sample {m} centres from {n} points: need n_points >= m")
    with torch.no_grad():
        # One row per coordinate and preallocated buffers: about 2x faster than
        # ((xyz - p) ** 2).sum(-1), with the same arithmetic ((dx^2 + dy^2) + dz^2).
        cols = xyz.detach().transpose(1, 2).contiguous()                   # (B, 3, N)
        idx = torch.empty(b, m, dtype=torch.long, device=xyz.device)
        nearest = torch.full((b, n), math.inf, dtype=xyz.dtype, device=xyz.device)
        d2, tmp = torch.empty_like(nearest), torch.empty_like(nearest)
        pick = torch.zeros(b, 1, dtype=torch.long, device=xyz.device)
        for i in range(m):
            idx[:, i:i + 1] = pick
            p = torch.gather(cols, 2, pick[:, None].expand(b, 3, 1))        # (B, 3, 1)
            torch.sub(cols[:, 0], p[:, 0], out=d2).square_()
            d2.add_(torch.sub(cols[:, 1], p[:, 1], out=tmp).square_())
            d2.add_(torch.sub(cols[:, 2], p[:, 2], out=tmp).square_())
            torch.minimum(nearest, d2, out=nearest)
            nearest.scatter_(1, pick, -1.0)          # never again, even among duplicate points
            pick = nearest.argmax(-1, keepdim=True)
    return idx


def ball_query(xyz: torch.Tensor, centers: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """Up to ``k`` neighbours of every centre within ``radius``, lowest indices first.

    Point ``j`` is a neighbour of centre ``c`` when ``||xyz[j] - c|| <= radius``.
    Of all neighbours the ``k`` with the lowest indices are kept, in increasing
    index order (as in the reference CUDA kernel, which scans the points in order).
    Which subset that is depends on the order of the cloud: for randomly ordered
    points a random one, but the course's part clouds (``erode_points``) are
    sorted by distance to the joint, so there the kept neighbours are the ones
    of the ball nearest to the joint (and FPS starts at the point nearest to it).
    Training and inference see the same order, so the networks are consistent;
    shuffle a cloud first to get PointNet++'s random subsets. Rows with fewer than ``k`` neighbours are padded by repeating the first
    (lowest-index) neighbour. A centre taken from ``xyz`` always has itself as a
    neighbour; a centre with no point in its ball gets its nearest point instead.

    Parameters
    ----------
    xyz : (B, N, 3) float tensor
    centers : (B, M, 3) float tensor (same batch size and device)
    radius : float > 0 (``math.inf``: every point)
    k : int >= 1 (may exceed N: then rows are padded)

    Returns
    -------
    (B, M, k) int64 tensor of indices into ``xyz[b]``, on ``xyz.device``.

    Example
    -------
    >>> xyz = torch.tensor([[[0., 0, 0], [0.1, 0, 0], [1, 0, 0]]])
    >>> ball_query(xyz, xyz[:, :1], 0.5, 3).tolist()
    [[[0, 1, 0]]]
    """
    _check_xyz(xyz)
    _check_xyz(centers, "centers")
    if centers.shape[0] != xyz.shape[0]:
        raise ValueError(f"centers has batch size {centers.shape[0]}, xyz has {xyz.shape[0]}")
    if centers.device != xyz.device:
        raise ValueError(f"centers is on {centers.device}, xyz on {xyz.device}")
    try:
        r = float(radius)
    except (TypeError, ValueError):
        raise ValueError(f"radius must be a number, got {radius!r}") from None
    if math.isnan(r) or r <= 0:
        raise ValueError(f"radius must be > 0, got {radius!r}")
    k = check_positive_int(k, "k")
    n = xyz.shape[1]
    with torch.no_grad():
        # Exact differences (not the |a|^2 + |b|^2 - 2ab expansion, which blurs the ball's edge).
        dist = torch.cdist(centers, xyz.to(centers.dtype), compute_mode="donot_use_mm_for_euclid_dist")
        inside = dist <= r
        # Index where inside, n elsewhere; the k smallest are the k lowest inside indices.
        # (float topk measured faster than int64 topk or a full sort here.)
        dtype = dist.dtype if n < 2 ** 24 else torch.float64      # indices exact as floats
        order = torch.arange(n, device=xyz.device, dtype=dtype)
        dist = dist.to(dtype)
        cand = torch.where(inside, order, torch.full_like(order, n))
        found = cand.topk(min(k, n), dim=-1, largest=False, sorted=True).values.long()
        first = found[..., :1]
        if (first == n).any():                       # an empty ball: use the nearest point
            first = torch.where(first < n, first, dist.argmin(-1, keepdim=True))
        idx = torch.where(found < n, found, first)
        if k > n:
            idx = torch.cat([idx, first.expand(*first.shape[:-1], k - n)], dim=-1)
    return idx


def group_points(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Gather rows of ``points`` per batch: ``out[b, m, j] = points[b, idx[b, m, j]]``.

    Parameters
    ----------
    points : (B, N, C) tensor (differentiable)
    idx : (B, ...) int64 tensor of indices in [0, N)

    Returns
    -------
    (B, ..., C) tensor; gradients flow back into ``points``.

    Example
    -------
    >>> group_points(torch.arange(6.).reshape(1, 3, 2), torch.tensor([[[2, 0]]])).tolist()
    [[[[4.0, 5.0], [0.0, 1.0]]]]
    """
    if points.ndim != 3 or idx.ndim < 2 or idx.shape[0] != points.shape[0]:
        raise ValueError(f"group_points needs points (B, N, C) and idx (B, ...), "
                         f"got {tuple(points.shape)} and {tuple(idx.shape)}")
    if idx.dtype != torch.long:
        raise ValueError(f"idx must be int64, got {idx.dtype}")
    b, n, c = points.shape
    offset = torch.arange(b, device=points.device).view(b, *([1] * (idx.ndim - 1))) * n
    return points.reshape(b * n, c)[(idx + offset).reshape(-1)].reshape(*idx.shape, c)


def _mlp(widths: Sequence[int], in_dim: int, device=None) -> nn.Sequential:
    """Linear + ReLU per width, He-initialised with zero biases.

    PyTorch's default Linear initialisation shrinks the activations layer by
    layer, so that freshly built encoders gave nearly the same feature for every
    part and the alignment network stalled at the mean placement (measured: the
    train loss on 8 fixed chairs stopped at 18e-4 with the default, reached
    0.5e-4 with He initialisation).
    """
    layers: list[nn.Module] = []
    for w in widths:
        linear = nn.Linear(in_dim, w, device=device)
        nn.init.kaiming_normal_(linear.weight, nonlinearity="relu")
        nn.init.zeros_(linear.bias)
        layers += [linear, nn.ReLU()]
        in_dim = w
    return nn.Sequential(*layers)


# The index memo active inside ``reuse_farthest_points()`` / ``cache_indices()``: None (compute
# everything), a _FirstPicks or an IndexCache. SetAbstraction.forward asks it for its indices.
_MEMO = None


def _local_indices(layer, xyz: torch.Tensor):
    """FPS picks (B, M) and ball-query neighbourhoods (B, M, k) of ``layer`` on ``xyz``, no memo."""
    with torch.no_grad():
        xyz = xyz.detach()
        centers = farthest_point_sample(xyz, layer.n_centers)
        return centers, ball_query(xyz, group_points(xyz, centers), layer.radius, layer.k)


class _FirstPicks:
    """The memo of :func:`reuse_farthest_points`: a layer's first FPS picks per input shape."""

    def __init__(self):
        self.picks = {}

    def indices(self, layer, xyz: torch.Tensor):
        key = (id(layer), tuple(xyz.shape), str(xyz.device))
        if key not in self.picks:
            self.picks[key] = farthest_point_sample(xyz, layer.n_centers)
        return self.picks[key], None            # the neighbourhoods are recomputed


@contextmanager
def reuse_farthest_points():
    """Inside this block every :class:`SetAbstraction` layer keeps its first FPS picks.

    Farthest point sampling only compares distances, so it picks the same points
    of a cloud after a uniform scale and a translation of that cloud (in exact
    arithmetic; in float32 a near-tie could in principle flip). Test-time
    optimisation moves each part by exactly such a transform and encodes the
    parts again at every step, so it computes the picks once: inside the block a
    layer reuses the picks it made for the first input of the same shape (keyed by
    the layer and the input's shape). About a third of an encoder pass is FPS.
    The ball-query neighbourhoods are recomputed (the radius does not scale).

    Only use it where every call of a layer sees the same clouds up to a scale and
    a translation of each cloud (one batch row each): anything else gets wrong picks.
    For clouds that repeat exactly (training epochs) use :func:`cache_indices`,
    which is keyed by the clouds' contents and never reuses a wrong pick.

    Example
    -------
    >>> enc = PointNet2Encoder(ENCODER_SPECS["lite"]["C"])
    >>> xyz, nrm = torch.rand(1, 512, 3), torch.rand(1, 512, 3)
    >>> with reuse_farthest_points():
    ...     a = enc(xyz, nrm)
    ...     b = enc(2.0 * xyz + 1.0, nrm)      # the picks of the first call are reused
    >>> bool(torch.allclose(b, enc(2.0 * xyz + 1.0, nrm)))
    True
    """
    global _MEMO
    previous, _MEMO = _MEMO, _FirstPicks()
    try:
        yield
    finally:
        _MEMO = previous


class IndexCache:
    """Exact memo of the FPS picks and ball-query neighbourhoods of set abstraction layers.

    Both are pure functions of a layer's sampling parameters ``(n_centers,
    radius, k)`` and of the cloud ``xyz[b]`` (FPS starts at point 0 and
    breaks ties by index; no randomness), computed row by row: batching never
    changes a row's result. So an entry is keyed by those parameters, the
    cloud's dtype, point count and device type, and the SHA-256 digest of the
    cloud's bytes. A cloud seen before (the same part of the same shape in
    another epoch, in whatever batch) gets exactly the indices it would get
    computed afresh; any other cloud - another shape, the same shape shifted by
    one ulp - is a miss and is computed. Nothing has to be invalidated.

    Entries live on the CPU, as int16 when the cloud has at most 32767 points
    (int32 otherwise): ``M * (1 + k)`` numbers per cloud and layer. Hashing a
    cloud copies it to the CPU first (a device sync on CUDA).

    Parameters
    ----------
    max_bytes : int, optional
        Stop storing new entries once the stored indices reach this many bytes
        (lookups still hit, misses are then computed every time); ``None``: no
        limit.

    Attributes
    ----------
    hits, misses : int
        Clouds (batch rows) served from the cache and computed.
    nbytes : int
        Bytes of stored indices (not counting the Python objects of an entry:
        its key and tensor, under 1 kB).

    Example
    -------
    >>> enc = PointNet2Encoder(ENCODER_SPECS["lite"]["C"])
    >>> xyz, nrm = torch.rand(2, 512, 3), torch.rand(2, 512, 3)
    >>> cache = IndexCache()
    >>> with cache_indices(cache):
    ...     a = enc(xyz, nrm)
    ...     b = enc(xyz.flip(0), nrm.flip(0))        # both rows served from the cache
    >>> torch.equal(a, b.flip(0)), torch.equal(a, enc(xyz, nrm)), (cache.hits, cache.misses)
    (True, True, (4, 4))
    """

    def __init__(self, max_bytes: int | None = None):
        if max_bytes is not None:
            max_bytes = check_positive_int(max_bytes, "max_bytes (None: no limit)", minimum=0)
        self.max_bytes = max_bytes
        self._entries: dict = {}
        self.hits = self.misses = self.nbytes = 0

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        """Drop every entry and reset the counters."""
        self._entries.clear()
        self.hits = self.misses = self.nbytes = 0

    def indices(self, layer, xyz: torch.Tensor):
        """``(centers, idx)`` of local ``layer`` on ``xyz`` (B, N, 3): (B, M) and (B, M, k) int64."""
        b, n, _ = xyz.shape
        m, k = layer.n_centers, layer.k
        rows = xyz.detach().to("cpu").contiguous().view(torch.uint8).numpy()   # any dtype
        head = (m, layer.radius, k, str(xyz.dtype), n, xyz.device.type)
        keys = [head + (hashlib.sha256(rows[i].data).digest(),) for i in range(b)]
        found = [self._entries.get(key) for key in keys]
        missing = [i for i, e in enumerate(found) if e is None]
        self.hits += b - len(missing)
        self.misses += len(missing)
        if missing:
            sub = xyz if len(missing) == b else xyz[torch.tensor(missing, device=xyz.device)]
            centers, idx = _local_indices(layer, sub)
            packed = torch.cat([centers[:, :, None], idx], dim=2).cpu()     # (b', M, 1 + k)
            packed = packed.to(torch.int16 if n <= 32767 else torch.int32)
            for j, i in enumerate(missing):
                found[i] = packed[j].clone()
                if self.max_bytes is None or self.nbytes + found[i].nbytes <= self.max_bytes:
                    if keys[i] not in self._entries:          # a cloud twice in one batch
                        self._entries[keys[i]] = found[i]
                        self.nbytes += found[i].nbytes
            if len(missing) == b:
                return centers, idx
        packed = torch.stack(found).to(device=xyz.device, dtype=torch.long)
        return packed[:, :, 0], packed[:, :, 1:]


@contextmanager
def cache_indices(cache: IndexCache | None = None):
    """Inside this block every :class:`SetAbstraction` layer takes its indices from ``cache``.

    The FPS picks and ball-query neighbourhoods of a cloud the cache has seen are
    looked up instead of computed; the results are exactly those of the
    uncached computation (see :class:`IndexCache`), so only the time changes.
    Worth it where the same clouds come again and again: training epochs.

    Parameters
    ----------
    cache : IndexCache, optional
        A cache to fill and use (keep it to reuse it in another block);
        default: a new one.

    Yields
    ------
    IndexCache
        The cache in use.

    Example
    -------
    >>> enc = PointNet2Encoder(ENCODER_SPECS["lite"]["C"])
    >>> xyz, nrm = torch.rand(1, 512, 3), torch.rand(1, 512, 3)
    >>> with cache_indices() as cache:
    ...     for epoch in range(3):
    ...         out = enc(xyz, nrm)
    >>> cache.misses, cache.hits, len(cache)      # two local layers, first pass computed
    (2, 4, 2)
    """
    if cache is None:
        cache = IndexCache()
    if not isinstance(cache, IndexCache):
        raise ValueError(f"cache must be an IndexCache or None, got {type(cache).__name__}")
    global _MEMO
    previous, _MEMO = _MEMO, cache
    try:
        yield cache
    finally:
        _MEMO = previous


class SetAbstraction(nn.Module):
    """One PointNet++ set abstraction layer, ``SA(n_centers, radius, k, widths)``.

    Centres by :func:`farthest_point_sample`, neighbourhoods by :func:`ball_query`
    (inside :func:`cache_indices` looked up in an :class:`IndexCache`, inside
    :func:`reuse_farthest_points` the centres of the layer's first call);
    each neighbour contributes ``[xyz - centre, features]`` (3 + in_features numbers)
    to a shared MLP (``nn.Linear`` + ReLU per width), max-pooled over the neighbours.
    ``n_centers=None`` is the global layer SA(1, inf, inf, ...): one "centre" at the
    origin (where the normalised parts have their centroid), all points pooled, and
    the absolute coordinates fed to the MLP.

    Parameters
    ----------
    n_centers : int or None
    radius : float (ignored for the global layer)
    k : int or None (ignored for the global layer)
    widths : list of int, the MLP's layer widths; the output has ``widths[-1]`` features
    in_features : int, number C of per-point features coming in (0: none)
    device : torch device for the weights

    Forward
    -------
    xyz : (B, N, 3) float; features : (B, N, C) float or None (when ``in_features == 0``)
    -> new_xyz (B, M, 3), new_features (B, M, widths[-1]) with M = n_centers (1 if global).

    Example
    -------
    >>> sa = SetAbstraction(16, 0.3, 8, [32, 64], in_features=3)
    >>> xyz, f = torch.rand(2, 100, 3), torch.rand(2, 100, 3)
    >>> [t.shape for t in sa(xyz, f)]
    [torch.Size([2, 16, 3]), torch.Size([2, 16, 64])]
    """

    def __init__(self, n_centers: int | None, radius: float, k: int | None, widths: Sequence[int],
                 in_features: int, *, device=None):
        super().__init__()
        widths = [int(w) for w in widths]
        if not widths or min(widths) < 1:
            raise ValueError(f"widths must be a non-empty list of positive ints, got {widths!r}")
        in_features = check_positive_int(in_features, "in_features", minimum=0)
        if n_centers is not None:
            n_centers = check_positive_int(n_centers, "n_centers (None: the global layer)")
            k = check_positive_int(k, "k")
            if not isinstance(radius, (int, float)) or isinstance(radius, bool) or not radius > 0:
                raise ValueError(f"radius must be > 0, got {radius!r}")
        self.n_centers, self.radius, self.k = n_centers, float(radius), k
        self.widths, self.in_features = widths, in_features
        self.mlp = _mlp(widths, 3 + in_features, device=device)

    @property
    def out_features(self) -> int:
        return self.widths[-1]

    def extra_repr(self) -> str:
        return f"n_centers={self.n_centers}, radius={self.radius}, k={self.k}, in_features={self.in_features}"

    def forward(self, xyz: torch.Tensor, features: torch.Tensor | None = None):
        _check_xyz(xyz)
        b, n, _ = xyz.shape
        if self.in_features:
            if features is None or features.shape != (b, n, self.in_features):
                got = None if features is None else tuple(features.shape)
                raise ValueError(f"features must have shape {(b, n, self.in_features)}, got {got}")
        elif features is not None and features.shape[-1] != 0:
            raise ValueError(f"this layer takes no features (in_features=0), got shape {tuple(features.shape)}")
        if self.n_centers is None:
            new_xyz = xyz.new_zeros(b, 1, 3)
            local = xyz[:, None]                                     # (B, 1, N, 3)
            grouped = None if not self.in_features else features[:, None]
        else:
            if self.n_centers > n:
                raise ValueError(f"set abstraction needs at least n_centers={self.n_centers} points, got {n}")
            if _MEMO is None:
                centers, idx = farthest_point_sample(xyz, self.n_centers), None
            else:
                centers, idx = _MEMO.indices(self, xyz)                # (B, M), (B, M, k) or None
            new_xyz = group_points(xyz, centers)                       # (B, M, 3)
            if idx is None:
                idx = ball_query(xyz, new_xyz, self.radius, self.k)    # (B, M, k)
            local = group_points(xyz, idx) - new_xyz[:, :, None]       # (B, M, k, 3)
            grouped = None if not self.in_features else group_points(features, idx)
        x = local if grouped is None else torch.cat([local, grouped], dim=-1)
        return new_xyz, self.mlp(x).amax(dim=2)


class PointNet2Encoder(nn.Module):
    """A stack of set abstraction layers ending in a global one: point cloud -> feature vector.

    Parameters
    ----------
    specs : sequence of :class:`SASpec` (or 4-tuples ``(n_centers, radius, k, widths)``);
        the last must be global (``n_centers=None``), centre counts must not grow.
    in_features : int, per-point input features (3: the normals)
    device : torch device for the weights

    Attributes
    ----------
    out_dim : int, length of the output feature (``specs[-1].widths[-1]``)
    min_points : int, the fewest points per cloud the encoder accepts (first layer's n_centers)

    Forward
    -------
    xyz : (B, N, 3) float, normals : (B, N, 3) float (``None`` when ``in_features == 0``)
    -> (B, out_dim) float.

    Example
    -------
    >>> enc = PointNet2Encoder(ENCODER_SPECS["lite"]["C"])
    >>> enc(torch.rand(3, 512, 3), torch.rand(3, 512, 3)).shape
    torch.Size([3, 128])
    """

    def __init__(self, specs: Sequence, in_features: int = 3, *, device=None):
        super().__init__()
        specs = [SASpec(*s) for s in specs]
        if not specs or specs[-1].n_centers is not None:
            raise ValueError("specs must end with a global layer (n_centers=None)")
        centres = [s.n_centers for s in specs[:-1]]
        if any(c is None for c in centres):
            raise ValueError("only the last layer of specs may be global (n_centers=None)")
        if any(b > a for a, b in zip(centres, centres[1:])):
            raise ValueError(f"n_centers must not grow from layer to layer, got {centres}")
        self.specs = tuple(specs)
        self.in_features = in_features
        layers, c = [], in_features
        for s in specs:
            layers.append(SetAbstraction(s.n_centers, s.radius, s.k, s.widths, c, device=device))
            c = s.widths[-1]
        self.layers = nn.ModuleList(layers)
        self.out_dim = c
        self.min_points = centres[0] if centres else 1

    def forward(self, xyz: torch.Tensor, normals: torch.Tensor | None) -> torch.Tensor:
        return self.forward_levels(xyz, normals)[0]

    def forward_levels(self, xyz: torch.Tensor, normals: torch.Tensor | None):
        """The encoding (:meth:`forward`) and every set abstraction level's output.

        :meth:`forward` returns the first of the two; the levels serve callers that
        reuse the per-centre features of the inner levels (the local decoder of
        :class:`~coalesce_lite.nn.joint.JointSynthesisNet`).

        Returns
        -------
        out : (B, out_dim) float tensor, what :meth:`forward` returns
        levels : list of ``(centres (B, M_l, 3), features (B, M_l, C_l))``, one per
            non-global layer, in layer order

        Example
        -------
        >>> enc = PointNet2Encoder(ENCODER_SPECS["lite"]["C"])
        >>> x, n = torch.rand(2, 512, 3), torch.rand(2, 512, 3)
        >>> out, levels = enc.forward_levels(x, n)
        >>> torch.equal(out, enc(x, n)), [tuple(f.shape) for _, f in levels]
        (True, [(2, 128, 32), (2, 32, 64)])
        """
        _check_xyz(xyz)
        if self.in_features:
            if not isinstance(normals, torch.Tensor) or normals.shape != xyz.shape[:2] + (self.in_features,):
                got = type(normals).__name__ if not isinstance(normals, torch.Tensor) else tuple(normals.shape)
                raise ValueError(f"normals must have shape {tuple(xyz.shape[:2]) + (self.in_features,)}, got {got}")
            if not torch.isfinite(normals).all():
                raise ValueError("normals contains NaN or infinite values")
        if xyz.shape[1] < self.min_points:
            raise ValueError(f"the encoder needs at least {self.min_points} points per cloud "
                             f"(n_centers of its first layer), got {xyz.shape[1]}")
        features = normals.to(xyz.dtype) if self.in_features else None
        levels = []
        token = _CHECKED.set(True)           # checked above: the layers need not test again
        try:
            for layer in self.layers:
                xyz, features = layer(xyz, features)
                if layer.n_centers is not None:
                    levels.append((xyz, features))
        finally:
            _CHECKED.reset(token)
        return features[:, 0], levels


def make_encoder(kind: str, config: str = "lite", *, in_features: int = 3, device=None,
                 seed: int | None = None) -> PointNet2Encoder:
    """The PointNet++ encoder ``kind`` ("A", "B" or "C") with sizes ``config`` ("paper" or "lite").

    ``seed`` (optional) initialises the weights from ``torch.manual_seed(seed)`` without
    touching the global random state; otherwise the global torch generator is used.

    Example
    -------
    >>> make_encoder("A", "paper").out_dim
    128
    """
    if config not in ENCODER_SPECS:
        raise ValueError(f"unknown encoder config {config!r}; choose one of {sorted(ENCODER_SPECS)}")
    if kind not in ENCODER_SPECS[config]:
        raise ValueError(f"unknown encoder kind {kind!r}; choose one of {sorted(ENCODER_SPECS[config])}")
    specs = ENCODER_SPECS[config][kind]
    if seed is None:
        return PointNet2Encoder(specs, in_features, device=device)
    seed = check_seed(seed)
    with torch.random.fork_rng(devices=[]):     # weights drawn on the CPU, then moved
        torch.manual_seed(seed)
        encoder = PointNet2Encoder(specs, in_features)
    return encoder.to(device) if device is not None else encoder
