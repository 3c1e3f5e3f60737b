"""Checks on the motion a database is made of: the limits (frame time, finite values,
root speed, memory) that the BVH import (core.bvh) and the build (core.database) apply to
every clip, and the locomotion check (clips named as walks must travel). Each check
names the clip (and the frame) at fault.
"""

import numpy as np

from . import fk, quat
from .errors import MotionMatchingError
from .skeleton import common_ancestor, skeleton_difference

MIN_CLIP_DURATION_S = 1.0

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


# --- Sane source motion (the limits above) ---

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


def check_durations(clips):
    """Raise DatabaseError naming the clips shorter than MIN_CLIP_DURATION_S."""
    short = [clip for clip in clips if clip.duration_s < MIN_CLIP_DURATION_S]
    if short:
        more = "" if len(short) == 1 else (f" (and {len(short) - 1} more under {MIN_CLIP_DURATION_S:.0f} s: "
                                           + ", ".join(f"'{c.name}'" for c in short[1:]) + ")")
        raise DatabaseError(f"Clip '{short[0].name}' lasts {short[0].duration_s:.2f} s{more}; clips need at least "
                            f"{MIN_CLIP_DURATION_S:.0f} s of motion (remove {'it' if len(short) == 1 else 'them'} "
                            f"from the build)")


def check_one_skeleton(clips):
    """Raise DatabaseError naming the first clip whose skeleton is not the first clip's
    (core.skeleton.skeleton_difference: the same capture's with bones changed)."""
    reference = clips[0].skeleton
    for clip in clips:
        reason = skeleton_difference(reference, clip.skeleton)
        if reason:
            raise DatabaseError(f"Clip '{clip.name}' has another skeleton than '{clips[0].name}' ({reason}), the "
                                f"same capture's with bones changed; restore the clip, or build one database per "
                                f"skeleton")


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
    lowest = common_ancestor(parents, [names.index(leg) for leg in legs])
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
                          [reference.names[roles[side]] for side in ("left_thigh", "right_thigh")])
    if moving is not None and moving[0] != hips:
        return (f"{text}. Bone '{moving[0]}' moves ({moving[1]:.2f} m/s): if it is the body's, set Bone Roles > "
                f"Hips to '{moving[0]}'{' (it is set to ' + repr(hips) + ')' if (role_overrides or {}).get('hips') else ''}")
    return (f"{text}. They look exported 'In Place' (without root motion) or with the motion on a bone the rig "
            f"does not hold: export them with root motion, or set Bone Roles > Hips to the bone that carries it")


def check_travels(names, mirrored, ground_xy, fps, sources, roles, reference, role_overrides=None):
    """Raise DatabaseError (no_root_motion_message) when every unmirrored clip named as a
    walk or run (`names`, `mirrored` (C,), root ground positions `ground_xy` [(F, 2)] m at
    `fps`) barely travels: the database would hold no locomotion."""
    still = still_locomotion(names, mirrored, ground_xy, fps)
    walks = [n for n, m in zip(names, mirrored) if not m and looks_like_locomotion(n)]
    if walks and len(still) == len(walks):
        raise DatabaseError(no_root_motion_message(still, sources, roles, reference, role_overrides))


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
