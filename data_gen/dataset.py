"""Placeholder: replaced by the dataset builder."""


class Dataset:
    pass


def build_dataset(*args, **kwargs):
    raise NotImplementedError


def load_dataset(*args, **kwargs):
    raise NotImplementedError
