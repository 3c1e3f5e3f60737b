# SPDX-License-Identifier: GPL-3.0-or-later
"""Live re-bake (scene.motion_matching.live): a depsgraph handler bakes the scene again
when anything the bake reads changed (bridge.live.signature: the stroke, the marks, the
settings, the target's Bone Map); no busy loop. Every setting, mark and Bone Map value a
bake reads tags its data block when it changes (properties._bake_input_changed: a property
an add-on defines tags nothing by itself), so the handler runs on the next update, in the
UI as from Python (view_layer.update()). In the UI the bake waits until the changes have
stopped for SETTLE_S (a stroke being drawn changes the drawing at every step: the bake
comes after the pen lifts), through a one-shot timer; headless it bakes at once. Turning
Live off, or Esc, stops it: turning Live on in the UI starts a modal live session
(MOTION_MATCHING_OT_live_session, a window handler that lets every event through, waits
for Esc, which turns Live off, and every WATCH_S compares the signature, for a change no
property update reports, a mark collection edited from Python say; it ends by itself when
Live is turned off). A file opened with Live on goes on live: its result there counts as the last
live bake (no bake at load; a stale one is baked again), and in the UI its session starts
again (Blender ends every modal handler when it loads a file). Handlers, timers and session
go on unregister."""

import time

import bpy
from bpy.app.handlers import persistent

from .. import preferences
from ..bridge import live

SETTLE_S = 0.3                  # no change for this long: the stroke (or the edit) is done
_last_change = {"at": 0.0}


def rebake(scene):
    live.rebake_if_changed(scene, preferences.usable_cache_directory()[0])


def _settled():
    """Timer: bake once the changes have stopped for SETTLE_S (None: the timer ends)."""
    waited = time.monotonic() - _last_change["at"]
    if waited < SETTLE_S:
        return SETTLE_S - waited
    scene = bpy.context.scene
    if scene is not None and getattr(scene, "motion_matching", None) is not None and scene.motion_matching.live:
        rebake(scene)
    return None


@persistent
def on_depsgraph_update(scene, _depsgraph):
    check(scene)


def check(scene):
    """Schedule a live bake of `scene` when Live is on and its signature changed since the last."""
    settings = getattr(scene, "motion_matching", None)
    if settings is None or not settings.live or live.signature(scene) == live.last_signature():
        return
    schedule(scene)


def schedule(scene):
    """Bake `scene` once its changes settle (headless: at once)."""
    if bpy.app.background:
        rebake(scene)
        return
    _last_change["at"] = time.monotonic()
    if not bpy.app.timers.is_registered(_settled):
        bpy.app.timers.register(_settled, first_interval=SETTLE_S)


def stop(scene):
    """Turn Live off on `scene` and drop a bake waiting for the changes to settle."""
    if bpy.app.timers.is_registered(_settled):
        bpy.app.timers.unregister(_settled)
    if scene is not None and getattr(scene, "motion_matching", None) is not None and scene.motion_matching.live:
        scene.motion_matching.live = False


_session = {"running": False, "timer": None}


def start_session():
    """Timer: start the live session in the first window while Live is on (None: the timer ends)."""
    wm = bpy.context.window_manager
    scene = bpy.context.scene
    if wm is None or not wm.windows or scene is None or not scene.motion_matching.live or _session["running"]:
        return None
    window = wm.windows[0]
    with bpy.context.temp_override(window=window, screen=window.screen):
        bpy.ops.motion_matching.live_session('INVOKE_DEFAULT')
    return None


@persistent
def on_load_pre(_filepath):
    """Before a file loads: its modal handlers end with the old window state."""
    if bpy.app.timers.is_registered(_settled):
        bpy.app.timers.unregister(_settled)
    _end_session(bpy.context.window_manager)
    live.forget()


@persistent
def on_load_post(_filepath):
    """A file opened with Live on: its live result is the last live bake; the session starts again."""
    scene = bpy.context.scene
    if scene is None or getattr(scene, "motion_matching", None) is None or not scene.motion_matching.live:
        return
    if not live.adopt(scene):
        schedule(scene)                      # its live result is stale (or missing): bake it now
    if not bpy.app.background and not bpy.app.timers.is_registered(start_session):
        bpy.app.timers.register(start_session, first_interval=0.1)


WATCH_S = 0.5                   # the live session compares the signature this often (UI)


class MOTION_MATCHING_OT_live_session(bpy.types.Operator):
    """While Live is on: Esc turns it off (every other event goes on as usual)"""
    bl_idname = "motion_matching.live_session"
    bl_label = "Live Session"
    bl_options = {'INTERNAL'}

    def invoke(self, context, event):
        if context.window is None or _session["running"] or not context.scene.motion_matching.live:
            return {'CANCELLED'}
        context.window_manager.modal_handler_add(self)
        # A change no property update reports (a mark collection edited from Python) is
        # caught by comparing the signature on a window timer.
        _session["timer"] = context.window_manager.event_timer_add(WATCH_S, window=context.window)
        _session["running"] = True
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        scene = context.scene
        if scene is None or not scene.motion_matching.live:
            _end_session(getattr(context, "window_manager", None))
            return {'CANCELLED', 'PASS_THROUGH'}          # Live was turned off: the event is not ours
        if event.type == 'ESC' and getattr(event, "value", 'PRESS') == 'PRESS':
            stop(scene)
            _end_session(getattr(context, "window_manager", None))
            self.report({'INFO'}, "Live off (Esc)")
            return {'CANCELLED'}
        if event.type == 'TIMER':
            check(scene)
        return {'PASS_THROUGH'}


def _end_session(window_manager):
    """The live session is over (or its file is): its timer goes."""
    _session["running"] = False
    timer, _session["timer"] = _session["timer"], None
    if timer is not None and window_manager is not None:
        window_manager.event_timer_remove(timer)


HANDLERS = (("depsgraph_update_post", on_depsgraph_update), ("load_pre", on_load_pre),
            ("load_post", on_load_post))


def register():
    bpy.utils.register_class(MOTION_MATCHING_OT_live_session)
    for name, handler in HANDLERS:
        if handler not in getattr(bpy.app.handlers, name):
            getattr(bpy.app.handlers, name).append(handler)


def unregister():
    for name, handler in HANDLERS:
        while handler in getattr(bpy.app.handlers, name):
            getattr(bpy.app.handlers, name).remove(handler)
    for timer in (_settled, start_session):
        if bpy.app.timers.is_registered(timer):
            bpy.app.timers.unregister(timer)
    bpy.utils.unregister_class(MOTION_MATCHING_OT_live_session)   # Blender drops its running handler with it
    _end_session(bpy.context.window_manager)
    live.forget()
