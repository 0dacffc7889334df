"""Loop correspondence for Poisson stitching (coalesce_lite.stitching).

Realistic joint meshes: the exact occupancy of the generated shape, sampled by
the extraction stage on the joint region of its eroded part points (64^3 grid,
voxel 1/64 = 0.0156) and polygonised by marching cubes, so the joint mesh is a
different, coarser triangulation than the parts' (part-loop edges ~0.0013).
Shapes from the test split (seed % 5 == 4).
"""
import functools

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

import data_gen
from coalesce_lite import boundary_loops, erode, erode_points
from coalesce_lite.extraction import evaluate_field, extract_surface, joint_region
from coalesce_lite import stitching
from coalesce_lite.stitching import (LoopMatch, LoopMatching, _largest_cycle, blend_joint, cap_holes, cut_joint,
                                     is_manifold, loop_cost, match_loop, match_loops, ring_faces, stitch)

VOXEL = 1.0 / 64


@functools.lru_cache(maxsize=None)
def _case(category, seed):
    """Parts, joint and matching of one shape (cached: tests copy a mesh before changing it)."""
    shape = data_gen.generate(category, seed)
    parts = erode(shape.mesh, shape.face_labels, shape.part_names, tau=0.05)
    pp = erode_points(shape.mesh, shape.face_labels, shape.part_names, seed=0)
    region = joint_region(pp.points, pp.present, radius=0.1, resolution=64)
    grid = evaluate_field(lambda p: shape.contains(p).astype(np.float32), 64, region=region)
    joint = extract_surface(grid)
    return parts, joint, match_loops(parts, joint)


@pytest.fixture(scope="module", params=[("mug", 9), ("chair", 4)], ids=["mug9", "chair4"])
def case(request):
    return _case(*request.param)


def _winding(part_index, n):
    """How many times the part positions go round the part loop along the joint loop (+1: same way)."""
    step = np.diff(np.concatenate([part_index, part_index[:1]]))
    step = (step + n // 2) % n - n // 2
    return step.sum() / n


def test_every_loop_matched_closed_simple_close_same_direction(case):
    parts, joint, result = case
    expected = sum(len(loop) >= 7 for mesh in parts.values() for loop in boundary_loops(mesh))
    assert result.warnings == [] and len(result.matched) == expected >= 6   # mug9: 6 loops, chair4: 20
    for m in result.matched:
        assert _closed_simple_same_way(joint, m)     # simple closed edge path, once round the same way
        pv, jv = parts[m.part].vertices[m.part_loop], joint.vertices[m.joint_loop]
        to_part = np.linalg.norm(jv[:, None] - pv[None], axis=2).min(axis=1)
        to_joint = np.linalg.norm(pv[:, None] - jv[None], axis=2).min(axis=1)
        # measured over both shapes: means <= 0.0081, maxima <= 0.015; bound one voxel (mean), 1.6 voxels (max)
        assert to_part.mean() < VOXEL and to_joint.mean() < VOXEL
        assert to_part.max() < 0.025 and to_joint.max() < 0.025
        assert m.mean_distance < VOXEL                                       # measured <= 0.0100
        assert m.coverage > 0.7                                              # measured >= 0.796 (legs: 8 joint vertices)
        assert m.mean_distance <= m.mean_cost <= 3 * m.mean_distance       # D is 1 to 3 times ||p - q||


def _closed_simple_same_way(joint, m):
    loop = m.joint_loop
    edges = {tuple(e) for e in np.sort(joint.edges_unique, axis=1).tolist()}
    pairs = np.sort(np.stack([loop, np.roll(loop, -1)], axis=1), axis=1)
    return (len(loop) >= 3 and len(set(loop.tolist())) == len(loop)
            and all(tuple(p) in edges for p in pairs.tolist())
            and _winding(m.part_index, len(m.part_loop)) == 1.0)


@pytest.fixture(scope="module")
def shipped_mug_joint():
    """Held-out mug 9's eroded parts and the joint the shipped network extracts for them (64^3)."""
    from coalesce_lite.extraction import extract_joint
    from coalesce_lite.pretrained import load_pretrained
    shape = data_gen.generate("mug", 9)
    parts = erode(shape.mesh, shape.face_labels, shape.part_names, tau=0.05)
    pp = erode_points(shape.mesh, shape.face_labels, shape.part_names, seed=0)
    net, _ = load_pretrained("joints", "mug")
    joint, _ = extract_joint(net, pp.points, pp.normals, pp.present, resolution=64)
    return parts, joint


def test_joint_from_the_shipped_network(shipped_mug_joint):
    # weights may change: structural checks only; measured with the current weights: all 6 loops
    # matched, mean distances 0.006-0.011
    parts, joint = shipped_mug_joint
    result = match_loops(parts, joint)
    assert len(result.matched) >= 1 and len(result.warnings) == len(result.skipped)
    for m in result.matched:
        assert _closed_simple_same_way(joint, m) and m.mean_distance < 0.05


def test_deterministic(case):
    parts, joint, result = case
    again = match_loops(parts, joint)
    assert len(again.loops) == len(result.loops)
    for a, b in zip(result.loops, again.loops):
        assert np.array_equal(a.joint_loop, b.joint_loop) and np.array_equal(a.part_index, b.part_index)
        assert a.reason == b.reason


def test_loops_smaller_than_a_voxel_are_skipped_with_a_reason():
    # mug 4's body has two slivers (36 and 38 vertices, 0.02 x 0.012 across, under one voxel) that the
    # 64^3 joint cannot resolve; its four real loops and the handle's two are matched
    parts, joint, result = _case("mug", 4)
    small = [m for m in result.skipped if len(m.part_loop) >= 7]
    assert sorted(len(m.part_loop) for m in small) == [36, 38]
    assert all(np.ptp(parts["body"].vertices[m.part_loop], axis=0).max() < 0.03 for m in small)
    assert all("no start point gave a closed loop" in m.reason for m in small)
    assert len(result.warnings) == 2 and len(result.matched) == 6


def test_far_loop_is_skipped_not_raised(case):
    parts, joint, result = case
    m = result.matched[0]
    part = parts[m.part]
    far = match_loop(part.vertices[m.part_loop] + [0.3, 0.0, 0.0], part.vertex_normals[m.part_loop], joint)
    assert not far.matched and "max_distance" in far.reason and len(far.joint_loop) == 0
    moved = part.copy()
    moved.apply_translation([2.0, 0.0, 0.0])
    out = match_loops({"far": moved}, joint)
    assert out.matched == [] and len(out.warnings) == len(out.skipped) > 0
    assert all(m.part == "far" and "max_distance" in m.reason for m in out.skipped if len(m.part_loop) >= 7)


def test_exact_rim_of_a_cylinder():
    cyl = trimesh.creation.cylinder(radius=0.1, height=0.2, sections=32)
    t = np.linspace(0, 2 * np.pi, 96, endpoint=False)
    circle = np.stack([0.1 * np.cos(t), 0.1 * np.sin(t), np.full_like(t, 0.1)], axis=1)
    for direction in (1, -1):
        m = match_loop(circle[::direction], np.tile([0.0, 0.0, 1.0], (96, 1)), cyl)
        rim = cyl.vertices[m.joint_loop]
        assert m.matched and len(m.joint_loop) == 32 and np.allclose(rim[:, 2], 0.1)
        angle = np.unwrap(np.arctan2(rim[:, 1], rim[:, 0]))
        assert np.sign(angle[-1] - angle[0]) == direction                    # follows the part loop's way
        assert m.mean_distance < 0.1 * np.pi / 32 and m.coverage > 0.95


def test_walk_jumps_out_of_a_slot_it_is_caught_in(monkeypatch):
    # Greedy descent stops at the slot's near rim: every neighbour there is farther from the
    # targets over the slot (down the wall, or back).  The walk jumps to the closest vertex
    # along the shortest edge path (down the wall, across the floor, up) and closes the loop.
    bar = trimesh.creation.box((0.6, 0.2, 0.2)).difference(
        trimesh.creation.box((0.04, 0.4, 0.2)).apply_translation([0.0, 0.0, 0.08]))
    bar = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(bar.vertices, bar.faces, 0.01))
    step, hx, hz, points, normals = 0.0025, 0.305, 0.105, [], []
    for x in np.arange(-hx, hx, step):
        points.append([x, 0, hz]), normals.append([0, 0, 1])
    for z in np.arange(hz, -hz, -step):
        points.append([hx, 0, z]), normals.append([1, 0, 0])
    for x in np.arange(hx, -hx, -step):
        points.append([x, 0, -hz]), normals.append([0, 0, -1])
    for z in np.arange(-hz, hz, step):
        points.append([-hx, 0, z]), normals.append([-1, 0, 0])
    points, normals = np.array(points), np.array(normals, dtype=float)
    m = match_loop(points, normals, bar)
    assert m.matched and m.coverage > 0.9
    graph = stitching.JointGraph(bar)
    loop = m.joint_loop.tolist()
    assert all(graph.adjacent(a, b) for a, b in zip(loop, loop[1:] + loop[:1]))
    assert bar.vertices[loop][:, 2].min() < 0.0                      # it went down into the slot
    monkeypatch.setattr(stitching, "JUMP_DISTANCE", np.inf)          # greedy alone is caught there
    stuck = match_loop(points, normals, bar)
    assert not stuck.matched and "away from part-loop vertex" in stuck.reason


def test_cut_separates_a_joint_that_runs_on_past_its_loop(monkeypatch):
    # A box with a handle from its top to its bottom (genus 1): a belt round the box does not
    # separate it alone, the handle leaks.  A minimum cut across the handle (its girth
    # 2 pi 0.015 = 0.094, under LEAK_LIMIT x the belt's 0.8) does.  With a tighter limit the belt
    # is still cut along, as the only loop of its part (UNSEWN_LEAK_LIMIT); with both tight it is not.
    handle = trimesh.creation.torus(0.12, 0.015)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    joint = trimesh.creation.box((0.2, 0.2, 0.2)).union(handle.apply_translation([0.1, 0.0, 0.0]))
    joint = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(joint.vertices, joint.faces, 0.01))
    assert joint.is_watertight and joint.euler_number == 0
    h, u = 0.103, np.linspace(-0.103, 0.103, 80, endpoint=False)
    zero, out = np.zeros_like(u), np.full_like(u, 0.103)
    belt = np.concatenate([np.stack(c, axis=1) for c in ((out, u, zero), (-u, out, zero), (-out, -u, zero),
                                                         (u, -out, zero))])
    normals = np.round(belt / h)
    m = match_loop(belt, normals, joint)
    matching = LoopMatching([LoopMatch(m.joint_loop, m.part_index, m.mean_cost, m.mean_distance, m.coverage,
                                       m.start, None, "belt", np.arange(len(belt)))], [])
    cut = cut_joint(joint, matching)
    assert len(cut.loops) == 1 and "runs on past it" in cut.warnings[0]
    length = float(cut.warnings[0].split("cut ")[1].split(" ")[0])
    assert 0.09 < length < 0.1
    centre = cut.mesh.vertices[cut.mesh.faces].mean(axis=1)
    in_box = (np.abs(centre[:, 0]) < 0.095) & (np.abs(centre[:, 1]) > 0.02)   # away from the handle
    assert np.all(centre[in_box, 2] < 0) or np.all(centre[in_box, 2] > 0)    # one side of the belt kept
    monkeypatch.setattr(stitching, "LEAK_LIMIT", 0.05)
    again = cut_joint(joint, matching)
    assert len(again.loops) == 1 and "no other loop sews this part" in again.warnings[0]
    assert again.removed_faces == cut.removed_faces
    monkeypatch.setattr(stitching, "UNSEWN_LEAK_LIMIT", 0.05)
    tight = cut_joint(joint, matching)
    assert not tight.loops and "does not separate the joint mesh" in tight.warnings[0]


def test_stitch_sews_a_seat_whose_joint_runs_on_past_its_loop(monkeypatch):
    # Armchair 9: the seat's long loop (round the back, the rear legs and the resting arms) does
    # not separate the exact joint alone; the extra cut does, and every part is sewn by a seam.
    parts, joint, matching = _case("chair", 9)
    result = stitch(parts, joint, matching=matching)
    leaks = [w for w in result.warnings if "runs on past it" in w]
    assert len(leaks) == 1 and leaks[0].startswith("part 'seat'")
    assert result.stats["pieces_before_union"] == 1 and all(result.seams[name] for name in parts)
    monkeypatch.setattr(stitching, "LEAK_LIMIT", 0.0)               # no extra cut: the seat is only capped
    monkeypatch.setattr(stitching, "UNSEWN_LEAK_LIMIT", 0.0)
    without = stitch(parts, joint, matching=matching)
    assert without.seams["seat"] == [] and without.stats["pieces_before_union"] == 2


def test_shortest_edge_path_on_the_joint_graph():
    graph = stitching.JointGraph(trimesh.creation.box())
    route = graph.path(0, 7, limit=10.0)                      # opposite corners of the unit cube
    assert route[-1] == 7 and 0 not in route and len(route) in (2, 3)
    assert all(graph.adjacent(a, b) for a, b in zip([0] + route, route))
    assert graph.path(0, 7, limit=0.5) is None                # longer than the limit: not searched


def test_largest_sub_loop_of_a_crossing_walk():
    # 0 1 2 3 1 4 5 (back to 0): the walk crosses itself at 1; sub-loops [1 2 3] and [0 1 4 5]
    loop, index = _largest_cycle([0, 1, 2, 3, 1, 4, 5], [0, 1, 2, 3, 4, 5, 6])
    assert loop == [0, 1, 4, 5] and index == [0, 4, 5, 6]
    # a back-and-forth spur (0 1 0) has no cycle of three vertices
    assert _largest_cycle([0, 1], [0, 1]) is None


def test_loop_cost_weights_opposite_normals_three_times():
    p = np.zeros(3)
    assert loop_cost(p, [0, 0, 1], [0.5, 0, 0], [0, 0, 1]) == pytest.approx(0.5)
    assert loop_cost(p, [0, 0, 1], [0.5, 0, 0], [0, 0, -1]) == pytest.approx(1.5)


def test_bad_input_raises_naming_the_problem(case):
    parts, joint, _ = case
    name, part = next(iter(parts.items()))
    loop = boundary_loops(part)[0]
    v, n = part.vertices[loop], part.vertex_normals[loop]
    with pytest.raises(ValueError, match="joint_mesh is empty"):
        match_loop(v, n, trimesh.Trimesh())
    nan = joint.copy()
    nan.vertices[0] = np.nan
    with pytest.raises(ValueError, match="joint_mesh has 1 vertices with NaN"):
        match_loops(parts, nan)
    with pytest.raises(ValueError, match="joint_mesh must be a trimesh.Trimesh"):
        match_loop(v, n, joint.vertices)
    with pytest.raises(ValueError, match="parts must be a dict"):
        match_loops([part], joint)
    with pytest.raises(ValueError, match="parts is empty"):
        match_loops({}, joint)
    with pytest.raises(ValueError, match=r"parts\['x'\] must be a trimesh.Trimesh"):
        match_loops({"x": v}, joint)
    with pytest.raises(ValueError, match="part_normals must have the shape"):
        match_loop(v, n[:-1], joint)
    with pytest.raises(ValueError, match="part_vertices or part_normals contain NaN"):
        match_loop(np.where(np.arange(len(v))[:, None] == 0, np.nan, v), n, joint)
    with pytest.raises(ValueError, match="starts must be a positive integer"):
        match_loop(v, n, joint, starts=0)
    with pytest.raises(ValueError, match="max_distance must be a positive number"):
        match_loops(parts, joint, max_distance=-1)
    with pytest.raises(ValueError, match="min_length must be an integer >= 0"):
        match_loops(parts, joint, min_length=2.5)
    assert isinstance(match_loop(v, n, joint), LoopMatch)


# ----------------------------------------------------------------------------- steps (ii)-(iv)



def _overlap_fraction(vertices, parts, loops):
    """Joint vertices lying on a part (within half a voxel of a part vertex) but > 2 voxels from every loop."""
    pv = np.concatenate([p.vertices for p in parts.values()])
    lv = np.concatenate([parts[m.part].vertices[m.part_loop] for m in loops])
    on_part = cKDTree(pv).query(vertices)[0] < VOXEL / 2
    far_from_loop = cKDTree(lv).query(vertices)[0] > 2 * VOXEL
    return float(np.mean(on_part & far_from_loop))


def test_cut_removes_the_side_inside_the_parts(case):
    parts, joint, result = case
    cut = cut_joint(joint, result)
    assert cut.warnings == [] and len(cut.loops) == len(result.matched)
    # measured: 7.9% (mug9) / 5.5% (chair4) of the input joint's vertices overlap a part away from the seams,
    # 0.0% of the kept ones; bounds 3% and 0.5%
    assert _overlap_fraction(joint.vertices, parts, cut.loops) > 0.03
    assert _overlap_fraction(cut.mesh.vertices, parts, cut.loops) < 0.005
    assert 0 < len(cut.mesh.faces) < 0.5 * len(joint.faces)        # measured 7% / 30% kept
    # the kept joint's open boundary is exactly the cut loops
    edges = np.sort(np.asarray(cut.mesh.edges), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    loop_edges = {tuple(sorted(e)) for m in cut.loops for e in zip(m.joint_loop, np.roll(m.joint_loop, -1))}
    assert {tuple(e) for e in uniq[counts == 1].tolist()} == loop_edges and np.all(counts <= 2)


def test_blending_meets_the_part_loops_and_keeps_the_shape(case):
    parts, joint, result = case
    cut = cut_joint(joint, result)
    blended = blend_joint(cut, parts)
    idx = np.concatenate([m.joint_loop for m in cut.loops])
    target = np.concatenate([parts[m.part].vertices[m.part_loop[m.part_index]] for m in cut.loops])
    before = np.linalg.norm(cut.mesh.vertices[idx] - target, axis=1).mean()
    after = np.linalg.norm(blended.vertices[idx] - target, axis=1).mean()
    assert before > 0.004 and after < 0.001                 # measured 0.0080-0.0090 -> 0.00022 (both shapes)
    # edges away from the loops keep their vectors: median change measured 0.097 (mug 9) and 0.101
    # (chair 4) of the edge length; bound 0.15
    on_loop = np.zeros(len(blended.vertices), bool)
    on_loop[idx] = True
    e = np.asarray(cut.mesh.edges_unique)
    inner = e[~on_loop[e].any(axis=1)]
    v0 = cut.mesh.vertices[inner[:, 0]] - cut.mesh.vertices[inner[:, 1]]
    v1 = blended.vertices[inner[:, 0]] - blended.vertices[inner[:, 1]]
    change = np.linalg.norm(v1 - v0, axis=1) / np.linalg.norm(v0, axis=1)
    assert len(inner) > 0 and np.median(change) < 0.15


def test_stitch_closes_every_seam(case):
    parts, joint, result = case
    out = stitch(parts, joint, matching=result)
    # the only warning: the blended joint crosses the parts next to the seams (inside the one piece)
    n_cross = out.stats["self_intersections"]
    assert out.warnings == [f"{n_cross} pairs of non-adjacent triangles of the result intersect (inside a piece, "
                            f"or between pieces not united)"] and not out.stats["fallback"]
    assert out.stats["pieces"] == out.stats["pieces_before_union"] == 1 and out.stats["united_pieces"] == 0
    assert out.stats["stitched"] == len(result.matched) and out.stats["boundary_edges"] == 0 and out.watertight
    assert out.mesh.is_watertight and out.mesh.is_winding_consistent          # trimesh agrees
    n = sum(len(p.vertices) for p in parts.values())
    assert np.array_equal(out.mesh.vertices[:n], np.concatenate([p.vertices for p in parts.values()]))
    assert out.stats["loop_distance_after"] < 0.001 < out.stats["loop_distance_before"]


def test_watertight_fraction_on_held_out_shapes():
    # 5 mugs and 5 chairs of the test split.  Seams alone close 6/10 (mugs 9, 14; chairs 4, 19, 24):
    # mugs 4, 19, 24 keep part loops under a voxel unmatched, chair 9 loses three seat loops to the
    # overlap/separation checks, chair 14 has a 6-vertex loop.  With the caps over what stays open all
    # 10 are watertight, consistently wound, manifold and enclose a positive volume (measured 10/10).
    closed, bare_closed = [], []
    for category in ("mug", "chair"):
        for seed in (4, 9, 14, 19, 24):
            parts, joint, result = _case(category, seed)
            out = stitch(parts, joint, matching=result)
            bare = stitch(parts, joint, matching=result, cap=False)
            assert not out.stats["fallback"] and out.stats["stitched"] == bare.stats["stitched"] >= 5
            assert out.watertight == (out.stats["boundary_edges"] == 0 and out.mesh.is_winding_consistent)
            assert len(out.caps) == sum(w.endswith("no stitched seam closes it") for w in out.warnings)
            closed.append(out.watertight and is_manifold(out.mesh) and out.mesh.is_volume)
            bare_closed.append(bare.watertight)
    assert np.mean(closed) >= 0.9 and np.mean(bare_closed) >= 0.5     # measured 1.0 and 0.6


def test_hard_cases_warn_instead_of_raising(case):
    parts, joint, result = case
    first = result.matched[0]
    twice = LoopMatching(result.loops + [first], [])            # a loop claiming vertices already cut along
    out = stitch(parts, joint, matching=twice)
    assert any("shares vertices with a loop already cut along" in w for w in out.warnings)
    assert out.stats["stitched"] == len(result.matched) and out.watertight
    moved = {name: p.copy() for name, p in parts.items()}
    for p in moved.values():
        p.apply_translation([2.0, 0.0, 0.0])
    far = stitch(moved, joint)                                    # nothing matches: unstitched joint kept
    assert far.stats["fallback"] and far.stats["stitched"] == 0
    assert any("fell back to the unstitched joint" in w for w in far.warnings)
    # every part loop is capped (one fan triangle per loop edge); the closed joint needs none
    loops = [loop for p in parts.values() for loop in boundary_loops(p)]
    assert len(far.caps) == len(loops) and far.watertight and far.stats["manifold"]
    assert len(far.mesh.faces) == (sum(len(p.faces) for p in parts.values()) + len(joint.faces)
                                   + sum(len(loop) for loop in loops))
    bare = stitch(moved, joint, cap=False)                      # without caps the part loops stay open
    assert not bare.watertight and bare.caps == [] and bare.stats["boundary_edges"] == sum(map(len, loops))
    with pytest.raises(ValueError, match="matching must be a LoopMatching"):
        stitch(parts, joint, matching=[])
    with pytest.raises(ValueError, match="weight must be a positive number"):
        stitch(parts, joint, weight=0)
    with pytest.raises(ValueError, match="parts is empty"):
        stitch({}, joint)
    with pytest.raises(ValueError, match="cap must be True or False"):
        stitch(parts, joint, cap="yes")


def test_stitch_deterministic(case):
    parts, joint, result = case
    a, b = stitch(parts, joint), stitch(parts, joint)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and np.array_equal(a.mesh.faces, b.mesh.faces)
    assert a.warnings == b.warnings and a.stats == b.stats


def test_stitch_joint_from_the_shipped_network(shipped_mug_joint):
    # structural only (weights may change); measured with the current weights on mug 9: all 6 loops
    # stitched, loop distance 0.0090 -> 0.00024, 0 boundary edges, watertight
    parts, joint = shipped_mug_joint
    out = stitch(parts, joint)
    assert isinstance(out.warnings, list) and out.stats["stitched"] + out.stats["fallback"] >= 1
    if out.stats["stitched"]:
        assert out.stats["loop_distance_after"] < out.stats["loop_distance_before"]
        assert out.stats["boundary_edges"] < sum(len(m.part_loop) for m in out.matching.loops)


def test_ring_faces_zip_two_loops_consistently():
    faces = ring_faces([0, 1, 2, 3], [10, 11], [0, 2])
    assert faces.tolist() == [[1, 0, 10], [2, 1, 10], [2, 10, 11], [3, 2, 11], [0, 3, 11], [0, 11, 10]]
    directed = {(a, b) for f in faces.tolist() for a, b in zip(f, f[1:] + f[:1])}
    part_edges = [(0, 1), (1, 2), (2, 3), (3, 0)]
    assert len(directed) == 18                                 # no directed edge twice
    assert all((b, a) in directed and (a, b) not in directed for a, b in part_edges)   # part edges reversed
    assert (10, 11) in directed and (11, 10) in directed       # joint loop 10 -> 11 -> 10 forward
    with pytest.raises(ValueError, match="part_index must have 2 entries"):
        ring_faces([0, 1, 2], [10, 11], [0])


# ----------------------------------------------------------------------------- the fallback: caps, checks

def _two_boxes_sharing(vertex_of_second: int):
    """Two unit boxes, the second's vertex ``vertex_of_second`` merged onto the first's vertex 0."""
    a, b = trimesh.creation.box(), trimesh.creation.box()
    b.apply_translation([1.0, 1.0, 1.0])
    both = trimesh.util.concatenate([a, b])
    faces = np.where(both.faces == len(a.vertices) + vertex_of_second, 0, both.faces)
    return trimesh.Trimesh(both.vertices, faces, process=False)


def test_is_manifold_finds_shared_vertices_and_edges():
    box = trimesh.creation.box()
    assert is_manifold(box) and is_manifold(trimesh.creation.icosphere())
    assert is_manifold(trimesh.Trimesh(box.vertices, box.faces[2:], process=False))   # open, still one fan each
    assert not is_manifold(_two_boxes_sharing(0))               # two closed fans round one vertex
    fin = np.concatenate([box.faces, [[box.faces[0, 0], box.faces[0, 1], 8]]])          # a third face on an edge
    assert not is_manifold(trimesh.Trimesh(np.vstack([box.vertices, [[2.0, 0, 0]]]), fin, process=False))
    assert not is_manifold(trimesh.Trimesh(box.vertices, [[0, 0, 1]], process=False))  # degenerate face
    assert not is_manifold(trimesh.Trimesh())


def test_cap_holes_closes_and_splits():
    box = trimesh.creation.box()
    side = np.all(np.isclose(box.face_normals, box.face_normals[0]), axis=1)
    verts, faces, caps, left = cap_holes(box.vertices, box.faces[~side])      # one side (2 faces) missing
    closed = trimesh.Trimesh(verts, faces, process=False)
    assert caps == ["an open boundary of the mesh (4 vertices)"] and left == 0 and len(faces) == 14
    assert closed.is_watertight and closed.is_winding_consistent and closed.is_volume
    assert closed.volume == pytest.approx(1.0)                 # the cap lies in the missing side's plane
    # two boxes sharing a vertex: watertight but not manifold; the vertex gets a copy per fan
    shared = _two_boxes_sharing(0)
    verts, faces, caps, left = cap_holes(shared.vertices, shared.faces)
    split = trimesh.Trimesh(verts, faces, process=False)
    assert caps == [] and len(verts) == len(shared.vertices) + 1 and is_manifold(split) and split.is_watertight
    with pytest.raises(ValueError, match="faces index vertices outside"):
        cap_holes(box.vertices, [[0, 1, 99]])
    with pytest.raises(ValueError, match="verts must be a finite"):
        cap_holes(box.vertices[:, :2], box.faces)
    with pytest.raises(ValueError, match="faces must be an"):
        cap_holes(box.vertices, box.faces.astype(float))


def test_stitch_caps_what_stays_open():
    # mug 4's two body slivers (36, 38 vertices) match nothing: each gets a fan cap, named in the warnings
    parts, joint, result = _case("mug", 4)
    out = stitch(parts, joint, matching=result)
    assert [c.split(" (")[0] for c in out.caps] == ["part 'body', loop 3", "part 'body', loop 5"]
    assert sum("capped with a fan" in w for w in out.warnings) == 2
    assert out.watertight and out.stats["manifold"] and out.mesh.is_volume and out.stats["boundary_edges"] == 0
    bare = stitch(parts, joint, matching=result, cap=False)
    assert bare.stats["boundary_edges"] == out.stats["open_edges_before_caps"] == 36 + 38
    assert len(out.mesh.faces) == len(bare.mesh.faces) + 36 + 38            # one fan triangle per loop edge
    assert len(out.mesh.vertices) == len(bare.mesh.vertices) + 2            # one centroid per cap


def test_coverage_gate(monkeypatch):
    cyl = trimesh.creation.cylinder(radius=0.1, height=0.2, sections=32)
    t = np.linspace(0, 2 * np.pi, 96, endpoint=False)
    circle = np.stack([0.1 * np.cos(t), 0.1 * np.sin(t), np.full_like(t, 0.1)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (96, 1))
    assert match_loop(circle, normals, cyl).coverage > 0.95       # measured 0.99
    monkeypatch.setattr(stitching, "MIN_COVERAGE", 0.999)
    gated = match_loop(circle, normals, cyl)
    assert not gated.matched and "follows only" in gated.reason


# ----------------------------------------------------------------------------- self-intersections, uniting pieces

def _box(size=1.0, at=(0.0, 0.0, 0.0)):
    return trimesh.creation.box(extents=[size] * 3).apply_translation(at)


def test_self_intersections_on_constructed_cases():
    from coalesce_lite.stitching import intersecting_pairs, self_intersections
    box = _box()
    assert self_intersections(box) == 0 and self_intersections(trimesh.creation.icosphere(subdivisions=4)) == 0
    crossing = trimesh.util.concatenate([box, _box(at=(0.5, 0.5, 0.5))])
    pairs = intersecting_pairs(crossing)
    assert len(pairs) > 0 and np.all(pairs[:, 0] < 12) and np.all(pairs[:, 1] >= 12)   # only box against box
    apart = trimesh.util.concatenate([box, _box(at=(2.0, 0.0, 0.0))])
    assert self_intersections(apart) == 0
    # a large fan (a cap's centre, valence 400) through a fine sphere: every crossing found
    ring = np.stack([np.cos(t := np.linspace(0, 2 * np.pi, 400, endpoint=False)), np.sin(t), np.zeros_like(t)], 1)
    fan = trimesh.Trimesh(np.vstack([ring * 0.3, [[0, 0, 0]]]),
                          [[k, (k + 1) % 400, 400] for k in range(400)], process=False)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.2)
    both = trimesh.util.concatenate([fan, sphere])
    crossed = {int(f) - 400 for f in intersecting_pairs(both)[:, 1]}
    z = sphere.vertices[sphere.faces][:, :, 2]
    assert crossed == set(np.flatnonzero((z.min(1) <= 0) & (z.max(1) >= 0)).tolist())   # the equator's faces
    with pytest.raises(ValueError, match="trimesh.Trimesh"):
        self_intersections(box.vertices)


def test_unite_pieces_overlapping_nested_and_apart():
    from coalesce_lite.stitching import self_intersections, unite_pieces
    a, b = _box(), _box(at=(0.5, 0.5, 0.5))
    out, info = unite_pieces(trimesh.util.concatenate([a, b]))
    assert info["pieces_before"] == 2 and info["pieces_after"] == 1 and info["groups"] == [[0, 1]]
    assert out.is_watertight and is_manifold(out) and out.volume == pytest.approx(2 - 0.125)
    assert self_intersections(out) == 0 == info["self_intersections_after"] < info["self_intersections_before"]
    assert info["warnings"] == [] and len(info["face_origin"]) == len(out.faces)
    # a box inside another: no surface crosses, still one solid (the outer box)
    out, info = unite_pieces(trimesh.util.concatenate([_box(2.0), _box(0.5)]))
    assert info["pieces_after"] == 1 and out.volume == pytest.approx(8.0)
    # apart pieces: the very same mesh back
    apart = trimesh.util.concatenate([a, _box(at=(3.0, 0, 0)), _box(at=(0, 3.0, 0))])
    out, info = unite_pieces(apart)
    assert out is apart and info["pieces_before"] == info["pieces_after"] == 3 and info["groups"] == []


def test_unite_pieces_counts_what_is_left_as_a_full_count_does():
    # The count after a union tests only the union's faces and the pieces left out that overlap
    # it; the kept pieces' own pairs come from the input.  It must equal a full count.
    from coalesce_lite.stitching import self_intersections, unite_pieces

    def open_box(at):
        box = _box(at=at)
        keep = ~np.all(np.isclose(box.face_normals, [1, 0, 0]), axis=1)
        return trimesh.Trimesh(box.vertices, box.faces[keep], process=False)

    mesh = trimesh.util.concatenate([
        _box(), _box(at=(0.5, 0.5, 0.5)),            # closed, overlapping: united
        open_box((0.3, -0.6, 0.2)),                   # open, overlapping the union: left out, overlap stays
        open_box((5.0, 0.0, 0.0)), _box(at=(5.5, 0.4, 0.3)),   # kept apart from the union, crossing each other
    ])
    out, info = unite_pieces(mesh)
    assert info["groups"] == [[0, 1]] and len(info["left_alone"]) == 2
    assert info["self_intersections_after"] == self_intersections(out) > 0


def test_unite_pieces_fills_the_cavity_a_union_encloses():
    import manifold3d as mf
    from coalesce_lite.stitching import unite_pieces
    # a cup (a 2 x 2 x 2 box hollowed from the top, walls 0.25) and a lid over its opening:
    # their union encloses the cup's inside, which manifold3d returns as an inward shell
    cup = mf.Manifold.cube([2.0, 2.0, 2.0], True) - mf.Manifold.cube([1.5, 1.5, 2.0], True).translate([0, 0, 0.25])
    m = cup.to_mesh()
    cup = trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts), process=False)
    lid = trimesh.creation.box(extents=[2.0, 2.0, 0.5]).apply_translation([0.0, 0.0, 1.0])
    out, info = unite_pieces(trimesh.util.concatenate([cup, lid]))
    assert info["pieces_before"] == 2 and info["cavities_filled"] == 1 and info["pieces_after"] == 1
    assert out.is_watertight and len(out.split(only_watertight=False)) == 1
    # filled: the solid box from z = -1 to 1.25 (2 x 2 x 2.25); with the cavity it would be 3.375 less
    assert out.volume == pytest.approx(9.0)


def test_unite_pieces_leaves_what_is_not_a_closed_solid(monkeypatch):
    import manifold3d
    from coalesce_lite.stitching import unite_pieces
    a = _box()
    side = np.all(np.isclose(a.face_normals, [1, 0, 0]), axis=1)
    open_box = _box(at=(0.5, 0.5, 0.5))
    open_box = trimesh.Trimesh(open_box.vertices, open_box.faces[~side], process=False)   # one side missing
    closed = _box(at=(3.0, 0.0, 0.0))
    mesh = trimesh.util.concatenate([a, open_box, closed])
    out, info = unite_pieces(mesh)
    assert out is mesh and info["pieces_after"] == 3 and list(info["left_alone"]) == [1]
    assert len(info["warnings"]) == 1
    assert "piece 1 (10 faces) overlaps piece(s) [0] but not closed" in info["warnings"][0]
    # a union that manifold3d returns empty: kept as it was, said so
    monkeypatch.setattr(manifold3d.Manifold, "batch_boolean", staticmethod(lambda solids, op: manifold3d.Manifold()))
    both = trimesh.util.concatenate([a, _box(at=(0.5, 0.5, 0.5))])
    out, info = unite_pieces(both)
    assert out is both and info["failed"] == [[0, 1]] and info["pieces_after"] == 2
    assert "uniting pieces [0, 1] failed (the union is empty)" in info["warnings"][0]


def test_stitch_unites_a_capped_part_that_runs_into_the_joint():
    # tube b sits inside the joint but too far off its loop to be sewn: capped, a closed piece overlapping it
    a = trimesh.creation.cylinder(radius=0.1, height=0.2, sections=32).apply_translation([0, 0, -0.2])
    b = trimesh.creation.cylinder(radius=0.05, height=0.2, sections=32).apply_translation([0, 0, 0.15])
    joint = trimesh.creation.cylinder(radius=0.1, height=0.3, sections=48)
    bottom = np.isclose(a.face_normals[:, 2], 1.0)
    a_open = trimesh.Trimesh(a.vertices, a.faces[~bottom], process=False)
    top = np.isclose(b.face_normals[:, 2], -1.0)
    b_open = trimesh.Trimesh(b.vertices, b.faces[~top], process=False)
    plain = stitch({"a": a_open, "b": b_open}, joint, unite=False)
    out = stitch({"a": a_open, "b": b_open}, joint)
    assert plain.stats["pieces"] >= 2 and plain.stats["self_intersections"] > 0
    assert out.stats["pieces_before_union"] == plain.stats["pieces"] and out.stats["pieces"] == 1
    # the capped b no longer crosses the joint; what stays crosses inside the piece a and the joint sewn
    assert out.watertight and out.stats["manifold"] and out.stats["united_pieces"] == plain.stats["pieces"]
    assert out.stats["self_intersections"] < plain.stats["self_intersections"]
    assert sum("pairs of non-adjacent triangles" in w for w in out.warnings) == 1
    assert out.seams == plain.seams and out.caps == plain.caps            # uniting adds no seam
    with pytest.raises(ValueError, match="unite must be True or False"):
        stitch({"a": a_open}, joint, unite=1)


def _ringed_tube(levels, k=16):
    """A closed tube along z: rings of ``k`` vertices at ``levels``, a fan cap at each end."""
    angle = 2 * np.pi * np.arange(k) / k
    rings = [np.stack([np.cos(angle), np.sin(angle), np.full(k, z)], axis=1) for z in levels]
    verts = np.concatenate(rings + [[[0, 0, levels[0] - 0.1]], [[0, 0, levels[-1] + 0.1]]])
    bottom, top = len(verts) - 2, len(verts) - 1
    faces = []
    for r in range(len(levels) - 1):
        a, b = r * k, (r + 1) * k
        for i in range(k):
            j = (i + 1) % k
            faces += [[a + i, a + j, b + j], [a + i, b + j, b + i]]
    last = (len(levels) - 1) * k
    faces += [[bottom, (i + 1) % k, i] for i in range(k)]
    faces += [[top, last + i, last + (i + 1) % k] for i in range(k)]
    mesh = trimesh.Trimesh(verts, faces, process=False)
    assert mesh.is_watertight and mesh.volume > 0
    return mesh


def test_cut_drops_the_conflicting_loop_whose_part_side_is_largest():
    # rings at z = -0.9, -0.5, 0, 0.3, 0.5, 0.9: loop "low" at -0.5 closes a part below it,
    # loop "high" at 0.5 a part above it, loop "wrong" at 0.3 claims everything below it for
    # its part; the band between -0.5 and 0.3 is then on both sides. "wrong" is the closest
    # match, so dropping the farthest would keep it and lose "low".  Nor does the last chance of a
    # part without a seam take it: its extra cut is a whole ring, as long as the loop (1.0 of it)
    levels = (-0.9, -0.5, 0.0, 0.3, 0.5, 0.9)
    mesh = _ringed_tube(levels)
    topo = stitching.MeshTopology.of(mesh.vertices, mesh.faces)
    centre_z = mesh.triangles_center[:, 2]

    def loop(level, part_below):
        ring = np.arange(16, dtype=np.int64) + 16 * levels.index(level)
        for candidate in (ring, ring[::-1].copy()):
            inside, _ = stitching._sides(candidate, topo)
            if (centre_z[inside].mean() < level) == part_below:
                return candidate

    def match(joint_loop, name, distance):
        return LoopMatch(joint_loop, np.arange(16), distance, distance, 1.0, 0, None, name,
                         np.arange(16))

    loops = [match(loop(-0.5, True), "low", 0.004), match(loop(0.5, False), "high", 0.003),
             match(loop(0.3, True), "wrong", 0.001)]
    cut = cut_joint(mesh, LoopMatching(loops, []))
    assert [m.part for m in cut.loops] == ["low", "high"]
    assert len(cut.warnings) == 1 and "part 'wrong', loop 0 not stitched" in cut.warnings[0]
    # kept: the band from -0.5 to 0.5 (4 rings apart: 3 bands of 32 faces)
    assert len(cut.mesh.faces) == 3 * 32 and cut.removed_faces == len(mesh.faces) - 96
