"""Characters as Blender imports them from other tools' files (issue 23): the armature object
rotated and scaled (Mixamo, Maya, Unity FBX: Rx(90 deg) . S(0.01), BLENDER_NOTES 7.3),
parented under a rotated Empty, round-tripped through glTF, with a skinned mesh and an
imported T-pose action; and a stylised character modelled 20 m tall. Each is judged on what
the user sees, read back from Blender in world space (deformation bones, the evaluated
mesh), against the same rig with its transforms applied, and the Results figures against
that read-back."""

import math

import bpy
import numpy as np
import pytest
from mathutils import Matrix

from devkit import goals, harness

FPS = goals.FPS
SAME_WITHIN = 0.10            # a figure on the imported rig within this share of the applied rig's
SLIDING_FLOOR_M_S = 0.003     # ...or within this much (sliding near zero)
PATH_ERROR_FLOOR_M = 0.01     # ...or this much (path error)
CONTACT_HEIGHT_M = 0.02       # planted toe tips and soles this close to the floor
PLANTED_SPEED_M_S = 0.15      # a toe tip slower than this, and low, is planted
LEG_REGIONS = ("thigh", "shin", "foot", "toe", "upleg", "leg", "ankle")

_META_TOES = ["toe.L", "toe.R"]


@pytest.fixture(scope="module")
def world(addon):
    db = harness.sample_scene(addon, FPS)
    bpy.ops.preferences.addon_enable(module='rigify')
    return db


def _capture_rig(db, name):
    ob = harness.make_character(name)
    names = list(db.bone_names)
    judged = names
    toes = [names[db.roles["left_toe"]], names[db.roles["right_toe"]]]
    return ob, judged, toes, names[db.roles["hips"]], None


def _metarig(db, name):
    ob, body = harness.make_metarig_character(name)
    return ob, list(harness.META_BODY_BONES), _META_TOES, "spine", body


def _stylised_rig(db, name, height_m=20.0):
    """A low-poly game character: one-bone spine, short legs, a big head, modelled
    `height_m` tall (Y-forward like an exported game asset), names of no convention."""
    arm = bpy.data.armatures.new(name)
    ob = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode='EDIT')
    u = height_m / 1.8          # modelled units per metre of a 1.8 m character
    def bone(bname, head, tail, parent=None):
        b = arm.edit_bones.new(bname)
        b.head, b.tail = [c * u for c in head], [c * u for c in tail]
        if parent is not None:
            b.parent, b.use_connect = arm.edit_bones[parent], False
        return b
    bone("Hips", (0, 0, 0.62), (0, 0, 0.75))
    bone("Spine", (0, 0, 0.75), (0, 0, 1.05), "Hips")
    bone("Head", (0, 0, 1.1), (0, 0, 1.75), "Spine")
    for side, x in (("L", 1.0), ("R", -1.0)):
        bone(f"UpperLeg_{side}", (0.12 * x, 0, 0.6), (0.12 * x, 0.02, 0.34), "Hips")
        bone(f"LowerLeg_{side}", (0.12 * x, 0.02, 0.34), (0.12 * x, 0, 0.08), f"UpperLeg_{side}")
        bone(f"Foot_{side}", (0.12 * x, 0, 0.08), (0.12 * x, -0.14, 0.02), f"LowerLeg_{side}")
        bone(f"Toes_{side}", (0.12 * x, -0.14, 0.02), (0.12 * x, -0.2, 0.02), f"Foot_{side}")
        bone(f"UpperArm_{side}", (0.2 * x, 0, 1.02), (0.45 * x, 0, 0.85), "Spine")
        bone(f"LowerArm_{side}", (0.45 * x, 0, 0.85), (0.6 * x, -0.05, 0.7), f"UpperArm_{side}")
    bpy.ops.object.mode_set(mode='OBJECT')
    ob.scale = (1.8 / height_m,) * 3
    bpy.context.view_layer.update()
    names = [b.name for b in arm.bones]
    body = harness.add_skinned_body(ob, names, radius_m=0.05)
    return ob, names, ["Toes_L", "Toes_R"], "Hips", body


RIGS = {"capture": _capture_rig, "metarig": _metarig, "stylised": _stylised_rig}


def _apply_transforms(ob):
    """Ctrl+A: the object's rotation and scale into its data (and its meshes')."""
    bpy.ops.object.select_all(action='DESELECT')
    ob.select_set(True)
    for child in ob.children:
        child.select_set(True)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.transform_apply(location=False, rotation=True, scale=True)
    ob.data.update_tag()
    bpy.context.view_layer.update()


def _prepare(kind, how, db, tmp_path):
    name = f"{kind}_{how}"
    ob, judged, toes, hips, body = RIGS[kind](db, name)
    if how == "applied":
        _apply_transforms(ob)
    elif how == "fbx":
        harness.as_other_tools_import(ob)
    elif how == "any_rotation":
        harness.as_other_tools_import(ob, matrix=Matrix.Rotation(math.radians(50.0), 4, (1.0, 2.0, 3.0)) @
                                      Matrix.Scale(0.01, 4))
    elif how == "scale2":
        ob.scale = (2.0, 2.0, 2.0)
        bpy.context.view_layer.update()
    elif how == "empty":
        harness.as_other_tools_import(ob, under_empty=True)
    elif how == "gltf":
        ob, body = harness.gltf_round_trip(ob, body, tmp_path)
    return ob, judged, toes, hips, body


def _bake_and_read(addon, db, kind, how, tmp_path, path_name="s_curve"):
    """(figures, read-back figures, planted toe tip heights above where they stand at Frame
    Start, mesh lowest heights at planted frames) of a bake of suite path `path_name` onto a rig of `kind` prepared `how`."""
    ob, judged, toes, hips, body = _prepare(kind, how, db, tmp_path)
    # Where the rig's toe tips stand on the floor (its toe bones may end above the sole).
    stand_m = np.array([(ob.matrix_world @ ob.pose.bones[t].tail).z for t in toes])
    bpy.context.scene.motion_matching.target = ob
    harness.suite_path(addon, path_name, ob)
    assert bpy.ops.motion_matching.bake() == {'FINISHED'}
    action = ob.animation_data.action
    result = addon.bridge.bake.result_for(action.name)
    heads, tips = harness.read_back(ob, action, judged, toes)
    metrics = addon.core.metrics
    render = bpy.context.scene.render
    fps = render.fps / render.fps_base
    skip = int(round(fps))
    error = metrics.distance_to_polyline(heads[:, judged.index(hips), :2], result.path.points)[skip:]
    speed = np.linalg.norm(np.diff(tips[..., :2], axis=0), axis=-1) * fps
    planted = np.zeros(tips.shape[:2], bool)
    planted[1:] = (speed < PLANTED_SPEED_M_S) & (tips[1:, :, 2] < 0.05)
    read = {"foot_sliding_m_s": metrics.foot_sliding(tips, fps),
            "max_joint_acceleration_m_s2": metrics.max_joint_acceleration(heads, judged.index(hips), fps),
            "speed_mean_m_s": float(metrics.smoothed_speed(heads[:, judged.index(hips), :2], fps)[skip:-skip].mean()),
            "path_error_mean_m": float(error.mean()),
            "end_distance_m": float(np.linalg.norm(heads[-1, judged.index(hips), :2] - result.path.points[-1])),
            "lowest_tip_m": float(tips[..., 2].min())}
    frames = np.flatnonzero(planted.any(axis=1))[::3]
    start = int(round(action.frame_range[0]))
    soles = harness.read_back_mesh_lowest(body, frames + start) if body is not None else None
    return result.figures, read, (tips[..., 2] - stand_m)[planted], soles


_done = {}


def baked(addon, db, kind, how, tmp_path):
    if (kind, how) not in _done:
        _done[kind, how] = _bake_and_read(addon, db, kind, how, tmp_path)
    return _done[kind, how]


def _close(a, b, floor):
    return abs(a - b) <= max(SAME_WITHIN * abs(b), floor)


@pytest.mark.parametrize("kind,how", [("capture", "fbx"), ("metarig", "fbx"), ("metarig", "empty"),
                                      ("metarig", "gltf"), ("stylised", "fbx")])
def test_an_imported_character_walks_as_the_same_rig_with_its_transforms_applied(addon, world, kind, how,
                                                                                 tmp_path):
    """Read back from Blender: toe sliding, largest joint acceleration and path error
    within 10% of the same rig with Ctrl+A applied (glTF, which stores no bone tails, gets
    its toe tips guessed by the importer: there only the limits); planted toes and the
    mesh's soles on the floor, no toe below it."""
    _, read, planted, soles = baked(addon, world, kind, how, tmp_path)
    _, applied, applied_planted, _ = baked(addon, world, kind, "applied", tmp_path)
    if how != "gltf":
        assert _close(read["foot_sliding_m_s"], applied["foot_sliding_m_s"], SLIDING_FLOOR_M_S), (read, applied)
        assert _close(read["max_joint_acceleration_m_s2"], applied["max_joint_acceleration_m_s2"], 0.0), \
            (read, applied)
        assert _close(read["path_error_mean_m"], applied["path_error_mean_m"], PATH_ERROR_FLOOR_M), (read, applied)
    assert read["foot_sliding_m_s"] <= 0.05, read
    assert read["path_error_mean_m"] <= goals.PATH_ERROR_MEAN_M, read
    assert read["max_joint_acceleration_m_s2"] <= goals.MAX_JOINT_ACCELERATION_M_S2, read
    assert read["end_distance_m"] <= goals.END_DISTANCE_M, read
    assert read["lowest_tip_m"] > -0.01, read
    assert planted.size > 0.2 * applied_planted.size
    assert np.median(np.abs(planted)) <= CONTACT_HEIGHT_M, np.median(planted)
    assert np.percentile(np.abs(planted), 95) <= 2.0 * CONTACT_HEIGHT_M, np.percentile(planted, 95)
    if soles is not None:
        # The mesh's lowest vertices where a foot is planted: on the floor, and where the
        # applied rig's are (the same mesh, skinned).
        assert abs(np.median(soles)) <= CONTACT_HEIGHT_M, np.percentile(soles, [5, 50, 95])
        if how != "gltf":
            applied_soles = baked(addon, world, kind, "applied", tmp_path)[3]
            assert np.allclose(np.percentile(soles, [5, 50, 95]), np.percentile(applied_soles, [5, 50, 95]),
                               atol=0.005), (np.percentile(soles, [5, 50, 95]), np.percentile(applied_soles, [5, 50, 95]))


@pytest.mark.parametrize("kind,how", [("capture", "fbx"), ("capture", "any_rotation"), ("capture", "scale2"),
                                      ("capture", "applied"), ("metarig", "fbx"), ("metarig", "applied"),
                                      ("stylised", "fbx"), ("stylised", "applied")])
def test_the_results_figures_are_what_the_rig_shows(addon, world, kind, how, tmp_path):
    """The Results panel's path error, foot sliding, end distance and acceleration are the
    read-back's (world metres and seconds) within 10%, at object scale 0.01, 1 and 2 and
    on rotated objects."""
    figures, read, _, _ = baked(addon, world, kind, how, tmp_path)
    assert _close(figures["foot_sliding_m_s"], read["foot_sliding_m_s"], SLIDING_FLOOR_M_S), (figures, read)
    assert _close(figures["max_joint_acceleration_m_s2"], read["max_joint_acceleration_m_s2"], 0.0), (figures, read)
    assert _close(figures["path_error_mean_m"], read["path_error_mean_m"], PATH_ERROR_FLOOR_M), (figures, read)
    assert _close(figures["end_distance_m"], read["end_distance_m"], PATH_ERROR_FLOOR_M), (figures, read)


@pytest.mark.parametrize("kind", ["capture", "metarig"])
def test_the_results_figures_are_at_the_scenes_frame_rate(addon, world, kind, tmp_path):
    """In a 24 fps scene (the database is at 30) the Results figures are those of the keys
    as Blender plays them: read back at 24 fps, within 10%."""
    render = bpy.context.scene.render
    try:
        render.fps = 24
        figures, read, _, _ = _bake_and_read(addon, world, kind, "fbx", tmp_path)
    finally:
        render.fps = FPS
    for name, floor in (("foot_sliding_m_s", SLIDING_FLOOR_M_S), ("max_joint_acceleration_m_s2", 0.0),
                        ("path_error_mean_m", PATH_ERROR_FLOOR_M), ("end_distance_m", PATH_ERROR_FLOOR_M)):
        assert _close(figures[name], read[name], floor), (name, figures[name], read[name])
    assert figures["keyed_frames"] == pytest.approx(figures["frames"] * 24 / 30, abs=1)
