# SPDX-License-Identifier: GPL-3.0-or-later
"""Timer-driven modal runs for long operators (bake, training): progress, Esc to cancel.

Headless (background mode, tests, the batch command) there is no event loop, so the
operators run synchronously in execute() instead.
"""

import time

import bpy

from ..core.errors import STOPS


def is_interactive(context):
    return not bpy.app.background and context.window is not None


class ModalProgress:
    """Mixin for operators that step a job on a timer while the UI stays responsive."""

    _timer = None

    def start_modal(self, context, status_text, interval_s):
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(interval_s, window=context.window)
        wm.modal_handler_add(self)
        context.workspace.status_text_set(status_text)
        return {'RUNNING_MODAL'}

    def end_modal(self, context):
        """Remove the timer, progress bar and status text (once: later calls do nothing)."""
        if self._timer is None:
            return
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        self._timer = None
        wm.progress_end()
        context.workspace.status_text_set(None)

    def step_for(self, context, steps, budget_s):
        """Advance the generator `steps` (yielding the fraction done, 0 to 1) for up to
        budget_s seconds, updating the progress bar; False once it is exhausted."""
        until = time.perf_counter() + budget_s
        for fraction in steps:
            context.window_manager.progress_update(int(100 * fraction))
            if time.perf_counter() >= until:
                return True
        return False


class ModalJob(ModalProgress):
    """Mixin for operators that run one job (a bake, Bake All): prepared at once (every
    check before anything changes), then run stepwise under a timer with a progress bar
    and Esc when interactive, at once headless. The operator supplies _prepare(context) ->
    job (job.run() yields the fraction done; closing it puts the scene back) and
    _finish(context, job) -> {'FINISHED'}, and the texts RUNNING_TEXT (or running_text(job))
    and CANCELLED_TEXT."""

    STEP_BUDGET_S = 0.05       # work per timer event: the UI stays responsive and Esc is seen
    RUNNING_TEXT = "Working... (Esc to cancel)"
    CANCELLED_TEXT = "Cancelled; nothing was changed"

    _job = None
    _steps = None

    def running_text(self, job):
        """The status bar's text while `job` runs."""
        return self.RUNNING_TEXT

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
        return self.start_modal(context, self.running_text(self._job), 0.001)

    def modal(self, context, event):
        if event.type == 'ESC':
            self._steps.close()       # the job puts the scene back (a half-written action removed)
            self.end_modal(context)
            self.report({'WARNING'}, self.CANCELLED_TEXT)
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        running = False
        try:
            running = self.step_for(context, self._steps, self.STEP_BUDGET_S)
            if running:
                return {'RUNNING_MODAL'}
            self.end_modal(context)
            return self._finish(context, self._job)
        except STOPS as e:
            return self._fail(e)
        finally:
            if not running:               # any failure too: the timer and progress bar end
                self._steps.close()
                self.end_modal(context)
