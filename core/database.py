"""The motion-matching database: every clip (and its mirror) resampled to one rate, with
per-frame features, pose, root motion and foot contacts.

Arrays in, arrays out: the Blender bridge supplies core.clip.ClipData read from armature
actions. The clip checks are core.clip_checks, the mirror core.mirror, clips of other
skeletons core.reference_skeleton, the cache file core.database_cache.
"""

from dataclasses import dataclass, field

import numpy as np

from . import features as feat
from . import fk, gait, quat
from .clip import body_rooted, in_world
from .clip_checks import (DatabaseError, check_clip_motion, check_durations, check_one_skeleton, check_total_size,
                          check_travels)
from .body_map import capture_roles
from .mirror import local_reflections, mirror_pose
from .reference_skeleton import on_reference_skeleton
from .sampling import resample_channels

# Foot contact labels: the toe joint within this height of the clip's floor and slower than this.
CONTACT_HEIGHT_M = 0.06    # toe joint height above the clip's floor
CONTACT_SPEED_M_S = 0.6    # toe joint horizontal speed
CONTACT_FILTER_FRAMES = 5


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
    features = feat.clip_features(j["hips"], j["left_thigh"], j["right_thigh"], j["left_foot"], j["right_foot"], fps)
    root_xy, heading = feat.root_frame(j["hips"], j["left_thigh"], j["right_thigh"])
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
    clips = on_reference_skeleton(clips)
    check_durations(clips)
    check_one_skeleton(clips)
    try:
        roles = capture_roles(reference.names, reference.parents, role_overrides)
    except ValueError as e:
        raise DatabaseError(f"Clip '{clips[0].name}': {e}") from e
    parts, names, mirrored, source_fps, tags = _clip_parts(clips, fps, mirror, roles, progress)
    check_travels(names, mirrored, [p["root_position"] for p in parts], fps, sources, roles, reference,
                  role_overrides)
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


def _clip_parts(clips, fps, mirror, roles, progress):
    """(parts, names, mirrored, source_fps, tags), one entry per database clip: every clip
    resampled to `fps` and (mirror) its mirror after it; parts are _clip_rows dicts. The
    bone-local reflections are read once, from the first clip's motion."""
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
    return parts, names, mirrored, source_fps, tags
