"""Quality measures: IoU, eroded-part occupancy, joint-volume probes, the two evaluations, connection."""
import math

import numpy as np
import pytest
import torch

import data_gen
from coalesce_lite import metrics, network_metrics
from coalesce_lite.nn.alignment import AlignmentNet
from coalesce_lite.nn.joint import JointSynthesisNet
from coalesce_lite.occupancy import contains


def test_iou_values_and_errors():
    assert metrics.iou([1, 1, 0, 0], [1, 0, 1, 0]) == pytest.approx(1 / 3)
    assert metrics.iou([False, False], [False, False]) == 1.0
    with pytest.raises(ValueError, match="same shape"):
        metrics.iou([True], [True, False])


@pytest.fixture(scope="module")
def mug_volume():
    s = data_gen.generate("mug", 0)
    return s, metrics.joint_volume_points(s.mesh, s.face_labels, s.part_names, resolution=64,
                                          max_points=None)


def test_joint_volume_points_are_voxel_centres_with_true_occupancy(mug_volume):
    s, jv = mug_volume
    assert jv.points.shape == (jv.n_voxels, 3) and jv.points.dtype == np.float32
    cell = (jv.points + 0.5) * 64 - 0.5                       # voxel centres sit on integers
    assert np.abs(cell - np.round(cell)).max() < 1e-4
    assert np.array_equal(jv.inside, contains(s.mesh, jv.points))
    # the joint volume holds both material and empty space, and eroded material is a strict subset
    assert 0.1 < jv.inside.mean() < 0.9
    assert not np.any(jv.eroded & ~jv.inside)
    assert 0 < jv.eroded.sum() < jv.inside.sum()


def test_eroded_occupancy_follows_the_distance_to_the_cut(mug_volume):
    """By the triangle inequality, the nearest surface point q of an inside point p has
    d(q) >= d(p) - |p - q| and d(q) <= d(p) + |p - q| (d: distance to the segmentation
    boundary): so p is eroded-part material when d(p) - |p - q| >= tau and is not when
    d(p) + |p - q| < tau, up to the surface sampling (0.01 margin)."""
    from scipy.spatial import cKDTree
    from coalesce_lite.surface import boundary_distance, sample_surface, segmentation_boundary
    s, _ = mug_volume
    rng = np.random.default_rng(0)
    p = rng.random((100000, 3)) - 0.5
    p = p[contains(s.mesh, p)]
    eroded = metrics.eroded_occupancy(s.mesh, s.face_labels, s.part_names, p, tau=0.05)
    d = boundary_distance(p, segmentation_boundary(s.mesh, s.face_labels))
    surf = sample_surface(s.mesh, s.face_labels, n=65536)
    gap, _ = cKDTree(surf.points).query(p)
    sure_kept, sure_cut = d - gap >= 0.06, d + gap < 0.04
    assert sure_kept.sum() > 100 and sure_cut.sum() > 50
    assert eroded[sure_kept].all() and not eroded[sure_cut].any()


def test_joint_volume_subset_is_seeded(mug_volume):
    s, jv = mug_volume
    a = metrics.joint_volume_points(s.mesh, s.face_labels, s.part_names, resolution=64, max_points=100, seed=3)
    b = metrics.joint_volume_points(s.mesh, s.face_labels, s.part_names, resolution=64, max_points=100, seed=3)
    assert len(a.points) == 100 and a.n_voxels == jv.n_voxels
    assert np.array_equal(a.points, b.points)
    with pytest.raises(ValueError, match="max_points"):
        metrics.joint_volume_points(s.mesh, s.face_labels, s.part_names, max_points=0)


class _Oracle(torch.nn.Module):
    """A 'network' that answers the true occupancy of one mesh: IoU must be 1."""

    def __init__(self, mesh, part_names):
        super().__init__()
        self.mesh, self.part_names = mesh, tuple(part_names)

    def forward(self, points, normals, present, queries):
        return torch.as_tensor(contains(self.mesh, queries[0].numpy()), dtype=torch.float32)[None]


def test_evaluate_joints_scores_an_oracle_one_and_the_eroded_baseline_lower(mugs):
    a = mugs.load(mugs.test_indices[0])
    import trimesh
    mesh = trimesh.Trimesh(a["vertices"], a["faces"], process=False)
    r = network_metrics.evaluate_joints(_Oracle(mesh, data_gen.PART_NAMES["mug"]), mugs, resolution=64,
                                progress=False)
    assert r["n_shapes"] == 1
    assert r["iou_network"] == 1.0 and r["iou_assembled"] == 1.0
    assert 0.0 < r["iou_eroded"] < 1.0


def test_evaluate_joints_refuses_a_model_of_another_category(chairs):
    net = JointSynthesisNet("mug", "lite", seed=0)
    with pytest.raises(ValueError, match="parts"):
        network_metrics.evaluate_joints(net, chairs, progress=False)


def test_evaluate_alignment_reports_model_and_baseline(mugs):
    net = AlignmentNet("mug", "lite", seed=0)
    r = network_metrics.evaluate_alignment(net, mugs, progress=False)
    assert r["n_shapes"] == 1 and r["n_parts"] == 2
    for key in ("translation_error", "scale_error", "baseline_translation_error", "baseline_scale_error"):
        assert np.isfinite(r[key]) and r[key] >= 0
    assert set(r["per_part"]) == {"body", "handle"}


def test_evaluate_alignment_with_parts_taken_away(chairs):
    net = AlignmentNet("chair", "lite", seed=0)
    whole = network_metrics.evaluate_alignment(net, chairs, progress=False)
    backless = network_metrics.evaluate_alignment(net, chairs, progress=False, drop={"back": 1.0})
    assert "back" in whole["per_part"] and "back" not in backless["per_part"]
    assert backless["n_parts"] == whole["n_parts"] - whole["n_shapes"]        # every test chair has a back
    # re-framed to a smaller box: the same parts, other targets, so other errors
    assert backless["per_part"]["seat"]["translation_error"] != whole["per_part"]["seat"]["translation_error"]


def test_cli_evaluate_writes_json(tmp_path, mugs, capsys):
    import json
    from coalesce_lite.checkpoint import save_checkpoint
    from coalesce_lite.cli import main
    net = AlignmentNet("mug", "lite", seed=0)
    path = save_checkpoint(tmp_path / "a.pt", net, metadata={
        "kind": "alignment", "category": "mug", "part_names": ["body", "handle"], "config": "lite"})
    out = tmp_path / "res" / "alignment.json"
    assert main(["evaluate", "alignment", "--data", str(mugs.folder), "--model", str(path),
                 "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads(out.read_text())
    assert printed["n_parts"] == 2 and saved["translation_error"] == printed["translation_error"]
    # a joints checkpoint is refused as an alignment model, with the reason
    joint = save_checkpoint(tmp_path / "j.pt", JointSynthesisNet("mug", seed=0), metadata={
        "kind": "joints", "category": "mug", "part_names": ["body", "handle"], "config": "lite"})
    assert main(["evaluate", "alignment", "--data", str(mugs.folder), "--model", str(joint)]) == 2
    assert "kind 'joints', expected 'alignment'" in capsys.readouterr().err


# ----------------------------------------------------------------------------- connection: pieces, joined, reach

def _tube(z0, z1, sections=32, bottom=False, top=False, radius=0.1, rings=5):
    """A surface of revolution about z: the side at ``radius`` from z0 to z1, closed at the ends asked for.

    An open end is one boundary loop of ``sections`` vertices; normals point outward.
    """
    import trimesh
    profile = [[radius, z] for z in np.linspace(z0, z1, rings)]
    profile = ([[0.0, z0]] if bottom else []) + profile + ([[0.0, z1]] if top else [])
    return trimesh.creation.revolve(np.array(profile), sections=sections)


def _surface_distances(parts, joint):
    """Reference: closest_point distances of every loop vertex, per part."""
    import trimesh
    from coalesce_lite import boundary_loops
    fresh = trimesh.Trimesh(joint.vertices, joint.faces, process=False)
    return {k: trimesh.proximity.closest_point(fresh, p.vertices[np.concatenate(boundary_loops(p))])[1]
            for k, p in parts.items()}


def test_loop_reach_counts_the_loops_a_joint_touches():
    import trimesh
    tube = _tube(-0.1, 0.1)                                   # open at both ends: two loops of 32 vertices
    far = tube.copy().apply_translation([10.0, 0, 0])
    # a large box whose top face runs through the tube's upper rim; its vertices are ~2.8 away from the rim
    joint = trimesh.creation.box(bounds=[[-2.0, -2.0, -3.9], [2.0, 2.0, 0.1]])
    reach = metrics.loop_reach({"body": tube, "handle": far}, joint)
    assert reach == {"body": 0.5, "handle": 0.0}              # the surface, not the vertices, counts
    # the lower rim is 0.2 below the top face (inside the box, 1.9 from its sides)
    assert metrics.loop_reach({"body": tube}, joint, threshold=0.21) == {"body": 1.0}
    assert metrics.loop_reach({"body": tube}, joint, threshold=1e-9) == {"body": 0.5}   # on the face: 0 up to rounding
    named = metrics.loop_reach({"body": tube}, joint, names=("body", "handle"))
    assert list(named) == ["body", "handle"] and named["body"] == 0.5 and math.isnan(named["handle"])
    closed = _tube(-0.1, 0.1, bottom=True, top=True)          # no open boundary: nothing to reach
    assert math.isnan(metrics.loop_reach({"body": closed}, joint)["body"])


def test_loop_reach_equals_thresholded_surface_distances():
    """Exact: the KD-tree shortcut gives what closest_point on every loop vertex gives."""
    parts = {"a": _tube(-0.3, -0.1, bottom=True), "b": _tube(0.1, 0.3, top=True, sections=20)}
    joint = _tube(-0.13, 0.108, sections=7, bottom=True, top=True, radius=0.097, rings=3)   # coarse, off the rims
    distances = _surface_distances(parts, joint)
    for threshold in (0.0, 0.004, 0.01, 0.02, 0.05):
        want = {k: float(np.mean(d <= threshold)) for k, d in distances.items()}
        assert metrics.loop_reach(parts, joint, threshold) == want, threshold
    assert 0.0 < metrics.loop_reach(parts, joint, 0.01)["b"] < 1.0   # the threshold cuts through a loop


def test_two_tubes_stitched_are_joined_and_a_capped_one_is_not():
    from coalesce_lite.stitching import stitch
    a, b = _tube(-0.3, -0.1, bottom=True), _tube(0.1, 0.3, top=True)
    joint = _tube(-0.15, 0.15, sections=48, bottom=True, top=True)   # overlaps both open ends
    out = stitch({"a": a, "b": b}, joint)
    assert out.caps == [] and out.seams == {"a": [0], "b": [0]}
    assert metrics.piece_count(out.mesh) == 1 == out.mesh.body_count and out.mesh.is_watertight
    assert metrics.is_joined(out.mesh, out.seams, ["a", "b"])
    # b moved out of the joint's reach: its loop is capped and b is a closed piece of its own
    away = stitch({"a": a, "b": b.copy().apply_translation([0, 0, 1.0])}, joint)
    assert away.seams == {"a": [0], "b": []} and away.caps == ["part 'b', loop 0 (32 vertices)"]
    assert away.mesh.is_watertight and metrics.piece_count(away.mesh) == 2
    assert not metrics.is_joined(away.mesh, away.seams, {"a": a, "b": b})


def test_piece_count_welds_coincident_vertices_but_not_point_contacts():
    import trimesh
    a = trimesh.creation.box()
    b = trimesh.creation.box().apply_translation([1.0, 0, 0])      # shares a face plane and 4 corners with a
    apart = trimesh.creation.box().apply_translation([3.0, 0, 0])
    corner = trimesh.creation.box().apply_translation([1.0, 1.0, 1.0])   # touches a at one corner only
    glue = trimesh.util.concatenate
    assert glue([a, b]).body_count == 2 and metrics.piece_count(glue([a, b])) == 1     # unwelded, coincident
    assert metrics.piece_count(glue([a, apart])) == 2
    assert metrics.piece_count(glue([a, corner])) == 2                 # a point contact is no join
    # one box as six separate quads (24 vertices, none shared): one piece once welded
    quads = trimesh.Trimesh(a.vertices[a.faces].reshape(-1, 3), np.arange(36).reshape(-1, 3), process=False)
    assert quads.body_count == 12 and metrics.piece_count(quads) == 1
    unused = trimesh.Trimesh(np.vstack([a.vertices, [[5.0, 5, 5]]]), a.faces, process=False)
    assert unused.body_count == 2 and metrics.piece_count(unused) == 1  # an unreferenced vertex is no piece
    assert metrics.piece_count(trimesh.Trimesh()) == 0


def test_is_joined_needs_one_piece_and_a_seam_on_every_part():
    import trimesh
    box = trimesh.creation.box()
    two = trimesh.util.concatenate([box, box.copy().apply_translation([3.0, 0, 0])])
    assert metrics.is_joined(box, {"a": [0, 2], "b": 1}, ["a", "b"])
    assert not metrics.is_joined(box, {"a": [0], "b": []}, ["a", "b"])      # one piece, but b only capped
    assert not metrics.is_joined(box, {"a": [0]}, ["a", "b"])               # b missing: no seam either
    assert not metrics.is_joined(two, {"a": [0], "b": [0]}, ["a", "b"])     # seams, but two pieces


def test_connection_measures_refuse_bad_input():
    import trimesh
    box = trimesh.creation.box()
    tube = _tube(-0.1, 0.1)
    with pytest.raises(ValueError, match="joint_mesh is empty"):
        metrics.loop_reach({"body": tube}, trimesh.Trimesh())
    with pytest.raises(ValueError, match="joint_mesh must be a trimesh.Trimesh"):
        metrics.loop_reach({"body": tube}, None)
    with pytest.raises(ValueError, match="threshold must be a finite number >= 0"):
        metrics.loop_reach({"body": tube}, box, threshold=-0.01)
    with pytest.raises(ValueError, match="threshold"):
        metrics.loop_reach({"body": tube}, box, threshold=float("nan"))
    with pytest.raises(ValueError, match=r"unknown part\(s\) \['seat'\]"):
        metrics.loop_reach({"seat": tube}, box, names=("body", "handle"))
    with pytest.raises(ValueError, match="part 'body' is empty"):
        metrics.loop_reach({"body": trimesh.Trimesh()}, box)
    with pytest.raises(ValueError, match="non-empty dict"):
        metrics.loop_reach({}, box)
    with pytest.raises(ValueError, match="mesh is empty"):
        metrics.is_joined(trimesh.Trimesh(), {}, ["a"])
    with pytest.raises(ValueError, match=r"unknown part\(s\) \['c'\]"):
        metrics.is_joined(box, {"c": [0]}, ["a", "b"])
    with pytest.raises(ValueError, match="parts is empty"):
        metrics.is_joined(box, {}, [])
    with pytest.raises(ValueError, match="seams must be a dict"):
        metrics.is_joined(box, [0], ["a"])
    with pytest.raises(ValueError, match="count >= 0"):
        metrics.is_joined(box, {"a": -1}, ["a"])
    with pytest.raises(ValueError, match="mesh must be a trimesh.Trimesh"):
        metrics.piece_count("box")
