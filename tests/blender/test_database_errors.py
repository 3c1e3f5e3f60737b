"""Bad inputs to import and build: a clear error, and the scene as it was."""


import bpy
import pytest

from conftest import ACCAD_DIR, CMU_CLIP, import_clips, scene_snapshot

WALK = ACCAD_DIR / "Male2_B9_WalkTurnLeft90.bvh"


def build_fails(match):
    before = scene_snapshot()
    key = bpy.context.scene.motion_matching.database_key
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.motion_matching.build_database()
    assert scene_snapshot() == before
    assert bpy.context.scene.motion_matching.database_key == key


def select(*obs):
    bpy.ops.object.select_all(action='DESELECT')
    for ob in obs:
        ob.select_set(True)


def test_cmu_clip_imports_at_adult_height_and_builds(scene, addon):
    obs = import_clips([CMU_CLIP])
    ob = obs["16_11"]
    assert ob["motion_matching_unit"] == "CMU units"
    assert ob["motion_matching_fps"] == pytest.approx(120.0, rel=1e-3)
    scene.frame_set(1)
    hips_z = (ob.matrix_world @ ob.pose.bones["Hips"].head).z
    assert 0.9 <= hips_z <= 1.1
    bpy.ops.motion_matching.build_database()
    db = addon.bridge.store.get(scene.motion_matching.database_key)
    # 534 frames at 120 Hz = 4.44 s -> 134 frames at 30 Hz, 30 of them without a future.
    assert db.candidate_count == 2 * (134 - 30)
    assert db.bone_names[db.roles["left_toe"]] == "LeftToeBase"


def test_manual_scale_overrides_detection(scene):
    obs = import_clips([WALK], scale=0.02)
    ob = next(iter(obs.values()))
    scene.frame_set(1)
    assert 1.7 < (ob.matrix_world @ ob.pose.bones["Hips"].head).z < 2.0


def test_manual_frame_rate_overrides_the_file(scene, addon):
    bpy.ops.motion_matching.import_mocap(filepath=str(WALK), fps_mode='MANUAL', fps=60.0)
    ob = bpy.data.objects["Male2_B9_WalkTurnLeft90"]
    assert ob["motion_matching_fps"] == 60.0
    bpy.ops.motion_matching.build_database()
    db = addon.bridge.store.get(scene.motion_matching.database_key)
    # 152 frames at 60 Hz last 2.52 s: 76 frames at 30 Hz, 46 of them candidates (x2 mirrored).
    assert db.candidate_count == 2 * 46


def test_missing_role(scene):
    obs = import_clips([WALK])
    ob = next(iter(obs.values()))
    ob.data.bones["LeftToeBase"].name = "Piggy"
    select(ob)
    build_fails("No bone for role 'left_toe' \\(tried names like lefttoebase")
    scene.motion_matching.bone_left_toe = "Piggy"
    bpy.ops.motion_matching.build_database()  # the override fixes it
    assert scene.motion_matching.database_key


def test_unusable_cache_directory_warns_and_builds_in_memory(scene, addon, tmp_path, capsys):
    """A cache 'directory' that is a file (root ignores permission bits, so a read-only
    directory cannot be simulated here) or that cannot be written: a warning, no crash."""
    import_clips([WALK])
    prefs = bpy.context.preferences.addons[addon.__name__].preferences
    blocker = tmp_path / "not_a_directory"
    blocker.write_text("a file where the cache directory should be")
    before = scene_snapshot()
    prefs.cache_directory = str(blocker)
    try:
        addon.bridge.store.clear()
        assert bpy.ops.motion_matching.build_database() == {'FINISHED'}
        out = capsys.readouterr().out
        assert "Warning: Database built, but the cache directory cannot be used" in out
        assert addon.bridge.store.get(scene.motion_matching.database_key) is not None
        assert scene_snapshot() == before
        prefs.cache_directory = str(blocker / "sub")   # below a file: makedirs fails too
        addon.bridge.store.clear()
        assert bpy.ops.motion_matching.build_database() == {'FINISHED'}
    finally:
        prefs.cache_directory = ""


def test_manual_frame_rate_imports_a_file_with_a_wrong_frame_time(scene, tmp_path):
    """Frame Time: 500 is refused (test_bad_inputs.py); with the rate set by hand it imports."""
    path = tmp_path / "Slow.bvh"
    path.write_text(WALK.read_text().replace("Frame Time:\t0.0333333", "Frame Time: 500"))
    assert "Frame Time: 500" in path.read_text()
    with pytest.raises(RuntimeError, match="frame time of 500 s"):
        bpy.ops.motion_matching.import_mocap(filepath=str(path))
    assert bpy.ops.motion_matching.import_mocap(filepath=str(path), fps_mode='MANUAL', fps=30.0) == {'FINISHED'}
    assert bpy.data.objects["Slow"]["motion_matching_fps"] == 30.0
