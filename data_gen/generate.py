"""Placeholder: replaced by the data_gen generators."""
CATEGORIES = ("chair", "mug")
PART_NAMES = {"chair": ("back", "seat", "leg", "arm"), "mug": ("body", "handle")}


def generate(category, seed):
    raise NotImplementedError
