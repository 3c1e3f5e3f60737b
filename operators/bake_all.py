# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake All: every path whose performer has a target, each onto its own rig, in one run.

The operator prepares bridge.performers.BakeAllJob (every performer checked and its
request built before anything is keyed), runs it (stepwise under a modal timer with one
progress bar and Esc when interactive, at once headless) and stores one row per character
in scene.motion_matching.results. Paths without a performer are skipped with a note.
"""

import bpy

from .. import preferences
from ..bridge import performers
from .bake import store_results
from .modal import ModalJob


def store_all_results(settings, job):
    """Bake All's list (scene.motion_matching.results): one row per character baked, in
    path-name order, replacing the last run's."""
    settings.results.clear()
    for ob, rig, result in job.results:
        row = settings.results.add()
        row.path, row.target, row.seed = ob.name, rig.name, ob.motion_matching_performer.seed
        store_results(row, result, prefix="")
    settings.results_index = 0


class MOTION_MATCHING_OT_bake_all(ModalJob, bpy.types.Operator):
    """Bake every path whose performer has a target onto its rig, each as a new action"""
    bl_idname = "motion_matching.bake_all"
    bl_label = "Bake All"
    bl_options = {'REGISTER', 'UNDO'}
    CANCELLED_TEXT = "Bake All cancelled; nothing was changed"

    @classmethod
    def poll(cls, context):
        return context.scene is not None and context.mode == 'OBJECT'

    def _prepare(self, context):
        cache_dir, cache_warning = preferences.usable_cache_directory()
        job = performers.BakeAllJob(context.scene, cache_dir)
        if cache_warning:
            job.warnings.insert(0, f"Baking, but {cache_warning}")
        return job

    def running_text(self, job):
        return f"Baking {len(job.jobs)} characters... (Esc to cancel)"

    def _finish(self, context, job):
        job.finish()
        store_all_results(context.scene.motion_matching, job)
        for warning in job.warnings:
            self.report({'WARNING'}, warning)
        if job.skipped:
            self.report({'INFO'}, f"Skipped {len(job.skipped)} path(s) without a performer target: "
                                  f"{', '.join(repr(name) for name in job.skipped)}")
        arrived = sum(result.figures["arrived"] for _, _, result in job.results)
        seconds = sum(result.timings_s["total"] for _, _, result in job.results)
        self.report({'INFO'}, f"Baked {len(job.results)} character(s) in {seconds:.1f} s, {arrived} reached "
                              f"their path's end: " + ", ".join(f"'{result.action.name}'" for _, _, result in job.results))
        return {'FINISHED'}


classes = (MOTION_MATCHING_OT_bake_all,)
register, unregister = bpy.utils.register_classes_factory(classes)
