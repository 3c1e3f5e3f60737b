# SPDX-License-Identifier: GPL-3.0-or-later
"""Train Pace Network: the GRU that predicts future facing (core.pace_network), trained with
PyTorch on the current motion database and saved beside the database cache."""

import time

import bpy
from bpy.props import IntProperty

from .. import preferences
from ..bridge import pace as pace_bridge
from ..bridge import store
from ..core import pace_train
from ..core.errors import STOPS
from .modal import ModalProgress, is_interactive

STATUS_KEY = "motion_matching_pace_status"   # scene custom property shown by the panel
EPOCHS_PER_TIMER = 2                          # interactive: epochs between UI updates


class MOTION_MATCHING_OT_train_pace_network(ModalProgress, bpy.types.Operator):
    """Train the pace network (future facing and speed) on the motion database; needs PyTorch"""
    bl_idname = "motion_matching.train_pace_network"
    bl_label = "Train Pace Network"
    bl_options = {'REGISTER'}

    epochs: IntProperty(name="Epochs", default=pace_train.TrainSettings.epochs, min=1, max=1000,
                        description="Passes over the training data")
    seed: IntProperty(name="Seed", default=0, min=0, description="Random seed (the same seed gives the same network)")

    _steps = None
    _db = None
    _cache_dir = None

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def _prepare(self, context):
        """(database, cache directory, training generator); PaceTrainingError for the user."""
        cache_dir, _ = preferences.usable_cache_directory()
        db = self._db = store.get(context.scene.motion_matching.database_key, cache_dir)
        if db is None:
            raise pace_train.PaceTrainingError("The motion database is empty: import mocap and click Build "
                                               "Database first")
        settings = pace_train.TrainSettings(epochs=self.epochs, seed=self.seed)
        return db, cache_dir, pace_train.training_steps(db, settings=settings)

    def _finish(self, context, result):
        scene = context.scene
        try:
            path = pace_bridge.put_trained(self._db, result.network, self._cache_dir)
            where = f"saved to '{path}'" if path else "kept for this session (no cache directory)"
            level = 'INFO'
        except OSError as e:
            where = f"kept for this session: could not write the cache ({e.strerror})"
            level = 'WARNING'
        status = (f"Trained on this database: {len(result.network.trained_on)} clips, "
                  f"{result.seconds:.0f} s, {time.strftime('%H:%M')}")
        scene[STATUS_KEY] = status
        self.report({level}, f"Pace network trained in {result.seconds:.1f} s on {result.sample_count} frames "
                             f"(final L1 {result.losses[-1]:.3f}); {where}")
        return {'FINISHED'}

    def _fail(self, context, message):
        context.scene[STATUS_KEY] = pace_bridge.status_text(self._db, self._cache_dir)
        self.report({'ERROR'}, message)
        return {'CANCELLED'}

    def execute(self, context):
        wm = context.window_manager
        try:
            self._db, self._cache_dir, steps = self._prepare(context)
        except STOPS as e:
            return self._fail(context, str(e))
        wm.progress_begin(0, 100)
        try:
            while True:
                try:
                    fraction, _ = next(steps)
                except StopIteration as done:
                    result = done.value
                    break
                wm.progress_update(int(100 * fraction))
        finally:
            wm.progress_end()
        return self._finish(context, result)

    def invoke(self, context, event):
        if not is_interactive(context):
            return self.execute(context)
        try:
            self._db, self._cache_dir, self._steps = self._prepare(context)
        except STOPS as e:
            return self._fail(context, str(e))
        return self.start_modal(context, "Training the pace network... (Esc to cancel)", 0.01)


    def modal(self, context, event):
        if event.type == 'ESC':
            self._steps.close()
            self.end_modal(context)
            self.report({'WARNING'}, "Pace network training cancelled; bakes keep using the previous network")
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        for _ in range(EPOCHS_PER_TIMER):
            try:
                fraction, loss = next(self._steps)
            except StopIteration as done:
                self.end_modal(context)
                return self._finish(context, done.value)
            except RuntimeError as e:   # torch failing mid-way (out of memory, ...)
                self.end_modal(context)
                return self._fail(context, f"Pace network training failed: {e}")
            context.window_manager.progress_update(int(100 * fraction))
            context.workspace.status_text_set(f"Training the pace network: {100 * fraction:.0f}%, "
                                              f"L1 {loss:.3f} (Esc to cancel)")
        return {'RUNNING_MODAL'}


classes = (MOTION_MATCHING_OT_train_pace_network,)
register, unregister = bpy.utils.register_classes_factory(classes)
