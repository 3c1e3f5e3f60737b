# SPDX-License-Identifier: GPL-3.0-or-later
"""Live re-bake: the scene is baked again whenever what the bake reads changed (the
stroke, the marks, the settings, the target), replacing only the previous live result.

operators/live.py calls `rebake_if_changed` from a depsgraph handler (after the changes
settle, in the UI) while scene.motion_matching.live is on. A live bake starts from the pose the target had before
the first live bake (the action it had then, kept with a fake user, as every bake keeps
it), and removes the action the previous live bake made; an action the user made or
assigned is never removed (only actions marked LIVE_MARK are).
"""

import time
from dataclasses import fields

import bpy
import mathutils
import numpy as np

from ..core.errors import MotionMatchingError
from . import bake, preview, request

LIVE_MARK = "motion_matching_live"                  # custom property on the actions live bakes made
BEFORE_LIVE = "motion_matching_live_before"          # on such an action: the action the target had before
LIVE_KEY = "motion_matching_live_key"                # on such an action: its signature's digest (key_digest)

_state = {"key": None, "busy": False, "status": "", "seconds": None}


NOT_SCENE_INPUTS = ("scene", "cache_dir", "write_action", "record")   # BakeRequest fields no edit changes


def signature(scene):
    """What a live bake depends on, or None when there is nothing to bake (Live off, no path
    or target): the path's points and transform (preview.path_signature), then every field
    of the scene's BakeRequest but NOT_SCENE_INPUTS, as (name, value) pairs (objects by
    name). The marks' moving facing targets are read where they are now (a depsgraph
    handler must not change the frame), and the target's world matrix as the handler sees
    it (evaluating the depsgraph from it would run the handler again)."""
    s = scene.motion_matching
    if not s.live or s.path is None or s.target is None:
        return None
    try:
        path_key = preview.path_signature(s.path, s)
        fps = scene.render.fps / scene.render.fps_base
        bake_request = request.from_scene(scene, marks=request.marks_of(s.path, s.frame_start, fps),
                                          target_world=np.array(s.target.matrix_world))
    except (AttributeError, ReferenceError, RuntimeError, TypeError):
        return None
    return (path_key, *((f.name, _value_key(getattr(bake_request, f.name))) for f in fields(bake_request)
                        if f.name not in NOT_SCENE_INPUTS))


def _value_key(value):
    """A request field's value as a key that compares with == and reads the same in every
    session: an ID by its name, an array or matrix by its numbers."""
    if isinstance(value, bpy.types.ID):
        return value.name
    if isinstance(value, (np.ndarray, mathutils.Matrix, mathutils.Vector)):
        return tuple(np.asarray(value, dtype=float).round(9).ravel().tolist())
    return value


def key_digest(key):
    """The digest of a signature, the same in every session (saved on the live result)."""
    return preview.stable_hash(repr(key).encode())


def last_signature():
    """The signature of the last live bake (None before the first)."""
    return _state["key"]


def status():
    """(message, seconds of the last live bake or None) for the panel."""
    return _state["status"], _state["seconds"]


def adopt(scene):
    """A scene opened with Live on: when its target wears the live result of the scene as
    it is now (the digest saved on it matches), that result is taken as the last live bake,
    so nothing is baked until something changes; True then, else False (a stale result,
    saved before its re-bake ran, or none: the caller bakes)."""
    key = signature(scene)
    target = scene.motion_matching.target
    ad = target.animation_data if target is not None else None
    action = ad.action if ad is not None else None
    if key is not None and action is not None and action.get(LIVE_MARK) and action.get(LIVE_KEY) == key_digest(key):
        _state.update(key=key, busy=False, status=f"Live: '{action.name}' (from the file)", seconds=None)
        return True
    return False


def forget():
    _state.update(key=None, busy=False, status="", seconds=None)


def rebake_if_changed(scene, cache_dir=None):
    """Bake `scene` again when its signature changed since the last live bake; the
    BakeResult, or None when nothing changed (or a bake is running). A failed bake leaves
    the scene as it was, Live not busy and the failure as the status (no report: there is
    no operator); the next edit bakes again. A MotionMatchingError (the user's to fix) ends
    there; any other error is a bug: it propagates, so Blender prints its traceback."""
    key = signature(scene)
    if key is None or key == _state["key"] or _state["busy"]:
        return None
    _state.update(key=key, busy=True)
    started = time.perf_counter()
    target = scene.motion_matching.target
    ad = target.animation_data
    last_live = ad.action if ad is not None and ad.action is not None and ad.action.get(LIVE_MARK) else None
    result = None
    with _LiveBake(target, last_live):
        if last_live is not None:            # start from the user's pose, not from the last live result
            assign(target, bpy.data.actions.get(last_live.get(BEFORE_LIVE, "")))
        before = target.animation_data.action if target.animation_data else None
        result = bake.bake(request.from_scene(scene, cache_dir))
    if result is None:                       # a MotionMatchingError: its message is the status
        return None
    result.action[LIVE_MARK] = True
    result.action[BEFORE_LIVE] = before.name if before is not None else ""
    result.action[LIVE_KEY] = key_digest(key)
    if last_live is not None and last_live != result.action:
        bpy.data.actions.remove(last_live)
    seconds = time.perf_counter() - started
    _state.update(status=f"Live: baked '{result.action.name}' in {seconds:.2f} s", seconds=seconds)
    return result


class _LiveBake:
    """Around one live bake (a with block, not an except: nothing is swallowed but the
    user's errors): Live is never left busy; on a failure the target gets its last live
    result back and the status says what failed. Only a MotionMatchingError stops there."""

    def __init__(self, target, last_live):
        self.target, self.last_live = target, last_live

    def __enter__(self):
        return self

    def __exit__(self, kind, error, _traceback):
        _state["busy"] = False
        if error is None:
            return False
        if self.last_live is not None:
            assign(self.target, self.last_live)
        if isinstance(error, MotionMatchingError):
            _state.update(status=f"Live: {error}", seconds=None)
            return True
        _state.update(status=f"Live: the bake failed ({kind.__name__}: {error}), a bug: the system console "
                      "has its traceback. The next edit bakes again", seconds=None)
        return False


def assign(ob, action):
    """Put `action` (or none) back on `ob`, in its first slot."""
    ad = ob.animation_data_create()
    ad.action = action
    if action is not None and len(action.slots):
        ad.action_slot = action.slots[0]
