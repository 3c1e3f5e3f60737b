"""Motion database from the real bundled clips (issue: Motion database)."""

import os

import bpy
import numpy as np
import pytest

from conftest import ACCAD_DIR, CMU_CLIP, import_clips

ACCAD_FILES = sorted(ACCAD_DIR.glob("*.bvh"))


@pytest.fixture(scope="module")
def accad(addon):
    """A scene holding every bundled ACCAD clip, and the database built from them."""
    bpy.ops.wm.read_homefile(use_empty=True)
    obs = import_clips(ACCAD_FILES)
    bpy.ops.object.select_all(action='DESELECT')
    bpy.ops.motion_matching.build_database()
    key = bpy.context.scene.motion_matching.database_key
    db = addon.bridge.store.get(key)
    return obs, db


def test_every_accad_clip_builds_into_one_database(addon, accad):
    obs, db = accad
    assert len(obs) == len(ACCAD_FILES) == 39
    features = addon.core.features
    expected = 0
    for path in ACCAD_FILES:
        header = addon.core.bvh.read_header(str(path))
        duration = (header.frame_count - 1) / header.fps
        frames_30 = int(np.floor(duration * 30 + 1e-6)) + 1
        expected += frames_30 - max(features.future_frames(30))
    assert db.candidate_count == 2 * expected
    assert len(db.clip_names) == 78 and db.clip_mirrored.sum() == 39
    assert set(np.round(db.clip_source_fps)) == {30, 120}
    assert db.features.shape == (db.frame_count, 27) and np.all(np.isfinite(db.features))
    # Hips stand at an adult's height once centimetres are detected.
    assert db.roles["hips"] == 0               # bone0_position is the hips' head
    assert 0.85 < np.median(db.bone0_position[:, 2]) < 1.0
    # Walks and runs both present: median root speed per gait class.
    speed = np.linalg.norm(db.root_velocity, axis=1)
    names = np.array(db.clip_names)[db.clip_index]
    assert 1.0 < np.median(speed[np.char.startswith(names, "Male2_B3_Walk")]) < 1.9
    assert 2.8 < np.median(speed[np.char.startswith(names, "Male2_C3_Run")]) < 4.2


def _joint_positions(ob, frame, names):
    bpy.context.scene.frame_set(frame)
    mw = np.array(ob.matrix_world)
    return {n: (mw @ np.r_[np.array(ob.pose.bones[n].head), 1.0])[:3] for n in names}


def _features_from_frame_set(ob, frame, step, roles):
    """The 27 features computed independently from Blender's evaluated pose (frame_set)."""
    names = list(roles.values())
    now = _joint_positions(ob, frame, names)
    prev = _joint_positions(ob, frame - step, names)
    nxt = _joint_positions(ob, frame + step, names)
    fps = 30.0

    def heading(p):
        across = p[roles["right_thigh"]] - p[roles["left_thigh"]]
        return np.arctan2(across[0], -across[1])

    h = heading(now)
    rot = np.array([[np.cos(h), np.sin(h), 0], [-np.sin(h), np.cos(h), 0], [0, 0, 1]])
    origin = np.array([now[roles["hips"]][0], now[roles["hips"]][1], 0.0])
    vel = {n: (nxt[n] - prev[n]) * fps / 2 for n in names}
    out = []
    for side in ("left", "right"):
        foot = roles[f"{side}_foot"]
        out += list(rot @ (now[foot] - origin)) + list(rot @ vel[foot])
    out += list(rot @ vel[roles["hips"]])
    futures = [_joint_positions(ob, frame + k * step, names) for k in (10, 20, 30)]
    for fut in futures:
        out += list((rot @ (np.r_[fut[roles["hips"]][:2], 0] - origin))[:2])
    for fut in futures:
        d = heading(fut) - h
        out += [np.cos(d), np.sin(d)]
    return np.array(out)


@pytest.mark.parametrize("clip, step", [("Male2_B9_WalkTurnLeft90", 1), ("Male2_B3_Walk", 4)])
def test_features_match_frame_set_pose(addon, accad, clip, step):
    """30 Hz clip: db frame i is Blender frame 1+i; 120 Hz clip: frame 1+4i (resampled)."""
    obs, db = accad
    ob = obs[clip]
    row0 = db.clip_starts[db.clip_names.index(clip)]
    roles = {r: db.bone_names[i] for r, i in db.roles.items()}
    for i in (5, 37, 60):
        expected = _features_from_frame_set(ob, 1 + i * step, step, roles)
        np.testing.assert_allclose(db.features[row0 + i], expected, atol=1e-4)


def test_mirrored_clip_mirrors_the_features(addon, accad):
    _, db = accad
    c = db.clip_names.index("Male2_B12_WalkTurnRight90")
    m = db.clip_names.index("Male2_B12_WalkTurnRight90 (mirror)")
    a = db.features[db.clip_starts[c]:db.clip_starts[c + 1]]
    b = db.features[db.clip_starts[m]:db.clip_starts[m + 1]]
    # Left foot <-> right foot, lateral (y) components negated.
    flip = np.array([1, -1, 1])
    np.testing.assert_allclose(b[:, 0:3], a[:, 6:9] * flip, atol=0.02)
    np.testing.assert_allclose(b[:, 9:12], a[:, 3:6] * flip, atol=0.05)
    np.testing.assert_allclose(b[:, 15:21:2], a[:, 15:21:2], atol=0.02)
    np.testing.assert_allclose(b[:, 16:21:2], -a[:, 16:21:2], atol=0.02)
    # A right turn mirrored is a left turn.
    assert a[:, 26].min() < -0.5 and b[:, 26].max() > 0.5


def test_contact_labels_follow_the_gait(addon, accad):
    _, db = accad
    c = db.clip_names.index("Male2_B3_Walk")
    rows = slice(db.clip_starts[c], db.clip_starts[c + 1])
    contacts = db.contacts[rows]
    # Walking: each foot planted roughly 55-70% of the time, at least one foot nearly always.
    assert 0.4 < contacts[:, 0].mean() < 0.8 and 0.4 < contacts[:, 1].mean() < 0.8
    assert np.mean(contacts.any(axis=1)) > 0.9
    # Planted toe tips (toe_height/toe_speed are measured at the tips) barely move.
    assert np.median(db.toe_speed[rows][contacts]) < 0.15
    assert np.median(db.toe_height[rows][contacts]) < 0.03
    assert np.median(db.toe_height[rows][~contacts]) > 0.04


def test_cache_is_reused_and_rebuilt_when_corrupt(addon, accad, tmp_path):
    _, db = accad
    database_cache = addon.core.database_cache
    path = str(tmp_path / "db.npz")
    database_cache.save(db, path)
    loaded = database_cache.load(path, expected_key=db.key)
    assert loaded is not None and loaded.frame_count == db.frame_count
    np.testing.assert_array_equal(loaded.features, db.features)
    assert loaded.roles == db.roles and loaded.clip_names == db.clip_names
    assert database_cache.load(path, expected_key="another-key") is None
    raw = open(path, "rb").read()
    open(path, "wb").write(raw[: len(raw) // 2])          # truncated
    assert database_cache.load(path) is None
    open(path, "wb").write(b"not a numpy file at all")    # foreign
    assert database_cache.load(path) is None
    np.savez(path, features=np.zeros(3))                   # another npz
    assert database_cache.load(path) is None


def test_build_uses_cache_and_rebuilds_after_a_change(addon, accad):
    obs, db = accad
    settings = bpy.context.scene.motion_matching
    cache_dir = addon.preferences.cache_directory()
    path = addon.core.database_cache.cache_path(cache_dir, db.key)
    assert os.path.isfile(path)
    addon.bridge.store.clear()
    bpy.ops.motion_matching.build_database()
    assert settings.database_key == db.key
    open(path, "wb").write(b"corrupt")
    addon.bridge.store.clear()
    bpy.ops.motion_matching.build_database()  # a corrupt cache is rebuilt, not a crash
    assert addon.core.database_cache.load(path, expected_key=db.key) is not None
    settings.use_mirror = False
    try:
        bpy.ops.motion_matching.build_database()
        assert settings.database_key != db.key
        small = addon.bridge.store.get(settings.database_key)
        assert small.candidate_count * 2 == db.candidate_count
    finally:
        settings.use_mirror = True
        bpy.ops.motion_matching.build_database()
    assert settings.database_key == db.key


def test_search_on_the_real_database(addon, accad):
    """A frame's own features find that frame; brute force and the accelerated search agree."""
    _, db = accad
    search = addon.core.search
    features = db.normalised_features
    brute = search.SearchIndex(features, db.candidate, method="brute")
    boxes = search.SearchIndex(features, db.candidate, method="boxes")
    rows = np.flatnonzero(db.candidate)
    for row in rows[::97]:
        assert brute.nearest(features[row]) == (row, 0.0)
        assert boxes.nearest(features[row])[0] == row
    rng = np.random.default_rng(7)
    for _ in range(1000):
        a, b = rng.choice(rows, 2)
        query = features[a].copy()
        query[15:] = features[b][15:] + rng.normal(0, 0.3, 12)  # a pose with another future
        exclude = ((a - 8, a + 9),)
        i, cost = brute.nearest(query, exclude)
        j, cost_j = boxes.nearest(query, exclude)
        assert i == j and abs(cost - cost_j) <= 1e-5 * max(1.0, cost)
        assert not (a - 8 <= i < a + 9) and db.candidate[i]


def test_rigs_with_constraints_are_read_through_the_depsgraph(addon, accad):
    """The frame_set fallback gives the same clip as numpy FK from the F-curves."""
    obs, _ = accad
    ob = obs["Male2_B10_WalkTurnLeft45"]
    armature = addon.bridge.armature
    fast = armature.read_clip(ob, bpy.context.scene)
    constraint = ob.pose.bones["Spine"].constraints.new('LIMIT_ROTATION')
    constraint.influence = 0.0      # present but without effect: the poses must not change
    try:
        assert armature.needs_depsgraph(ob)
        slow = armature.read_clip(ob, bpy.context.scene)
    finally:
        ob.pose.bones["Spine"].constraints.remove(constraint)
    quat = addon.core.quat
    angle = np.linalg.norm(quat.to_scaled_angle_axis(quat.abs(quat.mul(fast.rotations, quat.inv(slow.rotations)))), axis=-1)
    assert angle.max() < 1e-4
    np.testing.assert_allclose(fast.root_location, slow.root_location, atol=1e-4)


@pytest.mark.parametrize("clip", [CMU_CLIP, ACCAD_DIR / "Male2_C9_RunBackwardsTurnRunForward.bvh",
                                  ACCAD_DIR / "Male2_A1_Stand.bvh"])
def test_import_keys_match_blenders_importer(addon, clip):
    """Import Mocap keys every frame itself (bridge.mocap.FAST_KEYS) on the armature Blender's
    importer makes from a one-frame copy: the same armature, curves, rotation modes, frame
    range and poses as Blender's importer on the whole file."""
    mocap = addon.bridge.mocap
    made = {}
    for fast in (False, True):
        mocap.FAST_KEYS = fast
        try:
            bpy.ops.wm.read_homefile(use_empty=True)
            ob = next(iter(import_clips([clip]).values()))
            bag = addon.bridge.armature.channelbag_of(ob)
            made[fast] = (addon.bridge.armature.read_clip(ob, bpy.context.scene),
                          [pb.rotation_mode for pb in ob.pose.bones], tuple(ob.animation_data.action.frame_range),
                          sorted((fc.data_path, fc.array_index, len(fc.keyframe_points)) for fc in bag.fcurves),
                          [tuple(b.head_local) + tuple(b.tail_local) for b in ob.data.bones],
                          {fc.keyframe_points[0].interpolation for fc in bag.fcurves})
        finally:
            mocap.FAST_KEYS = True
    full, fast = made[False], made[True]
    assert full[1:4] == fast[1:4] and full[5] == fast[5] == {'LINEAR'}
    np.testing.assert_allclose(full[4], fast[4], atol=1e-6)
    dot = np.abs(np.sum(full[0].rotations * fast[0].rotations, axis=-1))
    assert np.all(dot > 1 - 1e-9)
    np.testing.assert_allclose(full[0].root_location, fast[0].root_location, atol=1e-5)


def test_a_joint_name_with_spaces_imports_as_blender_names_it(addon, tmp_path):
    """Blender's importer joins a joint name's words with '_'; the keys still land on it."""
    text = (ACCAD_DIR / "Male2_B3_Walk.bvh").read_text().replace("JOINT LeftArm", "JOINT Left Arm")
    assert "JOINT Left Arm" in text
    path = tmp_path / "Spaced.bvh"
    path.write_text(text)
    bpy.ops.wm.read_homefile(use_empty=True)
    mocap = addon.bridge.mocap
    real, calls = mocap._import_one, []
    mocap._import_one = lambda *args, **kwargs: calls.append(args[1]) or real(*args, **kwargs)
    try:
        ob = next(iter(import_clips([path]).values()))
    finally:
        mocap._import_one = real
    assert len(calls) == 1              # the one-frame copy, keyed by the add-on: no second full import
    bag = addon.bridge.armature.channelbag_of(ob)
    curves = [fc for fc in bag.fcurves if fc.data_path == 'pose.bones["Left_Arm"].rotation_euler']
    assert len(curves) == 3 and all(len(fc.keyframe_points) == 531 for fc in curves)
    assert len({round(fc.keyframe_points[k].co[1], 4) for fc in curves for k in range(0, 531, 50)}) > 3
