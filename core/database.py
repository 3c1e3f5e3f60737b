"""The motion-matching database: every clip (and its mirror) resampled to one rate, with
per-frame features, pose, root motion and foot contacts, plus .npz caching.

Arrays in, arrays out: the Blender bridge supplies `ClipData` read from armature actions.
"""

import hashlib
import os
import zipfile
from dataclasses import dataclass, field, replace

import numpy as np

from . import defaults
from . import features as feat
from . import fk, gait, npz, quat
from .errors import MotionMatchingError
from .sampling import resample_channels
from .skeleton import (ROLES, Skeleton, SkeletonError, check_same_skeleton, common_ancestor, find_role, find_roles,
                       mirror_indices)

FORMAT_VERSION = 10
MIN_CLIP_DURATION_S = 1.0
# Foot contact labels: the toe joint within this height of the clip's floor and slower than this.
CONTACT_HEIGHT_M = 0.06    # toe joint height above the clip's floor
CONTACT_SPEED_M_S = 0.6    # toe joint horizontal speed
CONTACT_FILTER_FRAMES = 5

# --- Limits on the motion a database is made of: import (core.bvh) and build check them ---
MIN_FRAME_TIME_S = 0.001         # source frame times outside [1 ms, 1 s] are a broken header
MAX_FRAME_TIME_S = 1.0
MAX_ROOT_SPEED_M_S = 15.0        # root speed between two source frames; a sprinter reaches about 10
MEMORY_LIMIT_BYTES = 2 * 10**9   # what one import call or one build may take
# Build peak per database row (a mirrored clip has two rows per frame), per row and per
# bone, while one clip is processed (forward kinematics, mirroring, features);
# tests/core/test_bvh.py measures it with tracemalloc and checks that it stays below.
BUILD_BYTES_PER_ROW = 1000
BUILD_BYTES_PER_ROW_BONE = 320
STORED_BYTES_PER_ROW = 600       # the finished database's arrays (and a copy while they are
STORED_BYTES_PER_ROW_BONE = 20   # concatenated), per row and per bone
# Blender's BVH importer per motion value (frames x channels), with a margin: Python floats
# in lists and one keyframe each.
IMPORT_BYTES_PER_VALUE = 250


class DatabaseError(MotionMatchingError):
    pass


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


@dataclass
class Database:
    fps: float
    bone_names: list
    parents: np.ndarray         # (B,)
    rest: np.ndarray            # (B, 4, 4) reference rest matrices (first clip)
    roles: dict                 # role -> bone index
    rotations: np.ndarray       # (N, B, 4) float32 pose-bone quaternions
    bone0_position: np.ndarray  # (N, 3) root bone's head relative to the root frame (root-local, z up)
    bone0_rotation: np.ndarray  # (N, 4) root bone's world rotation relative to the root frame
    root_position: np.ndarray   # (N, 2) root ground position in the clip's world
    root_heading: np.ndarray    # (N,) radians
    root_velocity: np.ndarray   # (N, 2) root-local displacement to the next frame, m/s
    root_angular_velocity: np.ndarray  # (N,) turn to the next frame, rad/s
    features: np.ndarray        # (N, 27) raw features
    feature_mean: np.ndarray    # (27,)
    feature_scale: np.ndarray   # (27,)
    contacts: np.ndarray        # (N, 2) bool, left/right toe planted
    toe_height: np.ndarray      # (N, 2) toe tip height above the clip's floor, m
    toe_speed: np.ndarray       # (N, 2) toe tip horizontal speed, m/s
    gait: np.ndarray            # (N,) int8 core.gait label (STAND, WALK, RUN) of each frame
    candidate: np.ndarray       # (N,) bool
    clip_index: np.ndarray      # (N,) int
    frame_index: np.ndarray     # (N,) frame within the resampled clip
    clip_names: list
    clip_starts: np.ndarray     # (C + 1,) first row of each clip, then N
    clip_mirrored: np.ndarray   # (C,) bool
    clip_source_fps: np.ndarray  # (C,)
    key: str = ""
    clip_tags: list = field(default_factory=list)   # (C,) comma-joined gait tags per clip (core.gait.clip_tags)

    @property
    def frame_count(self):
        return len(self.features)

    @property
    def candidate_count(self):
        return int(np.count_nonzero(self.candidate))

    @property
    def normalised_features(self):
        """(N, 27) float32 features as the search sees them."""
        return ((self.features - self.feature_mean) / self.feature_scale).astype(np.float32)

    def normalise(self, query):
        return ((query - self.feature_mean) / self.feature_scale).astype(np.float32)

    def clip_end(self, row):
        """One past the last row of the clip holding `row`."""
        return int(self.clip_starts[self.clip_index[row] + 1])

    @property
    def nbytes(self):
        return sum(v.nbytes for v in vars(self).values() if isinstance(v, np.ndarray))


# ---------------------------------------------------------------------------------------
# Limits (the block at the top): sane source motion

def frame_time_problem(frame_time_s):
    """Why a source frame time (s) cannot be right, or None when it is within the limits."""
    if not np.isfinite(frame_time_s) or not MIN_FRAME_TIME_S <= frame_time_s <= MAX_FRAME_TIME_S:
        return (f"a frame time of {frame_time_s:g} s ({1.0 / frame_time_s if frame_time_s else float('inf'):g} fps) "
                f"is outside {MIN_FRAME_TIME_S:g} s to {MAX_FRAME_TIME_S:g} s; fix the file's Frame Time "
                f"or set the frame rate by hand")
    return None


def first_non_finite(values):
    """Index of the first row (axis 0) of `values` holding NaN or infinity, or None."""
    finite = np.isfinite(values.reshape(len(values), -1)).all(axis=1)
    return None if finite.all() else int(np.argmin(finite))


def first_root_jump(positions_m, fps):
    """(index of the frame after the jump, speed m/s) of the first step between frames of
    root positions (F, 3) metres faster than MAX_ROOT_SPEED_M_S, or None."""
    if len(positions_m) < 2:
        return None
    speed = np.linalg.norm(np.diff(positions_m, axis=0), axis=1) * fps
    fast = np.flatnonzero(speed > MAX_ROOT_SPEED_M_S)
    return None if not len(fast) else (int(fast[0]) + 1, float(speed[fast[0]]))


def database_rows(duration_s, fps, mirror):
    """Rows a clip of `duration_s` seconds takes in a database at `fps` (mirrored: twice)."""
    return (int(np.floor(duration_s * fps + 1e-6)) + 1) * (2 if mirror else 1)


def build_bytes_per_row(bone_count):
    """Peak bytes per database row while a clip of `bone_count` bones is built."""
    return BUILD_BYTES_PER_ROW + BUILD_BYTES_PER_ROW_BONE * bone_count


def stored_bytes_per_row(bone_count):
    """Bytes per row of a finished database of `bone_count` bones."""
    return STORED_BYTES_PER_ROW + STORED_BYTES_PER_ROW_BONE * bone_count


def clip_size_problem(duration_s, bone_count, fps, mirror):
    """Why a clip is too long to build within MEMORY_LIMIT_BYTES, or None."""
    rows = database_rows(duration_s, fps, mirror)
    need = rows * build_bytes_per_row(bone_count)
    if need <= MEMORY_LIMIT_BYTES:
        return None
    longest_s = MEMORY_LIMIT_BYTES / (build_bytes_per_row(bone_count) * (2 if mirror else 1) * fps)
    return (f"it lasts {duration_s:,.0f} s ({rows:,} database rows at {fps:g} Hz), which needs about "
            f"{need / 1e9:.1f} GB to build, over the {MEMORY_LIMIT_BYTES / 1e9:g} GB limit; clips of "
            f"{bone_count} bones may last up to {longest_s:,.0f} s: split it, or check its frame rate")


def root_world_positions(clip):
    """(F, 3) world positions of the root bone's head (bone 0), metres."""
    rest_rot, rest_pos = fk.rest_locals(clip.skeleton)
    frames = len(clip.root_location)
    local = rest_pos[0] + quat.mul_vec(np.broadcast_to(rest_rot[0], (frames, 4)), clip.root_location)
    m = np.asarray(clip.matrix_world, dtype=np.float64)
    return local @ m[:3, :3].T + m[:3, 3]


def hips_bone(skeleton, role_overrides=None):
    """Index of the bone playing the hips role (core.skeleton.find_roles, the user's
    overrides first), or None when the skeleton has none."""
    override = (role_overrides or {}).get("hips")
    if override:
        return skeleton.names.index(override) if override in skeleton.names else None
    try:
        return find_roles(skeleton.names, role_overrides, skeleton.parents)["hips"]
    except SkeletonError:      # another role is missing: the build says which; the hips by name here
        return find_role(skeleton.names, "hips")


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


def check_clip_motion(clip, fps, mirror):
    """Raise DatabaseError naming the clip (and the frame) when its motion breaks a limit:
    frame rate, NaN or infinite values, a root jump, or a length that does not fit in memory."""
    where = f"Clip '{clip.name}'"
    problem = frame_time_problem(1.0 / clip.fps if clip.fps else float("inf"))
    if problem:
        raise DatabaseError(f"{where}: {problem}")
    for what, values in (("rotation", clip.rotations), ("root location", clip.root_location)):
        bad = first_non_finite(np.asarray(values))
        if bad is not None:
            raise DatabaseError(f"{where} has a NaN or infinite {what} at frame {clip.first_frame + bad}; "
                                f"fix or delete that key")
    if not np.all(np.isfinite(clip.matrix_world)) or not np.all(np.isfinite(clip.skeleton.rest)):
        raise DatabaseError(f"{where}: its object or rest pose holds NaN or infinite values")
    jump = first_root_jump(root_world_positions(clip), clip.fps)
    if jump is not None:
        frame, speed = jump
        raise DatabaseError(f"{where}: the root jumps at {speed:,.1f} m/s between frames {clip.first_frame + frame - 1} "
                            f"and {clip.first_frame + frame} (over {MAX_ROOT_SPEED_M_S:g} m/s, faster than a "
                            f"human moves); fix that frame or remove the clip")
    problem = clip_size_problem(clip.duration_s, clip.skeleton.bone_count, fps, mirror)
    if problem:
        raise DatabaseError(f"{where}: {problem}")


def check_total_size(clips, fps, mirror):
    """Raise DatabaseError when all clips together do not fit in MEMORY_LIMIT_BYTES."""
    rows = [database_rows(c.duration_s, fps, mirror) for c in clips]
    bones = clips[0].skeleton.bone_count
    need = 2 * sum(rows) * stored_bytes_per_row(bones) + max(rows) * build_bytes_per_row(bones)
    if need > MEMORY_LIMIT_BYTES:
        raise DatabaseError(f"{len(clips)} clips make {sum(rows):,} database rows at {fps:g} Hz, which need about "
                            f"{need / 1e9:.1f} GB to build, over the {MEMORY_LIMIT_BYTES / 1e9:g} GB limit; "
                            f"build from fewer clips or at a lower database rate")


# ---------------------------------------------------------------------------------------
# Building

def mirror_plane(skeleton, roles, global_pos=None):
    """(reflection (3, 3), a point on the plane (3,)): the rest pose's sagittal plane, or
    where the rest pose does not hold the upper legs side by side (a BVH whose bone
    offsets lie along another axis than the limbs': Bandai Namco's), the first pose's of
    global_pos (F, B, 3). Any vertical plane mirrors the motion the same up to a turn about
    the vertical, which the root-relative features and root motion do not see."""
    heads = skeleton.rest[:, :3, 3]
    lateral = heads[roles["left_upleg"]] - heads[roles["right_upleg"]]
    if np.linalg.norm(lateral[:2]) < 0.5 * np.linalg.norm(lateral) and global_pos is not None:
        lateral = global_pos[0, roles["left_upleg"]] - global_pos[0, roles["right_upleg"]]
    lateral = np.array(lateral, dtype=np.float64)
    lateral[2] = 0.0
    if np.linalg.norm(lateral) < 1e-9:
        lateral = np.array([0.0, 1.0, 0.0])
    normal = lateral / np.linalg.norm(lateral)
    return np.eye(3) - 2.0 * np.outer(normal, normal), heads[roles["hips"]]


def _best_rotation(sources, targets):
    """Rotation matrix taking vectors `sources` (K, 3) onto `targets` (K, 3) (Kabsch;
    the shortest arc for a single pair)."""
    if len(sources) == 1:
        a = sources[0] / max(np.linalg.norm(sources[0]), 1e-12)
        b = targets[0] / max(np.linalg.norm(targets[0]), 1e-12)
        axis = np.cross(a, b)
        s, c = np.linalg.norm(axis), float(np.dot(a, b))
        if s < 1e-12:
            return np.eye(3)
        k = axis / s
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        return np.eye(3) + s * kx + (1 - c) * kx @ kx
    u, _, vt = np.linalg.svd(sources.T @ targets)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


# Candidate bone-local reflections paired with the armature-space one. Each keeps the bone's
# y axis (towards its child) and flips the local axis that points sideways, so a mirrored
# bone gets the roll its partner would have; which axis that is depends on the rig's rolls.
LOCAL_REFLECTIONS = (np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, 1.0, -1.0]))


def _rotation_angle(a, b):
    """Angles (...,) in radians between rotation matrices a and b (..., 3, 3)."""
    cos = (np.einsum("...ij,...ij->...", a, b) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def local_reflections(skeleton, roles, global_rot, global_pos):
    """(B, 3, 3) per bone, the local reflection L for which mirrored rotations M G_p L look
    most like the bone's own rotations over sample poses (global_rot (F, B, 4), global_pos
    (F, B, 3)), M being each frame's own sagittal plane: the roll convention of the rig,
    read from motion rather than from a rest pose that a capture may leave asymmetric."""
    partner = mirror_indices(skeleton.names)
    _, heading = feat.root_frame(global_pos[:, roles["hips"]], global_pos[:, roles["left_upleg"]],
                                 global_pos[:, roles["right_upleg"]])
    unyaw = quat.to_matrix(quat.from_angle_z(-heading))[:, None]
    g = unyaw @ quat.to_matrix(global_rot)          # root-relative: forward +x, left +y
    sagittal = np.diag([1.0, -1.0, 1.0])
    out = np.empty((skeleton.bone_count, 3, 3))
    for b in range(skeleton.bone_count):
        mirrored = sagittal @ g[:, partner[b]]
        errors = [np.mean(_rotation_angle(mirrored @ L, g[:, b])) for L in LOCAL_REFLECTIONS]
        out[b] = LOCAL_REFLECTIONS[int(np.argmin(errors))]
    return out


def mirror_corrections(skeleton, reflections, local_rest):
    """(B, 3, 3) bone-local rotations Q that put every child of a multi-child bone (hips,
    chest) where the mirror of its partner is, although captured rest poses are rarely
    exactly symmetric. Single-child bones point at their child along y and need none."""
    partner = mirror_indices(skeleton.names)
    offsets = local_rest[1]
    corrections = np.tile(np.eye(3), (skeleton.bone_count, 1, 1))
    for b in range(skeleton.bone_count):  # b is the bone written; partner[b] its source
        p = partner[b]
        sources, targets = [], []
        for c in np.flatnonzero(skeleton.parents == b):
            c_src = partner[c]
            if skeleton.parents[c_src] != p or np.linalg.norm(offsets[c]) < 1e-6:
                continue
            sources.append(offsets[c])
            targets.append(reflections[b] @ offsets[c_src])
        if sources:
            corrections[b] = _best_rotation(np.array(sources), np.array(targets))
    return corrections


def mirror_pose(skeleton, roles, rotations, root_location, local_rest, reflections=None):
    """Left/right mirror of a pose sequence across the rest pose's sagittal plane.

    Each bone takes its partner's armature-space rotation G, reflected: M G L Q (M the
    plane's reflection, L from local_reflections, Q from mirror_corrections), so joint
    positions mirror exactly and bone rolls stay consistent with the unmirrored clips.
    Returns (rotations (F, B, 4), root_location (F, 3)) on the same skeleton.
    """
    grot, gpos = fk.forward(skeleton, rotations, root_location, local_rest)
    reflect, centre = mirror_plane(skeleton, roles, gpos)
    if reflections is None:
        reflections = local_reflections(skeleton, roles, grot, gpos)
    corrections = mirror_corrections(skeleton, reflections, local_rest)
    partner = mirror_indices(skeleton.names)
    g = quat.to_matrix(grot[:, partner])
    mirrored = reflect @ g @ (reflections @ corrections)
    root_m = (gpos[:, 0] - centre) @ reflect.T + centre
    return fk.inverse(skeleton, quat.from_matrix(mirrored), root_m, local_rest)


def contact_labels(toe_world, fps):
    """(contacts (F, 2) bool, height (F, 2) m, speed (F, 2) m/s) for toe positions (F, 2, 3)."""
    floor = np.percentile(toe_world[..., 2].min(axis=1), 5)
    height = toe_world[..., 2] - floor
    speed = np.linalg.norm(feat.velocity(toe_world[..., :2], fps), axis=-1)
    raw = (height < CONTACT_HEIGHT_M) & (speed < CONTACT_SPEED_M_S)
    return median_filter_bool(raw, CONTACT_FILTER_FRAMES), height, speed


def median_filter_bool(x, width):
    """Majority vote over a centred window of `width` frames, per column (F, K)."""
    half = width // 2
    padded = np.pad(x.astype(np.int32), ((half, half), (0, 0)), mode="edge")
    sums = np.cumsum(np.pad(padded, ((1, 0), (0, 0))), axis=0)
    return (sums[width:] - sums[:-width]) * 2 > width


def _clip_rows(skeleton, roles, rotations, root_location, matrix_world, fps, local_rest, name=""):
    grot, gpos = fk.forward(skeleton, rotations, root_location, local_rest)
    grot, gpos = fk.to_world(matrix_world, grot, gpos)
    j = {r: gpos[:, i] for r, i in roles.items()}
    features = feat.clip_features(j["hips"], j["left_upleg"], j["right_upleg"], j["left_foot"], j["right_foot"], fps)
    root_xy, heading = feat.root_frame(j["hips"], j["left_upleg"], j["right_upleg"])
    frames = len(rotations)
    step = np.diff(root_xy, axis=0, append=root_xy[-1:] + (root_xy[-1:] - root_xy[-2:-1]))
    turn = feat.wrap_angle(np.diff(heading, append=2 * heading[-1] - heading[-2]))
    origin = np.concatenate([root_xy, np.zeros((frames, 1))], axis=1)
    yaw = quat.from_angle_z(heading)
    toes = np.stack([j["left_toe"], j["right_toe"]], axis=1)
    contacts, _, _ = contact_labels(toes, fps)
    # Heights and speeds of the toe tips (the toe bones' tails, which touch the floor).
    tips = np.stack([skeleton.tail(roles[side], grot[:, roles[side]], gpos[:, roles[side]])
                     for side in ("left_toe", "right_toe")], axis=1)
    _, toe_height, toe_speed = contact_labels(tips, fps)
    return {
        "rotations": rotations.astype(np.float32),
        "bone0_position": quat.mul_vec(quat.inv(yaw), gpos[:, 0] - origin),
        "bone0_rotation": quat.mul(quat.inv(yaw), grot[:, 0]),
        "root_position": root_xy,
        "root_heading": heading,
        "root_velocity": feat.to_local(step, heading) * fps,
        "root_angular_velocity": turn * fps,
        "features": features,
        "contacts": contacts,
        "toe_height": toe_height,
        "toe_speed": toe_speed,
        "gait": gait.frame_gaits(name, np.linalg.norm(step, axis=1) * fps, fps),
        "candidate": feat.candidate_mask(frames, fps),
    }


def _on_reference(clip, first):
    """`clip` on the first clip's skeleton when the two differ only in rest orientations
    (core.retarget.differs_only_in_rest: each clip exported to FBX on its own), converted
    by core.retarget.to_reference_skeleton; otherwise `clip` itself."""
    from . import retarget
    if clip is first or check_same_skeleton(first.skeleton, clip.skeleton) is None or \
            not retarget.differs_only_in_rest(first.skeleton, clip.skeleton):
        return clip
    rotations, location = retarget.to_reference_skeleton(clip.skeleton, clip.matrix_world, clip.rotations,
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


def skeleton_key(skeleton):
    """What tells skeletons apart (names, hierarchy, bone offsets to 0.1 mm)."""
    from .skeleton import bone_offsets
    return tuple(skeleton.names), tuple(np.asarray(skeleton.parents).tolist()), \
        tuple(np.round(bone_offsets(skeleton), 4).ravel().tolist())


def body_index(skeleton, name):
    """role -> bone index of the body map (core.retarget.detect_body_map, check_body_map) of
    `skeleton`; DatabaseError naming clip `name` when it does not map."""
    from . import retarget
    try:
        body = retarget.detect_body_map(skeleton.names, skeleton.parents)
        return retarget.check_body_map(body, skeleton.names, skeleton.parents, skeleton.rest, name)
    except retarget.RetargetError as e:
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
    from . import retarget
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
    """{skeleton_key: [clip indices]} of the clips on another library's skeleton than the
    first clip's (not the same one with bones deleted or added: same_library)."""
    reference = clips[0].skeleton
    groups = {}
    for k, clip in enumerate(clips):
        if check_same_skeleton(reference, clip.skeleton) is not None and not same_library(reference, clip.skeleton):
            groups.setdefault(skeleton_key(clip.skeleton), []).append(k)
    return groups


def on_reference_skeleton(clips):
    """Every clip on the first clip's skeleton: clips of another library (another skeleton,
    not the same one with bones deleted or added: same_library) retargeted onto it
    (`retargeted`, one skeleton at a time). Clips already on it, or on the same one with
    bones changed (refused by the build), as they are. Clips in world (in_world)."""
    reference = clips[0].skeleton
    groups = other_libraries(clips)
    if not groups:
        return clips
    reference_clips = [c for c in clips if check_same_skeleton(reference, c.skeleton) is None]
    out = list(clips)
    for members in groups.values():
        for k, clip in zip(members, retargeted([clips[k] for k in members], reference_clips)):
            out[k] = clip
    return out


def build(clips, fps=30.0, mirror=True, weights=None, role_overrides=None, progress=None):
    """Build a Database from ClipData. Raises DatabaseError naming the clip at fault (and
    when the machine runs out of memory although the limits were kept).

    progress(fraction) is called after each clip when given.
    """
    try:
        return _build(clips, fps, mirror, weights, role_overrides, progress)
    except MemoryError:
        frames = sum(len(c.rotations) for c in clips)
        raise DatabaseError(f"Not enough memory to build a database of {len(clips)} clips ({frames:,} frames); "
                            f"close other programs or build from fewer clips") from None


def _build(clips, fps, mirror, weights, role_overrides, progress):
    if not clips:
        raise DatabaseError("No clips to build from: import BVH motion or select armatures with actions")
    sources = clips
    clips = [in_world(body_rooted(clip, role_overrides)) for clip in clips]    # the hips are the root, in metres
    for clip in clips:
        check_clip_motion(clip, fps, mirror)
    check_total_size(clips, fps, mirror)
    reference = clips[0].skeleton
    clips = on_reference_skeleton([_on_reference(clip, clips[0]) for clip in clips])
    short = [clip for clip in clips if clip.duration_s < MIN_CLIP_DURATION_S]
    if short:
        more = "" if len(short) == 1 else (f" (and {len(short) - 1} more under {MIN_CLIP_DURATION_S:.0f} s: "
                                           + ", ".join(f"'{c.name}'" for c in short[1:]) + ")")
        raise DatabaseError(f"Clip '{short[0].name}' lasts {short[0].duration_s:.2f} s{more}; clips need at least "
                            f"{MIN_CLIP_DURATION_S:.0f} s of motion (remove {'it' if len(short) == 1 else 'them'} "
                            f"from the build)")
    for clip in clips:
        reason = check_same_skeleton(reference, clip.skeleton)
        if reason:
            raise DatabaseError(f"Clip '{clip.name}' has another skeleton than '{clips[0].name}' ({reason}), the "
                                f"same capture's with bones changed; restore the clip, or build one database per "
                                f"skeleton")
    try:
        roles = find_roles(reference.names, role_overrides, reference.parents)
    except ValueError as e:
        raise DatabaseError(f"Clip '{clips[0].name}': {e}") from e

    parts, names, mirrored, source_fps, tags = [], [], [], [], []
    reflections = None
    for n, clip in enumerate(clips):
        local_rest = fk.rest_locals(clip.skeleton)
        rotations, location = resample_channels(clip.rotations, clip.root_location, clip.fps, fps)
        if mirror and reflections is None:
            sample = fk.forward(clip.skeleton, rotations, location, local_rest)
            reflections = local_reflections(clip.skeleton, roles, *sample)
        variants = [(clip.name, rotations, location, False)]
        if mirror:
            rot_m, loc_m = mirror_pose(clip.skeleton, roles, rotations, location, local_rest, reflections)
            variants.append((clip.name + " (mirror)", rot_m, loc_m, True))
        for name, rot, loc, is_mirror in variants:
            parts.append(_clip_rows(clip.skeleton, roles, rot, loc, clip.matrix_world, fps, local_rest, name))
            names.append(name)
            mirrored.append(is_mirror)
            source_fps.append(clip.fps)
            tags.append(",".join(clip.tags or gait.clip_tags(clip.name, parts[-1]["root_velocity"],
                                                             parts[-1]["root_angular_velocity"], fps)))
        if progress:
            progress((n + 1) / len(clips))

    still = still_locomotion(names, mirrored, [p["root_position"] for p in parts], fps)
    walks = [n for n, m in zip(names, mirrored) if not m and looks_like_locomotion(n)]
    if walks and len(still) == len(walks):
        raise DatabaseError(no_root_motion_message(still, sources, roles, reference, role_overrides))

    lengths = [len(p["features"]) for p in parts]
    rows = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    clip_index = np.repeat(np.arange(len(parts)), lengths)
    frame_index = np.concatenate([np.arange(n) for n in lengths])
    mean, scale = feat.normalisation(rows["features"], rows["candidate"], weights)
    return Database(
        fps=float(fps), bone_names=list(reference.names), parents=reference.parents.copy(),
        rest=reference.rest.copy(), roles=roles, feature_mean=mean, feature_scale=scale,
        clip_index=clip_index, frame_index=frame_index, clip_names=names,
        clip_starts=np.concatenate([[0], np.cumsum(lengths)]), clip_mirrored=np.array(mirrored),
        clip_source_fps=np.array(source_fps, dtype=np.float64), clip_tags=tags, **rows)


# ---------------------------------------------------------------------------------------
# Clips that look like walks must travel (a library read wrong holds no locomotion)

LOCOMOTION_WORDS = ("walk", "run", "jog", "dash", "sprint", "backward", "sidestep", "strafe")
STILL_TRAVEL_M_S = 0.2      # a clip whose hips never travel faster than this over TRAVEL_WINDOW_S holds no
TRAVEL_WINDOW_S = 1.0       # root motion (its 90th percentile; a walk travels about 1.3 m/s)
TRAVEL_PERCENTILE = 90


def looks_like_locomotion(clip_name):
    """True when the clip's name says it travels (LOCOMOTION_WORDS)."""
    name = "".join(c for c in clip_name.lower() if c.isalnum())
    return any(word in name for word in LOCOMOTION_WORDS)


def travel_speed_m_s(ground_xy, fps):
    """The clip's travel speed (m/s): the TRAVEL_PERCENTILE of its ground displacement over
    TRAVEL_WINDOW_S windows (ground_xy (F, 2) metres; the whole clip when shorter)."""
    ground_xy = np.asarray(ground_xy, dtype=np.float64)
    window = max(1, min(len(ground_xy) - 1, int(round(TRAVEL_WINDOW_S * fps))))
    if len(ground_xy) < 2:
        return 0.0
    step = np.linalg.norm(ground_xy[window:] - ground_xy[:-window], axis=1) * fps / window
    return float(np.percentile(step, TRAVEL_PERCENTILE))


def still_locomotion(names, mirrored, ground_xy, fps):
    """[(clip name, travel m/s)] of the unmirrored clips whose names say they travel but
    whose root (the hips) barely moves (travel_speed_m_s under STILL_TRAVEL_M_S)."""
    out = []
    for name, is_mirror, xy in zip(names, mirrored, ground_xy):
        if not is_mirror and looks_like_locomotion(name):
            speed = travel_speed_m_s(xy, fps)
            if speed < STILL_TRAVEL_M_S:
                out.append((name, speed))
    return out


def _shown(still):
    names = ", ".join(f"'{n}' ({v:.2f} m/s)" for n, v in still[:3])
    return names + (f" and {len(still) - 3} more" if len(still) > 3 else "")


def _moving_bone(clip, legs):
    """(bone name, travel m/s) of the highest bone of `clip` (read on its armature's whole
    skeleton) that both legs (bone names) hang from and that travels at a walk's pace, or None."""
    names, parents = clip.skeleton.names, np.asarray(clip.skeleton.parents)
    if not all(leg in names for leg in legs):
        return None
    lowest = common_ancestor(parents, *(names.index(leg) for leg in legs))
    chain = []
    while lowest is not None and lowest >= 0:
        chain.insert(0, lowest)
        lowest = parents[lowest]
    grot, gpos = fk.forward(clip.skeleton, np.asarray(clip.rotations, dtype=np.float64), clip.root_location,
                            locations=clip.locations)
    _, gpos = fk.to_world(clip.matrix_world, grot, gpos)
    for b in chain:
        speed = travel_speed_m_s(gpos[:, b, :2], clip.fps)
        if speed >= 2 * STILL_TRAVEL_M_S:
            return names[b], speed
    return None


def no_root_motion_message(still, sources, roles, reference, role_overrides=None):
    """Why a database of these clips cannot walk, and what to set."""
    hips = reference.names[roles["hips"]]
    text = (f"The clips named as walks or runs hold almost no root motion: their hips bone '{hips}' travels under "
            f"{STILL_TRAVEL_M_S:g} m/s in {_shown(still)}, so the database would hold no locomotion")
    by_name = {c.name: c for c in sources}
    moving = _moving_bone(by_name.get(still[0][0], sources[0]),
                          [reference.names[roles[side]] for side in ("left_upleg", "right_upleg")])
    if moving is not None and moving[0] != hips:
        return (f"{text}. Bone '{moving[0]}' moves ({moving[1]:.2f} m/s): if it is the body's, set Bone Roles > "
                f"Hips to '{moving[0]}'{' (it is set to ' + repr(hips) + ')' if (role_overrides or {}).get('hips') else ''}")
    return (f"{text}. They look exported 'In Place' (without root motion) or with the motion on a bone the rig "
            f"does not hold: export them with root motion, or set Bone Roles > Hips to the bone that carries it")


def locomotion_warning(db):
    """A warning naming the database's clips whose names say they travel but whose hips
    barely move (some of them: all of them is refused by `build`), or None."""
    starts = db.clip_starts
    still = still_locomotion(db.clip_names, db.clip_mirrored,
                             [db.root_position[starts[c]:starts[c + 1]] for c in range(len(db.clip_names))], db.fps)
    if not still:
        return None
    return (f"{len(still)} clip(s) named as walks or runs hold almost no root motion (their hips travel under "
            f"{STILL_TRAVEL_M_S:g} m/s): {_shown(still)}; export them with root motion, or remove or re-tag them")


# ---------------------------------------------------------------------------------------
# Cache

def content_key(clips, fps, mirror, weights=None, role_overrides=None):
    """Hex digest of everything the database depends on."""
    h = hashlib.sha256()
    h.update(f"v{FORMAT_VERSION} fps={fps} mirror={bool(mirror)}".encode())
    h.update(repr(sorted({**defaults.FEATURE_WEIGHTS, **(weights or {})}.items())).encode())
    h.update(repr(sorted((role_overrides or {}).items())).encode())
    for clip in clips:
        h.update(clip.name.encode() + b"\0" + repr(float(clip.fps)).encode())
        h.update(b"tags:" + ",".join(clip.tags).encode())
        h.update("\0".join(clip.skeleton.names).encode())
        for a in (clip.skeleton.parents, clip.skeleton.rest, clip.rotations, clip.root_location, clip.matrix_world):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        if clip.locations is not None:         # bones other than the root with a location (before body_rooted)
            h.update(b"locations:" + np.ascontiguousarray(clip.locations, dtype=np.float64).tobytes())
    return h.hexdigest()[:32]


_SCALARS = ("fps",)
_LISTS = ("bone_names", "clip_names", "clip_tags")


def save(db, path):
    """Write `db` to an .npz file atomically (no pickles)."""
    arrays = {k: v for k, v in vars(db).items() if isinstance(v, np.ndarray)}
    arrays["fps"] = np.array(db.fps)
    arrays["bone_names"] = np.array(db.bone_names, dtype=str)
    arrays["clip_names"] = np.array(db.clip_names, dtype=str)
    arrays["clip_tags"] = np.array(db.clip_tags, dtype=str)
    arrays["role_names"] = np.array(list(db.roles), dtype=str)
    arrays["role_bones"] = np.array(list(db.roles.values()), dtype=np.int64)
    arrays["key"] = np.array(db.key)
    arrays["format_version"] = np.array(FORMAT_VERSION)
    npz.save_atomic(path, arrays)


# What np.load and the checks below raise for a missing, truncated, corrupt or foreign file.
CACHE_READ_ERRORS = (OSError, EOFError, KeyError, TypeError, ValueError, IndexError, zipfile.BadZipFile)


class CacheError(ValueError):
    """A cache file that must not be used; the message says why."""


def read(path, expected_key=None):
    """(Database, None) from the cache file `path`; (None, None) when there is no file;
    (None, reason) when the file is damaged, of another format version or key, or fails
    the consistency checks (_check_consistent): such a file must be rebuilt."""
    if not os.path.isfile(path):
        return None, None
    try:
        with np.load(path, allow_pickle=False) as data:
            version = int(data["format_version"])
            if version != FORMAT_VERSION:
                raise CacheError(f"format version {version}, this add-on writes {FORMAT_VERSION}")
            key = str(data["key"])
            if expected_key is not None and key != expected_key:
                raise CacheError(f"it holds the database {key[:8]}..., not {expected_key[:8]}...")
            fields = {}
            for name in Database.__dataclass_fields__:
                if name in ("roles", "key"):
                    continue
                value = data[name]
                fields[name] = [str(s) for s in value] if name in _LISTS else (
                    float(value) if name in _SCALARS else np.array(value))
            roles = {str(r): int(b) for r, b in zip(data["role_names"], data["role_bones"])}
        db = Database(roles=roles, key=key, **fields)
        _check_consistent(db)
        return db, None
    except CacheError as e:
        return None, str(e)
    except CACHE_READ_ERRORS as e:   # truncated, corrupt or foreign
        return None, f"unreadable ({type(e).__name__}: {str(e)[:80]})"


def load(path, expected_key=None):
    """The Database in `path`, or None if it is missing, corrupt, foreign or stale."""
    return read(path, expected_key)[0]


def _check_consistent(db):
    """Raise CacheError unless every array of `db` has its shape, finite values and
    in-range indices (what the search and the bake index with)."""
    n, bones = db.frame_count, len(db.bone_names)
    clips = len(db.clip_names)
    shapes = {"rotations": (n, bones, 4), "bone0_position": (n, 3), "bone0_rotation": (n, 4),
              "root_position": (n, 2), "root_heading": (n,), "root_velocity": (n, 2),
              "root_angular_velocity": (n,), "features": (n, feat.FEATURE_SIZE),
              "feature_mean": (feat.FEATURE_SIZE,), "feature_scale": (feat.FEATURE_SIZE,), "contacts": (n, 2),
              "toe_height": (n, 2), "toe_speed": (n, 2), "gait": (n,), "candidate": (n,), "clip_index": (n,),
              "frame_index": (n,), "parents": (bones,), "rest": (bones, 4, 4), "clip_starts": (clips + 1,),
              "clip_mirrored": (clips,), "clip_source_fps": (clips,)}
    for name, shape in shapes.items():
        if getattr(db, name).shape != shape:
            raise CacheError(f"{name} has the shape {getattr(db, name).shape}, expected {shape}")
    for name in shapes:
        value = getattr(db, name)
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise CacheError(f"{name} holds NaN or infinite values")
    if n == 0 or not np.any(db.candidate):
        raise CacheError("it holds no candidate frames")
    if not np.all(db.feature_scale > 0) or not np.all(db.clip_source_fps > 0) or db.fps <= 0:
        raise CacheError("a scale or frame rate is not positive")
    if not all(-1 <= p < i for i, p in enumerate(db.parents)):
        raise CacheError("a bone's parent index is out of range")
    if not set(ROLES) <= set(db.roles) or not all(0 <= b < bones for b in db.roles.values()):
        raise CacheError(f"the bone roles {db.roles} do not index its {bones} bones")
    starts = db.clip_starts
    if starts[0] != 0 or starts[-1] != n or np.any(np.diff(starts) <= 0):
        raise CacheError("its clip table is out of order")
    if np.any(db.clip_index != np.repeat(np.arange(clips), np.diff(starts))) or \
            np.any(db.frame_index != np.arange(n) - starts[db.clip_index]):
        raise CacheError("its clip and frame indices do not match the clip table")
    if not np.all(np.isin(db.gait, (gait.STAND, gait.WALK, gait.RUN))):
        raise CacheError("a gait label is out of range")
    if len(db.clip_tags) != clips:
        raise CacheError(f"it holds gait tags for {len(db.clip_tags)} of its {clips} clips")


def cache_path(directory, key):
    return os.path.join(directory, f"database-{key}.npz")
