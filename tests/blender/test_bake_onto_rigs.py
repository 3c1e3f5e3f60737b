"""Baking onto other rigs (bridge.retarget, core.retarget), judged on the target's own bones
read back from Blender: Blender's Rigify meta-rig, the capture skeleton renamed and
re-rolled (exactness against the plain bake), and bad bone maps (clear message, scene
unchanged)."""

import importlib

import bpy
import numpy as np
import pytest

from devkit import goals, harness, path_suite, shot_review
from conftest import scene_snapshot

FPS = goals.FPS


@pytest.fixture(scope="module")
def world(addon):
    """Scene with the ACCAD database built, Rigify enabled (it ships with Blender)."""
    db = harness.sample_scene(addon, FPS)
    bpy.ops.preferences.addon_enable(module='rigify')
    _bakes.clear()              # bakes onto rigs of an earlier scene are gone with it
    return db


def add_metarig(name, location=(0.0, 0.0, 0.0)):
    """Blender's Human meta-rig (Rigify), standing at `location`."""
    bpy.ops.object.select_all(action='DESELECT')
    bpy.ops.object.armature_human_metarig_add()
    ob = bpy.context.object
    ob.name = name
    ob.location = location
    bpy.context.view_layer.update()
    return ob


def start_of(addon, db, ob):
    """(ground position, heading) of a retargeted rig at Frame Start, as the bake reads it."""
    scene = bpy.context.scene
    r = addon.bridge.retarget.retargeter(ob, db, scene)
    position, heading = addon.bridge.target.character_start(ob, db, scene, scene.motion_matching.frame_start)
    return position, heading, r


def path_from(addon, name, position, heading):
    points, times = path_suite.SUITE[name]()
    return harness.make_path(addon, path_suite.place(points, position, heading), times)


def keyed_bones(ob):
    bag = ob.animation_data.action.layers[0].strips[0].channelbag(ob.animation_data.action_slot)
    bones = {fc.data_path.split('"')[1] for fc in bag.fcurves}
    values = np.concatenate([[k.co[1] for k in fc.keyframe_points] for fc in bag.fcurves])
    return bones, values


JUDGED = ["hips", "left_thigh", "right_thigh", "left_shin", "right_shin", "left_foot", "right_foot", "chest",
          "head", "left_upperarm", "right_upperarm"]
# The deformation bones each rig is judged on (read back from Blender), per role.
_META = {"hips": "spine", "chest": "spine.003", "head": "spine.006",
         **{f"{s}_{p}": f"{bone}.{s[0].upper()}" for s in ("left", "right")
            for p, bone in (("thigh", "thigh"), ("shin", "shin"), ("foot", "foot"), ("toe", "toe"),
                            ("upperarm", "upper_arm"))}}
DEFORM = {"metarig": _META, "child": _META, "rigify": {role: f"DEF-{bone}" for role, bone in _META.items()}}
UPPER_BODY_LEAN_DEG = 20.0     # mean lean of the hips-to-head line from the vertical on a straight walk
UPPER_BODY_ACCELERATION_M_S2 = 40.0   # the head and upper arms relative to the hips, at most (a flipping chest blend jumps far above)
_bakes = {}


def bake_onto(addon, db, kind):
    """(rig, retargeter, path as baked, judged heads {role: (T, 3)}, toe tips (T, 2, 3)) of a
    straight walk baked onto a fresh rig of `kind`, read back from its deformation bones."""
    if kind in _bakes:
        return _bakes[kind]
    if kind == "metarig":
        ob = add_metarig("MetaRig", location=(1.5, -2.0, 0.0))
    elif kind == "child":       # child-sized through its object transform, turned to face +X
        ob = add_metarig("ChildRig", location=(-2.0, -4.0, 0.0))
        ob.scale = (0.55, 0.55, 0.55)
        ob.rotation_euler = (0.0, 0.0, 1.2)
        bpy.context.view_layer.update()
    else:
        ob = harness.make_rigify_rig("RigifyRig", location=(-1.5, 2.0, 0.0))
    position, heading, r = start_of(addon, db, ob)
    path_from(addon, "straight_walk", position, heading)
    settings = bpy.context.scene.motion_matching
    settings.target = ob
    bpy.ops.motion_matching.bake()
    action = ob.animation_data.action
    path = addon.bridge.bake.result_for(action.name).path
    deform = DEFORM[kind]
    heads, tips = harness.read_back(ob, action, [deform[k] for k in JUDGED], [deform["left_toe"], deform["right_toe"]])
    _bakes[kind] = ob, r, path, dict(zip(JUDGED, np.moveaxis(heads, 1, 0))), tips
    return _bakes[kind]


@pytest.fixture(scope="module")
def metarig_bake(addon, world):
    return bake_onto(addon, world, "metarig")


def test_metarig_roles_are_detected(addon, world, metarig_bake):
    ob, r, *_ = metarig_bake
    found = addon.bridge.retarget.body_map(ob)
    assert found["hips"] == "spine" and found["chest"] == "spine.003" and found["head"] == "spine.006"
    assert found["left_thigh"] == "thigh.L" and found["right_shin"] == "shin.R" and found["left_toe"] == "toe.L"
    assert found["left_upperarm"] == "upper_arm.L" and found["right_hand"] == "hand.R"
    assert found["left_clavicle"] == "shoulder.L"


@pytest.mark.parametrize("kind", ["metarig", "rigify", "child"])
def test_a_bake_onto_a_rigify_rig_follows_the_path_on_its_deformation_bones(addon, world, kind):
    db = world
    ob, r, path, heads, tips = bake_onto(addon, db, kind)
    metrics = addon.core.metrics
    hips = heads["hips"]
    skip = FPS
    error = metrics.distance_to_polyline(hips[:, :2], path.points)
    assert np.all(np.isfinite(hips)) and np.all(np.isfinite(tips))
    assert error[skip:].mean() <= goals.PATH_ERROR_MEAN_M, error[skip:].mean()
    assert error[skip:].max() <= goals.PATH_ERROR_MAX_M, error[skip:].max()
    assert np.linalg.norm(hips[-1, :2] - path.points[-1]) <= goals.END_DISTANCE_M
    # Drawn speed kept in world metres although the rig's legs are longer (or, scaled, much
    # shorter) than the capture's.
    assert r.scale > 1.05 if kind != "child" else 0.5 < r.scale < 0.75, r.scale
    progress = harness.progress_along(addon, path, hips[:, :2])
    moving = (np.arange(len(hips)) >= FPS) & (progress < path.length - 1.5)
    speed = metrics.smoothed_speed(hips[:, :2], FPS)[moving].mean()
    drawn = path.speed_at(progress[moving]).mean()
    assert abs(speed / drawn - 1.0) <= goals.SPEED_RATIO_TOLERANCE, (speed, drawn)
    # Feet: planted toe tips do not slide, stand on the floor, never sink.
    sliding = metrics.foot_sliding(tips, FPS)
    assert sliding <= 0.05, sliding
    # (Measured from where the rig's toe tips stand in its rest pose, its feet on the floor.)
    floor = float(r.reference_toe_height.mean())
    floor = floor if 0.0 <= floor <= addon.core.retarget.STANDS_ON_FLOOR_BELOW_M else 0.0
    grounded = np.mean(tips[moving, :, 2] < floor + 0.025)
    assert grounded > 0.25, grounded
    assert tips[..., 2].min() > floor - 0.01, tips[..., 2].min()
    # Knees bend forward: each knee ahead of its hip-to-ankle line, in the body's facing.
    across = heads["right_thigh"][:, :2] - heads["left_thigh"][:, :2]
    forward = np.stack([-across[:, 1], across[:, 0]], axis=1) / np.linalg.norm(across, axis=1, keepdims=True)
    for side in ("left", "right"):
        bend = heads[f"{side}_shin"][:, :2] - 0.5 * (heads[f"{side}_thigh"][:, :2] + heads[f"{side}_foot"][:, :2])
        ahead = np.sum(bend * forward, axis=1)
        assert ahead.mean() > 0.01 and np.percentile(ahead, 5) > -0.01, (side, ahead.mean(), ahead.min())
    sheet = {"path_error_mean_m": error[skip:].mean(), "sliding_m_s": sliding, "grounded": grounded}
    print(kind, sheet)


@pytest.mark.parametrize("kind", ["metarig", "rigify", "child"])
def test_the_upper_body_walks_upright_with_its_arms_on_their_own_sides(addon, world, kind):
    """The spine, head and arms read back from the deformation bones: the ACCAD capture's
    rest bends its spine about 60 degrees, so an upright rig is matched against the
    capture standing (core.retarget.closest_reference), not against that rest."""
    ob, r, path, heads, tips = bake_onto(addon, world, kind)
    spine = heads["head"] - heads["hips"]
    lean = np.degrees(np.arccos(spine[:, 2] / np.linalg.norm(spine, axis=1)))
    assert lean[FPS:].mean() <= UPPER_BODY_LEAN_DEG and lean.max() <= 2 * UPPER_BODY_LEAN_DEG, (lean.mean(), lean.max())
    across = heads["right_thigh"] - heads["left_thigh"]          # the body's left-to-right
    arms = heads["right_upperarm"] - heads["left_upperarm"]
    assert np.all(np.sum(arms[:, :2] * across[:, :2], axis=1) > 0.0)  # the left arm stays on the left
    peaks = {}
    for role in ("head", "left_upperarm", "right_upperarm"):
        relative = heads[role] - heads["hips"]
        peaks[role] = np.linalg.norm(np.diff(relative, 2, axis=0), axis=1).max() * FPS ** 2 / max(r.scale, 1.0)
    assert max(peaks.values()) <= UPPER_BODY_ACCELERATION_M_S2, peaks
    print(kind, "lean mean %.1f max %.1f deg" % (lean[FPS:].mean(), lean.max()), peaks)


def test_a_rigify_rig_stands_on_the_floor_as_its_reference_pose_does(addon, world):
    """Standing (a drawn 2 s pause), the target's toe tips are as high as in its own reference
    pose (within 1 cm), as the capture's stand on its floor: the contact height comes from
    the data (core.retarget.Retargeter.plant_feet), whatever the toe bones' height above the
    soles of either skeleton (Rigify's lie 1.7 cm up, the capture's 0.3 cm)."""
    db = world
    ob, *_ = bake_onto(addon, db, "rigify")
    ob.animation_data.action = None                 # stood at its rest, as at the first bake
    position, heading, r = start_of(addon, db, ob)
    points, times = path_suite.SHOT_REVIEW["stop_and_go"]()
    harness.make_path(addon, path_suite.place(points, position, heading), times)
    bpy.context.scene.motion_matching.target = ob
    assert bpy.ops.motion_matching.bake() == {'FINISHED'}
    deform = DEFORM["rigify"]
    heads, tips = harness.read_back(ob, ob.animation_data.action, [deform["hips"]],
                                    [deform["left_toe"], deform["right_toe"]])
    standing = shot_review.standing_height(tips, heads[:, 0], FPS)
    assert standing is not None
    # Where its toe tips stand in its rest pose (its feet on the floor at z = 0 there).
    reference = float(np.mean([(ob.matrix_world @ ob.data.bones[deform[f"{side}_toe"]].tail_local).z
                               for side in ("left", "right")]))
    assert 0.01 < reference < 0.03, reference
    assert abs(standing - reference) <= 0.01, (standing, reference)
    assert tips[..., 2].min() > reference - 0.01, tips[..., 2].min()      # never into the floor


def test_only_mapped_bones_are_keyed_in_a_new_slotted_action(addon, world, metarig_bake):
    ob, r, *_ = metarig_bake
    bones, values = keyed_bones(ob)
    assert np.all(np.isfinite(values))
    assert bones == set(r.skeleton.names)
    assert "spine" in bones and "thigh.L" in bones and "upper_arm.R" in bones
    assert not any(b.startswith(("f_", "thumb", "palm", "heel", "breast", "pelvis", "face", "lip", "nose", "jaw",
                                 "ear", "eye", "brow", "lid", "cheek", "tongue", "teeth", "chin"))
                   for b in bones), sorted(bones)
    assert ob.animation_data.action_slot is not None


def test_a_rigify_rig_is_keyed_on_its_fk_controls_with_the_switches_at_fk(addon, world):
    ob, r, *_ = bake_onto(addon, world, "rigify")
    bones, values = keyed_bones(ob)
    assert np.all(np.isfinite(values))
    assert {"torso", "chest", "thigh_fk.L", "shin_fk.R", "foot_fk.L", "upper_arm_fk.R"} <= bones
    assert not any(b.startswith(("DEF-", "ORG-", "MCH-")) for b in bones)
    assert ob.pose.bones["thigh_parent.L"]["IK_FK"] == pytest.approx(1.0)     # FK, from the action
    assert ob.pose.bones["upper_arm_parent.R"]["IK_FK"] == pytest.approx(1.0)


def test_a_renamed_rerolled_copy_of_the_capture_skeleton_reproduces_the_plain_bake(addon, world):
    db = world
    scene = bpy.context.scene
    plain = harness.make_character("Plain")
    copy = harness.make_character("Renamed")
    for ob in (plain, copy):
        ob.animation_data_clear()          # both stand in their rest pose at Frame Start
        for pb in ob.pose.bones:
            pb.location, pb.rotation_euler, pb.rotation_quaternion = (0, 0, 0), (0, 0, 0), (1, 0, 0, 0)
    bpy.ops.object.select_all(action='DESELECT')
    bpy.context.view_layer.objects.active = copy
    bpy.ops.object.mode_set(mode='EDIT')
    for k, eb in enumerate(copy.data.edit_bones):
        eb.roll += 0.4 + 0.37 * k            # other local axes for every bone
    bpy.ops.object.mode_set(mode='OBJECT')
    for bone in copy.data.bones:
        bone.name = "mixamorig:" + bone.name
    for pb in copy.pose.bones:
        pb.rotation_mode = 'QUATERNION'
    position, heading = harness.character_start(addon, plain)
    path_from(addon, "s_curve", position, heading)
    scene.motion_matching.target = plain
    bpy.ops.motion_matching.bake()
    scene.motion_matching.target = copy
    bpy.ops.motion_matching.bake()
    result = addon.bridge.bake.result_for(copy.animation_data.action.name)
    assert "retarget" in result.timings_s           # it went the mapped way
    names = list(db.bone_names)
    mapped = ["mixamorig:" + n for n in names]
    a, _ = harness.read_back(plain, plain.animation_data.action, names, [])
    b, _ = harness.read_back(copy, copy.animation_data.action, mapped, [])
    keyed, _ = keyed_bones(copy)
    both = [i for i, n in enumerate(mapped) if n in keyed or copy.pose.bones[n].parent is None]
    error = np.linalg.norm(a[:, both] - b[:, both], axis=-1)
    print("exactness max error (m):", error.max())
    assert error.max() < 0.01, error.max()


def test_the_bone_map_panel_shows_one_picker_per_role_and_the_detected_bones(addon, world, metarig_bake):
    from test_ui import CheckedLayout, FakePanel
    ob = metarig_bake[0]
    main = importlib.import_module(addon.__name__ + ".panels.main")
    bpy.context.scene.motion_matching.target = ob
    log = []
    bpy.types.MOTION_MATCHING_PT_bake_bones.draw(FakePanel(CheckedLayout(log)), bpy.context)
    props = [name for kind, name in log if kind == "prop"]
    labels = [text for kind, text in log if kind == "label"]
    assert set(addon.core.body_map.BODY_ROLES) <= set(props)
    assert "thigh.L" in labels and "spine.006" in labels
    assert any("roles mapped" in text for text in labels)
    # The map is stored on the armature data: a bone set by hand is shown in its field.
    ob.data.motion_matching_bone_map.left_toe = "heel.02.L"
    rows, status = main.bone_map_rows(ob)
    assert ("left_toe", "Left Toe", "heel.02.L") in rows and "mapped" in status
    ob.data.motion_matching_bone_map.left_toe = ""
    assert main.bone_map_rows(None) == ([], "")


def test_a_reference_frame_aligns_a_rig_whose_rest_pose_leans(addon, world):
    """A meta-rig whose rest pose leans its upper body 35 degrees forward, posed upright at
    frame 0: aligned at its rest it keeps the lean, aligned at frame 0 it walks upright."""
    from mathutils import Matrix
    db = world
    ob = add_metarig("Leaning", location=(4.0, 4.0, 0.0))
    upright = {b.name: b.matrix_local.copy() for b in ob.data.bones}
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode='EDIT')
    pivot = ob.data.edit_bones["spine.001"].head.copy()
    lean = Matrix.Translation(pivot) @ Matrix.Rotation(np.radians(35), 4, 'X') @ Matrix.Translation(-pivot)
    moved = [eb for eb in ob.data.edit_bones
             if eb.name == "spine.001" or "spine.001" in {p.name for p in eb.parent_recursive}]
    for eb in moved:
        eb.transform(lean)
    bpy.ops.object.mode_set(mode='OBJECT')
    # At frame 0 the upper body is posed back upright (pose-space matrix of the rest it had).
    bpy.context.view_layer.update()
    ob.pose.bones["spine.001"].matrix = upright["spine.001"]
    bpy.context.view_layer.update()
    settings = bpy.context.scene.motion_matching
    settings.target = ob

    def baked_lean():
        position, heading, _ = start_of(addon, db, ob)
        path_from(addon, "straight_walk", position, heading)
        bpy.ops.motion_matching.bake()
        action = ob.animation_data.action
        heads, _ = harness.read_back(ob, action, ["spine", "spine.006", "thigh.L", "thigh.R"], [])
        across = heads[:, 3, :2] - heads[:, 2, :2]
        forward = np.stack([-across[:, 1], across[:, 0]], axis=1) / np.linalg.norm(across, axis=1, keepdims=True)
        ahead = np.sum((heads[:, 1, :2] - heads[:, 0, :2]) * forward, axis=1)
        ob.animation_data.action = None          # the next bake starts from the same pose again
        ob.pose.bones["spine.001"].matrix = upright["spine.001"]
        bpy.context.view_layer.update()
        return float(np.median(ahead))

    leaning = baked_lean()
    ob.data.motion_matching_bone_map.use_reference_frame = True
    ob.data.motion_matching_bone_map.reference_frame = 0
    straight = baked_lean()
    print("head ahead of the hips (m): rest reference", leaning, "frame reference", straight)
    assert leaning - straight > 0.25, (leaning, straight)       # sin(35 deg) * 0.78 m = 0.45 m of lean
    assert abs(straight) < 0.12, straight


def test_another_actors_bvh_skeleton_is_retargeted(addon, world):
    """The CMU skeleton (LHipJoint, LowerBack, Neck1, ...) is mapped by name and baked onto."""
    db = world
    cmu = harness.import_clips_outside([harness.REPO_DIR / "data/mocap/cmu/16_11.bvh"])[0]
    found = addon.bridge.retarget.body_map(cmu)
    assert found["left_thigh"] == "LeftUpLeg" and found["right_shin"] == "RightLeg" and found["head"] == "Head"
    position, heading, r = start_of(addon, db, cmu)
    path_from(addon, "straight_walk", position, heading)
    bpy.context.scene.motion_matching.target = cmu
    bpy.ops.motion_matching.bake()
    result = addon.bridge.bake.result_for(cmu.animation_data.action.name)
    assert "retarget" in result.timings_s
    assert result.figures["path_error_mean_m"] <= goals.PATH_ERROR_MEAN_M, result.figures
    bones, values = keyed_bones(cmu)
    assert np.all(np.isfinite(values)) and "LHipJoint" not in bones    # unmapped: never keyed


def test_another_actor_under_the_capture_bone_names_is_retargeted_at_its_own_size(addon, world):
    """The capture's own rig with every bone 15% shorter (another actor of the same studio):
    not keyed as the capture's skeleton (its hips would stay at the capture's height, the
    legs stretched straight) but retargeted, walking with its hips 15% lower."""
    db = world
    toes = [db.bone_names[db.roles[s]] for s in ("left_toe", "right_toe")]
    hips_m, rigs = {}, {}
    for k in (1.0, 0.85):
        ob = harness.make_character(f"Actor {k:g}")
        ob.animation_data.action = None
        bpy.context.view_layer.objects.active = ob
        bpy.ops.object.mode_set(mode='EDIT')
        for bone in ob.data.edit_bones:
            bone.head, bone.tail = bone.head * k, bone.tail * k
        bpy.ops.object.mode_set(mode='OBJECT')
        rigs[k] = addon.bridge.target.uses_capture_skeleton(ob, db)
        harness.suite_path(addon, "straight_walk", ob)
        bpy.context.scene.motion_matching.target = ob
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
        heads, tips = harness.read_back(ob, ob.animation_data.action, db.bone_names, toes)
        hips_m[k] = float(np.median(heads[FPS:, db.roles["hips"], 2]))
        assert abs(tips[..., 2].min()) < 0.01 and addon.core.metrics.foot_sliding(tips, FPS) <= 0.05, k
    assert rigs == {1.0: True, 0.85: False}, rigs
    assert hips_m[0.85] / hips_m[1.0] == pytest.approx(0.85, abs=0.02), hips_m


def _bake_fails(match):
    before = scene_snapshot()
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.motion_matching.bake()
    assert scene_snapshot() == before


def test_bad_targets_and_maps_say_what_is_wrong_and_leave_the_scene_unchanged(addon, world):
    db = world
    settings = bpy.context.scene.motion_matching
    rig = add_metarig("BadMap", location=(-3.0, 0.0, 0.0))
    position, heading, _ = start_of(addon, db, rig)
    path_from(addon, "straight_walk", position, heading)
    settings.target = rig
    bone_map = rig.data.motion_matching_bone_map
    # A map naming a bone that no longer exists.
    bone_map.left_foot = "foot_gone.L"
    _bake_fails(r"no such bone.*Bone Map")
    # One bone for two roles.
    bone_map.left_foot = "foot.L"
    bone_map.left_toe = "foot.L"
    _bake_fails(r"two roles.*Bone Map")
    bone_map.left_foot = bone_map.left_toe = ""
    # A chain out of order: the shin mapped to a bone that is not below the thigh.
    bone_map.left_shin = "pelvis.L"
    _bake_fails(r"not below.*Bone Map")
    bone_map.left_shin = ""
    # A degenerate (zero-length) chain: the shin starting where the thigh starts.
    flat = add_metarig("Degenerate", location=(-3.0, 0.0, 0.0))
    bpy.context.view_layer.objects.active = flat
    bpy.ops.object.mode_set(mode='EDIT')
    shin = flat.data.edit_bones["shin.L"]
    shin.use_connect = False
    shin.head = flat.data.edit_bones["thigh.L"].head.copy()
    bpy.ops.object.mode_set(mode='OBJECT')
    settings.target = flat
    _bake_fails(r"degenerate.*Bone Map")
    settings.target = rig
    # Legs that cannot be mapped: renamed beyond recognition.
    for b in ("thigh.L", "shin.L", "foot.L"):
        rig.data.bones[b].name = "limb_" + b.replace(".", "_x")
    _bake_fails(r"Left Thigh.*Bone Map")
    # Not a humanoid at all.
    bpy.ops.object.armature_add()
    single = bpy.context.object
    settings.target = single
    _bake_fails(r"humanoid")


# CMU's clip renamed to BVH's classic layout (other CMU conversions): LeftCollar and
# RightCollar hang off the chest beside the neck, LeftShoulder is the upper arm.
CMU_COLLAR_LAYOUT = {f"{s}{old}": f"{s}{new}" for s in ("Left", "Right") for old, new in (
    ("Shoulder", "Collar"), ("Arm", "Shoulder"), ("ForeArm", "Elbow"), ("Hand", "Wrist"), ("UpLeg", "Hip"),
    ("Leg", "Knee"), ("Foot", "Ankle"), ("ToeBase", "Toe"))}
CMU_COLLAR_LAYOUT["Spine1"] = "Chest"
TOE_ON_FLOOR_M = 0.025          # the lower toe tip of a walking frame, at most this above the floor
                                # (median: the capture's own toes roll up to 5 cm off it at heel strike)
TOE_SLIDING_M_S = 0.05          # toe sliding read back (core.metrics.foot_sliding), at most


def test_a_cmu_skeleton_whose_clavicles_hang_beside_the_neck_is_baked_onto(addon, world, tmp_path):
    """The chest is the spine bone the neck and both clavicles hang from, never a clavicle
    (before: "Head 'Head' is not below Chest (top of spine) 'LeftCollar'"), and the rig walks."""
    import re
    text = (harness.REPO_DIR / "data/mocap/cmu/16_11.bvh").read_text()
    text = re.sub(r"\b(ROOT|JOINT) (\w+)", lambda m: f"{m.group(1)} {CMU_COLLAR_LAYOUT.get(m.group(2), m.group(2))}",
                  text)
    (tmp_path / "16_11_collar.bvh").write_text(text)
    cmu = harness.import_clips_outside([tmp_path / "16_11_collar.bvh"])[0]
    found = addon.bridge.retarget.body_map(cmu)
    assert (found["chest"], found["head"]) == ("Chest", "Head"), found
    assert [found[f"left_{p}"] for p in ("clavicle", "upperarm", "forearm", "hand", "thigh", "shin", "foot", "toe")] \
        == ["LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe"]
    position, heading, r = start_of(addon, world, cmu)
    path_from(addon, "straight_walk", position, heading)
    bpy.context.scene.motion_matching.target = cmu
    assert bpy.ops.motion_matching.bake() == {'FINISHED'}
    action = cmu.animation_data.action
    result = addon.bridge.bake.result_for(action.name)
    heads, tips = harness.read_back(cmu, action, ["Hips", "Head"], ["LeftToe", "RightToe"])
    metrics = addon.core.metrics
    error = metrics.distance_to_polyline(heads[FPS:, 0, :2], result.path.points)
    assert error.mean() <= goals.PATH_ERROR_MEAN_M and error.max() <= goals.PATH_ERROR_MAX_M, error
    # Toes: the lower of the two on the floor (as high as in the rig's rest) while walking,
    # never into it, planted without sliding.
    floor = float(r.reference_toe_height.mean())
    floor = floor if 0.0 <= floor <= addon.core.retarget.STANDS_ON_FLOOR_BELOW_M else 0.0
    lowest = tips[FPS:, :, 2].min(axis=1) - floor
    sliding = metrics.foot_sliding(tips[FPS:], FPS)
    print("cmu collar layout", {"path_error_mean_m": error.mean(), "sliding_m_s": sliding,
                                "lower_toe_median_m": np.median(lowest), "lower_toe_min_m": lowest.min()})
    assert np.median(lowest) <= TOE_ON_FLOOR_M and lowest.min() > -0.01, (np.median(lowest), lowest.min())
    assert sliding <= TOE_SLIDING_M_S, sliding
    assert np.median(heads[FPS:, 1, 2] - heads[FPS:, 0, 2]) > 0.4      # the head stays above the hips


def test_a_rigify_rig_takes_its_deformation_bones_in_the_bone_map_and_keys_their_controls(addon, world):
    """Item 7 of issue 24: a Rigify rig's Bone Map offers every bone; a DEF- or ORG- bone
    picked there keys the control that drives it (before: "the armature has no such bone"),
    and a bone no keyed control drives is refused, saying what the map takes."""
    db = world
    rig = harness.make_rigify_rig("RigifyByDEF", location=(3.0, 3.0, 0.0))
    main = importlib.import_module(addon.__name__ + ".panels.main")
    bone_map = rig.data.motion_matching_bone_map
    picked = {"left_thigh": "DEF-thigh.L", "right_shin": "DEF-shin.R.001", "chest": "ORG-spine.003",
              "left_hand": "DEF-hand.L", "head": "DEF-spine.006"}
    for role, bone in picked.items():
        setattr(bone_map, role, bone)
    rows, status = main.bone_map_rows(rig)
    keys = {role: bone for role, _, bone in rows}
    assert {role: keys[role] for role in picked} == {"left_thigh": "thigh_fk.L", "right_shin": "shin_fk.R",
                                                     "chest": "chest", "left_hand": "hand_fk.L", "head": "head"}
    assert "DEF-" in status, status
    position, heading, _ = start_of(addon, db, rig)
    path_from(addon, "straight_walk", position, heading)
    settings = bpy.context.scene.motion_matching
    settings.target = rig
    assert bpy.ops.motion_matching.bake() == {'FINISHED'}
    bones, values = keyed_bones(rig)
    assert {"torso", "thigh_fk.L", "shin_fk.R", "chest", "hand_fk.L", "head"} <= bones, bones
    assert not any(b.startswith(("DEF-", "ORG-")) for b in bones) and np.all(np.isfinite(values))
    action = rig.animation_data.action
    result = addon.bridge.bake.result_for(action.name)
    assert result.figures["path_error_mean_m"] <= goals.PATH_ERROR_MEAN_M, result.figures
    _, tips = harness.read_back(rig, action, [], ["DEF-toe.L", "DEF-toe.R"])
    assert addon.core.metrics.foot_sliding(tips[FPS:], FPS) <= TOE_SLIDING_M_S
    bone_map.left_thigh = "thigh_ik.L"                    # the IK control: the bake keys FK
    _bake_fails(r"Rigify rig.*control.*DEF- or ORG-.*Bone Map")
    for role in picked:
        setattr(bone_map, role, "")
