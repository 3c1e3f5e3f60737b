# SPDX-License-Identifier: GPL-3.0-or-later
"""Viewport overlay: the path as baked, its marks (with their frames), the character's start
and the baked hips trajectory.

Drawn in every 3D Viewport when ``scene.motion_matching.show_overlay`` is on. What it
shows comes from bridge.preview (cached there); this module only turns it into point
arrays (`overlay_geometry`, headless) and draws them (`_draw_callback`, which creates its
shaders and batches lazily on the first draw: ``gpu.shader.from_builtin`` raises in
background mode, BLENDER_NOTES 4.2). A drawing error is printed once, so a broken set-up
can neither spam the console nor break the viewport.
"""

import math

import bpy
import numpy as np

from ..bridge import preview
from ..core.errors import MotionMatchingError

PATH_COLOR = (1.0, 0.35, 0.05, 0.9)       # the Add Path stroke colour
BAKED_COLOR = (0.1, 0.8, 1.0, 0.9)
START_COLOR = (0.2, 1.0, 0.3, 1.0)
END_COLOR = (1.0, 0.15, 0.15, 1.0)
HEADING_LENGTH_M = 0.5
MARK_COLOR = (1.0, 0.9, 0.1, 1.0)
MARK_LIFT_M = 0.01                        # above the path line
MARK_TEXT_SIZE_PX = 14
MARK_TEXT_OFFSET_PX = 8
# What drawing may raise: gpu in background mode (SystemError), data removed while
# drawing (ReferenceError), Blender API refusals (RuntimeError, AttributeError).
DRAW_ERRORS = (SystemError, ReferenceError, RuntimeError, AttributeError, MotionMatchingError)

_handle = None                 # the SpaceView3D draw handler while registered
_text_handle = None            # the POST_PIXEL handler drawing the marks' labels
_shaders = {}                  # builtin shader name -> GPUShader (made on the first draw)
_batches = {}                  # key -> (source array id, GPUBatch)
_reported = set()              # error messages already printed by the callback
_arrays = {}                   # key -> (source object, float32 points), so batches are reused


def _points(key, source, make):
    """float32 points made from `source` once, kept while `source` stays the same object."""
    cached = _arrays.get(key)
    if cached is None or cached[0] is not source:
        cached = _arrays[key] = (source, np.ascontiguousarray(make(source), np.float32))
    return cached[1]


# --- geometry -------------------------------------------------------------------------------

def overlay_geometry(scene):
    """What the overlay draws, as float32 point arrays in world space:

    path          (N, 3) the resampled path at z = 0 (line strip)
    path_ends     (2, 3) its first and last point
    start         (1, 3) the target's hips ground position at the bake's frame start
    start_heading (2, 3) a short segment from there along the character's facing
    baked         (T, 3) the hips trajectory of the last bake (line strip)
    marks         (M, 3) the path object's marks on the path, with mark_labels [M] (number, frame)

    A key is missing when there is nothing to show for it. Never raises for a missing or
    broken path or target (a path error just leaves the path out)."""
    geometry = {}
    path, _ = preview.cached_path(scene)
    if path is not None:
        points = _points("path", path, lambda p: np.c_[p.points, np.zeros(len(p.points))])
        geometry["path"] = points
        geometry["path_ends"] = _points("path_ends", points, lambda p: p[[0, -1]])
    start = preview.character_start(scene)
    if start is not None:
        position, heading = start
        tip = position + HEADING_LENGTH_M * np.array([math.cos(heading), math.sin(heading), 0.0])
        geometry["start"] = position[None].astype(np.float32)
        geometry["start_heading"] = np.array([position, tip], np.float32)
    baked = preview.baked_trajectory(scene)
    if baked is not None:
        geometry["baked"] = _points("baked", baked, lambda p: p)
    if path is not None:
        marks = mark_points(path, scene.motion_matching.path)
        if marks is not None:
            geometry["marks"], geometry["mark_labels"] = marks
    return geometry


def mark_label(number, mark):
    """The text beside a mark in the viewport: its number, frame and hold."""
    text = str(number)
    if mark.frame:
        text += f"  f{mark.frame}"
    if mark.hold > 0.0:
        text += f"  hold {mark.hold:.1f} s"
    if mark.gait and mark.gait != 'AUTO':
        text += f"  {mark.gait.lower()}"
    return text


def mark_points(path, ob):
    """((M, 3) float32 positions of the path object's marks on `path`, [M labels]), or None."""
    marks = getattr(ob, "motion_matching_marks", None) if ob is not None else None
    if not marks:
        return None
    distances = np.array([m.distance for m in marks])
    xy = path.position_at(distances)
    points = np.c_[xy, np.full(len(xy), MARK_LIFT_M)].astype(np.float32)
    return points, [mark_label(i + 1, m) for i, m in enumerate(marks)]


# --- drawing (GPU; never in background mode) -------------------------------------------------

def _shader(name):
    shader = _shaders.get(name)
    if shader is None:
        import gpu
        shader = _shaders[name] = gpu.shader.from_builtin(name)
    return shader


def _batch(key, shader, kind, points):
    """A GPUBatch for `points`, rebuilt only when the array object changes."""
    from gpu_extras.batch import batch_for_shader
    cached = _batches.get(key)
    if cached is not None and cached[0] is points:
        return cached[1]
    batch = batch_for_shader(shader, kind, {"pos": points})
    _batches[key] = (points, batch)
    return batch


def _draw_lines(key, points, color, width):
    import gpu
    shader = _shader('POLYLINE_UNIFORM_COLOR')
    batch = _batch(key, shader, 'LINE_STRIP', points)
    shader.bind()
    shader.uniform_float("viewportSize", gpu.state.viewport_get()[2:])
    shader.uniform_float("lineWidth", width)
    shader.uniform_float("color", color)
    batch.draw(shader)


def _draw_points(key, points, color, size):
    import gpu
    shader = _shader('POINT_UNIFORM_COLOR')
    batch = _batch(key, shader, 'POINTS', points)
    gpu.state.point_size_set(size)
    shader.bind()
    shader.uniform_float("color", color)
    batch.draw(shader)


def draw_geometry(geometry):
    import gpu
    gpu.state.blend_set('ALPHA')
    gpu.state.depth_test_set('NONE')
    try:
        if "path" in geometry:
            _draw_lines("path", geometry["path"], PATH_COLOR, 3.0)
            ends = geometry["path_ends"]
            _draw_points("path_start", ends[:1], START_COLOR, 10.0)
            _draw_points("path_end", ends[1:], END_COLOR, 10.0)
        if "baked" in geometry:
            _draw_lines("baked", geometry["baked"], BAKED_COLOR, 2.0)
        if "start" in geometry:
            _draw_points("start", geometry["start"], START_COLOR, 14.0)
            _draw_lines("start_heading", geometry["start_heading"], START_COLOR, 3.0)
        if "marks" in geometry:
            _draw_points("marks", geometry["marks"], MARK_COLOR, 12.0)
    finally:
        gpu.state.blend_set('NONE')
        gpu.state.point_size_set(1.0)


def draw_labels(geometry, region, region_3d):
    """The marks' numbers and frames as text beside them (screen space)."""
    if "marks" not in geometry:
        return
    import blf
    from bpy_extras.view3d_utils import location_3d_to_region_2d
    font = 0
    blf.size(font, MARK_TEXT_SIZE_PX)
    blf.color(font, *MARK_COLOR)
    for point, text in zip(geometry["marks"], geometry["mark_labels"]):
        xy = location_3d_to_region_2d(region, region_3d, tuple(float(v) for v in point))
        if xy is None:
            continue
        blf.position(font, xy[0] + MARK_TEXT_OFFSET_PX, xy[1] + MARK_TEXT_OFFSET_PX, 0.0)
        blf.draw(font, text)


def _overlay_scene():
    scene = bpy.context.scene
    settings = getattr(scene, "motion_matching", None) if scene is not None else None
    return scene if settings is not None and settings.show_overlay else None


def _report(e):
    message = f"{type(e).__name__}: {e}"
    if message not in _reported:
        _reported.add(message)
        print(f"Motion Matching overlay: {message} (drawing skipped; shown once)")


def _draw_callback():
    try:
        scene = _overlay_scene()
        if scene is not None:
            draw_geometry(overlay_geometry(scene))
    except DRAW_ERRORS as e:                     # never break (or spam) the viewport
        _report(e)


def _draw_text_callback():
    try:
        scene = _overlay_scene()
        context = bpy.context
        if scene is not None and context.region is not None and context.region_data is not None:
            draw_labels(overlay_geometry(scene), context.region, context.region_data)
    except DRAW_ERRORS as e:
        _report(e)


def register():
    global _handle, _text_handle
    if _handle is None:
        _handle = bpy.types.SpaceView3D.draw_handler_add(_draw_callback, (), 'WINDOW', 'POST_VIEW')
    if _text_handle is None:
        _text_handle = bpy.types.SpaceView3D.draw_handler_add(_draw_text_callback, (), 'WINDOW', 'POST_PIXEL')


def unregister():
    global _handle, _text_handle
    for handle in (_handle, _text_handle):
        if handle is not None:
            try:
                bpy.types.SpaceView3D.draw_handler_remove(handle, 'WINDOW')
            except ValueError:
                pass                             # already gone
    _handle = _text_handle = None
    _shaders.clear()
    _batches.clear()
    _reported.clear()
    _arrays.clear()
    preview.clear_caches()
