# SPDX-License-Identifier: GPL-3.0-or-later
"""Build the motion-matching database from armature actions."""

import time

import bpy

from .. import preferences, properties
from ..bridge import armature, mocap, request, store
from ..core import clip_checks, reference_skeleton
from ..core.errors import MotionMatchingError, STOPS


class SourceError(MotionMatchingError):
    pass


def source_armatures(context):
    """The armatures to build from: the selection, or else the database collection.

    Raises SourceError with a message for the user.
    """
    settings = context.scene.motion_matching
    selected = list(context.selected_objects or [])
    if selected:
        wrong = [ob for ob in selected if ob.type != 'ARMATURE']
        if wrong:
            raise SourceError(f"'{wrong[0].name}' is a {wrong[0].type.lower()} object, not an armature: "
                             f"select only armatures with motion, or nothing to use the database collection")
        return sorted(selected, key=lambda ob: ob.name)
    coll = settings.source_collection or mocap.database_collection(context.scene, create=False)
    armatures = [ob for ob in (coll.all_objects if coll else []) if ob.type == 'ARMATURE']
    if not armatures:
        raise SourceError("No motion to build from: import mocap (Import Mocap...) or select armatures with actions")
    return sorted(armatures, key=lambda ob: ob.name)


def rooted_note(clips):
    """'; root motion from ...' when the clips' armature root is not their hips
    (core.clip.body_rooted), '; ... retargeted ...' for clips of another library's
    skeleton (core.reference_skeleton.retargeted), else ''."""
    note = ""
    rooted = next((c for c in clips if c.source_root), None)
    if rooted is not None:
        note += (f"; root motion from the hips bone '{rooted.skeleton.names[0]}', not the armature's root "
                 f"'{rooted.source_root}'")
    others = [k for members in reference_skeleton.other_libraries(clips) for k in members] if clips else []
    if others:
        note += (f"; {len(others)} clip(s) of another skeleton ('{clips[others[0]].name}'...) retargeted onto "
                 f"the skeleton of '{clips[0].name}'")
    return note


def without_short_clips(obs, clips):
    """(armatures, clips, short clips) with the clips shorter than
    core.clip_checks.MIN_CLIP_DURATION_S left out, when some are longer (a library as shipped
    may hold a few short takes: Bandai Namco's); all of them kept when every clip is short,
    so that the build refuses them, saying why."""
    short = [c for c in clips if c.duration_s < clip_checks.MIN_CLIP_DURATION_S]
    if not short or len(short) == len(clips):
        return obs, clips, []
    kept = [(ob, c) for ob, c in zip(obs, clips) if c.duration_s >= clip_checks.MIN_CLIP_DURATION_S]
    return [ob for ob, _ in kept], [c for _, c in kept], short


def short_text(short):
    shown = ", ".join(f"'{c.name}' ({c.duration_s:.2f} s)" for c in short[:4])
    return shown + (f" and {len(short) - 4} more" if len(short) > 4 else "")


class MOTION_MATCHING_OT_build_database(bpy.types.Operator):
    """Build the motion-matching database from the selected armatures, or from the Motion Database collection"""
    bl_idname = "motion_matching.build_database"
    bl_label = "Build Database"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and context.mode in {'OBJECT', 'POSE'}

    def execute(self, context):
        settings = context.scene.motion_matching
        overrides = dict(request.bone_map(settings))
        try:
            obs = source_armatures(context)
            clips = [armature.read_clip(ob, context.scene, role_overrides=overrides) for ob in obs]
        except STOPS as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        obs, clips, short = without_short_clips(obs, clips)
        wm = context.window_manager
        wm.progress_begin(0, 100)
        start = time.perf_counter()
        cache_dir, cache_warning = preferences.usable_cache_directory()
        try:
            db, cached, cache_error = store.load_or_build(
                clips, cache_dir, settings.database_fps, settings.use_mirror,
                properties.feature_weights(settings), overrides,
                progress=lambda f: wm.progress_update(int(100 * f)))
        except STOPS as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        finally:
            wm.progress_end()
        seconds = time.perf_counter() - start
        settings.database_key = db.key
        settings.database_status = (f"{len(obs)} clips, {db.candidate_count} frames, "
                                    f"{db.nbytes / 2**20:.1f} MiB, built {time.strftime('%H:%M')}")
        if cache_error or cache_warning:
            self.report({'WARNING'}, f"Database built, but {cache_error or cache_warning}")
        if short:
            self.report({'WARNING'}, f"Database built without {len(short)} clip(s) shorter than "
                                     f"{clip_checks.MIN_CLIP_DURATION_S:g} s, too short to match: {short_text(short)}; "
                                     f"lengthen or remove them to silence this")
        still = clip_checks.locomotion_warning(db)
        if still:
            self.report({'WARNING'}, f"Database built, but {still}")
        self.report({'INFO'}, f"Motion database {'loaded from cache' if cached else 'built'}: {len(obs)} clips, "
                              f"{db.candidate_count} candidate frames at {db.fps:g} Hz in {seconds:.2f} s"
                              f"{rooted_note(clips)}")
        return {'FINISHED'}


classes = (MOTION_MATCHING_OT_build_database,)
register, unregister = bpy.utils.register_classes_factory(classes)
