# SPDX-License-Identifier: GPL-3.0-or-later
"""Live re-bake (scene.motion_matching.live): a depsgraph handler bakes the scene again
when the stroke, the marks or the settings change (bridge.live); no busy loop, no timer.
Turning Live off stops it; the handler is removed on unregister."""

import bpy
from bpy.app.handlers import persistent

from .. import preferences
from ..bridge import live


@persistent
def on_depsgraph_update(scene, _depsgraph):
    settings = getattr(scene, "motion_matching", None)
    if settings is not None and settings.live:
        live.rebake_if_changed(scene, preferences.usable_cache_directory()[0])


def register():
    if on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(on_depsgraph_update)


def unregister():
    while on_depsgraph_update in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(on_depsgraph_update)
    live.forget()
