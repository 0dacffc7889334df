"""coalesce_lite: COALESCE (Yin et al., 3DV 2020) on a CPU, one module per stage.

Stages
------
surface   : labelled surface samples and distances to the segmentation boundary
topology  : mesh connectivity: welding, edges and their faces, boundary loops, fans, manifold checks
erosion   : point erosion (network inputs) and mesh erosion with boundary loops
occupancy : exact inside/outside tests for watertight meshes
sampling  : joint-focused occupancy samples (paper section 3.2)
viz       : headless renders and figures (imported on demand: ``coalesce_lite.viz``)
versions  : this library's version; installed package versions against ``requirements.lock``

Learning (imported on demand, they load torch)
---------------------------------------------
nn        : PointNet++ encoders, the alignment and joint synthesis networks
losses    : L_mse, L_match, EMD, Chamfer
train     : the training loops (``coalesce-lite train``); checkpoint: saving/loading
pretrained: the shipped networks (``load_pretrained``) and ``export_pretrained``
network_metrics : alignment errors and joint-volume IoU of a network on a dataset split

Assembly (``assemble`` is re-exported here; torch loads on its first call)
-------------------------------------------------------------------------
tto        : test-time optimisation of part transforms and decoder (paper 3.3)
extraction : coarse-to-fine field evaluation and marching cubes (paper 3.4)
stitching  : Poisson stitching: loop matching, cutting, blending, the closing ring, caps
assembly   : ``assemble(parts, category)``: align, synthesise, optimise, extract, stitch
meshio     : ``load_mesh`` / ``save_mesh``, labelled meshes (``coalesce-lite assemble``)

Evaluation
----------
metrics    : Chamfer and light field distances, joint-volume probes, pieces and loop reach
lightfield : the light field descriptor (Chen et al. 2003)
evaluation : the paper's protocols on held-out shapes (``coalesce-lite evaluate --protocol``)
baselines  : the trained and untrained baselines of the tables
recovery   : does test-time optimisation put a displaced part back?
course     : the student edition of the notebooks (``coalesce-lite student-edition``)

Layers
------
:data:`LAYERS` lists the modules from the bottom up. A module may import modules of its
own layer and of the layers below it, never of a layer above, and no private (``_name``)
name of another module; ``tests/test_layering.py`` reads every import and checks this.
So the geometry never loads torch, the measures do not run networks, and the networks
know nothing of assembly or evaluation.
"""
from .surface import SurfaceSamples, sample_surface, segmentation_boundary, boundary_distance
from .erosion import PartPoints, erode, erode_points, boundary_loops
from .occupancy import contains
from .sampling import JointSamples, joint_focused_samples
from .assembly import Assembly, assemble

__all__ = [
    "SurfaceSamples", "sample_surface", "segmentation_boundary", "boundary_distance",
    "PartPoints", "erode", "erode_points", "boundary_loops",
    "contains", "JointSamples", "joint_focused_samples", "Assembly", "assemble",
]
from .versions import __version__

#: The package's layers, bottom first: ``(name, modules)``. See the module docstring.
LAYERS = (
    ("base", ("_checks", "settings", "versions", "exercises", "losses")),
    ("geometry", ("surface", "occupancy", "lightfield", "topology")),
    ("stages", ("erosion", "sampling", "stitching")),
    ("measures", ("metrics",)),
    ("networks", ("nn.pointnet2", "nn.joint", "nn.alignment", "nn", "checkpoint", "pretrained")),
    ("learning", ("data", "training_data", "train", "tto", "extraction")),
    ("assembly", ("assembly",)),
    ("evaluation", ("network_metrics", "evaluation", "baselines", "recovery", "meshio", "viz",
                    "demo")),
    ("interface", ("course", "cli")),
)
