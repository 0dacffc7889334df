"""The part alignment network of COALESCE (paper 3.1, Fig. 2a).

Each input part comes normalised on its own (centroid at the origin, unit
bounding-box diagonal; :func:`normalize_parts`). The network predicts, per
part, the translation ``t`` and the uniform scale ``s`` that put it back in its
object::

    placed = points * scale[..., None, None] + translation[..., None, :]

Architecture
------------
- One PointNet++ A (``make_encoder("A")``) *shared by all part labels* turns
  every present part into a 128-number feature. Shared rather than one per
  label: a normalised part's feature only has to describe its shape, the
  slot it is written to tells the head which part it is, and a shared
  encoder sees P times as many clouds per batch, which matters for datasets
  of a few hundred shapes (the encoder is also evaluated in one call).
- The features are concatenated in the category's part order (zeros for a
  missing part, as in the paper) into ``x`` (P * 128 numbers).
- A fully connected head 512-256-128-64 with skip connections: every layer
  after the first sees ``[h, x]``, the previous activation and the input
  features again (the dashed lines of Fig. 2a); leaky ReLU 0.02.
- A last linear layer gives 4 numbers per part: ``t = raw[:3]`` and
  ``s = exp(raw[3])`` (positive). Its weights start at a tenth of the usual
  initialisation and its bias at ``init_translation`` and ``log(init_scale)``,
  so an untrained network places every part at about the dataset's mean
  transform (default scale 0.5: the mean part bbox diagonal of the generated
  chairs and mugs is 0.42-0.88, measured on 40 of each).
- A missing part gets the identity transform (``t = 0``, ``s = 1``), so its
  all-zero block stays at zero when placed.

Beyond the paper, :meth:`AlignmentNet.place` can also ask the network about the
mirror image of the parts (every generated chair and mug is symmetric across
one plane, :data:`coalesce_lite.settings.MIRROR_AXIS`) and average the two
answers, reflected back: a second opinion on the same parts that costs one
more forward pass.

>>> import torch
>>> from coalesce_lite.nn.alignment import AlignmentNet
>>> net = AlignmentNet("mug", seed=0)
>>> points = torch.rand(2, 2, 2048, 3) - 0.5; normals = torch.nn.functional.normalize(points, dim=-1)
>>> t, s = net(points, normals, torch.tensor([[True, True], [True, False]]))
>>> t.shape, s.shape, s[1, 1].item()
(torch.Size([2, 2, 3]), torch.Size([2, 2]), 1.0)
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .joint import LEAKY, seeded, check_part_batch, resolve_part_names
from ..settings import CONFIGS as SETTINGS_CONFIGS, MIRROR_AXIS
from .pointnet2 import make_encoder

__all__ = ["CONFIGS", "AlignmentNet", "normalize_parts"]

#: The sizes by configuration name (:class:`coalesce_lite.settings.ModelConfig`: encoder A of
#: ``name``, then the head ``alignment_head``; the head is cheap, so both use the same widths).
CONFIGS = SETTINGS_CONFIGS


def normalize_parts(points, present):
    """Normalise every present part on its own: centroid at the origin, unit bbox diagonal.

    The inverse of the alignment: ``normalized * scale[..., None, None] +
    translation[..., None, :]`` gives ``points`` back, so ``translation`` and
    ``scale`` are the targets of :class:`AlignmentNet`.

    Parameters
    ----------
    points : (B, P, N, 3) or (P, N, 3) array_like
        Part point clouds in object coordinates (``part_points`` of the data).
    present : (B, P) or (P,) bool array_like

    Returns
    -------
    normalized : float tensor, the shape of ``points`` (zeros for missing parts)
    translation : (B, P, 3) or (P, 3) float tensor, the centroid (mean point); 0 if missing
    scale : (B, P) or (P,) float tensor, the bbox diagonal; 1 if missing

    Raises
    ------
    ValueError
        On bad shapes, NaN, or a present part whose points all coincide.

    Examples
    --------
    >>> pts = torch.tensor([[[0.0, 0, 0], [3.0, 4, 0]]])          # one part, two points
    >>> x, t, s = normalize_parts(pts, [True])
    >>> t.tolist(), s.tolist(), x[0, 1].tolist()
    ([[1.5, 2.0, 0.0]], [5.0], [0.30000001192092896, 0.4000000059604645, 0.0])
    """
    if not isinstance(points, torch.Tensor):
        try:
            points = torch.as_tensor(np.asarray(points, dtype=np.float32))
        except (TypeError, ValueError):
            raise ValueError(f"points must be a tensor or an array of numbers, got {type(points).__name__}") from None
    if not isinstance(present, torch.Tensor):
        present = torch.as_tensor(np.asarray(present))
    single = points.ndim == 3
    if single:
        points, present = points[None], present[None]
    like = points if points.is_floating_point() else torch.zeros(())
    if points.ndim != 4:
        raise ValueError(f"points must have shape (B, P, N, 3) or (P, N, 3), got {tuple(points.shape)}")
    pts, _, present = check_part_batch(points, points, present, points.shape[1], 1, like)
    translation = pts.mean(dim=2)
    diagonal = torch.linalg.vector_norm(pts.amax(dim=2) - pts.amin(dim=2), dim=-1)
    if bool((present & (diagonal <= 1e-9)).any()):
        raise ValueError("a present part has all its points at one place: it cannot be normalised")
    translation = torch.where(present[..., None], translation, 0.0)
    scale = torch.where(present, diagonal, 1.0)
    normalized = torch.where(present[..., None, None], (pts - translation[:, :, None]) / scale[..., None, None], 0.0)
    if single:
        return normalized[0], translation[0], scale[0]
    return normalized, translation, scale


class AlignmentNet(nn.Module):
    """Predict each part's translation and scale in its object from normalised parts.

    Parameters
    ----------
    part_names : str or sequence of str
        A category (``"chair"``, ``"mug"``: its names in :data:`coalesce_lite.settings.PART_NAMES`)
        or the part names in label order.
    category : str, optional
        The category's name, when ``part_names`` is a sequence of names of a category the
        settings do not list (see :func:`coalesce_lite.nn.joint.resolve_part_names`).
    config : {"lite", "paper"}
        Encoder sizes (``CONFIGS``); the head is 512-256-128-64 in both.
    init_scale : float or (P,) array_like, > 0
        The scale an untrained network predicts (e.g. the dataset's mean per part).
    init_translation : float or (P, 3) array_like
        The translation an untrained network predicts.
    device : torch device for the weights; inputs are moved there.
    seed : int, optional
        Initialise the weights from this seed without touching torch's global RNG.

    Attributes
    ----------
    part_names, category, config; encoder (PointNet++ A); head (nn.ModuleList); out (nn.Linear)
    min_points : int, the fewest points per part the encoder accepts

    Examples
    --------
    >>> net = AlignmentNet("chair", init_scale=[0.54, 0.57, 0.66, 0.54], seed=0)
    >>> x = torch.zeros(1, 4, 2048, 3); present = torch.zeros(1, 4, dtype=torch.bool)
    >>> net(x, x, present)[1].tolist()   # nothing present: identity everywhere
    [[1.0, 1.0, 1.0, 1.0]]
    """

    def __init__(self, part_names, config: str = "lite", *, init_scale=0.5, init_translation=0.0,
                 category=None, device=None, seed=None):
        super().__init__()
        if config not in CONFIGS:
            raise ValueError(f"unknown config {config!r}; choose one of {sorted(CONFIGS)}")
        self.category, self.part_names = resolve_part_names(part_names, category)
        self.config = config
        P = len(self.part_names)
        try:
            scale = np.broadcast_to(np.asarray(init_scale, dtype=np.float64), (P,))
        except (TypeError, ValueError):
            scale = None
        if scale is None or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
            raise ValueError(f"init_scale must be a positive number or {P} positive numbers, got {init_scale!r}")
        try:
            translation = np.broadcast_to(np.asarray(init_translation, dtype=np.float64), (P, 3))
        except (TypeError, ValueError):
            raise ValueError(f"init_translation must be a number or an array of shape ({P}, 3), "
                             f"got shape {np.shape(init_translation)}") from None
        if not np.all(np.isfinite(translation)):
            raise ValueError("init_translation contains NaN or infinite values")

        def build():
            encoder = make_encoder("A", CONFIGS[config].name)
            n_in = P * encoder.out_dim
            head, previous = [], 0
            for w in CONFIGS[config].alignment_head:
                head.append(nn.Linear(previous + n_in, w))
                previous = w
            return encoder, nn.ModuleList(head), nn.Linear(previous, 4 * P)

        self.encoder, self.head, self.out = seeded(seed, build)
        with torch.no_grad():
            self.out.weight.mul_(0.1)
            bias = np.concatenate([translation, np.log(scale)[:, None]], axis=1)   # (P, 4)
            self.out.bias.copy_(torch.as_tensor(bias.reshape(-1), dtype=self.out.bias.dtype))
        self.min_points = self.encoder.min_points
        if device is not None:
            self.to(device)

    @property
    def device(self) -> torch.device:
        return self.out.weight.device

    def features(self, points, normals, present) -> torch.Tensor:
        """PointNet++ A features of the present parts, zeros for the missing, (B, P * 128)."""
        return self._features(*self._check(points, normals, present))

    def _check(self, points, normals, present):
        return check_part_batch(points, normals, present, len(self.part_names), self.min_points, self.out.weight)

    def _features(self, points, normals, present) -> torch.Tensor:
        B, P = present.shape
        feats = points.new_zeros(B * P, self.encoder.out_dim)
        rows = torch.nonzero(present.flatten()).flatten()
        if len(rows):
            flat_points, flat_normals = points.flatten(0, 1), normals.flatten(0, 1)
            feats = feats.index_copy(0, rows, self.encoder(flat_points[rows], flat_normals[rows]))
        return feats.view(B, P * self.encoder.out_dim)

    def forward(self, points, normals, present):
        """Translation and scale of every part.

        Parameters
        ----------
        points : (B, P, N, 3) float
            Normalised parts (:func:`normalize_parts`), P = ``len(part_names)``,
            N >= ``min_points`` (128 lite, 256 paper; the data has 2048).
        normals : (B, P, N, 3) float
        present : (B, P) bool

        Returns
        -------
        translation : (B, P, 3) float tensor (0 for missing parts)
        scale : (B, P) float tensor, > 0 (1 for missing parts)
        """
        return self._predict(*self._check(points, normals, present))

    def _predict(self, points, normals, present):
        """:meth:`forward` on inputs that :meth:`_check` has checked."""
        x = self._features(points, normals, present)
        h = None
        for layer in self.head:
            h = F.leaky_relu(layer(x if h is None else torch.cat([h, x], dim=1)), LEAKY)
        raw = self.out(h).view(x.shape[0], len(self.part_names), 4)
        translation = torch.where(present[..., None], raw[..., :3], 0.0)
        scale = torch.where(present, torch.exp(raw[..., 3]), 1.0)
        return translation, scale

    def place(self, points, normals, present, *, mirror: bool = False):
        """Translation and scale of every part, optionally averaged with the mirrored parts' answer.

        Parameters
        ----------
        points, normals : (B, P, N, 3) float
            As for :meth:`forward`.
        present : (B, P) bool
        mirror : bool, default False
            Also place the parts reflected across the category's plane of symmetry
            (:data:`coalesce_lite.settings.MIRROR_AXIS`: x for chairs, z for mugs), reflect
            that answer back, and return the mean translation and the geometric mean scale
            of the two. For a part set that is its own mirror image (every generated chair
            and mug) both answers estimate the same placement.

        Returns
        -------
        translation : (B, P, 3) float tensor
        scale : (B, P) float tensor, > 0

        Raises
        ------
        ValueError
            ``mirror=True`` for a category without a known plane of symmetry.

        Examples
        --------
        >>> net = AlignmentNet("mug", seed=0)
        >>> x = torch.rand(1, 2, 256, 3) - 0.5; n = torch.nn.functional.normalize(x, dim=-1)
        >>> t, s = net.place(x, n, torch.tensor([[True, True]]), mirror=True)
        >>> t.shape, s.shape
        (torch.Size([1, 2, 3]), torch.Size([1, 2]))
        """
        if not isinstance(mirror, (bool, np.bool_)):
            raise ValueError(f"mirror must be True or False, got {mirror!r}")
        points, normals, present = self._check(points, normals, present)
        translation, scale = self._predict(points, normals, present)
        if not mirror:
            return translation, scale
        if self.category not in MIRROR_AXIS:
            raise ValueError(f"mirror=True needs a category with a known plane of symmetry "
                             f"({sorted(MIRROR_AXIS)}); this network is for {self.category!r}")
        flip = points.new_ones(3)
        flip[MIRROR_AXIS[self.category]] = -1.0
        t_m, s_m = self._predict(points * flip, normals * flip, present)
        return (translation + t_m * flip) / 2, torch.sqrt(scale * s_m)
