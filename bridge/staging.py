# SPDX-License-Identifier: GPL-3.0-or-later
"""Scene set-up for scripted bakes (tools/batch_bake.py): objects appended from a .blend,
a character copied from a clip and stood at the path's start, a path object from points,
and the demo character (a skinned Rigify character as another tool's FBX file imports it)."""

import math

import bpy
import numpy as np
from mathutils import Matrix

from ..core.errors import MotionMatchingError
from . import paths
from . import target as target_bridge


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
    position, heading = target_bridge.character_start(ob, db, scene, scene.motion_matching.frame_start)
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
BODY_SEGMENTS = 16            # vertices around a body part
BODY_CAP_RINGS = 4            # rings of each rounded end, pole to equator
BODY_RINGS_PER_SPAN = 3       # rings from one station of a part to the next
HEEL_BEHIND_ANKLE = 0.4       # the heel's centre: this share of the way from the ankle to the heel bone
# Body part colours (the viewport's Solid shading and the preview sheet show them):
# the left limbs bluish, the right ones reddish, so which leg is forward reads at a glance.
BODY_COLOURS = {"centre": (0.80, 0.76, 0.68, 1.0), "left": (0.30, 0.46, 0.80, 1.0),
                "right": (0.80, 0.34, 0.27, 1.0)}
# (across scale, depth scale, across reference axis, stations): one smooth tube with rounded
# ends through its stations (bone, at, radius m). `at` is a fraction along the bone (0 its
# head, 1 its tail) or, for the feet, a named ground point (see _foot_points) with the tube
# resting on the floor there. A station weighs its vertices to its bone; one at the head
# of the next bone of a chain half to each (the joint bends smoothly). The cross-section
# is scaled by `across` along the reference axis (made square to the tube) and by `depth`
# along the third axis. A limb's bones are named without their side (thigh: thigh.L and
# thigh.R). Sizes for Blender's Human meta-rig (1.98 m), in world metres.
BODY_PARTS = (
    (1.1, 0.72, "X", (("spine", 0.0, 0.150), ("spine", 0.5, 0.146), ("spine.001", 0.0, 0.136),    # torso
                      ("spine.001", 0.5, 0.138), ("spine.002", 0.0, 0.150), ("spine.002", 0.5, 0.162),
                      ("spine.003", 0.0, 0.168), ("spine.003", 0.55, 0.160), ("spine.003", 0.9, 0.105),
                      ("spine.004", 0.0, 0.068), ("spine.005", 0.0, 0.060), ("spine.005", 1.0, 0.056))),
    (0.88, 1.0, "X", (("spine.006", 0.42, 0.105), ("spine.006", 0.58, 0.100))),                    # head
    (1.0, 1.0, "Z", (("shoulder", 0.45, 0.052), ("upper_arm", 0.0, 0.060), ("upper_arm", 0.5, 0.052),
                     ("forearm", 0.0, 0.045), ("forearm", 0.5, 0.040), ("forearm", 1.0, 0.032))),  # arm
    (0.55, 1.0, "Z", (("hand", 0.0, 0.036), ("hand", 1.4, 0.030))),                                 # a flat mitten
    (1.0, 1.0, "X", (("thigh", 0.0, 0.085), ("thigh", 0.5, 0.076), ("shin", 0.0, 0.060),
                     ("shin", 0.5, 0.052), ("shin", 1.0, 0.042))),                                  # leg
    (1.0, 1.0, "X", (("foot", "heel", 0.042), ("foot", "ball", 0.040))),
    # the toes' rounded end is centred on the toe tip, the foot lock's pivot, its radius the
    # tip's height: however the foot rolls about a planted tip, the sole stays on the floor
    (1.8, 1.0, "X", (("toe", "ball", 0.017), ("toe", "tip", 0.017))),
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
    verts, faces, weights, sides = [], [], [], []
    for across, depth, ref, stations in BODY_PARTS:
        for side in ([""] if stations[0][0] in rig.data.bones else [".L", ".R"]):
            placed = [(bone + side, _station_point(rig, world, bone + side, at, radius), radius)
                      for bone, at, radius in stations]
            base = len(verts)
            tube_verts, tube_faces, tube_weights = _rounded_tube(placed, across, depth, ref)
            verts.extend(tube_verts)
            weights.extend(tube_weights)
            faces.extend([tuple(base + i for i in f) for f in tube_faces])
            sides.extend([_side(placed[0][0])] * len(tube_faces))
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
    groups = {}
    for index, weight in enumerate(weights):
        for bone, w in weight.items():
            if bone not in groups:
                groups[bone] = ob.vertex_groups.new(name=bone)
            groups[bone].add([index], w, 'REPLACE')
    ob.modifiers.new("Armature", 'ARMATURE').object = rig
    return ob


def _station_point(rig, world, bone, at, radius):
    """World point (3,) m of a BODY_PARTS station: `at` along `bone`, or a named foot point
    raised to `radius` (the tube then rests on the floor under the rest pose)."""
    b = rig.data.bones[bone]
    head, tail = (world[:3, :3] @ np.array(v) + world[:3, 3] for v in (b.head_local, b.tail_local))
    if not isinstance(at, str):
        return head + at * (tail - head)
    point = _foot_points(rig, world, bone, head)[at].copy()
    point[2] = radius
    return point


def _foot_points(rig, world, name, head):
    """Ground points (3,) of foot or toe bone `name` (its head `head`): heel (behind the
    ankle, toward the heel bone), ball (the toe's head) and tip (the toe's tail)."""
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


def _rounded_tube(stations, across, depth, ref):
    """Vertices (V, 3), outward faces (index tuples) and per-vertex bone weights ({bone:
    weight}, V) of one smooth tube through `stations` ((bone, point (3,) m, radius m), in
    order), BODY_RINGS_PER_SPAN rings from one to the next, closed by rounded ends."""
    points = np.array([p for _, p, _ in stations])
    radii = np.array([r for _, _, r in stations])
    weights = [{stations[0][0]: 1.0}]
    for (before, _, _), (bone, _, _) in zip(stations, stations[1:]):
        weights.append({bone: 1.0} if bone == before else {before: 0.5, bone: 0.5})
    rings = []                                # (centre, radius, tangent, weights)
    for i in range(len(stations) - 1):
        for k in range(BODY_RINGS_PER_SPAN):
            f = k / BODY_RINGS_PER_SPAN
            mix = {b: (1 - f) * weights[i].get(b, 0.0) + f * weights[i + 1].get(b, 0.0)
                   for b in {**weights[i], **weights[i + 1]}}
            # a station's ring square to the tube's mean direction there, the others to their span
            tangent = _unit(points[i + 1] - points[max(i - 1, 0)] if k == 0 else points[i + 1] - points[i])
            rings.append((points[i] + f * (points[i + 1] - points[i]), radii[i] + f * (radii[i + 1] - radii[i]),
                          tangent, {b: w for b, w in mix.items() if w > 0.0}))
    rings.append((points[-1], radii[-1], _unit(points[-1] - points[-2]), weights[-1]))
    ref_axis = np.array((1.0, 0.0, 0.0) if ref == "X" else (0.0, 0.0, 1.0))
    theta = np.linspace(0.0, 2.0 * math.pi, BODY_SEGMENTS, endpoint=False)

    def ring(centre, radius, tangent):
        u = ref_axis - tangent * float(ref_axis @ tangent)
        u = u / np.linalg.norm(u) if np.linalg.norm(u) > 1e-6 else _unit(np.cross(tangent, (0.0, 1.0, 0.0)))
        v = np.cross(tangent, u)
        return centre + radius * (np.outer(np.cos(theta), across * u) + np.outer(np.sin(theta), depth * v))

    def cap(centre, radius, tangent, sign):         # rings from near the pole to before the equator
        phis = [0.5 * math.pi * (1.0 - k / BODY_CAP_RINGS) for k in range(1, BODY_CAP_RINGS)]
        return [ring(centre + sign * tangent * radius * math.sin(phi), radius * math.cos(phi), tangent)
                for phi in phis]

    (c0, r0, t0, w0), (c1, r1, t1, w1) = rings[0][:4], rings[-1][:4]
    start_caps, end_caps = cap(c0, r0, t0, -1.0), cap(c1, r1, t1, 1.0)[::-1]
    start_pole, end_pole = c0 - t0 * r0, c1 + t1 * r1
    layers = start_caps + [ring(c, r, t) for c, r, t, _ in rings] + end_caps
    layer_weights = [w0] * len(start_caps) + [w for *_, w in rings] + [w1] * len(end_caps)
    verts = [start_pole] + [p for layer in layers for p in layer] + [end_pole]
    vert_weights = [w0] + [w for w in layer_weights for _ in range(BODY_SEGMENTS)] + [w1]
    count, last = BODY_SEGMENTS, len(verts) - 1
    faces = [(0, 1 + (j + 1) % count, 1 + j) for j in range(count)]
    for r in range(len(layers) - 1):
        lo, hi = 1 + r * count, 1 + (r + 1) * count
        faces += [(lo + j, lo + (j + 1) % count, hi + (j + 1) % count, hi + j) for j in range(count)]
    top = 1 + (len(layers) - 1) * count
    faces += [(top + j, top + (j + 1) % count, last) for j in range(count)]
    return verts, faces, vert_weights


def _unit(vector):
    vector = np.asarray(vector, dtype=float)
    length = float(np.linalg.norm(vector))
    return vector / length if length > 1e-9 else np.array((0.0, 0.0, 1.0))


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
