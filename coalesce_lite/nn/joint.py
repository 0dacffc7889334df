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

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

import data_gen

from .._checks import check_seed
from .pointnet2 import make_encoder

__all__ = ["CONFIGS", "FRAMES", "JointSynthesisNet", "IMNetDecoder", "PointDecoder", "leaky_clamp",
           "resolve_part_names", "check_part_batch"]

LEAKY = 0.02   # IM-NET's leaky ReLU slope

CONFIGS = {
    # decoder: hidden widths of the IM-NET decoder (a final layer of width 1 follows);
    # point_decoder: hidden widths of the FC decoder of stage i (Achlioptas et al.: 256-256).
    "paper": {"encoders": "paper", "n_local": 512, "decoder": (1024, 512, 256, 128),
              "point_decoder": (256, 256)},
    "lite": {"encoders": "lite", "n_local": 512, "decoder": (256, 256, 128),
             "point_decoder": (256, 256)},
}

#: Coordinate frames of the decoder (``JointSynthesisNet(frame=...)``).
FRAMES = ("joint", "object")


# ----------------------------------------------------------------------------- input checks

def resolve_part_names(part_names) -> tuple[str, tuple[str, ...]]:
    """``(category, names)`` for a category name or its exact part-name sequence.

    Parameters
    ----------
    part_names : str or sequence of str
        ``"chair"``/``"mug"``, or ``data_gen.PART_NAMES[category]`` (same order:
        it fixes where each part's code sits in ``z``).

    Examples
    --------
    >>> resolve_part_names(["body", "handle"])
    ('mug', ('body', 'handle'))
    """
    if isinstance(part_names, str):
        if part_names not in data_gen.PART_NAMES:
            raise ValueError(f"unknown category {part_names!r}; expected one of {list(data_gen.PART_NAMES)} "
                             "or their part-name tuples")
        return part_names, tuple(data_gen.PART_NAMES[part_names])
    try:
        names = tuple(str(n) if isinstance(n, (str, np.str_)) else n for n in part_names)
    except TypeError:
        raise ValueError(f"part_names must be a sequence of part names, got {type(part_names).__name__}") from None
    for category, known in data_gen.PART_NAMES.items():
        if names == tuple(known):
            return category, names
    raise ValueError(f"unknown part names {list(names)}: expected one of "
                     + ", ".join(f"{list(v)} ({k})" for k, v in data_gen.PART_NAMES.items()))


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


def _seeded(seed, build):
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
        if isinstance(code_dim, bool) or not isinstance(code_dim, (int, np.integer)) or code_dim < 1:
            raise ValueError(f"code_dim must be a positive int, got {code_dim!r}")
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
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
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

class JointSynthesisNet(nn.Module):
    """Per-part two-branch PointNet++ encoders and an IM-NET decoder (paper 3.2, Fig. 2b).

    Parameters
    ----------
    part_names : str or sequence of str
        A category (``"chair"``, ``"mug"``) or its ``data_gen.PART_NAMES`` tuple.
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
    device : torch device for the weights; inputs are moved there.
    seed : int, optional
        Initialise the weights from this seed without touching torch's global RNG.

    Attributes
    ----------
    part_names : tuple of str; category : str; config : str; frame : str
    n_local : int, points of each part fed to the local branch C (the first 512)
    part_code : int, code length per part (B's 128 + C's 128 = 256)
    code_dim : int, ``len(part_names) * part_code``, the decoder's code
    z_dim : int, length of the shape code ``z``: ``code_dim + 3`` in the joint
        frame (the joint centre rides along), ``code_dim`` in the object frame
    global_encoders, local_encoders : nn.ModuleList, PointNet++ B and C per part label
    decoder : IMNetDecoder

    Examples
    --------
    >>> net = JointSynthesisNet("chair", seed=0)
    >>> net.code_dim, net.z_dim, net.decoder.widths
    (1024, 1027, (256, 256, 128))
    """

    def __init__(self, part_names, config: str = "lite", *, frame: str = "joint", device=None,
                 seed=None):
        super().__init__()
        if config not in CONFIGS:
            raise ValueError(f"unknown config {config!r}; choose one of {sorted(CONFIGS)}")
        if frame not in FRAMES:
            raise ValueError(f"unknown frame {frame!r}; choose one of {list(FRAMES)}")
        self.frame = frame
        self.category, self.part_names = resolve_part_names(part_names)
        self.config = config
        sizes = CONFIGS[config]
        self.n_local = sizes["n_local"]

        def build():
            enc = sizes["encoders"]
            globals_ = nn.ModuleList([make_encoder("B", enc) for _ in self.part_names])
            locals_ = nn.ModuleList([make_encoder("C", enc) for _ in self.part_names])
            code_dim = len(self.part_names) * (globals_[0].out_dim + locals_[0].out_dim)
            return globals_, locals_, IMNetDecoder(code_dim, sizes["decoder"])

        self.global_encoders, self.local_encoders, self.decoder = _seeded(seed, build)
        self.part_code = self.global_encoders[0].out_dim + self.local_encoders[0].out_dim
        self.code_dim = self.decoder.code_dim
        self.z_dim = self.code_dim + (3 if frame == "joint" else 0)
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
        points, normals, present = check_part_batch(points, normals, present, len(self.part_names),
                                                    self.min_points, self.decoder.out.weight)
        points = points - self.origin(points, present)[:, None, None, :]
        B = points.shape[0]
        codes = []
        for i, (enc_b, enc_c) in enumerate(zip(self.global_encoders, self.local_encoders)):
            rows = torch.nonzero(present[:, i]).flatten()
            code = points.new_zeros(B, self.part_code)
            if len(rows):
                x, n = points[rows, i], normals[rows, i]
                part = torch.cat([enc_b(x, n), enc_c(x[:, :self.n_local], n[:, :self.n_local])], dim=1)
                code = code.index_copy(0, rows, part)
            codes.append(code)
        return torch.stack(codes, dim=1)

    def encode(self, points, normals, present) -> torch.Tensor:
        """Shape code ``z`` (B, z_dim): the part codes in part order, then (joint frame) the origin."""
        codes = self.encode_parts(points, normals, present).flatten(1)
        if self.frame == "object":
            return codes
        points, _, present = check_part_batch(points, normals, present, len(self.part_names),
                                              self.min_points, self.decoder.out.weight)
        return torch.cat([codes, self.origin(points, present)], dim=1)

    def _split(self, z, queries):
        z = _float_tensor(z, "z", self.decoder.out.weight)
        if z.ndim != 2 or z.shape[1] != self.z_dim or z.shape[0] == 0:
            raise ValueError(f"z must have shape (B, {self.z_dim}) (from encode), got {tuple(z.shape)}")
        queries = _check_queries(queries, z)
        if self.frame == "object":
            return z, queries
        return z[:, :-3], queries - z[:, None, -3:]

    def decode(self, z, queries, *, chunk: int = 4096) -> torch.Tensor:
        """Occupancy (B, Q) (about [0, 1]) at queries (B, Q, 3) in the object frame; see :class:`IMNetDecoder`."""
        return self.decoder.decode(*self._split(z, queries), chunk=chunk)

    def decode_plain(self, z, queries) -> torch.Tensor:
        """Same as :meth:`decode`, computed by concatenating ``[h, p, z]`` per query (slow; for checks)."""
        return self.decoder.decode_plain(*self._split(z, queries))

    def forward(self, points, normals, present, queries) -> torch.Tensor:
        """``decode(encode(points, normals, present), queries)`` -> (B, Q)."""
        return self.decode(self.encode(points, normals, present), queries)
