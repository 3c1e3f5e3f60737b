# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake Motion: motion matching along the path, keyed onto the target as a new action.

The operator builds one BakeRequest from the scene (bridge.request.from_scene), runs it
with bridge.bake (stepwise under a modal timer when interactive) and reports the
BakeResult. Every user-facing problem arrives as a MotionMatchingError.
"""

import bpy

from .. import preferences, properties
from ..bridge import bake as bake_bridge
from ..bridge import mocap, request as bake_request
from .modal import ModalJob


def store_results(owner, result, prefix="result_"):
    """The figures the Results panel shows, saved with the .blend: on the scene
    (scene.motion_matching.result_*), or without `prefix` on a row of Bake All's list."""
    setattr(owner, prefix + "action", result.action.name)
    for name, key in properties.RESULT_FIGURES.items():
        setattr(owner, prefix + name, result.figures.get(key, ""))


class MOTION_MATCHING_OT_bake(ModalJob, bpy.types.Operator):
    """Bake motion-matched locomotion along the path onto the target armature as a new action"""
    bl_idname = "motion_matching.bake"
    bl_label = "Bake Motion"
    bl_options = {'REGISTER', 'UNDO'}
    RUNNING_TEXT = "Baking motion... (Esc to cancel)"
    CANCELLED_TEXT = "Bake cancelled; nothing was changed"

    @classmethod
    def poll(cls, context):
        return context.scene is not None and context.mode == 'OBJECT'

    def _prepare(self, context):
        cache_dir, cache_warning = preferences.usable_cache_directory()
        job = bake_bridge.BakeJob(bake_request.from_scene(context.scene, cache_dir))
        if cache_warning:
            job.warnings.insert(0, f"Baking, but {cache_warning}")
        return job

    def _finish(self, context, job):
        result = job.finish()
        settings = context.scene.motion_matching
        store_results(settings, result)
        for warning in result.warnings:
            self.report({'WARNING'}, warning)
        target = job.request.target
        source = settings.source_collection or mocap.database_collection(context.scene, create=False)
        if source is not None and target.name in source.all_objects:
            self.report({'WARNING'}, f"'{target.name}' is in the '{source.name}' collection: the next Build "
                                     f"Database will read its baked action as a clip; move the rig out of it")
        f = result.figures
        summary = result.summary(job.request.scene_fps)
        if f["arrived"]:
            self.report({'INFO'}, f"Baked {summary}")
        else:          # the reason is one of result.warnings, reported above
            self.report({'WARNING'}, f"Baked {summary}, but it did not reach the path's end: it stopped "
                                     f"{f['end_distance_m']:.2f} m from it")
        return {'FINISHED'}


classes = (MOTION_MATCHING_OT_bake,)
register, unregister = bpy.utils.register_classes_factory(classes)
