"""Gait labels: one per database frame (stand, walk, run), from the clip's name and the
frame's travel speed. The database stores them (Database.gait); the matcher's gait cost
(core.matching) and the directing issue's gait tags read the same labels.
"""

import numpy as np

STAND, WALK, RUN = 0, 1, 2
NAMES = ("stand", "walk", "run")

# --- label constants ------------------------------------------------------------------
STAND_BELOW_M_S = 0.3          # slower than this (1 s average): standing, whatever the clip
RUN_ABOVE_M_S = 2.2            # a clip named neither walk nor run: faster than this is running
WALK_IN_RUN_CLIP_BELOW_M_S = 1.6   # a clip named both (run to walk): slower than this walks
SPEED_WINDOW_S = 1.0           # the speed a label reads is averaged over this
# --- desired gait from the path's speed -----------------------------------------------
DESIRED_RUN_FROM_M_S = 2.2     # a path faster than this asks for running
DESIRED_STAND_BELOW_M_S = 0.2  # slower than this asks for standing (any gait may stop)


def smoothed(values, frames):
    n = max(1, int(frames))
    pad = np.pad(np.asarray(values, np.float64), (n // 2, n - 1 - n // 2), mode="edge")
    return np.convolve(pad, np.ones(n) / n, mode="valid")


def frame_gaits(clip_name, speed_m_s, fps):
    """(F,) int8 gait labels of one clip: speed_m_s (F,) its root's ground speed."""
    speed = smoothed(speed_m_s, SPEED_WINDOW_S * fps)
    name = clip_name.lower()
    says_run, says_walk = ("run" in name or "jog" in name), ("walk" in name)
    if says_run and says_walk:
        moving = np.where(speed < WALK_IN_RUN_CLIP_BELOW_M_S, WALK, RUN)
    elif says_run:
        moving = np.full(len(speed), RUN)
    elif says_walk:
        moving = np.full(len(speed), WALK)
    else:
        moving = np.where(speed > RUN_ABOVE_M_S, RUN, WALK)
    return np.where(speed < STAND_BELOW_M_S, STAND, moving).astype(np.int8)


def desired_gait(speed_m_s):
    """The gait a path asks for at speed_m_s (scalar or array)."""
    speed = np.asarray(speed_m_s, np.float64)
    return np.where(speed > DESIRED_RUN_FROM_M_S, RUN, np.where(speed < DESIRED_STAND_BELOW_M_S, STAND, WALK))


def mismatch(desired, gaits):
    """(N,) 0 where gaits (N,) suit the desired gait, 1 where they do not. Standing frames
    suit every gait (starts and stops pass through them) and a stand may end a walk or a run."""
    gaits = np.asarray(gaits)
    if desired == STAND:
        return np.zeros(len(gaits))
    return ((gaits != desired) & (gaits != STAND)).astype(np.float64)


def mismatch_ahead(desired, gaits, clip_index, frames):
    """mismatch, taken as the largest over each frame and the `frames` frames after it in
    its clip (what playing on from it until the next search shows)."""
    m = mismatch(desired, gaits)
    out = m.copy()
    for k in range(1, int(frames) + 1):
        same = clip_index[k:] == clip_index[:-k]
        out[:-k] = np.maximum(out[:-k], np.where(same, m[k:], 0.0))
    return out


# --- clip tags (directing: a gait mark asks for clips with its tag) -----------------------
TAGS = ("stand", "walk", "run", "backward", "sidestep", "turn")
NAME_WORDS = {"stand": ("stand", "idle"), "walk": ("walk",), "run": ("run", "jog", "dash", "sprint"),
              "backward": ("backward",), "sidestep": ("sidestep", "strafe"),
              "turn": ("turn", "pivot", "changedirection")}
# Whole words of a name (between separators: _ - . space) that also ask for a gait tag.
SEPARATE_WORDS = {"back": "backward"}
# Style tags: every whole word of a clip's name (letters only, at least STYLE_MIN_LETTERS,
# holding no gait word of NAME_WORDS) becomes a tag of its own ("dataset-1_walk_tired_001":
# walk, tired), besides these, which name a library, a take or the database's mirrored
# copies rather than a style, or a side (a mirrored copy goes the other way).
STYLE_MIN_LETTERS = 3
NOT_STYLES = frozenset(("dataset", "data", "take", "clip", "clips", "mocap", "motion", "capture", "anim",
                        "animation", "action", "bvh", "fbx", "subject", "actor", "male", "female", "trial", "shot",
                        "scene", "seq", "export", "final", "mirror", "copy", "the", "and", "with", "left", "right"))
MOVING_SHARE_STAND = 0.5        # a clip moving less than this share of its frames is tagged stand
DIRECTION_SHARE = 0.5           # this share of its moving frames backward (sideways): tagged backward (sidestep)
TURN_ABOVE_RAD_S = 0.6          # heading rate (1 s average) a clip reaches somewhere: tagged turn


def name_words(clip_name):
    """The whole words of a clip name, lower case: split at anything but letters and digits
    (a Blender '.001' suffix and the database's ' (mirror)' go with it)."""
    import re
    return [w for w in re.split(r"[^a-z0-9]+", clip_name.lower()) if w]


def style_tags(clip_name):
    """The style tags of a clip's name, in name order: its whole words of letters only
    (STYLE_MIN_LETTERS or more) that hold no gait word and are not NOT_STYLES:
    'walk_tired_001' and 'run_old_001' give ('tired',) and ('old',); 'Male2_B3_Walk' and
    'Male2_C24_QuickSidestepLeft' give ()."""
    gait_words = set(TAGS) | {w for words in NAME_WORDS.values() for w in words}
    words = [w for w in name_words(clip_name) if w.isalpha() and len(w) >= STYLE_MIN_LETTERS
             and not any(g in w for g in gait_words) and w not in SEPARATE_WORDS and w not in NOT_STYLES]
    return tuple(dict.fromkeys(words))


def clip_tags(clip_name, velocity_local_m_s, turn_rate_rad_s, fps):
    """Tags of one clip from its name's words and its measured root motion (the gait tags
    in TAGS order, then its style tags, style_tags): velocity_local_m_s (F, 2) root-local
    (x forward, y left), turn_rate_rad_s (F,). A clip whose name says neither walk nor run
    is tagged by its speed."""
    name = "".join(c for c in clip_name.lower() if c.isalnum())
    tags = {tag for tag, words in NAME_WORDS.items() if any(w in name for w in words)}
    tags |= {SEPARATE_WORDS[w] for w in name_words(clip_name) if w in SEPARATE_WORDS}
    velocity = np.asarray(velocity_local_m_s, np.float64)
    speed = smoothed(np.linalg.norm(velocity, axis=1), SPEED_WINDOW_S * fps)
    moving = speed >= STAND_BELOW_M_S
    if moving.mean() < MOVING_SHARE_STAND:
        tags.add("stand")
    if moving.any():
        forward, left = velocity[moving, 0], velocity[moving, 1]
        if np.mean((forward < 0) & (np.abs(forward) > np.abs(left))) > DIRECTION_SHARE:
            tags.add("backward")
        if np.mean(np.abs(left) > np.abs(forward)) > DIRECTION_SHARE:
            tags.add("sidestep")
        if not tags & {"walk", "run"}:
            tags.add("run" if np.median(speed[moving]) > RUN_ABOVE_M_S else "walk")
    if np.max(np.abs(smoothed(turn_rate_rad_s, SPEED_WINDOW_S * fps)), initial=0.0) > TURN_ABOVE_RAD_S:
        tags.add("turn")
    return tuple(t for t in TAGS if t in tags) + style_tags(clip_name)


def parse_tags(text):
    """Tags from a comma- or space-separated string (lower case, no duplicates, in order)."""
    words = [w.strip().lower() for w in text.replace(",", " ").split()]
    return tuple(dict.fromkeys(w for w in words if w))


def rows_with_tag(clip_tags_text, clip_index, tag):
    """(N,) bool: the database rows whose clip has `tag` (clip_tags_text: one comma-joined
    string per clip, Database.clip_tags)."""
    has = np.array([tag in parse_tags(text) for text in clip_tags_text], dtype=bool)
    return has[np.asarray(clip_index)] if len(has) else np.zeros(len(clip_index), bool)


# --- a database's gaits and speeds (what the bake clamps drawn speeds to and marks ask for) ---

def database_speed_range(db):
    """(slowest, fastest) travel speed in m/s that core.database.Database `db` covers (its
    candidate frames' root speed, 5th and 99th percentiles): drawn speeds are clamped to it."""
    speed = np.linalg.norm(db.root_velocity[db.candidate], axis=1)
    return max(0.3, float(np.percentile(speed, 5))), max(0.6, float(np.percentile(speed, 99)))


def gait_tags(db):
    """The gait tags the database's clips have (clip_tags, or the user's)."""
    return {tag for text in db.clip_tags for tag in parse_tags(text)}


def gait_tag(gait):
    """The clip tag (TAGS or a user's) a mark's gait asks for, or None for 'AUTO'."""
    return None if gait == 'AUTO' else gait.lower()


MARK_LABELS = {'WALK': WALK, 'RUN': RUN}      # mark gaits read from the frames' gait labels, not the clips' tags


def travel_speeds(db, gait):
    """(n,) m/s: the root speeds of the candidate frames of core.database.Database `db` that
    travel in `gait` (a mark's): for 'WALK' and 'RUN' the frames of that gait label at a
    speed that asks for it (desired_gait: a run's start and stop frames are not its pace),
    for another the moving frames of the clips with its tag (gait_tag)."""
    speed = np.linalg.norm(db.root_velocity, axis=1)
    if gait in MARK_LABELS:
        frames = db.candidate & (db.gait == MARK_LABELS[gait]) & (desired_gait(speed) == MARK_LABELS[gait])
    else:
        frames = db.candidate & rows_with_tag(db.clip_tags, db.clip_index, gait_tag(gait)) & \
            (speed >= STAND_BELOW_M_S)
    return speed[frames]


def gait_speeds(db, gaits=()):
    """mark gait -> the database's typical travel speed (m/s) there: the median of its
    travel_speeds, for 'WALK', 'RUN' and every other gait in `gaits` but 'AUTO' that has
    such frames."""
    typical = {}
    for gait in ('WALK', 'RUN', *sorted(set(gaits) - {'AUTO', 'WALK', 'RUN'})):
        speeds = travel_speeds(db, gait)
        if len(speeds):
            typical[gait] = float(np.median(speeds))
    return typical
