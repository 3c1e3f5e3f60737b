# SPDX-License-Identifier: GPL-3.0-or-later
"""What the panels and the viewport overlay show of a bake before and after it runs:
the path as the bake will follow it, the character's start and the last baked hips
trajectory. Everything is cached by a cheap signature of the Blender data it reads, so
panels and draw callbacks can ask on every redraw; nothing here raises for a missing or
broken path or target.
"""

import hashlib

import numpy as np

from ..core.errors import MotionMatchingError
from ..core.body_map import capture_roles
from . import armature, bake, pace, request, store
from .target import start_state

_path_cache = {"key": None, "path": None, "error": None}
_start_cache = {"key": None, "value": None}
# () -> (directory or None, warning or None): the add-on's cache directory, handed in by
# operators.register (preferences.usable_cache_directory; bridge/ reads no preferences).
# Called only when the path is rebuilt. None (not registered): no cache directory.
cache_directory = None


def stable_hash(data):
    """A short hex digest of bytes, the same in every session (Python's hash() of bytes is
    salted per process; a live key is saved with the file, bridge.live)."""
    return hashlib.blake2b(data, digest_size=8).hexdigest()


def _array_hash(collection, attribute, width, dtype=np.float32):
    n = len(collection)
    if n == 0:
        return 0
    values = np.empty(n * width, dtype)
    collection.foreach_get(attribute, values)
    return stable_hash(values.tobytes())


def _matrix_key(matrix):
    return tuple(round(v, 6) for row in matrix for v in row)


def _attribute_hash(attributes, name):
    attribute = attributes.get(name)
    if attribute is None:
        return None
    key = "vector" if attribute.data_type == 'FLOAT_VECTOR' else "value"
    width = 3 if key == "vector" else 1
    dtype = np.float32 if attribute.data_type in {'FLOAT', 'FLOAT_VECTOR'} else np.int32
    if attribute.data_type == 'BOOLEAN':
        dtype = np.bool_
    return _array_hash(attribute.data, key, width, dtype)


def _scene_fps(settings):
    render = settings.id_data.render
    return render.fps / render.fps_base


def path_signature(ob, settings):
    """A cheap key that changes when the path the bake would follow changes: the object,
    its transform, the speed and facing settings, the database and, per visible layer /
    spline, the point data (hashed from one foreach_get each; no evaluation). GP
    modifiers are not part of the path (bridge.paths ignores them); for curves,
    modifiers are not tracked."""
    key = [ob.name, ob.type, _matrix_key(ob.matrix_world), settings.speed_mode, settings.direction_mode,
           round(settings.speed, 6), round(settings.drawn_speed_scale, 6), settings.database_key,
           settings.frame_start, request.marks_of(ob, settings.frame_start, _scene_fps(settings))]   # the marks re-time the path
    if ob.type == 'GREASEPENCIL':
        for layer in ob.data.layers:
            frame = layer.current_frame()
            key += [layer.name, layer.hide, _matrix_key(layer.matrix_local),
                    _matrix_key(layer.parent.matrix_world) if layer.parent else None,
                    frame.frame_number if frame else None]
            drawing = frame.drawing if frame else None
            if drawing is None:
                continue
            attributes = drawing.attributes
            key += [attributes.domain_size('POINT'), attributes.domain_size('CURVE')]
            for name in ("position", "delta_time", "curve_type", "cyclic", "resolution",
                         "handle_left", "handle_right"):
                key.append(_attribute_hash(attributes, name))
    elif ob.type == 'CURVE':
        data = ob.data
        key += [data.resolution_u, data.bevel_depth, data.extrude]
        for spline in data.splines:
            key += [spline.type, spline.use_cyclic_u, spline.resolution_u, spline.order_u,
                    spline.use_endpoint_u, len(spline.points), len(spline.bezier_points)]
            key.append(_array_hash(spline.points, "co", 4))
            for attribute in ("co", "handle_left", "handle_right"):
                key.append(_array_hash(spline.bezier_points, attribute, 3))
    return tuple(key)


def cached_path(scene):
    """(the core Path as the bake will follow it, None), or (None, error message).

    bridge.bake.path_as_baked with the scene's settings and the built database (when it
    is in memory: speeds clamped to it) and, for Pace facing, the pace network. Rebuilt
    only when `path_signature` changes."""
    settings = scene.motion_matching
    ob = settings.path
    if ob is None:
        return None, "No path object"
    try:
        key = path_signature(ob, settings)
    except (AttributeError, ReferenceError, RuntimeError, TypeError) as e:
        return None, f"Path '{ob.name}' cannot be read: {e}"
    if key != _path_cache["key"]:
        # drawn: the marks' targets are read where they are (request.marks_of; no frame
        # changes in a draw), which does not change the path's timing
        marks = request.marks_of(ob, settings.frame_start, _scene_fps(settings), scene)
        baking = request.from_scene(scene, cache_directory()[0] if cache_directory else None, marks=marks)
        db = store.get(baking.database_key, baking.cache_dir)
        try:
            network = pace.network_for(db, baking.cache_dir)[0] if baking.pace_untimed and db is not None else None
            path, error = bake.path_as_baked(ob, baking, db, network), None
        except MotionMatchingError as e:
            path, error = None, str(e)
        _path_cache.update(key=key, path=path, error=error)
    return _path_cache["path"], _path_cache["error"]


def character_start(scene):
    """((3,) hips ground position at z = 0, heading in radians) of the target at the bake's
    frame start, or None when there is no usable target (see bridge.target.start_state)."""
    settings = scene.motion_matching
    ob = settings.target
    if ob is None or ob.type != 'ARMATURE':
        return None
    ad = ob.animation_data
    action = ad.action if ad else None
    overrides = request.bone_map(settings)
    from_fcurves = action is not None and not armature.needs_depsgraph(ob)
    key = (ob.name, action.name if action else None, settings.frame_start, _matrix_key(ob.matrix_world),
           overrides, None if from_fcurves else _array_hash(ob.pose.bones, "matrix", 16))
    if key != _start_cache["key"]:
        _start_cache.update(key=key, value=_character_start(ob, scene, settings.frame_start, dict(overrides)))
    return _start_cache["value"]


def _character_start(ob, scene, frame, overrides):
    skeleton = armature.skeleton_of(ob)
    try:
        roles = capture_roles(skeleton.names, skeleton.parents, overrides)
    except MotionMatchingError:                  # not a rig the bake can use: no marker
        return None
    names = {role: skeleton.names[i] for role, i in roles.items()}
    root_xy, heading, _ = start_state(ob, scene, frame, names, in_draw=True)
    return np.array([root_xy[0], root_xy[1], 0.0]), heading


def baked_trajectory(scene):
    """(T, 3) world hips positions of the scene's last bake, if it was baked this session."""
    result = bake.result_for(scene.motion_matching.result_action)
    return None if result is None else result.hips_trajectory


def clear_caches():
    _path_cache.update(key=None, path=None, error=None)
    _start_cache.update(key=None, value=None)
