"""Bake along the path suite with the bundled ACCAD database; read the result back from
Blender (frame_set on the baked rig) and hold it to the bake issue's quality bar."""

import bpy
import numpy as np
import pytest

from devkit import goals, harness, path_suite
from conftest import scene_snapshot

FPS = goals.FPS
# (path, skip_s before path errors count, max path error allowed, mean facing error allowed):
# the limits the benchmark report holds the bake to (benchmarks/goals.py)
SUITE = goals.suite_limits(path_suite.SUITE)


@pytest.fixture(scope="module")
def world(addon):
    """Scene with the ACCAD database built and a 'Character' rig to bake onto."""
    db = harness.sample_scene(addon, FPS)
    return harness.make_character(), db


@pytest.fixture(autouse=True)
def standing_start(world):
    """Every test bakes from the target's own standing clip, whatever the test before it
    baked (a bake starts from the target's pose at Frame Start)."""
    target, _ = world
    ad = target.animation_data
    action, slot = ad.action, ad.action_slot
    yield
    if target.name in bpy.data.objects:
        ad.action, ad.action_slot = action, slot


def read_back(ob, action, db):
    """World hips (T, 3), toe tips (T, 2, 3), all heads (T, B, 3) and heading (T,), by frame_set."""
    names = db.bone_names
    toes = [names[db.roles[side]] for side in ("left_toe", "right_toe")]
    heads, tips = harness.read_back(ob, action, names, toes)
    i = db.roles
    across = heads[:, i["right_thigh"], :2] - heads[:, i["left_thigh"], :2]
    heading = np.arctan2(across[:, 0], -across[:, 1])
    return heads[:, i["hips"]], tips, heads, heading


@pytest.fixture
def without_foot_locking(world):
    settings = bpy.context.scene.motion_matching
    settings.use_foot_locking = False
    yield
    settings.use_foot_locking = True


@pytest.fixture(params=["TANGENT", "PACE"])
def direction_mode(request, world):
    """Bake with each facing model; the module's other tests use the tangent."""
    settings = bpy.context.scene.motion_matching
    settings.direction_mode = request.param
    yield request.param
    settings.direction_mode = 'TANGENT'


@pytest.mark.parametrize("name, skip_s, max_error, max_facing", SUITE)
def test_bake_follows_the_path_naturally(addon, world, name, skip_s, max_error, max_facing, direction_mode):
    target, db = world
    metrics = addon.core.metrics
    harness.suite_path(addon, name, target)
    bpy.ops.motion_matching.bake()
    action = target.animation_data.action
    assert action.name == bpy.context.scene.motion_matching.result_action
    path = addon.bridge.bake.result_for(action.name).path      # the path as baked
    hips, tips, heads, heading = read_back(target, action, db)
    skip = int(skip_s * FPS)
    error = metrics.distance_to_polyline(hips[:, :2], path.points)
    assert error[skip:].mean() <= goals.PATH_ERROR_MEAN_M, (name, error[skip:].mean())
    assert error[skip:].max() <= max_error, (name, error[skip:].max())
    assert np.linalg.norm(hips[-1, :2] - path.points[-1]) <= goals.END_DISTANCE_M
    # Speed over the walk (after the first second, before the final 1.5 m).
    progress = harness.progress_along(addon, path, hips[:, :2])
    moving = (np.arange(len(hips)) >= FPS) & (progress < path.length - 1.5)
    speed = metrics.smoothed_speed(hips[:, :2], FPS)[moving].mean()
    drawn = path.speed_at(progress[moving]).mean()
    assert abs(speed / drawn - 1.0) <= goals.SPEED_RATIO_TOLERANCE, (name, speed, drawn)
    assert metrics.foot_sliding(tips, FPS) <= harness.source_sliding(addon, db, target), name
    # ...and not because the feet hover: planted toes stand on the floor as in the capture
    # (each foot is planted over half the time when walking or running).
    grounded = np.mean(tips[moving, :, 2] < 0.025)
    assert grounded > (0.12 if name == "run_20m" else 0.25), (name, grounded)   # measured 0.17 / 0.32-0.49
    assert metrics.max_joint_acceleration(heads, db.roles["hips"], FPS) <= goals.MAX_JOINT_ACCELERATION_M_S2, name
    facing = metrics.facing_error_deg(heading, path.tangent_at(progress))[moving].mean()
    assert facing <= max_facing, (name, facing)


def test_bake_keeps_the_previous_action_and_names_uniquely(addon, world):
    target, db = world
    harness.suite_path(addon, "straight_walk", target)
    previous = target.animation_data.action
    bpy.ops.motion_matching.bake()
    first = target.animation_data.action
    bpy.ops.motion_matching.bake()
    second = target.animation_data.action
    assert previous.name in bpy.data.actions and previous.use_fake_user
    assert first.name != second.name and first.use_fake_user
    assert second.name.startswith("Character_Suite Path_MotionMatching")
    assert target.animation_data.action_slot is not None
    # Keys on every frame: root location and each bone's rotation in its own mode (Euler ZXY).
    bag = second.layers[0].strips[0].channelbag(target.animation_data.action_slot)
    paths = {(fc.data_path, fc.array_index) for fc in bag.fcurves}
    assert ('pose.bones["Hips"].location', 2) in paths
    assert ('pose.bones["LeftFoot"].rotation_euler', 0) in paths
    frames = bpy.context.scene.motion_matching.result_frames
    assert all(len(fc.keyframe_points) == frames for fc in bag.fcurves)
    assert len(bag.fcurves) == 3 + 3 * len(db.bone_names)


def test_keys_reproduce_the_baked_motion_in_each_rotation_mode(addon, world):
    """Euler (the BVH rig's ZXY) and quaternion rigs: reading the keys back with frame_set
    gives the hips the core computed (at 30 fps no resampling happens)."""
    target, db = world
    harness.suite_path(addon, "s_curve", target)
    copy = target.copy()
    copy.data = target.data.copy()
    bpy.context.scene.collection.objects.link(copy)
    for pb in copy.pose.bones:
        pb.rotation_mode = 'QUATERNION'
    settings = bpy.context.scene.motion_matching
    try:
        for rig, suffix in ((target, "rotation_euler"), (copy, "rotation_quaternion")):
            settings.target = rig
            bpy.ops.motion_matching.bake()
            action = rig.animation_data.action
            bag = action.layers[0].strips[0].channelbag(rig.animation_data.action_slot)
            modes = {fc.data_path.rsplit(".", 1)[1] for fc in bag.fcurves}
            assert modes == {"location", suffix}
            expected = addon.bridge.bake.result_for(action.name).hips_trajectory
            np.testing.assert_allclose(read_back(rig, action, db)[0], expected, atol=1e-4)
            # The overlay draws the scene's last bake, and only while it is the last one.
            overlay = addon.panels.overlay
            np.testing.assert_allclose(overlay.overlay_geometry(bpy.context.scene)["baked"], expected, atol=1e-6)
            settings.result_action = "Another action"
            assert "baked" not in overlay.overlay_geometry(bpy.context.scene)
    finally:
        settings.target = target
        bpy.data.objects.remove(copy)


def test_scene_frame_rate_is_honoured(addon, world):
    target, db = world
    scene = bpy.context.scene
    harness.suite_path(addon, "straight_walk", target)
    scene.render.fps = 24
    try:
        bpy.ops.motion_matching.bake()
        settings = scene.motion_matching
        action = target.animation_data.action
        start, end = action.frame_range
        assert start == settings.frame_start
        seconds = (end - start) / 24.0
        assert 7.0 < seconds < 12.0            # 12 m at 1.4 m/s plus the stop
        hips = read_back(target, action, db)[0]
        speed = np.linalg.norm(np.diff(hips[:, :2], axis=0), axis=1).sum() / seconds
        assert 1.1 < speed < 1.7
    finally:
        scene.render.fps = FPS


def bake_fails(match):
    before = scene_snapshot()
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.motion_matching.bake()
    assert scene_snapshot() == before


def test_a_failing_write_leaves_the_previous_action(addon, world, monkeypatch):
    """If keying fails half-way, the half-written action is removed and the old one stays."""
    target, db = world
    harness.suite_path(addon, "straight_walk", target)
    import importlib
    writer = importlib.import_module(addon.__name__ + ".bridge.action_writer")
    before = scene_snapshot()
    previous = target.animation_data.action
    calls = {"n": 0}
    real_key = writer._key

    def failing_key(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 10:
            raise RuntimeError("disk full (simulated)")
        return real_key(*args, **kwargs)

    monkeypatch.setattr(writer, "_key", failing_key)
    with pytest.raises(RuntimeError, match="disk full"):
        bpy.ops.motion_matching.bake()
    assert target.animation_data.action == previous
    assert scene_snapshot() == before


def test_baking_onto_a_database_clip_warns(addon, world, capsys):
    target, db = world
    clip = bpy.data.objects["Male2_A1_Stand"]          # one of the armatures the database reads
    settings = bpy.context.scene.motion_matching
    harness.suite_path(addon, "straight_walk", target)
    original = clip.animation_data.action
    settings.target = clip
    try:
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
        assert "the next Build Database will read its baked action as a clip" in capsys.readouterr().out
    finally:
        settings.target = target
        clip.animation_data.action = original
        clip.animation_data.action_slot = original.slots[0]


def test_pace_is_no_worse_than_tangent_and_better_at_corners(addon, world, without_foot_locking):
    """The pace issue's bar, path by path (bench_facing_paths measures the same on more
    paths): on the suite PACE is no worse than TANGENT within what a single search decision
    moves (1 cm mean, 3 cm max path error, 1 degree of facing), and on walks with sharp
    corners it is better: the query's facing turns at the rate the motion can. The facing
    models are compared on the matched motion, foot locking off: the lock's body move
    toward planted feet is the same post-process for both (the suite test holds the
    locked bakes to the goals)."""
    from devkit import facing_paths as bench_facing_paths
    target, db = world
    sets = bench_facing_paths.path_sets(count=8)
    for name, (points, times) in sets["suite"].items():
        skip = bench_facing_paths.SKIP_S.get(name, 1.0)
        t, p = (harness.bake_figures(addon, db, target, points, times, mode, skip) for mode in ("TANGENT", "PACE"))
        assert p["path_error_mean_m"] <= t["path_error_mean_m"] + 0.01, (name, t, p)
        assert p["path_error_max_m"] <= t["path_error_max_m"] + 0.03, (name, t, p)
        # The off-path start's start-up turn onto the path is slower under PACE's turn-rate
        # envelope: +0.7 to +1.5 degrees over starts 1.5-2 m to either side (systematic).
        facing_margin_deg = 1.5 if name == "off_path_start" else 1.0
        assert p["facing_error_mean_deg"] <= t["facing_error_mean_deg"] + facing_margin_deg, (name, t, p)
        if name == "zigzag":   # measured: 12.1 -> 9.7 degrees, 0.051 -> 0.041 m
            assert p["facing_error_mean_deg"] < t["facing_error_mean_deg"] - 1.0, (t, p)
            assert p["path_error_mean_m"] < t["path_error_mean_m"], (t, p)
    corners = bench_facing_paths.compare(addon, db, target, {"corners": sets["corners"]}, log=lambda *a: None)
    summary = corners["corners"]["summary"]
    # Measured on these 8: facing 14.7 -> 10.2 degrees, mean path error 0.058 -> 0.044 m.
    assert summary["facing_error_mean_deg"]["mean_difference"] < -2.0, summary
    assert summary["path_error_mean_m"]["mean_difference"] < 0.0, summary
    assert summary["path_error_mean_m"]["better"] > summary["path_error_mean_m"]["worse"], summary


def test_untimed_strokes_slow_before_corners_with_pace(addon, world, without_foot_locking):
    """A stroke without drawing time: PACE takes the pace network's speed before corners
    (core.pace_speed), TANGENT the one speed of the setting; straight paths keep it."""
    target, db = world
    settings = bpy.context.scene.motion_matching
    settings.speed_mode, settings.speed = 'DRAWN', 1.4
    zigzag, _ = path_suite.zigzag()
    t, p = (harness.bake_figures(addon, db, target, zigzag, None, mode) for mode in ("TANGENT", "PACE"))
    # The walked speed is not held: here the two models' walked speeds differ by less than
    # a bake's run-to-run variation, so only what PACE asks is held, and the path error.
    assert t["desired_speed_mean_m_s"] == pytest.approx(1.4)
    assert p["desired_speed_mean_m_s"] < 0.9 * 1.4
    assert p["path_error_mean_m"] < t["path_error_mean_m"] and p["path_error_max_m"] <= 0.5
    straight, _ = path_suite.straight(8.0)
    t, p = (harness.bake_figures(addon, db, target, straight, None, mode) for mode in ("TANGENT", "PACE"))
    assert p["desired_speed_mean_m_s"] == pytest.approx(1.4, rel=0.01)
    assert p["path_error_mean_m"] == pytest.approx(t["path_error_mean_m"], abs=0.005)


def test_an_unreadable_shipped_network_is_a_clear_error(addon, world, monkeypatch, tmp_path):
    """PACE without a usable network: one ERROR report naming the fix, no traceback, and
    the scene as it was."""
    target, db = world
    harness.suite_path(addon, "straight_walk", target)
    broken = tmp_path / "pace_network.npz"
    broken.write_bytes(b"not a network")
    monkeypatch.setattr(addon.bridge.pace, "SHIPPED_PATH", str(broken))
    addon.bridge.pace.clear()
    settings = bpy.context.scene.motion_matching
    settings.direction_mode = 'PACE'
    try:
        bake_fails("pace network shipped with the add-on cannot be read .* set Facing to Path Tangent")
    finally:
        settings.direction_mode = 'TANGENT'
        addon.bridge.pace.clear()


def test_an_unusable_cache_directory_warns_and_the_bake_goes_on(addon, world, tmp_path, capsys):
    target, db = world
    harness.suite_path(addon, "straight_walk", target)
    prefs = addon.preferences.get_prefs()
    not_a_directory = tmp_path / "a file"
    not_a_directory.write_text("")
    saved, prefs.cache_directory = prefs.cache_directory, str(not_a_directory)
    try:
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
    finally:
        prefs.cache_directory = saved
    out = capsys.readouterr().out
    assert "Warning: Baking, but the cache directory cannot be used" in out


def test_every_corner_walk_finishes_with_both_facing_models(addon, world):
    """No stall (issue 13, item 9): at sharp corners Path Tangent facing cycled between the
    pivot frames of two turn clips until the Max Duration cap (7 of these 20 timed walks
    and 5 of the 20 untimed ones). The matcher now sees no progress along the path and
    leaves the clips it cycled (core.matching.MatchSettings.stall_window_s): every walk
    ends at the path's end, with both facing models."""
    from devkit import facing_paths as bench_facing_paths
    target, db = world
    sets = bench_facing_paths.path_sets(count=20)
    result = bench_facing_paths.compare(addon, db, target, {k: sets[k] for k in ("corners", "corners_untimed")},
                                        log=lambda *a: None)
    for set_name, r in result.items():
        unfinished = {(name, mode): round(f["end_distance_m"], 2) for name, per_mode in r["paths"].items()
                      for mode, f in per_mode.items() if f["end_distance_m"] > bench_facing_paths.FINISHED_M}
        assert r["summary"]["finished"] == {"TANGENT": 20, "PACE": 20}, (set_name, unfinished)
        assert not any(f["capped"] for per_mode in r["paths"].values() for f in per_mode.values()), set_name


def test_a_long_path_is_not_cut_by_a_fixed_cap(addon, world):
    """The default cap follows the path (Max Length 0: automatic): a 3-minute walk, past the
    old fixed 120 s, bakes to its end, and the cap it ran under covers the drawn duration."""
    target, db = world
    settings = bpy.context.scene.motion_matching
    assert settings.max_duration == 0.0
    position, heading = harness.character_start(addon, target)
    points, times = path_suite.straight(250.0)                 # 179 s at 1.4 m/s
    harness.make_path(addon, path_suite.place(points, position, heading), times, "Long Path")
    result = harness.bake(addon, write_action=False)
    f = result.figures
    assert f["arrived"] and not f["capped"], f
    assert f["duration_s"] > 170.0 and f["max_duration_s"] > 1.2 * f["duration_s"], f
    assert f["end_distance_m"] <= goals.END_DISTANCE_M


def test_an_unfinished_bake_warns_with_its_end_distance(addon, world, capsys):
    target, db = world
    settings = bpy.context.scene.motion_matching
    harness.suite_path(addon, "straight_walk", target)
    settings.max_duration = 3.0
    try:
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
    finally:
        settings.max_duration = 0.0
    out = capsys.readouterr().out
    assert "Info: Baked" not in out
    end = settings.result_end_distance
    assert end > 5.0 and not settings.result_arrived and settings.result_end_reason == 'cap'
    assert "Warning: The bake did not reach the path's end: it stopped at the Max Length 3 s cap" in out
    assert f"{end:.2f} m from it" in out
    assert dict(addon.panels.main.result_rows(bpy.context.scene))["Arrived"] == "no: stopped at the Max Length cap"
    bpy.ops.motion_matching.bake()
    assert settings.result_arrived and settings.result_end_reason == 'arrived'
    assert "Info: Baked" in capsys.readouterr().out


@pytest.mark.parametrize("stop_in", ["simulate", "figures", "write"])
def test_a_bake_stopped_at_any_stage_leaves_the_scene_as_it_was(addon, world, stop_in):
    """BakeJob.run covers the whole bake (the modal operator steps it; Esc closes it):
    closed during the simulation, after the figures or half-way through writing the keys,
    nothing of the bake stays."""
    target, db = world
    harness.suite_path(addon, "straight_walk", target)
    before = scene_snapshot()
    action = target.animation_data.action
    job = addon.bridge.bake.BakeJob(addon.bridge.request.from_scene(bpy.context.scene))
    run = job.run()
    fractions = []
    for fraction in run:
        fractions.append(fraction)
        if stop_in == "simulate" and len(fractions) == 3:
            break
        if stop_in == "figures" and "figures" in job.timings_s:
            break
        if stop_in == "write" and fraction > 0.75 and len(bpy.data.actions) > len(before["actions"]):
            break                                            # an action half-written
    else:
        pytest.fail(f"the bake ended before {stop_in}")
    run.close()
    assert job.result is None
    assert scene_snapshot() == before and target.animation_data.action == action
    assert fractions == sorted(fractions) and 0.0 <= fractions[0] and fractions[-1] < 1.0


def test_stepping_the_whole_bake_gives_the_same_result(addon, world):
    target, db = world
    harness.suite_path(addon, "s_curve", target)
    request = addon.bridge.request.from_scene(bpy.context.scene, write_action=False)
    job = addon.bridge.bake.BakeJob(request)
    fractions = list(job.run())
    assert fractions[-1] == 1.0 and fractions == sorted(fractions)
    assert {"simulate", "pose", "foot_locking", "figures"} <= set(job.timings_s)
    whole = addon.bridge.bake.bake(request)
    np.testing.assert_array_equal(job.result.simulation.rows, whole.simulation.rows)
    assert job.finish() is job.result


@pytest.mark.parametrize("scale", [2.0, 0.5])
def test_a_scaled_rig_walks_the_path_without_sliding(addon, world, scale):
    """A rig at a uniform object scale is matched at the capture's size and keyed back at its
    own (as a retarget by the scale): read back from Blender, its hips stand at the scaled
    height, follow the drawn path and its toes slide no more than at scale 1 (the height-
    weighted measure, in world metres: before, a rig at scale 2 slid at 1.2 m/s)."""
    target, db = world
    metrics = addon.core.metrics
    harness.suite_path(addon, "s_curve", target)
    reference = None
    try:
        for s in (1.0, scale):
            target.scale = (s, s, s)
            bpy.context.view_layer.update()
            bpy.ops.motion_matching.bake()
            action = target.animation_data.action
            path = addon.bridge.bake.result_for(action.name).path
            hips, tips, heads, heading = read_back(target, action, db)
            error = metrics.distance_to_polyline(hips[FPS:, :2], path.points)
            figures = dict(height=np.median(hips[:, 2]), sliding=metrics.foot_sliding(tips, FPS),
                           error=error.mean(), end=np.linalg.norm(hips[-1, :2] - path.points[-1]),
                           floor=np.percentile(tips[..., 2], 1))
            np.testing.assert_allclose(addon.bridge.bake.result_for(action.name).hips_trajectory, hips, atol=1e-4)
            reference = reference or figures
    finally:
        target.scale = (1.0, 1.0, 1.0)
    assert figures["height"] == pytest.approx(scale * reference["height"], rel=0.05), figures
    assert figures["sliding"] <= max(reference["sliding"], 0.01) * 2.0, (figures, reference)
    assert figures["error"] <= goals.PATH_ERROR_MEAN_M * max(scale, 1.0), figures
    assert figures["end"] <= goals.END_DISTANCE_M * max(scale, 1.0), figures
    assert abs(figures["floor"]) <= 0.02 * max(scale, 1.0), figures


@pytest.mark.parametrize("escape", [False, True])
def test_the_modal_bake_steps_to_the_end_or_escapes_mid_write(addon, world, escape):
    """The operator's modal loop (timer events, one step of BakeJob.run each here): to the
    end it reports like execute(); Esc while the keys are being written leaves the scene
    as it was (no half action)."""
    from types import SimpleNamespace
    target, db = world
    harness.suite_path(addon, "straight_walk", target)
    op_class = addon.operators.bake.MOTION_MATCHING_OT_bake

    Operator = harness.modal_stand_in(op_class)

    progress = []
    context = SimpleNamespace(scene=bpy.context.scene,
                              window_manager=SimpleNamespace(progress_update=progress.append))
    op = Operator()
    op._job = addon.bridge.bake.BakeJob(addon.bridge.request.from_scene(bpy.context.scene))
    op._steps = op._job.run()
    before = scene_snapshot()
    state = {'RUNNING_MODAL'}
    assert op.modal(context, SimpleNamespace(type='MOUSEMOVE')) == {'PASS_THROUGH'}
    while state == {'RUNNING_MODAL'}:
        writing = len(bpy.data.actions) > len(before["actions"])
        state = op.modal(context, SimpleNamespace(type='ESC' if escape and writing else 'TIMER'))
    assert op.ended and progress == sorted(progress) and len(progress) > 10
    if escape:
        assert state == {'CANCELLED'} and op.reports == [('WARNING', "Bake cancelled; nothing was changed")]
        assert 85 <= progress[-1] < 100
        assert scene_snapshot() == before
    else:
        assert state == {'FINISHED'} and progress[-1] == 100
        assert op.reports[-1][0] == 'INFO' and op.reports[-1][1].startswith("Baked '")
        assert target.animation_data.action.name == bpy.context.scene.motion_matching.result_action


def test_a_library_override_target_keeps_its_bake(addon, world, tmp_path):
    """A linked rig is refused (tests/blender/test_bad_inputs.py), its library override is
    baked onto: the action is on the override and is in the saved file."""
    target, db = world
    rig = target.copy()
    rig.data = target.data.copy()
    rig.name = "Library Rig"
    library = tmp_path / "rigs.blend"
    bpy.data.libraries.write(str(library), {rig}, fake_user=True)
    bpy.data.objects.remove(rig)
    with bpy.data.libraries.load(str(library), link=True) as (_, linked):
        linked.objects = ["Library Rig"]
    bpy.context.scene.collection.objects.link(linked.objects[0])
    override = linked.objects[0].override_create(remap_local_usages=True)
    settings = bpy.context.scene.motion_matching
    try:
        settings.target = override
        harness.suite_path(addon, "straight_walk", override)
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
        baked = override.animation_data.action.name
        assert baked.startswith("Library Rig_") and baked == settings.result_action
        saved = tmp_path / "scene.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(saved), copy=True)
        with bpy.data.libraries.load(str(saved), link=True) as (_, again):
            again.objects = ["Library Rig"]
        assert again.objects[0].animation_data.action.name == baked
    finally:
        settings.target = target
