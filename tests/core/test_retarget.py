"""core.retarget: bone maps detected by name for the usual rig conventions, checked with
clear errors, and the transfer exact onto a renamed, re-rolled copy of the source."""

import numpy as np
import pytest

from core import body_map, fk, quat, rest_conversion, retarget
from core.skeleton import Skeleton

# (name, parent, head, tail) of a small humanoid in ACCAD/CMU BVH names, metres, facing -Y.
BODY = [
    ("Hips", None, (0, 0, 0.95), (0, 0, 1.05)),
    ("Spine", "Hips", (0, 0, 1.05), (0, 0, 1.2)),
    ("Spine1", "Spine", (0, 0, 1.2), (0, 0, 1.4)),
    ("Neck", "Spine1", (0, 0, 1.45), (0, 0, 1.55)),
    ("Head", "Neck", (0, 0, 1.55), (0, 0, 1.75)),
    ("LeftShoulder", "Spine1", (0.05, 0, 1.4), (0.18, 0, 1.4)),
    ("LeftArm", "LeftShoulder", (0.18, 0, 1.4), (0.45, 0, 1.4)),
    ("LeftForeArm", "LeftArm", (0.45, 0, 1.4), (0.7, 0, 1.4)),
    ("LeftHand", "LeftForeArm", (0.7, 0, 1.4), (0.8, 0, 1.4)),
    ("LeftUpLeg", "Hips", (0.1, 0, 0.92), (0.1, 0, 0.5)),
    ("LeftLeg", "LeftUpLeg", (0.1, 0, 0.5), (0.1, 0, 0.08)),
    ("LeftFoot", "LeftLeg", (0.1, 0, 0.08), (0.1, -0.12, 0.02)),
    ("LeftToeBase", "LeftFoot", (0.1, -0.12, 0.02), (0.1, -0.18, 0.0)),
]
BODY += [(n.replace("Left", "Right"), p and p.replace("Left", "Right"), (-h[0], h[1], h[2]), (-t[0], t[1], t[2]))
         for n, p, h, t in BODY if "Left" in n]
MIXAMO = {n: "mixamorig:" + {"Spine1": "Spine2", "LeftToeBase": "LeftToeBase"}.get(n, n) for n, *_ in BODY}


def rest_matrix(head, tail, roll):
    y = np.subtract(tail, head, dtype=float)
    y /= np.linalg.norm(y)
    ref = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(y, ref)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    m = np.eye(4)
    r = quat.to_matrix(quat.from_axis_angle(y, roll)) @ np.stack([x, y, z], axis=1)
    m[:3, :3] = r
    m[:3, 3] = head
    return m


def skeleton(body=BODY, rename=None, roll=0.0, scale=1.0, seed=0):
    rng = np.random.default_rng(seed)
    names = [(rename or {}).get(n, n) for n, *_ in body]
    order = [n for n, *_ in body]
    parents = np.array([order.index(p) if p else -1 for _, p, _, _ in body])
    rest = np.array([rest_matrix(np.multiply(h, scale), np.multiply(t, scale), roll * rng.uniform(-1, 1))
                     for _, _, h, t in body])
    lengths = np.array([np.linalg.norm(np.subtract(t, h)) * scale for _, _, h, t in body])
    return Skeleton(names, parents, rest, lengths)


def index_of(skel):
    m = body_map.detect_body_map(skel.names, skel.parents)
    return body_map.check_body_map(m, skel.names, skel.parents, skel.rest)


def random_motion(skel, frames=40, seed=1, angle=0.35, lower_m=0.0):
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None, None] / 30.0        # smooth: a sway of about a second per bone
    phase = rng.uniform(0, 2 * np.pi, (1, skel.bone_count, 3))
    rot = quat.from_scaled_angle_axis(angle * np.sin(2 * np.pi * rng.uniform(0.5, 1.5, phase.shape) * t + phase))
    loc = 0.1 * angle * np.sin(2 * np.pi * t[:, 0] + rng.uniform(0, 6, (1, 3)))
    grot, gpos = fk.forward(skel, rot, loc)
    return grot, gpos - [0.0, 0.0, lower_m]


def test_a_renamed_rerolled_copy_reproduces_the_source_exactly():
    src = skeleton()
    tgt = skeleton(rename=MIXAMO, roll=np.pi)
    r = retarget.Retargeter(src, index_of(src), tgt, index_of(tgt), np.eye(4))
    assert r.scale == pytest.approx(1.0)
    grot, gpos = random_motion(src)
    baked = r.transfer(grot, gpos, np.zeros(2))
    assert r.keyed == list(range(src.bone_count))
    assert np.abs(baked.world_positions - gpos).max() < 1e-9
    # The keys reproduce it through Blender's pose-bone chain on the whole target.
    _, pos = fk.forward(tgt, baked.rotations, baked.root_location)
    assert np.abs(pos - gpos).max() < 1e-9


def test_a_scaled_and_rotated_target_keeps_world_metres_and_its_own_facing():
    src = skeleton()
    tgt = skeleton(roll=0.5, scale=0.5)
    world = np.eye(4)
    world[:3, :3] = quat.to_matrix(quat.from_angle_z(np.pi / 2)) * 2.0      # object scale 2 -> same size
    world[:3, 3] = (3.0, 1.0, 0.0)
    r = retarget.Retargeter(src, index_of(src), tgt, index_of(tgt), world)
    assert r.scale == pytest.approx(1.0)
    grot, gpos = random_motion(src)
    baked = r.transfer(grot, gpos, np.zeros(2))
    assert np.abs(baked.world_positions - gpos).max() < 1e-6


def test_a_child_sized_rig_scales_hips_about_the_start():
    src = skeleton()
    tgt = skeleton(scale=0.6)
    r = retarget.Retargeter(src, index_of(src), tgt, index_of(tgt), np.eye(4))
    assert r.scale == pytest.approx(0.6)
    grot, gpos = random_motion(src)
    origin = np.array([1.0, 2.0])
    tgpos = r.transfer(grot, gpos, origin).world_positions
    expected = gpos.copy()
    expected[..., :2] = origin + 0.6 * (gpos[..., :2] - origin)
    expected[..., 2] *= 0.6
    assert np.abs(tgpos[:, 0] - expected[:, 0]).max() < 1e-9


def test_spine_chains_of_other_lengths_spread_the_rotation():
    src = skeleton()
    body = [b for b in BODY if b[0] != "Spine"]
    body = [(n, "Hips" if p == "Spine" else p, h, t) for n, p, h, t in body]
    tgt = skeleton(body)
    r = retarget.Retargeter(src, index_of(src), tgt, index_of(tgt), np.eye(4))
    grot, gpos = random_motion(src)
    tgrot = r.transfer(grot, gpos, np.zeros(2)).world_rotations
    # The one target spine bone (the chest) turns as the source's chest does.
    chest_t, chest_s = r.skeleton.names.index("Spine1"), src.names.index("Spine1")
    d_t = quat.mul(tgrot[:, chest_t], quat.inv(tgt_rest_rot(tgt, chest_t)))
    d_s = quat.mul(grot[:, chest_s], quat.inv(tgt_rest_rot(src, chest_s)))
    assert np.abs(np.abs(np.sum(d_t * d_s, -1)) - 1).max() < 1e-9


def tgt_rest_rot(skel, i):
    return quat.from_matrix(skel.rest[i, :3, :3])


def test_an_a_pose_target_follows_a_t_pose_source_by_bone_direction():
    src = skeleton()
    a_pose = [(n, p, h, (t[0], t[1], h[2] - abs(t[0] - h[0]) * 0.7) if "Arm" in n or "Hand" in n else t)
              for n, p, h, t in BODY]
    # Heads follow tails: rebuild the arm chain from the tilted bones.
    heads = {}
    fixed = []
    for n, p, h, t in a_pose:
        h = heads.get(n, h)
        if "Arm" in n or "Hand" in n:
            d = np.subtract(BODY[[b[0] for b in BODY].index(n)][3], BODY[[b[0] for b in BODY].index(n)][2])
            t = tuple(np.add(h, [d[0] * 0.7, 0, -abs(d[0]) * 0.7]))
        fixed.append((n, p, h, t))
        for c, cp, *_ in BODY:
            if cp == n and ("Arm" in c or "Hand" in c):
                heads[c] = t
    tgt = skeleton(fixed)
    r = retarget.Retargeter(src, index_of(src), tgt, index_of(tgt), np.eye(4))
    grot, gpos = random_motion(src)
    tgpos = r.transfer(grot, gpos, np.zeros(2)).world_positions
    for side in ("Left", "Right"):
        a, b = src.names.index(f"{side}Arm"), src.names.index(f"{side}ForeArm")
        d_s = gpos[:, b] - gpos[:, a]
        d_t = tgpos[:, b] - tgpos[:, a]
        cos = np.sum(d_s * d_t, -1) / np.linalg.norm(d_s, axis=-1) / np.linalg.norm(d_t, axis=-1)
        assert cos.min() > 1 - 1e-9


@pytest.mark.parametrize("convention", ["mixamo", "mixamo_bare", "unreal", "rigify_meta", "rigify_def", "dot_l"])
def test_roles_are_detected_for_common_conventions(convention):
    if convention.startswith("mixamo"):
        prefix = "mixamorig:" if convention == "mixamo" else ""
        spec = [("Hips", None), ("Spine", "Hips"), ("Spine1", "Spine"), ("Spine2", "Spine1"), ("Neck", "Spine2"),
                ("Head", "Neck")]
        for s in ("Left", "Right"):
            spec += [(f"{s}Shoulder", "Spine2"), (f"{s}Arm", f"{s}Shoulder"), (f"{s}ForeArm", f"{s}Arm"),
                     (f"{s}Hand", f"{s}ForeArm"), (f"{s}HandIndex1", f"{s}Hand"), (f"{s}UpLeg", "Hips"),
                     (f"{s}Leg", f"{s}UpLeg"), (f"{s}Foot", f"{s}Leg"), (f"{s}ToeBase", f"{s}Foot")]
        spec = [(prefix + n, p and prefix + p) for n, p in spec]
        expect = {"hips": "Hips", "chest": "Spine2", "head": "Head", "left_shin": "LeftLeg",
                  "right_toe": "RightToeBase", "left_upperarm": "LeftArm", "left_clavicle": "LeftShoulder"}
        expect = {k: prefix + v for k, v in expect.items()}
    elif convention == "unreal":
        spec = [("root", None), ("pelvis", "root"), ("spine_01", "pelvis"), ("spine_02", "spine_01"),
                ("spine_03", "spine_02"), ("neck_01", "spine_03"), ("head", "neck_01")]
        for s in ("l", "r"):
            spec += [(f"clavicle_{s}", "spine_03"), (f"upperarm_{s}", f"clavicle_{s}"),
                     (f"lowerarm_{s}", f"upperarm_{s}"), (f"hand_{s}", f"lowerarm_{s}"), (f"thigh_{s}", "pelvis"),
                     (f"calf_{s}", f"thigh_{s}"), (f"foot_{s}", f"calf_{s}"), (f"ball_{s}", f"foot_{s}"),
                     (f"ik_foot_{s}", "root")]
        expect = {"hips": "pelvis", "chest": "spine_03", "head": "head", "left_shin": "calf_l",
                  "right_toe": "ball_r", "left_forearm": "lowerarm_l"}
    else:
        pre = "DEF-" if convention == "rigify_def" else ""
        side = {"rigify_meta": ".L", "rigify_def": ".L", "dot_l": ".L"}[convention]
        spec = [(pre + "spine", None)] + [(pre + f"spine.00{i}", pre + ("spine" if i == 1 else f"spine.00{i - 1}"))
                                          for i in range(1, 7)]
        for s in (".L", ".R"):
            spec += [(pre + f"shoulder{s}", pre + "spine.003"), (pre + f"upper_arm{s}", pre + f"shoulder{s}"),
                     (pre + f"forearm{s}", pre + f"upper_arm{s}"), (pre + f"hand{s}", pre + f"forearm{s}"),
                     (pre + f"pelvis{s}", pre + "spine"), (pre + f"thigh{s}", pre + "spine"),
                     (pre + f"shin{s}", pre + f"thigh{s}"), (pre + f"foot{s}", pre + f"shin{s}"),
                     (pre + f"toe{s}", pre + f"foot{s}"), (pre + f"heel.02{s}", pre + f"foot{s}")]
        if convention == "rigify_def":      # DEF- legs come in two segments each
            spec = [(n, p) for n, p in spec]
            spec += [(pre + f"thigh{s}.001", pre + f"thigh{s}") for s in (".L", ".R")]
            spec = [(n, pre + f"thigh{n[-2:]}.001" if n.startswith(pre + "shin") else p) for n, p in spec]
        expect = {"hips": pre + "spine", "chest": pre + "spine.003", "head": pre + "spine.006",
                  "left_shin": pre + "shin.L", "right_toe": pre + "toe.R", "left_upperarm": pre + "upper_arm.L"}
        del side
    names = [n for n, _ in spec]
    parents = np.array([names.index(p) if p else -1 for _, p in spec])
    found = body_map.detect_body_map(names, parents)
    for role, bone in expect.items():
        assert found.get(role) == bone, (convention, role, found.get(role))
    assert set(body_map.REQUIRED_ROLES) <= set(found)


def test_unmapped_bones_between_mapped_ones_are_never_keyed_and_feet_plant_on_the_target():
    """A DEF-style leg (thigh in two segments) and an extra root: only mapped bones are keyed,
    and the legs are re-solved so planted toe tips stay where they landed."""
    src = skeleton()
    body = [("root", None, (0, 0, 0), (0, 0.2, 0))] + [(n, p or "root", h, t) for n, p, h, t in BODY]
    for side, x in (("Left", 0.1), ("Right", -0.1)):      # parents first, as bridge.armature reads them
        at = [b[0] for b in body].index(f"{side}Leg")
        body.insert(at, (f"{side}UpLeg.001", f"{side}UpLeg", (x, 0, 0.71), (x, 0, 0.5)))
        body = [(n, f"{side}UpLeg.001" if n == f"{side}Leg" else p, h, t) for n, p, h, t in body]
    body.append(("prop", "LeftHand", (0.8, 0, 1.4), (0.9, 0, 1.4)))
    tgt = skeleton(body, roll=1.0)
    r = retarget.Retargeter(src, index_of(src), tgt, index_of(tgt), np.eye(4))
    keyed = set(r.skeleton.names)
    assert not keyed & {"root", "LeftUpLeg.001", "RightUpLeg.001", "prop"}
    grot, gpos = random_motion(src, frames=60, angle=0.03, lower_m=0.15)
    baked = r.transfer(grot, gpos, np.zeros(2), rows=np.arange(60))
    contacts = np.zeros((60, 2), bool)
    contacts[10:30, 0] = True
    legs = retarget._LegData(roles={}, contacts=contacts, toe_height=np.zeros((60, 2)))
    planted = r.plant_feet(baked, legs)
    tips = r.toe_tips(planted)
    assert np.all(np.isfinite(planted.rotations))
    assert np.abs(tips[10:30, 0, 2]).max() < 0.01       # on the floor
    before = r.toe_tips(baked)
    moved = np.linalg.norm(np.diff(tips[14:30, 0, :2], axis=0), axis=-1).sum()
    moved_before = np.linalg.norm(np.diff(before[14:30, 0, :2], axis=0), axis=-1).sum()
    assert moved < 0.2 * moved_before, (moved, moved_before)      # and locked (after the lock blends in)


def test_bad_maps_say_what_is_wrong_and_where_to_fix_it():
    skel = skeleton()
    names, parents, rest = skel.names, skel.parents, skel.rest
    good = body_map.detect_body_map(names, parents)
    with pytest.raises(body_map.RetargetError, match="Left Shin.*Bone Map"):
        body_map.check_body_map({k: v for k, v in good.items() if k != "left_shin"}, names, parents, rest)
    with pytest.raises(body_map.RetargetError, match="two roles"):
        body_map.check_body_map({**good, "left_toe": good["left_foot"]}, names, parents, rest)
    with pytest.raises(body_map.RetargetError, match="no such bone"):
        body_map.detect_body_map(names, parents, {"left_foot": "Gone"})
    with pytest.raises(body_map.RetargetError, match="humanoid"):
        body_map.check_body_map(body_map.detect_body_map(["Bone", "Bone.001"], np.array([-1, 0])),
                                ["Bone", "Bone.001"], np.array([-1, 0]), np.stack([np.eye(4)] * 2))
    squashed = rest.copy()
    squashed[names.index("LeftLeg"), :3, 3] = squashed[names.index("LeftUpLeg"), :3, 3]
    with pytest.raises(body_map.RetargetError, match="degenerate"):
        body_map.check_body_map(good, names, parents, squashed)
    with pytest.raises(body_map.RetargetError, match="not below"):
        body_map.check_body_map({**good, "left_shin": "RightLeg", "right_shin": "LeftLeg"}, names, parents, rest)


def test_clips_whose_rest_poses_differ_convert_to_the_reference_skeleton_exactly():
    """One capture whose clips came back from FBX with other rest orientations: same bones,
    hierarchy and bone lengths, the rest posed differently (bones turned up to ~10 degrees,
    other rolls) and the root elsewhere. Converted, the reference skeleton's joints are where
    the clip's are."""
    reference = skeleton()
    rng = np.random.default_rng(3)
    # The clip's rest: the reference posed by a small random pose, re-rolled, root moved.
    turn = quat.from_scaled_angle_axis(rng.normal(0, 0.08, (1, reference.bone_count, 3)))
    grot, gpos = fk.forward(reference, turn, np.array([[0.02, -0.03, 0.01]]))
    roll = quat.from_scaled_angle_axis(np.array([0.0, 1.0, 0.0]) * rng.uniform(-3, 3, (reference.bone_count, 1)))
    rest = np.tile(np.eye(4), (reference.bone_count, 1, 1))
    rest[:, :3, :3] = quat.to_matrix(quat.mul(grot[0], roll))
    rest[:, :3, 3] = gpos[0]
    clip_skel = Skeleton(list(reference.names), reference.parents.copy(), rest, reference.lengths)
    from core.skeleton import skeleton_difference
    assert skeleton_difference(reference, clip_skel, rest=False) is None     # the same bones, other rests
    assert skeleton_difference(reference, clip_skel) is not None      # refused as it was before
    motion = quat.from_scaled_angle_axis(rng.normal(0, 0.3, (30, reference.bone_count, 3)))
    location = rng.normal(0, 0.1, (30, 3))
    world = np.eye(4)
    world[:3, 3] = (0.5, 0.2, 0.0)
    rotations, root = rest_conversion.to_reference_skeleton(clip_skel, world, motion, location, reference, np.eye(4))
    _, want = fk.to_world(world, *fk.forward(clip_skel, motion, location))
    _, got = fk.forward(reference, rotations, root)
    assert np.abs(got - want).max() < 1e-9
    # Another hierarchy is not converted (it keeps the clear "another skeleton" error).
    other = Skeleton(list(reference.names), np.roll(reference.parents, 1), reference.rest, reference.lengths)
    assert skeleton_difference(reference, other, rest=False) == "a different bone hierarchy"


def test_a_continued_transfer_starts_from_the_animation_before_it_and_settles_on_the_bake():
    """Retargeter.continued (core.inertialize.continued_channels): the keyed channels start
    at the pose and velocity the target's own animation has where the bake begins, and
    the offset decays onto the transfer (its half-life START_HALFLIFE_SCALE x 0.1 s)."""
    from core import inertialize
    src = skeleton()
    tgt = skeleton(rename=MIXAMO, roll=np.pi)
    r = retarget.Retargeter(src, index_of(src), tgt, index_of(tgt), np.eye(4))
    baked = r.transfer(*random_motion(src, frames=120), np.zeros(2))
    before = r.transfer(*random_motion(src, frames=11, angle=0.5), np.zeros(2))     # the same sway, larger
    start = inertialize.state_between(before.rotations[9:], before.root_location[9:] + 0.05, 30.0)
    out = r.continued(baked, start, 0.1)

    def turn(a, b):
        return np.linalg.norm(quat.to_scaled_angle_axis(quat.abs(quat.mul(a, quat.inv(b)))), axis=-1)

    assert turn(out.rotations[0], start[0]).max() < 1e-9                     # the start's pose ...
    assert np.all(np.sum(out.rotations[0] * start[0], axis=-1) > 0.0)         # ... and quaternion signs
    assert np.abs(out.root_location[0] - start[2]).max() < 1e-9
    # Its velocity: the first step moves as the animation before it did, not as the bake.
    _, w, _, v = inertialize.state_between(out.rotations[:2], out.root_location[:2], 30.0)
    _, w_bake, _, v_bake = inertialize.state_between(baked.rotations[:2], baked.root_location[:2], 30.0)
    assert np.abs(w - start[1]).max() < 0.2 * np.abs(w_bake - start[1]).max()
    assert np.abs(v - start[3]).max() < 0.2 * np.abs(v_bake - start[3]).max()
    assert turn(out.rotations[-1], baked.rotations[-1]).max() < 1e-2          # settled on the bake after 4 s
    assert np.abs(out.root_location[-1] - baked.root_location[-1]).max() < 1e-3
    # The world pose is the channels' (forward kinematics), as transfer's is.
    _, heads = fk.forward(tgt, out.rotations, out.root_location)
    assert np.abs(out.world_positions - heads).max() < 1e-9


def test_the_source_reference_is_the_capture_pose_that_holds_its_torso_as_the_target_does():
    """core.retarget.closest_reference: an upright target gets the upright candidate, a
    target leaning 60 degrees the one leaning as much (a copy of the capture's own rest)."""
    from types import SimpleNamespace
    rig = SimpleNamespace(index={"hips": 0, "head": 1})

    def pose(lean_deg):
        a = np.radians(lean_deg)
        return quat.identity((2,)), np.array([[0.0, 0.0, 1.0], [np.sin(a) * 0.6, 0.0, 1.0 + np.cos(a) * 0.6]])

    bent, standing = pose(60.0), pose(5.0)
    up = lambda deg: np.array([np.sin(np.radians(deg)), 0.0, np.cos(np.radians(deg))])
    assert retarget.closest_reference(rig, (bent, standing), up(0.0)) is standing
    assert retarget.closest_reference(rig, (bent, standing), up(58.0)) is bent
    assert retarget.closest_reference(rig, (bent,), up(0.0)) is bent


def test_the_standing_row_is_the_middle_of_the_longest_standing_run_within_a_clip():
    from types import SimpleNamespace
    from core.gait import STAND, WALK
    gait = np.array([STAND] * 3 + [WALK] * 2 + [STAND] * 4 + [STAND] * 5 + [WALK])   # clips: 0-8, 9-14
    db = SimpleNamespace(clip_names=["a", "b"], clip_starts=np.array([0, 9, 15]), gait=gait)
    assert retarget.standing_row(db) == 9 + 5 // 2            # the 5-frame run of clip b, not 4 + 5 across clips
    assert retarget.standing_row(SimpleNamespace(clip_names=["a"], clip_starts=np.array([0, 2]),
                                                 gait=np.array([WALK, WALK]))) is None


def humanoid(hips, spine, neck, head, arm, leg, sides=("Left", "Right"), above_hips=(), arm_from=None,
             extra=()):
    """(names, parents, expected role -> name) of a humanoid spelt as a rig convention does.
    arm, leg: [(part or None, name with {s})] from the body outwards (None: a bone between,
    never mapped: twists); {s} is the side word of `sides`; extra: (name, parent) with {s}
    hung anywhere (fingers, end bones, IK bones)."""
    spec, parent = [], None
    for name in (*above_hips, hips, *spine, *neck, head):
        spec.append((name, parent))
        parent = name
    expect = {"hips": hips, "chest": spine[-1], "head": head}
    for side, s in zip(("left", "right"), sides):
        for chain, top in ((arm, arm_from or spine[-1]), (leg, hips)):
            for part, name in chain:
                spec.append((name.format(s=s), top))
                top = name.format(s=s)
                if part:
                    expect[f"{side}_{part}"] = top
        spec += [(n.format(s=s), p.format(s=s)) for n, p in extra]
    names = [n for n, _ in spec]
    return names, np.array([names.index(p) if p else -1 for _, p in spec]), expect


MIXAMO_ARM = [("clavicle", "{s}Shoulder"), ("upperarm", "{s}Arm"), ("forearm", "{s}ForeArm"), ("hand", "{s}Hand")]
MIXAMO_LEG = [("thigh", "{s}UpLeg"), ("shin", "{s}Leg"), ("foot", "{s}Foot"), ("toe", "{s}ToeBase")]
MIXAMO_EXTRA = [("{s}Toe_End", "{s}ToeBase"), ("{s}HandThumb1", "{s}Hand"), ("{s}HandThumb2", "{s}HandThumb1"),
                ("{s}HandIndex1", "{s}Hand"), ("{s}HandIndex2", "{s}HandIndex1")]


def mixamo(prefix):
    p = lambda parts: [(part, prefix + name) for part, name in parts]
    return humanoid(prefix + "Hips", [prefix + n for n in ("Spine", "Spine1", "Spine2")], [prefix + "Neck"],
                    prefix + "Head", p(MIXAMO_ARM), p(MIXAMO_LEG),
                    extra=[(prefix + n, prefix + q) for n, q in MIXAMO_EXTRA + [("HeadTop_End", "Head")]])


TARGET_CONVENTIONS = {
    **{f"mixamo {prefix or 'bare'}": lambda prefix=prefix: mixamo(prefix)
       for prefix in ("mixamorig:", "mixamorig1:", "mixamorig9:", "mixamorig_", "")},
    # BVH's classic layout (CMU in several conversions): the clavicle is LeftCollar and
    # LeftShoulder the upper arm.
    "bvh collar": lambda: humanoid("Hips", ["Chest"], ["Neck"], "Head",
                                   [("clavicle", "{s}Collar"), ("upperarm", "{s}Shoulder"), ("forearm", "{s}Elbow"),
                                    ("hand", "{s}Wrist")],
                                   [("thigh", "{s}Hip"), ("shin", "{s}Knee"), ("foot", "{s}Ankle"), ("toe", "{s}Toe")]),
    # CMU as shipped in data/mocap/cmu: hip joints between the hips and thighs, two necks.
    "cmu": lambda: humanoid("Hips", ["LowerBack", "Spine", "Spine1"], ["Neck", "Neck1"], "Head", MIXAMO_ARM,
                            [(None, "{s[0]}HipJoint"), *MIXAMO_LEG],
                            extra=[("{s}FingerBase", "{s}Hand"), ("{s[0]}Thumb", "{s}Hand")]),
    # Unity humanoid names, as glTF and FBX game characters spell them.
    "unity": lambda: humanoid("Hips", ["Spine", "Chest", "UpperChest"], ["Neck"], "Head",
                              [("clavicle", "Shoulder_{s}"), ("upperarm", "UpperArm_{s}"),
                               ("forearm", "LowerArm_{s}"), ("hand", "Hand_{s}")],
                              [("thigh", "UpperLeg_{s}"), ("shin", "LowerLeg_{s}"), ("foot", "Foot_{s}"),
                               ("toe", "Toes_{s}")], sides=("L", "R")),
    # A low-poly game character: a one-bone spine, no clavicles, joints named.
    "game joints": lambda: humanoid("Pelvis", ["Spine"], ["Neck"], "Head",
                                    [("upperarm", "Shoulder_{s}"), ("forearm", "Elbow_{s}"), ("hand", "Wrist_{s}")],
                                    [("thigh", "Hip_{s}"), ("shin", "Knee_{s}"), ("foot", "Ankle_{s}"),
                                     ("toe", "Toe_{s}")], sides=("L", "R")),
    # Unreal's mannequin (UE5): twist bones and IK bones beside the chains.
    "unreal": lambda: humanoid("pelvis", ["spine_01", "spine_02", "spine_03", "spine_04", "spine_05"],
                               ["neck_01", "neck_02"], "head",
                               [("clavicle", "clavicle_{s}"), ("upperarm", "upperarm_{s}"),
                                ("forearm", "lowerarm_{s}"), ("hand", "hand_{s}")],
                               [("thigh", "thigh_{s}"), ("shin", "calf_{s}"), ("foot", "foot_{s}"),
                                ("toe", "ball_{s}")], sides=("l", "r"), above_hips=["root"],
                               extra=[("upperarm_twist_01_{s}", "upperarm_{s}"), ("calf_twist_01_{s}", "calf_{s}"),
                                      ("ik_foot_{s}", "root"), ("thumb_01_{s}", "hand_{s}")]),
    # Character Creator: the hips above the pelvis the thighs hang from.
    "character creator": lambda: humanoid("CC_Base_Hip", ["CC_Base_Waist", "CC_Base_Spine01", "CC_Base_Spine02"],
                                          ["CC_Base_NeckTwist01", "CC_Base_NeckTwist02"], "CC_Base_Head",
                                          [("clavicle", "CC_Base_{s}_Clavicle"), ("upperarm", "CC_Base_{s}_Upperarm"),
                                           ("forearm", "CC_Base_{s}_Forearm"), ("hand", "CC_Base_{s}_Hand")],
                                          [(None, "CC_Base_Pelvis{s}"), ("thigh", "CC_Base_{s}_Thigh"),
                                           ("shin", "CC_Base_{s}_Calf"), ("foot", "CC_Base_{s}_Foot"),
                                           ("toe", "CC_Base_{s}_ToeBase")], sides=("L", "R"),
                                          above_hips=["CC_Base_BoneRoot"]),
    # VRoid (VRM exported to glTF).
    "vroid": lambda: humanoid("J_Bip_C_Hips", ["J_Bip_C_Spine", "J_Bip_C_Chest", "J_Bip_C_UpperChest"],
                              ["J_Bip_C_Neck"], "J_Bip_C_Head",
                              [("clavicle", "J_Bip_{s}_Shoulder"), ("upperarm", "J_Bip_{s}_UpperArm"),
                               ("forearm", "J_Bip_{s}_LowerArm"), ("hand", "J_Bip_{s}_Hand")],
                              [("thigh", "J_Bip_{s}_UpperLeg"), ("shin", "J_Bip_{s}_LowerLeg"),
                               ("foot", "J_Bip_{s}_Foot"), ("toe", "J_Bip_{s}_ToeBase")], sides=("L", "R"),
                              above_hips=["Root"]),
    # 3ds Max Biped: the clavicles hang from the neck.
    "biped": lambda: humanoid("Bip01 Pelvis", ["Bip01 Spine", "Bip01 Spine1", "Bip01 Spine2"], ["Bip01 Neck"],
                              "Bip01 Head", [("clavicle", "Bip01 {s} Clavicle"), ("upperarm", "Bip01 {s} UpperArm"),
                                             ("forearm", "Bip01 {s} Forearm"), ("hand", "Bip01 {s} Hand")],
                              [("thigh", "Bip01 {s} Thigh"), ("shin", "Bip01 {s} Calf"), ("foot", "Bip01 {s} Foot"),
                               ("toe", "Bip01 {s} Toe0")], sides=("L", "R"), above_hips=["Bip01"],
                              arm_from="Bip01 Neck"),
    # Daz Genesis: bend and twist halves of each limb bone.
    "daz": lambda: humanoid("hip", ["abdomenLower", "abdomenUpper", "chestLower", "chestUpper"],
                            ["neckLower", "neckUpper"], "head",
                            [("clavicle", "{s}Collar"), ("upperarm", "{s}ShldrBend"), (None, "{s}ShldrTwist"),
                             ("forearm", "{s}ForearmBend"), (None, "{s}ForearmTwist"), ("hand", "{s}Hand")],
                            [(None, "pelvis{s}"), ("thigh", "{s}ThighBend"), (None, "{s}ThighTwist"),
                             ("shin", "{s}Shin"), ("foot", "{s}Foot"), ("toe", "{s}Toe")], sides=("l", "r")),
}


@pytest.mark.parametrize("convention", list(TARGET_CONVENTIONS))
def test_every_role_of_a_target_is_detected_for_the_rigs_users_bring(convention):
    names, parents, expect = TARGET_CONVENTIONS[convention]()
    found = body_map.detect_body_map(names, parents)
    wrong = {role: (found.get(role), bone) for role, bone in expect.items() if found.get(role) != bone}
    assert not wrong and set(found) == set(expect), (convention, wrong, set(found) ^ set(expect))
    rest = np.stack([np.eye(4)] * len(names))
    rest[:, :3, 3] = np.arange(len(names))[:, None] * [0.01, 0.02, 0.03]     # distinct heads
    index = body_map.check_body_map(found, names, parents, rest)
    neck = body_map.chain_between(parents, index["head"], index["chest"])
    assert [names[i] for i in neck][-1] == expect["head"] and len(neck) >= 2, neck   # the neck lies between


def test_a_rigify_bone_map_takes_deformation_bones_as_the_controls_that_drive_them():
    names = list(body_map.RIGIFY_CONTROL_PARENTS)
    parents = np.array([names.index(p) if p else -1 for p in body_map.RIGIFY_CONTROL_PARENTS.values()])
    found = body_map.detect_body_map(names, parents, {"left_thigh": "DEF-thigh.L.001", "right_hand": "ORG-hand.R",
                                                      "chest": "DEF-spine.003", "hips": "torso"})
    assert found == body_map.RIGIFY_CONTROLS
    with pytest.raises(body_map.RetargetError, match="Rigify rig.*'thigh_fk.L'.*DEF- or ORG-.*Bone Map"):
        body_map.detect_body_map(names, parents, {"left_thigh": "MCH-thigh_ik.L"})


def _chain(rests):
    """A three-bone chain (root, a one-child bone, a leaf) along +y with rest rotations
    `rests` (3, 4): the same skeleton, its bones rolled as `rests` says."""
    rest = np.tile(np.eye(4), (3, 1, 1))
    for i in range(3):
        rest[i, :3, :3] = quat.to_matrix(rests[i])
        rest[i, :3, 3] = (0.0, 0.3 * i, 1.0)
    return Skeleton(["a", "b", "c"], np.array([-1, 0, 1]), rest, np.array([0.3, 0.3, 0.1]))


def test_a_clip_whose_bones_are_rolled_otherwise_keeps_its_bones_world_rotations():
    """Each clip of one capture exported to FBX alone comes back with its own bone rolls:
    converted onto the first clip's skeleton (to_reference_skeleton), every bone keeps the
    source's world rotation, roll included, where one direction is all that aligns it (a
    bone with one child, a leaf). With the roll left to the shortest arc the one-child bone
    and the leaf were turned 120 and 70 degrees about themselves (a transition between two
    clips then blended that twist and swung the limb below)."""
    y = np.array([0.0, 1.0, 0.0])
    reference = _chain(quat.normalize(np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))))
    rolled = quat.from_axis_angle(np.tile(y, (3, 1)), np.radians([0.0, 120.0, 70.0]))
    source = _chain(rolled)
    rng = np.random.default_rng(3)
    rotations = quat.normalize(np.tile([1.0, 0.0, 0.0, 0.0], (20, 3, 1)) + 0.3 * rng.normal(size=(20, 3, 4)))
    root = rng.normal(size=(20, 3)) * 0.1
    out_rot, out_loc = rest_conversion.to_reference_skeleton(source, np.eye(4), rotations, root, reference, np.eye(4))
    s_rot, s_pos = fk.forward(source, rotations, root)
    r_rot, r_pos = fk.forward(reference, out_rot, out_loc)
    assert np.abs(r_pos - s_pos).max() < 1e-9
    angle = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(r_rot * s_rot, axis=-1)), 0.0, 1.0)))
    assert angle.max() < 1e-4, angle.max(axis=0)


def test_the_path_in_capture_space_keeps_where_the_drawing_paused():
    """A rig at another size (retargeted, or the capture's skeleton scaled) follows the
    path scaled into capture space: its drawn pauses come along, at the scaled distance
    and for the same seconds (the clock stands there, core.path)."""
    from core.path import Path
    s = np.linspace(0.0, 10.0, 101)
    path = Path(points=np.stack([s, np.zeros_like(s)], axis=1), arclength=s, speed=np.full(101, 1.4), timed=True,
                length=10.0, pauses=((5.0, 2.0),))
    scaled = retarget.path_in_capture_space(path, (0.0, 0.0), 2.0)
    assert scaled.pauses == ((2.5, 2.0),)
    assert scaled.length == 5.0 and np.allclose(scaled.points[-1], (5.0, 0.0))
