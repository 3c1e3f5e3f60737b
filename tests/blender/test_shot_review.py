"""Issue 17, shot-ready motion: the five items a supervisor reviews, measured on the bake
read back from Blender (frame_set) against the source clips measured the same way, at 30 Hz
(benchmarks/shot_review.py has the measures; `make bench` reports them for every path)."""

import bpy
import numpy as np
import pytest

from devkit import goals, harness, path_suite, shot_review

FPS = goals.FPS
WALKS = ("straight_walk", "zigzag", "figure8", "hairpin", "off_path_start", "stop_and_go")
KNEE_JERK_RATIO = 1.2          # bake's knee-angle acceleration p99 / the source's of the same gait
STANDING_HEIGHT_M = 0.01       # standing toe height within this of the captured stand's
LONGEST_REPEAT_S = 2.0
REPLAYS_IN_A_ROW = 2
HIPS_DIP_MARGIN_M = 0.03
PLANT_DRIFT_M = 0.03           # a planted toe tip moves at most this far during a plant


@pytest.fixture(scope="module")
def world(addon):
    db = harness.sample_scene(addon, FPS)
    target = harness.make_character()
    skeleton = addon.bridge.target.target_skeleton(target, db)
    source = shot_review.review_source(db, skeleton, addon.core.output)
    ad = target.animation_data
    return target, db, source, {"standing clip": (ad.action, ad.action_slot)}


def baked(addon, world, name):
    """(review figures, heads, rows) of an operator bake of `name`, read back (cached per module)."""
    target, db, source, cache = world
    if name not in cache:
        ad = target.animation_data                  # every bake starts from the standing clip
        ad.action, ad.action_slot = cache["standing clip"]
        position, heading = harness.character_start(addon, target)
        points, times = path_suite.SHOT_REVIEW[name]()
        harness.make_path(addon, path_suite.place(points, position, heading), times)
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
        action = target.animation_data.action
        rows = addon.bridge.bake.result_for(action.name).simulation.rows
        toes = [db.bone_names[db.roles[s]] for s in ("left_toe", "right_toe")]
        heads, tips = harness.read_back(target, action, db.bone_names, toes)
        assert len(heads) == len(rows)
        cache[name] = (shot_review.review(db, heads, tips, rows, FPS), heads, rows)
    return cache[name]


@pytest.mark.parametrize("name", ["straight_walk", "zigzag", "hairpin", "stop_and_go", "run_20m", "run_s_curve"])
def test_1_knees_are_as_smooth_as_the_source_and_never_clamped(addon, world, name):
    target, db, source, _ = world
    review, heads, rows = baked(addon, world, name)
    limit = KNEE_JERK_RATIO * source["knee_jerk_deg_s2"][review["gait"]]
    assert review["knee_jerk_deg_s2"] <= limit, (name, review["knee_jerk_deg_s2"], limit)
    knees = shot_review.knee_bones(db)
    assert shot_review.reach_limited_frames(heads, db.roles, knees, addon.core.ik.REACH_MARGIN_M) == 0


# Corners, a hairpin, a figure-8 crossing under the body, the re-join from 2 m off the path
# and a running S-curve: root corrections and clip switches move the body, not a planted foot.
@pytest.mark.parametrize("name", ["straight_walk", "zigzag", "figure8", "hairpin", "off_path_start", "stop_and_go",
                                  "run_s_curve"])
def test_2_planted_toes_stay_where_they_landed(addon, world, name):
    target, db, source, _ = world
    review, _, _ = baked(addon, world, name)
    assert review["plant_drift_m"] <= PLANT_DRIFT_M, (name, review["plant_drift_m"], review["plant_drift_frame"])


@pytest.mark.parametrize("name", ["stop_and_go"])
def test_2_standing_feet_stand_on_the_floor_as_captured(addon, world, name):
    target, db, source, _ = world
    review, _, _ = baked(addon, world, name)
    assert review["standing_height_m"] is not None, name
    assert abs(review["standing_height_m"] - source["standing_height_m"]) <= STANDING_HEIGHT_M, \
        (name, review["standing_height_m"], source["standing_height_m"])


def test_3_a_long_straight_walk_varies_its_strides(addon, world):
    target, db, source, _ = world
    review, heads, rows = baked(addon, world, "straight_30s")
    assert review["longest_repeat_s"] <= LONGEST_REPEAT_S, review
    assert shot_review.replays_in_a_row(db, rows, FPS) <= REPLAYS_IN_A_ROW


def test_3_a_circle_does_not_cycle_through_a_few_turning_snippets(addon, world):
    # The circle's turning clips are few: with the repetition cost alone it cycled through
    # four snippets of one second for seconds (MatchSettings.max_plays_in_window).
    target, db, source, _ = world
    review, heads, rows = baked(addon, world, "circle_r4")
    assert review["longest_repeat_s"] <= LONGEST_REPEAT_S, review


@pytest.mark.parametrize("name", WALKS)
def test_4_walking_paths_play_no_running_frames_and_the_hips_dip_as_in_walks(addon, world, name):
    target, db, source, _ = world
    review, _, _ = baked(addon, world, name)
    assert review["run_frames"] == 0, (name, review["run_frames"])
    assert review["hips_dip_m"] <= source["hips_dip_m"][1] + HIPS_DIP_MARGIN_M, (name, review["hips_dip_m"])


def test_4_every_database_frame_has_one_gait_label(addon, world):
    target, db, source, _ = world
    gait = addon.core.gait
    assert db.gait.shape == (db.frame_count,) and set(np.unique(db.gait)) <= {gait.STAND, gait.WALK, gait.RUN}
    walk = db.clip_names.index("Male2_B3_Walk")
    run = db.clip_names.index("Male2_C3_Run")
    for clip, label in ((walk, gait.WALK), (run, gait.RUN)):
        rows = slice(db.clip_starts[clip], db.clip_starts[clip + 1])
        assert np.mean(db.gait[rows] == label) > 0.8
