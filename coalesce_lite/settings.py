"""Every setting the stages share, defined once: the paper's values and this course's.

Two kinds of settings live here:

* **Configurations** of the networks, :class:`ModelConfig` (``PAPER`` and ``LITE``, in
  :data:`CONFIGS`), and of test-time optimisation, :class:`TTOSettings` (``PAPER_TTO``,
  the paper's step sizes, and ``LITE_TTO``, the ones ``assemble`` uses with the lite
  networks). Frozen dataclasses, in the way nanoGPT's ``GPTConfig`` holds a model's
  sizes: ``dataclasses.replace(LITE, decoder=(512, 256, 128))`` makes a variant.
* **Constants** of the data and of the measures that several modules use (points per
  part, the matching set, the erosion radius, the reach threshold, ...).

The modules that use a setting import it from here (and some re-export it under the name
they always had, e.g. ``coalesce_lite.tto.LAMBDA``), so changing a value here changes it
everywhere. This module imports nothing of the package: it is the bottom layer.

>>> from coalesce_lite.settings import CONFIGS, LITE_TTO, PAPER_TTO
>>> CONFIGS["lite"].decoder, CONFIGS["paper"].decoder
((256, 256, 128), (1024, 512, 256, 128))
>>> PAPER_TTO.lr_transform, LITE_TTO.lr_transform
(0.002, 0.0002)
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["ModelConfig", "PAPER", "LITE", "CONFIGS", "TTOSettings", "PAPER_TTO", "LITE_TTO",
           "PART_NAMES", "MIRROR_AXIS", "ALIGN_SAMPLES", "KEPT_AREA", "DECODERS", "N_POINTS", "N_LOCAL", "N_SURFACE", "N_MATCH", "LAMBDA", "ALPHA", "DEFAULT_TAU",
           "REACH_THRESHOLD", "N_CHAMFER", "N_CHAMFER_TABLES", "N_LFD_ROTATIONS", "MIN_FRAGMENT"]


# ----------------------------------------------------------------------------- data

#: Points per part of the network inputs (paper: 2048).
N_POINTS = 2048
#: Of them, the ones nearest the joint that feed the local branch (paper: 512).
N_LOCAL = 512
#: Dense surface samples that ``erode_points`` draws the part points from.
N_SURFACE = 16384
#: Size of N(J), the near-joint part points of L_match and of test-time optimisation (paper: 1024).
N_MATCH = 1024
#: Offset along the normal of the matching queries p +- lambda n (paper: 0.005 of the diagonal).
LAMBDA = 0.005
#: Weight of L_match in L_joint = L_mse + ALPHA L_match (paper: 0.2).
ALPHA = 0.2
#: The part names of each category the library knows, in label order (the order fixes where each
#: part's code sits in a network's shape code). Networks are told their parts; these are the
#: names a category string stands for (``JointSynthesisNet("mug")``). The generator
#: (``data_gen.PART_NAMES``) uses the same names; a test checks that the two agree.
PART_NAMES = {"chair": ("back", "seat", "leg", "arm"), "mug": ("body", "handle")}
#: The axis whose reflection maps every generated shape of a category onto itself: chairs are
#: symmetric left to right (x), mugs about the plane of the handle (z). The alignment network's
#: mirror augmentation and mirrored second opinion reflect along it.
MIRROR_AXIS = {"chair": 0, "mug": 2}
#: Independent point samplings of every part whose alignment-network placements ``assemble``
#: averages (``align_samples``). 1, as in the paper. On 60 held-out generated shapes per category
#: (10 per trained family, mirrored opinion, each part at the training density) two samplings take
#: the mean placement error from 0.0092 to 0.0086 for chairs and from 0.0075 to 0.0058 for mugs,
#: for about 0.1 s per part and extra sampling (``benchmarks/alignment_samples.py``); but in the
#: mixed-parts evaluation they left one more chair in two pieces (7 of 10 in one piece, against 8),
#: and the stitched mugs under jitter moved only from 0.094 to 0.090 (both measured with the
#: parts' areas taken as given, before ``assemble`` took them at a first placement).
ALIGN_SAMPLES = 1
#: The share of a whole shape's surface area that erosion keeps, per category: medians over 12
#: generated shapes of every family (chairs 0.69-0.88 by family, mugs 0.93-0.96). The training
#: data draws a part's points from the N_SURFACE dense samples of the whole shape that fall on it,
#: so a small part (a mug's handle: 440-1900 samples) repeats many of them;
#: ``part_clouds(..., kept=KEPT_AREA[category])``, which ``assemble`` uses, draws each part's points
#: at that density too (``part_points(..., distinct=)``).
KEPT_AREA = {"chair": 0.75, "mug": 0.945}

#: Decoder kinds of the joint synthesis network (``JointSynthesisNet(decoder=...)``, the
#: ``decoder`` key of a checkpoint's metadata): the paper's IM-NET decoder, or the local decoder
#: (IM-NET that also sees features of the part points near each query).
DECODERS = ("imnet", "local")
#: ``erosion.drop_fragments``: pieces of an eroded part with less than this share of its area are
#: debris (slivers that erosion cut off), dropped before assembly.
MIN_FRAGMENT = 0.005
#: Erosion radius per category (paper: 0.05 for chairs and mugs, 0.025 for airplanes).
DEFAULT_TAU = {"chair": 0.05, "mug": 0.05, "airplane": 0.025}

# ----------------------------------------------------------------------------- measures

#: Loop reach: a part's boundary-loop vertex is reached when the joint surface is this close.
REACH_THRESHOLD = 0.01
#: Surface samples per mesh of ``metrics.chamfer_distance`` by default (quick checks).
N_CHAMFER = 4096
#: Surface samples per mesh for the Chamfer distances of the evaluation tables.
N_CHAMFER_TABLES = 16384
#: Rotated dodecahedra per light field descriptor (Chen et al. 2003: 10).
N_LFD_ROTATIONS = 10


# ----------------------------------------------------------------------------- networks

@dataclass(frozen=True)
class ModelConfig:
    """The sizes of the networks for one configuration.

    Attributes
    ----------
    name : str
        ``"lite"`` or ``"paper"``; also the key of the PointNet++ encoder specifications
        (``coalesce_lite.nn.pointnet2.ENCODER_SPECS[name]``: encoders A, B and C).
    n_local : int
        Points nearest the joint that the local encoder C sees (of ``N_POINTS``).
    decoder : tuple of int
        Hidden widths of the IM-NET decoder; a final layer of width 1 follows.
    point_decoder : tuple of int
        Hidden widths of the fully connected decoder of training stage i (Achlioptas et al.).
    alignment_head : tuple of int
        Hidden widths of the alignment network's head after encoder A.
    local_k, local_width, local_radius
        The local decoder (beyond the paper): nearest centres per present part, width of
        its messages and local feature, length scale of its attention's distance prior.
    """

    name: str
    n_local: int = N_LOCAL
    decoder: tuple = (256, 256, 128)
    point_decoder: tuple = (256, 256)
    alignment_head: tuple = (512, 256, 128, 64)
    local_k: int = 8
    local_width: int = 32
    local_radius: float = 0.1

    def to_dict(self) -> dict:
        """The fields as a plain dict (for checkpoints and printing)."""
        return asdict(self)


#: The paper's sizes: its encoders (SA layers of 256/128 centres) and IM-NET widths 1024-512-256-128.
PAPER = ModelConfig("paper", decoder=(1024, 512, 256, 128), local_width=64)
#: The course's CPU sizes: narrower encoders (128/32 centres) and a 256-256-128 decoder.
LITE = ModelConfig("lite")
#: Both, by name.
CONFIGS = {"paper": PAPER, "lite": LITE}


# ----------------------------------------------------------------------------- test-time optimisation

@dataclass(frozen=True)
class TTOSettings:
    """Settings of test-time optimisation (``coalesce_lite.tto.test_time_optimize``).

    Attributes
    ----------
    rounds : int
        Rounds of one transform step and one decoder step (paper: 25).
    lr_transform, lr_decoder : float
        Adam step sizes of the part transforms and of the decoder weights.
    betas : (float, float)
        Adam's betas (the authors' code: 0.5, 0.999).
    lam : float
        Offset of the matching queries along the normal.
    n : int
        Size of N(J).
    schedule : {"constant", "cosine"}
        Step sizes over the rounds.
    patience : int or None
        Stop once the objective stalls for this many rounds (None: every round, the paper).
    tol : float
        The relative fall that counts as progress for ``patience``.
    step_rule : {"adam", "monotone"}
        Take every Adam step (the paper), or undo those that raise h.
    """

    rounds: int = 25
    lr_transform: float = 0.002
    lr_decoder: float = 1e-4
    betas: tuple = (0.5, 0.999)
    lam: float = LAMBDA
    n: int = N_MATCH
    schedule: str = "constant"
    patience: int | None = None
    tol: float = 1e-3
    step_rule: str = "adam"

    def options(self) -> dict:
        """The keyword arguments of ``test_time_optimize`` (all but ``rounds``)."""
        out = asdict(self)
        del out["rounds"]
        return out


#: The paper's settings (section 3.3 and the authors' code).
PAPER_TTO = TTOSettings()
#: What ``assemble`` uses with the lite networks: 10 rounds of a tenth of the paper's transform step
#: and 0.3 of its decoder step, steps that raise h undone, chosen on training shapes
#: (``benchmarks/tto_validation.py``, ``results/tto_validation.md``).
LITE_TTO = TTOSettings(rounds=10, lr_transform=2e-4, lr_decoder=3e-5, step_rule="monotone")
