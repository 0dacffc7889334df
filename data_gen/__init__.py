"""Procedural, part-labelled chairs and mugs for the coalesce_lite course.

>>> import data_gen
>>> shape = data_gen.generate("chair", seed=3)
>>> shape.mesh.is_watertight, shape.part_names
(True, ['back', 'seat', 'leg', 'arm'])
"""
from .solid import LabeledShape, Part, build_shape
from .generate import CATEGORIES, FAMILIES, PART_NAMES, generate
from .dataset import Dataset, build_dataset, load_dataset

__all__ = ["generate", "LabeledShape", "Part", "build_shape", "CATEGORIES", "FAMILIES", "PART_NAMES",
           "Dataset", "build_dataset", "load_dataset"]
__version__ = "0.1.0"
