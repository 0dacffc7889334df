"""The displacement-recovery protocol (coalesce_lite.recovery).

Measured (shipped mug network, one torch thread, training mugs 0, 1, 2, assemble's TTO
defaults, 25 rounds): the mean offset left was 0.89, 0.68 and 0.62 of offsets 0.01, 0.02
and 0.04. Here only the bookkeeping is checked, on one mug and 2 rounds: the rows, their
fields, and that 0 rounds of motion leave the whole offset (a tiny step size).
"""
import numpy as np
import pytest

from coalesce_lite.recovery import displacement_recovery, recovery_summary


def test_rows_name_the_moved_part_and_the_offset_left():
    rows = displacement_recovery("mug", offsets=(0.02,), seeds=[0], rounds=2)
    assert [(r["part"], r["offset"]) for r in rows] == [("body", 0.02), ("handle", 0.02)]
    for r in rows:
        assert np.isclose(r["left_ratio"] * r["offset"], r["left"])
        assert r["objective_after"] <= r["objective_before"] + 0.05
    table = recovery_summary(rows)
    assert "| all | 0.02 | 2 |" in table


def test_a_negligible_step_leaves_the_whole_offset():
    rows = displacement_recovery("mug", offsets=(0.03,), seeds=[0], rounds=1,
                                 tto_options={"lr_transform": 1e-9, "lr_decoder": 1e-9})
    # the moved part's mean displacement relative to the other's is the offset itself
    assert all(abs(r["left"] - 0.03) < 1e-5 for r in rows)


@pytest.mark.parametrize("kwargs, message", [
    (dict(offsets=()), "offsets must be positive"),
    (dict(offsets=(0.0,)), "offsets must be positive"),
    (dict(offsets="x"), "offsets must be"),
    (dict(count=0), "count"),
    (dict(tto_options={"lr": 1}), "tto_options"),
])
def test_bad_arguments_are_value_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        displacement_recovery("mug", **kwargs)


def test_unknown_category():
    with pytest.raises(ValueError, match="category must be one of"):
        displacement_recovery("table")
