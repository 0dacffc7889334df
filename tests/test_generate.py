"""The procedural generators: valid solids, labels, styles, exact containment, speed."""
import time
from collections import Counter

import manifold3d as mf
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import data_gen
from data_gen import chairs, mugs
from data_gen import primitives as pr
from data_gen.solid import _part_solid

PROPERTY = settings(max_examples=100, deadline=None, derandomize=True, database=None)


def _check_solid(shape, category):
    mesh = shape.mesh
    assert mesh.is_watertight, "holes in the surface"
    assert mesh.is_winding_consistent, "inconsistent winding"
    assert mesh.volume > 0, "inside out or empty"
    # no degenerate triangles (build_shape simplifies them away); smallest seen in 1400 seeds: 1.2e-14
    assert mesh.area_faces.min() > 0
    components = trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(mesh.faces)))
    assert len(components) == 1, f"{len(components)} bodies"
    lo, hi = mesh.bounds
    assert abs(np.linalg.norm(hi - lo) - 1.0) < 1e-9
    assert np.abs((lo + hi) / 2).max() < 1e-9
    labels = shape.face_labels
    assert labels.dtype == np.int64 and labels.shape == (len(mesh.faces),)
    assert shape.part_names == list(data_gen.PART_NAMES[category])
    assert labels.min() >= 0 and labels.max() < len(shape.part_names)
    assert shape.category == category
    assert all(isinstance(v, float) for v in shape.params.values())


def _label_mean(shape, name, axis):
    faces = shape.mesh.faces[shape.face_labels == shape.part_names.index(name)]
    return shape.mesh.vertices[faces.ravel(), axis].mean()


@PROPERTY
@given(seed=st.integers(0, 10**6))
def test_chair_is_a_valid_labelled_solid(seed):
    shape = data_gen.generate("chair", seed)
    _check_solid(shape, "chair")
    expected = {"back", "seat", "leg"} | (set() if shape.style["arms"] == "none" else {"arm"})
    assert set(shape.present_parts) == expected
    counts = np.bincount(shape.face_labels, minlength=4)
    assert (counts[[0, 1, 2]] > 0).all() and (counts[3] > 0) == (shape.style["arms"] != "none")
    # y up: the legs reach the floor and the back is the highest part
    y = shape.mesh.vertices[:, 1]
    leg_faces = shape.mesh.faces[shape.face_labels == 2]
    assert shape.mesh.vertices[leg_faces.ravel(), 1].min() == pytest.approx(y.min(), abs=1e-12)
    back_faces = shape.mesh.faces[shape.face_labels == 0]
    assert shape.mesh.vertices[back_faces.ravel(), 1].max() == pytest.approx(y.max(), abs=1e-12)
    # the chair faces +z: its back lies behind the seat
    assert _label_mean(shape, "back", 2) < _label_mean(shape, "seat", 2)


@PROPERTY
@given(seed=st.integers(0, 10**6))
def test_mug_is_a_valid_labelled_solid(seed):
    shape = data_gen.generate("mug", seed)
    _check_solid(shape, "mug")
    assert set(shape.present_parts) == {"body", "handle"}
    body = shape.mesh.faces[shape.face_labels == 0]
    assert shape.mesh.vertices[body.ravel(), 1].min() == pytest.approx(shape.mesh.bounds[0, 1], abs=1e-12)
    assert _label_mean(shape, "handle", 0) > _label_mean(shape, "body", 0)  # handle on +x


@pytest.mark.parametrize("category", data_gen.CATEGORIES)
def test_same_seed_same_shape(category):
    a, b = data_gen.generate(category, 11), data_gen.generate(category, 11)
    assert a.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()
    assert a.mesh.faces.tobytes() == b.mesh.faces.tobytes()
    assert a.face_labels.tobytes() == b.face_labels.tobytes()
    assert a.style == b.style and a.params == b.params
    c = data_gen.generate(category, 12)
    assert a.params != c.params
    assert data_gen.generate(category, np.int64(11)).mesh.faces.tobytes() == a.mesh.faces.tobytes()


@pytest.fixture(scope="module")
def chair_styles():
    # style and params are drawn before any geometry: chair_parts is the cheap way to survey 300 seeds
    return [chairs.chair_parts(np.random.default_rng(s))[1:] for s in range(300)]


def test_every_chair_style_is_reachable(chair_styles):
    for key, options in [("legs", chairs.LEG_STYLES), ("back", chairs.BACK_STYLES),
                         ("arms", chairs.ARM_STYLES)]:
        seen = Counter(style[key] for style, _ in chair_styles)
        assert set(seen) == set(options), key
    # barred backs are the rare style: measured 35 of 300 (11.7 %), allowed 5-20 %
    bars = sum(style["back"] == "bars" for style, _ in chair_styles)
    assert 0.05 * 300 <= bars <= 0.20 * 300


def test_chair_styles_match_generate(chair_styles):
    for seed in (0, 1, 2):
        shape = data_gen.generate("chair", seed)
        assert shape.style == chair_styles[seed][0]
        assert shape.params == pytest.approx(chair_styles[seed][1])


def test_chair_dimensions_vary_continuously(chair_styles):
    for name, lo, hi in [("seat_width", 0.40, 0.60), ("seat_height", 0.38, 0.50),
                         ("back_height", 0.30, 0.60), ("leg_thickness", 0.025, 0.055)]:
        values = np.array([params[name] for _, params in chair_styles if name in params])
        assert len(np.unique(values)) > 0.9 * len(values)
        assert values.min() < lo + 0.1 * (hi - lo) and values.max() > hi - 0.1 * (hi - lo)
    counts = {params["bar_count"] for style, params in chair_styles if style["back"] == "bars"}
    assert counts == {3.0, 4.0, 5.0, 6.0, 7.0}


def test_every_mug_style_is_reachable():
    styles = [mugs.mug_parts(np.random.default_rng(s))[1] for s in range(100)]
    for key, options in [("body", mugs.BODY_STYLES), ("handle", mugs.HANDLE_STYLES)]:
        assert {s[key] for s in styles} == set(options), key
    assert len({(s["body"], s["handle"]) for s in styles}) == 9


def _winding_number(mesh, points, chunk=64):
    """Generalised winding number (van Oosterom-Strackee solid angles), independent of the generator."""
    tri = mesh.vertices[mesh.faces]
    out = []
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk, None, None, :]
        a, b, c = (tri[None, :, k, :] - p[:, :, 0, :] for k in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("nfi,nfi->nf", a, b) * lc
               + np.einsum("nfi,nfi->nf", b, c) * la + np.einsum("nfi,nfi->nf", c, a) * lb)
        out.append(np.arctan2(det, den).sum(axis=1) / (2 * np.pi))
    return np.concatenate(out)


@pytest.mark.parametrize("category,seed", [("chair", 1), ("chair", 4), ("chair", 7), ("mug", 4), ("mug", 5)])
def test_contains_agrees_with_winding_number(category, seed):
    shape = data_gen.generate(category, seed)
    rng = np.random.default_rng(seed)
    lo, hi = shape.mesh.bounds
    uniform = rng.uniform(lo, hi, size=(300, 3))
    on_surface, faces = trimesh.sample.sample_surface(shape.mesh, 150, seed=seed)
    offset = shape.mesh.face_normals[faces] * 1e-4
    points = np.concatenate([uniform, on_surface + offset, on_surface - offset])
    w = _winding_number(shape.mesh, points)
    # away from the surface the winding number is 0 or 1 to within round-off
    assert np.abs(w - np.round(w)).max() < 1e-6
    inside = shape.contains(points)
    assert np.array_equal(inside, w > 0.5)
    near = inside[300:]
    assert near[:150].sum() < 15 and near[150:].sum() > 135  # offsets out are out, offsets in are in


def _generator_frame(parts):
    """(centre, scale) that build_shape used to normalise these parts."""
    union = mf.Manifold.batch_boolean([_part_solid(p) for p in parts.values()], mf.OpType.Add)
    box = np.array(union.bounding_box())
    return (box[:3] + box[3:]) / 2, 1.0 / np.linalg.norm(box[3:] - box[:3])


@pytest.mark.parametrize("seed", [4, 5, 6, 11, 12, 13])
def test_handle_stays_out_of_the_cavity(seed):
    parts, style, params = mugs.mug_parts(np.random.default_rng(seed))
    handle = _part_solid(parts["handle"])
    cavity = mugs.cavity(style["body"], params)
    assert (handle ^ cavity).volume() < 1e-15  # generator units (m^3): nothing shared

    shape = data_gen.generate("mug", seed)
    centre, scale = _generator_frame(parts)
    frame_centre, frame_scale = mugs.generator_frame(shape)  # the same frame from bounds and params
    assert np.abs(frame_centre - centre).max() < 1e-12 and abs(frame_scale / scale - 1) < 1e-12
    body_style = shape.style["body"]
    y = np.linspace(params["floor"] + 0.003, params["height"] - 0.003, 25)
    theta = np.linspace(-0.6, 0.6, 13)  # facing the handle (+x)
    yy, tt = np.meshgrid(y, theta)
    r_in = mugs.outer_radius(body_style, params, yy) - params["wall"]

    def frame(r):
        gen = np.stack([r * np.cos(tt), yy, r * np.sin(tt)], -1).reshape(-1, 3)
        return (gen - centre) * scale

    assert not shape.contains(frame(r_in - 0.001)).any(), "solid inside the cup"
    assert shape.contains(frame(r_in + 0.5 * params["wall"])).all(), "the wall is missing"
    # no handle face lies inside the cup (faces of the inner wall belong to the body)
    verts = shape.mesh.vertices[shape.mesh.faces[shape.face_labels == 1].ravel()] / scale + centre
    r = np.hypot(verts[:, 0], verts[:, 2])
    inner = mugs.outer_radius(body_style, params, verts[:, 1]) - params["wall"]
    assert (r > inner + 0.2 * params["wall"]).all()


def test_time_per_shape():
    data_gen.generate("chair", 0)
    start = time.perf_counter()
    for seed in range(10):
        data_gen.generate("chair", seed)
        data_gen.generate("mug", seed)
    mean = (time.perf_counter() - start) / 20
    # measured 0.019 s (chair 0.0125 s, mug 0.025 s, slowest mug 0.045 s) on a shared 2-core CPU; limit 0.2 s
    assert mean < 0.2


def test_face_counts_are_moderate():
    for category, seed in [("chair", s) for s in range(5)] + [("mug", s) for s in range(5)]:
        n = len(data_gen.generate(category, seed).mesh.faces)
        # measured over seeds 0-999: chairs 276-2860 faces, mugs 1044-2960
        assert 200 <= n <= 8000, (category, seed, n)


@pytest.mark.parametrize("seed", [1.0, 2.5, True, "3", None, -1])
def test_bad_seed_raises(seed):
    with pytest.raises(ValueError, match="seed"):
        data_gen.generate("chair", seed)


@pytest.mark.parametrize("category", ["table", "Chair", 3, None])
def test_unknown_category_raises(category):
    with pytest.raises(ValueError, match="category"):
        data_gen.generate(category, 0)


def test_primitives_are_convex_and_sized():
    pieces = [pr.box((1, 2, 3), (1, 0, 0), pr.rotation((0, 1, 0), 0.3)),
              pr.rounded_box((1, 0.2, 1), 0.3, corners=(1, 0, 1, 0)),
              pr.cylinder((0, 0, 0), (1, 1, 0), 0.2, 0.1),
              pr.capsule((0, 0, 0), (0, 0, 1), 0.25),
              pr.revolve([0, 0.5, 1], [0.8, 1.0, 0.8])] + pr.tube([(0, 0, 0), (1, 0, 0), (2, 0, 0), (2, 1, 0)], 0.1)
    for p in pieces:
        assert abs(p.volume() - mf.Manifold.batch_hull([p]).volume()) < 1e-12
    assert pr.box((1, 2, 3)).volume() == pytest.approx(6.0)
    assert len(pr.tube([(0, 0, 0), (1, 0, 0), (2, 0, 0), (2, 1, 0)], 0.1)) == 2  # straight run merged
    cap = pr.capsule((0, 0, 0), (0, 0, 1), 0.25, segments=64)
    assert cap.volume() == pytest.approx(np.pi * 0.25**2 + 4 / 3 * np.pi * 0.25**3, rel=0.01)


def test_primitives_refuse_bad_input():
    with pytest.raises(ValueError, match="concave"):
        pr.revolve([0, 0.5, 1], [1.0, 0.5, 1.0])  # an hourglass is not convex
    with pytest.raises(ValueError, match="size"):
        pr.box((1, -1, 1))
    with pytest.raises(ValueError, match="radius"):
        pr.rounded_box((1, 1, 1), 0.6)
    with pytest.raises(ValueError, match="polyline"):
        pr.tube([(0, 0, 0)], 0.1)


# ----------------------------------------------------------------------------- design families

NEW_FAMILIES = [(c, f) for c in data_gen.CATEGORIES for f in data_gen.FAMILIES[c] if f != "classic"]
FAMILY_SEEDS = range(20)
#: smallest share of the surface area of any present part (classic: chair 8 %, mug handle 2.1 %;
#: measured over 300 seeds per family: chair parts >= 6.3 %, mug handles >= 2.0 % (top tabs))
MIN_SHARE = {"chair": 0.05, "mug": 0.015}


def test_families_table():
    assert set(data_gen.FAMILIES) == set(data_gen.CATEGORIES)
    assert data_gen.FAMILIES["chair"] == ("classic", "spindle_back", "round_seat", "stool", "panel_legs",
                                          "resting_arms", "cantilever")
    assert data_gen.FAMILIES["mug"] == ("classic", "rimmed", "conical", "bowl", "slanted_handle",
                                        "top_handle", "flat_handle")


def test_classic_family_is_the_original_generator():
    # style, params and face counts of seeds 0-39 as generated before families existed
    import hashlib
    import json
    for category, expected in [("chair", "d195f6d1fb18b14a"), ("mug", "57a11ded96398ce8")]:
        h = hashlib.sha256()
        for s in range(40):
            shape = data_gen.generate(category, s)
            assert shape.family == "classic" and "family" not in shape.style
            record = [shape.style, shape.params, len(shape.mesh.faces)]
            h.update(json.dumps(record, sort_keys=True).encode())
        assert h.hexdigest()[:16] == expected, category
    for category in data_gen.CATEGORIES:
        a, b = data_gen.generate(category, 5), data_gen.generate(category, 5, family="classic")
        assert a.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()
        assert a.mesh.faces.tobytes() == b.mesh.faces.tobytes()
        assert a.face_labels.tobytes() == b.face_labels.tobytes()
        assert a.style == b.style and a.params == b.params


@pytest.mark.parametrize("category,family", NEW_FAMILIES)
def test_family_shapes_are_valid_labelled_solids(category, family):
    styles = []
    for seed in FAMILY_SEEDS:
        shape = data_gen.generate(category, seed, family=family)
        assert shape.family == family and shape.seed == seed
        _check_solid(shape, category)
        mesh, labels = shape.mesh, shape.face_labels
        present = set(shape.present_parts)
        area = mesh.area_faces
        for name in present:
            share = area[labels == shape.part_names.index(name)].sum() / area.sum()
            assert share > MIN_SHARE[category], (seed, name, share)
        y = mesh.vertices[:, 1]
        if category == "chair":
            assert {"seat", "leg"} <= present <= {"back", "seat", "leg", "arm"}
            if family != "stool":
                assert "back" in present
            legs = mesh.faces[labels == 2].ravel()
            assert mesh.vertices[legs, 1].min() == pytest.approx(y.min(), abs=1e-12)
            if "back" in present:
                back = mesh.faces[labels == 0].ravel()
                assert mesh.vertices[back, 1].max() == pytest.approx(y.max(), abs=1e-12)
                assert _label_mean(shape, "back", 2) < _label_mean(shape, "seat", 2)  # faces +z
        else:
            assert present == {"body", "handle"}
            body = mesh.faces[labels == 0].ravel()
            assert mesh.vertices[body, 1].min() == pytest.approx(y.min(), abs=1e-12)
            assert _label_mean(shape, "handle", 0) > _label_mean(shape, "body", 0)  # handle on +x
            assert abs(_label_mean(shape, "handle", 2)) < 0.02  # in the x-y plane
        styles.append(shape.style)
    # the family's styles vary: every style key takes two values or more in 20 seeds
    for key in styles[0]:
        assert len({s[key] for s in styles}) >= 2, key


def test_family_special_features():
    stool = [data_gen.generate("chair", s, family="stool") for s in range(8)]
    assert {"back" in s.present_parts for s in stool} == {True, False}  # with and without a low back
    assert all("arm" not in s.present_parts for s in stool)
    # a top handle touches the body once: the handle's faces form one open patch
    for seed in range(4):
        mug = data_gen.generate("mug", seed, family="top_handle")
        handle = mug.part_mesh("handle")
        assert len(trimesh.graph.connected_components(handle.face_adjacency,
                                                      nodes=np.arange(len(handle.faces)))) == 1
        assert len(handle.outline().entities) == 1, mug.style  # one boundary loop: one joint
        loop = data_gen.generate("mug", seed, family="slanted_handle").part_mesh("handle")
        assert len(loop.outline().entities) == 2  # two joints
    bowl = data_gen.generate("mug", 0, family="bowl")
    extent = bowl.mesh.extents
    assert extent[2] > extent[1]  # wider than tall


@pytest.mark.parametrize("category,family", NEW_FAMILIES[::3])
def test_same_seed_same_family_shape(category, family):
    a, b = data_gen.generate(category, 11, family), data_gen.generate(category, 11, family=family)
    assert a.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()
    assert a.mesh.faces.tobytes() == b.mesh.faces.tobytes()
    assert a.face_labels.tobytes() == b.face_labels.tobytes()
    assert a.style == b.style and a.params == b.params
    assert all(isinstance(v, float) for v in a.params.values())
    assert data_gen.generate(category, 12, family=family).params != a.params
    assert data_gen.generate(category, 11).params != a.params


def test_family_streams_are_separate():
    from data_gen.generate import family_rng
    draws = {f: family_rng("chair", f, 3).random(4).tobytes() for f in data_gen.FAMILIES["chair"]}
    assert len(set(draws.values())) == len(draws)
    assert draws["classic"] == np.random.default_rng(3).random(4).tobytes()
    assert family_rng("mug", "bowl", 3).random() != family_rng("mug", "bowl", 4).random()


@pytest.mark.parametrize("family", ["wooden", "Classic", "", None, 3, "bowl"])
def test_unknown_family_raises(family):
    with pytest.raises(ValueError, match="family") as err:
        data_gen.generate("chair", 0, family=family)
    assert "spindle_back" in str(err.value) and "cantilever" in str(err.value)  # names the valid ones
