"""One clip as the database build reads it: an armature action as arrays (ClipData), and
the two forms the build puts every clip in first: rooted at its body's hips
(body_rooted) and in world metres and axes (in_world).
"""

from dataclasses import dataclass, field, replace

import numpy as np

from . import fk
from .body_map import capture_roles, detect_body_map
from .skeleton import Skeleton, SkeletonError


@dataclass
class ClipData:
    """One armature action as arrays, at its own frame rate."""
    name: str
    fps: float
    skeleton: Skeleton
    rotations: np.ndarray       # (F, B, 4) pose-bone quaternions
    root_location: np.ndarray   # (F, 3) pose-bone location of the root bone
    matrix_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    first_frame: int = 1        # the action's frame of row 0 (for messages)
    tags: tuple = ()            # the user's gait tags for this clip (core.gait.TAGS or own); () automatic
    locations: np.ndarray = None  # (F, B, 3) pose-bone locations of every bone, where bones other than the
                                  # root carry one (None: only root_location); body_rooted folds them in
    source_root: str = ""       # the armature's root bone when body_rooted left it out (its hips are the root)
    retargeted_from: str = ""   # the clip of another library's skeleton this one was retargeted from (_build)

    @property
    def duration_s(self):
        return (len(self.rotations) - 1) / self.fps


def hips_bone(skeleton, role_overrides=None):
    """Index of the bone playing the hips role (core.body_map.capture_roles, the user's
    overrides first), or None when the skeleton has none."""
    override = (role_overrides or {}).get("hips")
    if override:
        return skeleton.names.index(override) if override in skeleton.names else None
    try:
        return capture_roles(skeleton.names, skeleton.parents, role_overrides)["hips"]
    except SkeletonError:      # another role is missing: the build says which; the hips as detected here
        hips = detect_body_map(skeleton.names, skeleton.parents).get("hips")
        return None if hips is None else skeleton.names.index(hips)


def body_rooted(clip, role_overrides=None):
    """`clip` on the skeleton of its body: the bone of the hips role and every bone below
    it, the hips the root, posed where the whole chain above put them (locations on every
    joint included) with `source_root` naming the armature's root. A capture whose root
    is not the body (Bandai Namco's static `joint_Root` on the floor with the moving
    `Hips` its child; exports with a `Reference` or `Root` bone) then gives the database
    the hips' motion as its root motion, and a rig with that skeleton is keyed on its
    hips. Bones outside the hips' subtree are left out (not keyed). `clip` itself when
    its hips are already its root, or it has no hips role."""
    skeleton = clip.skeleton
    hips = hips_bone(skeleton, role_overrides)
    if hips is None or skeleton.parents[hips] < 0:
        return clip
    parents = np.asarray(skeleton.parents)
    inside = np.zeros(skeleton.bone_count, dtype=bool)
    inside[hips] = True
    for i in range(hips + 1, skeleton.bone_count):          # parents come before children
        inside[i] = parents[i] >= 0 and inside[parents[i]]
    keep = np.flatnonzero(inside)
    new_index = np.full(skeleton.bone_count, -1)
    new_index[keep] = np.arange(len(keep))
    body = Skeleton([skeleton.names[i] for i in keep], np.where(keep == hips, -1, new_index[parents[keep]]),
                    skeleton.rest[keep].copy(), None if skeleton.lengths is None else skeleton.lengths[keep].copy())
    grot, gpos = fk.forward(skeleton, np.asarray(clip.rotations, dtype=np.float64), clip.root_location,
                            locations=clip.locations)
    rotations, location = fk.inverse(body, grot[:, keep], gpos[:, hips])
    return ClipData(clip.name, clip.fps, body, rotations, location, np.array(clip.matrix_world, dtype=np.float64),
                    clip.first_frame, clip.tags, source_root=skeleton.names[0])


def in_world(clip):
    """`clip` with its armature's object transform folded into its skeleton: rest matrices,
    bone lengths and root motion in world metres and axes, matrix_world the identity. A
    clip as other tools' FBX files import it (the object rotated 90 deg about X at scale
    0.01, bones and root motion in centimetres, Y up) then builds the features, mirror
    plane, toe heights and rest pose of the same clip with its transforms applied. Pose-bone
    rotations are relative to the rest and stay as they are. `clip` itself when its matrix
    is the identity."""
    m = np.asarray(clip.matrix_world, dtype=np.float64)
    if np.allclose(m, np.eye(4), atol=1e-12):
        return clip
    scale = fk.world_scale(m)
    turn = m[:3, :3] / scale
    skeleton = clip.skeleton
    rest = skeleton.rest.copy()
    rest[:, :3, :3] = turn @ skeleton.rest[:, :3, :3]
    rest[:, :3, 3] = skeleton.rest[:, :3, 3] @ m[:3, :3].T + m[:3, 3]
    lengths = None if skeleton.lengths is None else skeleton.lengths * scale
    world = Skeleton(list(skeleton.names), np.asarray(skeleton.parents), rest, lengths)
    # The root's location is along its rest axes, which turn with it: only its units change.
    locations = None if clip.locations is None else clip.locations * scale
    return replace(clip, skeleton=world, root_location=np.asarray(clip.root_location) * scale,
                   matrix_world=np.eye(4), locations=locations)
