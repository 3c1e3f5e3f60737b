"""Skeletons as arrays: the hierarchy, left/right partners, and whether two skeletons are one.

A skeleton is its bone names, parent indices (parents before children) and rest matrices
(4x4, armature space, Blender's `bone.matrix_local`).
"""

import re
from dataclasses import dataclass

import numpy as np

from .errors import MotionMatchingError

# Two skeletons are the same (skeleton_difference) when every bone offset, the rest head
# from its parent's, differs by at most this many metres: float noise of an export and
# re-import is far under it, and the same bone of another actor is centimetres off.
SAME_BONE_TOLERANCE_M = 1e-3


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


def ancestors(parents, bone):
    """[bone, its parent, ..., its root] (parents (B,) int, -1 for roots)."""
    out = []
    while bone >= 0:
        out.append(int(bone))
        bone = parents[bone]
    return out


def common_ancestor(parents, bones):
    """The lowest bone that is each of `bones` (indices) or an ancestor of each (parents
    (B,) int, -1 for roots); None when they share none."""
    shared = ancestors(parents, bones[0])
    for b in bones[1:]:
        up = set(ancestors(parents, b))
        shared = [i for i in shared if i in up]
    return shared[0] if shared else None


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


def skeleton_difference(reference, other, rest=True):
    """None when skeleton `other` is `reference`'s, else why not (a phrase for a message).

    The same skeleton: the same bone names in the same order, the same parents, and every
    bone offset (bone_offsets: rest head from its parent's head) of the same length within
    SAME_BONE_TOLERANCE_M; with rest=True also in the same direction (the offset vectors
    within it), so the two rests are one. rest=False asks for the same bones with maybe
    other rest orientations (an armature exported in other axes)."""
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
    ref_off, off = bone_offsets(reference), bone_offsets(other)
    if rest:
        error = np.linalg.norm(ref_off - off, axis=-1)
    else:
        error = np.abs(np.linalg.norm(ref_off, axis=-1) - np.linalg.norm(off, axis=-1))
    worst = int(np.argmax(error))
    if error[worst] > SAME_BONE_TOLERANCE_M:
        return f"bone '{other.names[worst]}' has another length or direction" if rest else \
            f"bone '{other.names[worst]}' has another length"
    return None


def bone_offsets(skeleton):
    """(B, 3) rest head of each bone relative to its parent's head, armature space (root: 0)."""
    heads = skeleton.rest[:, :3, 3]
    parent_heads = np.where(skeleton.parents[:, None] >= 0, heads[np.maximum(skeleton.parents, 0)], heads)
    return heads - parent_heads
