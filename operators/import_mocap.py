# SPDX-License-Identifier: GPL-3.0-or-later
"""Import BVH motion capture onto armatures in the "Motion Database" collection."""

import os

import bpy
from bpy.props import CollectionProperty, EnumProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..bridge import mocap
from ..core.errors import STOPS


class MOTION_MATCHING_OT_import_mocap(bpy.types.Operator, ImportHelper):
    """Import BVH motion capture clips, one armature per clip, into the Motion Database collection"""
    bl_idname = "motion_matching.import_mocap"
    bl_label = "Import Mocap"
    bl_options = {'REGISTER', 'UNDO', 'PRESET'}

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={'HIDDEN'})
    directory: StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement, options={'HIDDEN', 'SKIP_SAVE'})
    scale_mode: EnumProperty(
        name="Scale", default='AUTO',
        items=(('AUTO', "Automatic", "Detect the length unit from the skeleton (hips about 0.95 m high)"),
               ('MANUAL', "Manual", "Use the scale below")))
    scale: FloatProperty(name="Metres per Unit", default=0.01, min=1e-6, max=1000.0,
                         description="Length of one BVH unit in metres (centimetres: 0.01)")
    fps_mode: EnumProperty(
        name="Frame Rate", default='FILE',
        items=(('FILE', "From File", "Each clip keeps the rate of its Frame Time"),
               ('MANUAL', "Manual", "Use the rate below (for files with a wrong Frame Time)")))
    fps: FloatProperty(name="Frames per Second", default=30.0, min=1.0, max=1000.0)

    @classmethod
    def poll(cls, context):
        return context.scene is not None and (context.mode == 'OBJECT')

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "scale_mode")
        row = layout.row()
        row.enabled = self.scale_mode == 'MANUAL'
        row.prop(self, "scale")
        layout.prop(self, "fps_mode")
        row = layout.row()
        row.enabled = self.fps_mode == 'MANUAL'
        row.prop(self, "fps")

    def paths(self):
        if self.files and self.directory:
            return [os.path.join(self.directory, f.name) for f in self.files if f.name]
        return [self.filepath] if self.filepath else []

    def execute(self, context):
        paths = self.paths()
        scale = self.scale if self.scale_mode == 'MANUAL' else None
        settings = context.scene.motion_matching
        wm = context.window_manager
        wm.progress_begin(0, 100)
        try:
            imported = mocap.import_bvh_files(context, paths, scale,
                                              self.fps if self.fps_mode == 'MANUAL' else None,
                                              progress=lambda f: wm.progress_update(int(100 * f)),
                                              database_fps=settings.database_fps, mirror=settings.use_mirror)
        except STOPS as e:
            self.report({'ERROR'}, f"{e}. Nothing was imported.")
            return {'CANCELLED'}
        finally:
            wm.progress_end()
        settings.source_collection = mocap.database_collection(context.scene)
        units = sorted({unit for _, unit, _ in imported})
        self.report({'INFO'}, f"Imported {len(imported)} clip(s) into '{mocap.DATABASE_COLLECTION}' "
                              f"(units: {', '.join(units)})")
        return {'FINISHED'}


def menu_import(self, context):
    self.layout.operator(MOTION_MATCHING_OT_import_mocap.bl_idname, text="Motion Capture for Motion Matching (.bvh)")


classes = (MOTION_MATCHING_OT_import_mocap,)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(menu_import)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
