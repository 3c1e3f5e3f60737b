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
from ..core.errors import STOPS
from .modal import ModalProgress, is_interactive

STEP_BUDGET_S = 0.05       # work per timer event: the UI stays responsive and Esc is seen


def store_results(owner, result, prefix="result_"):
    """The figures the Results panel shows, saved with the .blend: on the scene
    (scene.motion_matching.result_*), or without `prefix` on a row of Bake All's list."""
    setattr(owner, prefix + "action", result.action.name)
    for name, key in properties.RESULT_FIGURES.items():
        setattr(owner, prefix + name, result.figures.get(key, ""))


class MOTION_MATCHING_OT_bake(ModalProgress, bpy.types.Operator):
    """Bake motion-matched locomotion along the path onto the target armature as a new action"""
    bl_idname = "motion_matching.bake"
    bl_label = "Bake Motion"
    bl_options = {'REGISTER', 'UNDO'}

    _job = None
    _steps = None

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

    def _fail(self, error):
        self.report({'ERROR'}, str(error))
        return {'CANCELLED'}

    def execute(self, context):
        try:
            return self._finish(context, self._prepare(context))
        except STOPS as e:
            return self._fail(e)

    def invoke(self, context, event):
        if not is_interactive(context):
            return self.execute(context)
        try:
            self._job = self._prepare(context)
        except STOPS as e:
            return self._fail(e)
        self._steps = self._job.run()
        return self.start_modal(context, "Baking motion... (Esc to cancel)", 0.001)

    def modal(self, context, event):
        if event.type == 'ESC':
            self._steps.close()       # a half-written action is removed (bridge.action_writer)
            self.end_modal(context)
            self.report({'WARNING'}, "Bake cancelled; nothing was changed")
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        running = False
        try:
            running = self.step_for(context, self._steps, STEP_BUDGET_S)
            if running:
                return {'RUNNING_MODAL'}
            self.end_modal(context)
            return self._finish(context, self._job)
        except STOPS as e:
            return self._fail(e)
        finally:
            if not running:               # any failure too: the timer and progress bar end
                self._steps.close()       # (a half-written action is removed)
                self.end_modal(context)


classes = (MOTION_MATCHING_OT_bake,)
register, unregister = bpy.utils.register_classes_factory(classes)
