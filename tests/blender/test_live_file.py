"""Issue 18, live re-bake across a saved file: a .blend saved with Live on goes on live
when it is opened again (the handlers are persistent), without baking at load when its
live result is that of the scene as saved, and baking at load when the result is stale."""

import bpy
import numpy as np

from devkit import directing as bench_directing, harness, path_suite

FPS = 24


def live_scene(addon):
    """(target, path object) of a fresh scene with Live on and its first live bake done."""
    harness.sample_scene(addon, FPS)
    target = harness.make_character()
    settings = bpy.context.scene.motion_matching
    settings.speed_mode = 'CONSTANT'
    ob = bench_directing.straight(addon, harness, target, 8.0)
    settings.live = True
    bpy.context.view_layer.update()                                  # the handler bakes
    assert target.animation_data.action.get(addon.bridge.live.LIVE_MARK)
    return target, ob


def reopened(path):
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    scene = bpy.context.scene
    return scene.motion_matching.target, scene.motion_matching.path


def test_a_file_saved_with_live_on_goes_on_live_when_opened(addon, tmp_path):
    live = addon.bridge.live
    target, _ = live_scene(addon)
    baked = target.animation_data.action.name
    addon.operators.live._session["running"] = True                 # a session the load ends
    target, ob = reopened(tmp_path / "live.blend")
    scene = bpy.context.scene
    assert scene.motion_matching.live and not addon.operators.live._session["running"]
    assert live.last_signature() == live.signature(scene) and "from the file" in live.status()[0]
    actions = set(bpy.data.actions.keys())
    bpy.context.scene.collection.objects.link(bpy.data.objects.new("Unrelated", None))
    bpy.context.view_layer.update()                                  # the handler runs: nothing it reads changed
    assert target.animation_data.action.name == baked and set(bpy.data.actions.keys()) == actions
    position, heading = harness.character_start(addon, target)
    x = np.linspace(8.0, 10.0, 41)
    addon.bridge.paths.write_stroke(ob, path_suite.place(np.c_[x, np.zeros_like(x)], position, heading))
    bpy.context.view_layer.update()                                  # the stroke changed: the handler bakes
    again = target.animation_data.action
    assert again.name != baked and again.get(live.LIVE_MARK) and baked not in bpy.data.actions
    scene.motion_matching.live = False


def test_a_stale_live_result_in_a_file_is_baked_again_when_opened(addon, tmp_path):
    live = addon.bridge.live
    target, _ = live_scene(addon)
    stale = target.animation_data.action
    stale[live.LIVE_KEY] = "0" * 16                                   # saved before its re-bake ran
    stale = stale.name
    target, _ = reopened(tmp_path / "stale.blend")
    fresh = target.animation_data.action
    assert fresh.name != stale and stale not in bpy.data.actions and fresh[live.LIVE_KEY] == live.key_digest(live.signature(bpy.context.scene))
    bpy.context.scene.motion_matching.live = False
