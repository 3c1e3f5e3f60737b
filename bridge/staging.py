# SPDX-License-Identifier: GPL-3.0-or-later
"""Scene set-up for scripted bakes (tools/batch_bake.py): objects appended from a .blend,
a character copied from a clip and stood at the path's start, a path object from points,
and the demo character (a skinned Rigify character as another tool's FBX file imports it)."""

import math

import bpy
import numpy as np
from mathutils import Matrix

from ..core.errors import MotionMatchingError
from . import bake, paths


class StagingError(MotionMatchingError):
    pass


def kind(ob):
    """'an armature', 'a grease pencil', ... for messages."""
    name = ob.type.lower().replace("greasepencil", "grease pencil")
    return ("an " if name[0] in "aeiou" else "a ") + name


def path_object_from_points(scene, points, times_s, name="Motion Path"):
    """A Grease Pencil path object holding one POLY stroke of `points` (N, 3) world metres,
    with drawing times `times_s` (N,) seconds or None; linked to the scene."""
    ob = paths.new_path_object(scene, name)
    scene.collection.objects.link(ob)
    paths.write_stroke(ob, points, times_s)
    return ob


def append_from_blend(filepath, path_object, target):
    """Append the path object (and the target armature, when the file has it) from a .blend
    and link them to the scene. path_object: its name, or None for the first Grease Pencil
    object (by name), else the first curve. Returns (path object, target object or None)."""
    try:
        with bpy.data.libraries.load(filepath, link=False) as (src, _):
            names = list(src.objects)
    except (OSError, RuntimeError) as e:
        raise StagingError(f"cannot read the path file '{filepath}': {e}") from None
    if path_object is not None and path_object not in names:
        shown = ", ".join(sorted(names)[:10]) + (", ..." if len(names) > 10 else "")
        raise StagingError(f"'{filepath}' has no object '{path_object}' (objects: {shown or 'none'})")
    wanted = [path_object] if path_object else names
    if target and target in names and target not in wanted:
        wanted.append(target)
    with bpy.data.libraries.load(filepath, link=False) as (_, dst):
        dst.objects = wanted
    loaded = [ob for ob in dst.objects if ob is not None]
    if path_object:
        chosen = next(ob for ob in loaded if ob.name == path_object)
        if chosen.type not in {'GREASEPENCIL', 'CURVE'}:
            _remove(loaded)
            raise StagingError(f"'{path_object}' in '{filepath}' is {kind(chosen)} object; "
                               "the path must be a Grease Pencil or curve object")
    else:
        by_name = sorted(loaded, key=lambda ob: ob.name)
        chosen = (next((ob for ob in by_name if ob.type == 'GREASEPENCIL'), None)
                  or next((ob for ob in by_name if ob.type == 'CURVE'), None))
        if chosen is None:
            _remove(loaded)
            raise StagingError(f"'{filepath}' holds no Grease Pencil or curve object to use as the path")
    target_ob = next((ob for ob in loaded if target and ob.name == target), None)
    keep = (chosen, target_ob)
    for ob in keep:
        if ob is not None:
            bpy.context.scene.collection.objects.link(ob)
    _remove([ob for ob in loaded if ob not in keep])     # only loaded to see their type
    return chosen, target_ob


def _remove(objects):
    for ob in objects:
        bpy.data.objects.remove(ob)


def character_copy(source, scene, name):
    """A copy of armature `source` (object and armature data), linked to the scene, without
    the importer's clip markers (so Build Database never reads it as a clip)."""
    ob = source.copy()
    ob.data = source.data.copy()
    ob.name = name
    for key in ("motion_matching_source", "motion_matching_unit"):
        if key in ob:
            del ob[key]
    scene.collection.objects.link(ob)
    return ob


def stand_at_path_start(ob, scene, path, db):
    """Move armature `ob` so that at Frame Start its hips stand on the path's first point
    (core Path `path`), facing along the path (the bake's own start pose, bridge.bake)."""
    from . import retarget
    roles = bake.database_roles(db) if retarget.uses_capture_skeleton(ob, db) else \
        retarget.start_roles(retarget.retargeter(ob, db, scene))
    position, heading, _ = bake.start_state(ob, scene, scene.motion_matching.frame_start, roles)
    tangent = path.tangents[0]
    turn = math.atan2(float(tangent[1]), float(tangent[0])) - heading
    goal = path.points[0]
    ob.matrix_world = (Matrix.Translation((float(goal[0]), float(goal[1]), 0.0))
                       @ Matrix.Rotation(turn, 4, 'Z')
                       @ Matrix.Translation((-float(position[0]), -float(position[1]), 0.0))
                       @ ob.matrix_world)
    bpy.context.view_layer.update()


# --- the demo character: a Rigify character as another tool's FBX file imports it -------

# The convention of FBX files from other tools (Mixamo, Maya, Unity; BLENDER_NOTES 7.3):
# the armature object rotated 90 deg about X at scale 0.01 (bones in centimetres, Y up),
# its data holding the inverse, so the world pose is the modelled one.
FBX_ROTATION_X_DEG = 90.0
FBX_OBJECT_SCALE = 0.01
BODY_SEGMENTS = 12            # vertices around a body part
BODY_CAP_RINGS = 4            # rings of each rounded end, pole to equator
HEEL_BEHIND_ANKLE = 0.4       # the heel's centre: this share of the way from the ankle to the heel bone
# Body part colours (the viewport's Solid shading and the preview sheet show them):
# the left limbs bluish, the right ones reddish, so which leg is forward reads at a glance.
BODY_COLOURS = {"centre": (0.80, 0.76, 0.68, 1.0), "left": (0.30, 0.46, 0.80, 1.0),
                "right": (0.80, 0.34, 0.27, 1.0)}
# (bone, from, to, radius at from m, radius at to m, across scale, depth scale, across ref):
# a rounded tapered tube weighted to `bone` alone; from/to are fractions along the bone
# (0 head, 1 tail) or, for the feet, named points (see _foot_points); the cross-section is
# scaled by `across` along the reference axis (made square to the part) and by `depth`
# along the third axis. Sizes for Blender's Human meta-rig (1.98 m), in world metres.
BODY_PARTS = (
    ("spine", 0.0, 1.0, 0.150, 0.135, 1.0, 0.70, "X"),          # hips
    ("spine.001", 0.0, 1.0, 0.135, 0.140, 1.0, 0.68, "X"),      # waist
    ("spine.002", 0.0, 1.0, 0.150, 0.170, 1.0, 0.66, "X"),      # lower chest
    ("spine.003", 0.0, 0.85, 0.170, 0.120, 1.0, 0.62, "X"),     # upper chest
    ("spine.004", 0.0, 1.0, 0.055, 0.050, 1.0, 1.0, "X"),       # neck
    ("spine.005", 0.0, 1.0, 0.050, 0.050, 1.0, 1.0, "X"),
    ("spine.006", 0.42, 0.58, 0.105, 0.100, 0.88, 1.0, "X"),    # head
    ("shoulder", 0.2, 1.0, 0.050, 0.060, 1.0, 1.0, "Z"),
    ("upper_arm", 0.0, 1.0, 0.056, 0.045, 1.0, 1.0, "Z"),
    ("forearm", 0.0, 1.0, 0.044, 0.034, 1.0, 1.0, "Z"),
    ("hand", 0.0, 1.4, 0.034, 0.030, 0.55, 1.0, "Z"),           # a flat mitten
    ("thigh", 0.0, 1.0, 0.085, 0.060, 1.0, 1.0, "X"),
    ("shin", 0.0, 1.0, 0.058, 0.042, 1.0, 1.0, "X"),
    ("foot", "heel", "ball", 0.042, 0.040, 1.0, 1.0, "X"),
    # the toes' rounded end is centred on the toe tip, the foot lock's pivot, its radius the
    # tip's height: however the foot rolls about a planted tip, the sole stays on the floor
    ("toe", "ball", "tip", 0.017, 0.017, 1.8, 1.0, "X"),
)


def demo_character(scene, name="Character"):
    """Blender's Human meta-rig (Rigify's deformation layout: spine, thigh.L, ...) as a
    character comes back from another tool's FBX file: a smooth-shaded body of rounded
    parts skinned bone by bone (Armature modifier, one vertex group per bone), an imported
    T-pose action, and the armature in the FBX convention (object Rx 90 deg at scale 0.01,
    its data the inverse: the world pose unchanged). Returns (armature, body mesh)."""
    try:
        bpy.ops.preferences.addon_enable(module='rigify')      # Blender's Human meta-rig is Rigify's
        for ob in list(bpy.context.selected_objects):
            ob.select_set(False)
        bpy.ops.object.armature_human_metarig_add()
    except (RuntimeError, AttributeError) as e:
        raise StagingError(f"the demo character needs Rigify, which ships with Blender, and it could not "
                           f"be enabled ({e}); enable it under Preferences > Add-ons, or bake with --rig clip") from None
    rig = bpy.context.object
    rig.name = rig.data.name = name
    for pb in rig.pose.bones:        # an FBX import carries no Rigify generation types
        if getattr(pb, "rigify_type", ""):
            pb.rigify_type = ""
    convention = (Matrix.Rotation(math.radians(FBX_ROTATION_X_DEG), 4, 'X')
                  @ Matrix.Scale(FBX_OBJECT_SCALE, 4))
    rig.data.transform(convention.inverted())
    rig.matrix_world = convention @ rig.matrix_world
    body = _skinned_body(rig, f"{name}_Body")
    _key_t_pose(rig, f"{name}|TPose")
    rig.data.update_tag()
    rig.update_tag(refresh={'OBJECT', 'DATA'})
    bpy.context.view_layer.update()
    return rig, body


def _skinned_body(rig, name):
    """The body mesh of BODY_PARTS around `rig`'s rest bones, in the armature's space,
    parented to it with an Armature modifier; one material per side."""
    world = np.array(rig.matrix_world)
    to_rig = np.linalg.inv(world)
    verts, faces, groups, sides = [], [], {}, []
    for part in BODY_PARTS:
        for bone, start, end, radii, scales in _part_instances(rig, world, part):
            base = len(verts)
            ring_verts, ring_faces = _rounded_tube(start, end, radii, scales)
            verts.extend(ring_verts)
            faces.extend([tuple(base + i for i in f) for f in ring_faces])
            groups.setdefault(bone, []).extend(range(base, len(verts)))
            sides.extend([_side(bone)] * len(ring_faces))
    verts = np.asarray(verts) @ to_rig[:3, :3].T + to_rig[:3, 3]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts.tolist(), [], faces)
    order = list(BODY_COLOURS)
    for side in order:
        mesh.materials.append(_material(f"{name} {side.title()}", BODY_COLOURS[side]))
    mesh.polygons.foreach_set("material_index", [order.index(s) for s in sides])
    mesh.polygons.foreach_set("use_smooth", [True] * len(faces))
    mesh.update()
    ob = bpy.data.objects.new(name, mesh)
    for collection in rig.users_collection:
        collection.objects.link(ob)
    ob.parent = rig
    ob.matrix_parent_inverse.identity()
    ob.matrix_basis.identity()
    for bone, index in groups.items():
        ob.vertex_groups.new(name=bone).add(index, 1.0, 'REPLACE')
    ob.modifiers.new("Armature", 'ARMATURE').object = rig
    return ob


def _part_instances(rig, world, part):
    """(bone, start (3,), end (3,), (r0, r1), (across axis (3,), across, depth)) in world
    metres of one BODY_PARTS row, once per side for a limb (name.L, name.R)."""
    bone, at0, at1, r0, r1, across, depth, ref = part
    names = [bone] if bone in rig.data.bones else [f"{bone}.L", f"{bone}.R"]
    axis = np.array((1.0, 0.0, 0.0) if ref == "X" else (0.0, 0.0, 1.0))
    for name in names:
        b = rig.data.bones[name]
        head, tail = (world[:3, :3] @ np.array(v) + world[:3, 3] for v in (b.head_local, b.tail_local))
        if isinstance(at0, str):
            points = _foot_points(rig, world, name, head, tail)
            start, end = points[at0], points[at1]
            start, end = start.copy(), end.copy()
            start[2], end[2] = r0, r1           # a sole on the floor under the rest pose
        else:
            start, end = head + at0 * (tail - head), head + at1 * (tail - head)
        yield name, start, end, (r0, r1), (axis, across, depth)


def _foot_points(rig, world, name, head, tail):
    """Ground points (3,) of a foot or toe bone `name`: heel (under the ankle, back to the
    heel bone), ball (the toe's head) and tip (the toe's tail)."""
    side = name[-2:]
    toe = rig.data.bones[f"toe{side}"]
    ball, tip = (world[:3, :3] @ np.array(v) + world[:3, 3] for v in (toe.head_local, toe.tail_local))
    heel_bone = rig.data.bones.get(f"heel.02{side}")
    heel = ball + 1.45 * (head - ball) if heel_bone is None else \
        world[:3, :3] @ np.array(heel_bone.head_local) + world[:3, 3]
    # the heel's round centred a little behind the ankle (HEEL_BEHIND_ANKLE of the way to the
    # heel bone): a longer heel digs into the floor as the foot strikes heel first
    heel = np.array((head[0], head[1] + HEEL_BEHIND_ANKLE * (heel[1] - head[1]), heel[2]))
    ball = np.array((head[0], ball[1], ball[2]))
    return {"heel": heel, "ball": ball, "tip": tip}


def _rounded_tube(start, end, radii, scales):
    """Vertices (list of (3,)) and faces (index tuples, outward) of a tube from `start` to
    `end` (3,) m with rounded ends of radius radii[0] and radii[1], its cross-section scaled
    by `across` along the reference axis made square to the tube and by `depth` across that."""
    axis_ref, across, depth = scales
    along = end - start
    length = float(np.linalg.norm(along))
    a = along / length if length > 1e-9 else np.array((0.0, 0.0, 1.0))
    u = axis_ref - a * float(axis_ref @ a)
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(a, (0.0, 1.0, 0.0))
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    theta = np.linspace(0.0, 2.0 * math.pi, BODY_SEGMENTS, endpoint=False)
    around = np.outer(np.cos(theta), across * u) + np.outer(np.sin(theta), depth * v)    # (S, 3)
    rings = []
    for centre, radius, sign in ((start, radii[0], -1.0), (end, radii[1], 1.0)):
        steps = range(1, BODY_CAP_RINGS + 1) if sign < 0 else range(BODY_CAP_RINGS, 0, -1)
        for k in steps:
            phi = 0.5 * math.pi * (1.0 - k / BODY_CAP_RINGS)      # 0 at the equator
            rings.append(centre + sign * a * radius * math.sin(phi) + around * radius * math.cos(phi))
    verts = [start - a * radii[0]] + [p for ring in rings for p in ring] + [end + a * radii[1]]
    count, last = BODY_SEGMENTS, len(verts) - 1
    faces = [(0, 1 + (j + 1) % count, 1 + j) for j in range(count)]
    for r in range(len(rings) - 1):
        lo, hi = 1 + r * count, 1 + (r + 1) * count
        faces += [(lo + j, lo + (j + 1) % count, hi + (j + 1) % count, hi + j) for j in range(count)]
    top = 1 + (len(rings) - 1) * count
    faces += [(top + j, top + (j + 1) % count, last) for j in range(count)]
    return verts, faces


def _side(bone):
    return "left" if bone.endswith(".L") else "right" if bone.endswith(".R") else "centre"


def _material(name, colour):
    """A material of `colour` (RGBA) for the viewport and Workbench (diffuse colour) and for
    Cycles/EEVEE (the Principled BSDF's base colour, where the material has one)."""
    material = bpy.data.materials.new(name)
    material.diffuse_color = colour
    material.roughness = 0.6
    tree = getattr(material, "node_tree", None)
    for node in (tree.nodes if tree else ()):
        if node.type == 'BSDF_PRINCIPLED':
            node.inputs["Base Color"].default_value = colour
    return material


def _key_t_pose(rig, name):
    """The imported T-pose action (an FBX import's 2-frame rest pose action) on `rig`."""
    rig.animation_data_create()
    action = bpy.data.actions.new(name)
    rig.animation_data.action = action
    for pb in rig.pose.bones:
        pb.rotation_mode = 'QUATERNION'
        pb.location, pb.rotation_quaternion = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
        for frame in (1, 2):
            pb.keyframe_insert("location", frame=frame)
            pb.keyframe_insert("rotation_quaternion", frame=frame)
    return action
