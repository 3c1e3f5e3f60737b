# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake All: every path of the scene whose performer has a target, each onto its own rig.

    job = BakeAllJob(scene, cache_dir)   # checks every performer, one BakeJob each
    for fraction in job.run(): ...       # the bakes one after the other, with progress
    job.results                          # [(path object, rig, BakeResult)] in path-name order

A performer (path_object.motion_matching_performer) is the character that walks its path:
its rig, its seed, its speed and facing over the scene's (bridge.request.for_performer).
Every performer is checked and every BakeJob prepared before the first key is written, so
a bad input anywhere leaves the scene as it was; a bake that fails or is cancelled (Esc,
the generator closed) puts every rig baked before it back as it was.
"""

import bpy

from ..core.errors import MotionMatchingError
from .bake import BakeJob
from .request import for_performer

PATH_TYPES = {'GREASEPENCIL', 'CURVE'}


class PerformerError(MotionMatchingError):
    pass


def path_objects(scene):
    """The scene's Grease Pencil and curve objects, by name."""
    return sorted((ob for ob in scene.objects if ob.type in PATH_TYPES), key=lambda ob: ob.name)


def performers(scene):
    """(paths to bake, names of paths skipped): the scene's paths whose performer has a
    target, and those whose performer has none. PerformerError when a performer's rig was
    deleted (removed, or deleted from the scene while the performer still holds it), when
    two performers hold one rig (a linked duplicate, Alt+D, shares its armature and walks
    on its own), or when no path has a performer."""
    baking, skipped, rigs = [], [], {}
    for ob in path_objects(scene):
        performer = ob.motion_matching_performer
        rig = performer.target
        if rig is None and performer.target_name:
            raise PerformerError(f"The performer of path '{ob.name}' lost its rig '{performer.target_name}': it was "
                                 f"deleted. Pick another Target in the path's Performer, or clear it to skip the path")
        if rig is None:
            skipped.append(ob.name)
            continue
        if scene not in rig.users_scene:           # (by identity: a linked rig and its override share a name)
            raise PerformerError(f"The performer of path '{ob.name}' holds rig '{rig.name}', which was deleted from "
                                 f"the scene. Pick another Target in the path's Performer, or clear it")
        key = rig.as_pointer()
        if key in rigs:
            raise PerformerError(f"Paths '{rigs[key].name}' and '{ob.name}' both have rig '{rig.name}' as their "
                                 f"performer's target: one rig walks one path. Give one of them another rig (a "
                                 f"linked duplicate, Alt+D, shares the rig's armature and gets its own action)")
        rigs[key] = ob
        baking.append(ob)
    if not baking:
        raise PerformerError("No path in the scene has a performer: pick a Target in Path > Performer on each path "
                             "Bake All should bake (Bake Motion bakes the scene's Target along its Path)")
    return baking, skipped


def _animation(ob):
    """What a bake changes on `ob`: (had animation data, action, slot, the action's fake user)."""
    ad = ob.animation_data
    if ad is None:
        return False, None, None, False
    return True, ad.action, ad.action_slot, ad.action.use_fake_user if ad.action is not None else False


def _put_back(ob, baked_action, saved):
    """Undo one finished bake of `ob`: its new action removed, its animation as `saved`."""
    had, action, slot, fake_user = saved
    if baked_action is not None and baked_action.name in bpy.data.actions:
        bpy.data.actions.remove(baked_action)
    if not had:
        ob.animation_data_clear()
        return
    ad = ob.animation_data_create()
    ad.action = action
    if action is not None:
        if slot is not None:
            ad.action_slot = slot
        action.use_fake_user = fake_user


class BakeAllJob:
    """The bakes of every performer of `scene` (performers), run one after the other."""

    def __init__(self, scene, cache_dir=None, **changes):
        self.paths, self.skipped = performers(scene)
        self.jobs = []
        for ob in self.paths:
            try:
                self.jobs.append(BakeJob(for_performer(scene, ob, cache_dir, **changes)))
            except MotionMatchingError as error:
                raise PerformerError(f"Path '{ob.name}' ({ob.motion_matching_performer.target.name}): {error}") from error
        self.warnings = []
        self.results = []
        self.done = False

    def run(self):
        """Every bake (BakeJob.run) in turn, as a generator of the fraction of all done (0 to
        1); self.results then holds (path object, rig, BakeResult) of each. Failed or closed
        before its end, every rig is put back as it was."""
        saved = [_animation(job.request.target) for job in self.jobs]
        finished = False
        try:
            for i, (ob, job) in enumerate(zip(self.paths, self.jobs)):
                steps = job.run()
                try:
                    for fraction in steps:
                        yield (i + fraction) / len(self.jobs)
                except MotionMatchingError as error:
                    raise PerformerError(f"Path '{ob.name}' ({job.request.target.name}): {error}") from error
                finally:
                    steps.close()           # closed early: the bake removes its half-written action
                self.results.append((ob, job.request.target, job.result))
                self.warnings += [f"'{ob.name}': {warning}" for warning in job.result.warnings]
            finished = self.done = True
        finally:
            if not finished:
                for (_, rig, result), state in reversed(list(zip(self.results, saved))):
                    _put_back(rig, result.action, state)
                self.results = []

    def finish(self):
        """Run what is left of the bakes (run) to the end; [(path object, rig, BakeResult)]."""
        if not self.done:
            for _ in self.run():
                pass
        return self.results
