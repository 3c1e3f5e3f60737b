# SPDX-License-Identifier: GPL-3.0-or-later
"""Scene settings: ``scene.motion_matching`` (public interface, keep the names)."""

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

from .core import defaults as D
from .core.body_map import BODY_ROLES, ROLE_LABELS


def _is_armature(_self, ob):
    return ob.type == 'ARMATURE'


def _bake_input_changed(self, context):
    """A value a bake reads changed (a setting, a mark, the target's Bone Map): with Live on,
    its data block is tagged, so that the depsgraph handler (operators/live.py) compares
    the live signature on the next update, in the UI (its next redraw) as from Python
    (view_layer.update()). A property an add-on defines tags nothing by itself."""
    owner = self.id_data
    scene = owner if isinstance(owner, bpy.types.Scene) else getattr(context, "scene", None)
    settings = getattr(scene, "motion_matching", None)
    if settings is not None and settings.live:
        owner.update_tag()


def _live_toggled(settings, context):
    """Live turned on: the next update bakes (_bake_input_changed); in the UI the live
    session (operators/live.py) lets Esc turn it off."""
    _bake_input_changed(settings, context)
    if settings.live and not bpy.app.background and getattr(context, "window", None) is not None:
        try:
            bpy.ops.motion_matching.live_session('INVOKE_DEFAULT')
        except (RuntimeError, AttributeError):     # no window to hold it: Live runs, turned off by hand
            pass


def _is_mesh(_self, ob):
    return ob.type == 'MESH'


def _is_path_object(_self, ob):
    return ob.type in {'GREASEPENCIL', 'CURVE'}


# A bake's figures as the Results show them: property name -> BakeResult.figures key. The
# scene's last bake keeps them as 'result_' + name (scene.motion_matching.result_frames, ...);
# each row of the per-character list (scene.motion_matching.results) as name.
RESULT_FIGURES = {"frames": "keyed_frames", "path_error_mean": "path_error_mean_m",
                  "path_error_max": "path_error_max_m", "foot_sliding": "foot_sliding_m_s",
                  "transitions_per_second": "transitions_per_s", "end_distance": "end_distance_m",
                  "facing_fell_back": "facing_fell_back", "arrived": "arrived", "end_reason": "end_reason"}


def result_properties():
    """{name: property} of one bake's results: its action and RESULT_FIGURES (new
    definitions on each call: one set per class that holds them)."""
    return dict(
        action=StringProperty(name="Baked Action", default=""),
        frames=IntProperty(name="Frames", default=0),
        path_error_mean=FloatProperty(name="Mean Path Error", default=0.0, unit='LENGTH'),
        path_error_max=FloatProperty(name="Max Path Error", default=0.0, unit='LENGTH'),
        foot_sliding=FloatProperty(name="Foot Sliding", default=0.0, unit='VELOCITY'),
        transitions_per_second=FloatProperty(name="Transitions per Second", default=0.0),
        end_distance=FloatProperty(name="End Distance", default=0.0, unit='LENGTH'),
        facing_fell_back=StringProperty(name="Facing Fell Back", default="",
                                        description="Marks whose facing target the clips could not keep"),
        arrived=BoolProperty(name="Arrived", default=False, description="The bake reached the end of the path"),
        end_reason=StringProperty(name="End Reason", default="",
                                  description="How the bake ended (core.matching.Simulation.end_reason)"))


def _result_annotations():
    fields = result_properties()
    fields["path"] = StringProperty(name="Path", default="", description="The path object this character walked")
    fields["target"] = StringProperty(name="Target", default="", description="The rig baked")
    fields["seed"] = IntProperty(name="Seed", default=0, description="The performer's seed when it was baked")
    return fields


# One character's results in Bake All's list (scene.motion_matching.results): the figures
# of the scene's single Results, with the path, rig and seed they belong to.
MOTION_MATCHING_Result = type("MOTION_MATCHING_Result", (bpy.types.PropertyGroup,),
                              {"__annotations__": _result_annotations()})


def _performer_target_changed(self, context):
    """Remember the rig's name: a rig deleted later is named in Bake All's message."""
    self.target_name = self.target.name if self.target is not None else ""
    _bake_input_changed(self, context)


PERFORMER_SCENE = ('SCENE', "Scene", "The scene's setting")


class MOTION_MATCHING_Performer(bpy.types.PropertyGroup):
    """The character that walks a path, stored on the path object:
    ``path_object.motion_matching_performer`` (public interface, keep the names). Bake All
    bakes every path whose performer has a target. Speed and Facing 'SCENE' (the default)
    take the scene's (Path > Speed, Speed, Drawn Speed Scale; Bake > Facing); a performer
    with its own Speed mode takes its own Speed and Drawn Speed Scale with it."""
    target: PointerProperty(name="Target", type=bpy.types.Object, poll=_is_armature,
                            description="Armature that walks this path in Bake All (empty: Bake All skips "
                            "the path)", update=_performer_target_changed)
    target_name: StringProperty(name="Target Name", default="", options={'HIDDEN'},
                                description="The target's name when it was picked (to name a deleted rig)")
    seed: IntProperty(name="Seed", default=0, min=0,
                      description="This character's variation seed: 0 bakes as the scene's single bake; any "
                      "other value makes it prefer its own clips and phases and walk up to 5% faster or slower, "
                      "so that a crowd does not march (saved with the path, listed in the Results)",
                      update=_bake_input_changed)
    speed_mode: EnumProperty(
        name="Speed", default='SCENE',
        items=(PERFORMER_SCENE,
               ('DRAWN', "Drawn", "Speed from how fast the stroke was drawn, times this performer's Drawn "
                "Speed Scale; a stroke without timing goes at its Speed"),
               ('CONSTANT', "Constant", "This performer's Speed along the whole path")),
        update=_bake_input_changed)
    speed: FloatProperty(name="Speed", default=D.SPEED_M_S, min=0.1, max=8.0, unit='VELOCITY',
                         description="Constant speed along the path (m/s)", update=_bake_input_changed)
    drawn_speed_scale: FloatProperty(
        name="Drawn Speed Scale", default=D.DRAWN_SPEED_SCALE, min=0.05, max=20.0,
        description="Multiplier from drawing speed to character speed", update=_bake_input_changed)
    facing: EnumProperty(
        name="Facing", default='SCENE',
        items=(PERFORMER_SCENE,
               ('PACE', "Pace Network", "Future facing predicted by the pace network"),
               ('TANGENT', "Path Tangent", "Future facing along the path tangent")), update=_bake_input_changed)


class MOTION_MATCHING_SceneSettings(bpy.types.PropertyGroup):
    # --- database -------------------------------------------------------
    source_collection: PointerProperty(
        name="Source Collection", type=bpy.types.Collection,
        description="Collection whose armatures form the motion database "
        "(used when no armature is selected)")
    database_fps: IntProperty(
        name="Database Rate", default=D.DATABASE_FPS, min=10, max=120,
        description="Frame rate every clip is resampled to (frames per second)")
    use_mirror: BoolProperty(
        name="Mirror Clips", default=D.USE_MIRROR,
        description="Add a left/right mirrored copy of every clip")
    weight_foot_position: FloatProperty(name="Foot Position", default=D.FEATURE_WEIGHTS["foot_position"], min=0.0, soft_max=5.0)
    weight_foot_velocity: FloatProperty(name="Foot Velocity", default=D.FEATURE_WEIGHTS["foot_velocity"], min=0.0, soft_max=5.0)
    weight_hip_velocity: FloatProperty(name="Hip Velocity", default=D.FEATURE_WEIGHTS["hip_velocity"], min=0.0, soft_max=5.0)
    weight_trajectory_position: FloatProperty(name="Trajectory Position", default=D.FEATURE_WEIGHTS["trajectory_position"], min=0.0, soft_max=5.0)
    weight_trajectory_direction: FloatProperty(name="Trajectory Direction", default=D.FEATURE_WEIGHTS["trajectory_direction"], min=0.0, soft_max=5.0)
    # Bone Roles: one field per core.body_map.CAPTURE_ROLES role, named as
    # core.body_map.CAPTURE_ROLE_PROPERTIES says (the names .blend files hold).
    bone_hips: StringProperty(name="Hips", default="", description="Hips bone (empty: detect by name)",
                              update=_bake_input_changed)
    bone_left_upleg: StringProperty(name="Left Upper Leg", default="", description="Empty: detect by name",
                                    update=_bake_input_changed)
    bone_right_upleg: StringProperty(name="Right Upper Leg", default="", description="Empty: detect by name",
                                     update=_bake_input_changed)
    bone_left_foot: StringProperty(name="Left Foot", default="", description="Empty: detect by name",
                                   update=_bake_input_changed)
    bone_right_foot: StringProperty(name="Right Foot", default="", description="Empty: detect by name",
                                    update=_bake_input_changed)
    bone_left_toe: StringProperty(name="Left Toe", default="", description="Empty: detect by name",
                                  update=_bake_input_changed)
    bone_right_toe: StringProperty(name="Right Toe", default="", description="Empty: detect by name",
                                   update=_bake_input_changed)
    database_key: StringProperty(name="Database Key", default="",
                                 description="Cache key of the last built database", update=_bake_input_changed)
    database_status: StringProperty(name="Database Status", default="")

    # --- path -------------------------------------------------------------
    path: PointerProperty(
        name="Path", type=bpy.types.Object, poll=_is_path_object,
        description="Grease Pencil or curve object the character follows", update=_bake_input_changed)
    speed_mode: EnumProperty(
        name="Speed", default=D.SPEED_MODE,
        items=(('DRAWN', "Drawn", "Speed from how fast the stroke was drawn; a stroke without timing "
                "(or a curve) goes at Speed, slowing before sharp corners when Facing is Pace Network"),
               ('CONSTANT', "Constant", "The same speed along the whole path")), update=_bake_input_changed)
    speed: FloatProperty(name="Speed", default=D.SPEED_M_S, min=0.1, max=8.0, unit='VELOCITY',
                         description="Constant speed along the path (m/s)", update=_bake_input_changed)
    drawn_speed_scale: FloatProperty(
        name="Drawn Speed Scale", default=D.DRAWN_SPEED_SCALE, min=0.05, max=20.0,
        description="Multiplier from drawing speed to character speed", update=_bake_input_changed)

    # --- bake -------------------------------------------------------------
    target: PointerProperty(name="Target", type=bpy.types.Object, poll=_is_armature,
                            description="Armature that receives the baked action", update=_bake_input_changed)
    frame_start: IntProperty(name="Frame Start", default=D.FRAME_START,
                             description="First frame of the baked action", update=_bake_input_changed)
    direction_mode: EnumProperty(
        name="Facing", default=D.FACING,
        items=(('PACE', "Pace Network", "Future facing predicted by the pace network, turning no faster "
                 "than the motion capture turns; untimed strokes also take its speed before corners"),
               ('TANGENT', "Path Tangent", "Future facing along the path tangent")), update=_bake_input_changed)
    trajectory_mode: EnumProperty(
        name="Re-join", default=D.REJOIN,
        items=(('BLEND', "Blend", "Cosine blend from the character back onto the path"),
               ('DIRECT', "Direct", "Head straight for the nearest path point")), update=_bake_input_changed)
    blend_range: FloatProperty(name="Re-join Range", default=D.BLEND_RANGE_S, min=0.1, max=5.0, unit='TIME_ABSOLUTE',
                               description="Time over which the future re-joins the path (seconds)",
                               update=_bake_input_changed)
    search_interval: FloatProperty(name="Search Interval", default=D.SEARCH_INTERVAL_S, min=1 / 60, max=1.0,
                                   unit='TIME_ABSOLUTE', description="Time between searches (seconds)",
                                   update=_bake_input_changed)
    transition_margin: FloatProperty(
        name="Transition Margin", default=D.TRANSITION_MARGIN, min=0.0, max=0.9,
        description="A jump happens only when the best candidate's cost beats "
        "continuing by this much (relative)", update=_bake_input_changed)
    inertialize_halflife: FloatProperty(name="Transition Half-life", default=D.HALFLIFE_S, min=0.01, max=1.0,
                                        unit='TIME_ABSOLUTE', description="Seconds", update=_bake_input_changed)
    max_correction_speed: FloatProperty(name="Max Position Correction", default=D.MAX_CORRECTION_SPEED_M_S, min=0.0, max=5.0,
                                        unit='VELOCITY', description="Root pull toward the path (m/s)",
                                        update=_bake_input_changed)
    max_correction_turn: FloatProperty(name="Max Turn Correction", default=D.MAX_CORRECTION_TURN_DEG_S, min=0.0, max=360.0,
                                       description="Root turn toward the desired facing (degrees/s)",
                                       update=_bake_input_changed)
    # The ground is a mesh object, a collection of meshes, or both (one pointer cannot hold
    # an Object or a Collection): bridge.ground reads them.
    ground_object: PointerProperty(name="Ground", type=bpy.types.Object, poll=_is_mesh,
                                   description="Mesh the character walks on (empty: the flat floor)",
                                   update=_bake_input_changed)
    ground_collection: PointerProperty(name="Ground Collection", type=bpy.types.Collection,
                                       description="Collection whose meshes the character walks on, with Ground "
                                       "(empty: Ground alone)", update=_bake_input_changed)
    use_foot_locking: BoolProperty(name="Foot Locking", default=D.USE_FOOT_LOCKING,
                                   description="Pin planted feet with two-bone IK", update=_bake_input_changed)
    max_duration: FloatProperty(name="Max Length", default=D.MAX_DURATION_S, min=0.0, max=36000.0,
                                unit='TIME_ABSOLUTE',
                                description="Cap on the baked length (seconds). 0: automatic, from the path: "
                                "its duration at its speeds or at the slowest walk of the database, "
                                "whichever is longer, plus a margin", update=_bake_input_changed)
    show_overlay: BoolProperty(name="Show Overlay", default=False,
                               description="Draw the resampled path and baked hips trajectory")
    live: BoolProperty(name="Live", default=False,
                       description="Bake again whenever the stroke, the marks or the settings change, replacing "
                       "only the previous live result (turn off, or press Esc, to stop)", update=_live_toggled)

    # --- results of the last bake: 'result_' + each name of result_properties(), added below

    # --- Bake All's results, one row per character (operators/bake_all.py)
    results: CollectionProperty(type=MOTION_MATCHING_Result, name="Results per Character")
    results_index: IntProperty(name="Active Result", default=0, min=0)


MOTION_MATCHING_SceneSettings.__annotations__.update(
    {"result_" + name: prop for name, prop in result_properties().items()})


WEIGHT_PROPERTIES = {group: "weight_" + group for group in
                     ("foot_position", "foot_velocity", "hip_velocity", "trajectory_position", "trajectory_direction")}


def feature_weights(settings):
    return {group: getattr(settings, prop) for group, prop in WEIGHT_PROPERTIES.items()}


def _bone_map_annotations():
    fields = {role: StringProperty(name=ROLE_LABELS[role], default="", update=_bake_input_changed,
                                   description="Bone of the target for this role (empty: detect by name)")
              for role in BODY_ROLES}
    fields["use_reference_frame"] = BoolProperty(
        name="Reference Frame", default=False, update=_bake_input_changed,
        description="Align the rigs at a frame of the target instead of its rest pose (for a rig whose rest "
        "pose is neither a T- nor an A-pose: pose it like the capture's rest at that frame)")
    fields["reference_frame"] = IntProperty(name="Frame", default=0, update=_bake_input_changed,
                                            description="The target's frame used as its reference pose")
    return fields


# The target's bone map, stored on its armature data (armature.motion_matching_bone_map),
# so it travels with the rig in the .blend.
MOTION_MATCHING_BoneMap = type("MOTION_MATCHING_BoneMap", (bpy.types.PropertyGroup,),
                               {"__annotations__": _bone_map_annotations()})

class MOTION_MATCHING_Mark(bpy.types.PropertyGroup):
    """A mark along the path (core.marks.Mark), stored on the path object:
    ``path_object.motion_matching_marks`` (public interface, keep the names)."""
    distance: FloatProperty(name="Distance", default=0.0, min=0.0, unit='LENGTH',
                            description="Where the mark sits: metres along the path from its start",
                            update=_bake_input_changed)
    frame: IntProperty(name="Frame", default=0, min=0,
                       description="Arrive here at this frame (0: no timing)", update=_bake_input_changed)
    hold: FloatProperty(name="Hold", default=0.0, min=0.0, unit='TIME_ABSOLUTE',
                        description="Stand still here for this many seconds (0: no hold)", update=_bake_input_changed)
    gait: StringProperty(name="Gait", default='AUTO',
                         description="Gait from here on: AUTO, WALK, RUN, BACKWARD, SIDESTEP or a clip tag",
                         update=_bake_input_changed)
    facing_mode: EnumProperty(
        name="Facing", default='PATH',
        items=(('PATH', "Path", "Face along the path"),
               ('TARGET', "Target", "Keep facing the Facing Target object"),
               ('DIRECTION', "Direction", "Face a fixed world direction (Facing Angle) for a hold or the end")),
               update=_bake_input_changed)
    facing_target: PointerProperty(name="Facing Target", type=bpy.types.Object,
                                   description="The object the character keeps facing", update=_bake_input_changed)
    facing_angle: FloatProperty(name="Facing Angle", default=0.0, subtype='ANGLE',
                                description="World facing direction, 0 = +X, counter-clockwise",
                                update=_bake_input_changed)


classes = (MOTION_MATCHING_Result, MOTION_MATCHING_SceneSettings, MOTION_MATCHING_BoneMap, MOTION_MATCHING_Mark,
           MOTION_MATCHING_Performer)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.motion_matching = PointerProperty(type=MOTION_MATCHING_SceneSettings)
    bpy.types.Armature.motion_matching_bone_map = PointerProperty(type=MOTION_MATCHING_BoneMap)
    bpy.types.Object.motion_matching_marks = CollectionProperty(type=MOTION_MATCHING_Mark)
    bpy.types.Object.motion_matching_performer = PointerProperty(type=MOTION_MATCHING_Performer)
    # Removing or moving a mark sets the active one (operators/marks.py): the collection's
    # change itself reports nothing, so this tags for Live too (the signature decides).
    bpy.types.Object.motion_matching_marks_index = IntProperty(name="Active Mark", default=0, min=0,
                                                               update=_bake_input_changed)
    bpy.types.Object.motion_matching_clip_tags = StringProperty(
        name="Tags", default="",
        description="Gait tags of this clip, comma-separated (walk, run, backward, sidestep, turn, stand or "
        "your own); empty: from its name and measured speed. Part of the database: build it again")


def unregister():
    del bpy.types.Object.motion_matching_clip_tags
    del bpy.types.Object.motion_matching_marks_index
    del bpy.types.Object.motion_matching_performer
    del bpy.types.Object.motion_matching_marks
    del bpy.types.Armature.motion_matching_bone_map
    del bpy.types.Scene.motion_matching
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
