"""BVH files: a strict check of the whole file and unit detection, before Blender imports them.

Blender's importer does the real import; this module answers "will Blender's importer
read this file, and is its motion sane?" with a clear message naming the line or frame,
and "what length unit does its skeleton use?". The limits are core.clip_checks's block.
"""

import os
from dataclasses import dataclass, field

import numpy as np

from . import clip_checks
from .errors import MotionMatchingError

# Length units met in practice (metres per file unit).
UNITS_M = {
    "metres": 1.0,
    "decimetres": 0.1,
    "centimetres": 0.01,
    "millimetres": 0.001,
    "inches": 0.0254,
    "feet": 0.3048,
    "CMU units": 0.056444,  # (1/0.45) inch, the CMU database's unit
}
ADULT_HIP_HEIGHT_M = 0.95     # the hips above the lowest toe or foot joint, as captured
ADULT_HEIGHT_M = 1.7          # the whole skeleton's height, for one without named hips and feet
UNIT_SAMPLE_FRAMES = 64       # the motion rows (spread over the clip) units and the up axis are read from
# A file larger than this is refused unread: the most motion values the import's memory
# limit allows (core.clip_checks.IMPORT_BYTES_PER_VALUE) at 32 characters each.
MAX_FILE_BYTES = clip_checks.MEMORY_LIMIT_BYTES // clip_checks.IMPORT_BYTES_PER_VALUE * 32


class BVHError(MotionMatchingError):
    pass


# The channel names Blender's importer reads (case-insensitive); any other is an error.
CHANNEL_NAMES = ("xposition", "yposition", "zposition", "xrotation", "yrotation", "zrotation")


@dataclass
class BVHHeader:
    joint_names: list
    parents: np.ndarray        # (J,) int, -1 for the root
    offsets: np.ndarray        # (J,) + end sites: (J + E, 3) file units, see `end_sites`
    end_sites: np.ndarray      # (E, 3) positions of end sites relative to their joint
    end_parents: np.ndarray    # (E,) joint index of each end site
    channel_count: int
    frame_count: int
    frame_time_s: float
    channels: list = field(default_factory=list)   # per joint, its channel names (lower case)
    motion: np.ndarray = None  # (frames, channel_count) the motion rows, file units and degrees

    @property
    def fps(self):
        return 1.0 / self.frame_time_s

    @property
    def root_position_columns(self):
        """Columns of the root's X, Y, Z position channels in `motion`, or None without them."""
        names = self.channels[0] if self.channels else []
        if not all(axis + "position" in names for axis in "xyz"):
            return None
        return [names.index(axis + "position") for axis in "xyz"]


def _decode(path):
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise BVHError(f"Cannot read '{path}': {e.strerror}") from e
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        return raw.decode("latin-1")   # decodes any bytes; a binary file fails on HIERARCHY


def _floats(tokens, count, what):
    """`count` finite numbers from `tokens`, or the reason they are not (a str)."""
    if len(tokens) != count:
        return f"{what} needs {count} numbers, found {len(tokens)}"
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        return f"{what} holds a value that is not a number"
    if not all(np.isfinite(values)):
        return f"{what} holds NaN or infinite values ({' '.join(tokens)})"
    return values


def _channels(tokens, where):
    """The channel names (lower case) of a CHANNELS line's tokens; BVHError if malformed."""
    try:
        n = int(tokens[1])
    except (IndexError, ValueError) as e:
        raise BVHError(f"{where}: CHANNELS needs a count") from e
    names = [t.lower() for t in tokens[2:]]
    if len(names) != n:
        raise BVHError(f"{where}: CHANNELS says {n} but lists {len(names)}")
    unknown = [t for t, name in zip(tokens[2:], names) if name not in CHANNEL_NAMES]
    if unknown:
        raise BVHError(f"{where}: unknown channel '{unknown[0]}' (channels are X/Y/Z position and rotation)")
    if len(set(names)) != len(names):
        raise BVHError(f"{where}: a channel is listed twice ({' '.join(tokens[2:])})")
    rotations = sum(name.endswith("rotation") for name in names)
    if rotations not in (0, 3):
        raise BVHError(f"{where}: {rotations} rotation channel(s); a joint has all three or none")
    return names


def _hierarchy(path, lines):
    """Parse the HIERARCHY of `lines` (tokenised, non-empty: (line number, tokens)).
    Returns (names, parents, offsets, end sites, end parents, channels, index of MOTION)."""
    names, parents, offsets, end_sites, end_parents, channels = [], [], [], [], [], []
    stack = []
    k = 1
    while k < len(lines):
        number, tokens = lines[k]
        where = f"'{path}' line {number}"
        key = tokens[0].upper()
        if key in ("ROOT", "JOINT") or (key == "END" and len(tokens) > 1 and tokens[1].upper() == "SITE"):
            if key == "ROOT" and (stack or names):
                raise BVHError(f"{where}: a second ROOT (one skeleton per file)")
            if key != "ROOT" and not stack:
                raise BVHError(f"{where}: {key} outside a joint")
            if key != "END" and len(tokens) < 2:
                raise BVHError(f"{where}: {key} without a name")
            body = lines[k + 1:k + 4]
            if len(body) < 2 or body[0][1] != ["{"] or body[1][1][0].upper() != "OFFSET":
                raise BVHError(f"{where}: {key} must be followed by '{{' and an OFFSET line")
            offset = _floats(body[1][1][1:], 3, f"'{path}' line {body[1][0]}: OFFSET")
            if isinstance(offset, str):
                raise BVHError(offset)
            if key == "END":
                end_parents.append(stack[-1])
                end_sites.append(offset)
                stack.append(None)
                k += 3
                continue
            if len(body) < 3 or body[2][1][0].upper() != "CHANNELS":
                raise BVHError(f"{where}: the OFFSET of {key} '{' '.join(tokens[1:])}' must be followed by CHANNELS")
            channels.append(_channels(body[2][1], f"'{path}' line {body[2][0]}"))
            parents.append(stack[-1] if stack else -1)
            names.append("_".join(tokens[1:]))          # as Blender's importer names the bone
            offsets.append(offset)
            stack.append(len(names) - 1)
            k += 4
            continue
        if tokens == ["}"]:
            if not stack:
                raise BVHError(f"{where}: unbalanced '}}'")
            stack.pop()
        elif key == "MOTION":
            if not names:
                raise BVHError(f"'{path}' has no ROOT joint")
            if stack:
                break
            return names, parents, offsets, end_sites, end_parents, channels, k
        else:
            raise BVHError(f"{where}: unexpected '{' '.join(tokens)[:40]}' in the HIERARCHY")
        k += 1
    if not names:
        raise BVHError(f"'{path}' has no ROOT joint")
    raise BVHError(f"'{path}' is truncated: the HIERARCHY never ends in a MOTION section")


def _frames_header(path, lines, k):
    """(frame count, frame time s) from the two lines after MOTION (as Blender's importer
    reads them: `Frames: N` and `Frame Time: T`)."""
    frames = lines[k + 1][1] if k + 1 < len(lines) else []
    time = lines[k + 2][1] if k + 2 < len(lines) else []
    try:
        if len(frames) != 2 or frames[0].lower() != "frames:" or len(time) != 3 or \
                [t.lower() for t in time[:2]] != ["frame", "time:"]:
            raise ValueError
        return int(frames[1]), float(time[2])
    except ValueError as e:
        raise BVHError(f"'{path}' is truncated: 'Frames: N' and 'Frame Time: T' must follow MOTION") from e


def _header_lines(raw_lines):
    """Tokenised non-empty lines (line number, tokens) up to the two after MOTION, and the
    index into `raw_lines` where the motion rows begin (len(raw_lines) without MOTION)."""
    lines, after_motion = [], None
    for i, line in enumerate(raw_lines):
        tokens = line.split()
        if not tokens:
            continue
        lines.append((i + 1, tokens))
        if after_motion is not None:
            after_motion += 1
            if after_motion == 2:
                return lines, i + 1
        elif tokens[0].upper() == "MOTION":
            after_motion = 0
    return lines, len(raw_lines)


_WHITESPACE = np.zeros(256, dtype=bool)
_WHITESPACE[[9, 10, 11, 12, 13, 32]] = True


def _values_per_line(body):
    """Number of whitespace-separated values on each line of `body` (str), vectorised."""
    data = np.frombuffer(body.encode("utf-8", errors="replace"), dtype=np.uint8)
    newline = data == 10
    space = _WHITESPACE[data]
    start = ~space
    start[1:] &= space[:-1]
    line_of = np.cumsum(newline)
    return np.bincount(line_of[start], minlength=int(newline.sum()) + 1)


def _parse_numbers(text, count):
    """The `count` numbers of `text` (whitespace-separated) as float64 (NumPy's parser, else
    Python's float for what it does not read), or None if one is not a number."""
    import warnings
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            values = np.fromstring(text, dtype=np.float64, sep=" ")
        if values.size == count:
            return values
    except (ValueError, DeprecationWarning):
        pass
    try:
        return np.array(text.split(), dtype=np.float64)
    except ValueError:
        return None


def read_header(path, fps=None):
    """Parse and check a whole BVH file, motion included; raises BVHError naming what is
    wrong (and the line), so that Blender's importer never meets a file it cannot read.

    Checks the structure Blender's importer expects (each ROOT/JOINT/End Site followed by
    '{', OFFSET and, for joints, CHANNELS), finite OFFSETs, known channel names, that
    `Frames:` is at least 1 and equals the number of motion rows, that every row holds the
    channel count of finite numbers, that the frame time is within the limits
    (core.clip_checks.MIN_FRAME_TIME_S .. MAX_FRAME_TIME_S) and, before the rows are read,
    that they fit in the import's memory limit. fps: the frame rate the user sets for the
    clip instead of its Frame Time (then the header's `frame_time_s` is 1 / fps).
    """
    try:
        size = os.path.getsize(path)
    except OSError as e:
        raise BVHError(f"Cannot read '{path}': {e.strerror}") from e
    if size > MAX_FILE_BYTES:
        raise BVHError(f"'{path}' is {size / 1e6:,.0f} MB, more than a clip that fits the "
                       f"{clip_checks.MEMORY_LIMIT_BYTES / 1e9:g} GB import limit can hold: split it")
    raw_lines = _decode(path).splitlines()
    lines, body_start = _header_lines(raw_lines)
    if not lines or lines[0][1][0].upper() != "HIERARCHY":
        raise BVHError(f"'{path}' is not a BVH file: it must start with HIERARCHY")
    names, parents, offsets, end_sites, end_parents, channels, k = _hierarchy(path, lines)
    frame_count, frame_time_s = _frames_header(path, lines, k)
    if fps:
        frame_time_s = 1.0 / fps
    if frame_count < 1:
        raise BVHError(f"'{path}' holds no motion (Frames: {frame_count})")
    problem = clip_checks.frame_time_problem(frame_time_s)
    if problem:
        raise BVHError(f"'{path}': {problem}")
    channel_count = sum(len(c) for c in channels)
    need = frame_count * channel_count * clip_checks.IMPORT_BYTES_PER_VALUE
    if need > clip_checks.MEMORY_LIMIT_BYTES:
        raise BVHError(f"'{path}': {frame_count:,} frames of {channel_count} channels need about "
                       f"{need / 1e9:.1f} GB to import, over the {clip_checks.MEMORY_LIMIT_BYTES / 1e9:g} GB limit; "
                       f"split the clip")
    body = "\n".join(raw_lines[body_start:])
    counts = _values_per_line(body)
    rows = np.flatnonzero(counts)                       # non-empty lines, as Blender reads them
    if len(rows) != frame_count:
        state = "is truncated: " if len(rows) < frame_count else ""
        raise BVHError(f"'{path}' {state}Frames says {frame_count} but the file holds {len(rows)} motion rows")
    wrong = rows[counts[rows] != channel_count]
    if len(wrong):
        raise BVHError(f"'{path}' line {body_start + wrong[0] + 1}: {counts[wrong[0]]} values in a motion row of "
                       f"{channel_count} channels (is truncated or malformed)")
    values = _parse_numbers(body, frame_count * channel_count)
    if values is None:
        bad = next(r for r in rows if not all(_number_like(t) for t in raw_lines[body_start + r].split()))
        raise BVHError(f"'{path}' line {body_start + bad + 1}: the motion data holds a value that is not a number")
    motion = values.reshape(frame_count, channel_count)
    bad = clip_checks.first_non_finite(motion)
    if bad is not None:
        raise BVHError(f"'{path}' line {body_start + rows[bad] + 1} (frame {bad + 1}): the motion data holds NaN "
                       f"or infinite values")
    return BVHHeader(names, np.array(parents), np.array(offsets, dtype=np.float64),
                     np.array(end_sites, dtype=np.float64).reshape(-1, 3), np.array(end_parents, dtype=int),
                     channel_count, frame_count, frame_time_s, channels, motion)


def _number_like(token):
    try:
        float(token)
        return True
    except ValueError:
        return False


def check_motion(path, header, metres_per_unit, database_fps, mirror=True):
    """Raise BVHError naming the file (and the frame) when its motion breaks a limit of
    core.clip_checks: a root jump faster than MAX_ROOT_SPEED_M_S (in metres after the unit
    scale), or a length whose import or build would not fit in MEMORY_LIMIT_BYTES."""
    body = body_root_positions(header)
    if body is not None:
        jump = clip_checks.first_root_jump(body * metres_per_unit, header.fps)
        if jump is not None:
            frame, speed = jump
            raise BVHError(f"'{path}': the root jumps at {speed:,.1f} m/s between frames {frame} and {frame + 1} "
                           f"(over {clip_checks.MAX_ROOT_SPEED_M_S:g} m/s, faster than a human moves; check the "
                           f"motion data or the scale)")
    duration_s = (header.frame_count - 1) * header.frame_time_s
    problem = clip_checks.clip_size_problem(duration_s, len(header.joint_names), database_fps, mirror)
    if problem:
        raise BVHError(f"'{path}': {problem}")


def rest_positions(header):
    """Rest positions (J, 3) of the joints and (E, 3) of the end sites, file units."""
    pos = np.zeros((len(header.joint_names), 3))
    for j, parent in enumerate(header.parents):
        pos[j] = header.offsets[j] if parent < 0 else pos[parent] + header.offsets[j]
    pos -= pos[0]  # the root's own OFFSET is its capture-volume position, not a bone
    ends = pos[header.end_parents] + header.end_sites if len(header.end_sites) else np.zeros((0, 3))
    return pos, ends


def sample_rows(header, count=UNIT_SAMPLE_FRAMES):
    """Indices of up to `count` motion rows spread evenly over the clip."""
    return np.unique(np.linspace(0, header.frame_count - 1, min(count, header.frame_count)).round().astype(int))


def posed_positions(header, rows=None):
    """World positions (S, J, 3) of the joints and (S, E, 3) of the end sites, file units,
    at motion rows `rows` (default: sample_rows), by the file's own forward kinematics as
    Blender's importer reads it: a joint with position channels is placed by them instead
    of its OFFSET (an axis without a channel at 0), rotations apply in the channel order."""
    from . import quat
    rows = sample_rows(header) if rows is None else np.asarray(rows)
    motion = header.motion[rows]
    count = len(rows)
    joints = len(header.joint_names)
    rot = np.empty((count, joints, 4))
    pos = np.empty((count, joints, 3))
    column = 0
    for j, (parent, channels) in enumerate(zip(header.parents, header.channels)):
        index = {c: column + k for k, c in enumerate(channels)}
        column += len(channels)
        if any(c.endswith("position") for c in channels):
            local = np.stack([motion[:, index[a + "position"]] if a + "position" in index else np.zeros(count)
                              for a in "xyz"], axis=1)
        else:
            local = np.broadcast_to(header.offsets[j], (count, 3))
        order = "".join(c[0].upper() for c in channels if c.endswith("rotation"))
        turn = quat.from_euler(np.radians(motion[:, [index[a + "rotation"] for a in "xyz"]]), order[::-1]) \
            if order else quat.identity((count,))
        if parent < 0:
            rot[:, j], pos[:, j] = turn, local
        else:
            rot[:, j] = quat.mul(rot[:, parent], turn)
            pos[:, j] = pos[:, parent] + quat.mul_vec(rot[:, parent], local)
    ends = pos[:, header.end_parents] + quat.mul_vec(rot[:, header.end_parents], header.end_sites) \
        if len(header.end_sites) else np.zeros((count, 0, 3))
    return pos, ends


@dataclass
class Stature:
    """How a BVH skeleton stands, in file units, from its posed motion (`stature`)."""
    up_axis: int               # 1: Y up (the BVH convention), 2: Z up
    hips: int                  # joint index of the hips role (core.body_map.detect_body_map), or -1
    legs: bool                 # upper legs and feet found (core.body_map.detect_body_map)
    hip_height: float          # the hips above the lowest toe or foot joint (median over the samples); 0 without
    height: float              # the whole skeleton's height, lowest to highest joint or end site (median)
    below_hips: float          # how far the lowest joint or end site hangs below the hips (median)


def stature(header):
    """The Stature of a BVH skeleton: its up axis (Y or Z, the one its hips stand above its
    feet along, or its body is longest along), its hips and legs by name, its hip height
    and standing height, read from the posed motion (not the rest pose, which may hold the
    limbs along another axis, and whose root may be a joint on the floor)."""
    from . import body_map
    names, parents = list(header.joint_names), np.asarray(header.parents)
    pos, ends = posed_positions(header)
    everything = np.concatenate([pos, ends], axis=1)
    found = body_map.detect_body_map(names, parents)       # the hips: where the legs meet, if not by name
    roles = {role: names.index(found[role]) if role in found else None for role in body_map.CAPTURE_ROLES}
    legs = all(roles[r] is not None for r in ("left_thigh", "right_thigh", "left_foot", "right_foot"))
    hips = roles["hips"]
    feet = [roles[r] for r in ("left_foot", "right_foot", "left_toe", "right_toe") if roles[r] is not None]
    if hips is not None and legs:
        up_vector = np.mean(pos[:, hips] - pos[:, feet].mean(axis=1), axis=0)
    else:
        spread = everything - everything.mean(axis=1, keepdims=True)
        up_vector = np.abs(np.einsum("sji,sjk->ik", spread, spread)).diagonal()  # the longest axis
    up_axis = 2 if abs(up_vector[2]) > abs(up_vector[1]) and abs(up_vector[2]) > abs(up_vector[0]) else 1
    up = everything[..., up_axis]
    height = float(np.median(up.max(axis=1) - up.min(axis=1)))
    hip_height = float(np.median(pos[:, hips, up_axis] - pos[:, feet, up_axis].min(axis=1))) \
        if hips is not None and legs else 0.0
    hips_up = pos[:, hips if hips is not None else 0, up_axis]
    below = float(np.median(hips_up - up.min(axis=1)))
    return Stature(up_axis, -1 if hips is None else int(hips), legs, hip_height, height, below)


def hip_height(header):
    """Height of the hips above the lowest toe or foot joint as captured (file units):
    Stature.hip_height, else the lowest joint's depth below the root (a skeleton without
    named legs)."""
    found = stature(header)
    return found.hip_height if found.hip_height > 0 else found.below_hips


def check_legs(path, header, found=None):
    """BVHError for a skeleton without legs: no upper legs and feet by name and nothing
    hanging below its hips (an upper-body capture): it cannot walk a path."""
    found = found or stature(header)
    if found.legs or found.below_hips > 0.3 * found.height:
        return
    raise BVHError(f"'{path}' has no legs: no joints named as upper legs and feet (such as LeftUpLeg/LeftFoot, "
                   f"thigh_l/foot_l, UpperLeg_L/Foot_L) and none hanging below its hips; motion matching walks the "
                   f"legs, so import a capture of the whole body")


def detect_unit(header):
    """(unit name, metres per unit) that puts the hips closest to an adult's
    ADULT_HIP_HEIGHT_M above the toes (a skeleton without named hips and feet: its height
    closest to ADULT_HEIGHT_M), read from the whole posed skeleton (`stature`)."""
    found = stature(header)
    if found.hip_height > 0:
        measure, adult = found.hip_height, ADULT_HIP_HEIGHT_M
    else:
        measure, adult = found.height, ADULT_HEIGHT_M
    if measure <= 0.0:
        raise BVHError("Cannot detect the units: the skeleton has no height (every joint at one point); "
                       "set the scale by hand")
    name = min(UNITS_M, key=lambda u: abs(np.log(measure * UNITS_M[u] / adult)))
    return name, UNITS_M[name]


def body_root_positions(header, found=None):
    """(F, 3) file-unit positions of the joint that carries the body's motion: the hips
    (Stature.hips) when the file's root is a joint above them (a static floor joint), else
    the root's position channels; None when that joint never moves by a channel."""
    found = found or stature(header)
    if found.hips > 0:
        return posed_positions(header, np.arange(header.frame_count))[0][:, found.hips]
    columns = header.root_position_columns
    return None if columns is None else header.motion[:, columns]
