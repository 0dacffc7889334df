"""coalesce_lite: COALESCE (Yin et al., 3DV 2020) on a CPU, one module per stage.

Stages
------
surface   : labelled surface samples and distances to the segmentation boundary
erosion   : point erosion (network inputs) and mesh erosion with boundary loops
occupancy : exact inside/outside tests for watertight meshes
sampling  : joint-focused occupancy samples (paper section 3.2)
viz       : headless renders and figures (imported on demand: ``coalesce_lite.viz``)
versions  : installed package versions against ``requirements.lock`` (notebook 00)

Learning (imported on demand, they load torch)
---------------------------------------------
nn        : PointNet++ encoders, the alignment and joint synthesis networks
losses    : L_mse, L_match, EMD, Chamfer
train     : the training loops (``coalesce-lite train``); checkpoint: saving/loading
pretrained: the shipped networks (``load_pretrained``) and ``export_pretrained``
metrics   : alignment errors and joint-volume IoU (``coalesce-lite evaluate``)

Assembly (``assemble`` is re-exported here; torch loads on its first call)
-------------------------------------------------------------------------
tto        : test-time optimisation of part transforms and decoder (paper 3.3)
extraction : coarse-to-fine field evaluation and marching cubes (paper 3.4)
stitching  : Poisson stitching: loop matching, cutting, blending, the closing ring, caps
assembly   : ``assemble(parts, category)``: align, synthesise, optimise, extract, stitch
meshio     : ``load_mesh`` / ``save_mesh`` (``coalesce-lite assemble``)

Evaluation (in progress)
------------------------
metrics    : also ``chamfer_distance`` and ``light_field_distance``
lightfield : the light field descriptor (Chen et al. 2003)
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
__version__ = "0.1.0"
