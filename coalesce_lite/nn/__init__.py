"""Neural networks of COALESCE, pure PyTorch (CPU first; every entry point takes ``device=``).

pointnet2 : farthest point sampling, ball query, set abstraction, encoders A/B/C
alignment : the part alignment network (paper 3.1)
joint     : the two-branch encoders + IM-NET joint synthesis network (paper 3.2)
"""


def check_network(net, kind: str, category=None, name: str = "net"):
    """``net`` after checking it is an AlignmentNet (``kind="alignment"``) or a
    JointSynthesisNet (``"joints"``), of ``category`` when one is given.

    Raises
    ------
    ValueError
        Another kind of object, or a network of another category.
    """
    from .alignment import AlignmentNet
    from .joint import JointSynthesisNet

    classes = {"alignment": AlignmentNet, "joints": JointSynthesisNet}
    if kind not in classes:
        raise ValueError(f"kind must be one of {list(classes)}, got {kind!r}")
    cls = classes[kind]
    if not isinstance(net, cls):
        raise ValueError(f"{name} must be a {cls.__name__} (load_pretrained({kind!r}, category)), "
                         f"got {type(net).__name__}")
    if category is not None and net.category != category:
        raise ValueError(f"{name} is a {net.category!r} {kind} network, but the parts are {category!r}: "
                         f"use the {kind} network of the parts' category")
    return net
