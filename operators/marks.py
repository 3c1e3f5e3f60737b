# SPDX-License-Identifier: GPL-3.0-or-later
"""Marks along the path (core.marks): add one at the 3D cursor, remove one, move one in the
list. The marks live on the path object (``path_object.motion_matching_marks``), kept in
order along the path, so "mark 2" in a message is the second in the list."""

import bpy
from bpy.props import FloatProperty

from ..bridge import paths, request as bake_request
from ..core import marks as core_marks
from ..core.errors import MotionMatchingError


class MarksError(MotionMatchingError):
    pass


def path_object(context):
    """The scene's path object; MarksError when there is none (or it was deleted)."""
    ob = context.scene.motion_matching.path
    if ob is None or ob.name not in bpy.data.objects:
        raise MarksError("No path: marks live on the path object; draw one with Add Path, or pick a Grease Pencil "
                         "or curve object in Path")
    return ob


class ActiveMarkOperator:
    """Mixin of the operators on the path's active mark: they need a path with marks."""
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        ob = context.scene.motion_matching.path if context.scene else None
        return ob is not None and len(ob.motion_matching_marks) > 0

    @staticmethod
    def active_mark(context):
        """(path object, index of its active mark, clamped to the list)."""
        ob = context.scene.motion_matching.path
        return ob, min(ob.motion_matching_marks_index, len(ob.motion_matching_marks) - 1)


class MOTION_MATCHING_OT_add_mark(bpy.types.Operator):
    """Add a mark on the path at the 3D cursor (snapped to the nearest path point), or at Distance"""
    bl_idname = "motion_matching.add_mark"
    bl_label = "Add Mark"
    bl_options = {'REGISTER', 'UNDO'}

    distance: FloatProperty(name="Distance", default=-1.0, unit='LENGTH',
                            description="Metres along the path (negative: at the 3D cursor)")

    @classmethod
    def poll(cls, context):
        return context.scene is not None

    def execute(self, context):
        try:
            ob = path_object(context)
            # only the speed settings matter here: the marks (and their facing targets,
            # which a bake reads frame by frame) are not read
            path = paths.path_from_object(ob, bake_request.from_scene(context.scene, marks=()))
            if self.distance >= 0.0:
                if self.distance > path.length + 1e-6:
                    raise MarksError(f"Distance {self.distance:.2f} m is past the end of the path "
                                     f"({path.length:.2f} m long)")
                distance = self.distance
            else:
                distance = core_marks.nearest_distance_m(path, tuple(context.scene.cursor.location)[:2])
        except MotionMatchingError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        marks = ob.motion_matching_marks
        index = core_marks.insertion_index([m.distance for m in marks], distance)
        mark = marks.add()
        mark.distance = distance
        marks.move(len(marks) - 1, index)
        ob.motion_matching_marks_index = index
        self.report({'INFO'}, f"Mark {index + 1} at {distance:.2f} m along '{ob.name}'")
        return {'FINISHED'}


class MOTION_MATCHING_OT_remove_mark(ActiveMarkOperator, bpy.types.Operator):
    """Remove the active mark of the path"""
    bl_idname = "motion_matching.remove_mark"
    bl_label = "Remove Mark"

    def execute(self, context):
        ob, index = self.active_mark(context)
        marks = ob.motion_matching_marks
        marks.remove(index)
        ob.motion_matching_marks_index = max(0, min(index, len(marks) - 1))
        return {'FINISHED'}


class MOTION_MATCHING_OT_move_mark(ActiveMarkOperator, bpy.types.Operator):
    """Move the active mark along the path by Step metres (the list stays in path order)"""
    bl_idname = "motion_matching.move_mark"
    bl_label = "Move Mark"

    step: FloatProperty(name="Step", default=0.5, unit='LENGTH', description="Metres along the path (negative: back)")

    def execute(self, context):
        ob, index = self.active_mark(context)
        marks = ob.motion_matching_marks
        marks[index].distance = max(0.0, marks[index].distance + self.step)
        # keep the list in order along the path
        distance = marks[index].distance
        others = [m.distance for i, m in enumerate(marks) if i != index]
        target = core_marks.insertion_index(others, distance)
        marks.move(index, target)
        ob.motion_matching_marks_index = target
        return {'FINISHED'}


classes = (MOTION_MATCHING_OT_add_mark, MOTION_MATCHING_OT_remove_mark, MOTION_MATCHING_OT_move_mark)
register, unregister = bpy.utils.register_classes_factory(classes)
