"""Placeholder: being written."""
PartPoints = erode = erode_points = boundary_loops = None
