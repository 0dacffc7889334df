"""Neural networks of COALESCE, pure PyTorch (CPU first; every entry point takes ``device=``).

pointnet2 : farthest point sampling, ball query, set abstraction, encoders A/B/C
alignment : the part alignment network (paper 3.1)
joint     : the two-branch encoders + IM-NET joint synthesis network (paper 3.2)
"""
