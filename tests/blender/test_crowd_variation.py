"""No two alike (issue 27 item 2): ten characters on parallel straight paths 1 m apart, with
the performer seeds 1..10, do not play the same database frames at the same time; with one
seed for all (0, the scene's single bake) they walk in lockstep. Each varied character still
meets the suite's limits, and Bake All with the same seeds gives the same keys again."""

import bpy
import numpy as np
import pytest

from devkit import goals, harness, path_suite

FPS = goals.FPS
CROWD = 10
SPACING_M = 1.0             # the paths lie this far apart, side by side
SUITE_PATH = "straight_walk"
SAME_FRAMES = 2             # two characters play "the same frame" within this many database frames
LOCKSTEP_SHARE = 0.05       # issue 27: at most this share of frame pairs in lockstep


@pytest.fixture(scope="module")
def crowd(addon):
    """The ACCAD database, ten rigs 1 m apart, each with a straight_walk path and the seed
    i + 1 on its performer; the simulations at seed 0 (today) and at the seeds, then two Bake
    All runs from the same start."""
    db = harness.sample_scene(addon, FPS)
    scene = bpy.context.scene
    rigs, paths = [], []
    for i in range(CROWD):
        rig = harness.make_character(f"Extra {i + 1}")
        rig.location = (0.0, SPACING_M * i, 0.0)
        rigs.append(rig)
    bpy.context.view_layer.update()
    for i, rig in enumerate(rigs):
        position, heading = harness.character_start(addon, rig)
        points, times = path_suite.SUITE[SUITE_PATH]()
        ob = harness.make_path(addon, path_suite.place(points, position, heading), times, f"Street {i + 1}")
        ob.motion_matching_performer.target = rig
        ob.motion_matching_performer.seed = i + 1
        paths.append(ob)
    scene.motion_matching.path = scene.motion_matching.target = None
    cache = addon.preferences.usable_cache_directory()[0]

    def simulate(**changes):
        return [addon.bridge.bake.bake(addon.bridge.request.for_performer(scene, ob, cache, write_action=False,
                                                                          **changes)) for ob in paths]

    today, varied = simulate(seed=0), simulate()
    standing = [(rig.animation_data.action, rig.animation_data.action_slot) for rig in rigs]
    assert bpy.ops.motion_matching.bake_all() == {'FINISHED'}
    first = [rig.animation_data.action for rig in rigs]
    for rig, (action, slot) in zip(rigs, standing):
        rig.animation_data.action, rig.animation_data.action_slot = action, slot
    assert bpy.ops.motion_matching.bake_all() == {'FINISHED'}
    second = [rig.animation_data.action for rig in rigs]
    return db, rigs, paths, today, varied, first, second


def lockstep_share(rows, same_frames=SAME_FRAMES):
    """Share of (pair of characters, frame) where both play database frames within
    `same_frames` of each other; rows: one (T_i,) row sequence per character, compared over
    the frames both play."""
    same = total = 0
    for i in range(len(rows)):
        for j in range(i + 1, len(rows)):
            n = min(len(rows[i]), len(rows[j]))
            same += int(np.count_nonzero(np.abs(rows[i][:n] - rows[j][:n]) <= same_frames))
            total += n
    return same / total


def test_seeds_break_the_lockstep(crowd):
    _, _, _, today, varied, _, _ = crowd
    before = lockstep_share([r.simulation.rows for r in today])
    after = lockstep_share([r.simulation.rows for r in varied])
    print(f"lockstep share (frame pairs within {SAME_FRAMES} database frames), {CROWD} characters "
          f"{SPACING_M:g} m apart on {SUITE_PATH}: seed 0 for all {before:.1%}, seeds 1..{CROWD} {after:.1%}")
    assert before > 0.5                    # today's crowd marches
    assert after < LOCKSTEP_SHARE


def test_seed_zero_is_the_single_bake(addon, crowd):
    """Seed 0 varies nothing: the request is the one without a seed (no bias, no speed factor)."""
    _, _, paths, today, _, _, _ = crowd
    scene = bpy.context.scene
    plain = addon.bridge.request.for_performer(scene, paths[0], seed=0)
    assert plain.match.variation_seed == 0
    assert (plain.speed_m_s, plain.drawn_speed_scale) == (scene.motion_matching.speed,
                                                          scene.motion_matching.drawn_speed_scale)
    seeded = addon.bridge.request.for_performer(scene, paths[0])
    factor = addon.core.variation.speed_factor(1)
    assert seeded.match.variation_seed == 1 and factor != 1.0 and abs(factor - 1.0) <= 0.05
    assert seeded.drawn_speed_scale == pytest.approx(plain.drawn_speed_scale * factor)


def test_each_varied_character_meets_the_suite_limits(crowd):
    _, _, _, today, varied, _, _ = crowd
    for k, (base, result) in enumerate(zip(today, varied)):
        f, b = dict(result.figures), dict(base.figures)
        for figures in (f, b):       # walked over asked (the varied path's jittered speed), as bench_bake's
            figures["speed_ratio"] = figures["speed_mean_m_s"] / figures["desired_speed_mean_m_s"]
        print(f"seed {k + 1}: path error mean {f['path_error_mean_m']:.3f} max {f['path_error_max_m']:.3f} m, "
              f"end {f['end_distance_m']:.2f} m, speed ratio {f['speed_ratio']:.3f}, max joint accel "
              f"{f['max_joint_acceleration_m_s2']:.0f} m/s2 (seed 0: {b['path_error_mean_m']:.3f}, "
              f"{b['speed_ratio']:.3f}, {b['max_joint_acceleration_m_s2']:.0f}), "
              f"{len(result.simulation.rows)} frames, {len(result.simulation.transitions)} jumps, simulate "
              f"{1e3 * result.timings_s['simulate'] / len(result.simulation.rows):.2f} ms/frame (seed 0: "
              f"{1e3 * base.timings_s['simulate'] / len(base.simulation.rows):.2f})")
        assert goals.misses(SUITE_PATH, f) == [], (k + 1, goals.misses(SUITE_PATH, f))
        assert f["max_joint_acceleration_m_s2"] <= goals.MAX_JOINT_ACCELERATION_M_S2


def test_bake_all_with_the_same_seeds_reproduces_the_keys(crowd):
    _, _, _, _, _, first, second = crowd
    for a, b in zip(first, second):
        assert a != b
        ka, kb = harness.action_keys(a), harness.action_keys(b)
        assert ka.keys() == kb.keys()
        for key in ka:
            np.testing.assert_array_equal(ka[key], kb[key])
    # and the characters differ from each other
    k0, k1 = harness.action_keys(first[0]), harness.action_keys(first[1])
    rotations = [key for key in k0 if "rotation" in key[0]]
    assert rotations and any(not np.array_equal(k0[key][:, 1], k1[key][:, 1]) for key in rotations)
