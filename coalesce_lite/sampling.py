"""Placeholder: being written."""
JointSamples = joint_focused_samples = None
