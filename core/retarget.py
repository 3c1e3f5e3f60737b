"""Retargeting: the motion matched on the capture skeleton, transferred onto another
humanoid's own bones (pure numpy).

The bone map is one bone per body role (BODY_ROLES); the spine is the chain of bones
from the hips up to the chest, the neck the chain from the chest up to the head, of any
length on either side (rotation is spread along chains of different length).

Transfer, per mapped bone, in world space (after the offsets of Unreal's IK Retargeter
and of Auto-Rig Pro's remap, written here from the idea, not their code):
    target_world(t) = D(t) . A . Y . target_reference
where D(t) = source_world(t) . source_reference^-1 is the source bone's rotation away
from its reference pose, Y turns the target's reference about the vertical so it faces
where the source's faces, and A (limbs only) turns the target bone's reference direction
onto the source bone's, so a T-pose rig follows an A-pose capture (twist is kept as the
target's reference has it). The hips, spine, neck and head have no A: their references
must be the same pose. The target's is its rest pose unless another is given (a frame of
the target); the source's is whichever of the capture's poses (capture_references: its
rest, and its standing pose) holds its torso as the target's does (closest_reference).
An upright rig (Rigify, Mixamo, Unreal) is so matched against the capture standing: the
ACCAD files' rest bends the spine about 60 degrees forward, and against it an upright
rig's torso would bend back by as much; a copy of the capture's own skeleton against its
rest.

Proportions: the scale k = target leg length / source leg length. The path is matched
in capture space (scaled by 1/k about the start), and hips translation and root motion
come back scaled by k about the start, so the drawn path and speed stay in world metres.
Feet are then solved on the target's own legs by core.footlock.lock_feet: toe tips
locked while in contact and at the capture's toe height (scaled; moved so that where the
captured stand's toes touch its floor, the target's touch where its reference pose has
them), two-bone IK on the target's thigh, shin and foot.
"""

import re
from dataclasses import dataclass, is_dataclass, replace

import numpy as np

from . import fk, ik, quat
from .errors import MotionMatchingError
from .footlock import lock_feet, stand_toe_height_m
from .inertialize import continued_channels
from .output import BakedMotion
from .skeleton import SIDE_WORDS, Skeleton, normalise_name

SIDES = ("left", "right")
LIMB_PARTS = ("clavicle", "upperarm", "forearm", "hand", "thigh", "shin", "foot", "toe")
BODY_ROLES = ("hips", "chest", "head") + tuple(f"{s}_{p}" for s in SIDES for p in LIMB_PARTS)
REQUIRED_ROLES = ("hips",) + tuple(f"{s}_{p}" for s in SIDES for p in ("thigh", "shin", "foot"))
ROLE_LABELS = {
    "hips": "Hips", "chest": "Chest (top of spine)", "head": "Head",
    **{f"{s}_{p}": f"{s.title()} {label}" for s in SIDES for p, label in (
        ("clavicle", "Clavicle"), ("upperarm", "Upper Arm"), ("forearm", "Forearm"), ("hand", "Hand"),
        ("thigh", "Thigh"), ("shin", "Shin"), ("foot", "Foot"), ("toe", "Toe"))},
}
# The target's bone names, tried per part in this order on target_name(bone): lower case,
# without rig prefixes (mixamorig:, mixamorig1:, DEF-, Bip01, CC_Base_, J_Bip_, ...) and
# separators, '.L'/'_l'/' L' -> 'l'. {side} is 'left'/'right' or 'l'/'r'. Mixamo and
# Ready Player Me (LeftUpLeg, LeftLeg, LeftShoulder, LeftArm), Unreal (thigh_l, calf_l,
# ball_l, clavicle_l, upperarm_l, lowerarm_l), Unity and glTF game rigs (UpperLeg_L,
# LowerLeg_L, Toes_L, Shoulder_L, UpperArm_L, LowerArm_L), BVH (LeftHip, LeftKnee,
# LeftAnkle, LeftCollar, LeftShoulder = upper arm, LeftElbow, LeftWrist), Daz (lShldrBend),
# Character Creator, 3ds Max Biped, Rigify, VRoid. The arms are then read along the chain
# from the chest to the hand (detect_arm), so 'shoulder' is the clavicle or the upper arm
# as the hierarchy says.
PART_PATTERNS = {
    "thigh": ["{side}upleg", "upleg{side}", "{side}thigh", "thigh{side}", "{side}upperleg", "upperleg{side}",
              "{side}thighbend", "{side}femur", "femur{side}", "{side}hip", "hip{side}", "{side}leg", "leg{side}"],
    "shin": ["{side}leg", "leg{side}", "{side}shin", "shin{side}", "calf{side}", "{side}calf", "{side}lowerleg",
             "lowerleg{side}", "{side}knee", "knee{side}", "{side}tibia", "tibia{side}"],
    "foot": ["{side}foot", "foot{side}", "{side}ankle", "ankle{side}"],
    "toe": ["{side}toebase", "toebase{side}", "{side}toe", "toe{side}", "{side}toes", "toes{side}", "{side}ball",
            "ball{side}", "{side}toe0", "toe0{side}", "{side}toe01", "toe01{side}"],
    "clavicle": ["{side}clavicle", "clavicle{side}", "{side}collar", "collar{side}", "{side}collarbone",
                 "{side}shoulder", "shoulder{side}"],
    "upperarm": ["{side}arm", "arm{side}", "{side}upperarm", "upperarm{side}", "{side}shldrbend", "{side}shldr",
                 "shldr{side}", "{side}humerus", "humerus{side}"],
    "forearm": ["{side}forearm", "forearm{side}", "{side}lowerarm", "lowerarm{side}", "{side}forearmbend",
                "{side}elbow", "elbow{side}", "{side}radius", "radius{side}"],
    "hand": ["{side}hand", "hand{side}", "{side}wrist", "wrist{side}"],
}
HIPS_NAMES = ("hips", "hip", "pelvis")
HEAD_NAMES = ("head",)
NECK_NAME = "neck"           # neck, neck01, Neck1: never the chest
CHEST_NAMES = ("chest", "spine2", "spine03", "spine3", "upperchest", "spine1")
TARGET_PREFIXES = re.compile(r"^(cc_base_|j_bip_)", re.I)   # Character Creator, VRoid (then normalise_name's)
# Rigify's meta-rig and its DEF-/ORG- bones: the spine is one chain of numbered bones.
RIGIFY_SPINE = {"hips": "spine", "chest": "spine.003", "head": "spine.006"}
MIN_BONE_M = 1e-4            # a leg segment shorter than this is degenerate
STANDS_ON_FLOOR_BELOW_M = 0.03   # a reference pose with its toe tips higher above z = 0 does not stand
                                 # on the floor (a capture's rest pose: toe tips 4-6 cm up, feet tilted)

# A rig generated by Rigify: its DEF- bones follow controls through constraints, so the
# bake keys controls, as an animator would: the torso (location and rotation: the whole
# body), the chest, neck and head, the shoulders and the FK arm and leg controls (with the
# IK/FK switches at FK, RIGIFY_SWITCHES). The hips control and the spine's FK controls stay
# at rest. RIGIFY_CONTROL_PARENTS is how each control follows another once Rigify's
# mechanism bones are evaluated: exact for the torso and the limbs below their first
# control; the chest reaches the shoulders and neck through Rigify's spine blend
# (3/4 of its turn), so the upper spine is approximate.
RIGIFY_CONTROLS = {"hips": "torso", "chest": "chest", "head": "head",
                   **{f"{s}_{p}": f"{bone}.{s[0].upper()}" for s in ("left", "right") for p, bone in (
                       ("clavicle", "shoulder"), ("upperarm", "upper_arm_fk"), ("forearm", "forearm_fk"),
                       ("hand", "hand_fk"), ("thigh", "thigh_fk"), ("shin", "shin_fk"), ("foot", "foot_fk"),
                       ("toe", "toe_fk"))}}
RIGIFY_CONTROL_PARENTS = {"torso": None, "chest": "torso", "neck": "chest", "head": "neck",
                          **{f"{bone}.{x}": f"{parent}.{x}" if parent not in ("torso", "chest") else parent
                             for x in ("L", "R") for bone, parent in (
                                 ("shoulder", "chest"), ("upper_arm_fk", "shoulder"), ("forearm_fk", "upper_arm_fk"),
                                 ("hand_fk", "forearm_fk"), ("thigh_fk", "torso"), ("shin_fk", "thigh_fk"),
                                 ("foot_fk", "shin_fk"), ("toe_fk", "foot_fk"))}}
# The keyed control that moves each of the meta-rig's bones, so a map may name a Rigify
# rig's DEF-/ORG- bones (DEF-thigh.L and its segment DEF-thigh.L.001 -> thigh_fk.L).
# The lower spine follows the torso, the upper the chest (Rigify's spine blend).
RIGIFY_DRIVERS = {"spine": "torso", "spine.001": "torso", "spine.002": "chest", "spine.003": "chest",
                  "spine.004": "neck", "spine.005": "neck", "spine.006": "head",
                  **{f"{bone}.{x}": f"{control}.{x}" for x in ("L", "R") for bone, control in (
                      ("shoulder", "shoulder"), ("upper_arm", "upper_arm_fk"), ("forearm", "forearm_fk"),
                      ("hand", "hand_fk"), ("thigh", "thigh_fk"), ("shin", "shin_fk"), ("foot", "foot_fk"),
                      ("toe", "toe_fk"))}}
# (bone, custom property, value) keyed with the bake on a Rigify rig: FK legs and arms,
# neck and head following the chest.
RIGIFY_SWITCHES = tuple((f"{limb}_parent.{x}", "IK_FK", 1.0) for limb in ("thigh", "upper_arm") for x in ("L", "R")) + \
    (("torso", "neck_follow", 1.0), ("torso", "head_follow", 1.0))


class RetargetError(MotionMatchingError):
    pass


def is_rigify_rig(names):
    """True for a rig generated by Rigify (its controls and DEF- bones are there)."""
    names = set(names)
    return all(b in names for b in RIGIFY_CONTROL_PARENTS) and "DEF-thigh.L" in names


def rigify_control_skeleton(full):
    """The Rigify rig's keyed controls as a Skeleton of their own (RIGIFY_CONTROL_PARENTS),
    rest matrices and lengths from the full skeleton `full`."""
    names = list(RIGIFY_CONTROL_PARENTS)
    index = [full.names.index(n) for n in names]
    parents = np.array([names.index(p) if p else -1 for p in RIGIFY_CONTROL_PARENTS.values()])
    lengths = full.lengths[index] if full.lengths is not None else None
    return Skeleton(names, parents, full.rest[index], lengths)


def rigify_control_of(bone):
    """The keyed control (RIGIFY_CONTROL_PARENTS) that moves bone `bone` of a Rigify rig:
    the control itself, or the one driving a DEF-/ORG- bone (RIGIFY_DRIVERS, a segment
    '.001' as its bone); None for any other bone (MCH-, IK, tweak)."""
    if bone in RIGIFY_CONTROL_PARENTS:
        return bone
    match = re.fullmatch(r"(?:DEF|ORG)-(.+?)(\.\d{3})?", bone)
    if match is None:
        return None
    return RIGIFY_DRIVERS.get(match.group(1) + (match.group(2) or "")) or RIGIFY_DRIVERS.get(match.group(1))


def _rigify_overrides(overrides):
    """role -> keyed control of a map set by hand on a Rigify rig (rigify_control_of)."""
    out = {}
    for role, bone in overrides.items():
        control = rigify_control_of(bone)
        if control is None:
            example = RIGIFY_CONTROLS.get(role, "thigh_fk.L")
            raise RetargetError(f"The bone map names '{bone}' for {ROLE_LABELS[role]}, but on a Rigify rig the bake "
                                f"keys its controls: pick the control (such as '{example}') or the DEF- or ORG- "
                                f"bone it drives in Bake > Bone Map")
        out[role] = control
    return out


def target_name(name):
    """A target bone's name as PART_PATTERNS spell it (core.skeleton.normalise_name after
    the game rigs' prefixes, TARGET_PREFIXES)."""
    return normalise_name(TARGET_PREFIXES.sub("", name.strip()))


def _side_candidates(part, side):
    return [p.format(side=s) for p in PART_PATTERNS[part] for s in SIDE_WORDS[side]]


def _ancestors(parents, i):
    out = []
    while i >= 0:
        out.append(i)
        i = parents[i]
    return out


def chain_between(parents, top, bottom):
    """The bones from `top` (inclusive) down to its ancestor `bottom` (exclusive), ordered
    from `bottom` upwards; None when `bottom` is not an ancestor of `top`."""
    up = _ancestors(parents, top)
    if bottom not in up[1:]:
        return None
    return up[:up.index(bottom)][::-1]


def common_ancestor(parents, bones):
    """The lowest bone that is `bones`' own or ancestor of all of them; None when none is."""
    shared = _ancestors(parents, bones[0])
    for b in bones[1:]:
        up = set(_ancestors(parents, b))
        shared = [i for i in shared if i in up]
    return shared[0] if shared else None


class _Names:
    """A target's bones by name (target_name) and hierarchy, for detect_body_map."""

    def __init__(self, names, parents):
        self.names, self.parents = list(names), np.asarray(parents)
        self.norm = [target_name(n) for n in names]
        self.lookup = {n: i for i, n in enumerate(names)}

    def first(self, candidates, among=None, exclude=()):
        """The first bone (index) whose name is a candidate, in candidate order; among:
        only these indices."""
        among = range(len(self.names)) if among is None else among
        for c in candidates:
            for i in among:
                if self.norm[i] == c and self.names[i] not in exclude:
                    return i
        return None

    def fill(self, found, role, candidates, among=None):
        """found[role] = the first bone named as a candidate and in no other role, if any
        and the role is not set yet."""
        i = None if role in found else self.first(candidates, among, exclude=set(found.values()))
        if i is not None:
            found[role] = self.names[i]


def detect_leg(bones, found, side):
    """Fill `found` (role -> name) with the leg of `side`: thigh and foot by name, the toe
    by name below the foot, the shin by name between thigh and foot, else the middle bone
    between them."""
    bones.fill(found, f"{side}_thigh", _side_candidates("thigh", side))
    bones.fill(found, f"{side}_foot", _side_candidates("foot", side))
    thigh, foot = (bones.lookup.get(found.get(f"{side}_{p}")) for p in ("thigh", "foot"))
    if foot is not None:
        below = [i for i in range(len(bones.names)) if chain_between(bones.parents, i, foot)]
        bones.fill(found, f"{side}_toe", _side_candidates("toe", side), among=below)
    between = chain_between(bones.parents, foot, thigh) if thigh is not None and foot is not None else None
    if f"{side}_shin" not in found and between and len(between) >= 2:
        mids = between[:-1]
        named = bones.first(_side_candidates("shin", side), among=mids)
        found[f"{side}_shin"] = bones.names[named if named is not None else mids[len(mids) // 2]]


def detect_hips(bones, found):
    """The hips: the bone both thighs hang from (their lowest common ancestor), or a bone
    named as hips above it (Character Creator's Hip above its Pelvis); by name alone when
    the thighs are not both known."""
    if "hips" in found:
        return
    named = bones.first(HIPS_NAMES)
    thighs = [found.get(f"{s}_thigh") for s in SIDES]
    if all(thighs):
        common = common_ancestor(bones.parents, [bones.lookup[t] for t in thighs])
        if common is not None and common not in (bones.lookup[t] for t in thighs):
            above = _ancestors(bones.parents, common)
            named = named if named in above else common
    if named is not None:
        found["hips"] = bones.names[named]


def detect_chest(bones, found):
    """The chest: the spine bone the neck and both arms hang from (the lowest common
    ancestor of the head and the hands, below the hips; below a neck where the clavicles
    hang from it, as on 3ds Max's Biped); by name when those are not known. So a clavicle
    is never the chest (BVH's LeftCollar -> LeftShoulder, the upper arm)."""
    if "chest" in found:
        return
    hips = bones.lookup.get(found.get("hips"))
    ends = [bones.lookup[found[r]] for r in ("left_hand", "right_hand", "head") if r in found]
    chest = None
    if len(ends) >= 2:
        chest = common_ancestor(bones.parents, ends)
        while chest is not None and bones.norm[chest].startswith(NECK_NAME):
            chest = bones.parents[chest] if bones.parents[chest] >= 0 else None
        if chest is None or chest in ends or hips is not None and hips not in _ancestors(bones.parents, chest)[1:]:
            chest = None
    if chest is None:
        chest = bones.first(CHEST_NAMES, exclude=set(found.values()))
    if chest is not None:
        found["chest"] = bones.names[chest]


def detect_arm(bones, found, side):
    """Fill `found` with the arm of `side` ending at its hand: along the chain from the
    chest to the hand, the forearm, the upper arm and the clavicle in turn, each by name in
    what is left of the chain above the last, else the next bone up; without that chain,
    each by name."""
    taken = set(found.values())
    hand, chest = bones.lookup.get(found.get(f"{side}_hand")), bones.lookup.get(found.get("chest"))
    chain = chain_between(bones.parents, hand, chest) if hand is not None and chest is not None else None
    above = chain[:-1] if chain else None          # chest (excluded) .. hand (excluded), outwards
    for part in ("forearm", "upperarm", "clavicle"):
        role = f"{side}_{part}"
        if role in found:
            i = bones.lookup[found[role]]
        elif above is None:
            i = bones.first(_side_candidates(part, side), exclude=taken)
        elif above:
            i = bones.first(_side_candidates(part, side), among=above, exclude=taken)
            i = above[-1] if i is None else i
        else:
            break
        if i is None:
            continue
        found[role] = bones.names[i]
        taken.add(bones.names[i])
        if above is not None and i in above:
            above = above[:above.index(i)]


def detect_body_map(names, parents, overrides=None):
    """role -> bone name for every role found (BODY_ROLES), overrides (role -> name) first.

    Legs by name (detect_leg), the hips where the thighs meet (detect_hips), the chest
    where the neck and arms meet (detect_chest), the arms along the chest-to-hand chain
    (detect_arm). On a Rigify rig (its bones, or its keyed controls only) the map is its
    controls; a bone set by hand there may be a control or the DEF-/ORG- bone it drives.
    Raises RetargetError for a map that names a bone the armature lacks. Roles not found
    are left out (see check_body_map)."""
    overrides = {r: b for r, b in (overrides or {}).items() if b}
    for role in overrides:
        if role not in BODY_ROLES:
            raise RetargetError(f"Unknown bone-map role '{role}'")
    if is_rigify_rig(names) or set(RIGIFY_CONTROL_PARENTS) == set(names):
        return {**RIGIFY_CONTROLS, **_rigify_overrides(overrides)}
    for role, bone in overrides.items():
        if bone not in names:
            raise RetargetError(f"The bone map names bone '{bone}' for {ROLE_LABELS[role]}, but the armature "
                                f"has no such bone (renamed or deleted?): pick another in Bake > Bone Map")
    bones = _Names(names, parents)
    found = dict(overrides)
    for prefix in ("", "DEF-", "ORG-"):      # Rigify's numbered spine (meta-rig, DEF-/ORG- bones)
        if all(prefix + b in bones.lookup for b in RIGIFY_SPINE.values()) and prefix + "thigh.L" in bones.lookup:
            found = {**{role: prefix + bone for role, bone in RIGIFY_SPINE.items()}, **found}
            break
    for side in SIDES:
        detect_leg(bones, found, side)
    detect_hips(bones, found)
    bones.fill(found, "head", HEAD_NAMES)
    for side in SIDES:
        bones.fill(found, f"{side}_hand", _side_candidates("hand", side))
    detect_chest(bones, found)
    for side in SIDES:
        detect_arm(bones, found, side)
    return found


def check_body_map(body_map, names, parents, rest, armature_name="the target"):
    """role -> bone index, checked: required roles present, no bone in two roles, chains
    connected and not degenerate. RetargetError with what is wrong and where to fix it."""
    parents = np.asarray(parents)
    lookup = {n: i for i, n in enumerate(names)}
    seen = {}
    for role, bone in body_map.items():
        if bone not in lookup:
            raise RetargetError(f"The bone map names bone '{bone}' for {ROLE_LABELS[role]}, but '{armature_name}' "
                                f"has no such bone (renamed or deleted?): pick another in Bake > Bone Map")
        if bone in seen:
            raise RetargetError(f"Bone '{bone}' is mapped to two roles, {ROLE_LABELS[seen[bone]]} and "
                                f"{ROLE_LABELS[role]}: give each role its own bone in Bake > Bone Map")
        seen[bone] = role
    found_required = [r for r in REQUIRED_ROLES if r in body_map]
    if len(found_required) <= 1:
        raise RetargetError(f"'{armature_name}' does not look like a humanoid armature: no hips and legs "
                            f"were found among its bones. Bake onto a humanoid rig, or set its bones in "
                            f"Bake > Bone Map")
    missing = [ROLE_LABELS[r] for r in REQUIRED_ROLES if r not in body_map]
    if missing:
        raise RetargetError(f"Cannot map the legs of '{armature_name}': no bone for {', '.join(missing)}. "
                            f"Set them in Bake > Bone Map")
    index = {role: lookup[bone] for role, bone in body_map.items()}
    heads = rest[:, :3, 3]

    def require_chain(lower, upper, label):
        if chain_between(parents, index[upper], index[lower]) is None:
            raise RetargetError(f"{ROLE_LABELS[upper]} '{body_map[upper]}' is not below {ROLE_LABELS[lower]} "
                                f"'{body_map[lower]}' in the hierarchy of '{armature_name}': fix the {label} "
                                f"in Bake > Bone Map")
        if np.linalg.norm(heads[index[upper]] - heads[index[lower]]) < MIN_BONE_M:
            raise RetargetError(f"The {label} of '{armature_name}' is degenerate: {ROLE_LABELS[lower]} "
                                f"'{body_map[lower]}' and {ROLE_LABELS[upper]} '{body_map[upper]}' start at the "
                                f"same point (zero length). Map bones that span the limb in Bake > Bone Map")

    for side in SIDES:
        require_chain("hips", f"{side}_thigh", f"{side} leg")
        require_chain(f"{side}_thigh", f"{side}_shin", f"{side} leg")
        require_chain(f"{side}_shin", f"{side}_foot", f"{side} leg")
        if f"{side}_toe" in index:
            require_chain(f"{side}_foot", f"{side}_toe", f"{side} foot")
        arm = [r for r in (f"{side}_clavicle", f"{side}_upperarm", f"{side}_forearm", f"{side}_hand") if r in index]
        for lower, upper in zip(arm, arm[1:]):
            require_chain(lower, upper, f"{side} arm")
    if "chest" in index:
        require_chain("hips", "chest", "spine")
        if "head" in index:
            require_chain("chest", "head", "neck")
    return index


def global_pose(skeleton, rotations=None, root_location=None):
    """Armature-space rotations (B, 4) and heads (B, 3) of one pose (rest when None)."""
    b = skeleton.bone_count
    rot = quat.identity((1, b)) if rotations is None else rotations[None]
    loc = np.zeros((1, 3)) if root_location is None else root_location[None]
    grot, gpos = fk.forward(skeleton, rot, loc)
    return grot[0], gpos[0]


def _keyed_skeleton(target, keyed):
    """The keyed bones of `target` as a skeleton of their own, each parented to its nearest
    keyed ancestor: with the bones between at rest relative to their parents (they are
    never keyed), its forward kinematics is the target's."""
    where = {bone: k for k, bone in enumerate(keyed)}
    parents = []
    for bone in keyed:
        p = target.parents[bone]
        while p >= 0 and p not in where:
            p = target.parents[p]
        parents.append(where.get(p, -1))
    lengths = target.lengths[keyed] if target.lengths is not None else None
    return Skeleton([target.names[i] for i in keyed], np.array(parents), target.rest[keyed], lengths)


def _facing(heads, left_thigh, right_thigh):
    across = heads[right_thigh] - heads[left_thigh]
    return float(np.arctan2(across[0], -across[1]))


@dataclass
class _Rig:
    skeleton: object
    index: dict          # role -> bone index
    spine: list          # bone indices hips (excluded) .. chest (included)
    neck: list           # chest (excluded) .. head (excluded)


def _rig(skeleton, index):
    spine = chain_between(skeleton.parents, index["chest"], index["hips"]) if "chest" in index else []
    neck = chain_between(skeleton.parents, index["head"], index["chest"])[:-1] \
        if "chest" in index and "head" in index else []
    return _Rig(skeleton, index, spine or [], neck or [])


def _next_head(rig, role, heads, rot):
    """Unit reference direction (3,) of a role's bone: to the next role's head, else its y axis."""
    nxt = {"clavicle": "upperarm", "upperarm": "forearm", "forearm": "hand", "thigh": "shin", "shin": "foot",
           "foot": "toe"}
    part = role.split("_", 1)[1]
    i = rig.index[role]
    child = f"{role.split('_')[0]}_{nxt[part]}" if part in nxt else None
    if child in rig.index:
        d = heads[rig.index[child]] - heads[i]
        if np.linalg.norm(d) > MIN_BONE_M:
            return d / np.linalg.norm(d)
    return quat.mul_vec(rot[i], np.array([0.0, 1.0, 0.0]))


def torso_up(rig, heads):
    """Unit vector (3,) from the hips' head to the head's (else the chest's) in a pose of
    heads (B, 3)."""
    top = rig.index.get("head", rig.index.get("chest"))
    if top is None:
        return np.array([0.0, 0.0, 1.0])
    up = heads[top] - heads[rig.index["hips"]]
    return up / max(np.linalg.norm(up), 1e-12)


def closest_reference(rig, candidates, target_up):
    """The pose (rotations (B, 4), heads (B, 3)) among candidates whose torso (torso_up)
    leans from the vertical (+z) as much as target_up (3,) does."""
    tilt = np.arccos(np.clip(target_up[2], -1.0, 1.0))
    return min(candidates, key=lambda pose: abs(np.arccos(np.clip(torso_up(rig, pose[1])[2], -1.0, 1.0)) - tilt))


def standing_row(db):
    """The database row in the middle of its longest standing run (core.gait.STAND frames
    within one clip), or None when no frame stands."""
    from .gait import STAND
    best, where = 0, None
    for c in range(len(db.clip_names)):
        lo, hi = int(db.clip_starts[c]), int(db.clip_starts[c + 1])
        standing = np.concatenate([[False], db.gait[lo:hi] == STAND, [False]])
        edges = np.flatnonzero(standing[1:] != standing[:-1]).reshape(-1, 2)
        for a, b in edges:
            if b - a > best:
                best, where = b - a, lo + (a + b) // 2
    return where


def capture_references(db, skeleton):
    """The capture's candidate reference poses on `skeleton` (its own, the database's), as
    (rotations (B, 4), heads (B, 3)) in capture space: its rest, and its standing pose
    (standing_row) when it has one (see closest_reference)."""
    from .output import rows_world_pose
    poses = [global_pose(skeleton)]
    row = standing_row(db)
    if row is not None:
        rot, pos = rows_world_pose(db, np.array([row]), skeleton)
        poses.append((rot[0], pos[0]))
    return tuple(poses)


def leg_length(rig, heads):
    """Mean of both legs' thigh-to-shin-to-foot head distances, metres."""
    total = 0.0
    for side in SIDES:
        t, s, f = (heads[rig.index[f"{side}_{p}"]] for p in ("thigh", "shin", "foot"))
        total += np.linalg.norm(s - t) + np.linalg.norm(f - s)
    return total / 2.0


class Retargeter:
    """Transfer from a source skeleton (the database's) onto a target skeleton.

    source, target: core.skeleton.Skeleton (armature space); source_index, target_index:
    role -> bone index (check_body_map). source_references: candidate reference poses of
    the source, each armature-space (rotations (B, 4), heads (B, 3)) (capture_references;
    None: its rest), of which the one closest to the target's is used (closest_reference);
    target_reference: the target's (None: rest). target_world: the target object's
    matrix_world (4, 4).
    """

    def __init__(self, source, source_index, target, target_index, target_world, source_references=None,
                 target_reference=None):
        self.source = _rig(source, source_index)
        self.target = _rig(target, target_index)
        m = np.asarray(target_world, dtype=np.float64)
        self.world = m
        self.object_scale = float(np.cbrt(np.linalg.det(m[:3, :3])))
        self.object_rot = quat.from_matrix(m[:3, :3] / self.object_scale)
        t_rot, t_pos = target_reference if target_reference is not None else global_pose(target)
        self.reference_toe_height = self._toe_tip_heights(target, target_index, t_rot, t_pos, m)
        # The target's reference in world space, then turned to face where the source faces.
        t_rot = quat.mul(self.object_rot, t_rot)
        t_pos = t_pos @ m[:3, :3].T + m[:3, 3]
        s_rot, s_pos = closest_reference(self.source, source_references or (global_pose(source),),
                                         torso_up(self.target, t_pos))
        yaw = _facing(s_pos, source_index["left_thigh"], source_index["right_thigh"]) - \
            _facing(t_pos, target_index["left_thigh"], target_index["right_thigh"])
        y = quat.from_angle_z(yaw)
        t_rot = quat.mul(y, t_rot)
        t_pos = quat.mul_vec(y, t_pos)
        self.scale = leg_length(self.target, t_pos) / leg_length(self.source, s_pos)
        self.source_ref_inv = quat.inv(s_rot)
        # Per target bone: (source bones, weights) whose reference deltas it follows, and its offset.
        self.pairs = []        # (target bone, source bone a, source bone b, weight of b, offset (4,))
        src, tgt = self.source.index, self.target.index
        for role in BODY_ROLES:
            if role in ("chest", "head") or role not in tgt or role not in src:
                continue
            i, j = tgt[role], src[role]
            if role == "hips":
                offset = t_rot[i]
            else:
                align = ik.minimal_rotation(_next_head(self.target, role, t_pos, t_rot),
                                            _next_head(self.source, role, s_pos, s_rot))
                offset = quat.mul(align, t_rot[i])
            self.pairs.append((i, j, j, 0.0, offset))
        self._spread(self.target.spine, [src["hips"]] + self.source.spine, t_rot)
        if "head" in tgt and "head" in src and "chest" in src:
            if self.target.neck and self.source.neck:
                self._spread(self.target.neck, [self.source.spine[-1]] + self.source.neck, t_rot)
            self.pairs.append((tgt["head"], src["head"], src["head"], 0.0, t_rot[tgt["head"]]))
        self.pairs.sort(key=lambda p: p[0])
        self.keyed = [p[0] for p in self.pairs]          # target bones that get keys, hips first
        if self.keyed[0] != tgt["hips"]:
            raise RetargetError("Every mapped bone must be below the hips: fix the Bone Map")
        self.skeleton = _keyed_skeleton(target, self.keyed)
        self.local_rest = fk.rest_locals(self.skeleton)
        where = {bone: k for k, bone in enumerate(self.keyed)}
        self.reduced_roles = {"hips": 0}
        for side in SIDES:
            foot = where[tgt[f"{side}_foot"]]
            self.reduced_roles.update({f"{side}_upleg": where[tgt[f"{side}_thigh"]], f"{side}_foot": foot,
                                       f"{side}_toe": where.get(tgt.get(f"{side}_toe"), foot)})
        # Pelvis centres (between the thighs) relative to the hips head, in reference.
        self.source_pelvis = 0.5 * (s_pos[src["left_thigh"]] + s_pos[src["right_thigh"]]) - s_pos[src["hips"]]
        self.target_pelvis = 0.5 * (t_pos[tgt["left_thigh"]] + t_pos[tgt["right_thigh"]]) - t_pos[tgt["hips"]]
        self.source_hips_ref_rot = s_rot[src["hips"]]

    @staticmethod
    def _toe_tip_heights(rig, index, rot, heads, world):
        """(2,) world heights (m) of the toe tips (left, right; the foot's tail without a toe)
        of skeleton `rig` in a reference pose: armature-space rotations rot (B, 4) and heads
        (B, 3), placed by `world` (4, 4)."""
        out = []
        for side in SIDES:
            bone = index.get(f"{side}_toe", index[f"{side}_foot"])
            tip = rig.tail(bone, rot[bone], heads[bone])
            out.append(float(tip @ np.asarray(world)[2, :3] + world[2, 3]))
        return np.array(out)

    def _spread(self, target_chain, source_chain, t_rot):
        """Target chain bones follow the source chain (its first entry the bone below the
        chain) at the same fraction of its length, slerping between neighbours."""
        n = len(source_chain) - 1
        m = len(target_chain)
        for k, bone in enumerate(target_chain):
            u = (k + 1) * n / m
            a = min(int(np.floor(u)), n)
            b = min(a + 1, n)
            self.pairs.append((bone, source_chain[a], source_chain[b], u - a, t_rot[bone]))

    def world_rotations(self, source_rot):
        """World rotations (T, K, 4) of the keyed target bones from source world rotations (T, Bs, 4)."""
        out = np.empty((len(source_rot), len(self.pairs), 4))
        for k, (_, a, b, w, offset) in enumerate(self.pairs):
            delta = quat.mul(source_rot[:, a], self.source_ref_inv[a])
            if w > 0.0:
                delta = quat.slerp(delta, quat.mul(source_rot[:, b], self.source_ref_inv[b]), w)
            out[:, k] = quat.mul(delta, offset)
        return out

    def to_world_space(self, positions, origin_xy):
        """Capture-space positions (..., 3) -> world: scaled by k about (origin, floor z = 0)."""
        return scaled_about(positions, origin_xy, self.scale)

    def transfer(self, source_rot, source_pos, origin_xy, rows=None, fps=30.0):
        """BakedMotion on the keyed target bones (self.skeleton: hips first): pose-bone
        rotations (T, K, 4), hips location (T, 3), world rotations and heads. source_rot,
        source_pos: the source's world rotations (T, Bs, 4) and heads (T, Bs, 3) in capture
        space; origin_xy: where the character started (the capture space's scaling centre)."""
        src = self.source.index
        world_rot = self.world_rotations(source_rot)
        src_hips_delta = quat.mul(source_rot[:, src["hips"]], quat.inv(self.source_hips_ref_rot))
        pelvis = self.to_world_space(source_pos[:, src["hips"]] + quat.mul_vec(src_hips_delta, self.source_pelvis),
                                     origin_xy)
        hips_world = pelvis - quat.mul_vec(src_hips_delta, self.target_pelvis)
        # World -> armature space, then pose-bone channels on the keyed bones alone (the
        # bones between them stay at rest relative to their parents: never keyed).
        arm_rot = quat.mul(quat.inv(self.object_rot), world_rot)
        inv_m = np.linalg.inv(self.world)
        hips_arm = hips_world @ inv_m[:3, :3].T + inv_m[:3, 3]
        rotations, location = fk.inverse(self.skeleton, arm_rot, hips_arm, self.local_rest)
        rotations = quat.unroll(quat.normalize(rotations), axis=0)
        rows = np.zeros(len(rotations), int) if rows is None else rows
        return self.posed(rotations, location, rows, fps)

    def posed(self, rotations, location, rows, fps):
        """BakedMotion of pose-bone rotations (T, K, 4) and hips location (T, 3) on the keyed
        bones, their world rotations and heads by forward kinematics."""
        grot, gpos = fk.to_world(self.world, *fk.forward(self.skeleton, rotations, location, self.local_rest))
        return BakedMotion(fps, rotations, location, grot, gpos, rows)

    def continued(self, baked, start, halflife_s):
        """BakedMotion `baked` (transfer's) starting from `start`: the keyed bones' channels
        where the target's animation before the bake leaves off (rotations (K, 4), angular
        velocities (K, 3) rad/s, hips location (3,) and velocity (3,) per second;
        core.inertialize.continued_channels, with the bake's halflife_s)."""
        rotations, location = continued_channels(baked.rotations, baked.root_location, start, baked.fps, halflife_s)
        return self.posed(rotations, location, baked.rows, baked.fps)

    def plant_feet(self, baked, db, ease_in_s=0.0):
        """The target's legs re-solved by core.footlock.lock_feet (two-bone IK on its thigh,
        shin and foot), with the database `db` (a core.database.Database, or anything with
        roles, contacts and toe_height (N, 2)) the bake played: toe tips in contact stay
        where they landed, every toe tip at the capture's toe height scaled by k; feet
        keep their world rotation. ease_in_s: lock_feet's (a bake continuing an animation)."""
        toe_height = np.asarray(db.toe_height) * self.scale
        stand = stand_toe_height_m(db) if all(hasattr(db, n) for n in ("clip_starts", "clip_names", "gait")) \
            else None
        reference = self.reference_toe_height
        if stand is not None and np.all((reference >= 0.0) & (reference <= STANDS_ON_FLOOR_BELOW_M)):
            # The contact height from the data: a rig whose reference pose stands on the floor
            # (toe tips just above z = 0; Rigify's toe bones end 1.7 cm above its soles, the
            # capture's 0.3 cm) stands with its toe tips there where the captured stand
            # stands with its own `stand` above its floor; every toe height moves with it.
            toe_height = toe_height + (reference - stand * self.scale)[None, :]
        changes = dict(roles=self.reduced_roles, toe_height=toe_height)
        legs = replace(db, **changes) if is_dataclass(db) else _LegData(contacts=db.contacts, **changes)
        return lock_feet(legs, baked, self.skeleton, self.world, ease_in_s=ease_in_s)

    def toe_tips(self, baked):
        """World toe tips (T, 2, 3) (left, right) of a BakedMotion on self.skeleton."""
        tips = self.skeleton.scaled(self.object_scale).tails(baked.world_rotations, baked.world_positions)
        return tips[:, [self.reduced_roles["left_toe"], self.reduced_roles["right_toe"]]]


@dataclass
class _LegData:
    """What core.footlock.lock_feet reads of a database, for the target's legs."""
    roles: dict
    contacts: np.ndarray
    toe_height: np.ndarray


def scaled_about(positions, origin_xy, scale):
    """Positions (..., 3) scaled by `scale` about the ground point origin_xy (2,) (floor z = 0)."""
    out = np.asarray(positions, dtype=np.float64) * scale
    out[..., :2] += np.asarray(origin_xy, dtype=np.float64)[:2] * (1.0 - scale)
    return out


def about_start(position_xy, scale):
    """(4, 4) world matrix of the scaling by `scale` about the ground point position_xy (2,)
    (scaled_about as a matrix)."""
    m = np.diag([scale, scale, scale, 1.0])
    m[:2, 3] = np.asarray(position_xy, dtype=np.float64)[:2] * (1.0 - scale)
    return m


def object_scale(world):
    """The uniform scale of an object of world matrix `world` (4, 4) (a bake refuses any
    other); exactly 1.0 within 1e-6."""
    scale = float(np.cbrt(np.linalg.det(np.array(world)[:3, :3])))
    return 1.0 if abs(scale - 1.0) < 1e-6 else scale


def path_in_capture_space(path, origin_xy, scale):
    """A core.path.Path scaled by 1/scale about origin_xy (positions, arc lengths, speeds,
    where its drawing paused; the pauses keep their seconds)."""
    if abs(scale - 1.0) < 1e-12:
        return path
    o = np.asarray(origin_xy, dtype=np.float64)
    return replace(path, points=o + (path.points - o) / scale, arclength=path.arclength / scale,
                   speed=path.speed / scale, length=path.length / scale,
                   pauses=tuple((s / scale, seconds) for s, seconds in path.pauses))


def differs_only_in_rest(reference, other, tolerance_m=1e-3):
    """True when skeleton `other` has `reference`'s bones, hierarchy and bone offset lengths
    but other rest orientations (each clip of one capture exported to FBX on its own)."""
    if list(reference.names) != list(other.names) or not np.array_equal(reference.parents, other.parents):
        return False
    from .skeleton import bone_offsets
    lengths = np.linalg.norm(bone_offsets(reference), axis=-1), np.linalg.norm(bone_offsets(other), axis=-1)
    return bool(np.all(np.abs(lengths[0] - lengths[1]) <= tolerance_m))


def twist_about(q, axis):
    """(..., 4) the twist part of rotations q (..., 4) about unit axes (..., 3) (swing-twist
    decomposition); the identity where q holds no turn about the axis."""
    along = np.sum(q[..., 1:] * axis, axis=-1, keepdims=True) * axis
    twist = np.concatenate([q[..., :1], along], axis=-1)
    norm = np.linalg.norm(twist, axis=-1, keepdims=True)
    return np.where(norm > 1e-9, twist / np.maximum(norm, 1e-12), np.array([1.0, 0.0, 0.0, 0.0]))


def _rest_alignment(reference, r_rot, r_pos, source, s_rot, s_pos):
    """(B, 4) per bone the world rotation that turns the reference's rest onto the source's:
    over its children's offsets (the best rotation, Kabsch, for two or more; the shortest
    arc for one), over its y axis for a leaf. Where one direction is all there is (one
    child, a leaf), the turn about it is the one between the two rests' own axes: each
    clip of a capture exported to FBX alone comes back with its own bone rolls, and a roll
    left to the shortest arc differs from clip to clip (a transition between two clips
    then blends a twist of up to a half turn, which swings the limb below)."""
    y = np.array([0.0, 1.0, 0.0])
    out = ik.minimal_rotation(quat.mul_vec(r_rot, y), quat.mul_vec(s_rot, y))
    axis = quat.mul_vec(s_rot, y)
    for i in range(reference.bone_count):
        children = np.flatnonzero(reference.parents == i)
        a, b = r_pos[children] - r_pos[i], s_pos[children] - s_pos[i]
        keep = np.linalg.norm(a, axis=-1) > MIN_BONE_M
        a, b = a[keep], b[keep]
        if len(a) == 1:
            out[i] = ik.minimal_rotation(a[0] / np.linalg.norm(a[0]), b[0] / np.linalg.norm(b[0]))
            axis[i] = b[0] / np.linalg.norm(b[0])
        elif len(a) >= 2:
            u, _, vt = np.linalg.svd(b.T @ a)
            d = np.sign(np.linalg.det(u @ vt))
            out[i] = quat.from_matrix(u @ np.diag([1.0, 1.0, d]) @ vt)
            axis[i] = 0.0          # fully determined: no twist left to choose
    # The rest's roll: the source rest's turn from the aligned reference rest, about the axis.
    residual = quat.abs(quat.mul(s_rot, quat.inv(quat.mul(out, r_rot))))
    free = np.linalg.norm(axis, axis=-1) > 0.5
    out[free] = quat.mul(twist_about(residual[free], axis[free]), out[free])
    return out


def to_reference_skeleton(source, source_world, rotations, root_location, reference, reference_world):
    """Pose-bone rotations (F, B, 4) and root location (F, 3) on `reference` (armature
    matrix reference_world) that put every bone where the motion (rotations, root_location
    on `source`, whose armature has matrix source_world) puts it: the same machinery as
    Retargeter, bone for bone (both skeletons share bones and hierarchy, rest poses differ:
    differs_only_in_rest). Each bone follows its source's rotation away from the rest
    pose, turned so that its rest direction is the source's."""
    s_grot, s_gpos = fk.to_world(source_world, *fk.forward(source, rotations, root_location))
    s_rest_rot, s_rest_pos = fk.to_world(source_world, *global_pose(source))
    r_rest_rot, r_rest_pos = fk.to_world(reference_world, *global_pose(reference))
    align = _rest_alignment(reference, r_rest_rot, r_rest_pos, source, s_rest_rot, s_rest_pos)
    offset = quat.mul(align, r_rest_rot)
    world_rot = quat.mul(quat.mul(s_grot, quat.inv(s_rest_rot)), offset)
    m = np.asarray(reference_world, dtype=np.float64)
    scale = np.cbrt(np.linalg.det(m[:3, :3]))
    arm_rot = quat.mul(quat.inv(quat.from_matrix(m[:3, :3] / scale)), world_rot)
    inv_m = np.linalg.inv(m)
    root_arm = s_gpos[:, 0] @ inv_m[:3, :3].T + inv_m[:3, 3]
    out_rot, out_loc = fk.inverse(reference, arm_rot, root_arm)
    return quat.unroll(quat.normalize(out_rot), axis=0), out_loc
