"""Directing helpers shared by the directing tests and benchmarks/bench_directing.py: a
straight path with marks in front of the character, an Empty beside it, an operator bake
read back, retiming an action, the keys before a frame, a bake continuing a captured walk,
the longest stand."""

import numpy as np

from . import path_suite

def straight(addon, harness, target, length_m, marks=(), name="Directed Path"):
    import bpy
    position, heading = harness.character_start(addon, target)
    x = np.linspace(0.0, length_m, int(length_m * 20) + 1)
    ob = harness.make_path(addon, path_suite.place(np.c_[x, np.zeros_like(x)], position, heading), None, name)
    for distance, values in marks:
        bpy.ops.motion_matching.add_mark(distance=distance)
        mark = next(m for m in ob.motion_matching_marks if abs(m.distance - distance) < 1e-6)
        for key, value in values.items():
            setattr(mark, key, value)
    return ob


def car_beside(addon, harness, target, name="Car", along_m=5.0, left_m=3.0):
    """An Empty (the facing target) along_m ahead of the character and left_m to its left,
    in the scene."""
    import bpy
    car = bpy.data.objects.new(name, None)
    bpy.context.scene.collection.objects.link(car)
    position, heading = harness.character_start(addon, target)
    car.location = (*path_suite.place(np.array([[along_m, left_m]]), position, heading)[0], 0.0)
    return car


def operator_bake(addon, harness, db, target):
    """(hips (T, 2), heading (T,) read back at the scene rate, BakeResult); the target's action restored."""
    heads, result = harness.baked_and_read(addon, target, db.bone_names)
    i = db.roles
    across = heads[:, i["right_thigh"], :2] - heads[:, i["left_thigh"], :2]
    return heads[:, i["hips"], :2], np.arctan2(across[:, 0], -across[:, 1]), result


def retime(action, factor):
    """The action's keys (and handles) moved to frame 1 + (frame - 1) * factor."""
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                for fc in bag.fcurves:
                    for name in ("co", "handle_left", "handle_right"):
                        values = np.empty(2 * len(fc.keyframe_points))
                        fc.keyframe_points.foreach_get(name, values)
                        values[0::2] = 1.0 + (values[0::2] - 1.0) * factor
                        fc.keyframe_points.foreach_set(name, values)
                    fc.update()


def keys_before(action, frame):
    """{(data path, index): [(frame, value), ...]} of an action's keys before `frame` (by more
    than 1e-3 of a frame, as bridge.action_writer.keys_before: a retimed key a rounding
    error short of Frame Start is the key at Frame Start)."""
    out = {}
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                for fc in bag.fcurves:
                    out[fc.data_path, fc.array_index] = [tuple(k.co) for k in fc.keyframe_points
                                                         if k.co[0] < frame - 1e-3]
    return out


def continuation(addon, harness, db, target, frame_start=40, scale=1.0):
    """(largest joint acceleration relative to the hips over frames frame_start - 3 ..
    frame_start + 3, the walk's own largest) m/s^2 of a bake continuing a captured walk
    (retimed to its capture rate: Import Mocap keys one captured frame per scene frame) on
    a walker `scale` times the capture's size, and whether the keys before Frame Start
    stayed as they were."""
    import bpy
    scene = bpy.context.scene
    settings = scene.motion_matching
    walker = harness.make_character("Walker", clip="Male2_B3_Walk.bvh")
    walker.scale = (scale, scale, scale)
    bpy.context.view_layer.update()
    fps = scene.render.fps / scene.render.fps_base
    try:
        walk = walker.animation_data.action
        retime(walk, fps / float(walker[addon.bridge.armature.SOURCE_FPS_PROP]))
        hips = db.roles["hips"]
        own, _ = harness.read_back(walker, walk, db.bone_names, [])
        settings.frame_start, settings.use_foot_locking = frame_start, True
        straight(addon, harness, walker, 8.0 * scale, name="Continued Path")
        before = keys_before(walk, frame_start)
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
        baked = walker.animation_data.action
        kept = keys_before(baked, frame_start) == before
        heads, _ = harness.read_back(walker, baked, db.bone_names, [])
        j = frame_start - int(baked.frame_range[0])
        acceleration = addon.core.metrics.max_joint_acceleration
        return acceleration(heads[j - 4:j + 5], hips, fps), acceleration(own, hips, fps), kept
    finally:
        settings.target, settings.frame_start = target, 1
        bpy.data.objects.remove(walker)


STILL_M_S = 0.3                  # standing: the hips slower than this
PAUSE_JOIN_S = 1.0               # the joins into and out of a stand: this much either side of it


def longest_stand(hips_xy, fps):
    """(seconds, first frame, last frame) of the longest run of frames with the hips
    (T, 2) slower than STILL_M_S."""
    still = np.linalg.norm(np.gradient(hips_xy, axis=0), axis=1) * fps < STILL_M_S
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if not len(starts):
        return 0.0, 0, 0
    k = int(np.argmax(stops - starts))
    return (stops[k] - starts[k]) / fps, int(starts[k]), int(stops[k] - 1)
