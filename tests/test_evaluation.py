"""Tests of the evaluation protocols (coalesce_lite.evaluation): inputs, one small run, the files."""
import dataclasses
import math

import numpy as np
import pytest
import trimesh

from coalesce_lite import evaluation as ev
from coalesce_lite.evaluation import (METHODS, evaluate_protocol, protocol_input, read_rows, sine_warp,
                                      write_results)

# 2 of the 10 rotated dodecahedra per light field descriptor: 5x fewer silhouettes to render
SMALL = dict(tto_rounds=2, resolution=64, progress=False, n_lfd_rotations=2)


# ----------------------------------------------------------------------------- protocol inputs

def test_held_out_seeds_are_test_shapes():
    seeds = ev.held_out_seeds(4)
    assert seeds == [4, 9, 14, 19]
    assert all(s % 5 == 4 for s in seeds)


def test_gt_input_is_the_shape_untouched():
    inp = protocol_input("mug", 4, "gt")
    assert inp.ground_truth is inp.shape.mesh
    assert inp.params == {}
    assert sorted(inp.parts) == sorted(inp.shape.present_parts) == sorted(inp.originals)
    for name, part in inp.originals.items():
        truth = inp.shape.part_mesh(name)
        assert np.array_equal(part.vertices, truth.vertices) and np.array_equal(part.faces, truth.faces)
    # every eroded vertex lies on the shape's surface (erosion only cuts)
    verts = np.concatenate([m.vertices for m in inp.parts.values()])
    _, distance, _ = trimesh.proximity.closest_point(inp.shape.mesh, verts[::25])
    assert distance.max() < 1e-9


def test_inputs_are_deterministic():
    for protocol in ("sine", "jitter"):
        a, b = protocol_input("mug", 4, protocol, seed=3), protocol_input("mug", 4, protocol, seed=3)
        for name in a.parts:
            assert np.array_equal(a.parts[name].vertices, b.parts[name].vertices)
        assert np.array_equal(a.ground_truth.vertices, b.ground_truth.vertices)
    # another protocol seed or another shape draws another phase
    phase = protocol_input("mug", 4, "sine", seed=3).params["phase"]
    assert phase != protocol_input("mug", 4, "sine", seed=4).params["phase"]
    assert phase != protocol_input("mug", 9, "sine", seed=3).params["phase"]


def test_sine_moves_vertices_in_y_only_by_at_most_the_amplitude():
    plain = protocol_input("mug", 4, "gt")
    inp = protocol_input("mug", 4, "sine")
    f = inp.params["phase"]
    assert -math.pi <= f <= math.pi
    pairs = [(plain.parts[k], inp.parts[k]) for k in plain.parts] + [(plain.shape.mesh, inp.ground_truth)]
    pairs += [(plain.originals[k], inp.originals[k]) for k in plain.originals]
    largest = 0.0
    for before, after in pairs:
        n = len(before.vertices)
        old, new = np.asarray(before.vertices), np.asarray(after.vertices)[:n]
        assert np.array_equal(old[:, [0, 2]], new[:, [0, 2]])
        dy = new[:, 1] - old[:, 1]
        assert np.abs(dy).max() <= 0.02 + 1e-12
        assert np.allclose(dy, 0.02 * np.sin(4 * np.pi * old[:, 2] + f), atol=1e-12)
        # the added vertices are warped too, and lie within 0.02 in y of the unwarped surface
        extra = np.asarray(after.vertices)[n:]
        back = extra.copy()
        back[:, 1] -= 0.02 * np.sin(4 * np.pi * extra[:, 2] + f)
        if len(extra):
            _, distance, _ = trimesh.proximity.closest_point(before, back[::50])
            assert distance.max() < 1e-9
        largest = max(largest, np.abs(dy).max())
    assert largest > 0.019                        # measured 0.0200: the warp does move the shape
    assert inp.ground_truth.is_watertight         # the edge splitting adds no cracks


def test_sine_warp_splits_long_edges_conformingly():
    box = trimesh.creation.box()                  # z from -0.5 to 0.5 in one edge
    warped = sine_warp(box, 0.3)
    edges = warped.vertices[warped.edges_unique]
    assert np.abs(edges[:, 0, 2] - edges[:, 1, 2]).max() <= ev.SINE_MAX_DZ
    assert warped.is_watertight and warped.is_winding_consistent
    flat = sine_warp(box, 0.3, amplitude=0.0)     # splitting alone leaves the surface as it was
    assert flat.area == pytest.approx(box.area, rel=1e-12)
    assert flat.volume == pytest.approx(box.volume, rel=1e-12)
    # the vertices move by the sine of their own z, new ones included
    z = flat.vertices[:, 2]
    assert np.allclose(warped.vertices[:, 1] - flat.vertices[:, 1], 0.02 * np.sin(4 * np.pi * z + 0.3))


def test_jitter_keeps_relative_placement_and_leaves_the_truth():
    plain = protocol_input("mug", 4, "gt")
    inp = protocol_input("mug", 4, "jitter", seed=1)
    s, t = inp.params["scale"], inp.params["translation"]
    assert 0.9 <= s <= 1.1 and np.all(np.abs(t) <= 0.04)
    assert abs(s - 1.0) > 1e-3 and np.abs(t).max() > 1e-3      # it does move the parts
    assert inp.ground_truth is inp.shape.mesh
    old = np.concatenate([plain.parts[k].vertices for k in plain.parts] +
                         [plain.originals[k].vertices for k in plain.originals])
    new = np.concatenate([inp.parts[k].vertices for k in plain.parts] +
                         [inp.originals[k].vertices for k in plain.originals])
    # one similarity for every part: new = s * old + t, fitted by least squares
    A = np.c_[old.reshape(-1, 1), np.tile(np.eye(3), (len(old), 1))]
    coef, *_ = np.linalg.lstsq(A, new.reshape(-1), rcond=None)
    assert coef[0] == pytest.approx(s, abs=1e-12) and np.allclose(coef[1:], t, atol=1e-12)
    assert np.abs(A @ coef - new.reshape(-1)).max() < 1e-12


# ----------------------------------------------------------------------------- one small evaluation

@pytest.fixture(scope="module")
def mug_gt():
    return evaluate_protocol("mug", "gt", count=1, **SMALL)


def test_rows_for_every_method_with_finite_values(mug_gt):
    assert mug_gt.methods == list(METHODS)
    assert [r["method"] for r in mug_gt.rows] == list(METHODS)
    for row in mug_gt.rows:
        assert row["shape_seed"] == 4 and row["category"] == "mug" and row["protocol"] == "gt"
        for col in ("chamfer_x1e3", "lfd", "seconds_chamfer", "seconds_lfd"):
            assert np.isfinite(row[col]) and row[col] >= 0, (row["method"], col)
        has_joint = row["method"] in ("before_opt", "after_opt", "stitched", "stitched_no_tto")
        assert np.isfinite(row["joint_gap"]) == has_joint
    assert set(mug_gt.means) == set(METHODS)


def test_rows_carry_the_connection_measures(mug_gt):
    """pieces for all; joined for the stitched methods only; reach of the raw joint where there is one."""
    assert {"pieces", "joined", "reach", "reach_body", "reach_handle", "reach_seat"} <= set(ev.COLUMNS)
    assert ev.REACH_COLUMNS == ("reach_back", "reach_seat", "reach_leg", "reach_arm", "reach_body",
                                "reach_handle")
    by = {r["method"]: r for r in mug_gt.rows}
    for method, row in by.items():
        assert isinstance(row["pieces"], int) and row["pieces"] >= 1
        stitched = method in ("stitched", "stitched_no_tto")
        assert isinstance(row["joined"], bool) if stitched else math.isnan(row["joined"]), method
        has_joint = method in ("before_opt", "after_opt", "stitched", "stitched_no_tto")
        for label in ("body", "handle"):
            value = row[f"reach_{label}"]
            assert (0.0 <= value <= 1.0) if has_joint else math.isnan(value), (method, label)
        assert all(math.isnan(row[f"reach_{label}"]) for label in ("back", "seat", "leg", "arm"))
        if has_joint:
            assert row["reach"] == pytest.approx((row["reach_body"] + row["reach_handle"]) / 2)
            assert row["reach_body"] == by["before_opt"]["reach_body"]    # one raw joint under gt
    # joined is one piece joined by seams: never joined when the mesh is in several pieces
    for method in ("stitched", "stitched_no_tto"):
        assert not by[method]["joined"] or by[method]["pieces"] == 1
    assert by["naive"]["pieces"] == 1                                   # the un-eroded mug: one piece
    assert mug_gt.means["stitched"]["joined"] in (0.0, 1.0)


def test_connection_of_one_assembly():
    from coalesce_lite.assembly import assemble
    inp = protocol_input("mug", 4, "gt")
    result = assemble(inp.parts, "mug", align=False, tto_rounds=0, resolution=64)
    conn = ev.connection(result, "mug")
    assert set(conn) == {"pieces", "joined", "seams", "reach", *ev.REACH_COLUMNS}
    assert conn["seams"] == {k: len(v) for k, v in result.stitch.seams.items()}
    assert conn["joined"] == (conn["pieces"] == 1 and all(conn["seams"].values()))
    assert math.isnan(conn["reach_leg"]) and 0.0 < conn["reach_body"] <= 1.0
    with pytest.raises(ValueError, match="category"):
        ev.connection(result, "table")


def test_stitched_beats_the_eroded_parts(mug_gt):
    by = {r["method"]: r for r in mug_gt.rows}
    # measured on mug 4: stitched 0.083, eroded 0.113 (ratio 0.73); margin 0.12
    assert by["stitched"]["chamfer_x1e3"] < 0.85 * by["eroded"]["chamfer_x1e3"]
    # the eroded parts are open, the stitched mesh is closed (measured True)
    assert not by["eroded"]["watertight"] and by["stitched"]["watertight"]
    # measured joint gap: 0.0003 stitched, 0.0046 before optimisation (15x); margin 7x
    assert by["stitched"]["joint_gap"] < 0.5 * by["before_opt"]["joint_gap"]
    # at the ground-truth placement the un-eroded parts are the ground truth itself
    assert by["naive"]["chamfer_x1e3"] == 0.0 and by["naive"]["lfd"] == 0.0


def test_csv_and_markdown_round_trip(mug_gt, tmp_path):
    csv_path, md_path = write_results(mug_gt, tmp_path / "results")
    assert csv_path.name == "mug_gt.csv" and md_path.name == "mug_gt.md"
    rows = read_rows(csv_path)
    assert len(rows) == len(mug_gt.rows)
    for got, want in zip(rows, mug_gt.rows):
        for key, value in want.items():
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(got[key])
            else:
                assert got[key] == value, key
    text = md_path.read_text()
    assert text.splitlines()[0] == "`coalesce-lite evaluate --category mug --protocol gt --count 1 --no-baselines`"
    assert "tto_rounds=2" in text and "n_lfd_rotations=2" in text     # non-default settings are stated
    # the main table (header + a row per method) and the reach table (header + 2 rows)
    assert sum(line.startswith("| ") for line in text.splitlines()) == 1 + len(METHODS) + 3
    assert f"{mug_gt.means['stitched']['chamfer_x1e3']:.3f}" in text
    assert "| pieces | joined | reach | joint gap |" in text and "Watertight is not joined" in text
    assert "| raw joint of | body (n=1) | handle (n=1) |" in text
    assert f"| {mug_gt.means['stitched']['reach_handle']:.2f} |" in text
    assert not list((tmp_path / "results").glob(".*"))         # no temporary files left


def test_jitter_aligns_and_takes_extra_methods():
    calls = []

    def truth(parts, originals, inp):
        calls.append((sorted(parts), sorted(originals)))
        # the method's placement, not the jittered input: aligned parts differ from inp.parts
        # (compared by centroid: the assembled body lost the slivers that erosion cut off it)
        assert not np.allclose(parts["body"].vertices.mean(axis=0), inp.parts["body"].vertices.mean(axis=0))
        return inp.ground_truth

    result = evaluate_protocol("mug", "jitter", count=1, methods={"truth": truth}, **SMALL)
    by = {r["method"]: r for r in result.rows}
    assert calls == [(["body", "handle"], ["body", "handle"])] and result.methods == list(METHODS) + ["truth"]
    assert by["truth"]["chamfer_x1e3"] == 0.0 and by["truth"]["lfd"] == 0.0
    # measured: naive 0.26 (moved by the method's transforms), eroded 0.87 (left jittered); margin 2x
    assert by["naive"]["chamfer_x1e3"] < 0.6 * by["eroded"]["chamfer_x1e3"]
    assert not any(w.startswith("alignment skipped") for w in result.warnings[4])


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("kwargs, word", [
    (dict(category="table", protocol="gt"), "category"),
    (dict(category="mug", protocol="rotate"), "protocol"),
    (dict(category="mug", protocol="gt", count=0), "count"),
    (dict(category="mug", protocol="gt", methods={"eroded": lambda p, o, i: None}), "methods"),
    (dict(category="mug", protocol="gt", methods={"x": 3}), "methods"),
    (dict(category="mug", protocol="gt", family="teapot"), "family"),
    (dict(category="mug", protocol="gt", n_lfd_rotations=0), "n_lfd_rotations"),
])
def test_bad_input_is_named(kwargs, word):
    with pytest.raises(ValueError, match=word):
        evaluate_protocol(progress=False, **kwargs)


def test_bad_protocol_input_and_result_are_named(tmp_path):
    with pytest.raises(ValueError, match="protocol"):
        protocol_input("mug", 4, "twist")
    with pytest.raises(ValueError, match="category"):
        protocol_input("plane", 4, "gt")
    with pytest.raises(ValueError, match="EvaluationResult"):
        write_results({"rows": []}, tmp_path)
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    # a CSV from before the connection measures still reads, the new columns NaN
    (tmp_path / "old.csv").write_text(",".join(ev.LEGACY_COLUMNS) + "\n"
                                      "mug,gt,4,stitched,0.1,0.2,true,true,3,0.001,1.0,0.1,0.2\n")
    (old,) = read_rows(tmp_path / "old.csv")
    assert old["pieces"] == 3 and old["watertight"] is True and old["joint_gap"] == 0.001
    assert math.isnan(old["joined"]) and math.isnan(old["reach"]) and math.isnan(old["reach_body"])
    with pytest.raises(ValueError, match="not an evaluation CSV"):
        read_rows(tmp_path / "other.csv")


def test_cli_evaluate_protocol_argument_errors(tmp_path, capsys):
    """`coalesce-lite evaluate --protocol` refuses mixed or missing arguments before any work."""
    from coalesce_lite.cli import main
    for args, message in ((["evaluate", "--protocol", "gt"], "needs --category"),
                          (["evaluate", "joints", "--protocol", "gt", "--category", "mug"], "leave out the kind"),
                          (["evaluate", "--category", "mug"], "needs a kind"),
                          (["evaluate", "--category", "mug", "--protocol", "gt", "--mirror"], "apply to evaluate alignment"),
                          (["evaluate", "--category", "mug", "--protocol", "gt", "--drop", "back=1"],
                           "apply to evaluate alignment"),
                          (["evaluate", "alignment", "--data", str(tmp_path), "--distinct-samples"],
                           "applies to --protocol"),
                          (["evaluate", "--category", "mug", "--protocol", "gt", "--count", "0",
                            "--results", str(tmp_path / "r")], "count")):
        assert main(args) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_mixed_protocol_takes_parts_of_different_objects(tmp_path):
    inp = protocol_input("chair", 4, "mixed")
    sources = inp.params["sources"]
    assert [sources[k] for k in ("back", "seat", "leg")] == [4, 9, 14] and inp.ground_truth is None
    assert len(set(sources.values())) == len(sources) and all(s % 5 == 4 for s in sources.values())
    result = evaluate_protocol("mug", "mixed", count=1, **SMALL)
    by = {r["method"]: r for r in result.rows}
    assert all(math.isnan(r["chamfer_x1e3"]) and math.isnan(r["lfd"]) for r in result.rows)
    assert by["stitched"]["watertight"] and math.isfinite(by["stitched"]["joint_gap"])
    assert isinstance(by["stitched"]["joined"], bool) and math.isfinite(by["stitched"]["reach_handle"])
    assert not any(w.startswith("alignment skipped") for w in result.warnings[4])
    png = ev.render_stitched(result, tmp_path)
    assert png.name == "mug_mixed.png" and png.stat().st_size > 1000
    assert "Parts from different objects" in ev._markdown(result)


def test_a_family_of_designs_is_evaluated_under_its_own_name(tmp_path):
    """--family: test shapes of one design family, results in <category>-<family>_<protocol>.*"""
    import data_gen

    inp = protocol_input("chair", 4, "gt", family="stool")
    assert inp.shape.family == "stool"
    assert np.array_equal(inp.ground_truth.vertices, data_gen.generate("chair", 4, family="stool").mesh.vertices)
    mixed = protocol_input("mug", 4, "mixed", family="bowl")
    assert mixed.params["sources"] == ev.mixed_sources("mug", 4, "bowl") == {"body": 4, "handle": 9}
    result = evaluate_protocol("mug", "gt", count=1, family="top_handle", **SMALL)
    assert result.family == "top_handle" and "--family top_handle" in result.command
    assert result.settings["training_density"] and "--distinct-samples" not in result.command
    distinct = dataclasses.replace(result, settings={**result.settings, "training_density": False})
    assert "--distinct-samples" in distinct.command                  # the flag that reproduces it
    csv_path, md_path = write_results(result, tmp_path)
    assert csv_path.name == "mug-top_handle_gt.csv" and "of the family `top_handle`" in md_path.read_text()
    assert {r["method"] for r in read_rows(csv_path)} == set(result.methods)


def test_connection_table_counts_pieces_and_joins(mug_gt):
    rows = [dict(r) for r in mug_gt.rows]
    line = ev.connection_table({("mug", "gt"): rows}).splitlines()[2]
    stitched = next(r for r in rows if r["method"] == "stitched")
    assert line.startswith(f"| mug | gt | 1 | {int(stitched['pieces'] == 1)} | {int(stitched['joined'] is True)} |")
    assert f"handle {stitched['reach_handle']:.2f}" in line
    two_pieces = [{**r, "pieces": 2, "joined": False} for r in rows]
    assert "| mug | gt | 1 | 0 | 0 | 2.0 |" in ev.connection_table({("mug", "gt"): two_pieces})
    with pytest.raises(ValueError, match="no 'stitched' rows"):
        ev.connection_table({("mug", "gt"): [r for r in rows if r["method"] != "stitched"]})
