"""Tests for coalesce_lite.viz: deterministic, correctly sized, non-blank renders
with the part colours where the parts are; figures; atomic PNG writes."""
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import manifold3d as mf
import matplotlib.pyplot as plt
import numpy as np
import pytest
import trimesh
from PIL import Image

from coalesce_lite import viz
from data_gen.solid import Part, build_shape


def _box(centre, size):
    return mf.Manifold.cube(list(size), center=True).translate(list(centre))


@pytest.fixture(scope="module")
def stool():
    """A toy two-part chair: a seat slab (label 1) on one thick leg (label 2)."""
    parts = {"seat": Part([_box((0, 0.5, 0), (0.6, 0.08, 0.6))]),
             "leg": Part([_box((0, 0.2, 0), (0.12, 0.56, 0.12))])}
    return build_shape("chair", ["back", "seat", "leg", "arm"], parts, seed=0, style={}, params={})


@pytest.fixture(scope="module")
def seat_back():
    """A toy two-part chair with a back (label 0) standing on a seat (label 1)."""
    parts = {"seat": Part([_box((0, 0.0, 0), (0.6, 0.08, 0.6))]),
             "back": Part([_box((0, 0.33, -0.27), (0.6, 0.6, 0.06))])}
    return build_shape("chair", ["back", "seat", "leg", "arm"], parts, seed=0, style={}, params={})


def _chroma(rgb):
    rgb = np.asarray(rgb, dtype=np.float64).reshape(-1, 3)
    return rgb / np.maximum(rgb.sum(axis=1, keepdims=True), 1e-9)


def _part_fractions(img, names):
    """Fraction of the image whose pixel chromaticity is closest to each part colour.

    Shading scales a colour (ambient + diffuse) and adds a little white
    (specular), so chromaticity (rgb / sum) identifies the part robustly.
    Background and near-grey pixels are left out.
    """
    px = img.reshape(-1, 3).astype(np.float64)
    bg = np.round(np.asarray(viz.BACKGROUND) * 255)
    fg = np.abs(px - bg).max(axis=1) > 12
    sat = px.max(axis=1) - px.min(axis=1) > 25
    keep = fg & sat
    ref = _chroma([viz.PART_COLORS[n] for n in names])
    d = np.linalg.norm(_chroma(px[keep])[:, None, :] - ref[None], axis=2)
    nearest = np.argmin(d, axis=1)
    close = d[np.arange(len(d)), nearest] < 0.06
    masks = {}
    for k, n in enumerate(names):
        m = np.zeros(len(px), dtype=bool)
        m[np.flatnonzero(keep)[(nearest == k) & close]] = True
        masks[n] = m.reshape(img.shape[:2])
    return {n: m.mean() for n, m in masks.items()}, masks


# ----------------------------------------------------------------------------- palette

def test_palette_covers_course_parts_and_is_distinct():
    names = ["back", "seat", "leg", "arm", "body", "handle", "wing", "tail", "engine"]
    assert all(n in viz.PART_COLORS for n in names)
    cols = np.array([viz.PART_COLORS[n] for n in names])
    assert cols.min() >= 0 and cols.max() <= 1
    d = np.linalg.norm(cols[:, None] - cols[None], axis=2) + np.eye(len(cols))
    assert d.min() > 0.15  # measured 0.17 (seat vs body: never in the same category)
    # every part colour differs from the background
    assert np.linalg.norm(cols - np.asarray(viz.BACKGROUND), axis=1).min() > 0.4  # measured 0.68


def test_fallback_colour_is_deterministic_and_valid():
    a, b = viz.part_color("cushion"), viz.part_color("cushion")
    assert a == b and len(a) == 3 and all(0 <= c <= 1 for c in a)
    assert viz.part_color("cushion") != viz.part_color("footrest")
    # the same in a fresh interpreter (no per-process hash seed)
    code = "from coalesce_lite.viz import part_color; print(part_color('cushion'))"
    env = dict(os.environ, PYTHONHASHSEED="123")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == str(a)
    assert out.stderr == ""  # importing viz prints nothing (no X or IProgress warnings)


# ----------------------------------------------------------------------------- render_shape

def test_render_shape_deterministic_sized_not_blank(stool):
    a = viz.render_shape(stool.mesh, stool.face_labels, stool.part_names, title="stool")
    b = viz.render_shape(stool.mesh, stool.face_labels, stool.part_names, title="stool")
    assert a.shape == (480, 480, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert len(np.unique(a.reshape(-1, 3), axis=0)) > 500  # measured 1490 (shading, anti-aliasing)
    bg = np.round(np.asarray(viz.BACKGROUND) * 255)
    for corner in (a[:10, :10], a[:10, -10:], a[-10:, :10], a[-10:, -10:]):
        assert np.abs(corner.reshape(-1, 3) - bg).max() <= 1
    c = viz.render_shape(stool.mesh, stool.face_labels, stool.part_names, size=(200, 160))
    assert c.shape == (160, 200, 3)


def test_render_shape_part_colours_where_parts_are(stool):
    img = viz.render_shape(stool.mesh, stool.face_labels, stool.part_names)
    frac, masks = _part_fractions(img, ["seat", "leg", "back", "arm"])
    # measured: seat 0.136, leg 0.038 of the image; absent parts 0
    assert frac["seat"] > 0.07 and frac["leg"] > 0.01
    assert frac["seat"] > 2 * frac["leg"]
    assert frac["back"] < 0.001 and frac["arm"] < 0.001
    # the leg stands below the seat in the picture (image rows grow downwards)
    rows = np.arange(img.shape[0])[:, None]
    seat_row = (rows * masks["seat"]).sum() / masks["seat"].sum()
    leg_row = (rows * masks["leg"]).sum() / masks["leg"].sum()
    assert leg_row > seat_row + 70  # measured 139 px apart


def test_render_shape_other_toy_shows_both_parts(seat_back):
    img = viz.render_shape(seat_back.mesh, seat_back.face_labels, seat_back.part_names, edges=True)
    frac, masks = _part_fractions(img, ["seat", "back", "leg"])
    assert frac["seat"] > 0.06 and frac["back"] > 0.06 and frac["leg"] < 0.001  # measured 0.131, 0.158, 0
    rows = np.arange(img.shape[0])[:, None]
    assert (rows * masks["back"]).sum() / masks["back"].sum() < (rows * masks["seat"]).sum() / masks["seat"].sum()


def test_render_shape_validates(stool):
    m, lab, names = stool.mesh, stool.face_labels, stool.part_names
    with pytest.raises(ValueError, match="face_labels"):
        viz.render_shape(m, lab[:-1], names)
    with pytest.raises(ValueError, match="face_labels"):
        viz.render_shape(m, lab + 10, names)
    with pytest.raises(ValueError, match="size"):
        viz.render_shape(m, lab, names, size=(0, 10))
    with pytest.raises(ValueError, match="camera"):
        viz.render_shape(m, lab, names, camera="sofa")
    with pytest.raises(ValueError, match="camera"):
        viz.render_shape(m, lab, names, camera=[(1, 2), (0, 0, 0)])
    # explicit camera works
    img = viz.render_shape(m, lab, names, camera=[(0, 0, 2.5), (0, 0, 0), (0, 1, 0)], size=(64, 64))
    assert img.shape == (64, 64, 3)


# ----------------------------------------------------------------------------- render_parts

def _open_parts(shape):
    """Open toy parts: the back's front face and the seat's top face (rectangles)."""
    back, seat = shape.part_mesh("back"), shape.part_mesh("seat")
    return {"back": back.submesh([np.flatnonzero(back.face_normals[:, 2] > 0.5)], append=True),
            "seat": seat.submesh([np.flatnonzero(seat.face_normals[:, 1] > 0.5)], append=True)}


def test_render_parts_draws_loops(seat_back):
    parts = _open_parts(seat_back)
    with_loops = viz.render_parts(parts, size=(320, 320))
    without = viz.render_parts(parts, loops=False, size=(320, 320))
    assert np.array_equal(with_loops, viz.render_parts(parts, size=(320, 320)))
    dark = lambda im: int((im.reshape(-1, 3).max(axis=1) < 60).sum())  # noqa: E731
    assert dark(with_loops) > dark(without) + 500  # loops add dark pixels (measured 1064 vs 0)
    frac, _ = _part_fractions(without, ["seat", "back"])
    assert frac["seat"] > 0.05 and frac["back"] > 0.07  # measured 0.099, 0.144


def test_render_parts_open_mesh_both_sides(seat_back):
    """An open part (the back's faces only) seen from behind still shows colour."""
    half = _open_parts(seat_back)["back"]  # the front face only, seen from behind
    behind = viz.render_parts({"back": half}, loops=False, camera=[(0, 0, -2.5), (0, 0, 0), (0, 1, 0)],
                              size=(128, 128))
    bg = np.round(np.asarray(viz.BACKGROUND) * 255)
    assert (np.abs(behind.reshape(-1, 3) - bg).max(axis=1) > 30).mean() > 0.1  # measured 0.21


def test_render_parts_validates(seat_back):
    with pytest.raises(ValueError, match="non-empty dict"):
        viz.render_parts({})
    with pytest.raises(ValueError, match="trimesh"):
        viz.render_parts({"seat": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="empty"):
        viz.render_parts({"seat": trimesh.Trimesh()})


def test_render_assembly_colours_parts_and_joint(seat_back):
    parts = _open_parts(seat_back)
    joint = trimesh.creation.box(extents=(0.3, 0.08, 0.08))          # a stand-in joint at the origin
    img = viz.render_assembly(parts, joint, size=(240, 240))
    assert np.array_equal(img, viz.render_assembly(parts, joint, size=(240, 240)))
    near = lambda im, rgb: int((np.abs(im.astype(int) - np.round(np.asarray(rgb) * 255)).max(axis=2)  # noqa: E731
                                < 40).sum())
    alone = viz.render_assembly(parts, None, size=(240, 240))
    # joint-coloured pixels come with the joint (measured 1327 with it, 220 without: margin 2x on 3x)
    assert near(img, viz.JOINT_COLOR) > 3 * max(near(alone, viz.JOINT_COLOR), 100)
    assert near(img, viz.part_color("seat")) > 1000                    # the parts are still drawn (5691)
    only_joint = viz.render_assembly({}, joint, size=(64, 64), category="chair")
    assert only_joint.shape == (64, 64, 3)
    with pytest.raises(ValueError, match="nothing to render"):
        viz.render_assembly({}, trimesh.Trimesh())
    with pytest.raises(ValueError, match="joint must be"):
        viz.render_assembly(parts, "joint")
    with pytest.raises(ValueError, match="unknown category"):
        viz.render_assembly(parts, joint, category="sofa")


def test_render_mesh_single_colour_and_holes():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.4)
    img = viz.render_mesh(sphere, size=(128, 128))
    bg = np.round(np.asarray(viz.BACKGROUND) * 255)
    assert (np.abs(img.reshape(-1, 3) - bg).max(axis=1) > 30).mean() > 0.2     # measured 0.39
    open_sphere = trimesh.Trimesh(sphere.vertices, sphere.faces[10:], process=False)
    dark = lambda im: int((im.reshape(-1, 3).max(axis=1) < 60).sum())  # noqa: E731
    holes = viz.render_mesh(open_sphere, loops=True, size=(128, 128))
    assert dark(holes) > dark(viz.render_mesh(open_sphere, size=(128, 128))) + 50   # measured 130 vs 23
    with pytest.raises(ValueError, match="color"):
        viz.render_mesh(sphere, color=(2, 0, 0))
    with pytest.raises(ValueError, match="trimesh"):
        viz.render_mesh(np.zeros((3, 3)))


# ----------------------------------------------------------------------------- points and samples

def test_render_points_labels_and_colours(stool):
    pts, fi = trimesh.sample.sample_surface_even(stool.mesh, 2000, seed=0)
    lab = stool.face_labels[fi]
    img = viz.render_points(pts, labels=lab, part_names=stool.part_names, size=(256, 256))
    assert np.array_equal(img, viz.render_points(pts, labels=lab, part_names=stool.part_names, size=(256, 256)))
    frac, _ = _part_fractions(img, ["seat", "leg", "back"])
    assert frac["seat"] > 0.04 and frac["leg"] > 0.012 and frac["back"] < 0.001  # measured 0.086, 0.024
    red = viz.render_points(pts, colors=(0.9, 0.1, 0.1), normals=stool.mesh.face_normals[fi], size=(128, 128))
    px = red.reshape(-1, 3).astype(int)
    assert ((px[:, 0] - px[:, 1] > 60)).mean() > 0.03  # measured 0.064
    with pytest.raises(ValueError, match="part_names"):
        viz.render_points(pts, labels=lab)
    with pytest.raises(ValueError, match="labels"):
        viz.render_points(pts, labels=lab[:10], part_names=stool.part_names)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        viz.render_points(pts[:, :2])
    with pytest.raises(ValueError, match="colors"):
        viz.render_points(pts, colors=np.ones((5, 3)))
    with pytest.raises(ValueError, match="normals"):
        viz.render_points(pts, normals=np.ones((5, 3)))


def test_render_samples_groups_and_colours(seat_back):
    rng = np.random.default_rng(0)
    joint = rng.normal((0, 0.05, -0.25), 0.04, (1500, 3))
    far = rng.uniform(-0.5, 0.5, (500, 3))
    pts = np.concatenate([joint, far]).astype(np.float32)
    samples = SimpleNamespace(points=pts, occupancy=seat_back.contains(pts).astype(np.uint8),
                              group=np.r_[np.zeros(1500), np.full(500, 2)].astype(np.int8))
    assert samples.occupancy[:1500].mean() > 0.1  # both inside and outside joint samples exist
    img = viz.render_samples(samples, mesh=seat_back.mesh, size=(256, 256))
    assert np.array_equal(img, viz.render_samples(samples, mesh=seat_back.mesh, size=(256, 256)))
    px = img.reshape(-1, 3).astype(int)
    blue = (px[:, 2] - px[:, 0] > 60).mean()
    yellow = ((px[:, 0] - px[:, 2] > 60) & (px[:, 1] - px[:, 2] > 40)).mean()
    assert blue > 0.0025 and yellow > 0.006  # measured 0.0049, 0.0122
    only_far = viz.render_samples(samples, groups=(2,), size=(256, 256)).reshape(-1, 3).astype(int)
    assert ((only_far[:, 0] - only_far[:, 2] > 60) & (only_far[:, 1] - only_far[:, 2] > 40)).mean() < 1e-3
    with pytest.raises(ValueError, match="occupancy"):
        viz.render_samples(SimpleNamespace(points=pts, group=samples.group))
    with pytest.raises(ValueError, match="one entry per point"):
        viz.render_samples(SimpleNamespace(points=pts, occupancy=samples.occupancy[:5], group=samples.group))
    with pytest.raises(ValueError, match="groups"):
        viz.render_samples(samples, groups=(3,))


# ----------------------------------------------------------------------------- figures and files

def test_show_grid_titles_and_axes():
    imgs = [np.full((20, 30, 3), v, np.uint8) for v in (0, 80, 160, 240, 255)]
    fig = viz.show_grid(imgs, titles=list("abcde"), ncols=2)
    try:
        axes = fig.get_axes()
        assert len(axes) == 6  # 3 rows x 2 columns
        assert [ax.get_title() for ax in axes[:5]] == list("abcde")
        assert all(not ax.axison for ax in axes)
    finally:
        plt.close(fig)
    fig = viz.show_grid([imgs[0], None, imgs[1]], ncols=3)  # None: an empty panel
    try:
        assert [len(ax.images) for ax in fig.get_axes()] == [1, 0, 1]
    finally:
        plt.close(fig)
    with pytest.raises(ValueError, match="titles"):
        viz.show_grid(imgs, titles=["a"])
    with pytest.raises(ValueError, match="images"):
        viz.show_grid([])
    with pytest.raises(ValueError, match=r"images\[0\]"):
        viz.show_grid([np.zeros((4, 4))])


def test_save_png_array_and_figure(tmp_path):
    img = np.zeros((12, 16, 3), np.uint8)
    img[:, :8] = (255, 0, 0)
    out = viz.save_png(img, tmp_path / "sub" / "a.png")
    assert out == tmp_path / "sub" / "a.png"
    assert np.array_equal(np.asarray(Image.open(out).convert("RGB")), img)
    fig = viz.show_grid([img, img], titles=["x", "y"])
    try:
        viz.save_png(fig, str(tmp_path / "fig.png"))
    finally:
        plt.close(fig)
    assert Image.open(tmp_path / "fig.png").size[0] > 100
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.png", "fig.png", "sub"]  # no temp files left
    with pytest.raises(ValueError, match=r"\.png"):
        viz.save_png(img, tmp_path / "a.jpg")
    with pytest.raises(ValueError, match="shape"):
        viz.save_png(np.zeros((4, 4)), tmp_path / "b.png")
    with pytest.raises(ValueError, match="folder"):
        viz.save_png(img, tmp_path / "sub" / "a.png" / "c.png")


def test_save_png_is_atomic(tmp_path, monkeypatch):
    """A write that fails half-way leaves the old file intact and no temporary file."""
    target = tmp_path / "keep.png"
    old = np.full((8, 8, 3), 7, np.uint8)
    viz.save_png(old, target)
    before = target.read_bytes()
    fig = plt.figure()

    def broken_savefig(f, **kw):
        f.write(b"\x89PNG half")
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", broken_savefig)
    try:
        with pytest.raises(RuntimeError, match="disk full"):
            viz.save_png(fig, target)
    finally:
        plt.close(fig)
    assert target.read_bytes() == before
    assert [p.name for p in Path(tmp_path).iterdir()] == ["keep.png"]


def test_field_slice_and_joint_close_up_on_an_untrained_network():
    import data_gen
    from coalesce_lite.nn.joint import JointSynthesisNet
    net = JointSynthesisNet("mug", seed=0).eval()
    mug = data_gen.generate("mug", 0)
    s = viz.field_slice(net, mug, axis=2, half=0.3, res=16)
    assert s["field"].shape == s["truth"].shape == s["eroded"].shape == (16, 16)
    assert s["labels"] == ("x", "y") and s["plane"].startswith("z = ")
    assert not (s["eroded"] & ~s["truth"]).any()
    assert viz.field_slice(net, mug, axis=1, res=4)["labels"] == ("x", "z")
    with pytest.raises(ValueError, match="axis must be"):
        viz.field_slice(net, mug, axis=3)
    fig = viz.plot_field_slices({"mug": s})
    assert len(fig.axes) >= 4
    plt.close(fig)
    surface, centre, lo, hi = viz.joint_close_up(net, mug, 0.2, n=12)
    assert np.allclose(hi - lo, 0.4) and np.allclose((lo + hi) / 2, centre)
    if len(surface.faces):
        assert (surface.vertices >= lo - 1e-6).all() and (surface.vertices <= hi + 1e-6).all()


def test_crop_mesh_and_box_camera():
    box = trimesh.creation.box(extents=(2, 2, 2))
    half = viz.crop_mesh(box, np.array([0.0, -2, -2]), np.array([2.0, 2, 2]))
    assert half.vertices[:, 0].min() >= -1e-9 and np.isclose(half.vertices[:, 0].max(), 1.0)
    assert len(viz.crop_mesh(box, np.array([5.0, 5, 5]), np.array([6.0, 6, 6])).faces) == 0
    eye, focus, up = viz.box_camera("chair", np.zeros(3), 0.1)
    assert focus == (0.0, 0.0, 0.0) and np.linalg.norm(eye) > 0.5 and len(up) == 3


def test_pipeline_figure_draws_a_box_per_stage():
    stages = [(f"stage {k}", "Sec. 3", f"{k:02d}") for k in range(7)]
    fig = viz.pipeline_figure(stages, note="a note")
    ax = fig.axes[0]
    assert len([p for p in ax.patches if type(p).__name__ == "FancyBboxPatch"]) == 7
    assert len([p for p in ax.patches if type(p).__name__ == "FancyArrowPatch"]) == 6
    plt.close(fig)
    with pytest.raises(ValueError, match="triples"):
        viz.pipeline_figure([("a", "b")])


# ----------------------------------------------------------------------------- interactive view

def test_interactive_plotter_holds_every_piece_in_its_colour(seat_back):
    parts = {"seat": seat_back.part_mesh("seat"), "back": seat_back.part_mesh("back")}
    joint = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    result = SimpleNamespace(parts=parts, joint_mesh=joint, stages={})
    p = viz.interactive_plotter(result, size=(320, 240))
    colours = sorted(tuple(np.round(a.prop.color.float_rgb, 2)) for a in p.actors.values())
    want = sorted(tuple(np.round(c, 2)) for c in (viz.part_color("seat"), viz.part_color("back"),
                                                  viz.JOINT_COLOR))
    assert colours == want and tuple(p.window_size) == (320, 240)
    p.close()
    assert len(viz.interactive_plotter(joint).actors) == 1                 # a bare mesh: one actor


def test_interactive_view_refuses_bad_input_and_says_what_to_install(seat_back, monkeypatch, tmp_path):
    mesh = trimesh.creation.icosphere()
    with pytest.raises(ValueError, match="backend must be one of"):
        viz.interactive_view(mesh, backend="webgl")
    with pytest.raises(ValueError, match="ending in .html"):
        viz.interactive_view(mesh, html=tmp_path / "view.png")
    with pytest.raises(ValueError, match="shape must be an Assembly"):
        viz.interactive_view([mesh])
    with pytest.raises(ValueError, match="unknown category"):
        viz.interactive_view(mesh, category="table")
    monkeypatch.setattr(viz, "interactive_available", lambda: False)        # as without the extra
    with pytest.raises(ImportError, match=r"pip install -e \".\[interactive\]\""):
        viz.interactive_view(mesh, html=tmp_path / "view.html")
    assert not (tmp_path / "view.html").exists()
