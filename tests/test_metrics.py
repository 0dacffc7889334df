"""Quality measures: IoU, eroded-part occupancy, joint-volume probes and the two evaluations."""
import numpy as np
import pytest
import torch

import data_gen
from coalesce_lite import metrics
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
    r = metrics.evaluate_joints(_Oracle(mesh, data_gen.PART_NAMES["mug"]), mugs, resolution=64,
                                progress=False)
    assert r["n_shapes"] == 1
    assert r["iou_network"] == 1.0 and r["iou_assembled"] == 1.0
    assert 0.0 < r["iou_eroded"] < 1.0


def test_evaluate_joints_refuses_a_model_of_another_category(chairs):
    net = JointSynthesisNet("mug", "lite", seed=0)
    with pytest.raises(ValueError, match="parts"):
        metrics.evaluate_joints(net, chairs, progress=False)


def test_evaluate_alignment_reports_model_and_baseline(mugs):
    net = AlignmentNet("mug", "lite", seed=0)
    r = metrics.evaluate_alignment(net, mugs, progress=False)
    assert r["n_shapes"] == 1 and r["n_parts"] == 2
    for key in ("translation_error", "scale_error", "baseline_translation_error", "baseline_scale_error"):
        assert np.isfinite(r[key]) and r[key] >= 0
    assert set(r["per_part"]) == {"body", "handle"}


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
