# SPDX-License-Identifier: GPL-3.0-or-later
"""Reading a scene at other frames and putting it back: `frame_set`."""

from contextlib import contextmanager


@contextmanager
def frame_set(scene, frame=None):
    """Within the block the scene stands at `frame` (scene.frame_set: the depsgraph
    evaluated there; None: where it is, for a block that sets its own frames); after it,
    even after an error, at the frame and subframe it stood at before."""
    saved, subframe = scene.frame_current, scene.frame_subframe
    try:
        if frame is not None:
            scene.frame_set(int(frame))
        yield scene
    finally:
        scene.frame_set(saved, subframe=subframe)
