"""The joint synthesis network of COALESCE (paper 3.2): part encoders + IM-NET decoder.

Every part label has its own two-branch encoder: PointNet++ B on all N = 2048
points of the part (its overall shape) and PointNet++ C on the first
``n_local = 512`` of them (the points nearest the joint, as the data stores
them). The two 128-number features, ``[B, C]``, form the part's 256-number
code; the codes of all parts, in the category's fixed part order, form the
shape code ``z`` (a missing part contributes zeros). An IM-NET decoder maps
``(z, p)`` to the occupancy of the query point ``p``:

    h_1 = lrelu(W_1 [p, z]),   h_k = lrelu(W_k [h_{k-1}, p, z]) (k >= 2),   f = clamp(w_out h_K)

with leaky ReLU slope 0.02 and the point and code re-concatenated before
every hidden layer. Because ``z`` is the same for every query of a shape,
``W_k [h, p, z] = W_k^h h + W_k^p p + (W_k^z z + b_k)``: :meth:`IMNetDecoder.decode`
computes the bracket once per shape and only the small per-point products
per query (:meth:`IMNetDecoder.decode_plain` is the naive concatenation, for
checking; the two agree to float rounding).

The output is IM-NET's leaky clamp (:func:`leaky_clamp`): the identity on
[0, 1] with slope 0.01 outside, so occupancies lie in [0, 1] up to that small
leak (apply ``clamp(0, 1)`` where a probability is needed; the mesh is the
0.5 level set either way). Chosen over a sigmoid because a saturated sigmoid
stops the gradient of L_mse. Measured with the same initialisation (300 Adam
steps, lr 1e-3, decoder only): on two synthetic shapes 5 % inside, the sigmoid
stalled at 0.049 (predicting about 0 everywhere), the clamp reached 0.0028; on
the joint-focused samples of two mugs, 0.111 against 0.066.

Sizes (``CONFIGS``): ``"paper"`` has the paper's encoders and decoder widths
1024-512-256-128-1; ``"lite"`` has the narrower lite encoders and a
256-256-128-1 decoder (split decoding about 6x faster than the paper's, see
``benchmarks/bench_decoder.py``).

The local decoder (``JointSynthesisNet(..., decoder="local")``, beyond the
paper, an option; :class:`LocalDecoder`): one global code per shape must
describe every joint, and the IM-NET network often leaves a leg or a back
unconnected. Convolutional occupancy networks and POCO condition each
query on features of the input points near it; here the point set is the
first set abstraction level of every part's local encoder C (lite: 128
centres per part, each with the 32 features PointNet++ C computes from its
radius-0.05 neighbourhood; they cost nothing extra). For a query ``q`` the
``k = 8`` nearest centres *of every present part* (so a query between two
parts always sees both) give messages
``m_j = relu(W_2 relu(W_f [f_j, onehot(part_j)] + W_r [c_j - q, |c_j - q|]) + b_2)``,
pooled by attention (softmax of ``w_a . m_j - (|c_j - q| / 0.1)^2`` over the neighbours) into a
local feature ``l(q)`` (lite: 32 numbers), and the IM-NET layers see
``[h, q, l(q), z]``. The centres and their features travel inside ``z``
(:meth:`JointSynthesisNet.unpack_code`), so ``decode(z, queries)`` keeps its
signature and ``z`` stays one tensor. The default ``decoder="imnet"`` is the
paper's network, unchanged.

>>> import torch
>>> from coalesce_lite.nn.joint import JointSynthesisNet
>>> net = JointSynthesisNet(("body", "handle"), "lite", seed=0)
>>> points = torch.rand(1, 2, 2048, 3) - 0.5; normals = torch.nn.functional.normalize(points, dim=-1)
>>> present = torch.tensor([[True, True]])
>>> z = net.encode(points, normals, present)
>>> z.shape, net.decode(z, torch.rand(1, 100, 3) - 0.5).shape   # 2 x 256 code + joint centre
(torch.Size([1, 515]), torch.Size([1, 100]))
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .._checks import check_positive_int, check_seed
from ..settings import CONFIGS as SETTINGS_CONFIGS, DECODERS, PART_NAMES
from .pointnet2 import make_encoder

__all__ = ["CONFIGS", "FRAMES", "DECODERS", "LOCAL_DECODER", "JointSynthesisNet", "IMNetDecoder",
           "LocalDecoder", "ShapeCode", "PointDecoder", "leaky_clamp", "resolve_part_names",
           "check_part_batch", "seeded"]

LEAKY = 0.02   # IM-NET's leaky ReLU slope

#: The sizes by configuration name (:class:`coalesce_lite.settings.ModelConfig`): ``decoder`` the
#: hidden widths of the IM-NET decoder, ``point_decoder`` those of the FC decoder of stage i.
CONFIGS = SETTINGS_CONFIGS

#: Coordinate frames of the decoder (``JointSynthesisNet(frame=...)``).
FRAMES = ("joint", "object")

# DECODERS (the paper's IM-NET decoder, or LocalDecoder: IM-NET that also sees features of the part
# points near each query) comes from coalesce_lite.settings, which the checkpoints also read.

#: Sizes of the local decoder per config (``ModelConfig.local_k``, ``local_width``,
#: ``local_radius``): ``k`` nearest centres per present part, ``width`` of the messages and of
#: the local feature, ``radius`` of the attention's distance prior (:class:`LocalDecoder`). Its
#: point set is the first set abstraction level of encoder C (``ENCODER_SPECS[config]["C"][0]``:
#: lite 128 centres x 32 features, paper 256 x 64).
LOCAL_DECODER = {name: {"k": c.local_k, "width": c.local_width, "radius": c.local_radius}
                 for name, c in CONFIGS.items()}


# ----------------------------------------------------------------------------- input checks

def resolve_part_names(part_names, category=None) -> tuple[str, tuple[str, ...]]:
    """``(category, names)`` for a category name or its exact part-name sequence.

    Parameters
    ----------
    part_names : str or sequence of str
        A category of :data:`coalesce_lite.settings.PART_NAMES` (``"chair"``, ``"mug"``), or
        the part names in label order (the order fixes where each part's code sits in ``z``).
    category : str, optional
        The category's name, with a sequence of names: then any names are accepted (a new
        category needs no table). Without it, the names must be those of a known category.

    Examples
    --------
    >>> resolve_part_names(["body", "handle"])
    ('mug', ('body', 'handle'))
    """
    if isinstance(part_names, str):
        if part_names not in PART_NAMES:
            raise ValueError(f"unknown category {part_names!r}; expected one of {list(PART_NAMES)} "
                             "or a sequence of part names")
        if category is not None and category != part_names:
            raise ValueError(f"part_names {part_names!r} and category {category!r} disagree")
        return part_names, tuple(PART_NAMES[part_names])
    try:
        names = tuple(str(n) if isinstance(n, (str, np.str_)) else n for n in part_names)
    except TypeError:
        raise ValueError(f"part_names must be a sequence of part names, got {type(part_names).__name__}") from None
    if not names or not all(isinstance(n, str) and n for n in names) or len(set(names)) != len(names):
        raise ValueError(f"part_names must be distinct non-empty strings, got {list(names)}")
    if category is not None:
        if not isinstance(category, str) or not category:
            raise ValueError(f"category must be a non-empty string, got {category!r}")
        return category, names
    for known_category, known in PART_NAMES.items():
        if names == tuple(known):
            return known_category, names
    raise ValueError(f"unknown part names {list(names)}: expected one of "
                     + ", ".join(f"{list(v)} ({k})" for k, v in PART_NAMES.items())
                     + ", or name the category (category=...)")


def _float_tensor(x, name: str, like: torch.Tensor) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        try:
            x = torch.as_tensor(np.asarray(x, dtype=np.float64))
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a tensor or an array of numbers, got {type(x).__name__}") from None
    if x.is_complex() or x.dtype == torch.bool:
        raise ValueError(f"{name} must hold real numbers, got dtype {x.dtype}")
    x = x.to(device=like.device, dtype=like.dtype)
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} contains NaN or infinite values")
    return x


def check_part_batch(points, normals, present, n_parts: int, min_points: int, like: torch.Tensor):
    """Validate and convert a batch of part point clouds to tensors like ``like``.

    Parameters
    ----------
    points, normals : (B, P, N, 3) array_like
        Part ``i`` of shape ``b`` is ``points[b, i]``; missing parts may hold anything finite.
    present : (B, P) array_like of bool (or 0/1)
    n_parts : int, the expected P
    min_points : int, the fewest points per part the encoders accept
    like : tensor whose device and floating dtype the outputs get (a model parameter)

    Returns
    -------
    points, normals : (B, P, N, 3) float tensors; present : (B, P) bool tensor
    """
    points = _float_tensor(points, "points", like)
    if points.ndim != 4 or points.shape[1] != n_parts or points.shape[3] != 3 or points.shape[0] == 0:
        raise ValueError(f"points must have shape (B, {n_parts}, N, 3): one block per part name, "
                         f"got {tuple(points.shape)}")
    if points.shape[2] < min_points:
        raise ValueError(f"the encoders need at least {min_points} points per part, got {points.shape[2]}")
    normals = _float_tensor(normals, "normals", like)
    if normals.shape != points.shape:
        raise ValueError(f"normals must have the shape of points {tuple(points.shape)}, got {tuple(normals.shape)}")
    if not isinstance(present, torch.Tensor):
        present = torch.as_tensor(np.asarray(present))
    if present.dtype != torch.bool:
        if present.is_floating_point() or present.is_complex() or not bool(((present == 0) | (present == 1)).all()):
            raise ValueError(f"present must be a bool (or 0/1) array, got dtype {present.dtype}")
        present = present == 1
    if tuple(present.shape) != tuple(points.shape[:2]):
        raise ValueError(f"present must have shape {tuple(points.shape[:2])}, got {tuple(present.shape)}")
    return points, normals, present.to(like.device)


def _check_queries(queries, z: torch.Tensor) -> torch.Tensor:
    queries = _float_tensor(queries, "queries", z)
    if queries.ndim != 3 or queries.shape[2] != 3 or queries.shape[0] != z.shape[0] or queries.shape[1] == 0:
        raise ValueError(f"queries must have shape ({z.shape[0]}, Q, 3), Q >= 1, to match z {tuple(z.shape)}, "
                         f"got {tuple(queries.shape)}")
    return queries


def leaky_clamp(x: torch.Tensor) -> torch.Tensor:
    """IM-NET's output: ``x`` on [0, 1], slope 0.01 outside, ``max(min(x, 0.01 x + 0.99), 0.01 x)``."""
    return torch.maximum(torch.minimum(x, 0.01 * x + 0.99), 0.01 * x)


def seeded(seed, build):
    """``build()`` with weights from ``torch.manual_seed(seed)``, global RNG untouched (seed None: global RNG)."""
    if seed is None:
        return build()
    seed = check_seed(seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return build()


# ----------------------------------------------------------------------------- decoders

class IMNetDecoder(nn.Module):
    """IM-NET occupancy decoder ``f(z, p)`` with [p, z] re-concatenated before every hidden layer.

    Layer ``k`` is one ``nn.Linear`` on the concatenation ``[h_{k-1}, p, z]`` (the
    first on ``[p, z]``); its weight's columns are, in that order, ``W^h``, ``W^p``
    and ``W^z``. :meth:`decode` uses the split form (``W^z z + b`` once per shape),
    :meth:`decode_plain` the concatenation; both use the same weights.

    Parameters
    ----------
    code_dim : int
        Length D of the shape code ``z``.
    widths : sequence of int
        Hidden widths (paper: 1024, 512, 256, 128); a width-1 output layer follows.
    device : torch device for the weights

    Examples
    --------
    >>> dec = IMNetDecoder(8, (16, 8))
    >>> z, q = torch.zeros(2, 8), torch.zeros(2, 5, 3)
    >>> torch.allclose(dec.decode(z, q), dec.decode_plain(z, q))
    True
    """

    def __init__(self, code_dim: int, widths=(1024, 512, 256, 128), *, device=None):
        super().__init__()
        widths = tuple(int(w) for w in widths)
        code_dim = check_positive_int(code_dim, "code_dim")
        if not widths or min(widths) < 1:
            raise ValueError(f"widths must be a non-empty sequence of positive ints, got {widths!r}")
        self.code_dim, self.widths = int(code_dim), widths
        layers, previous = [], 0
        for w in widths:
            layers.append(nn.Linear(previous + 3 + self.code_dim, w, device=device))
            previous = w
        self.hidden = nn.ModuleList(layers)
        self.out = nn.Linear(previous, 1, device=device)
        self._init_blocks()

    @torch.no_grad()
    def _init_blocks(self):
        """Initialise every layer block by block, so the untrained decoder sees the query point.

        - ``W^h`` and ``W^z``: PyTorch's bound ``1/sqrt(fan_in)`` with the block's own fan-in
          (as three separate ``nn.Linear``), not the whole concatenation's.
        - ``W^p``: bound ``sqrt(12)``, so that ``W^p p`` has unit variance per unit for
          queries uniform in the [-0.5, 0.5]^3 cube (variance ``3 * bound^2 / 3 * 1 / 12``).
        - Output: a tenth of the default weights and bias 0.5, so that predictions start
          near 0.5, inside the linear part of the clamp.

        Why: with the default bound over the whole concatenation the point columns get
        weights of about ``1/sqrt(D)`` (0.04 for D = 512) against a code term of std ~0.4
        (He-initialised encoders): the decoder was almost linear in ``p``, and Adam, whose
        step moves the code term ~100x more than the point term, collapsed to predicting
        the mean. Overfitting the joint-focused samples of two mugs (300 steps, lr 1e-3)
        reached L_mse 0.18 with the point bound ``1/sqrt(3)`` and 0.066 with ``sqrt(12)``.
        """
        n_h = 0
        for layer in self.hidden:
            for lo, hi, bound in ((0, n_h, 1 / np.sqrt(max(n_h, 1))),
                                  (n_h, n_h + 3, np.sqrt(12.0)),
                                  (n_h + 3, n_h + 3 + self.code_dim, 1 / np.sqrt(self.code_dim))):
                if hi > lo:
                    layer.weight[:, lo:hi].uniform_(-bound, bound)
            n_h = layer.out_features
        self.out.weight.mul_(0.1)
        self.out.bias.fill_(0.5)

    def _check(self, z, queries):
        like = self.out.weight
        z = _float_tensor(z, "z", like)
        if z.ndim != 2 or z.shape[1] != self.code_dim or z.shape[0] == 0:
            raise ValueError(f"z must have shape (B, {self.code_dim}), got {tuple(z.shape)}")
        return z, _check_queries(queries, z)

    def decode(self, z, queries, *, chunk: int = 4096) -> torch.Tensor:
        """Occupancy at ``queries``, with the code term of every layer computed once per shape.

        Parameters
        ----------
        z : (B, D) float tensor
        queries : (B, Q, 3) float tensor
        chunk : int
            Queries decoded at once per shape (bounds the memory: the widest
            activation is ``chunk * widths[0]`` floats without autograd). 2048 to
            4096 was fastest here: the activations stay in the CPU caches.

        Returns
        -------
        (B, Q) float tensor, occupancy in [0, 1] up to the clamp's 0.01 leak
        """
        z, queries = self._check(z, queries)
        chunk = max(1, int(chunk))
        code_terms = [F.linear(z, layer.weight[:, -self.code_dim:], layer.bias) for layer in self.hidden]
        point_w, hidden_w, n_h = [], [], 0                       # W^p and (W^h)^T of every layer
        for layer in self.hidden:
            point_w.append(layer.weight[:, n_h:n_h + 3].t())
            hidden_w.append(layer.weight[:, :n_h].t())
            n_h = layer.out_features
        shapes = []
        for b in range(z.shape[0]):          # 2-D matrix products per shape, chunks of queries
            rows = []
            for start in range(0, queries.shape[1], chunk):
                p = queries[b, start:start + chunk]
                h = None
                for code_term, wp, wh in zip(code_terms, point_w, hidden_w):
                    x = torch.addmm(code_term[b], p, wp)      # W^z z + b + W^p p
                    if h is not None:
                        x = x.addmm_(h, wh)                    # + W^h h, accumulated in place
                    h = F.leaky_relu_(x, LEAKY)
                rows.append(torch.addmm(self.out.bias, h, self.out.weight.t())[:, 0])
            shapes.append(torch.cat(rows))
        return leaky_clamp(torch.stack(shapes))

    def decode_plain(self, z, queries) -> torch.Tensor:
        """The same occupancy computed naively: ``[h, p, z]`` concatenated for every query.

        For the equivalence test and the benchmark; several times slower than :meth:`decode`.
        """
        z, queries = self._check(z, queries)
        zq = z[:, None, :].expand(-1, queries.shape[1], -1)
        h = None
        for layer in self.hidden:
            x = torch.cat([queries, zq] if h is None else [h, queries, zq], dim=-1)
            h = F.leaky_relu(layer(x), LEAKY)
        return leaky_clamp(self.out(h))[..., 0]

    def forward(self, z, queries):
        return self.decode(z, queries)


class LocalDecoder(nn.Module):
    """IM-NET decoder that also sees a local feature of the part points near each query.

    ``f(z, q) = clamp(w_out h_K)`` with ``h_k = lrelu(W_k [h_{k-1}, q, l(q), z])``: the
    :class:`IMNetDecoder` with the local feature ``l(q)`` re-concatenated before every
    hidden layer too. ``l(q)`` comes from a point set of centres ``c_j`` with features
    ``f_j``, grouped by part (:class:`JointSynthesisNet` passes the first set abstraction
    level of every part's encoder C):

    1. per centre, once per shape: ``a_j = W_f [f_j, onehot(part_j)] + b_f``;
    2. per query, the ``k`` nearest centres of *every present part* (KNN without gradient;
       a query between two parts sees both);
    3. messages ``m_j = relu(W_2 relu(a_j + W_r [c_j - q, |c_j - q|]) + b_2)``;
    4. attention pooling with a distance prior:
       ``l(q) = sum_j softmax_j(w_a . m_j + b_a - (|c_j - q| / radius)^2) m_j``. The
       Gaussian prior keeps the feature local: a centre 0.3 away weighs ``exp(-8)`` of
       one at 0.1, and being quadratic it outgrows the scores, which grow at most
       linearly with the distance (with the linear prior ``-d / radius`` first tried, one
       untrained seed of four let a part 0.6 away sway the output 0.37 times as much as
       the part next to the query); inside the eroded gap between two parts (about
       ``2 tau = 0.1`` wide) both sides still count.

    The gradient reaches the centres and features (and so the encoders and, in test-time
    optimisation, the part transforms) through ``c_j - q`` and ``a_j``. Without any present
    part ``l(q) = 0``.

    Parameters
    ----------
    code_dim : int, length D of the global code ``z``
    n_parts : int, P, part labels (blocks of the point set)
    point_features : int, F, features per centre
    widths : sequence of int, hidden widths of the IM-NET layers (a width-1 output follows)
    k : int, default 8, nearest centres per present part
    width : int, default 32, width of the messages and of ``l(q)``
    radius : float, default 0.1, length scale of the attention's distance prior
    device : torch device for the weights

    Examples
    --------
    >>> dec = LocalDecoder(8, 2, 4, (16, 8), k=3, width=6)
    >>> z, q = torch.zeros(1, 8), torch.rand(1, 5, 3)
    >>> centres, feats = torch.rand(1, 2, 10, 3), torch.rand(1, 2, 10, 4)
    >>> mask = torch.tensor([[True, False]])
    >>> out = dec.decode(z, q, centres, feats, mask)
    >>> out.shape, torch.allclose(out, dec.decode_plain(z, q, centres, feats, mask), atol=1e-6)
    (torch.Size([1, 5]), True)
    """

    def __init__(self, code_dim: int, n_parts: int, point_features: int, widths=(256, 256, 128), *,
                 k: int = 8, width: int = 32, radius: float = 0.1, device=None):
        super().__init__()
        widths = tuple(int(w) for w in widths)
        for value, name in ((code_dim, "code_dim"), (n_parts, "n_parts"), (point_features, "point_features"),
                            (k, "k"), (width, "width")):
            check_positive_int(value, name)
        if not widths or min(widths) < 1:
            raise ValueError(f"widths must be a non-empty sequence of positive ints, got {widths!r}")
        self.code_dim, self.widths = int(code_dim), widths
        self.n_parts, self.point_features = int(n_parts), int(point_features)
        self.k, self.local_dim = int(k), int(width)
        if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not radius > 0 \
                or not np.isfinite(radius):
            raise ValueError(f"radius must be a positive number, got {radius!r}")
        self.radius = float(radius)
        H = self.local_dim
        self.point_in = nn.Linear(self.point_features + self.n_parts, H, device=device)   # W_f, b_f
        self.rel_in = nn.Linear(4, H, bias=False, device=device)                          # W_r
        self.message = nn.Linear(H, H, device=device)                                     # W_2, b_2
        self.score = nn.Linear(H, 1, device=device)                                       # w_a, b_a
        layers, previous = [], 0
        for w in widths:
            layers.append(nn.Linear(previous + 3 + H + self.code_dim, w, device=device))
            previous = w
        self.hidden = nn.ModuleList(layers)
        self.out = nn.Linear(previous, 1, device=device)
        self._init_weights()

    @torch.no_grad()
    def _init_weights(self):
        """IM-NET blocks as :meth:`IMNetDecoder._init_blocks` (``W^l`` like ``W^z``: bound
        ``1/sqrt(width)``); the message MLP He-initialised (zero biases), ``W_r`` uniform with
        bound 15, so that offsets of about 0.1 (a few centre spacings) give pre-activations of
        unit scale, like the features' (uniform offsets in [-0.1, 0.1]: variance 4 * 15^2/3 * 0.1^2/3 = 1)."""
        H, n_h = self.local_dim, 0
        for layer in self.hidden:
            for lo, hi, bound in ((0, n_h, 1 / np.sqrt(max(n_h, 1))),
                                  (n_h, n_h + 3, np.sqrt(12.0)),
                                  (n_h + 3, n_h + 3 + H, 1 / np.sqrt(H)),
                                  (n_h + 3 + H, n_h + 3 + H + self.code_dim, 1 / np.sqrt(self.code_dim))):
                if hi > lo:
                    layer.weight[:, lo:hi].uniform_(-bound, bound)
            n_h = layer.out_features
        self.out.weight.mul_(0.1)
        self.out.bias.fill_(0.5)
        for linear in (self.point_in, self.message):
            nn.init.kaiming_normal_(linear.weight, nonlinearity="relu")
            nn.init.zeros_(linear.bias)
        self.rel_in.weight.uniform_(-15.0, 15.0)

    def _check(self, z, queries, centres, features, present):
        like = self.out.weight
        z = _float_tensor(z, "z", like)
        if z.ndim != 2 or z.shape[1] != self.code_dim or z.shape[0] == 0:
            raise ValueError(f"z must have shape (B, {self.code_dim}), got {tuple(z.shape)}")
        queries = _check_queries(queries, z)
        B, P = z.shape[0], self.n_parts
        centres = _float_tensor(centres, "centres", like)
        if centres.ndim != 4 or centres.shape[:2] != (B, P) or centres.shape[3] != 3 or centres.shape[2] == 0:
            raise ValueError(f"centres must have shape ({B}, {P}, M, 3), got {tuple(centres.shape)}")
        features = _float_tensor(features, "features", like)
        if features.shape != centres.shape[:3] + (self.point_features,):
            raise ValueError(f"features must have shape {tuple(centres.shape[:3]) + (self.point_features,)}, "
                             f"got {tuple(features.shape)}")
        present = torch.as_tensor(present, device=like.device)
        if tuple(present.shape) != (B, P):
            raise ValueError(f"present must have shape ({B}, {P}), got {tuple(present.shape)}")
        return z, queries, centres, features, present.to(torch.bool)

    def _point_terms(self, centres, features, present):
        """One shape's present parts: centres (Pp, M, 3) and ``a_j = W_f [f_j, onehot] + b_f`` (Pp, M, width)."""
        rows = torch.nonzero(present).flatten()
        c, f = centres[rows], features[rows]                                  # (Pp, M, 3), (Pp, M, F)
        onehot = F.one_hot(rows, self.n_parts).to(f.dtype)[:, None].expand(-1, f.shape[1], -1)
        return c, self.point_in(torch.cat([f, onehot], dim=-1))

    def _neighbours(self, centres, q):
        """(Q, Pp * k) indices into the flattened centres: the k nearest of every part, no gradient."""
        Pp, M, _ = centres.shape
        with torch.no_grad():
            c = centres.detach().reshape(Pp * M, 3)
            d = torch.addmm((c * c).sum(1)[None], q.detach(), c.t(), alpha=-2.0)   # |c|^2 - 2 q.c
            idx = d.view(-1, Pp, M).topk(min(self.k, M), dim=2, largest=False, sorted=False).indices
            return (idx + torch.arange(0, Pp * M, M, device=q.device)[:, None]).flatten(1)

    def local_features(self, centres, terms, q) -> torch.Tensor:
        """``l(q)`` (Q, width) for queries q (Q, 3) of one shape; centres, terms from :meth:`_point_terms`.

        ``W_r [c_j - q, d_j] = W_r^c c_j - W_r^c q + d_j w_r^d``: the centre term joins ``a_j``
        once per shape and the query term is computed once per query, so per neighbour only
        the distance ``d_j`` and the message layer remain (:meth:`_local_features_plain` is
        the direct form; they agree to float rounding).
        """
        Pp, M, _ = centres.shape
        if Pp == 0:
            return q.new_zeros(q.shape[0], self.local_dim)
        H = self.local_dim
        flat = centres.reshape(Pp * M, 3)
        w_c, w_d = self.rel_in.weight[:, :3], self.rel_in.weight[:, 3]
        terms = torch.addmm(terms.reshape(Pp * M, H), flat, w_c.t())         # a_j + W_r^c c_j
        idx = self._neighbours(centres, q)
        Q, K = idx.shape
        pick = idx.reshape(-1)
        rel = flat.index_select(0, pick).view(Q, K, 3) - q[:, None]
        dist = torch.sqrt(rel.square().sum(-1, keepdim=True) + 1e-12)          # smooth at 0
        x = terms.index_select(0, pick).view(Q, K, H).sub_((q @ w_c.t())[:, None]).addcmul_(dist, w_d)
        m = torch.addmm(self.message.bias, x.relu_().view(Q * K, H), self.message.weight.t()).relu_()
        logits = F.linear(m, self.score.weight, self.score.bias).view(Q, K) - (dist[..., 0] / self.radius).square()
        w = torch.softmax(logits, dim=1)
        return torch.bmm(w[:, None], m.view(Q, K, H))[:, 0]

    def _local_features_plain(self, centres, terms, q) -> torch.Tensor:
        """:meth:`local_features` computed as written in the class docstring (for checks)."""
        Pp, M, _ = centres.shape
        if Pp == 0:
            return q.new_zeros(q.shape[0], self.local_dim)
        flat = centres.reshape(Pp * M, 3)
        idx = self._neighbours(centres, q)
        rel = flat[idx] - q[:, None]                                           # (Q, K, 3)
        dist = torch.sqrt(rel.square().sum(-1, keepdim=True) + 1e-12)
        x = F.relu(terms.reshape(Pp * M, -1)[idx] + self.rel_in(torch.cat([rel, dist], dim=-1)))
        m = F.relu(self.message(x))
        w = torch.softmax(self.score(m)[..., 0] - (dist[..., 0] / self.radius).square(), dim=1)
        return (w[..., None] * m).sum(1)

    def decode(self, z, queries, centres, features, present, *, chunk: int = 4096) -> torch.Tensor:
        """Occupancy at ``queries``: the code term of every layer once per shape, ``l(q)`` per chunk.

        Parameters
        ----------
        z : (B, D) float tensor
        queries : (B, Q, 3) float tensor
        centres : (B, P, M, 3) float tensor, the point set in the queries' frame
        features : (B, P, M, F) float tensor
        present : (B, P) bool tensor; an absent part's centres are ignored
        chunk : int, queries decoded at once per shape

        Returns
        -------
        (B, Q) float tensor
        """
        z, queries, centres, features, present = self._check(z, queries, centres, features, present)
        chunk = max(1, int(chunk))
        H, D = self.local_dim, self.code_dim
        code_terms = [F.linear(z, layer.weight[:, -D:], layer.bias) for layer in self.hidden]
        point_w, local_w, hidden_w, n_h = [], [], [], 0
        for layer in self.hidden:
            hidden_w.append(layer.weight[:, :n_h].t())
            point_w.append(layer.weight[:, n_h:n_h + 3].t())
            local_w.append(layer.weight[:, n_h + 3:n_h + 3 + H].t())
            n_h = layer.out_features
        shapes = []
        for b in range(z.shape[0]):
            c, terms = self._point_terms(centres[b], features[b], present[b])
            rows = []
            for start in range(0, queries.shape[1], chunk):
                p = queries[b, start:start + chunk]
                loc = self.local_features(c, terms, p)
                h = None
                for code_term, wp, wl, wh in zip(code_terms, point_w, local_w, hidden_w):
                    x = torch.addmm(code_term[b], p, wp).addmm_(loc, wl)
                    if h is not None:
                        x = x.addmm_(h, wh)
                    h = F.leaky_relu_(x, LEAKY)
                rows.append(torch.addmm(self.out.bias, h, self.out.weight.t())[:, 0])
            shapes.append(torch.cat(rows))
        return leaky_clamp(torch.stack(shapes))

    def decode_plain(self, z, queries, centres, features, present) -> torch.Tensor:
        """The same occupancy with ``[h, q, l(q), z]`` concatenated for every query (for checks)."""
        z, queries, centres, features, present = self._check(z, queries, centres, features, present)
        loc = torch.stack([self._local_features_plain(*self._point_terms(centres[b], features[b], present[b]),
                                                      queries[b]) for b in range(z.shape[0])])
        zq = z[:, None, :].expand(-1, queries.shape[1], -1)
        h = None
        for layer in self.hidden:
            x = torch.cat([queries, loc, zq] if h is None else [h, queries, loc, zq], dim=-1)
            h = F.leaky_relu(layer(x), LEAKY)
        return leaky_clamp(self.out(h))[..., 0]

    def forward(self, z, queries, centres, features, present):
        return self.decode(z, queries, centres, features, present)


class PointDecoder(nn.Module):
    """Fully connected point-cloud decoder for stage i (encoder pretraining, Achlioptas et al.).

    ``code -> Linear+ReLU per hidden width -> Linear(n_points * 3) -> (n_points, 3)``.

    Parameters
    ----------
    code_dim : int
        Length of the input code (a part code: ``JointSynthesisNet.part_code``).
    n_points : int
        Points per output cloud.
    widths : sequence of int, hidden widths (default 256, 256)
    device : torch device for the weights

    Examples
    --------
    >>> PointDecoder(256, 2048)(torch.zeros(4, 256)).shape
    torch.Size([4, 2048, 3])
    """

    def __init__(self, code_dim: int, n_points: int, widths=(256, 256), *, device=None):
        super().__init__()
        for value, name in ((code_dim, "code_dim"), (n_points, "n_points")):
            check_positive_int(value, name)
        self.code_dim, self.n_points = int(code_dim), int(n_points)
        layers, previous = [], self.code_dim
        for w in widths:
            layers += [nn.Linear(previous, int(w), device=device), nn.ReLU()]
            previous = int(w)
        layers.append(nn.Linear(previous, self.n_points * 3, device=device))
        self.net = nn.Sequential(*layers)

    def forward(self, code) -> torch.Tensor:
        code = _float_tensor(code, "code", self.net[-1].weight)
        if code.ndim != 2 or code.shape[1] != self.code_dim:
            raise ValueError(f"code must have shape (B, {self.code_dim}), got {tuple(code.shape)}")
        return self.net(code).view(code.shape[0], self.n_points, 3)


# ----------------------------------------------------------------------------- the network

class ShapeCode(NamedTuple):
    """The pieces of a shape code ``z`` (:meth:`JointSynthesisNet.unpack_code`).

    codes : (B, code_dim), the part codes in part order (zeros for missing parts)
    origin : (B, 3), the frame's origin (the joint centre; zeros in the object frame)
    present : (B, P) bool, or None for the IM-NET decoder
    centres : (B, P, M, 3), encoder C's first-level centres in the network's frame, or None
    features : (B, P, M, F), their features, or None
    """

    codes: torch.Tensor
    origin: torch.Tensor
    present: torch.Tensor | None
    centres: torch.Tensor | None
    features: torch.Tensor | None


class JointSynthesisNet(nn.Module):
    """Per-part two-branch PointNet++ encoders and an IM-NET decoder (paper 3.2, Fig. 2b).

    Parameters
    ----------
    part_names : str or sequence of str
        A category (``"chair"``, ``"mug"``: its names in :data:`coalesce_lite.settings.PART_NAMES`)
        or the part names in label order.
    category : str, optional
        The category's name, when ``part_names`` is a sequence of names of a category the
        settings do not list (see :func:`coalesce_lite.nn.joint.resolve_part_names`).
    config : {"lite", "paper"}
        Sizes from ``CONFIGS``.
    frame : {"joint", "object"}, default "joint"
        Where the origin of the encoders' and the decoder's coordinates lies.
        ``"object"`` is the paper's: the object frame the parts are placed
        in. ``"joint"`` (this course's default) first moves the origin to
        the *joint centre* ``c``, the mean of the ``n_local`` near-joint
        points of the present parts (:meth:`origin`): parts and queries are
        shifted by ``-c`` and ``c`` is appended to the shape code, so
        ``decode(z, p)`` evaluates the decoder at ``p - c``. A pure change
        of origin, computed from the input parts alone; it spares the
        decoder from having to learn where each shape's joint lies. Measured
        on 1600 training mugs (5 min of training from the same start, 60 test
        mugs): L_mse 0.148 against 0.165, joint-volume IoU 0.72 against 0.61.
    decoder : {"imnet", "local"}, default "imnet"
        ``"imnet"``: the paper's :class:`IMNetDecoder` on ``[q, z]``.
        ``"local"`` (beyond the paper; its comparison with IM-NET is in
        ``coalesce_lite/pretrained/README.md``): the
        :class:`LocalDecoder`, which also sees a feature of the nearest first-level
        centres of every present part's encoder C (``LOCAL_DECODER`` sizes).
        Its ``z`` carries those centres (in the network's frame) and their
        features after the global code, so ``decode(z, queries)`` works alike
        (:meth:`unpack_code`).
    device : torch device for the weights; inputs are moved there.
    seed : int, optional
        Initialise the weights from this seed without touching torch's global RNG.

    Attributes
    ----------
    part_names : tuple of str; category : str; config : str; frame : str
    decoder_kind : str, ``"imnet"`` or ``"local"``
    n_local : int, points of each part fed to the local branch C (the first 512)
    part_code : int, code length per part (B's 128 + C's 128 = 256)
    code_dim : int, ``len(part_names) * part_code``, the decoder's global code
    n_centres, point_features : int, centres per part and features per centre of the local
        decoder's point set (encoder C's first level; also set for ``"imnet"``)
    local_code_dim : int, what the local decoder's point set adds to ``z``:
        ``P * (1 + n_centres * (3 + point_features))`` (presence flags, centres, features); 0 for imnet
    z_dim : int, length of the shape code ``z``: ``code_dim + 3`` in the joint
        frame (the joint centre rides along), ``code_dim`` in the object frame,
        plus ``local_code_dim``
    global_encoders, local_encoders : nn.ModuleList, PointNet++ B and C per part label
    decoder : IMNetDecoder or LocalDecoder

    Examples
    --------
    >>> net = JointSynthesisNet("chair", seed=0)
    >>> net.code_dim, net.z_dim, net.decoder.widths
    (1024, 1027, (256, 256, 128))
    >>> local = JointSynthesisNet("chair", decoder="local", seed=0)
    >>> local.z_dim == 1027 + 4 * (1 + 128 * (3 + 32)), local.decoder.k, local.decoder.local_dim
    (True, 8, 32)
    """

    def __init__(self, part_names, config: str = "lite", *, frame: str = "joint", decoder: str = "imnet",
                 category=None, device=None, seed=None):
        super().__init__()
        if config not in CONFIGS:
            raise ValueError(f"unknown config {config!r}; choose one of {sorted(CONFIGS)}")
        if frame not in FRAMES:
            raise ValueError(f"unknown frame {frame!r}; choose one of {list(FRAMES)}")
        if not isinstance(decoder, str) or decoder not in DECODERS:
            raise ValueError(f"unknown decoder {decoder!r}; choose one of {list(DECODERS)}")
        self.frame = frame
        self.decoder_kind = decoder
        self.category, self.part_names = resolve_part_names(part_names, category)
        self.config = config
        sizes = CONFIGS[config]
        self.n_local = sizes.n_local

        def build():
            enc = sizes.name
            globals_ = nn.ModuleList([make_encoder("B", enc) for _ in self.part_names])
            locals_ = nn.ModuleList([make_encoder("C", enc) for _ in self.part_names])
            code_dim = len(self.part_names) * (globals_[0].out_dim + locals_[0].out_dim)
            if decoder == "imnet":
                return globals_, locals_, IMNetDecoder(code_dim, sizes.decoder)
            return globals_, locals_, LocalDecoder(code_dim, len(self.part_names),
                                                   locals_[0].layers[0].out_features, sizes.decoder,
                                                   **LOCAL_DECODER[config])

        self.global_encoders, self.local_encoders, self.decoder = seeded(seed, build)
        self.part_code = self.global_encoders[0].out_dim + self.local_encoders[0].out_dim
        self.code_dim = self.decoder.code_dim
        first = self.local_encoders[0].layers[0]
        self.n_centres, self.point_features = int(first.n_centers), int(first.out_features)
        P = len(self.part_names)
        self.local_code_dim = P * (1 + self.n_centres * (3 + self.point_features)) if decoder == "local" else 0
        self.z_dim = self.code_dim + (3 if frame == "joint" else 0) + self.local_code_dim
        if self.local_encoders[0].min_points > self.n_local:
            raise ValueError(f"encoder C needs {self.local_encoders[0].min_points} points, n_local is {self.n_local}")
        self.min_points = max(self.n_local, self.global_encoders[0].min_points)
        if device is not None:
            self.to(device)

    @property
    def device(self) -> torch.device:
        return self.decoder.out.weight.device

    def origin(self, points, present) -> torch.Tensor:
        """The origin of the network's frame, (B, 3): the joint centre, or zeros in the object frame.

        The joint centre is the mean, over the present parts, of the mean of
        each part's first ``n_local`` points (the ones nearest to the joint).

        Parameters
        ----------
        points : (B, P, N, 3) float tensor
        present : (B, P) bool tensor
        """
        points = torch.as_tensor(points)
        if self.frame == "object":
            return points.new_zeros(points.shape[0], 3)
        present = torch.as_tensor(present, device=points.device)
        w = present.to(points.dtype)[..., None]                               # (B, P, 1)
        local = points[:, :, :self.n_local].mean(dim=2)                      # (B, P, 3)
        return (local * w).sum(1) / w.sum(1).clamp_min(1.0)

    def _encode(self, points, normals, present, levels: bool):
        """Checked inputs -> (part codes (B, P, C), origin (B, 3), present, centres, features).

        ``levels``: also gather encoder C's first-level centres (B, P, M, 3) and features
        (B, P, M, F) (zeros for missing parts); otherwise those two are None.
        """
        points, normals, present = check_part_batch(points, normals, present, len(self.part_names),
                                                    self.min_points, self.decoder.out.weight)
        origin = self.origin(points, present)
        points = points - origin[:, None, None, :]
        B = points.shape[0]
        codes, centres, feats = [], [], []
        for i, (enc_b, enc_c) in enumerate(zip(self.global_encoders, self.local_encoders)):
            rows = torch.nonzero(present[:, i]).flatten()
            code = points.new_zeros(B, self.part_code)
            if levels:
                cen = points.new_zeros(B, self.n_centres, 3)
                feat = points.new_zeros(B, self.n_centres, self.point_features)
            if len(rows):
                x, n = points[rows, i], normals[rows, i]
                global_code = enc_b(x, n)  # before the local branch: the order autograd accumulates in
                xl, nl = x[:, :self.n_local], n[:, :self.n_local]
                if levels:
                    local_code, level = enc_c.forward_levels(xl, nl)
                    cen = cen.index_copy(0, rows, level[0][0])
                    feat = feat.index_copy(0, rows, level[0][1])
                else:
                    local_code = enc_c(xl, nl)
                part = torch.cat([global_code, local_code], dim=1)
                code = code.index_copy(0, rows, part)
            codes.append(code)
            if levels:
                centres.append(cen)
                feats.append(feat)
        codes = torch.stack(codes, dim=1)
        if not levels:
            return codes, origin, present, None, None
        return codes, origin, present, torch.stack(centres, dim=1), torch.stack(feats, dim=1)

    def encode_parts(self, points, normals, present) -> torch.Tensor:
        """Per-part codes ``[B(points), C(points[:n_local])]``, zeros for missing parts.

        In the joint frame the points are first shifted by ``-origin(points, present)``.

        Parameters
        ----------
        points : (B, P, N, 3) float, N >= 512
            Aligned part point clouds, P = ``len(part_names)``, each sorted so that
            the first ``n_local`` points are the nearest to the joint (as stored).
        normals : (B, P, N, 3) float
        present : (B, P) bool
            A missing part is not encoded at all; its code is the zero vector
            (the same as multiplying its code by the flag).

        Returns
        -------
        (B, P, part_code) float tensor
        """
        return self._encode(points, normals, present, levels=False)[0]

    def encode(self, points, normals, present) -> torch.Tensor:
        """Shape code ``z`` (B, z_dim).

        The part codes in part order, then (joint frame) the origin; for the local decoder
        then the presence flags (P, as 0/1), encoder C's first-level centres (P * M * 3, in
        the network's frame) and their features (P * M * F), flattened (:meth:`unpack_code`).
        """
        if self.decoder_kind == "imnet":
            # The paper's network, computed as it always was: the origin a second time, from the
            # checked inputs. Reusing the shifted encoding's origin gives the same values but sums
            # its gradients in another order (measured: test-time optimisation's translations then
            # differ in the last bits on held-out chair 4 under sine), and the results would move.
            codes = self.encode_parts(points, normals, present).flatten(1)
            if self.frame == "object":
                return codes
            points, _, present = check_part_batch(points, normals, present, len(self.part_names),
                                                  self.min_points, self.decoder.out.weight)
            return torch.cat([codes, self.origin(points, present)], dim=1)
        codes, origin, present, centres, feats = self._encode(points, normals, present, levels=True)
        pieces = [codes.flatten(1)] + ([origin] if self.frame == "joint" else [])
        pieces += [present.to(codes.dtype), centres.flatten(1), feats.flatten(1)]
        return torch.cat(pieces, dim=1)

    def unpack_code(self, z) -> ShapeCode:
        """The pieces of a shape code from :meth:`encode` (views of ``z``), see :class:`ShapeCode`.

        Raises
        ------
        ValueError
            ``z`` is not (B, z_dim).
        """
        z = _float_tensor(z, "z", self.decoder.out.weight)
        if z.ndim != 2 or z.shape[1] != self.z_dim or z.shape[0] == 0:
            raise ValueError(f"z must have shape (B, {self.z_dim}) (from encode), got {tuple(z.shape)}")
        B, P, D = z.shape[0], len(self.part_names), self.code_dim
        at = D + (3 if self.frame == "joint" else 0)
        origin = z[:, D:at] if self.frame == "joint" else z.new_zeros(B, 3)
        if self.decoder_kind == "imnet":
            return ShapeCode(z[:, :D], origin, None, None, None)
        M, Fd = self.n_centres, self.point_features
        present = z[:, at:at + P] > 0.5
        at += P
        centres = z[:, at:at + P * M * 3].reshape(B, P, M, 3)
        at += P * M * 3
        features = z[:, at:at + P * M * Fd].reshape(B, P, M, Fd)
        return ShapeCode(z[:, :D], origin, present, centres, features)

    def latent_mask(self) -> torch.Tensor:
        """(z_dim,) bool: the entries of ``z`` that are learned codes, not geometry.

        True for the global code and, with the local decoder, the per-centre features;
        False for the joint centre, the presence flags and the centre positions. Latent-code
        optimisation (:func:`coalesce_lite.baselines.latent_optimize`) moves only the True
        entries, so that it changes what the network says about the parts, not where they are.

        >>> JointSynthesisNet("mug", frame="object", seed=0).latent_mask().all().item()
        True
        >>> net = JointSynthesisNet("mug", decoder="local", seed=0)
        >>> m = net.latent_mask(); int(m.sum()) == net.code_dim + 2 * net.n_centres * net.point_features
        True
        """
        # the positions of z's entries, unpacked like a code, say where each piece lies
        where = self.unpack_code(torch.arange(self.z_dim, device=self.device)[None].float())
        mask = torch.zeros(self.z_dim, dtype=torch.bool, device=self.device)
        for piece in (where.codes, where.features):
            if piece is not None:
                mask[piece.flatten().long()] = True
        return mask

    def _split(self, z, queries):
        """Decoder arguments for ``z`` and object-frame queries: (z, queries) or, local, five."""
        z = _float_tensor(z, "z", self.decoder.out.weight)
        if z.ndim != 2 or z.shape[1] != self.z_dim or z.shape[0] == 0:
            raise ValueError(f"z must have shape (B, {self.z_dim}) (from encode), got {tuple(z.shape)}")
        queries = _check_queries(queries, z)
        if self.decoder_kind == "imnet":             # the paper's network, as it always was
            if self.frame == "object":
                return z, queries
            return z[:, :-3], queries - z[:, None, -3:]
        code = self.unpack_code(z)
        if self.frame == "joint":
            queries = queries - code.origin[:, None, :]
        return code.codes, queries, code.centres, code.features, code.present

    def field_parameters(self) -> list:
        """The decoder weights that test-time optimisation adapts (paper 3.3: "the decoder").

        IM-NET: every decoder weight. Local decoder: the IM-NET layers only; the network that
        computes the local features from the part points stays fixed, like the encoders, so
        that a decoder step does not differentiate through the neighbour search's messages
        (the local features are constants of that step).
        """
        if isinstance(self.decoder, LocalDecoder):
            return [*self.decoder.hidden.parameters(), *self.decoder.out.parameters()]
        return list(self.decoder.parameters())

    def decode(self, z, queries, *, chunk: int = 4096) -> torch.Tensor:
        """Occupancy (B, Q) (about [0, 1]) at queries (B, Q, 3) in the object frame.

        See :class:`IMNetDecoder` (``decoder="imnet"``) or :class:`LocalDecoder` (``"local"``).
        """
        return self.decoder.decode(*self._split(z, queries), chunk=chunk)

    def decode_plain(self, z, queries) -> torch.Tensor:
        """Same as :meth:`decode`, computed by concatenating the decoder's inputs per query (slow; for checks)."""
        return self.decoder.decode_plain(*self._split(z, queries))

    def forward(self, points, normals, present, queries) -> torch.Tensor:
        """``decode(encode(points, normals, present), queries)`` -> (B, Q)."""
        return self.decode(self.encode(points, normals, present), queries)
