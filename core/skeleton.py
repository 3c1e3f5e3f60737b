"""Skeletons as arrays, and the bone roles motion matching needs, found by name.

A skeleton is its bone names, parent indices (parents before children) and rest matrices
(4x4, armature space, Blender's `bone.matrix_local`).
"""

import re
from dataclasses import dataclass

import numpy as np

from .errors import MotionMatchingError

ROLES = ("hips", "left_upleg", "right_upleg", "left_foot", "right_foot", "left_toe", "right_toe")

# Names tried per role, in order; compared after normalise_name(). {side} is 'left'/'right'
# or 'l'/'r'. Covers ACCAD/CMU BVH, Mixamo (mixamorig:, mixamorig1:, ...), Rigify (DEF-/ORG-,
# .L/.R), Unreal mannequin (pelvis, thigh_l, calf_l, foot_l, ball_l), Bandai Namco
# (UpperLeg_L, LowerLeg_L, Foot_L, Toes_L), Hip_L/Knee_L/Ankle_L and LeftAnkle/LeftToe styles.
ROLE_PATTERNS = {
    "hips": ["hips", "hip", "pelvis", "root", "spine", "torso"],
    "upleg": ["{side}upleg", "{side}thigh", "{side}upperleg", "{side}hip", "thigh{side}", "upperleg{side}",
              "upleg{side}", "{side}femur", "femur{side}", "{side}leg", "leg{side}", "hip{side}"],
    "foot": ["{side}foot", "foot{side}", "{side}ankle", "ankle{side}", "{side}heel", "shin{side}foot"],
    "toe": ["{side}toebase", "{side}toe", "toe{side}", "{side}toes", "toes{side}", "{side}ball", "ball{side}",
            "toebase{side}", "{side}footend", "{side}toe0", "toe0{side}"],
}
SIDE_WORDS = {"left": ("left", "l"), "right": ("right", "r")}
_PREFIXES = re.compile(r"^(mixamorig\d*[:_]|def[-_]|org[-_]|mch[-_]|bip\d*[ _]|b_|c_|j_|jnt_|bn_)", re.I)


class SkeletonError(MotionMatchingError):
    pass


@dataclass
class Skeleton:
    names: list            # (B,) bone names
    parents: np.ndarray    # (B,) int, -1 for roots; parents come before children
    rest: np.ndarray       # (B, 4, 4) rest matrices in armature space
    lengths: np.ndarray = None  # (B,) bone lengths (head to tail), metres; optional

    @property
    def bone_count(self):
        return len(self.names)

    def index(self, name):
        return self.names.index(name)

    def scaled(self, factor):
        """This skeleton with its bone lengths times `factor` (float): an armature's bones in
        world metres under an object scale, for the tails of world-space poses."""
        from dataclasses import replace
        return self if self.lengths is None or factor == 1.0 else replace(self, lengths=self.lengths * factor)

    def tails(self, global_rot, global_pos):
        """(..., B, 3) bone tails: each head plus its length along the bone's y axis."""
        from . import quat
        lengths = self.lengths if self.lengths is not None else np.zeros(self.bone_count)
        offset = np.zeros(global_pos.shape)
        offset[..., 1] = lengths
        return global_pos + quat.mul_vec(global_rot, offset)

    def tail(self, bone, global_rot, global_pos):
        """(..., 3) tail of one bone from its rotation (..., 4) and head (..., 3)."""
        from . import quat
        offset = np.zeros(global_pos.shape)
        offset[..., 1] = self.lengths[bone] if self.lengths is not None else 0.0
        return global_pos + quat.mul_vec(global_rot, offset)


def normalise_name(name):
    """Lower case without rig prefixes, separators or the '.001' Blender suffix."""
    name = _PREFIXES.sub("", name.strip())
    name = re.sub(r"\.\d{3}$", "", name)
    side = re.search(r"[._ -]([lr])$", name, re.I)  # .L / _l / -R suffix -> trailing 'l'/'r'
    base = re.sub(r"[^a-z0-9]", "", name.lower())
    if side:
        base = re.sub(r"[^a-z0-9]", "", name[:side.start()].lower()) + side.group(1).lower()
    return base


def _candidates(role):
    if role == "hips":
        return ROLE_PATTERNS["hips"]
    side, kind = role.split("_")
    return [p.format(side=s) for p in ROLE_PATTERNS[kind] for s in SIDE_WORDS[side]]


def find_role(names, role, normalised=None):
    """Index of the bone of `names` that plays `role` (a ROLES name) by its name, or None."""
    norm = normalised if normalised is not None else [normalise_name(n) for n in names]
    return next((norm.index(c) for c in _candidates(role) if c in norm), None)


def common_ancestor(parents, a, b):
    """The nearest bone that is `a` or an ancestor of it and also `b` or an ancestor of `b`
    (parents (B,) int, -1 for roots), or None when they share none."""
    above = set()
    while a >= 0:
        above.add(int(a))
        a = parents[a]
    while b >= 0:
        if int(b) in above:
            return int(b)
        b = parents[b]
    return None


def find_roles(names, overrides=None, parents=None):
    """Map each role in ROLES to a bone index. Raises SkeletonError naming the missing role.

    `overrides` maps role -> bone name and wins over detection. With `parents`, the hips
    fall back, when no name matches, to the bone both upper legs hang from (their nearest
    common ancestor), else to the root bone.
    """
    overrides = overrides or {}
    norm = [normalise_name(n) for n in names]
    roles, missing = {}, []
    for role in ROLES:
        if overrides.get(role):
            if overrides[role] not in names:
                raise SkeletonError(f"Bone '{overrides[role]}' given for role '{role}' is not in the armature")
            roles[role] = names.index(overrides[role])
            continue
        found = find_role(names, role, norm)
        if found is None:
            missing.append((role, _candidates(role)))
        else:
            roles[role] = found
    if "hips" not in roles and parents is not None and len(parents):
        parents = np.asarray(parents)
        legs = (roles.get("left_upleg"), roles.get("right_upleg"))
        found = common_ancestor(parents, *legs) if None not in legs else None
        roles["hips"] = found if found is not None else int(np.flatnonzero(parents < 0)[0])
        missing = [m for m in missing if m[0] != "hips"]
    if missing:
        role, tried = missing[0]
        raise SkeletonError(f"No bone for role '{role}' (tried names like {', '.join(tried[:6])}); "
                            f"rename the bone or set the role by hand")
    return roles


def mirror_name(name):
    """The left/right partner's name ('LeftFoot' <-> 'RightFoot', 'thigh.L' <-> 'thigh.R',
    'LHipJoint' <-> 'RHipJoint'); the name itself when it has no side."""
    swaps = [(r"Left", "Right"), (r"left", "right"), (r"LEFT", "RIGHT")]
    for a, b in swaps:
        if a in name:
            return name.replace(a, b)
        if b in name:
            return name.replace(b, a)
    m = re.search(r"([._ -])([LlRr])(\.\d{3})?$", name)
    if m:
        side = {"L": "R", "R": "L", "l": "r", "r": "l"}[m.group(2)]
        return name[:m.start(2)] + side + name[m.end(2):]
    m = re.match(r"^([LR])(?=[A-Z])", name)
    if m:
        return {"L": "R", "R": "L"}[m.group(1)] + name[1:]
    return name


def mirror_indices(names):
    """(B,) index of each bone's mirror partner (itself when unpaired or the partner is absent)."""
    lookup = {n: i for i, n in enumerate(names)}
    return np.array([lookup.get(mirror_name(n), i) for i, n in enumerate(names)])


def check_same_skeleton(reference, other, tolerance_m=1e-3):
    """None when `other` has the bones, hierarchy and bone offsets of `reference`, else a reason."""
    if list(reference.names) != list(other.names):
        missing = sorted(set(reference.names) - set(other.names))
        extra = sorted(set(other.names) - set(reference.names))
        detail = []
        if missing:
            detail.append(f"missing bones {', '.join(missing[:5])}")
        if extra:
            detail.append(f"extra bones {', '.join(extra[:5])}")
        return "; ".join(detail) or "bones in another order"
    if not np.array_equal(reference.parents, other.parents):
        return "a different bone hierarchy"
    ref_off = bone_offsets(reference)
    off = bone_offsets(other)
    worst = int(np.argmax(np.linalg.norm(ref_off - off, axis=-1)))
    if np.linalg.norm(ref_off[worst] - off[worst]) > tolerance_m:
        return f"bone '{other.names[worst]}' has another length or direction"
    return None


def bone_offsets(skeleton):
    """(B, 3) rest head of each bone relative to its parent's head, armature space (root: 0)."""
    heads = skeleton.rest[:, :3, 3]
    parent_heads = np.where(skeleton.parents[:, None] >= 0, heads[np.maximum(skeleton.parents, 0)], heads)
    return heads - parent_heads
