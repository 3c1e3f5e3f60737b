"""Every clip on the database's skeleton (the first clip's): a clip of the same capture
exported on its own with other rest orientations converted (core.rest_conversion), and
clips of another library's skeleton retargeted onto it between the two skeletons' mean
walking poses (core.retarget.Retargeter).
"""

import numpy as np

from . import features as feat
from . import body_map, fk, gait, quat, rest_conversion, retarget
from .clip import ClipData
from .clip_checks import DatabaseError
from .skeleton import skeleton_difference


def _on_reference(clip, first):
    """`clip` on the first clip's skeleton when the two differ only in rest orientations
    (core.skeleton.skeleton_difference with rest=False: each clip exported to FBX on its own),
    converted by core.rest_conversion.to_reference_skeleton; otherwise `clip` itself."""
    if clip is first or skeleton_difference(first.skeleton, clip.skeleton) is None or \
            skeleton_difference(first.skeleton, clip.skeleton, rest=False) is not None:
        return clip
    rotations, location = rest_conversion.to_reference_skeleton(clip.skeleton, clip.matrix_world, clip.rotations,
                                                         clip.root_location, first.skeleton, first.matrix_world)
    return ClipData(clip.name, clip.fps, first.skeleton, rotations, location, np.array(first.matrix_world),
                    clip.first_frame, clip.tags)


# --- clips of another library (another skeleton) retargeted onto the first clip's ---------------
REFERENCE_SPEED_M_S = (0.6, 2.0)   # the frames whose mean pose is a skeleton's reference: walking


def same_library(reference, other):
    """True when one skeleton's bone names are all among the other's: the same capture
    skeleton with bones deleted or added (a clip edited by hand), not another library's."""
    a, b = set(reference.names), set(other.names)
    return a <= b or b <= a


def body_index(skeleton, name):
    """role -> bone index of the body map (core.body_map.detect_body_map, check_body_map) of
    `skeleton`; DatabaseError naming clip `name` when it does not map."""
    try:
        body = body_map.detect_body_map(skeleton.names, skeleton.parents)
        return body_map.check_body_map(body, skeleton.names, skeleton.parents, skeleton.rest, name)
    except body_map.RetargetError as e:
        raise DatabaseError(f"Clip '{name}' has another skeleton than the database's and cannot be retargeted onto "
                            f"it: {e}") from None


def walking_reference(clips, index):
    """The mean walking pose of clips on one skeleton (world, matrix the identity): per bone
    its rotation and head (B, 4), (B, 3) averaged over the frames travelling at
    REFERENCE_SPEED_M_S (every frame when none does) in the root frame (hips over the
    origin, facing +x), each bone's rotations on one hemisphere. Two libraries' mean walks
    stand alike (upright, arms down, legs under the hips), unlike their rest poses
    (Bandai Namco's holds every bone along x, ACCAD's bends its spine 60 degrees)."""
    rots, heads, weights = [], [], []
    for clip in clips:
        grot, gpos = fk.forward(clip.skeleton, np.asarray(clip.rotations, dtype=np.float64), clip.root_location)
        xy, heading = feat.root_frame(gpos[:, index["hips"]], gpos[:, index["left_thigh"]],
                                      gpos[:, index["right_thigh"]])
        speed = gait.smoothed(np.linalg.norm(feat.velocity(xy, clip.fps), axis=1), clip.fps)
        walking = (speed >= REFERENCE_SPEED_M_S[0]) & (speed <= REFERENCE_SPEED_M_S[1])
        unyaw = quat.from_angle_z(-heading)[:, None]
        origin = np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)[:, None]
        rots.append(quat.mul(unyaw, grot))
        heads.append(quat.mul_vec(unyaw, gpos - origin))
        weights.append(walking)
    rots, heads, walking = np.concatenate(rots), np.concatenate(heads), np.concatenate(weights)
    if walking.any():
        rots, heads = rots[walking], heads[walking]
    rots = np.where(np.sum(rots * rots[:1], axis=-1, keepdims=True) < 0.0, -rots, rots)
    return quat.normalize(rots.mean(axis=0)), heads.mean(axis=0)


def retargeted(clips, reference_clips):
    """`clips` (one skeleton, another library's) on the skeleton of `reference_clips` (the
    database's first clip's), by core.retarget.Retargeter between the two skeletons' mean
    walking poses (walking_reference), scaled by their leg lengths; the bones the body map
    leaves out stay at rest. ClipData with `retargeted_from` naming the first source clip."""
    source, reference = clips[0].skeleton, reference_clips[0].skeleton
    s_index, r_index = body_index(source, clips[0].name), body_index(reference, reference_clips[0].name)
    r = retarget.Retargeter(source, s_index, reference, r_index, np.eye(4),
                            source_references=(walking_reference(clips, s_index),),
                            target_reference=walking_reference(reference_clips, r_index))
    if r.keyed[0] != 0:
        raise DatabaseError(f"Clip '{clips[0].name}' cannot be retargeted onto '{reference_clips[0].name}': the "
                            f"database's skeleton has bones above its hips")
    out = []
    for clip in clips:
        grot, gpos = fk.forward(source, np.asarray(clip.rotations, dtype=np.float64), clip.root_location)
        baked = r.transfer(grot, gpos, np.zeros(2), fps=clip.fps)
        rotations = quat.identity((len(grot), reference.bone_count))
        rotations[:, r.keyed] = baked.rotations
        out.append(ClipData(clip.name, clip.fps, reference, rotations, baked.root_location, np.eye(4),
                            clip.first_frame, clip.tags, source_root=clip.source_root,
                            retargeted_from=clips[0].name))
    return out


def other_libraries(clips):
    """[[clip indices] per skeleton] of the clips on another library's skeleton than the
    first clip's (not the same one with bones deleted or added: same_library), each group
    of one skeleton (core.skeleton.skeleton_difference)."""
    reference = clips[0].skeleton
    groups = []
    for k, clip in enumerate(clips):
        if skeleton_difference(reference, clip.skeleton) is None or same_library(reference, clip.skeleton):
            continue
        group = next((g for g in groups if skeleton_difference(clips[g[0]].skeleton, clip.skeleton) is None), None)
        if group is None:
            groups.append([k])
        else:
            group.append(k)
    return groups


def on_reference_skeleton(clips):
    """Every clip on the first clip's skeleton: clips differing from it only in rest
    orientations converted (_on_reference); clips of another library (another skeleton,
    not the same one with bones deleted or added: same_library) retargeted onto it
    (`retargeted`, one skeleton at a time). Clips already on it, or on the same one with
    bones changed (refused by the build), as they are. Clips in world (in_world)."""
    clips = [_on_reference(clip, clips[0]) for clip in clips]
    reference = clips[0].skeleton
    groups = other_libraries(clips)
    if not groups:
        return clips
    reference_clips = [c for c in clips if skeleton_difference(reference, c.skeleton) is None]
    out = list(clips)
    for members in groups:
        for k, clip in zip(members, retargeted([clips[k] for k in members], reference_clips)):
            out[k] = clip
    return out
