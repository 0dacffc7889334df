"""Placeholder: being written."""
contains = None
