"""Headless pictures for the course: labelled shapes, eroded parts, points, samples.

Everything renders off-screen with PyVista (VTK through EGL, no display needed)
and comes back as an ``(H, W, 3) uint8`` image, so that notebooks can put the
renders side by side with :func:`show_grid` and save them with :func:`save_png`.
Renders are deterministic: the same input gives the same pixels.

Conventions shared by the whole course

* one colour per part name (:data:`PART_COLORS`), the same in every notebook;
* a light background and one fixed camera per category (:data:`CAMERAS`):
  shapes are normalised (bbox centre at the origin, bbox diagonal 1), so a
  fixed camera frames every chair the same way and cuts nothing off.

>>> import data_gen
>>> from coalesce_lite import viz
>>> shape = data_gen.generate("chair", seed=0)
>>> img = viz.render_shape(shape.mesh, shape.face_labels, shape.part_names, title="chair 0")
>>> img.shape, img.dtype
((480, 480, 3), dtype('uint8'))
"""
from __future__ import annotations

import colorsys
import hashlib
import os
from pathlib import Path

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyvista as pv  # noqa: E402
import trimesh  # noqa: E402

from data_gen.io import atomic_write  # noqa: E402

from ._checks import check_labels, check_mesh, check_points  # noqa: E402

pv.OFF_SCREEN = True

__all__ = ["PART_COLORS", "JOINT_COLOR", "MESH_COLOR", "BACKGROUND", "CAMERAS", "SAMPLE_COLORS",
           "part_color", "render_shape", "render_parts", "render_assembly", "render_mesh",
           "render_points", "render_samples", "show_grid", "save_png", "assembly_panels", "assembly_figure",
           "network_inputs", "field_slice", "plot_field_slices", "crop_mesh", "joint_close_up", "box_camera",
           "pipeline_figure", "interactive_available", "interactive_plotter", "interactive_view",
           "INTERACTIVE_BACKENDS"]

#: RGB floats in [0, 1] for every part name of the course (ShapeNet-part names).
#: A mug's ``body`` and an airplane's ``body`` share a colour.
PART_COLORS: dict[str, tuple[float, float, float]] = {
    "back": (0.90, 0.49, 0.20),    # orange
    "seat": (0.26, 0.52, 0.78),    # blue
    "leg": (0.36, 0.67, 0.38),     # green
    "arm": (0.78, 0.38, 0.64),     # magenta
    "body": (0.35, 0.66, 0.74),    # teal
    "handle": (0.91, 0.39, 0.36),  # coral
    "wing": (0.55, 0.45, 0.78),    # violet
    "tail": (0.88, 0.72, 0.25),    # mustard
    "engine": (0.55, 0.56, 0.60),  # slate
}

#: Colour of synthesised joints (warm light grey, apart from every part colour).
JOINT_COLOR = (0.80, 0.78, 0.72)
#: Colour of a single unlabelled mesh (:func:`render_mesh`), e.g. a stitched assembly.
MESH_COLOR = (0.72, 0.74, 0.78)

#: Background of every render (light warm grey).
BACKGROUND = (0.965, 0.965, 0.955)
#: Colour of boundary loops and normals.
LINE_COLOR = (0.12, 0.12, 0.15)

#: Occupancy-sample colours: (group, occupancy) -> RGB.  Group 0 is the joint
#: volume (inside blue, outside dark yellow as in the paper's Fig. 4), groups 1
#: and 2 lie away from the joints and are drawn in paler, greyer tones.
SAMPLE_COLORS: dict[tuple[int, int], tuple[float, float, float]] = {
    (0, 1): (0.13, 0.35, 0.80),
    (0, 0): (0.78, 0.60, 0.05),
    (1, 1): (0.55, 0.64, 0.80),
    (1, 0): (0.76, 0.72, 0.58),
    (2, 1): (0.66, 0.70, 0.78),
    (2, 0): (0.70, 0.70, 0.70),
}

#: Camera per category: unit view direction (from the focal point towards the
#: camera) and view-up.  Chairs face +z (3/4 front view from slightly above);
#: mugs have the handle towards +x (seen from the front, above the rim).
CAMERAS: dict[str, dict[str, tuple[float, float, float]]] = {
    "chair": {"direction": (0.62, 0.42, 0.66), "up": (0.0, 1.0, 0.0)},
    "mug": {"direction": (0.20, 0.58, 0.79), "up": (0.0, 1.0, 0.0)},
    "airplane": {"direction": (0.55, 0.55, 0.63), "up": (0.0, 1.0, 0.0)},
}
_CATEGORY_PARTS = {
    "chair": {"back", "seat", "leg", "arm"},
    "mug": {"body", "handle"},
    "airplane": {"wing", "tail", "engine"},
}
_VIEW_ANGLE = 30.0  # degrees, VTK's default


def part_color(name: str) -> tuple[float, float, float]:
    """Colour of part ``name``: from :data:`PART_COLORS`, else a fixed hash colour.

    Parameters
    ----------
    name : str

    Returns
    -------
    rgb : tuple of 3 floats in [0, 1]

    Examples
    --------
    >>> part_color("seat") == PART_COLORS["seat"]
    True
    >>> part_color("cushion") == part_color("cushion")   # same every run
    True
    """
    if name in PART_COLORS:
        return PART_COLORS[name]
    digest = hashlib.md5(str(name).encode("utf-8")).digest()
    hue = digest[0] / 256.0
    return tuple(float(c) for c in colorsys.hsv_to_rgb(hue, 0.55, 0.80))


# --------------------------------------------------------------------------- helpers

def _check_size(size) -> tuple[int, int]:
    try:
        w, h = (int(s) for s in size)
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height) in pixels, got {size!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ValueError(f"size must be between 16 and 4096 pixels per side, got {size!r}")
    return w, h


def _category_of(names) -> str:
    names = set(names)
    for category in ("airplane", "chair", "mug"):
        if names & _CATEGORY_PARTS[category]:
            return category
    return "chair"


def _camera(camera, points: np.ndarray, default: str):
    """A pyvista camera position ``[position, focal point, view up]``.

    The focal point is the origin (shapes are centred) and the distance fits a
    sphere of radius max(0.5, farthest point), so every shape of a category is
    seen from the same place and nothing is clipped.
    """
    if camera is None:
        camera = default
    if isinstance(camera, str):
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r}: use one of {sorted(CAMERAS)} or "
                             "[position, focal_point, view_up]")
        radius = max(0.5, float(np.linalg.norm(points, axis=1).max())) if len(points) else 0.5
        distance = 1.12 * radius / np.sin(np.radians(_VIEW_ANGLE / 2))
        d = np.asarray(CAMERAS[camera]["direction"], dtype=float)
        d /= np.linalg.norm(d)
        return [tuple(d * distance), (0.0, 0.0, 0.0), CAMERAS[camera]["up"]]
    try:
        cpos = [tuple(float(x) for x in v) for v in camera]
    except (TypeError, ValueError):
        raise ValueError(f"camera must be a category name or [position, focal_point, view_up], "
                         f"got {camera!r}") from None
    if len(cpos) != 3 or any(len(v) != 3 for v in cpos):
        raise ValueError(f"camera must be [position, focal_point, view_up], got {camera!r}")
    return cpos


def _plotter(size) -> pv.Plotter:
    """Off-screen plotter: light background, a headlight plus a key light from above."""
    p = pv.Plotter(off_screen=True, window_size=list(size), lighting=None)
    p.set_background(BACKGROUND)
    p.add_light(pv.Light(light_type="headlight", intensity=0.5))
    p.add_light(pv.Light(position=(1.5, 4.0, 2.5), focal_point=(0.0, 0.0, 0.0), intensity=0.65,
                         light_type="scene light"))
    return p


def _finish(p: pv.Plotter, cpos, title) -> np.ndarray:
    if title is not None:
        p.add_text(str(title), position="upper_edge", font_size=11, color=LINE_COLOR)
    p.camera_position = cpos
    p.camera.view_angle = _VIEW_ANGLE
    p.reset_camera_clipping_range()
    p.enable_anti_aliasing("ssaa")
    img = p.screenshot(return_img=True)
    p.close()
    return np.ascontiguousarray(img[..., :3], dtype=np.uint8)


def _polydata(mesh: trimesh.Trimesh) -> pv.PolyData:
    return pv.PolyData.from_regular_faces(np.asarray(mesh.vertices, dtype=np.float64),
                                          np.asarray(mesh.faces, dtype=np.int64))


def _rgb255(colors) -> np.ndarray:
    return np.clip(np.round(np.asarray(colors, dtype=np.float64) * 255), 0, 255).astype(np.uint8)


def _loop_lines(loops) -> pv.PolyData | None:
    """Closed polylines through each loop's (K, 3) points."""
    points, lines, start = [], [], 0
    for loop in loops:
        loop = np.asarray(loop, dtype=np.float64)
        if len(loop) < 2:
            continue
        k = len(loop)
        points.append(loop)
        closed = not np.allclose(loop[0], loop[-1])
        ids = list(range(start, start + k)) + ([start] if closed else [])
        lines.append([len(ids)] + ids)
        start += k
    if not points:
        return None
    poly = pv.PolyData(np.concatenate(points))
    poly.lines = np.concatenate([np.asarray(line, dtype=np.int64) for line in lines])
    return poly


def _part_loops(part: trimesh.Trimesh) -> list:
    """Boundary loops of an open part as (K, 3) point arrays."""
    from .erosion import boundary_loops  # lazy: viz must not import the whole pipeline

    return [part.vertices[np.asarray(loop, dtype=np.int64)] for loop in boundary_loops(part)]


# --------------------------------------------------------------------------- renders

def render_shape(mesh, face_labels, part_names, *, title=None, size=(480, 480), camera=None,
                 edges=False, smooth=True) -> np.ndarray:
    """Render a labelled mesh with every face coloured by its part.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The shape (normalised: centred, bbox diagonal 1, y up).
    face_labels : (F,) int array
        Part index of every face, ``0 <= face_labels < len(part_names)``.
    part_names : sequence of str
        Label ``i`` is ``part_names[i]``; also picks the camera (chair / mug).
    title : str, optional
        Drawn at the top of the image.
    size : (int, int)
        Image (width, height) in pixels.
    camera : str or [position, focal_point, view_up], optional
        A key of :data:`CAMERAS` or an explicit pyvista camera position;
        default: the category's camera, guessed from ``part_names``.
    edges : bool
        Draw the triangle edges.
    smooth : bool
        Smooth shading across faces that meet at less than 40 degrees.

    Returns
    -------
    image : (H, W, 3) uint8

    Examples
    --------
    >>> img = render_shape(shape.mesh, shape.face_labels, shape.part_names)  # doctest: +SKIP
    """
    mesh = check_mesh(mesh)
    names = list(part_names)
    labels = check_labels(face_labels, len(mesh.faces), names)
    size = _check_size(size)
    cpos = _camera(camera, np.asarray(mesh.vertices), _category_of(names))
    table = _rgb255([part_color(n) for n in names])
    poly = _polydata(mesh)
    poly.cell_data["rgb"] = table[labels]
    p = _plotter(size)
    p.add_mesh(poly, scalars="rgb", rgb=True, smooth_shading=smooth, split_sharp_edges=smooth,
               feature_angle=40.0, show_edges=edges, edge_color=(0.25, 0.25, 0.28), line_width=0.5,
               ambient=0.42, diffuse=0.62, specular=0.1, specular_power=20)
    return _finish(p, cpos, title)


def render_parts(parts, *, loops=True, title=None, size=(480, 480), camera=None,
                 loop_width=5.0) -> np.ndarray:
    """Render eroded (open) parts coloured by name, with their boundary loops.

    Both sides of every face are shown; the inner side is darker so that the
    open cuts read as holes.  Boundary loops come from
    :func:`coalesce_lite.erosion.boundary_loops` and are drawn as thick dark lines.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Part name -> part mesh (``coalesce_lite.erode`` output); empty meshes are skipped.
    loops : bool
        Draw the boundary loops.
    title, size, camera
        As in :func:`render_shape` (the camera is guessed from the part names).
    loop_width : float
        Line width of the loops in pixels.

    Returns
    -------
    image : (H, W, 3) uint8

    Examples
    --------
    >>> img = render_parts(erode(shape.mesh, shape.face_labels, shape.part_names))  # doctest: +SKIP
    """
    pieces = _check_parts(parts)
    return _render_pieces([(m, part_color(n), loops) for n, m in sorted(pieces.items())],
                          _category_of(parts), loops_width=loop_width, title=title, size=size, camera=camera)


def _check_parts(parts, allow_empty: bool = False) -> dict:
    if not isinstance(parts, dict) or (not parts and not allow_empty):
        raise ValueError("parts must be a non-empty dict of part name -> trimesh.Trimesh")
    for name, part in parts.items():
        if not isinstance(part, trimesh.Trimesh):
            raise ValueError(f"parts[{name!r}] must be a trimesh.Trimesh, got {type(part).__name__}")
    shown = {n: check_mesh(m, f"parts[{n!r}]") for n, m in parts.items() if len(m.faces)}
    if not shown and not allow_empty:
        raise ValueError(f"every part is empty: {list(parts)}")
    return shown


def _render_pieces(pieces, category, *, loops_width=5.0, title=None, size=(480, 480), camera=None):
    """Render ``[(mesh, rgb, draw_loops), ...]``, both sides shaded (the inner one darker)."""
    size = _check_size(size)
    allpts = np.concatenate([m.vertices for m, _, _ in pieces])
    cpos = _camera(camera, allpts, category)
    p = _plotter(size)
    for mesh, rgb, loops in pieces:
        rgb = np.asarray(rgb, dtype=float)
        p.add_mesh(_polydata(mesh), color=rgb, smooth_shading=True, split_sharp_edges=True,
                   feature_angle=40.0, ambient=0.42, diffuse=0.62, specular=0.1,
                   backface_params={"color": tuple(0.55 * rgb), "ambient": 0.3, "diffuse": 0.6})
        if loops:
            lines = _loop_lines(_part_loops(mesh))
            if lines is not None:
                p.add_mesh(lines, color=LINE_COLOR, line_width=loops_width,
                           render_lines_as_tubes=True, lighting=False)
    return _finish(p, cpos, title)


def _coloured(parts, joint=None) -> list:
    """``[(mesh, rgb)]``: the parts in their colours (by name), then the joint in :data:`JOINT_COLOR`."""
    pieces = [(m, part_color(n)) for n, m in sorted(_check_parts(parts, True).items())]
    if joint is not None:
        if not isinstance(joint, trimesh.Trimesh):
            raise ValueError(f"joint must be a trimesh.Trimesh or None, got {type(joint).__name__}")
        if len(joint.faces):
            pieces.append((check_mesh(joint, "joint"), JOINT_COLOR))
    if not pieces:
        raise ValueError("nothing to render: every part and the joint are empty")
    return pieces


def render_assembly(parts, joint=None, *, loops=False, title=None, size=(480, 480), camera=None,
                    category=None) -> np.ndarray:
    """Render placed parts coloured by name and a synthesised joint in :data:`JOINT_COLOR`.

    What a notebook shows at every stage of :func:`coalesce_lite.assembly.assemble`:
    ``render_assembly(result.stages["aligned"], result.stages["raw_joint"])`` before test-time
    optimisation, ``render_assembly(result.parts, result.joint_mesh)`` after stitching.

    Parameters
    ----------
    parts : dict of str to trimesh.Trimesh
        Part name -> placed part mesh (may be empty when ``joint`` is given).
    joint : trimesh.Trimesh, optional
        The joint mesh; None or an empty mesh draws the parts alone.
    loops : bool, default False
        Draw the open boundary loops of the parts and of the joint.
    title, size, camera
        As in :func:`render_shape`.
    category : {"chair", "mug"}, optional
        Picks the default camera; guessed from the part names when omitted.

    Returns
    -------
    image : (H, W, 3) uint8

    Examples
    --------
    >>> result = assemble(parts, "mug")                                 # doctest: +SKIP
    >>> img = render_assembly(result.parts, result.joint_mesh)            # doctest: +SKIP
    """
    pieces = [(m, rgb, loops) for m, rgb in _coloured(parts, joint)]
    if category is not None and category not in CAMERAS:
        raise ValueError(f"unknown category {category!r}: use one of {sorted(CAMERAS)}")
    return _render_pieces(pieces, category or _category_of(parts), title=title, size=size, camera=camera)


def render_mesh(mesh, *, color=MESH_COLOR, loops=False, title=None, size=(480, 480), camera="chair") -> np.ndarray:
    """Render one unlabelled mesh in a single colour (for example ``Assembly.mesh``).

    Parameters
    ----------
    mesh : trimesh.Trimesh
    color : (3,) floats in [0, 1], default :data:`MESH_COLOR`
    loops : bool, default False
        Draw its open boundary loops (holes) as dark lines: a watertight mesh has none.
    title, size
        As in :func:`render_shape`.
    camera : str or [position, focal_point, view_up], default "chair"
        A category name picks that category's camera.

    Returns
    -------
    image : (H, W, 3) uint8

    Examples
    --------
    >>> import trimesh
    >>> render_mesh(trimesh.creation.icosphere(), size=(64, 64)).shape
    (64, 64, 3)
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise ValueError(f"mesh must be a trimesh.Trimesh, got {type(mesh).__name__}")
    mesh = check_mesh(mesh, "mesh")
    rgb = np.asarray(color, dtype=float)
    if rgb.shape != (3,) or not np.all((rgb >= 0) & (rgb <= 1)):
        raise ValueError(f"color must be 3 floats in [0, 1], got {color!r}")
    return _render_pieces([(mesh, rgb, loops)], "chair", title=title, size=size, camera=camera)


def assembly_panels(result, inputs=None, *, category=None, size=(360, 360)):
    """The pictures of one :func:`coalesce_lite.assembly.assemble` call, before to after.

    Panels: the input parts as they were handed in (when ``inputs`` is given),
    the aligned parts with the network's joint, the parts and joint after
    test-time optimisation, and the stitched mesh with its remaining holes (if
    any) drawn as dark lines.

    Parameters
    ----------
    result : coalesce_lite.assembly.Assembly
    inputs : dict of str to trimesh.Trimesh, optional
        The parts given to ``assemble`` (shown where they were, e.g. in their own objects).
    category : {"chair", "mug"}, optional
        Picks the camera; guessed from the part names when omitted.
    size : (int, int)
        Pixels per panel.

    Returns
    -------
    images : list of (H, W, 3) uint8
    titles : list of str, one per image
    """
    for attr in ("stages", "parts", "joint_mesh", "mesh"):
        if not hasattr(result, attr):
            raise ValueError(f"result must be an Assembly (coalesce_lite.assemble), got {type(result).__name__}")
    category = category or _category_of(result.parts or result.stages["aligned"])
    images, titles = [], []
    if inputs is not None:
        images.append(render_parts(dict(inputs), loops=False, size=size, camera=category))
        titles.append("input parts, as given")
    images.append(render_assembly(result.stages["aligned"], result.stages["raw_joint"], size=size,
                                  category=category))
    titles.append("aligned + network joint")
    images.append(render_assembly(result.parts, result.stages["optimized_joint"], size=size,
                                  category=category))
    titles.append("after test-time optimisation")
    closed = bool(result.mesh.is_watertight)
    images.append(render_mesh(result.mesh, loops=not closed, size=size, camera=category))
    from .metrics import piece_count
    pieces = piece_count(result.mesh)
    pieces = "one piece" if pieces == 1 else f"{pieces} pieces"
    titles.append(f"stitched: watertight, {pieces}" if closed else f"stitched: {pieces}, holes in black")
    return images, titles


def assembly_figure(result, inputs=None, *, category=None, size=(360, 360)):
    """:func:`assembly_panels` in one row of a matplotlib figure.

    Examples
    --------
    >>> result = assemble(parts, "mug")                                   # doctest: +SKIP
    >>> fig = assembly_figure(result, parts); save_png(fig, "mug.png")      # doctest: +SKIP
    """
    images, titles = assembly_panels(result, inputs, category=category, size=size)
    return show_grid(images, titles=titles, ncols=len(images))


def render_points(points, *, labels=None, part_names=None, colors=None, point_size=7.0,
                  normals=None, normal_length=0.025, title=None, size=(480, 480),
                  camera=None) -> np.ndarray:
    """Render a point cloud as small shaded spheres.

    Parameters
    ----------
    points : (N, 3) float array
    labels : (N,) int array, optional
        Part index of every point, coloured with :data:`PART_COLORS` through
        ``part_names`` (required with ``labels``).
    part_names : sequence of str, optional
    colors : (N, 3) or (3,) floats in [0, 1], optional
        Explicit colours (instead of ``labels``).  Default: neutral grey.
    point_size : float
        Sphere diameter in pixels.
    normals : (N, 3) float array, optional
        Drawn as short dark segments of length ``normal_length``.
    title, size, camera
        As in :func:`render_shape`; the default camera comes from ``part_names``.

    Returns
    -------
    image : (H, W, 3) uint8

    Examples
    --------
    >>> s = sample_surface(shape.mesh, shape.face_labels, n=4096)  # doctest: +SKIP
    >>> img = render_points(s.points, labels=s.labels, part_names=shape.part_names)  # doctest: +SKIP
    """
    pts = check_points(points)
    if len(pts) == 0:
        raise ValueError("points is empty")
    if labels is not None and colors is not None:
        raise ValueError("give labels (with part_names) or colors, not both")
    if labels is not None:
        if part_names is None:
            raise ValueError("labels need part_names to pick the colours")
        lab = np.asarray(labels)
        if lab.ndim != 1 or len(lab) != len(pts):
            raise ValueError(f"labels has shape {lab.shape}, expected ({len(pts)},): one label per point")
        lab = check_labels(lab, len(pts), part_names)
        rgb = _rgb255([part_color(n) for n in part_names])[lab]
    elif colors is not None:
        c = np.asarray(colors, dtype=np.float64)
        if c.shape == (3,):
            c = np.broadcast_to(c, pts.shape)
        if c.shape != pts.shape or not np.all(np.isfinite(c)):
            raise ValueError(f"colors must have shape (3,) or ({len(pts)}, 3), got {np.shape(colors)}")
        if c.min() < 0 or c.max() > 1:
            raise ValueError("colors must be RGB floats in [0, 1]")
        rgb = _rgb255(c)
    else:
        rgb = np.broadcast_to(_rgb255((0.55, 0.57, 0.62)), pts.shape).copy()
    if point_size <= 0:
        raise ValueError(f"point_size must be positive, got {point_size}")
    size = _check_size(size)
    names = list(part_names) if part_names is not None else []
    cpos = _camera(camera, pts, _category_of(names))
    p = _plotter(size)
    cloud = pv.PolyData(pts)
    cloud.point_data["rgb"] = rgb
    p.add_mesh(cloud, scalars="rgb", rgb=True, render_points_as_spheres=True, point_size=float(point_size),
               ambient=0.4, diffuse=0.65)
    if normals is not None:
        n = check_points(normals, "normals")
        if n.shape != pts.shape:
            raise ValueError(f"normals has shape {n.shape}, expected {pts.shape}")
        seg = np.stack([pts, pts + normal_length * n], axis=1).reshape(-1, 3)
        lines = pv.PolyData(seg)
        idx = np.arange(len(seg)).reshape(-1, 2)
        lines.lines = np.hstack([np.full((len(idx), 1), 2), idx]).ravel()
        p.add_mesh(lines, color=LINE_COLOR, line_width=1.0, lighting=False)
    return _finish(p, cpos, title)


def render_samples(samples, *, mesh=None, groups=(0, 1, 2), title=None, size=(480, 480),
                   camera=None, point_size=5.0, mesh_opacity=0.18, max_points=None) -> np.ndarray:
    """Render occupancy samples coloured by group and inside/outside.

    Colours are :data:`SAMPLE_COLORS`: in the joint volume (group 0) inside
    points are blue and outside points dark yellow, as in the paper's Fig. 4;
    the samples away from the joints (groups 1, 2) are paler.

    Parameters
    ----------
    samples : JointSamples or any object with ``.points (n, 3)``,
        ``.occupancy (n,)`` (1 inside, 0 outside) and ``.group (n,)`` in {0, 1, 2}.
    mesh : trimesh.Trimesh, optional
        Drawn translucent behind the samples.
    groups : sequence of int
        Which groups to draw.
    title, size, camera
        As in :func:`render_shape`; default camera: chair (pass ``camera="mug"`` for mugs).
        The view frames the mesh and the samples of groups 0 and 1; random
        samples (group 2) far from the shape may fall outside the picture.
    point_size : float
    mesh_opacity : float in (0, 1]
    max_points : int, optional
        Draw a fixed, evenly strided subset of at most this many samples.

    Returns
    -------
    image : (H, W, 3) uint8

    Examples
    --------
    >>> s = joint_focused_samples(shape.mesh, shape.face_labels, shape.part_names)  # doctest: +SKIP
    >>> img = render_samples(s, mesh=shape.mesh, groups=(0,))  # doctest: +SKIP
    """
    for attr in ("points", "occupancy", "group"):
        if not hasattr(samples, attr):
            raise ValueError(f"samples must have .points, .occupancy and .group; missing .{attr}")
    pts = check_points(samples.points, "samples.points")
    occ = np.asarray(samples.occupancy).reshape(-1)
    grp = np.asarray(samples.group).reshape(-1)
    if len(occ) != len(pts) or len(grp) != len(pts):
        raise ValueError(f"samples.occupancy {np.shape(samples.occupancy)} and samples.group "
                         f"{np.shape(samples.group)} must have one entry per point ({len(pts)})")
    if len(occ) and not np.isin(occ, (0, 1)).all():
        raise ValueError("samples.occupancy must be 0 (outside) or 1 (inside)")
    if len(grp) and not np.isin(grp, (0, 1, 2)).all():
        raise ValueError("samples.group must be 0, 1 or 2")
    groups = tuple(int(g) for g in groups)
    if not set(groups) <= {0, 1, 2} or not groups:
        raise ValueError(f"groups must be a non-empty subset of (0, 1, 2), got {groups}")
    if not 0 < mesh_opacity <= 1:
        raise ValueError(f"mesh_opacity must lie in (0, 1], got {mesh_opacity}")
    keep = np.isin(grp, groups)
    if max_points is not None and keep.sum() > max_points:
        idx = np.flatnonzero(keep)
        stride = int(np.ceil(len(idx) / int(max_points)))
        keep = np.zeros_like(keep)
        keep[idx[::stride]] = True
    pts, occ, grp = pts[keep], occ[keep].astype(int), grp[keep].astype(int)
    size = _check_size(size)
    # Frame the shape and the samples near it; random far samples (group 2) may
    # fall outside the picture rather than shrink the shape.
    ref = pts[grp < 2] if (grp < 2).any() else pts
    if mesh is not None:
        ref = np.concatenate([ref, check_mesh(mesh).vertices])
    cpos = _camera(camera, ref, "chair")
    p = _plotter(size)
    if mesh is not None:
        p.add_mesh(_polydata(mesh), color=(0.80, 0.80, 0.82), opacity=mesh_opacity,
                   smooth_shading=True, split_sharp_edges=True, ambient=0.3)
    if len(pts):
        table = np.zeros((3, 2, 3), dtype=np.uint8)
        for (g, o), c in SAMPLE_COLORS.items():
            table[g, o] = _rgb255(c)
        # Far groups first, so that the joint samples are drawn on top when depths tie.
        order = np.argsort(-grp, kind="stable")
        cloud = pv.PolyData(pts[order])
        cloud.point_data["rgb"] = table[grp[order], occ[order]]
        p.add_mesh(cloud, scalars="rgb", rgb=True, render_points_as_spheres=True,
                   point_size=float(point_size), ambient=0.4, diffuse=0.65)
    return _finish(p, cpos, title)


# --------------------------------------------------------------------------- figures

def show_grid(images, titles=None, ncols=4, figsize=None):
    """Put images side by side in a matplotlib figure, a title on every panel.

    Parameters
    ----------
    images : sequence of (H, W, 3) uint8 arrays
        ``None`` leaves a panel empty (to start a new row, for example).
    titles : sequence of str, optional
        One per image.
    ncols : int
        Panels per row.
    figsize : (float, float), optional
        Inches; default 3 per panel.

    Returns
    -------
    fig : matplotlib.figure.Figure
        End the notebook cell with ``;`` or ``plt.show()``.

    Examples
    --------
    >>> fig = show_grid([img, img], titles=["a", "b"], ncols=2)  # doctest: +SKIP
    """
    images = list(images)
    if not images:
        raise ValueError("images is empty")
    for i, im in enumerate(images):
        if im is None:
            continue
        a = np.asarray(im)
        if a.ndim != 3 or a.shape[2] not in (3, 4):
            raise ValueError(f"images[{i}] must have shape (H, W, 3) or (H, W, 4), got {a.shape}")
    if titles is not None:
        titles = [str(t) for t in titles]
        if len(titles) != len(images):
            raise ValueError(f"got {len(titles)} titles for {len(images)} images")
    if int(ncols) < 1:
        raise ValueError(f"ncols must be at least 1, got {ncols}")
    ncols = min(int(ncols), len(images))
    nrows = -(-len(images) // ncols)
    if figsize is None:
        figsize = (3.0 * ncols, 3.0 * nrows + (0.3 * nrows if titles else 0))
    fig, axes = plt.subplots(nrows, ncols, figsize=figsize, squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        ax.set_axis_off()
        if k < len(images) and images[k] is not None:
            ax.imshow(np.asarray(images[k]))
            if titles is not None:
                ax.set_title(titles[k], fontsize=10)
    fig.tight_layout()
    return fig


def save_png(image_or_figure, path) -> Path:
    """Write an image array or a matplotlib figure to ``path`` as PNG, atomically.

    The picture goes to a temporary file in the same folder, which then
    replaces ``path`` (``os.replace``): a reader never sees a half-written file.
    Missing parent folders are created.

    Parameters
    ----------
    image_or_figure : (H, W, 3 or 4) uint8 array, or matplotlib.figure.Figure
    path : str or Path
        Must end in ``.png``.

    Returns
    -------
    path : Path
    """
    from matplotlib.figure import Figure
    from PIL import Image

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"path must end in .png, got {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"path {str(path)!r} is a folder")
    if isinstance(image_or_figure, Figure):
        write = lambda f: image_or_figure.savefig(f, format="png", dpi=100)  # noqa: E731
    else:
        img = np.asarray(image_or_figure)
        if img.ndim != 3 or img.shape[2] not in (3, 4):
            raise ValueError(f"image must have shape (H, W, 3) or (H, W, 4), got {img.shape}")
        if img.dtype != np.uint8:
            if not np.issubdtype(img.dtype, np.floating) or img.min() < 0 or img.max() > 1:
                raise ValueError(f"image must be uint8, or floats in [0, 1]; got {img.dtype}")
            img = _rgb255(img)
        write = lambda f: Image.fromarray(img).save(f, format="PNG")  # noqa: E731
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"cannot create folder {str(path.parent)!r}: {err}") from None
    atomic_write(path, write)
    return path


# ----------------------------------------------------------------------------- interactive view

#: The pyvista notebook backends :func:`interactive_view` accepts: ``"html"`` embeds a
#: self-contained page (vtk.js renders in the browser, no server needed), ``"client"``
#: and ``"server"`` run a trame server in the kernel (local JupyterLab).
INTERACTIVE_BACKENDS = ("html", "client", "server")
_INSTALL_HINT = ("the interactive view needs pyvista's trame backends: pip install -e "
                 "\".[interactive]\" (or pip install \"pyvista[jupyter]\"); the static pictures "
                 "need nothing more")


def interactive_available() -> bool:
    """Whether pyvista's trame backends are installed, so :func:`interactive_view` can run.

    >>> isinstance(interactive_available(), bool)
    True
    """
    try:
        from pyvista.jupyter import registered_jupyter_backends
    except ImportError:                                   # older pyvista: trame checked directly
        import importlib.util
        return importlib.util.find_spec("trame") is not None
    return "html" in {b.name for b in registered_jupyter_backends()}


def _interactive_pieces(shape) -> list:
    """``[(mesh, rgb)]`` of an Assembly (parts and joint), a dict of parts, or one mesh."""
    if hasattr(shape, "parts") and hasattr(shape, "joint_mesh"):
        return _coloured(shape.parts or shape.stages.get("aligned", {}), shape.joint_mesh)
    if isinstance(shape, trimesh.Trimesh):
        return [(check_mesh(shape, "mesh"), MESH_COLOR)]
    if isinstance(shape, dict):
        return _coloured(shape)
    raise ValueError(f"shape must be an Assembly, a dict of part meshes or a trimesh.Trimesh, "
                     f"got {type(shape).__name__}")


def interactive_plotter(shape, *, category=None, size=(640, 480)) -> pv.Plotter:
    """A pyvista plotter holding ``shape`` in the course's colours, for an interactive view.

    Parameters
    ----------
    shape : Assembly, dict of str to trimesh.Trimesh, or trimesh.Trimesh
        An :class:`~coalesce_lite.assembly.Assembly` shows its assembled parts (coloured
        by name) and its joint (:data:`JOINT_COLOR`).
    category : {"chair", "mug"}, optional
        The starting camera; guessed from the part names.
    size : (int, int)
        Width and height in pixels.

    Returns
    -------
    pyvista.Plotter
        Not yet shown (``plotter.show(jupyter_backend=...)``, ``plotter.export_html(path)``).
    """
    size = _check_size(size)
    pieces = _interactive_pieces(shape)
    if category is not None and category not in CAMERAS:
        raise ValueError(f"unknown category {category!r}: use one of {sorted(CAMERAS)}")
    if category is None:
        names = shape.parts if hasattr(shape, "parts") else shape if isinstance(shape, dict) else {}
        category = _category_of(names)
    p = pv.Plotter(notebook=True, window_size=list(size))
    p.set_background(BACKGROUND)
    for mesh, rgb in pieces:
        p.add_mesh(_polydata(mesh), color=tuple(rgb), smooth_shading=True, ambient=0.3,
                   diffuse=0.7, specular=0.1)
    p.camera_position = _camera(category, np.concatenate([m.vertices for m, _ in pieces]), category)
    return p


def interactive_view(shape, *, category=None, size=(640, 480), backend="html", html=None):
    """A rotatable 3-D view of a shape in JupyterLab, next to the static pictures.

    Needs the optional ``interactive`` extra (pyvista's trame backends; check with
    :func:`interactive_available`); the static renders of this module need nothing
    more, and the course works without it.

    Parameters
    ----------
    shape : Assembly, dict of str to trimesh.Trimesh, or trimesh.Trimesh
        As in :func:`interactive_plotter`.
    category : {"chair", "mug"}, optional
    size : (int, int)
    backend : {"html", "client", "server"}, default "html"
        ``"html"``: a self-contained page rendered by vtk.js in the browser (it also works
        in an exported notebook); ``"client"``/``"server"``: a trame server in the kernel.
    html : str or Path, optional
        Also write the view as a standalone ``.html`` file (opens in any browser), atomically.

    Returns
    -------
    IPython.display.HTML (``"html"``: the page in an iframe) or the widget of pyvista's
    ``show`` (``"client"``, ``"server"``); display it as a cell's last value.

    Raises
    ------
    ImportError
        The trame backends are not installed (the message says what to install).
    ValueError
        Bad shape, category, size, backend or html path.

    Examples
    --------
    >>> if interactive_available():                              # doctest: +SKIP
    ...     interactive_view(assemble(parts, "chair"), html="chair.html")
    """
    if backend not in INTERACTIVE_BACKENDS:
        raise ValueError(f"backend must be one of {list(INTERACTIVE_BACKENDS)}, got {backend!r}")
    if html is not None:
        html = Path(html)
        if html.suffix.lower() != ".html" or html.is_dir():
            raise ValueError(f"html must be a file path ending in .html, got {str(html)!r}")
    p = interactive_plotter(shape, category=category, size=size)      # checks the shape first
    if not interactive_available():
        p.close()
        raise ImportError(_INSTALL_HINT)
    page = None
    if html is not None or backend == "html":
        exporter = p.trame if hasattr(p, "trame") else p        # pyvista >= 0.49 moved it to trame
        page = exporter.export_html(None).getvalue()
    if html is not None:
        html.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(html, lambda f: f.write(page.encode("utf-8")))
    if backend != "html":
        return p.show(jupyter_backend=backend, return_viewer=True)
    p.close()
    import warnings
    from html import escape
    from IPython.display import HTML
    width, height = _check_size(size)
    with warnings.catch_warnings():           # IPython suggests IFrame, which cannot take a srcdoc
        warnings.simplefilter("ignore", UserWarning)
        return HTML(f'<iframe srcdoc="{escape(page)}" width="{width}" height="{height}" '
                    f'style="border: 0"></iframe>')


# ----------------------------------------------------------------------------- inside a joint network

def network_inputs(shape):
    """The joint network's input for a labelled shape: its eroded part points (``erode_points``).

    Parameters
    ----------
    shape : data_gen.LabeledShape

    Returns
    -------
    points, normals : (1, P, N, 3) float tensors; present : (1, P) bool tensor
    """
    import torch

    from .erosion import erode_points
    pts = erode_points(shape.mesh, shape.face_labels, shape.part_names, seed=shape.seed)
    return tuple(torch.as_tensor(a)[None] for a in (pts.points, pts.normals, pts.present))


def field_slice(net, shape, axis: int, *, half: float = 0.3, res: int = 200) -> dict:
    """A joint network's field on the plane through the joint centre perpendicular to ``axis``.

    Parameters
    ----------
    net : JointSynthesisNet (joint frame: the last three numbers of the code are the joint centre)
    shape : data_gen.LabeledShape, whose eroded parts are the input
    axis : 0, 1 or 2
    half : float, half the side of the square
    res : int, samples per side

    Returns
    -------
    dict
        ``u``, ``v`` ((res,) coordinates of the image columns and rows), ``c`` (the centre in
        those coordinates), ``field``, ``truth``, ``eroded`` ((res, res) arrays: the network's
        occupancy, the true occupancy, what the eroded parts hold), ``labels`` (the axis names of
        u and v) and ``plane`` (e.g. ``"x = 0.012"``).
    """
    import torch

    from .metrics import eroded_occupancy
    from .occupancy import contains

    if axis not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1 or 2, got {axis!r}")
    with torch.no_grad():
        code = net.encode(*network_inputs(shape))
    c = code[0, -3:].numpy().astype(np.float64)
    u_ax, v_ax = (2, 1) if axis == 0 else (0, 1) if axis == 2 else (0, 2)
    u = c[u_ax] + np.linspace(-half, half, res)
    v = c[v_ax] + np.linspace(-half, half, res)
    U, V = np.meshgrid(u, v)                        # rows: v (vertical), columns: u (horizontal)
    plane = np.zeros((U.size, 3))
    plane[:, axis], plane[:, u_ax], plane[:, v_ax] = c[axis], U.ravel(), V.ravel()
    with torch.no_grad():
        field = net.decode(code, torch.as_tensor(plane, dtype=torch.float32)[None])[0].numpy().reshape(res, res)
    truth = contains(shape.mesh, plane).reshape(res, res)
    eroded = eroded_occupancy(shape.mesh, shape.face_labels, shape.part_names, plane,
                              seed=shape.seed).reshape(res, res)
    names = "xyz"
    return dict(u=u, v=v, c=(c[u_ax], c[v_ax]), field=field, truth=truth, eroded=eroded,
                labels=(names[u_ax], names[v_ax]), plane=f"{names[axis]} = {c[axis]:.3f}")


def plot_field_slices(slices: dict, *, names: dict | None = None):
    """One row per :func:`field_slice`: true occupancy, eroded parts, the field with its 0.5
    contour, and the assembled occupancy (eroded OR f > 0.5) with the truth's outline in red.

    Parameters
    ----------
    slices : dict of str to dict, e.g. ``{"mug": field_slice(...), "chair": ...}``
    names : dict of str to str, optional, the row titles (default: the keys)

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = plt.subplots(len(slices), 4, figsize=(16, 4.2 * len(slices)), squeeze=False)
    for row, (key, s) in zip(axes, slices.items()):
        extent = (s["u"][0], s["u"][-1], s["v"][0], s["v"][-1])
        grey = dict(origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.6)
        row[0].imshow(s["truth"], **grey)
        row[0].set_title(f"{(names or {}).get(key, key)}, {s['plane']}: true occupancy")
        row[1].imshow(s["eroded"], **grey)
        row[1].set_title("eroded parts")
        im = row[2].imshow(np.clip(s["field"], 0, 1), origin="lower", extent=extent, cmap="viridis", vmin=0, vmax=1)
        row[2].contour(s["u"], s["v"], s["field"], levels=[0.5], colors="white", linewidths=1.2)
        row[2].set_title("network field f, 0.5 contour")
        fig.colorbar(im, ax=row[2], fraction=0.046, pad=0.03)
        row[3].imshow((s["field"] > 0.5) | s["eroded"], **grey)
        row[3].contour(s["u"], s["v"], s["truth"].astype(float), levels=[0.5], colors="red", linewidths=1.0)
        row[3].set_title("assembled (eroded OR f > 0.5), truth red")
        for ax in row:
            ax.scatter(*s["c"], marker="*", s=160, color="gold", edgecolor="k", zorder=5)
            ax.set_xlabel(s["labels"][0])
            ax.set_ylabel(s["labels"][1])
    fig.tight_layout()
    return fig


def crop_mesh(mesh, lo, hi) -> trimesh.Trimesh:
    """The part of a triangle mesh inside the box ``[lo, hi]`` ((3,) each), triangles cut at its faces."""
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    for axis in range(3):
        for sign, bound in ((1.0, lo), (-1.0, hi)):
            normal, origin = np.zeros(3), np.zeros(3)
            normal[axis], origin[axis] = sign, bound[axis]
            v, f = trimesh.intersections.slice_faces_plane(v, f, normal, origin)[:2]
            if len(f) == 0:
                return trimesh.Trimesh()
    return trimesh.Trimesh(v, f, process=False)


def joint_close_up(net, shape, half: float, n: int = 96):
    """The 0.5 level set of a joint network's field in the cube of half side ``half`` around the joint centre.

    Marching cubes on an ``n^3`` grid (no coarse-to-fine: a teaching picture).

    Returns
    -------
    surface : trimesh.Trimesh, outward normals (empty when the field never crosses 0.5 there)
    centre, lo, hi : (3,) float64, the joint centre and the cube's corners
    """
    import torch
    from skimage import measure

    with torch.no_grad():
        code = net.encode(*network_inputs(shape))
    c = code[0, -3:].numpy().astype(np.float64)
    lo, hi = c - half, c + half
    axes = [np.linspace(lo[a], hi[a], n) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    with torch.no_grad():
        field = net.decode(code, torch.as_tensor(grid, dtype=torch.float32)[None])[0].numpy().reshape(n, n, n)
    step = (hi - lo) / (n - 1)
    if field.min() < 0.5 < field.max():
        verts, faces, _, _ = measure.marching_cubes(field, level=0.5, spacing=tuple(step))
        surface = trimesh.Trimesh(verts + lo, faces[:, ::-1], process=False)   # flipped: normals point outwards
    else:
        surface = trimesh.Trimesh()
    return surface, c, lo, hi


def box_camera(category: str, centre, half: float) -> list:
    """A camera looking at the cube of half side ``half`` around ``centre`` along the category's direction."""
    d = np.asarray(CAMERAS[category]["direction"], dtype=float)
    d /= np.linalg.norm(d)
    distance = 1.15 * half * np.sqrt(3) / np.sin(np.radians(15))   # the cube's sphere fills the 30-degree view
    return [tuple(np.asarray(centre) + distance * d), tuple(centre), CAMERAS[category]["up"]]


def pipeline_figure(stages, *, note: str | None = None, title: str = "COALESCE, stage by stage"):
    """A map of the pipeline: one box per stage, in rows of five that snake (the second row runs
    right to left), joined by arrows.

    Parameters
    ----------
    stages : sequence of (name, paper section, notebook) str triples, at most ten
    note : str, optional, a line written above the boxes
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

    stages = list(stages)
    if not 1 <= len(stages) <= 10 or any(len(s) != 3 for s in stages):
        raise ValueError("stages must be 1 to 10 (name, section, notebook) triples")
    fig, ax = plt.subplots(figsize=(13, 4.6))
    ax.set_xlim(0, 5)
    ax.set_ylim(0, 2.3)
    ax.set_axis_off()
    centres = []
    for k, (name, section, nb) in enumerate(stages):
        row, col = divmod(k, 5)
        col = col if row == 0 else 4 - col
        x, y = col + 0.5, 1.65 - 1.15 * row
        centres.append((x, y))
        ax.add_patch(FancyBboxPatch((x - 0.4, y - 0.36), 0.8, 0.72, boxstyle="round,pad=0.02",
                                    facecolor=(0.80, 0.88, 0.96), edgecolor=(0.3, 0.3, 0.35)))
        ax.text(x, y + 0.12, name, ha="center", va="center", fontsize=10.5)
        ax.text(x, y - 0.22, f"{section}  ·  nb {nb}", ha="center", va="center", fontsize=8.5,
                color=(0.25, 0.25, 0.3))
    for (x0, y0), (x1, y1) in zip(centres[:-1], centres[1:]):
        if y0 == y1:
            d = 0.42 if x1 > x0 else -0.42
            start, end = (x0 + d, y0), (x1 - d, y1)
        else:
            start, end = (x0, y0 - 0.38), (x1, y1 + 0.38)
        ax.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=14, color=(0.3, 0.3, 0.35)))
    if note:
        ax.text(0.1, 2.22, note, fontsize=9.5, va="center")
    ax.set_title(title, fontsize=13)
    return fig
