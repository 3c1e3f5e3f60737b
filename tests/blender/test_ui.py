"""Sidebar panels, viewport overlay and the headless batch command (issue: animator's workflow).

Panels are drawn in every state in two ways:
* in this process through `CheckedLayout`, a stand-in UILayout that fails the test on an
  unknown property, operator (or operator property) or icon, which Blender only prints;
* in a subprocess into a real `bpy.types.UILayout` from
  `WindowManager.popover_begin__internal` (the only layout reachable headless), checking
  Blender's own "property not found" / "unknown operator" messages. It runs apart because
  such popovers can never be freed headless (`popover_end__internal` and `template_list`
  crash; the panels use neither), which would end every test run with a leak report.
"""

import importlib
import importlib.util
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from conftest import ACCAD_DIR, REPO_DIR, grease_pencils, import_clips  # noqa: E402

THREE_CLIPS = [ACCAD_DIR / f for f in ("Male2_B3_Walk.bvh", "Male2_B9_WalkTurnLeft90.bvh",
                                       "Male2_B12_WalkTurnRight90.bvh")]
BATCH = REPO_DIR / "tools" / "batch_bake.py"
PANEL_NAMES = ("MOTION_MATCHING_PT_main", "MOTION_MATCHING_PT_database", "MOTION_MATCHING_PT_database_settings",
               "MOTION_MATCHING_PT_database_bones", "MOTION_MATCHING_PT_pace", "MOTION_MATCHING_PT_path",
               "MOTION_MATCHING_PT_path_marks", "MOTION_MATCHING_PT_bake", "MOTION_MATCHING_PT_bake_advanced",
               "MOTION_MATCHING_PT_bake_bones", "MOTION_MATCHING_PT_results")


@pytest.fixture
def ui(addon):
    class Modules:
        main = importlib.import_module(addon.__name__ + ".panels.main")
        overlay = importlib.import_module(addon.__name__ + ".panels.overlay")
        store = importlib.import_module(addon.__name__ + ".bridge.store")
    return Modules


# --- helpers ------------------------------------------------------------------------------

ICONS = {item.identifier for item in bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items}


class CheckedOperatorProperties:
    def __init__(self, idname):
        module, name = idname.split(".")
        object.__setattr__(self, "_rna", getattr(getattr(bpy.ops, module), name).get_rna_type())

    def __setattr__(self, name, value):
        assert name in self._rna.properties, f"operator {self._rna.identifier} has no property '{name}'"


class CheckedLayout:
    """Records what a panel draws and fails on anything Blender would draw as an error."""

    def __init__(self, log=None):
        self.log = [] if log is None else log
        self.active = self.enabled = self.alert = True
        self.use_property_split = self.use_property_decorate = False
        self.scale_x = self.scale_y = 1.0
        self.alignment = 'EXPAND'

    def _sub(self, *args, **kwargs):
        return CheckedLayout(self.log)

    row = column = box = split = grid_flow = column_flow = _sub

    def separator(self, **kwargs):
        pass

    def _icon(self, kwargs):
        icon = kwargs.get("icon", 'NONE')
        assert icon in ICONS, f"unknown icon '{icon}'"

    def label(self, *, text="", icon='NONE', **kwargs):
        assert isinstance(text, str), text
        self._icon({"icon": icon})
        self.log.append(("label", text))

    def prop(self, data, prop, **kwargs):
        assert prop in data.bl_rna.properties, f"{data.bl_rna.identifier} has no property '{prop}'"
        self._icon(kwargs)
        self.log.append(("prop", prop))

    def prop_search(self, data, prop, search_data, search_prop, **kwargs):
        assert prop in data.bl_rna.properties, f"{data.bl_rna.identifier} has no property '{prop}'"
        assert search_prop in search_data.bl_rna.properties, search_prop
        self.log.append(("prop", prop))

    def operator(self, idname, **kwargs):
        module, name = idname.split(".")
        assert name in dir(getattr(bpy.ops, module)), f"unknown operator '{idname}'"
        self._icon(kwargs)
        self.log.append(("operator", idname))
        return CheckedOperatorProperties(idname)


class FakePanel:
    def __init__(self, layout):
        self.layout = layout


def draw_all_panels():
    """Draw every panel through a CheckedLayout; returns the draw log."""
    context = bpy.context
    log = []
    for name in PANEL_NAMES:
        cls = getattr(bpy.types, name)
        if hasattr(cls, "poll") and not cls.poll(context):
            continue
        cls.draw(FakePanel(CheckedLayout(log)), context)
    return log


def gp_path(scene, points, times=None, name="Path"):
    data = grease_pencils().new(name)
    ob = bpy.data.objects.new(name, data)
    scene.collection.objects.link(ob)
    drawing = data.layers.new("Lines").frames.new(scene.frame_current).drawing
    if len(points):
        drawing.add_strokes([len(points)])
        drawing.set_types(type='POLY', indices=[0])
        drawing.attributes["position"].data.foreach_set("vector", np.asarray(points, np.float32).ravel())
        if times is not None:
            drawing.attributes.new("delta_time", 'FLOAT', 'POINT').data.foreach_set(
                "value", np.asarray(times, np.float32))
    scene.motion_matching.path = ob
    return ob


def straight(length=4.0, step=0.1):
    x = np.arange(0.0, length + 1e-9, step)
    return np.c_[x, np.zeros_like(x), np.zeros_like(x)]


def build_database(paths=THREE_CLIPS):
    obs = import_clips(paths)
    bpy.ops.object.select_all(action='DESELECT')
    bpy.ops.motion_matching.build_database()
    return obs


# --- registration ---------------------------------------------------------------------

def test_every_panel_is_registered_in_the_motion_tab(ui):
    assert {cls.__name__ for cls in ui.main.classes} == set(PANEL_NAMES)
    for name in PANEL_NAMES:
        cls = getattr(bpy.types, name)
        assert cls.bl_space_type == 'VIEW_3D' and cls.bl_region_type == 'UI' and cls.bl_category == "Motion"
        if name != "MOTION_MATCHING_PT_main":
            assert cls.bl_parent_id in PANEL_NAMES
    labels = {getattr(bpy.types, n).bl_label for n in PANEL_NAMES}
    assert {"Database", "Pace Network", "Path", "Bake", "Results"} <= labels


def test_panels_and_draw_handler_unregister_and_register_again(addon, ui):
    handle = ui.overlay._handle
    assert handle is not None
    addon.unregister()
    try:
        assert ui.overlay._handle is None
        assert not any(hasattr(bpy.types, name) for name in PANEL_NAMES)
        with pytest.raises(ValueError, match="already removed"):       # really removed
            bpy.types.SpaceView3D.draw_handler_remove(handle, 'WINDOW')
    finally:
        addon.register()
    assert ui.overlay._handle is not None and ui.overlay._handle is not handle
    assert all(hasattr(bpy.types, name) for name in PANEL_NAMES)


# --- panels in every state --------------------------------------------------------------

def test_panels_draw_in_an_empty_scene(scene, ui):
    log = draw_all_panels()
    labels = [text for kind, text in log if kind == "label"]
    assert "No clips: import BVH motion capture" in labels
    assert any(text.startswith("Not built") for text in labels)
    assert "No bake yet" in labels and "Shipped network" in labels
    assert ("operator", "motion_matching.bake") in log and ("operator", "motion_matching.import_mocap") in log
    for prop in ("source_collection", "bone_hips", "weight_foot_position", "use_mirror", "database_fps",
                 "path", "speed_mode", "speed", "drawn_speed_scale", "target", "frame_start", "direction_mode",
                 "trajectory_mode", "use_foot_locking", "search_interval", "blend_range", "transition_margin",
                 "inertialize_halflife", "max_correction_speed", "max_correction_turn", "max_duration"):
        assert ("prop", prop) in log, prop


def test_panels_draw_with_a_database_path_target_and_results(scene, ui):
    obs = build_database()
    draw_all_panels()
    settings = scene.motion_matching
    settings.target = obs["Male2_B3_Walk"]
    gp_path(scene, straight(), times=np.arange(len(straight())) * 0.1 / 1.4)
    settings.result_action, settings.result_frames = "Baked", 240
    settings.result_path_error_mean, settings.result_path_error_max = 0.051, 0.2
    settings.result_arrived, settings.result_end_reason = False, 'walked_past_end'
    log = draw_all_panels()
    labels = [text for kind, text in log if kind == "label"]
    assert "Male2_B3_Walk" in labels
    assert "Arrived" in labels and "no: walked past the end" in labels
    assert any("4.0 m, drawn 1.4-1.4 m/s" in text for text in labels), labels
    assert not any("No target" in text or "No path" in text for text in labels)
    assert "mean 0.05 m, max 0.20 m" in labels


def test_panels_draw_with_a_broken_path_and_a_deleted_target(scene, ui):
    settings = scene.motion_matching
    gp_path(scene, [])                                       # a GP object without strokes
    armature = bpy.data.objects.new("Rig", bpy.data.armatures.new("Rig"))
    scene.collection.objects.link(armature)
    settings.target = armature                               # no bones, no action
    settings.database_key = "gone"                           # a database no longer in memory
    log = draw_all_panels()
    labels = [text for kind, text in log if kind == "label"]
    assert any("has no strokes" in text for text in labels)
    assert "The path cannot be followed (see Path)" in labels
    assert any("cached, loads on bake" in text for text in labels)
    bpy.data.objects.remove(armature)
    bpy.data.objects.remove(settings.path)
    assert settings.target is None and settings.path is None
    draw_all_panels()


REAL_LAYOUT_SCRIPT = """
import os, sys
from tools import batch_bake
batch_bake.isolate_user_resources()
import bpy, numpy as np
addon = batch_bake.enable_addon()
names, clips = sys.argv[2].split(","), sys.argv[3:]

class Panel:
    def __init__(self, layout):
        self.layout = layout

def draw_all(state):
    for name in names:
        layout = bpy.context.window_manager.popover_begin__internal(ui_units_x=20).layout
        getattr(bpy.types, name).draw(Panel(layout), bpy.context)
    print("drawn:", state, flush=True)

bpy.ops.wm.read_homefile(use_empty=True)
scene = bpy.context.scene
settings = scene.motion_matching
draw_all("empty")
for clip in clips:
    bpy.ops.motion_matching.import_mocap(filepath=clip)
for ob in bpy.context.selected_objects:
    ob.select_set(False)
bpy.ops.motion_matching.build_database()
draw_all("database")
settings.target = next(ob for ob in bpy.data.objects if ob.type == 'ARMATURE')
bpy.ops.motion_matching.add_path()
drawing = settings.path.data.layers[0].current_frame().drawing
drawing.add_strokes([41])
x = np.linspace(0.0, 4.0, 41)
drawing.attributes["position"].data.foreach_set("vector", np.c_[x, 0 * x, 0 * x].astype(np.float32).ravel())
settings.result_action, settings.result_frames = "Baked", 100
draw_all("ready")
drawing.remove_strokes()
bpy.data.objects.remove(settings.target)
draw_all("broken")
os._exit(0)          # skip the exit-time report of the popovers that cannot be freed headless
"""


def test_panels_draw_into_a_real_layout():
    result = subprocess.run([sys.executable, "-c", REAL_LAYOUT_SCRIPT, str(BATCH.parent), ",".join(PANEL_NAMES),
                             *map(str, THREE_CLIPS[:2])], capture_output=True, text=True, timeout=300,
                            env={k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"})
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-3000:]
    assert [line for line in result.stdout.splitlines() if line.startswith("drawn:")] == [
        "drawn: empty", "drawn: database", "drawn: ready", "drawn: broken"], output[-3000:]
    for problem in ("property not found", "unknown operator", "Traceback", "rna_ui", "Error:"):
        assert problem not in output, output[-3000:]


def test_clip_rows_list_the_source_armatures_with_frame_ranges(scene, ui, addon):
    obs = import_clips(THREE_CLIPS)
    rows, more = ui.main.clip_rows(scene)
    assert more == 0 and [name for name, _ in rows] == sorted(obs)
    for name, text in rows:
        header = addon.core.bvh.read_header(str(ACCAD_DIR / (name + ".bvh")))
        first, last, count = ui.main.clip_info(obs[name])
        assert first == 1 and count == last - first + 1
        assert abs(count - header.frame_count) <= 1             # importer: one frame per BVH frame
        assert text == f"1-{last} ({count} fr, {header.fps:g} fps)"
    rows, more = ui.main.clip_rows(scene, limit=2)
    assert len(rows) == 2 and more == 1


def test_database_and_pace_status(scene, ui):
    main = ui.main
    text, icon = main.database_state(scene)
    assert icon == 'ERROR' and "Build Database" in text
    build_database(THREE_CLIPS[:2])
    text, icon = main.database_state(scene)
    assert icon == 'CHECKMARK' and text.startswith("2 clips, ")
    key = scene.motion_matching.database_key
    db = ui.store._databases.pop(key)
    try:
        assert main.database_state(scene)[1] == 'FILE_CACHE'
    finally:
        ui.store._databases[key] = db
    assert main.pace_status(scene) == "Shipped network"
    scene[main.PACE_STATUS_PROP] = "Trained on 2 clips, loss 0.012"
    assert main.pace_status(scene) == "Trained on 2 clips, loss 0.012"


def test_bake_problems_and_result_rows(scene, ui):
    main = ui.main
    problems = main.bake_problems(scene)
    assert len(problems) == 3 and main.result_rows(scene) == []
    settings = scene.motion_matching
    settings.result_action, settings.result_frames = "Walk_Baked", 48
    settings.result_path_error_mean, settings.result_path_error_max = 0.0812, 0.31
    settings.result_foot_sliding, settings.result_transitions_per_second = 0.0123, 2.5
    settings.result_end_distance = 0.07
    scene.render.fps, scene.render.fps_base = 24, 1.0
    assert "Arrived" not in dict(main.result_rows(scene))     # a bake saved before the row existed
    settings.result_arrived, settings.result_end_reason = True, 'arrived'
    assert dict(main.result_rows(scene)) == {
        "Action": "Walk_Baked", "Length": "48 frames (2.0 s)", "Path Error": "mean 0.08 m, max 0.31 m",
        "Foot Sliding": "1.2 cm/s", "Transitions": "2.50 per second", "End Distance": "0.07 m", "Arrived": "yes"}
    settings.result_arrived, settings.result_end_reason, settings.result_end_distance = False, 'cap', 4.8
    rows = dict(main.result_rows(scene))
    assert rows["Arrived"] == "no: stopped at the Max Length cap" and rows["End Distance"] == "4.80 m"


# --- overlay ------------------------------------------------------------------------------

def test_overlay_geometry_of_path_and_target(scene, ui, addon):
    overlay = ui.overlay
    assert overlay.overlay_geometry(scene) == {}
    obs = import_clips(THREE_CLIPS[:1])
    target = next(iter(obs.values()))
    target.location = (2.0, 1.0, 0.0)
    target.rotation_euler = (0.0, 0.0, math.radians(30.0))
    settings = scene.motion_matching
    settings.target, settings.frame_start = target, 10
    path_ob = gp_path(scene, straight() + [0.0, 0.0, 0.3])       # drawn above the floor
    bpy.context.view_layer.update()

    geometry = overlay.overlay_geometry(scene)
    path = addon.bridge.bake.path_as_baked(path_ob, addon.bridge.request.from_scene(scene))
    assert geometry["path"].shape == (len(path.points), 3) and geometry["path"].dtype == np.float32
    assert np.allclose(geometry["path"][:, :2], path.points, atol=1e-5) and np.all(geometry["path"][:, 2] == 0)
    assert np.allclose(geometry["path_ends"], [(0, 0, 0), (4, 0, 0)], atol=1e-3)

    # the start is the hips' ground position at frame_start, as Blender poses it
    scene.frame_set(10)
    hips = target.matrix_world @ target.pose.bones["Hips"].head
    left = target.matrix_world @ target.pose.bones["LeftUpLeg"].head
    right = target.matrix_world @ target.pose.bones["RightUpLeg"].head
    scene.frame_set(1)
    assert np.allclose(geometry["start"], [(hips.x, hips.y, 0.0)], atol=1e-4)
    across = np.array(right - left)[:2]
    forward = np.array([-across[1], across[0]]) / np.linalg.norm(across)
    tip = geometry["start_heading"][1] - geometry["start_heading"][0]
    assert np.allclose(tip[:2], overlay.HEADING_LENGTH_M * forward, atol=1e-4) and tip[2] == 0
    assert "baked" not in geometry                                  # nothing baked yet (tests/blender/test_bake.py)


def test_overlay_path_cache_follows_edits(scene, ui, addon):
    overlay = addon.bridge.preview
    ob = gp_path(scene, straight())
    first, error = overlay.cached_path(scene)
    assert error is None and overlay.cached_path(scene)[0] is first         # cached
    drawing = ob.data.layers[0].current_frame().drawing
    moved = straight(6.0, 0.15)
    drawing.resize_strokes([len(moved)], indices=[0])
    drawing.attributes["position"].data.foreach_set("vector", moved.astype(np.float32).ravel())
    second, _ = overlay.cached_path(scene)
    assert second is not first and second.length == pytest.approx(6.0, abs=0.01)
    scene.motion_matching.speed_mode, scene.motion_matching.speed = 'CONSTANT', 2.0
    third, _ = overlay.cached_path(scene)
    cruise = third.arclength < third.length - 2.0            # before the arrival taper
    assert third is not second and np.allclose(third.speed[cruise], 2.0) and third.speed[-1] < 0.1
    ob.location.x = 1.0
    bpy.context.view_layer.update()
    assert overlay.cached_path(scene)[0].points[0][0] == pytest.approx(1.0, abs=1e-3)
    drawing.remove_strokes()                                                # now broken
    path, error = overlay.cached_path(scene)
    assert path is None and "has no strokes" in error
    assert "path" not in ui.overlay.overlay_geometry(scene)


def test_draw_callback_never_raises_and_reports_once(scene, ui, capsys):
    overlay = ui.overlay
    gp_path(scene, straight())
    overlay._reported.clear()
    overlay._draw_callback()                                 # overlay off: nothing happens
    assert capsys.readouterr().out == ""
    scene.motion_matching.show_overlay = True
    overlay._draw_callback()                                 # gpu drawing raises in background mode
    overlay._draw_callback()
    out = capsys.readouterr().out
    assert out.count("Motion Matching overlay:") == 1 and "shown once" in out
    overlay._reported.clear()


# --- the batch command ------------------------------------------------------------------------

def run_batch(*args, timeout=600):
    env = dict(os.environ)
    env.pop("BLENDER_USER_RESOURCES", None)                  # the command isolates its own
    return subprocess.run([sys.executable, str(BATCH), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=str(REPO_DIR))


S_PATH = {"points": [[x, 1.2 * math.sin(x / 1.5), 0.0] for x in np.arange(0.0, 6.01, 0.1)]}
S_PATH["times"] = list(np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(np.array(S_PATH["points"]), axis=0), axis=1))]
                       / 1.3)


def test_batch_bake_writes_a_blend_whose_action_reads_back(scene, tmp_path):
    path_file = tmp_path / "s_path.json"
    path_file.write_text(json.dumps(S_PATH))
    output = tmp_path / "out" / "baked.blend"
    result = run_batch("--bvh", *THREE_CLIPS, "--path", path_file, "--output", output,
                       "--direction-mode", "TANGENT")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert output.is_file()
    assert "path error" in result.stdout and "foot sliding" in result.stdout

    bpy.ops.wm.open_mainfile(filepath=str(output))
    scene = bpy.context.scene
    settings = scene.motion_matching
    character = bpy.data.objects["Character"]
    assert settings.target == character and settings.path.type == 'GREASEPENCIL'
    action = character.animation_data.action
    assert action.name == settings.result_action and action.name.startswith("Character")
    bag = action.layers[0].strips[0].channelbag(character.animation_data.action_slot)
    hips = 'pose.bones["Hips"].location'
    curves = {(fc.data_path, fc.array_index): fc for fc in bag.fcurves}
    assert (hips, 0) in curves and len(bag.fcurves) > 3 * 19
    counts = {len(fc.keyframe_points) for fc in bag.fcurves}
    assert counts == {settings.result_frames} and settings.result_frames > 2 * scene.render.fps
    assert (scene.frame_start, scene.frame_end) == (1, settings.result_frames)
    # the clip the character was copied from keeps its own motion
    assert bpy.data.objects["Male2_B3_Walk"].animation_data.action != action
    # the hips follow the path from its start to near its end
    points = np.array(S_PATH["points"])
    track = []
    for frame in (scene.frame_start, (scene.frame_start + scene.frame_end) // 2, scene.frame_end):
        scene.frame_set(frame)
        track.append(np.array(character.matrix_world @ character.pose.bones["Hips"].head)[:2])
    distance = [np.min(np.linalg.norm(points[:, :2] - p, axis=1)) for p in track]
    assert np.linalg.norm(track[0] - points[0, :2]) < 0.3, track
    assert max(distance) < 0.5, distance
    assert np.linalg.norm(track[-1] - points[-1, :2]) < 1.0, track


def test_batch_bake_reads_a_curve_from_a_blend(scene, tmp_path):
    cu = bpy.data.curves.new("Route", type='CURVE')
    spline = cu.splines.new('POLY')
    spline.points.add(2)
    spline.points.foreach_set("co", np.array([(0, 0, 0, 1), (3, 0, 0, 1), (5, 2, 0, 1)], np.float32).ravel())
    scene.collection.objects.link(bpy.data.objects.new("Route", cu))
    scene.collection.objects.link(bpy.data.objects.new("Empty", None))
    source = tmp_path / "route.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(source), copy=True)
    output = tmp_path / "route_baked.blend"
    result = run_batch("--bvh", *THREE_CLIPS[:2], "--path", source, "--output", output,
                       "--speed-mode", "CONSTANT", "--speed", "1.3", "--direction-mode", "TANGENT",
                       "--trajectory-mode", "DIRECT", "--frame-start", "5", "--fps", "30")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "path 'Route': 5.83 m, constant 1.3 m/s" in result.stdout
    bpy.ops.wm.open_mainfile(filepath=str(output))
    settings = bpy.context.scene.motion_matching
    assert settings.path.name == "Route" and "Empty" not in bpy.data.objects
    assert settings.frame_start == 5 and settings.trajectory_mode == 'DIRECT' and settings.speed == pytest.approx(1.3)
    assert bpy.context.scene.render.fps == 30
    action = bpy.data.objects["Character"].animation_data.action
    # baked from frame 5 on; the copied clip's keys before Frame Start stay (the bake continues them)
    hips = next(fc for fc in action.layers[0].strips[0].channelbags[0].fcurves
                if fc.data_path == 'pose.bones["Hips"].location' and fc.array_index == 0)
    frames = [k.co[0] for k in hips.keyframe_points]
    assert action.frame_range[0] == 1 and frames[:5] == [1.0, 2.0, 3.0, 4.0, 5.0]


def test_batch_path_file_formats(tmp_path):
    spec = importlib.util.spec_from_file_location("batch_bake_under_test", BATCH)
    batch = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(batch)                          # plain Python: no bpy needed to read files
    csv_file = tmp_path / "p.csv"
    csv_file.write_text("# drawn route\n0,0\n1,0.5\n2,1\n")
    assert batch.read_points_file(str(csv_file)) == ([[0, 0, 0], [1, 0.5, 0], [2, 1, 0]], None)
    csv_file.write_text("t;x;y\n0;0;0\n0.5;1;0\n1;2;0\n")
    assert batch.read_points_file(str(csv_file)) == ([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [0, 0.5, 1])
    csv_file.write_text("0,0,0.1,0\n1,0,0.1,0.7\n")
    assert batch.read_points_file(str(csv_file)) == ([[0, 0, 0.1], [1, 0, 0.1]], [0, 0.7])
    json_file = tmp_path / "p.json"
    json_file.write_text("[[0, 0, 1], [2, 0, 1]]")
    assert batch.read_points_file(str(json_file)) == ([[0, 0, 1], [2, 0, 1]], None)
    for text, message in (('{"pts": []}', "needs a \"points\" list"), ("[[0, 0], [1]]", r"point 2 must be"),
                          ('[[0, 0], [1, "a"]]', "is not a number"), ("[[0, 0]]", "at least 2"),
                          ('{"points": [[0,0],[1,0]], "times": [0]}', "1 times for 2 points")):
        json_file.write_text(text)
        with pytest.raises(batch.BatchError, match=message):
            batch.read_points_file(str(json_file))
    demo = batch.read_points_file(batch.DEMO_PATH)
    points, times = np.array(demo[0]), np.array(demo[1])
    length = np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1))
    assert 12.0 <= length <= 15.0 and length / times[-1] == pytest.approx(1.4, abs=0.05)
    assert np.ptp(points[:, 1]) > 2.0                                        # an S, not a line
    assert batch.bvh_files([str(ACCAD_DIR)]) == sorted(str(p) for p in ACCAD_DIR.glob("*.bvh"))
