"""Mesh topology (coalesce_lite.topology): welding, edges, boundary loops, fans, manifold, closed.

Small hand-made meshes whose answers can be worked out on paper, so that each
assertion fails if the structure gets one detail wrong.
"""
import numpy as np
import pytest
import trimesh

from coalesce_lite import erosion, stitching, surface
from coalesce_lite.topology import MeshTopology, lowest_copies, topology, weld_vertices


def _loops(t, pinch="fan", **kw):
    return [lp.tolist() for lp in t.boundary_loops(pinch, **kw)]


def _box_with_hole():
    """A unit box whose top (+z) side is removed: one square hole."""
    box = trimesh.creation.box()
    top = box.triangles_center[:, 2] > 0.49
    assert top.sum() == 2
    return box, trimesh.Trimesh(box.vertices, box.faces[~top], process=False)


def _pinched():
    """Two squares touching only at vertex 4 (the pinch vertex), both wound the same way."""
    v = [[0, 0, 0], [1, 0, 0], [3, 0, 0], [3, 1, 0], [2, 1, 0], [1, 1, 0], [2, 2, 0]]
    return np.asarray(v, float), np.array([[0, 1, 4], [0, 4, 5], [4, 2, 3], [4, 3, 6]])


# ----------------------------------------------------------------------------- loops

def test_box_with_a_hole_has_one_loop_round_the_hole_running_with_the_faces():
    box, holed = _box_with_hole()
    t = topology(holed)
    loops = t.boundary_loops()
    assert len(loops) == 1 and len(loops[0]) == 4
    loop = loops[0]
    top = set(np.flatnonzero(box.vertices[:, 2] > 0.49).tolist())
    assert set(loop.tolist()) == top and loop[0] == min(top)          # starts at its lowest vertex
    held = {(int(a), int(b)) for f in holed.faces for a, b in zip(f, np.roll(f, -1))}
    for a, b in zip(loop, np.roll(loop, -1)):                        # a -> b in a face, b -> a in none
        assert (a, b) in held and (b, a) not in held
    # seen from above (outside), the loop round the hole runs clockwise: its vector area points down
    p = holed.vertices[loop]
    assert np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0)[2] < 0
    assert _loops(t, "lowest") == _loops(t, "fan")                   # no pinch vertex: the rules agree
    assert t.boundary_loops("lowest", return_left_over=True)[1] == 0
    assert t.boundary_loops(min_length=5) == []
    assert topology(box).boundary_loops() == [] and topology(box).boundary_loops("lowest") == []
    # erosion's public function is this tracer on the welded mesh
    assert [lp.tolist() for lp in erosion.boundary_loops(holed)] == _loops(topology(holed, weld="unique"))


def test_pinch_vertex_rules_fan_keeps_the_sheets_apart_lowest_takes_the_lowest_head():
    v, f = _pinched()
    t = MeshTopology.of(v, f)
    # fan: arriving at 4 along 1 -> 4 the loop goes on in the same sheet (4 -> 5), so two loops
    assert _loops(t, "fan") == [[0, 1, 4, 5], [2, 3, 6, 4]]
    # lowest: at 4 the free half-edges lead to 2 and 5; 2 is lower, so one loop through 4 twice
    loops, left = t.boundary_loops("lowest", return_left_over=True)
    assert [lp.tolist() for lp in loops] == [[0, 1, 4, 2, 3, 6, 4, 5]] and left == 0
    assert all(lp.dtype == np.int64 for lp in loops)
    assert not t.is_manifold                                           # two fans round vertex 4
    fans = t.fans()
    assert len(set(fans.fan[fans.vertex == 4].tolist())) == 2
    assert all(len(set(fans.fan[fans.vertex == k].tolist())) == 1 for k in (0, 1, 2, 3, 5, 6))
    mesh = trimesh.Trimesh(v, f, process=False)
    assert [lp.tolist() for lp in erosion.boundary_loops(mesh)] == [[0, 1, 4, 5], [2, 3, 6, 4]]
    assert not stitching.is_manifold(mesh)
    # the caps follow the lowest rule: one cap over the whole pinched boundary
    _, _, caps, left = stitching.cap_holes(v, f)
    assert caps == ["an open boundary of the mesh (8 vertices)"] and left == 0
    with pytest.raises(ValueError, match="pinch"):
        t.boundary_loops("nearest")
    # a pinch at the loops' start vertex (a bowtie): both rules give two loops, ordered by their
    # second vertex
    bowtie = MeshTopology.of(None, [[0, 3, 4], [0, 1, 2]])
    assert _loops(bowtie, "fan") == _loops(bowtie, "lowest") == [[0, 1, 2], [0, 3, 4]]


def test_non_manifold_edge_fan_rule_refuses_lowest_rule_traces():
    # three triangles on the edge 0-1 (a fin)
    v = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0], [0.5, 0, 1]], float)
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    t = MeshTopology.of(v, f)
    e01 = int(np.flatnonzero((t.edges == [0, 1]).all(axis=1))[0])
    assert t.edge_face_count[e01] == 3 and t.edge_faces(e01).tolist() == [0, 1, 2]
    assert not t.is_manifold and not t.is_closed
    with pytest.raises(ValueError, match="more than one face"):   # 0 -> 1 is held by faces 0 and 2
        t.boundary_loops("fan")
    with pytest.raises(ValueError, match="more than one face"):
        t.half_edge_twin
    # lowest: the open half-edges are 0->3, 1->2, 1->4, 2->0, 3->1, 4->0; from 0: 0 3 1 2 (at 1 the
    # lower head 2), then 1 -> 4 -> 0 ends at 0, which has no free half-edge left: 2 left over
    loops, left = t.boundary_loops("lowest", return_left_over=True)
    assert [lp.tolist() for lp in loops] == [[0, 3, 1, 2]] and left == 2
    fin = trimesh.Trimesh(v, f, process=False)
    assert not stitching.is_manifold(fin)
    with pytest.raises(ValueError, match="more than one face"):
        erosion.boundary_loops(fin)


# ----------------------------------------------------------------------------- closedness

def test_closed_open_and_inconsistently_wound():
    box, holed = _box_with_hole()
    assert topology(box).is_closed and topology(box).n_open_edges == 0 and topology(box).is_manifold
    t = topology(holed)
    assert not t.is_closed and t.n_open_edges == 4 and t.is_manifold
    assert len(t.boundary_edges) == 4 and np.all(t.edge_face_count[t.boundary_edges] == 1)
    flipped = box.faces.copy()
    flipped[0] = flipped[0, ::-1]               # every edge still in two faces, but one runs twice one way
    tf = MeshTopology.of(box.vertices, flipped)
    assert np.all(tf.edge_face_count == 2) and tf.n_open_edges == 0 and not tf.is_closed
    with pytest.raises(ValueError, match="inconsistent winding"):
        tf.boundary_loops("fan")
    assert not MeshTopology.of(None, np.zeros((0, 3), int)).is_closed
    assert not MeshTopology.of(None, [[0, 0, 1]]).is_manifold     # degenerate face


# ----------------------------------------------------------------------------- welding

def test_welding_unique_and_lowest():
    box = trimesh.creation.box()
    soup_v = box.triangles.reshape(-1, 3)                # a vertex per face corner: 36 vertices
    soup_f = np.arange(36).reshape(-1, 3)
    unique, faces, inverse = weld_vertices(soup_v, soup_f)
    assert len(unique) == 8 and np.array_equal(unique[inverse], soup_v)
    assert np.array_equal(unique[faces], box.triangles)
    assert np.array_equal(unique, np.unique(soup_v, axis=0))        # np.unique order
    low = lowest_copies(soup_v)
    assert np.all(low <= np.arange(36)) and np.array_equal(soup_v[low], soup_v)
    assert len(np.unique(low)) == 8 and low[0] == 0

    raw = MeshTopology.of(soup_v, soup_f)
    assert raw.n_open_edges == 36 and len(raw.boundary_loops()) == 12 and not raw.is_closed
    tu = MeshTopology.of(soup_v, soup_f, weld="unique")
    assert tu.n_vertices == 8 and tu.is_closed and tu.is_manifold
    assert np.array_equal(tu.vertices, unique) and np.array_equal(tu.vertex_map, inverse)
    assert np.array_equal(soup_v[tu.representative], unique)       # lowest input index of each
    assert np.array_equal(tu.representative, [np.flatnonzero(inverse == k).min() for k in range(8)])
    tl = MeshTopology.of(soup_v, soup_f, weld="lowest")
    assert tl.n_vertices == 36 and tl.is_closed and np.array_equal(tl.faces, low[soup_f])
    assert surface.weld_vertices is weld_vertices                   # the old name still works

    # a hole in the soup: loops in input indices, the lowest copy of each corner
    keep = box.triangles_center[:, 2] < 0.49
    holed_f = soup_f[keep]
    loops = MeshTopology.of(soup_v, holed_f, weld="unique").boundary_loops()
    assert len(loops) == 1 and len(loops[0]) == 4
    assert all(low[i] == i for i in loops[0])
    lowest_loops = MeshTopology.of(soup_v, holed_f, weld="lowest").boundary_loops("lowest")
    assert [lp.tolist() for lp in lowest_loops] == [lp.tolist() for lp in loops]


def test_welding_drops_faces_it_makes_degenerate():
    v = [[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0]]     # vertex 3 repeats vertex 1
    f = [[0, 1, 2], [1, 3, 4], [1, 4, 2]]
    t = MeshTopology.of(v, f, weld="lowest")
    assert t.faces.tolist() == [[0, 1, 2], [1, 4, 2]] and t.face_index.tolist() == [0, 2]
    u = MeshTopology.of(v, f, weld="unique")
    assert u.face_index.tolist() == [0, 2] and u.n_vertices == 4
    raw = MeshTopology.of(v, f)
    assert len(raw.faces) == 3 and raw.n_open_edges == 5            # (1, 3, 4) is not degenerate unwelded
    assert t.n_open_edges == 4 and u.n_open_edges == 4
    with pytest.raises(ValueError, match="weld"):
        MeshTopology.of(v, f, weld="nearest")
    with pytest.raises(ValueError, match="needs the vertices"):
        MeshTopology.of(None, f, weld="unique")
    with pytest.raises(ValueError, match="outside"):
        MeshTopology.of(v[:3], f)


# ----------------------------------------------------------------------------- edges, half-edges, components

def test_edges_half_edges_and_components():
    t = MeshTopology.of(None, [[0, 1, 2], [2, 1, 3], [4, 5, 6]])
    assert t.edges.tolist() == [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3], [4, 5], [4, 6], [5, 6]]
    for f, face in enumerate(t.faces):
        for k in range(3):
            a, b = sorted((face[k], face[(k + 1) % 3]))
            assert t.edges[t.edge_of[f, k]].tolist() == [a, b]
    assert t.edge_face_count.tolist() == [1, 1, 2, 1, 1, 1, 1, 1]
    assert t.half_edge_faces([1, 2, 0, 5], [2, 1, 1, 4]).tolist() == [0, 1, 0, -1]
    twin = t.half_edge_twin
    assert twin[1] == 3 and twin[3] == 1 and np.sum(twin >= 0) == 2   # 1->2 (face 0) and 2->1 (face 1)
    labels, count = t.face_components()
    assert labels.tolist() == [0, 0, 1] and count == 2
    assert t.face_components([[2, 1]])[0].tolist() == [0, 1, 2]       # cut along 1-2: three pieces
    assert t.face_components([[0, 3]])[1] == 2                         # not an edge: ignored
    lo, hi = t.edge_value_range([7, 9, 7])
    assert (lo != hi).tolist() == [False, False, True, False, False, False, False, False]


def test_joint_graph_is_public_and_reused():
    ring = trimesh.creation.cylinder(radius=0.1, height=0.2, sections=32)
    graph = stitching.JointGraph(ring)
    assert graph.topology.weld == "lowest" and graph.mesh is ring
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    circle = np.stack([0.1 * np.cos(t), 0.1 * np.sin(t), np.full_like(t, 0.1)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (64, 1))
    a = stitching.match_loop(circle, normals, ring)
    b = stitching.match_loop(circle, normals, graph)
    assert a.matched and np.array_equal(a.joint_loop, b.joint_loop) and a.mean_cost == b.mean_cost
