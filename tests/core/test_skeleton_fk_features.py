import numpy as np
import pytest

from core import body_map, database, features, fk, quat, skeleton
from core.clip import ClipData, body_rooted
from core.clip_checks import locomotion_warning
from core.mirror import mirror_plane, mirror_pose


def leg_rig():
    """A small symmetric rig: hips, spine, two 3-bone legs with toes (metres, z up, facing +x)."""
    names = ["Hips", "Spine", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
             "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"]
    parents = np.array([-1, 0, 0, 2, 3, 4, 0, 6, 7, 8])
    heads = np.array([[0, 0, 1.0], [0, 0, 1.1], [0, 0.1, 0.95], [0, 0.1, 0.5], [0, 0.1, 0.08], [0.12, 0.1, 0.02],
                      [0, -0.1, 0.95], [0, -0.1, 0.5], [0, -0.1, 0.08], [0.12, -0.1, 0.02]])
    tails = np.array([[0, 0, 1.1], [0, 0, 1.4], [0, 0.1, 0.5], [0, 0.1, 0.08], [0.12, 0.1, 0.02], [0.18, 0.1, 0.0],
                      [0, -0.1, 0.5], [0, -0.1, 0.08], [0.12, -0.1, 0.02], [0.18, -0.1, 0.0]])
    rest = np.tile(np.eye(4), (len(names), 1, 1))
    for i, (h, t) in enumerate(zip(heads, tails)):
        y = (t - h) / np.linalg.norm(t - h)
        x = np.cross(y, [0, 0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0, 0])
        x /= np.linalg.norm(x)
        z = np.cross(x, y)
        rest[i, :3, :3] = np.stack([x, y, z], axis=1)
        rest[i, :3, 3] = h
    lengths = np.linalg.norm(tails - heads, axis=1)
    return skeleton.Skeleton(names, parents, rest, lengths)


def random_pose(rig, frames=20, seed=0):
    rng = np.random.default_rng(seed)
    rot = quat.from_scaled_angle_axis(rng.normal(0, 0.3, (frames, rig.bone_count, 3)))
    loc = rng.normal(0, 0.2, (frames, 3))
    return rot, loc


def test_inverse_kinematics_undoes_forward():
    rig = leg_rig()
    rot, loc = random_pose(rig)
    g, p = fk.forward(rig, rot, loc)
    rot2, loc2 = fk.inverse(rig, g, p[:, 0])
    np.testing.assert_allclose(quat.abs(rot2), quat.abs(rot), atol=1e-9)
    np.testing.assert_allclose(loc2, loc, atol=1e-9)
    # Bone lengths are kept: each child head sits at the parent's tail for this chain.
    tails = rig.tails(g, p)
    np.testing.assert_allclose(tails[:, 3], p[:, 4], atol=1e-9)


def test_roles_found_and_root_frame_faces_forward():
    rig = leg_rig()
    roles = body_map.capture_roles(rig.names, rig.parents)
    assert [rig.names[roles[r]] for r in body_map.CAPTURE_ROLES] == [
        "Hips", "LeftUpLeg", "RightUpLeg", "LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase"]
    _, p = fk.forward(rig, quat.identity((1, rig.bone_count)), np.zeros((1, 3)))
    _, heading = features.root_frame(p[:, 0], p[:, 2], p[:, 6])
    assert heading[0] == pytest.approx(0.0, abs=1e-12)   # left leg at +y: facing +x


def test_mirroring_twice_is_the_identity_and_mirrors_positions():
    rig = leg_rig()
    roles = body_map.capture_roles(rig.names, rig.parents)
    local_rest = fk.rest_locals(rig)
    rot, loc = random_pose(rig, seed=3)
    rot_m, loc_m = mirror_pose(rig, roles, rot, loc, local_rest)
    rot_mm, loc_mm = mirror_pose(rig, roles, rot_m, loc_m, local_rest)
    g, p = fk.forward(rig, rot, loc)
    g2, p2 = fk.forward(rig, rot_mm, loc_mm)
    np.testing.assert_allclose(p2, p, atol=1e-9)
    _, pm = fk.forward(rig, rot_m, loc_m)
    partner = skeleton.mirror_indices(rig.names)
    flip = np.array([1.0, -1.0, 1.0])     # the rig's sagittal plane is y = 0
    np.testing.assert_allclose(pm, p[:, partner] * flip, atol=1e-9)


def test_clip_features_of_a_straight_walk():
    fps = 30.0
    frames = 60
    x = 1.5 * np.arange(frames) / fps                   # 1.5 m/s along +x
    zeros = np.zeros(frames)
    hips = np.stack([x, zeros, zeros + 1.0], 1)
    left, right = hips + [0, 0.1, -0.05], hips + [0, -0.1, -0.05]
    f = features.clip_features(hips, left, right, left - [0, 0, 0.8], right - [0, 0, 0.8], fps)
    np.testing.assert_allclose(f[0, features.HIP_VELOCITY], [1.5, 0, 0], atol=1e-9)
    np.testing.assert_allclose(f[0, features.TRAJECTORY_POSITIONS], [0.5, 0, 1.0, 0, 1.5, 0], atol=1e-9)
    np.testing.assert_allclose(f[0, features.TRAJECTORY_DIRECTIONS], [1, 0] * 3, atol=1e-9)
    np.testing.assert_allclose(f[0, features.LEFT_FOOT_POSITION], [0, 0.1, 0.15], atol=1e-9)
    mask = features.candidate_mask(frames, fps)
    assert mask.sum() == frames - 30 and not mask[-30:].any()


def test_median_filter_removes_flicker():
    x = np.array([[0, 0, 1, 0, 0, 1, 1, 1, 0, 1, 1, 1]], bool).T
    assert database.median_filter_bool(x, 3)[:, 0].tolist() == [False, False, False, False, False, True, True,
                                                                 True, True, True, True, True]


# --- capture libraries of other layouts (issue 23 items 3-5) ---------------------------------

@pytest.mark.parametrize("names, parents, expected", [
    # Bandai Namco: a static joint_Root above Hips; UpperLeg/LowerLeg/Foot/Toes with _L/_R
    (["joint_Root", "Hips", "Spine", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L", "UpperLeg_R", "LowerLeg_R",
      "Foot_R", "Toes_R"], [-1, 0, 1, 1, 3, 4, 5, 1, 7, 8, 9],
     ["Hips", "UpperLeg_L", "UpperLeg_R", "Foot_L", "Foot_R", "Toes_L", "Toes_R"]),
    # Hip_L/Knee_L/Ankle_L (the hip joint is the upper leg)
    (["Pelvis", "Hip_L", "Knee_L", "Ankle_L", "Toe_L", "Hip_R", "Knee_R", "Ankle_R", "Toe_R"],
     [-1, 0, 1, 2, 3, 0, 5, 6, 7], ["Pelvis", "Hip_L", "Hip_R", "Ankle_L", "Ankle_R", "Toe_L", "Toe_R"]),
    # ...and with no bone named as hips, under a root: the bone both legs hang from
    (["Reference", "Body", "Hip_L", "Knee_L", "Ankle_L", "Toe_L", "Hip_R", "Knee_R", "Ankle_R", "Toe_R"],
     [-1, 0, 1, 2, 3, 4, 1, 6, 7, 8], ["Body", "Hip_L", "Hip_R", "Ankle_L", "Ankle_R", "Toe_L", "Toe_R"]),
    # Unreal mannequin
    (["root", "pelvis", "spine_01", "thigh_l", "calf_l", "foot_l", "ball_l", "thigh_r", "calf_r", "foot_r", "ball_r"],
     [-1, 0, 1, 1, 3, 4, 5, 1, 7, 8, 9], ["pelvis", "thigh_l", "thigh_r", "foot_l", "foot_r", "ball_l", "ball_r"]),
] + [
    # Mixamo with any mixamorig prefix, and ACCAD/CMU's own names
    ([f"{prefix}{n}" for n in ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg", "RightLeg",
                               "RightFoot", "RightToeBase")], [-1, 0, 1, 2, 3, 0, 5, 6, 7],
     [f"{prefix}{n}" for n in ("Hips", "LeftUpLeg", "RightUpLeg", "LeftFoot", "RightFoot", "LeftToeBase",
                               "RightToeBase")])
    for prefix in ("", "mixamorig:", "mixamorig1:", "mixamorig9:", "mixamorig12_")
])
def test_roles_of_the_capture_conventions(names, parents, expected):
    roles = body_map.capture_roles(names, np.array(parents))
    assert [names[roles[r]] for r in body_map.CAPTURE_ROLES] == expected


def rooted_rig(rig, root="joint_Root"):
    """`rig` under a root bone `root` at the origin (identity rest), as Bandai Namco's files."""
    rest = np.concatenate([np.eye(4)[None], rig.rest])
    return skeleton.Skeleton([root] + list(rig.names), np.r_[-1, rig.parents + 1], rest, np.r_[0.1, rig.lengths])


def rooted_clip(clip, root_motion=None):
    """`clip` on rooted_rig: the hips carry the motion as a location of their own (the root
    stays), or with root_motion (F, 3) the root travels by it and the hips by the rest."""
    from test_matching import walking_clip  # noqa: F401  (the clips these take)
    rig = rooted_rig(clip.skeleton)
    frames = len(clip.rotations)
    rotations = np.concatenate([quat.identity((frames, 1)), clip.rotations], axis=1)
    root = np.zeros((frames, 3)) if root_motion is None else root_motion
    locations = np.zeros((frames, rig.bone_count, 3))
    locations[:, 1] = clip.root_location - root      # the root's rest is the identity: a shift in armature space
    locations[:, 0] = root
    return ClipData(clip.name, clip.fps, rig, rotations, root, locations=locations)


@pytest.mark.parametrize("root_moves", [False, True])
def test_a_root_that_is_not_the_body_builds_the_hips_motion(root_moves):
    """A static root on the floor with the moving hips its child (or a root carrying part
    of the travel): the database is the one of the plain clip, its root motion the hips'."""
    from test_matching import walking_clip
    rig = leg_rig()
    plain = walking_clip(rig, "walk", 1.3, 0.3)
    motion = None if not root_moves else np.c_[np.linspace(0, 2.0, len(plain.rotations)), np.zeros((len(plain.rotations), 2))]
    clip = rooted_clip(plain, motion)
    # Read on its whole skeleton (the hips' location included) it stands where the plain clip does.
    _, whole = fk.forward(clip.skeleton, clip.rotations, clip.root_location, locations=clip.locations)
    _, mine = fk.forward(rig, plain.rotations, plain.root_location)
    np.testing.assert_allclose(whole[:, 1:], mine, atol=1e-9)
    body = body_rooted(clip)
    assert body.skeleton.names == rig.names and body.source_root == "joint_Root" and body.locations is None
    np.testing.assert_allclose(fk.forward(body.skeleton, body.rotations, body.root_location)[1], mine, atol=1e-9)
    a, b = database.build([plain]), database.build([clip])
    assert b.bone_names == a.bone_names and b.roles == a.roles
    for name in ("features", "root_position", "root_velocity", "bone0_position", "contacts", "toe_height"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-6, err_msg=name)
    assert body_rooted(plain) is plain          # hips already the root: unchanged


def test_walks_without_root_motion_are_refused_saying_what_to_set():
    from test_matching import walking_clip
    rig = leg_rig()
    walk = walking_clip(rig, "dataset_walk_normal_001", 1.3, 0.0)
    # The hips role forced onto the motionless root: the database would hold no locomotion.
    clip = rooted_clip(walk)
    with pytest.raises(database.DatabaseError, match=r"named as walks or runs hold almost no root motion.*'joint_Root'"
                                                     r".*Bone 'Hips' moves \(1.3\d m/s\).*set Bone Roles > Hips to "
                                                     r"'Hips' \(it is set to 'joint_Root'\)"):
        database.build([clip], role_overrides={"hips": "joint_Root"})
    # Clips exported "In Place": nothing moves.
    in_place = walking_clip(rig, "Walk_InPlace", 0.0, 0.0)
    with pytest.raises(database.DatabaseError, match=r"look exported 'In Place'"):
        database.build([in_place])
    # One still walk among travelling ones: built, with a warning naming it.
    db = database.build([walk, in_place])
    assert "'Walk_InPlace' (0.00 m/s)" in locomotion_warning(db)
    assert locomotion_warning(database.build([walk])) is None
    # Standing clips are not walks: no refusal.
    database.build([walking_clip(rig, "Idle", 0.0, 0.0)])


def test_styles_named_in_the_file_names_are_clip_tags():
    from core import gait
    still, moving = np.zeros((60, 2)), np.tile([1.2, 0.0], (60, 1))
    turn = np.zeros(60)
    assert gait.clip_tags("dataset-1_walk_tired_001", moving, turn, 30.0) == ("walk", "tired")
    assert gait.clip_tags("dataset-1_run_old_001", np.tile([2.5, 0.0], (60, 1)), turn, 30.0) == ("run", "old")
    assert gait.clip_tags("dataset-1_walk-back_normal_001", -moving, turn, 30.0) == ("walk", "backward", "normal")
    assert gait.clip_tags("dataset-1_dash_normal_001.001", np.tile([3.5, 0.0], (60, 1)), turn, 30.0) == \
        ("run", "normal")
    # Names of the bundled libraries hold no style words: their tags are as before.
    for name in ("Male2_C24_QuickSidestepLeft", "Male2_B16_WalkTurnChange", "Male2_A1_Stand", "16_11"):
        assert gait.style_tags(name) == (), name
    assert gait.clip_tags("Male2_A1_Stand", still, turn, 30.0) == ("stand",)
    assert gait.style_tags("walk-left_old_001 (mirror)") == ("old",)     # sides and the mirror are not styles


def test_a_rest_pose_without_the_legs_side_by_side_mirrors_in_the_pose():
    """Bone offsets along another axis than the limbs' (Bandai Namco's rest pose holds the
    legs one above the other): the mirror plane comes from the pose, and mirroring still
    reflects every joint across one vertical plane."""
    rig = leg_rig()
    lying = np.eye(4)
    lying[:3, :3] = quat.to_matrix(quat.from_axis_angle(np.array([1.0, 0.0, 0.0]), np.pi / 2))
    rig = skeleton.Skeleton(rig.names, rig.parents, lying @ rig.rest, rig.lengths)   # the legs one above the other

    roles = body_map.capture_roles(rig.names, rig.parents)
    local_rest = fk.rest_locals(rig)
    rot, loc = random_pose(rig, seed=5)
    _, p = fk.forward(rig, rot, loc)
    reflect, centre = mirror_plane(rig, roles, p)
    assert reflect[2, 2] == pytest.approx(1.0) and np.linalg.det(reflect) == pytest.approx(-1.0)
    rot_m, loc_m = mirror_pose(rig, roles, rot, loc, local_rest)
    _, pm = fk.forward(rig, rot_m, loc_m)
    partner = skeleton.mirror_indices(rig.names)
    np.testing.assert_allclose(pm, (p[:, partner] - centre) @ reflect.T + centre, atol=1e-9)


def test_forward_kinematics_with_locations_on_every_bone():
    rig = leg_rig()
    rot, loc = random_pose(rig, seed=2)
    locations = np.random.default_rng(4).normal(0.0, 0.05, (len(rot), rig.bone_count, 3))
    g, p = fk.forward(rig, rot, loc, locations=locations)
    back = fk.locations_of(rig, g, p)
    np.testing.assert_allclose(back[:, 1:], locations[:, 1:], atol=1e-12)
    np.testing.assert_allclose(back[:, 0], loc, atol=1e-12)
    np.testing.assert_allclose(fk.forward(rig, rot, loc, locations=np.zeros_like(locations))[1],
                               fk.forward(rig, rot, loc)[1], atol=1e-12)


def test_a_library_of_another_skeleton_is_retargeted_onto_the_databases():
    """Clips of another skeleton (other names, 0.9 times the size, under a static root) join
    the database on its first clip's skeleton (issue 23 item 5): the same walk on both
    builds the same rows, the other one's scaled by the legs' lengths."""
    from test_matching import walking_clip
    rig = leg_rig()
    walk = walking_clip(rig, "Walk_A", 1.3, 0.3)
    names = {"Hips": "Hips", "Spine": "Chest", "LeftUpLeg": "UpperLeg_L", "LeftLeg": "LowerLeg_L",
             "LeftFoot": "Foot_L", "LeftToeBase": "Toes_L", "RightUpLeg": "UpperLeg_R", "RightLeg": "LowerLeg_R",
             "RightFoot": "Foot_R", "RightToeBase": "Toes_R"}
    rest = rig.rest.copy()
    rest[:, :3, 3] *= 0.9
    small = skeleton.Skeleton([names[n] for n in rig.names], rig.parents, rest, rig.lengths * 0.9)
    other = rooted_clip(ClipData("walk_b", walk.fps, small, walk.rotations, walk.root_location * 0.9))
    db = database.build([walk, other])
    assert db.bone_names == rig.names and db.clip_names == ["Walk_A", "Walk_A (mirror)", "walk_b", "walk_b (mirror)"]
    a, b = slice(db.clip_starts[0], db.clip_starts[1]), slice(db.clip_starts[2], db.clip_starts[3])
    for name in ("features", "root_velocity", "bone0_position", "contacts", "toe_height"):
        np.testing.assert_allclose(getattr(db, name)[b], getattr(db, name)[a], atol=1e-6, err_msg=name)
    # The same skeleton with a bone deleted is the same capture edited, not another library: refused.
    cut = skeleton.Skeleton(rig.names[:-1], rig.parents[:-1], rig.rest[:-1], rig.lengths[:-1])
    edited = ClipData("Walk_C", walk.fps, cut, walk.rotations[:, :-1], walk.root_location)
    with pytest.raises(database.DatabaseError, match=r"another skeleton than 'Walk_A' \(missing bones RightToeBase\)"):
        database.build([walk, edited])
