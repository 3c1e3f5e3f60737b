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

import bpy

from ..core.errors import MotionMatchingError
from . import bake, preview, request

LIVE_MARK = "motion_matching_live"                  # custom property on the actions live bakes made
BEFORE_LIVE = "motion_matching_live_before"          # on such an action: the action the target had before
LIVE_KEY = "motion_matching_live_key"                # on such an action: its signature's digest (key_digest)

_state = {"key": None, "busy": False, "status": "", "seconds": None}


def signature(scene):
    """What a live bake depends on, or None when there is nothing to bake (Live off, no path
    or target)."""
    s = scene.motion_matching
    if not s.live or s.path is None or s.target is None:
        return None
    try:
        path_key = preview.path_signature(s.path, s)
    except (AttributeError, ReferenceError, RuntimeError, TypeError):
        return None
    return (path_key, s.target.name, s.frame_start, s.direction_mode, s.trajectory_mode, s.use_foot_locking,
            request.match_settings(s), request.bone_map(s))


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
    BakeResult, or None when nothing changed (or a bake is running). A bake error is kept
    as the status (no report: there is no operator), and the scene stays as it was."""
    key = signature(scene)
    if key is None or key == _state["key"] or _state["busy"]:
        return None
    _state.update(key=key, busy=True)
    started = time.perf_counter()
    target = scene.motion_matching.target
    ad = target.animation_data
    last_live = ad.action if ad is not None and ad.action is not None and ad.action.get(LIVE_MARK) else None
    try:
        if last_live is not None:            # start from the user's pose, not from the last live result
            assign(target, bpy.data.actions.get(last_live.get(BEFORE_LIVE, "")))
        before = target.animation_data.action if target.animation_data else None
        result = bake.bake(request.from_scene(scene, cache_dir))
    except MotionMatchingError as error:
        if last_live is not None:
            assign(target, last_live)
        _state.update(busy=False, status=f"Live: {error}", seconds=None)
        return None
    result.action[LIVE_MARK] = True
    result.action[BEFORE_LIVE] = before.name if before is not None else ""
    result.action[LIVE_KEY] = key_digest(key)
    if last_live is not None and last_live != result.action:
        bpy.data.actions.remove(last_live)
    seconds = time.perf_counter() - started
    _state.update(busy=False, status=f"Live: baked '{result.action.name}' in {seconds:.2f} s", seconds=seconds)
    return result


def assign(ob, action):
    """Put `action` (or none) back on `ob`, in its first slot."""
    ad = ob.animation_data_create()
    ad.action = action
    if action is not None and len(action.slots):
        ad.action_slot = action.slots[0]
