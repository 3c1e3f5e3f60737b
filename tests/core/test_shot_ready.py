"""Issue 17 (shot-ready motion), core parts: the soft reach limit of the IK, lock blending,
the repetition cost, the gait labels and gait cost."""

import dataclasses

import numpy as np

from core import gait, ik, matching, quat, search


def straight_leg(n):
    """A two-bone chain (0.45 m + 0.45 m) hanging down, and a target moving straight away
    from the root through full extension."""
    a = np.zeros((n, 3))
    b = np.tile([0.02, 0.0, -0.45], (n, 1))
    c = np.tile([0.0, 0.0, -0.9], (n, 1))
    t = np.stack([np.zeros(n), np.zeros(n), -np.linspace(0.80, 0.95, n)], axis=1)
    rot = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return a, b, c, t, rot


def knee_angle_deg(a, b, c):
    u, v = a - b, c - b
    cos = np.sum(u * v, -1) / (np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def solved_knee(soft_m, n=301):
    a, b, c, t, rot = straight_leg(n)
    up, knee = ik.two_bone_ik(a, b, c, t, rot, rot, soft_m=soft_m)
    new_b = a + quat.mul_vec(up, b - a)
    new_c = new_b + quat.mul_vec(quat.mul(knee, quat.inv(rot)), c - b)
    return knee_angle_deg(a, new_b, new_c), np.linalg.norm(new_c - a, axis=-1)


def test_soft_reach_keeps_the_knee_angle_continuous_near_full_extension():
    hard, _ = solved_knee(0.0)
    soft, reach = solved_knee(ik.SOFT_REACH_M)
    # The hard limit holds the knee at the margin's angle for many frames, with a corner.
    assert np.sum(np.isclose(hard, hard.max(), atol=1e-6)) > 50
    hard_acc = np.abs(np.diff(hard, 2)).max()
    soft_acc = np.abs(np.diff(soft, 2)).max()
    assert soft_acc < 0.2 * hard_acc, (soft_acc, hard_acc)
    # Never clamped: the knee keeps straightening slowly, and never reaches the hard limit.
    assert np.all(np.diff(soft) >= -1e-9) and soft.max() < hard.max()
    assert np.sum(np.isclose(soft, soft.max(), atol=1e-6)) < 5
    # Short of the soft zone the soft and hard solutions are the same.
    near = reach < 0.9 - ik.REACH_MARGIN_M - ik.SOFT_REACH_M - 1e-6
    np.testing.assert_allclose(soft[near], hard[near], atol=1e-6)


def test_soft_reach_is_smooth_and_below_the_limit():
    d = np.linspace(0.5, 1.5, 1001)
    s = ik.soft_reach(d, 1.0, 0.05)
    assert np.all(s < 1.0) and np.all(np.diff(s) > 0)
    np.testing.assert_allclose(s[d <= 0.95], d[d <= 0.95])
    slope = np.diff(s) / np.diff(d)
    assert np.abs(np.diff(slope)).max() < 0.03      # continuous first derivative (a clamp: 1.0)


def test_a_lock_blends_in_over_a_few_frames():
    fps = 30.0
    n = 40
    x = np.where(np.arange(n) < 10, np.arange(n) * 0.05, 0.5 + (np.arange(n) - 10) * 0.01)
    pos = np.stack([x, np.zeros(n), np.zeros(n)], axis=1)
    contact = (np.arange(n) >= 10) & (np.arange(n) < 30)
    hard, w_hard = ik.foot_lock_targets(pos, contact, 1.0 / fps)
    soft, w_soft = ik.foot_lock_targets(pos, contact, 1.0 / fps, blend_in_s=0.1)
    # The hard lock stops the foot dead at the first contact frame; the blended one eases in.
    assert w_hard[10] == 1.0 and 0.0 < w_soft[10] < w_soft[11] < w_soft[12] < 1.0
    assert np.all(w_soft[14:30] == 1.0)
    np.testing.assert_allclose(soft[14:30], hard[14:30])
    # Smoother: the largest change of target velocity is smaller.
    jerk = lambda p: np.abs(np.diff(p[:, 0], 2)).max()
    assert jerk(soft[5:35]) < jerk(hard[5:35])
    weights = ik.blend_in_weights(contact, 3)
    assert np.all(np.diff(weights[10:14]) > 0) and weights[9] == 0.0 and weights[14] == 1.0


def repeating_db_features(n_clips=4, frames=60):
    """Identical clips: whatever continues, the search finds an exact copy elsewhere."""
    one = np.random.default_rng(0).normal(size=(frames, 5)).astype(np.float32)
    return np.concatenate([one] * n_clips)


def test_the_repetition_cost_sends_the_search_to_frames_not_played_lately():
    features = repeating_db_features()
    index = search.SearchIndex(features)
    query = features[10]
    best, cost = index.nearest(query)
    assert best == 10 and cost == 0.0
    played = np.zeros(len(features))
    played[0:60] = 0.6                       # the first clip was played in the window
    best, cost = index.nearest(query, (), played)
    assert best == 70 and cost == 0.0        # the same frame of another copy
    played[:] = 0.6                          # everything was: the cost changes nothing
    best, cost = index.nearest(query, (), played)
    assert best == 10 and np.isclose(cost, 0.6)


def test_gait_labels_from_clip_name_and_speed():
    fps = 30.0
    speed = np.concatenate([np.zeros(30), np.full(60, 1.4), np.full(60, 3.2)])
    assert set(gait.frame_gaits("Male2_B3_Walk", np.full(90, 1.4), fps)) == {gait.WALK}
    assert set(gait.frame_gaits("Male2_C3_Run", np.full(90, 3.4), fps)) == {gait.RUN}
    assert set(gait.frame_gaits("Male2_A1_Stand", np.zeros(90), fps)) == {gait.STAND}
    mixed = gait.frame_gaits("Male2_C5_WalkToRun", speed, fps)
    assert mixed[0] == gait.STAND and mixed[60] == gait.WALK and mixed[-1] == gait.RUN
    assert gait.desired_gait(1.4) == gait.WALK and gait.desired_gait(3.5) == gait.RUN
    assert gait.desired_gait(0.0) == gait.STAND


def test_the_gait_cost_keeps_the_gait_the_path_asks_for():
    gaits = np.array([gait.WALK] * 10 + [gait.RUN] * 10 + [gait.STAND] * 5)
    assert np.all(gait.mismatch(gait.WALK, gaits)[:10] == 0) and np.all(gait.mismatch(gait.WALK, gaits)[10:20] == 1)
    assert np.all(gait.mismatch(gait.WALK, gaits)[20:] == 0)       # stands end walks
    assert np.all(gait.mismatch(gait.STAND, gaits) == 0)
    # In the search: a running frame that matches best loses to a walking one once the cost is on.
    features = np.zeros((25, 2), np.float32)
    features[:10, 0] = 1.0                   # walking frames a little off the query
    index = search.SearchIndex(features)
    query = np.zeros(2, np.float32)
    assert index.nearest(query)[0] == 10     # first running frame (cost 0)
    best, _ = index.nearest(query[None][0], (), matching.MatchSettings().gait_cost * gait.mismatch(gait.RUN, gaits))
    assert gaits[best] in (gait.RUN, gait.STAND)
    best, _ = index.nearest(query, ((20, 25),), matching.MatchSettings().gait_cost * gait.mismatch(gait.WALK, gaits))
    assert gaits[best] == gait.WALK


def third_plays(sim, window_frames):
    """(F,) True where the frame's row was played twice already in the window before it."""
    rows = sim.rows
    return np.array([np.count_nonzero(rows[max(0, t - window_frames + 1):t] == rows[t]) >= 2
                     for t in range(len(rows))])


def test_no_frame_is_played_a_third_time_within_the_repetition_window():
    from test_matching import straight_path, walking_clip
    from test_skeleton_fk_features import leg_rig
    from core import database
    rig = leg_rig()
    clips = [walking_clip(rig, f"walk_{k}", speed, turn) for k, (speed, turn) in
             enumerate([(1.3, 0.0), (1.3, 0.5), (1.3, -0.5), (1.0, 0.0)])]
    db = database.build(clips, 30.0, mirror=True)
    index = search.SearchIndex(db.normalised_features, db.candidate)
    p = straight_path(20.0)
    window = int(matching.MatchSettings().repetition_window_s * 30.0)
    longest = {}
    for plays in (0, 2):
        settings = matching.MatchSettings(max_duration_s=30.0, max_plays_in_window=plays)
        sim = matching.simulate(db, index, p, np.zeros(2), 0.0, settings=settings)
        assert not sim.capped
        third = third_plays(sim, window)
        longest[plays] = int(max((b - a for a, b in ik.contact_runs(third)), default=0))
    # Without the rule the walk cycles through a few snippets; with it a row played twice
    # in the window is left out of the next search (at most until then: a search interval).
    search_frames = int(round(matching.MatchSettings().search_interval_s * 30.0))
    assert longest[2] <= search_frames < longest[0], longest


def test_planted_toes_stay_put_while_the_root_is_pulled_away():
    """Foot locking: a root that sways 0.25 m sideways (as root corrections and clip switches
    move it) moves the body toward the planted toes, not the toes (core.footlock)."""
    from test_matching import straight_path, walking_clip
    from test_skeleton_fk_features import leg_rig
    from core import database, footlock, output
    rig = leg_rig()
    clips = [walking_clip(rig, f"walk_{k}", speed, 0.0) for k, speed in enumerate([1.3, 1.0])]
    db = database.build(clips, 30.0, mirror=True)
    # (The rig's legs swing rigidly, its toes never touch the floor: a toe is flagged as
    # planted where it moves slowest in its clip.)
    toes = [db.roles["left_toe"], db.roles["right_toe"]]
    slow = []
    for c in range(len(db.clip_names)):
        grot, gpos = output.clip_world_pose(db, c, rig)
        tips = rig.tails(grot, gpos)[:, toes]
        speed = np.linalg.norm(np.gradient(tips[..., :2], axis=0), axis=-1) * 30.0
        slow.append(speed < 1.2)
    db = dataclasses.replace(db, contacts=np.concatenate(slow))
    index = search.SearchIndex(db.normalised_features, db.candidate)
    sim = matching.simulate(db, index, straight_path(6.0), np.zeros(2), 0.0)
    t = np.arange(len(sim.rows)) / 30.0
    sim.root_position = sim.root_position + np.stack([np.zeros_like(t), 0.25 * np.sin(2 * np.pi * 1.0 * t)], 1)
    baked = output.assemble(db, sim, rig, np.eye(4), halflife_s=0.1)
    contacts = db.contacts[sim.rows]

    def worst_drift(b):
        tips = rig.tails(b.world_rotations, b.world_positions)[:, toes]
        return max((np.linalg.norm(tips[a:e, k, :2] - tips[a, k, :2], axis=-1).max()
                    for k in range(2) for a, e in ik.contact_runs(contacts[:, k])), default=0.0)

    assert contacts.any() and worst_drift(baked) > 0.05          # the sway drags the animated feet
    locked = footlock.lock_feet(db, baked, rig, np.eye(4))
    assert worst_drift(locked) < 0.003, worst_drift(locked)
    # Whatever moved toward the feet (the legs, the body, the heels), the hips accelerate
    # little more than the sway itself makes them.
    hips = lambda b: np.abs(np.diff(b.world_positions[:, 0], 2, axis=0)).max() * 30.0 ** 2
    assert hips(locked) < hips(baked) + 15.0, (hips(baked), hips(locked))


def test_the_knee_points_where_the_foot_points_when_the_captured_leg_is_straight():
    """core.footlock's knee direction: a captured leg held straight whose knee passes a
    centimetre behind its hip-ankle line (the animation's bend turns round, as a knee
    locked straight does) still bends its knee forward, where the foot points, when the
    lock bends it; before, the knee went from front to back in one frame (a 250 m/s^2 pop
    on an FBX round-tripped database's stand)."""
    from core import footlock
    from core.skeleton import Skeleton
    n = 40
    rest = np.tile(np.eye(4), (4, 1, 1))
    skeleton = Skeleton(["upleg", "knee", "foot", "toe"], np.array([-1, 0, 1, 2]), rest,
                        np.array([0.45, 0.45, 0.1, 0.05]))
    behind = np.linspace(0.01, -0.01, n)                # the bend turns round through straight
    gpos = np.zeros((n, 4, 3))
    gpos[:, 1] = np.stack([behind, np.zeros(n), np.full(n, -0.45)], axis=1)
    gpos[:, 2] = (0.0, 0.0, -0.9)
    gpos[:, 3] = (0.1, 0.0, -0.95)
    # The toe bone (along its y) points +x: the foot points +x.
    grot = np.tile(quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), -np.pi / 2), (n, 4, 1))
    pole = footlock._knee_pole(skeleton, gpos, grot, (0, 1, 2, 3))
    assert np.all(pole[:, 0] >= 0.5 * footlock.KNEE_POLE_MIN_M), pole[:, 0].min()
