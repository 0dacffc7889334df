"""Placeholder: being written."""
SurfaceSamples = sample_surface = segmentation_boundary = boundary_distance = None
