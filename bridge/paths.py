# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender path objects -> world points (N, 3) and drawing times (N,) for core.path.

Grease Pencil v3: every visible layer's drawing at the current frame, every stroke, in
world space (object, layer and layer-parent transforms; BLENDER_NOTES 1.4), joined in
drawing order (layer order, then stroke order). Point attribute `delta_time` (seconds
since the stroke began) gives the drawing time. GP modifiers are not applied: the path is
what was drawn. Curve objects (Bezier, poly, NURBS) are evaluated through the depsgraph.
"""

import bpy
import numpy as np

from ..core.path import PathError, path_from_points
from . import compat

# GP v3 `curve_type` values (an int attribute; BLENDER_NOTES 1.5)
CATMULL_ROM, POLY, BEZIER, NURBS = 0, 1, 2, 3
DEFAULT_RESOLUTION = 12     # evaluated points per segment, Blender's default


def read_path_points(ob, depsgraph=None):
    """World points (N, 3) float64 in drawing order and drawing times (N,) seconds or None.

    ob: a Grease Pencil ('GREASEPENCIL') or curve ('CURVE') object. Raises PathError for
    any other object or when there is nothing to follow.
    """
    if ob is None:
        raise PathError("No path object: draw one with Add Path or pick a Grease Pencil "
                        "or curve object")
    if ob.type == 'GREASEPENCIL':
        return grease_pencil_points(ob)
    if ob.type == 'CURVE':
        return curve_points(ob, depsgraph or bpy.context.evaluated_depsgraph_get()), None
    raise PathError(f"'{ob.name}' is a {ob.type.lower()} object; the path must be a "
                    "Grease Pencil or curve object")


def path_from_object(ob, speeds, depsgraph=None, speed_limits=None):
    """core Path of `ob`, with the speed settings of `speeds` (a bridge.request.BakeRequest:
    speed_mode, speed_m_s, drawn_speed_scale); drawn speeds are clamped to speed_limits
    (m/s, e.g. what the database covers) when given."""
    points, times = read_path_points(ob, depsgraph)
    limits = {} if speed_limits is None else {"speed_limits": speed_limits}
    try:
        return path_from_points(points, times, speed_mode=speeds.speed_mode, constant_speed=speeds.speed_m_s,
                                drawn_speed_scale=speeds.drawn_speed_scale, **limits)
    except PathError as error:
        raise PathError(f"Path '{ob.name}': {error}") from None


# --- Grease Pencil ------------------------------------------------------------------

def grease_pencil_points(ob):
    """World points (N, 3) and joined drawing times (N,) or None of a GP v3 object."""
    strokes, times = [], []
    for layer in ob.data.layers:
        frame = layer.current_frame()
        if not layer_visible(layer) or frame is None or frame.drawing is None:
            continue
        matrix = layer_world_matrix(ob, layer)
        for points, delta_time in drawing_strokes(frame.drawing):
            strokes.append(points @ matrix[:3, :3].T + matrix[:3, 3])
            times.append(delta_time)
    if not strokes:
        raise PathError(f"Grease Pencil object '{ob.name}' has no strokes on a visible layer "
                        "at the current frame: draw the path first (Draw mode)")
    return np.concatenate(strokes), joined_times(times)


def layer_visible(layer):
    """False when the layer or any group above it is hidden."""
    node = layer
    while node is not None:
        if node.hide:
            return False
        node = node.parent_group
    return True


def layer_world_matrix(ob, layer):
    """4x4 from layer space to world. With a layer parent the object's own transform is
    ignored (Blender does the same)."""
    local = np.array(layer.matrix_local)
    parent = layer.parent
    if parent is None:
        return np.array(ob.matrix_world) @ local
    parent_world = np.array(parent.matrix_world)
    if parent.type == 'ARMATURE' and layer.parent_bone:
        bone = parent.pose.bones.get(layer.parent_bone)
        if bone is not None:
            parent_world = parent_world @ np.array(bone.matrix)
    return parent_world @ np.array(layer.matrix_parent_inverse) @ local


def drawing_strokes(drawing):
    """Yield (points (n, 3) layer space, delta_time (n,) seconds, zeros when the drawing
    has none) per stroke, Bezier and Catmull-Rom strokes evaluated."""
    attributes = drawing.attributes
    n_strokes = attributes.domain_size('CURVE')
    if n_strokes == 0:
        return            # and curve_offsets says len 1 but holds nothing: don't read it
    offsets = np.empty(n_strokes + 1, np.int32)
    drawing.curve_offsets.foreach_get("value", offsets)
    n_points = int(offsets[-1])
    position = _vectors(attributes["position"], n_points, None)
    delta_time = _floats(attributes.get("delta_time"), n_points, 0.0)
    # absent attributes: Blender's default curve type is Catmull-Rom; absent handles are
    # put on their control points (straight segments)
    curve_type = _floats(attributes.get("curve_type"), n_strokes, CATMULL_ROM).astype(int)
    cyclic = _floats(attributes.get("cyclic"), n_strokes, 0.0).astype(bool)
    resolution = _floats(attributes.get("resolution"), n_strokes,
                         DEFAULT_RESOLUTION).astype(int)
    left = _vectors(attributes.get("handle_left"), n_points, position)
    right = _vectors(attributes.get("handle_right"), n_points, position)
    for i in range(n_strokes):
        a, b = offsets[i], offsets[i + 1]
        if b <= a:
            continue
        points, times = position[a:b], delta_time[a:b]
        if curve_type[i] == BEZIER and b - a > 1:
            points, times = bezier_evaluated(points, left[a:b], right[a:b], times,
                                             resolution[i], cyclic[i])
        elif curve_type[i] == CATMULL_ROM and b - a > 1:
            points, times = catmull_rom_evaluated(points, times, resolution[i], cyclic[i])
        elif cyclic[i]:                           # POLY (and NURBS as its control polygon)
            points, times = np.r_[points, points[:1]], np.r_[times, times[-1]]
        yield points, times


def joined_times(per_stroke):
    """One time line (N,) for strokes joined end to start: each stroke's delta_time is
    offset to begin where the previous one ended (no gap; core.path gives the join the
    drawing pace). None when no stroke has timing."""
    if not any(t is not None and np.any(t > 0.0) for t in per_stroke):
        return None
    ends = np.cumsum([0.0] + [float(t.max(initial=0.0)) for t in per_stroke[:-1]])
    return np.concatenate([t + start for t, start in zip(per_stroke, ends)])


def bezier_evaluated(points, handle_left, handle_right, times, resolution, cyclic):
    """Cubic Bezier stroke (n control points, absolute handles, layer space) sampled with
    `resolution` points per segment: points (m, 3), times (m,) linear per segment."""
    nxt = np.roll(np.arange(len(points)), -1)
    segments = len(points) if cyclic else len(points) - 1
    u = np.arange(resolution) / resolution                       # (r,)
    b = np.stack([(1 - u) ** 3, 3 * u * (1 - u) ** 2, 3 * u ** 2 * (1 - u), u ** 3], -1)
    control = np.stack([points[:segments], handle_right[:segments],
                        handle_left[nxt[:segments]], points[nxt[:segments]]], 1)  # (s, 4, 3)
    curve = np.einsum('rk,skd->srd', b, control).reshape(-1, 3)
    t0, t1 = times[:segments, None], times[nxt[:segments], None]
    t = (t0 + u[None, :] * (np.maximum(t1, t0) - t0)).ravel()
    last = points[nxt[segments - 1]]
    return np.r_[curve, last[None]], np.r_[t, max(times[-1], t[-1])]


def catmull_rom_evaluated(points, times, resolution, cyclic):
    """Uniform Catmull-Rom stroke (end points repeated when not cyclic), as Blender draws it."""
    n = len(points)
    idx = np.arange(n)
    if cyclic:
        p0, p1, p2, p3 = (points[(idx + k) % n] for k in (-1, 0, 1, 2))
        t1, t2 = times, times[(idx + 1) % n]
    else:
        seg = idx[:-1]
        p0, p1 = points[np.maximum(seg - 1, 0)], points[seg]
        p2, p3 = points[seg + 1], points[np.minimum(seg + 2, n - 1)]
        t1, t2 = times[seg], times[seg + 1]
    u = (np.arange(resolution) / resolution)[None, :, None]
    curve = 0.5 * ((2 * p1[:, None]) + (-p0 + p2)[:, None] * u
                   + (2 * p0 - 5 * p1 + 4 * p2 - p3)[:, None] * u ** 2
                   + (-p0 + 3 * p1 - 3 * p2 + p3)[:, None] * u ** 3).reshape(-1, 3)
    t = (t1[:, None] + u[..., 0] * (np.maximum(t2, t1) - t1)[:, None]).ravel()
    end = points[0] if cyclic else points[-1]
    return np.r_[curve, end[None]], np.r_[t, max(times[-1], t[-1])]


# --- curves -------------------------------------------------------------------------

def curve_points(ob, depsgraph):
    """World points (N, 3) of a curve object, evaluated (resolution, NURBS, modifiers),
    splines joined in order, closed splines closed."""
    if len(ob.data.splines) == 0:
        raise PathError(f"Curve '{ob.name}' has no splines: add a spline to it or draw a path with Add Path")
    ob_eval = ob.evaluated_get(depsgraph)
    mesh = ob_eval.to_mesh()
    if mesh is None:                     # nothing evaluates (a text or surface-less curve)
        ob_eval.to_mesh_clear()
        raise PathError(f"Curve '{ob.name}' has no points: add a spline to it")
    try:
        if len(mesh.polygons) == 0:
            vertices, edges = _mesh_arrays(mesh)
            matrix = np.array(ob_eval.matrix_world)
        else:
            vertices = edges = None
    finally:
        ob_eval.to_mesh_clear()
    if vertices is None:                 # bevel/extrude made a surface: evaluate the centre line
        vertices, edges = _centre_line(ob)
        matrix = np.array(ob_eval.matrix_world)
    if len(vertices) == 0:
        raise PathError(f"Curve '{ob.name}' has no points: add a spline to it")
    ordered = vertices[curve_chain_order(len(vertices), edges)]
    return ordered @ matrix[:3, :3].T + matrix[:3, 3]


def curve_chain_order(n_vertices, edges):
    """Vertex order (M,) of a curve mesh: its chains i, i+1, ... in order, each closed
    chain (an edge from its last vertex back to its first) ending with its first vertex."""
    edges = np.sort(edges, axis=1) if len(edges) else np.zeros((0, 2), int)
    step = np.zeros(n_vertices, bool)
    step[edges[edges[:, 1] == edges[:, 0] + 1, 0]] = True
    starts = np.r_[0, np.flatnonzero(~step[:-1]) + 1]
    ends = np.r_[starts[1:] - 1, n_vertices - 1]
    closing = {(int(a), int(b)) for a, b in edges[edges[:, 1] > edges[:, 0] + 1]}
    order = []
    for a, b in zip(starts, ends):
        order.append(np.arange(a, b + 1))
        if b > a + 1 and (a, b) in closing:
            order.append([a])
    return np.concatenate(order).astype(int)


def _centre_line(ob):
    """Vertices and edges of the curve without bevel, extrude and modifiers (a temporary
    copy, removed again)."""
    data = ob.data.copy()
    data.bevel_depth, data.extrude, data.bevel_object, data.taper_object = 0.0, 0.0, None, None
    temp = bpy.data.objects.new("motion_matching_path_tmp", data)
    try:
        mesh = temp.to_mesh()
        try:
            return _mesh_arrays(mesh)
        finally:
            temp.to_mesh_clear()
    finally:
        bpy.data.objects.remove(temp)
        bpy.data.curves.remove(data)


def _mesh_arrays(mesh):
    vertices = np.empty(len(mesh.vertices) * 3, np.float64)
    mesh.vertices.foreach_get("co", vertices)
    edges = np.empty(len(mesh.edges) * 2, np.int64)
    mesh.edges.foreach_get("vertices", edges)
    return vertices.reshape(-1, 3), edges.reshape(-1, 2)


# --- attribute reading ----------------------------------------------------------------

_NUMPY_TYPE = {'FLOAT': np.float32, 'INT': np.int32, 'INT8': np.int8, 'BOOLEAN': np.bool_}


def _floats(attribute, n, default):
    """Scalar attribute (n,) as float64, or `default` everywhere when it does not exist."""
    if attribute is None:
        return np.full(n, float(default))
    out = np.empty(n, _NUMPY_TYPE[attribute.data_type])
    attribute.data.foreach_get("value", out)
    return out.astype(np.float64)


def _vectors(attribute, n, default):
    """Vector attribute (n, 3) float64, or `default` when it does not exist."""
    if attribute is None:
        return default
    out = np.empty(n * 3, np.float64)
    attribute.data.foreach_get("vector", out)
    return out.reshape(-1, 3)


# --- writing ------------------------------------------------------------------------

PATH_COLOR = (1.0, 0.35, 0.05, 1.0)      # bright orange: visible on grey floors and rigs


def path_material():
    """The shared stroke material of path objects (created once)."""
    material = bpy.data.materials.get("Motion Path")
    if material is None or not material.is_grease_pencil:
        material = bpy.data.materials.new("Motion Path")
        bpy.data.materials.create_gpencil_data(material)
        compat.line_material_style(material.grease_pencil, PATH_COLOR)
    return material


def new_path_object(scene, name="Motion Path"):
    """A Grease Pencil v3 object at the origin with a layer, a keyframe at the current
    frame and the path material (not linked to any collection yet)."""
    data = compat.grease_pencils().new(name)
    data.materials.append(path_material())
    layer = data.layers.new("Path", set_active=True)
    layer.frames.new(scene.frame_current)
    ob = bpy.data.objects.new(name, data)
    ob.location = (0.0, 0.0, 0.0)
    return ob


def write_stroke(ob, points_world, times_s=None, radius_m=0.02):
    """Add one POLY stroke to the first layer's current drawing of GP object `ob`.

    points_world (N, 3) or (N, 2) world metres (z = 0 when 2D); times_s (N,) drawing
    times in seconds, stored as the `delta_time` point attribute, or None.
    """
    points = np.asarray(points_world, dtype=np.float64)
    if points.shape[1] == 2:
        points = np.concatenate([points, np.zeros((len(points), 1))], axis=1)
    layer = ob.data.layers[0]
    frame = layer.current_frame() or layer.frames.new(bpy.context.scene.frame_current)
    drawing = frame.drawing
    local = (points - np.array(ob.matrix_world)[:3, 3]) @ np.linalg.inv(np.array(ob.matrix_world)[:3, :3]).T
    before = drawing.attributes.domain_size('POINT')
    drawing.add_strokes([len(points)])
    total = drawing.attributes.domain_size('POINT')

    def write(name, kind, values, width):
        attribute = drawing.attributes.get(name) or drawing.attributes.new(name, kind, 'POINT')
        key = "vector" if width == 3 else "value"
        data = np.empty(total * width, np.float32)
        attribute.data.foreach_get(key, data)
        data = data.reshape(total, width)
        data[before:] = np.asarray(values, np.float32).reshape(-1, width)
        attribute.data.foreach_set(key, data.ravel())

    write("position", 'FLOAT_VECTOR', local, 3)
    write("radius", 'FLOAT', np.full(len(points), radius_m), 1)
    write("opacity", 'FLOAT', np.ones(len(points)), 1)
    if times_s is not None:
        write("delta_time", 'FLOAT', np.asarray(times_s) - float(np.asarray(times_s)[0]), 1)
    drawing.tag_positions_changed()
