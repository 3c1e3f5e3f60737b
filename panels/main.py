# SPDX-License-Identifier: GPL-3.0-or-later
"""3D Viewport > Sidebar > Motion: the animator's workflow, top to bottom.

Database (clips, import, build) -> Pace network -> Path -> Bake -> Results.

Every draw() only reads: the data it shows comes from the small helper functions below
(`clip_rows`, `database_state`, `pace_status`, `path_summary`, `bake_problems`,
`result_rows`), which never raise and never create data, so each panel draws in every
state (no database, no path, no target, a deleted or broken path, ...). The helpers are
also what the headless tests check.
"""

import math

import bpy

from .. import properties
from ..bridge import mocap, preview, store
from ..bridge.live import status as live_status
from ..bridge.request import BakeResult
from ..core.body_map import CAPTURE_ROLE_PROPERTIES
from ..core.errors import MotionMatchingError
from ..core.path import cruise_speed_range

CLIP_ROWS_SHOWN = 10


# --- data for the panels (pure reads, never raise) ----------------------------------

def source_collection(scene):
    """The collection the database is built from: the chosen one, else "Motion Database"."""
    settings = scene.motion_matching
    return settings.source_collection or mocap.database_collection(scene, create=False)


def source_armatures(scene):
    coll = source_collection(scene)
    if coll is None:
        return []
    return sorted((ob for ob in coll.all_objects if ob.type == 'ARMATURE'), key=lambda ob: ob.name)


def clip_info(ob):
    """(first frame, last frame, frame count) of an armature's action, or None without one."""
    ad = ob.animation_data
    action = ad.action if ad else None
    if action is None:
        return None
    start, end = action.frame_range
    first, last = int(round(start)), int(round(end))
    return first, last, last - first + 1


def clip_rows(scene, limit=CLIP_ROWS_SHOWN):
    """The clips of the source collection: ([(name, text)], number not shown).

    text is e.g. "1-452 (452 fr, 120 fps)" or "no action"."""
    rows = []
    armatures = source_armatures(scene)
    for ob in armatures[:limit]:
        info = clip_info(ob)
        if info is None:
            rows.append((ob.name, "no action"))
            continue
        first, last, count = info
        fps = ob.get("motion_matching_fps")
        rate = f", {float(fps):g} fps" if isinstance(fps, (int, float)) else ""
        rows.append((ob.name, f"{first}-{last} ({count} fr{rate})"))
    return rows, max(0, len(armatures) - limit)


def built_clip_tags(scene):
    """clip name -> its gait tags in the built database ("walk, turn"), {} when none is in memory."""
    db = store.get(scene.motion_matching.database_key) if scene.motion_matching.database_key else None
    if db is None or len(db.clip_tags) != len(db.clip_names):
        return {}
    return {name: text.replace(",", ", ") for name, text in zip(db.clip_names, db.clip_tags)}


def database_state(scene):
    """(text, icon) of the motion database."""
    settings = scene.motion_matching
    if not settings.database_key:
        return "Not built: import mocap, then Build Database", 'ERROR'
    status = settings.database_status or "Built"
    if store.get(settings.database_key) is None:
        return f"{status} (cached, loads on bake)", 'FILE_CACHE'
    return status, 'CHECKMARK'


PACE_STATUS_PROP = "motion_matching_pace_status"


def pace_status(scene):
    """What drives the future facing in Pace mode: a trained network or the shipped one."""
    status = scene.get(PACE_STATUS_PROP, "")
    return status if isinstance(status, str) and status else "Shipped network"


def path_summary(scene):
    """(text, is_error) describing the scene's path as the bake will see it, or None."""
    settings = scene.motion_matching
    if settings.path is None:
        return None
    path, error = preview.cached_path(scene)
    if error:
        return error, True
    slowest, fastest = cruise_speed_range(path)
    speed = f"drawn {slowest:.1f}-{fastest:.1f} m/s" if path.timed else f"{fastest:.1f} m/s"
    return f"{path.length:.1f} m, {speed}, ~{float(path.travel_time[-1]):.0f} s", False


def bake_problems(scene):
    """What is missing before Bake Motion can succeed, as messages for the user."""
    settings = scene.motion_matching
    problems = []
    if not settings.database_key:
        problems.append("No motion database: build one in Database")
    if settings.path is None:
        problems.append("No path: Add Path, or pick a Grease Pencil or curve object")
    else:
        _, error = preview.cached_path(scene)
        if error:
            problems.append("The path cannot be followed (see Path)")
    if settings.target is None:
        problems.append("No target: pick the armature to animate")
    return problems


def bone_map_rows(ob):
    """[(role, label, bone or "")] of armature `ob`'s Bone Map, the bone the bake keys for
    each role (detected, or on a Rigify rig the control of a DEF-/ORG- bone picked), and a
    status line: how the bake will key it, or what is wrong with its map (then no bones).
    Never raises."""
    from ..bridge import retarget as bridge_retarget
    from ..core import body_map
    if ob is None or ob.type != 'ARMATURE' or not hasattr(ob.data, "motion_matching_bone_map"):
        return [], ""
    try:
        found = bridge_retarget.body_map(ob)
        skeleton = bridge_retarget.mapped_skeleton(ob)
        body_map.check_body_map(found, skeleton.names, skeleton.parents, skeleton.rest, ob.name)
        status = ("Rigify rig: keys its FK controls (a DEF-/ORG- bone picked keys its control), IK/FK "
                  "switches at FK" if body_map.is_rigify_rig(
            [b.name for b in ob.data.bones]) else f"{len(found)} roles mapped; other bones are never keyed")
    except MotionMatchingError as error:            # drawn, never raised (the bake reports it too)
        found, status = {}, str(error)
    rows = [(role, body_map.ROLE_LABELS[role], found.get(role, "")) for role in body_map.BODY_ROLES]
    return rows, status


def result_rows(scene):
    """[(label, formatted value with units)] of the last bake (BakeResult.figure_rows of the
    figures stored on the scene); [] before the first bake."""
    s = scene.motion_matching
    if not s.result_action:
        return []
    return [("Action", s.result_action)] + BakeResult.figure_rows(stored_figures(s), scene.render.fps /
                                                                   scene.render.fps_base)


def stored_figures(owner, prefix="result_"):
    """The figures of a bake as operators.bake.store_results saved them: on the scene, or
    without `prefix` on a row of Bake All's list (scene.motion_matching.results)."""
    return {key: getattr(owner, prefix + name) for name, key in properties.RESULT_FIGURES.items()}


# --- panels ---------------------------------------------------------------------------

def property_layout(layout):
    """`layout` with labels left of the fields, as in Blender's own property panels."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


class _MotionPanel:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Motion"


class MOTION_MATCHING_PT_main(_MotionPanel, bpy.types.Panel):
    bl_label = "Motion Matching"

    def draw(self, context):
        settings = context.scene.motion_matching
        self.layout.prop(settings, "show_overlay")


class _SubPanel(_MotionPanel):
    bl_parent_id = "MOTION_MATCHING_PT_main"


def draw_settings(layout, settings, rows):
    """Scene settings in a property layout. rows: each item is a tuple of property names
    (one row each), or (heading, names) drawn as one aligned column."""
    layout = property_layout(layout)
    for item in rows:
        if len(item) == 2 and isinstance(item[1], tuple):
            col = layout.column(align=True, heading=item[0])
            for prop in item[1]:
                col.prop(settings, prop)
        else:
            for prop in item:
                layout.prop(settings, prop)


DATABASE_SETTINGS = (("database_fps", "use_mirror"), ("Weights", tuple(properties.WEIGHT_PROPERTIES.values())))
MATCHING_SETTINGS = (("search_interval", "transition_margin", "inertialize_halflife"),
                     ("", ("max_correction_speed", "max_correction_turn")), ("max_duration",))


class MOTION_MATCHING_PT_database(_SubPanel, bpy.types.Panel):
    bl_label = "Database"
    bl_order = 0

    def draw(self, context):
        scene = context.scene
        settings = scene.motion_matching
        layout = self.layout
        layout.prop(settings, "source_collection", text="Source")
        rows, more = clip_rows(scene)
        box = layout.box()
        col = box.column(align=True)
        if not rows:
            col.label(text="No clips: import BVH motion capture", icon='INFO')
        tags = built_clip_tags(scene)
        for name, text in rows:
            split = col.split(factor=0.6)
            split.label(text=name, icon='ARMATURE_DATA')
            split.label(text=text)
            ob = bpy.data.objects.get(name)
            if ob is not None and hasattr(ob, "motion_matching_clip_tags"):
                split = col.split(factor=0.6)
                split.prop(ob, "motion_matching_clip_tags", text="Tags")
                split.label(text=tags.get(name, ""))
        if more:
            col.label(text=f"... and {more} more")
        row = layout.row(align=True)
        row.operator("motion_matching.import_mocap", text="Import Mocap...", icon='IMPORT')
        row.operator("motion_matching.build_database", icon='FILE_REFRESH')
        text, icon = database_state(scene)
        layout.label(text=text, icon=icon)


class MOTION_MATCHING_PT_database_settings(_MotionPanel, bpy.types.Panel):
    bl_label = "Settings"
    bl_parent_id = "MOTION_MATCHING_PT_database"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        draw_settings(self.layout, context.scene.motion_matching, DATABASE_SETTINGS)


class MOTION_MATCHING_PT_database_bones(_MotionPanel, bpy.types.Panel):
    bl_label = "Bone Roles"
    bl_parent_id = "MOTION_MATCHING_PT_database"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        scene = context.scene
        settings = scene.motion_matching
        layout = property_layout(self.layout)
        layout.label(text="Empty fields are detected by bone name")
        armatures = source_armatures(scene)
        reference = armatures[0] if armatures else settings.target
        for prop in CAPTURE_ROLE_PROPERTIES.values():
            if reference is not None and reference.type == 'ARMATURE':
                layout.prop_search(settings, prop, reference.data, "bones")
            else:
                layout.prop(settings, prop)


class MOTION_MATCHING_PT_pace(_SubPanel, bpy.types.Panel):
    bl_label = "Pace Network"
    bl_order = 1
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        scene = context.scene
        layout = self.layout
        layout.operator("motion_matching.train_pace_network", text="Train Pace Network", icon='PLAY')
        layout.label(text=pace_status(scene), icon='INFO')
        if scene.motion_matching.direction_mode != 'PACE':
            layout.label(text="Unused: Facing is set to Path Tangent")


class MOTION_MATCHING_PT_path(_SubPanel, bpy.types.Panel):
    bl_label = "Path"
    bl_order = 2

    def draw(self, context):
        scene = context.scene
        settings = scene.motion_matching
        layout = self.layout
        layout.operator("motion_matching.add_path", icon='GREASEPENCIL')
        layout.prop(settings, "path")
        summary = path_summary(scene)
        if summary is not None:
            text, is_error = summary
            row = layout.row()
            row.alert = is_error
            row.label(text=text, icon='ERROR' if is_error else 'CURVE_PATH')
        property_layout(layout)
        layout.prop(settings, "speed_mode")
        row = layout.row()
        row.active = settings.speed_mode == 'CONSTANT'
        row.prop(settings, "speed")
        row = layout.row()
        row.active = settings.speed_mode == 'DRAWN'
        row.prop(settings, "drawn_speed_scale")


def mark_label(mark):
    """One line for a mark in the list: distance, then what it asks for."""
    parts = [f"{mark.distance:.2f} m"]
    if mark.frame:
        parts.append(f"frame {mark.frame}")
    if mark.hold > 0.0:
        parts.append(f"hold {mark.hold:.1f} s")
    if mark.gait and mark.gait != 'AUTO':
        parts.append(mark.gait.lower())
    if mark.facing_mode == 'TARGET':
        parts.append(f"face {mark.facing_target.name if mark.facing_target else '?'}")
    elif mark.facing_mode == 'DIRECTION':
        parts.append(f"face {math.degrees(mark.facing_angle):.0f}\u00b0")
    return ", ".join(parts)


class MOTION_MATCHING_UL_marks(bpy.types.UIList):
    """The path's marks, in order along the path."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        layout.label(text=f"{index + 1}: {mark_label(item)}", icon='MARKER_HLT')


class MOTION_MATCHING_PT_path_marks(_MotionPanel, bpy.types.Panel):
    """Marks along the path: when to arrive, where to hold, gait and facing from there on."""
    bl_label = "Marks"
    bl_parent_id = "MOTION_MATCHING_PT_path"

    def draw(self, context):
        ob = context.scene.motion_matching.path
        layout = self.layout
        if ob is None or not hasattr(ob, "motion_matching_marks"):
            layout.label(text="Pick or draw a path to mark it")
            return
        row = layout.row()
        if bpy.app.background:            # a UIList needs a window region (it crashes a headless popover)
            listed = row.column(align=True)
            for i, mark in enumerate(ob.motion_matching_marks):
                listed.label(text=f"{i + 1}: {mark_label(mark)}", icon='MARKER_HLT')
        else:
            row.template_list("MOTION_MATCHING_UL_marks", "", ob, "motion_matching_marks", ob,
                              "motion_matching_marks_index", rows=3)
        col = row.column(align=True)
        col.operator("motion_matching.add_mark", icon='ADD', text="")
        col.operator("motion_matching.remove_mark", icon='REMOVE', text="")
        col.separator()
        col.operator("motion_matching.move_mark", icon='TRIA_UP', text="").step = 0.5
        col.operator("motion_matching.move_mark", icon='TRIA_DOWN', text="").step = -0.5
        marks = ob.motion_matching_marks
        if not marks or not 0 <= ob.motion_matching_marks_index < len(marks):
            return
        mark = marks[ob.motion_matching_marks_index]
        col = property_layout(layout).column()
        for prop in ("distance", "frame", "hold", "gait", "facing_mode"):
            col.prop(mark, prop)
        if mark.facing_mode == 'TARGET':
            col.prop(mark, "facing_target")
        elif mark.facing_mode == 'DIRECTION':
            col.prop(mark, "facing_angle")


class MOTION_MATCHING_PT_bake(_SubPanel, bpy.types.Panel):
    bl_label = "Bake"
    bl_order = 3

    def draw(self, context):
        scene = context.scene
        settings = scene.motion_matching
        layout = property_layout(self.layout)
        layout.prop(settings, "target")
        layout.prop(settings, "ground_object")
        layout.prop(settings, "ground_collection")
        layout.prop(settings, "frame_start")
        layout.prop(settings, "direction_mode")
        layout.prop(settings, "trajectory_mode")
        row = layout.row()
        row.active = settings.trajectory_mode == 'BLEND'
        row.prop(settings, "blend_range")
        layout.prop(settings, "use_foot_locking")
        problems = bake_problems(scene)
        if problems:
            col = layout.column(align=True)
            col.alert = True
            for text in problems:
                col.label(text=text, icon='ERROR')
        row = layout.row()
        row.scale_y = 1.5
        row.operator("motion_matching.bake", icon='RENDER_ANIMATION')
        layout.prop(settings, "live")
        text, _ = live_status()
        if settings.live and text:
            layout.label(text=text, icon='INFO')


class MOTION_MATCHING_PT_bake_advanced(_MotionPanel, bpy.types.Panel):
    bl_label = "Matching"
    bl_parent_id = "MOTION_MATCHING_PT_bake"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        draw_settings(self.layout, context.scene.motion_matching, MATCHING_SETTINGS)


class MOTION_MATCHING_PT_bake_bones(_MotionPanel, bpy.types.Panel):
    """The target's bone per role (stored on its armature): empty fields are detected by
    name (the detected bone is shown beside the field)."""
    bl_label = "Bone Map"
    bl_parent_id = "MOTION_MATCHING_PT_bake"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        target = context.scene.motion_matching.target
        layout = self.layout
        rows, status = bone_map_rows(target)
        if not rows:
            layout.label(text="Pick a target armature to map its bones")
            return
        bone_map = target.data.motion_matching_bone_map
        col = layout.column(align=True)
        col.label(text=status, icon='INFO' if any(detected for _, _, detected in rows) else 'ERROR')
        for role, label, detected in rows:
            split = col.split(factor=0.6, align=True)
            split.prop_search(bone_map, role, target.data, "bones", text=label)
            chosen = getattr(bone_map, role)
            split.label(text=detected if not chosen else f"keys {detected}" if detected and detected != chosen else "")
        row = layout.row(align=True)
        row.prop(bone_map, "use_reference_frame")
        sub = row.row()
        sub.active = bone_map.use_reference_frame
        sub.prop(bone_map, "reference_frame")


def draw_figure_rows(layout, rows):
    """The Results figures [(label, value text)] as two columns."""
    col = layout.column(align=True)
    for label, value in rows:
        split = col.split(factor=0.4)
        split.label(text=label)
        split.label(text=value)


class MOTION_MATCHING_PT_results(_SubPanel, bpy.types.Panel):
    bl_label = "Results"
    bl_order = 4

    def draw(self, context):
        rows = result_rows(context.scene)
        layout = self.layout
        if not rows:
            layout.label(text="No bake yet")
            return
        draw_figure_rows(layout, rows)


classes = (
    MOTION_MATCHING_PT_main,
    MOTION_MATCHING_PT_database,
    MOTION_MATCHING_PT_database_settings,
    MOTION_MATCHING_PT_database_bones,
    MOTION_MATCHING_PT_pace,
    MOTION_MATCHING_PT_path,
    MOTION_MATCHING_PT_path_marks,
    MOTION_MATCHING_PT_bake,
    MOTION_MATCHING_PT_bake_advanced,
    MOTION_MATCHING_PT_bake_bones,
    MOTION_MATCHING_PT_results,
)
_register_panels, _unregister_panels = bpy.utils.register_classes_factory(classes)


def register():
    bpy.utils.register_class(MOTION_MATCHING_UL_marks)      # the lists the panels draw, first
    _register_panels()


def unregister():
    _unregister_panels()
    bpy.utils.unregister_class(MOTION_MATCHING_UL_marks)
