"""assemble(): the public entry point, on held-out shapes (generator seed % 5 == 4) with the shipped networks.

Small settings throughout (resolution 64, 2-3 TTO rounds): about 1-3 s per assemble() here.
The shipped networks may be retrained, so the thresholds are loose multiples of what was measured.
"""
import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree

import data_gen
from coalesce_lite import boundary_loops, erode
from coalesce_lite.erosion import drop_fragments
from coalesce_lite.assembly import ASSEMBLY_STAGES, assemble, part_points
from coalesce_lite.pretrained import load_pretrained

SMALL = dict(resolution=64, tto_rounds=2)


def _eroded(category, seed):
    shape = data_gen.generate(category, seed)
    return erode(shape.mesh, shape.face_labels, shape.part_names)


@pytest.fixture(scope="module")
def mug4():
    return _eroded("mug", 4)


@pytest.fixture(scope="module")
def mug9():
    return _eroded("mug", 9)


@pytest.fixture(scope="module")
def own_mug(mug4):
    return assemble(mug4, "mug", align=False, **SMALL), assemble(mug4, "mug", align=False, **SMALL)


def _loop_gap(result):
    """Distances from the handle's open-boundary vertices to the nearest body vertex."""
    body, handle = result.parts["body"], result.parts["handle"]
    d, _ = cKDTree(np.asarray(body.vertices)).query(np.asarray(handle.vertices))
    return d[np.concatenate(boundary_loops(handle))]


def test_part_points_sorted_toward_the_cut(mug4):
    handle = mug4["handle"]
    p, n, d = part_points(handle, 2048, seed=0)
    assert p.shape == n.shape == (2048, 3) and p.dtype == np.float32
    assert np.all(np.diff(d) >= 0)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    # the erosion cut is the open boundary: the nearest points lie on it (measured 6e-4 and 0.24)
    assert d[0] < 0.005 and d[-1] > 0.05
    again = part_points(handle, 2048, seed=0)
    assert np.array_equal(p, again[0])


def test_part_points_repeat_samples_at_the_training_density(mug4):
    handle = mug4["handle"]
    p, n, d = part_points(handle, 2048, seed=0, distinct=500)
    assert p.shape == (2048, 3) and len(np.unique(p, axis=0)) <= 500
    assert np.all(np.diff(d) >= 0)
    # as many distinct samples as points, or more: the plain sampling, bit for bit
    assert np.array_equal(part_points(handle, 2048, seed=0, distinct=5000)[0],
                          part_points(handle, 2048, seed=0)[0])
    with pytest.raises(ValueError, match="distinct"):
        part_points(handle, 2048, distinct=0)


def test_part_clouds_sample_each_part_at_the_training_density(mug4):
    from coalesce_lite.assembly import part_clouds
    from coalesce_lite.settings import KEPT_AREA, N_SURFACE
    names = ["body", "handle"]
    plain = part_clouds(mug4, names, 0)[0]
    dense = part_clouds(mug4, names, 0, kept=KEPT_AREA["mug"])[0]
    share = mug4["handle"].area / (mug4["handle"].area + mug4["body"].area)
    distinct = N_SURFACE * KEPT_AREA["mug"] * share         # the handle's samples in the training data
    assert distinct < 2048                                  # measured: 1875
    assert len(np.unique(plain[1], axis=0)) == 2048
    assert len(np.unique(dense[1], axis=0)) <= round(distinct)
    assert np.array_equal(dense[0], plain[0])               # the body has more than 2048: unchanged
    for bad in (0, 1.5, True, "mug"):
        with pytest.raises(ValueError, match="kept"):
            part_clouds(mug4, names, 0, kept=bad)
    # a handle given 1000 times too large: with its scale in the assembled shape (what assemble
    # passes, the alignment network's first placement) it gets the density it has in place
    big = {"body": mug4["body"], "handle": mug4["handle"].copy().apply_scale(1000.0)}
    plain_big = part_clouds(big, names, 0, kept=KEPT_AREA["mug"])[0]
    scaled = part_clouds(big, names, 0, kept=KEPT_AREA["mug"], scale=[1.0, 1e-3])[0]
    assert len(np.unique(scaled[1], axis=0)) == len(np.unique(dense[1], axis=0))
    assert len(np.unique(plain_big[0], axis=0)) <= 32                # the body, crowded out: the floor
    for bad in ([1.0], [1.0, 0.0], [1.0, np.nan]):
        with pytest.raises(ValueError, match="scale"):
            part_clouds(mug4, names, 0, kept=KEPT_AREA["mug"], scale=bad)


def test_part_clouds_return_the_distances_to_the_open_boundaries_when_asked(mug4):
    from coalesce_lite.assembly import part_clouds
    names = ["body", "handle"]
    only_body = {"body": mug4["body"]}
    plain = part_clouds(only_body, names, 0)
    *same, distance = part_clouds(only_body, names, 0, distances=True)
    assert len(plain) == 4 and all(np.array_equal(a, b) for a, b in zip(plain, same))
    assert distance.shape == (2, 2048) and np.all(np.diff(distance[0]) >= 0) and distance[0, 0] >= 0
    assert np.isinf(distance[1]).all()                      # the absent handle
    expected = part_points(mug4["body"], 2048, seed=[0, 0])[2]
    np.testing.assert_array_equal(distance[0], expected)


def test_training_density_can_be_turned_off(mug4):
    dense = assemble(mug4, "mug", resolution=64, tto_rounds=0)
    distinct = assemble(mug4, "mug", resolution=64, tto_rounds=0, training_density=False)
    # the handle's points differ, so the network places it a little differently
    assert dense.transforms["handle"]["scale"] != distinct.transforms["handle"]["scale"]
    with pytest.raises(ValueError, match="training_density"):
        assemble(mug4, "mug", training_density="yes")


def test_own_parts_unaligned(own_mug, mug4):
    result, again = own_mug
    names = list(mug4)
    # the parts' vertices, moved only by TTO, are in the final mesh (stitching keeps them), but
    # for the two slivers that erosion cut off mug 4's body (78 and 74 faces), dropped as debris
    debris = [w for w in result.warnings if "dropped as erosion debris" in w]
    assert len(debris) == 2 and all(w.startswith("part 'body': a piece of 7") for w in debris)
    tree = cKDTree(np.asarray(result.mesh.vertices))
    for name in names:
        tr = result.transforms[name]
        kept = drop_fragments(mug4[name])[0]
        assert len(kept.faces) == len(mug4[name].faces) - (152 if name == "body" else 0)
        moved = np.asarray(kept.vertices) * tr["scale"] + tr["translation"]
        assert tree.query(moved)[0].max() < 1e-9
        # 2 rounds move a part by about 2 * lr (measured |s - 1| <= 0.004, |t| <= 0.005)
        assert abs(tr["scale"] - 1) < 0.05 and np.abs(tr["translation"]).max() < 0.05
    # a joint was synthesised (measured 4424 and 4680 faces at 64^3, about 1100 after cutting)
    assert len(result.stages["raw_joint"].faces) > 500
    assert len(result.stages["optimized_joint"].faces) > 500
    assert len(result.joint_mesh.faces) > 0
    assert set(result.stages) == {"aligned", "raw_joint", "optimized_joint", "stitched"}
    assert result.stages["stitched"] is result.mesh
    assert set(result.timings) == set(ASSEMBLY_STAGES) | {"total"}
    assert all(v >= 0 for v in result.timings.values())
    assert result.timings["total"] >= sum(result.timings[s] for s in ASSEMBLY_STAGES) - 1e-6
    assert any("alignment skipped" in w for w in result.warnings)
    # same input and seed: the same output, bit for bit
    assert np.array_equal(result.mesh.vertices, again.mesh.vertices)
    assert np.array_equal(result.mesh.faces, again.mesh.faces)
    assert result.warnings == again.warnings


def test_mixed_mugs_handle_placed_near_body(mug4, mug9):
    # body of mug 4, the handle of mug 9 given far too large and far away: alignment
    # normalises it and places it next to the body
    far = mug9["handle"].copy()
    far.apply_scale(1000.0)
    far.apply_translation([500.0, -300.0, 200.0])
    result = assemble({"body": mug4["body"], "handle": far}, "mug", align=True, resolution=64, tto_rounds=3)
    gap = _loop_gap(result)
    # measured at the ground-truth placement (mug 4): gap 0.067-0.084 (two erosions of tau = 0.05);
    # here 0.058-0.093, median 0.084 (other mixes: medians 0.054-0.099): not inside the body, not far
    assert gap.min() > 0.02
    assert np.median(gap) < 0.15
    # the handle of mug 9 is about 1.4 times the mug-4-sized handle: scale about 1.4e-3 here
    assert 0.5e-3 < result.transforms["handle"]["scale"] < 3e-3
    assert len(result.joint_mesh.faces) > 0
    assert np.abs(result.mesh.vertices).max() < 1.0


def test_far_part_is_normalised(mug4):
    # alignment sees normalised parts: a part 1000 times too large and far away gets the same place
    far = mug4["handle"].copy()
    far.apply_scale(1000.0)
    far.apply_translation([-400.0, 900.0, 50.0])
    near = assemble(mug4, "mug", resolution=64, tto_rounds=0)
    moved = assemble({"body": mug4["body"], "handle": far}, "mug", resolution=64, tto_rounds=0)
    a = np.asarray(near.stages["aligned"]["handle"].vertices)
    b = np.asarray(moved.stages["aligned"]["handle"].vertices)
    assert np.abs(a - b).max() < 1e-3          # float32 rounding of the big coordinates: measured 2.6e-8
    assert any("tto_rounds=0" in w for w in near.warnings)
    assert near.tto is None and near.stages["optimized_joint"] is near.stages["raw_joint"]


def test_placements_of_several_samplings_are_averaged(mug4):
    from coalesce_lite.assembly import _placement, part_clouds
    net = load_pretrained("alignment", "mug")[0]
    names = ["body", "handle"]
    first = part_clouds(mug4, names, 0)
    second = part_clouds(mug4, names, 0, draw=1)
    assert not np.array_equal(first[0], second[0])           # another sampling of the same parts
    assert np.array_equal(part_clouds(mug4, names, 0, draw=0)[0], first[0])
    one = [_placement(net, mug4, names, c[:2], c[2], 0, 1, True, "cpu") for c in (first, second)]
    scale, translation = _placement(net, mug4, names, first[:2], first[2], 0, 2, True, "cpu")
    assert np.allclose(scale, np.sqrt(one[0][0] * one[1][0]), rtol=1e-12)
    assert np.allclose(translation, (one[0][1] + one[1][1]) / 2, atol=1e-12)
    assert not np.allclose(one[0][0], one[1][0], rtol=1e-6)   # the network's answer moves with the sampling
    with pytest.raises(ValueError, match="align_samples"):
        assemble(mug4, "mug", align_samples=0)


def test_chair_from_three_chairs():
    seats, backs, legs = _eroded("chair", 4), _eroded("chair", 9), _eroded("chair", 14)
    parts = {"seat": seats["seat"], "back": backs["back"], "leg": legs["leg"]}   # no arms
    result = assemble(parts, "chair", **SMALL)
    assert set(result.transforms) == {"seat", "back", "leg"}
    assert set(result.stages["aligned"]) == {"seat", "back", "leg"}
    assert len(result.joint_mesh.faces) > 0
    n_part_faces = sum(len(m.faces) for m in parts.values())
    assert len(result.mesh.faces) > n_part_faces
    # placed inside the normalised frame (measured max |coordinate| 0.34)
    assert np.abs(result.mesh.vertices).max() < 1.0


def test_shipped_networks_unchanged(mug4):
    alignment, joints = load_pretrained("alignment", "mug")[0], load_pretrained("joints", "mug")[0]
    before = [{k: v.clone() for k, v in net.state_dict().items()} for net in (alignment, joints)]
    threads = torch.get_num_threads()
    assemble(mug4, "mug", model=(alignment, joints), **SMALL)
    for net, old in zip((alignment, joints), before):
        new = net.state_dict()
        assert set(new) == set(old)
        assert all(torch.equal(new[k], old[k]) for k in old)
    assert torch.get_num_threads() == threads        # restored


def _bad_mesh(kind, mug4):
    handle = mug4["handle"]
    if kind == "nan":
        v = np.asarray(handle.vertices).copy()
        v[3] = np.nan
        return trimesh.Trimesh(v, handle.faces, process=False)
    if kind == "inf":
        v = np.asarray(handle.vertices).copy()
        v[0, 1] = np.inf
        return trimesh.Trimesh(v, handle.faces, process=False)
    if kind == "no faces":
        return trimesh.Trimesh(handle.vertices, np.zeros((0, 3), dtype=np.int64), process=False)
    if kind == "not a mesh":
        return np.asarray(handle.vertices)
    raise AssertionError(kind)


@pytest.mark.parametrize("kind, message", [("nan", "NaN or infinite"), ("inf", "NaN or infinite"),
                                           ("no faces", "no faces"), ("not a mesh", "trimesh.Trimesh")])
def test_bad_part_mesh(mug4, kind, message):
    with pytest.raises(ValueError, match=message) as info:
        assemble({"body": mug4["body"], "handle": _bad_mesh(kind, mug4)}, "mug")
    assert "'handle'" in str(info.value)


def test_bad_input(mug4):
    with pytest.raises(ValueError, match="parts is empty"):
        assemble({}, "mug")
    with pytest.raises(ValueError, match="unknown part name.*'wing'"):
        assemble({"body": mug4["body"], "wing": mug4["handle"]}, "mug")
    with pytest.raises(ValueError, match="category"):
        assemble(mug4, "table")
    with pytest.raises(ValueError, match="dict"):
        assemble([mug4["body"]], "mug")
    big = mug4["handle"].copy()
    big.apply_scale(1000.0)
    with pytest.raises(ValueError, match="'handle'.*normalised frame"):
        assemble({"body": mug4["body"], "handle": big}, "mug", align=False)
    with pytest.raises(ValueError, match="tto_rounds"):
        assemble(mug4, "mug", tto_rounds=-1)
    with pytest.raises(ValueError, match="align_mirror must be True or False"):
        assemble(mug4, "mug", align_mirror=None)
    chair_nets = load_pretrained("alignment", "chair")[0], load_pretrained("joints", "chair")[0]
    with pytest.raises(ValueError, match="'chair' alignment network, but the parts are 'mug'"):
        assemble(mug4, "mug", model=chair_nets)
    mug_joints = load_pretrained("joints", "mug")[0]
    with pytest.raises(ValueError, match="model"):
        assemble(mug4, "mug", model=mug_joints)
    with pytest.raises(ValueError, match=r"model\[1\] is a 'chair' joints network, but the parts are 'mug'"):
        assemble(mug4, "mug", model=(load_pretrained("alignment", "mug")[0], chair_nets[1]))


def test_parts_from_pieces_and_loop_gaps(mug4, own_mug):
    from coalesce_lite.assembly import loop_gaps, parts_from
    parts = parts_from("mug", {"body": 4, "handle": 9})
    assert sorted(parts) == ["body", "handle"]
    assert np.array_equal(parts["body"].vertices, mug4["body"].vertices)      # body of mug 4, as eroded there
    with pytest.raises(ValueError, match="unknown part name 'seat'"):
        parts_from("mug", {"seat": 4})
    with pytest.raises(ValueError, match="has no 'arm'"):
        parts_from("chair", {"arm": 19})                                      # chair 19 has no arms
    with pytest.raises(ValueError, match="non-empty dict"):
        parts_from("mug", {})
    result, _ = own_mug
    pieces = result.pieces()
    assert sum(n for n, _ in pieces) == len(result.mesh.faces)
    assert [n for n, _ in pieces] == sorted((n for n, _ in pieces), reverse=True)
    assert sorted(pieces[0][1]) == ["body", "handle"]          # mug 4 stitches into one piece (measured)
    gaps = loop_gaps(result.parts, result.joint_mesh)
    assert set(gaps) == {"body", "handle"} and all(0 <= g < 0.01 for g in gaps.values())   # measured < 1e-3
    assert loop_gaps(result.parts, trimesh.Trimesh()) == {}


def test_connection_of_an_assembly(own_mug):
    """What the stitching recorded (seams per part) and the connection measures on a real assembly."""
    from coalesce_lite.assembly import loop_distances
    from coalesce_lite.metrics import is_joined, loop_reach, piece_count
    result, _ = own_mug
    seams = result.stitch.seams
    assert list(seams) == list(result.parts)
    # every part loop is closed by a seam or capped, never both
    loops = {name: len(boundary_loops(p)) for name, p in result.parts.items()}
    capped = {name: [int(c.split("loop ")[1].split(" ")[0]) for c in result.stitch.caps
                     if c.startswith(f"part {name!r}, loop ")] for name in result.parts}
    for name in result.parts:
        assert sorted(seams[name] + capped[name]) == list(range(loops[name])), name
    assert sum(map(len, seams.values())) == result.stitch.stats["stitched"]
    # the welded piece count agrees with the mesh's own counts on a stitched mesh
    assert piece_count(result.mesh) == result.mesh.body_count == len(result.pieces())
    # uniting overlapping pieces (stitch(unite=True)) only ever merges pieces; it adds no seam
    stats = result.stitch.stats
    assert stats["pieces"] == piece_count(result.mesh) <= stats["pieces_before_union"]
    assert stats["self_intersections"] >= 0 and result.stitch.mesh is result.mesh
    assert is_joined(result.mesh, seams, result.parts) == (piece_count(result.mesh) == 1
                                                           and all(seams.values()))
    # reach of the raw joint: loop_distances thresholded at 0.01 (surface distances)
    aligned, raw = result.stages["aligned"], result.stages["raw_joint"]
    want = {k: float(np.mean(d <= 0.01)) for k, d in loop_distances(aligned, raw).items()}
    assert loop_reach(aligned, raw) == want and all(0.0 < v <= 1.0 for v in want.values())


def test_pieces_weld_coincident_vertices_as_piece_count_does():
    """Two boxes that share a face but index their own copies of its corners: one piece."""
    from coalesce_lite.assembly import Assembly
    from coalesce_lite.metrics import piece_count
    a, b = trimesh.creation.box(), trimesh.creation.box()
    b.apply_translation([1.0, 0.0, 0.0])
    a.apply_translation([0.0, 0.0, 0.0])
    mesh = trimesh.util.concatenate([a, b])                    # not merged: 16 vertices
    apart = trimesh.util.concatenate([a, b.copy().apply_translation([3.0, 0.0, 0.0])])
    for m, want in ((mesh, 1), (apart, 2)):
        result = Assembly(mesh=m, joint_mesh=trimesh.Trimesh(), transforms={}, stages={},
                          timings={}, warnings=[], parts={"seat": a})
        pieces = result.pieces()
        assert len(pieces) == piece_count(m) == want
        assert sum(n for n, _ in pieces) == len(m.faces) and ["seat"] in [h for _, h in pieces]
    assert mesh.body_count == 2                                # trimesh's count does not weld
