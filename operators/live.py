# SPDX-License-Identifier: GPL-3.0-or-later
"""Live re-bake (scene.motion_matching.live): a depsgraph handler bakes the scene again
when the stroke, the marks or the settings change (bridge.live); no busy loop. In the UI
the bake waits until the changes have stopped for SETTLE_S (a stroke being drawn changes
the drawing at every step: the bake comes after the pen lifts), through a one-shot timer;
headless it bakes at once. Turning Live off stops it; handler and timer go on unregister."""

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
    settings = getattr(scene, "motion_matching", None)
    if settings is None or not settings.live or live.signature(scene) == live.last_signature():
        return
    if bpy.app.background:
        rebake(scene)
        return
    _last_change["at"] = time.monotonic()
    if not bpy.app.timers.is_registered(_settled):
        bpy.app.timers.register(_settled, first_interval=SETTLE_S)


def register():
    if on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(on_depsgraph_update)


def unregister():
    while on_depsgraph_update in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(on_depsgraph_update)
    if bpy.app.timers.is_registered(_settled):
        bpy.app.timers.unregister(_settled)
    live.forget()
