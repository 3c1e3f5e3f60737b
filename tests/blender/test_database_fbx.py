"""One database from clips whose rest poses differ: BVH clips of one skeleton, each
exported to FBX on its own and imported back with Blender's FBX importer (their rests
come back with other orientations, BLENDER_NOTES 7.2), converted to the first clip's
skeleton by core.retarget; clips of another hierarchy keep the clear error."""

import os

import bpy
import numpy as np
import pytest

from devkit import goals, harness, path_suite
from conftest import ACCAD_DIR, scene_snapshot

CLIPS = ("Male2_A1_Stand.bvh", "Male2_B3_Walk.bvh", "Male2_B9_WalkTurnLeft90.bvh")


def fbx_round_trip(addon, folder, clips=CLIPS):
    """The clips imported from BVH, each exported to FBX alone at its own frame rate,
    imported back into the database collection; returns the re-imported armatures. Blender's
    FBX importer sets the scene's frame rate to the file's, which the build would read as the
    clip's: it is kept on each armature (as Import Mocap keeps a BVH's) and the scene put
    back to the database's 30 fps."""
    obs = harness.import_clips_outside([ACCAD_DIR / f for f in clips])
    scene = bpy.context.scene
    fps_prop = addon.bridge.armature.SOURCE_FPS_PROP
    for ob in obs:
        bpy.ops.object.select_all(action='DESELECT')
        ob.select_set(True)
        bpy.context.view_layer.objects.active = ob
        start, end = ob.animation_data.action.frame_range
        scene.frame_start, scene.frame_end = int(start), int(end)
        scene.render.fps, scene.render.fps_base = int(round(float(ob[fps_prop]))), 1.0
        bpy.ops.export_scene.fbx(filepath=os.path.join(folder, ob.name + ".fbx"), use_selection=True,
                                 bake_anim=True, add_leaf_bones=False, bake_anim_use_all_actions=False,
                                 bake_anim_use_nla_strips=False)
    for ob in obs:
        bpy.data.objects.remove(ob)
    collection = addon.bridge.mocap.database_collection(scene, create=True)
    armatures = []
    for name in sorted(os.listdir(folder)):
        before = set(bpy.data.objects)
        bpy.ops.import_scene.fbx(filepath=os.path.join(folder, name))
        for ob in [o for o in bpy.data.objects if o not in before]:
            for coll in list(ob.users_collection):
                coll.objects.unlink(ob)
            if ob.type == 'ARMATURE':
                collection.objects.link(ob)
                ob[fps_prop] = scene.render.fps / scene.render.fps_base
                armatures.append(ob)
            else:
                bpy.data.objects.remove(ob)
    scene.render.fps, scene.render.fps_base = 30, 1.0
    bpy.ops.object.select_all(action='DESELECT')
    return armatures


def test_clips_back_from_fbx_build_one_database_and_bake(addon, scene, tmp_path):
    armatures = fbx_round_trip(addon, str(tmp_path))
    skeletons = [addon.bridge.armature.skeleton_of(ob) for ob in armatures]
    check = addon.core.skeleton.skeleton_difference
    assert any(check(skeletons[0], s) is not None for s in skeletons[1:])    # rests differ: refused before
    bpy.ops.motion_matching.build_database()
    db = harness.database(addon)
    assert len(db.clip_names) == 2 * len(CLIPS)
    speed = [np.linalg.norm(db.root_velocity[db.clip_starts[c]:db.clip_starts[c + 1]], axis=1).mean()
             for c in range(len(db.clip_names))]
    assert max(speed) > 0.3          # the walks walk (their motion survived the conversion)
    target = harness.make_character()
    target.animation_data_clear()
    for pb in target.pose.bones:
        pb.location, pb.rotation_euler, pb.rotation_quaternion = (0, 0, 0), (0, 0, 0), (1, 0, 0, 0)
    position, heading = harness.character_start(addon, target)
    points, times = path_suite.SUITE["straight_walk"]()
    harness.make_path(addon, path_suite.place(points, position, heading), times)
    scene.motion_matching.direction_mode = 'TANGENT'
    result = harness.bake(addon)
    assert result.figures["end_distance_m"] <= goals.END_DISTANCE_M, result.figures   # it finished the walk
    assert result.figures["path_error_mean_m"] < 0.15, result.figures


def test_clips_of_another_hierarchy_keep_the_clear_error(addon, scene, tmp_path):
    armatures = fbx_round_trip(addon, str(tmp_path))
    other = armatures[-1]
    bpy.context.view_layer.objects.active = other
    bpy.ops.object.mode_set(mode='EDIT')
    bones = other.data.edit_bones
    bones.remove(bones["LeftHand"])
    bpy.ops.object.mode_set(mode='OBJECT')
    bpy.ops.object.select_all(action='DESELECT')
    before = scene_snapshot()
    with pytest.raises(RuntimeError, match="another skeleton"):
        bpy.ops.motion_matching.build_database()
    assert scene_snapshot() == before


def _built_features(addon, convention):
    """(features (N, D), root velocity (N, 3), toe heights (N, 2), contacts (N, 2)) of a
    database of CLIPS, each clip as imported from BVH or, with `convention`, as another
    tool's FBX file imports it (harness.as_other_tools_import: Rx(90 deg) . S(0.01) on the
    object, bones and root motion in centimetres)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    for name in CLIPS:
        bpy.ops.motion_matching.import_mocap(filepath=str(ACCAD_DIR / name))
    if convention:
        for ob in addon.bridge.mocap.database_collection(bpy.context.scene).objects:
            harness.as_other_tools_import(ob)
    bpy.ops.object.select_all(action='DESELECT')
    bpy.ops.motion_matching.build_database()
    db = harness.database(addon)
    return db.features.copy(), db.root_velocity.copy(), db.toe_height.copy(), db.contacts.copy()


def test_clips_imported_rotated_and_scaled_give_the_features_of_the_clips_applied(addon, scene):
    """Clips as Mixamo, Maya or Unity FBX files import (rotated 90 deg about X, scale 0.01):
    the database's features, root motion, toe heights and contacts are the same, in metres
    and world axes, as those of the same clips as they stand in the world."""
    plain = _built_features(addon, convention=False)
    converted = _built_features(addon, convention=True)
    for a, b in zip(plain, converted):
        assert a.shape == b.shape
    assert np.abs(plain[0] - converted[0]).max() < 1e-3, np.abs(plain[0] - converted[0]).max()
    assert np.abs(plain[1] - converted[1]).max() < 1e-3
    assert np.abs(plain[2] - converted[2]).max() < 1e-3, np.abs(plain[2] - converted[2]).max()
    assert np.mean(plain[3] == converted[3]) > 0.99


TURNS = ("Male2_A1_Stand.bvh", "Male2_B3_Walk.bvh", "Male2_B9_WalkTurnLeft90.bvh", "Male2_B10_WalkTurnLeft45.bvh",
         "Male2_B14_WalkTurnRight45.bvh", "Male2_B16_WalkTurnChange.bvh")


@pytest.mark.parametrize("path_name", ["s_curve", "circle_r4"])
def test_a_database_of_fbx_round_tripped_clips_bakes_without_pops(addon, scene, tmp_path, path_name):
    """Walks and turns, each exported to FBX and imported back (every clip's bone rolls come
    back its own), baked along curves: no joint pops (largest acceleration relative to the
    hips within the limit). Each clip's bones converted onto the first clip's with the roll
    left to the shortest arc made transitions blend twists of up to a half turn, and a
    straightened captured knee bent backward under the foot lock."""
    fbx_round_trip(addon, str(tmp_path), TURNS)
    bpy.ops.motion_matching.build_database()
    target = harness.make_character()
    target.animation_data_clear()
    for pb in target.pose.bones:
        pb.location, pb.rotation_euler, pb.rotation_quaternion = (0, 0, 0), (0, 0, 0), (1, 0, 0, 0)
    scene.motion_matching.direction_mode = 'TANGENT'
    harness.suite_path(addon, path_name, target)
    figures = harness.bake(addon).figures
    assert figures["max_joint_acceleration_m_s2"] <= goals.MAX_JOINT_ACCELERATION_M_S2, figures
    assert figures["end_distance_m"] <= goals.END_DISTANCE_M, figures
