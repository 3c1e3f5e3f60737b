# SPDX-License-Identifier: GPL-3.0-or-later
"""Timer-driven modal runs for long operators (bake, training): progress, Esc to cancel.

Headless (background mode, tests, the batch command) there is no event loop, so the
operators run synchronously in execute() instead.
"""

import time

import bpy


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
