# SPDX-License-Identifier: GPL-3.0-or-later
"""Many characters, one path each: the active path's Performer (under Path) with Bake All,
and Bake All's Results per character (under Results).

As in panels/main.py every draw() only reads, through helpers that never raise
(`active_path`, `performer_rows`, `character_rows`), which the headless tests check.
"""

import bpy

from ..bridge.request import BakeResult
from .main import _MotionPanel, draw_figure_rows, property_layout, stored_figures

PATH_TYPES = {'GREASEPENCIL', 'CURVE'}


def active_path(context):
    """The active object when it is a Grease Pencil or curve object (a path), else None."""
    ob = getattr(context, "active_object", None)
    return ob if ob is not None and ob.type in PATH_TYPES else None


def performer_rows(scene):
    """[(path name, rig name or "")] of the scene's paths, by name: who walks which."""
    return [(ob.name, ob.motion_matching_performer.target.name if ob.motion_matching_performer.target else "")
            for ob in sorted(scene.objects, key=lambda o: o.name) if ob.type in PATH_TYPES]


def character_label(row):
    """One line of Bake All's list: path, rig, mean path error, and whether it arrived."""
    arrived = "" if row.arrived else ", did not arrive"
    return f"{row.path}: {row.target}, error {row.path_error_mean:.2f} m{arrived}"


def character_rows(scene, index=None):
    """[(label, text)] of one row of Bake All's list (the active one without `index`): its
    path, rig, seed, action and the figures the scene's Results show (BakeResult.figure_rows);
    [] when there is no such row."""
    results = scene.motion_matching.results
    index = scene.motion_matching.results_index if index is None else index
    if not 0 <= index < len(results):
        return []
    row = results[index]
    fps = scene.render.fps / scene.render.fps_base
    return [("Path", row.path), ("Target", row.target), ("Seed", str(row.seed)), ("Action", row.action)] + \
        BakeResult.figure_rows(stored_figures(row, prefix=""), fps)


class MOTION_MATCHING_UL_characters(bpy.types.UIList):
    """Bake All's characters, by path name."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        layout.label(text=character_label(item), icon='ARMATURE_DATA' if item.arrived else 'ERROR')


class MOTION_MATCHING_PT_path_performer(_MotionPanel, bpy.types.Panel):
    """The character that walks the active path in Bake All, and its own settings."""
    bl_label = "Performer"
    bl_parent_id = "MOTION_MATCHING_PT_path"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        ob = active_path(context)
        if ob is None:
            layout.label(text="Select a path object to give it a performer")
        else:
            performer = ob.motion_matching_performer
            col = property_layout(layout).column()
            col.label(text=f"Walks '{ob.name}'", icon='CURVE_PATH')
            col.prop(performer, "target")
            col.prop(performer, "seed")
            col.prop(performer, "speed_mode")
            row = col.row()
            row.active = performer.speed_mode == 'CONSTANT'
            row.prop(performer, "speed")
            row = col.row()
            row.active = performer.speed_mode == 'DRAWN'
            row.prop(performer, "drawn_speed_scale")
            col.prop(performer, "facing")
        count = sum(1 for _, rig in performer_rows(context.scene) if rig)
        row = layout.row()
        row.scale_y = 1.5
        row.operator("motion_matching.bake_all", text=f"Bake All ({count})", icon='RENDER_ANIMATION')


class MOTION_MATCHING_PT_results_characters(_MotionPanel, bpy.types.Panel):
    """Bake All's results, one row per character, and the active row's figures."""
    bl_label = "Characters"
    bl_parent_id = "MOTION_MATCHING_PT_results"

    def draw(self, context):
        scene = context.scene
        settings = scene.motion_matching
        layout = self.layout
        if not len(settings.results):
            layout.label(text="No Bake All yet")
            return
        if bpy.app.background:            # a UIList needs a window region (it crashes a headless popover)
            col = layout.column(align=True)
            for row in settings.results:
                col.label(text=character_label(row), icon='ARMATURE_DATA' if row.arrived else 'ERROR')
        else:
            layout.template_list("MOTION_MATCHING_UL_characters", "", settings, "results", settings,
                                 "results_index", rows=3)
        draw_figure_rows(layout, character_rows(scene))


classes = (MOTION_MATCHING_PT_path_performer, MOTION_MATCHING_PT_results_characters)
_register_panels, _unregister_panels = bpy.utils.register_classes_factory(classes)


def register():
    bpy.utils.register_class(MOTION_MATCHING_UL_characters)      # the list the panel draws, first
    _register_panels()


def unregister():
    _unregister_panels()
    bpy.utils.unregister_class(MOTION_MATCHING_UL_characters)
