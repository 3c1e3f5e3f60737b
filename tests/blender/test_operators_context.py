"""Every operator driven headless through bpy.ops with context overrides, as a script or
another add-on would call them."""

import bpy
import numpy as np
import pytest

from devkit import harness
from conftest import ACCAD_DIR, HAS_TORCH

CLIPS = ["Male2_B3_Walk.bvh", "Male2_B9_WalkTurnLeft90.bvh", "Male2_B12_WalkTurnRight90.bvh",
         "Male2_B2_WalkToStand.bvh", "Male2_B1_StandToWalk.bvh", "Male2_A1_Stand.bvh"]


def test_whole_workflow_with_temp_override(scene, addon):
    files = [{"name": name} for name in CLIPS]
    with bpy.context.temp_override(scene=scene):
        assert bpy.ops.motion_matching.import_mocap(directory=str(ACCAD_DIR), files=files) == {'FINISHED'}
    clips = [ob for ob in bpy.data.objects if ob.type == 'ARMATURE']
    assert len(clips) == len(CLIPS)
    # Build from an explicit selection given through the override (not the collection).
    chosen = [ob for ob in clips if ob.name != "Male2_A1_Stand"]
    with bpy.context.temp_override(selected_objects=chosen, active_object=chosen[0]):
        assert bpy.ops.motion_matching.build_database() == {'FINISHED'}
    db = addon.bridge.store.get(scene.motion_matching.database_key)
    assert len(db.clip_names) == 2 * len(chosen)
    assert "Male2_A1_Stand" not in db.clip_names
    # Train a pace network on it (torch is in the test environment); 10 epochs, as 2 leave
    # its facing offsets noise (measured: the bake below then strays 0.16 m from the path).
    if HAS_TORCH:
        with bpy.context.temp_override(scene=scene):
            assert bpy.ops.motion_matching.train_pace_network(epochs=10) == {'FINISHED'}
        assert "trained" in scene.get("motion_matching_pace_status", "").lower()
    else:   # no torch for this Python (bpy 5.2.3): the operator says how to get it, the bake
        # below uses the shipped network
        with bpy.context.temp_override(scene=scene), pytest.raises(RuntimeError, match=r"-m pip install torch"):
            bpy.ops.motion_matching.train_pace_network(epochs=10)
        assert "shipped" in scene.get("motion_matching_pace_status", "").lower()
    # Add a path, draw a stroke into it, bake with the pace network onto a fresh rig.
    with bpy.context.temp_override(scene=scene):
        assert bpy.ops.motion_matching.add_path() == {'FINISHED'}
    path_ob = scene.motion_matching.path
    assert path_ob is not None and path_ob.type == 'GREASEPENCIL'
    target = harness.import_clips_outside([ACCAD_DIR / "Male2_A1_Stand.bvh"])[0]
    scene.motion_matching.target = target
    position, heading = harness.character_start(addon, target)
    points, times = harness.path_suite.straight(6.0, 1.4)
    addon.bridge.paths.write_stroke(path_ob, harness.path_suite.place(points, position, heading), times)
    scene.motion_matching.direction_mode = 'PACE'
    with bpy.context.temp_override(scene=scene, active_object=target, selected_objects=[target]):
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
    action = target.animation_data.action
    assert action.name == scene.motion_matching.result_action
    assert scene.motion_matching.result_frames > 100
    assert scene.motion_matching.result_path_error_mean < 0.15
    assert np.isfinite(scene.motion_matching.result_foot_sliding)
