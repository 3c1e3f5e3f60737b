"""Every default a user can change, in one block, with units.

The scene properties (properties.py), the add-on preferences, the batch bake, the
benchmarks and the tests take their defaults from here, so a bake from a test or a
script runs with the values an animator gets from a new scene.
"""

import math

# --- database -------------------------------------------------------------------------
DATABASE_FPS = 30                       # every clip is resampled to this (frames per second)
USE_MIRROR = True                       # add a left/right mirrored copy of every clip
FEATURE_WEIGHTS = {                     # per feature group, relative (core.features.GROUPS)
    "foot_position": 0.75,
    "foot_velocity": 1.0,
    "hip_velocity": 1.0,
    "trajectory_position": 1.0,
    "trajectory_direction": 1.5,
}

# --- path -----------------------------------------------------------------------------
SPEED_MODE = 'DRAWN'                    # 'DRAWN' (from the stroke's timing) or 'CONSTANT'
SPEED_M_S = 1.4                         # constant speed, and untimed strokes' speed
DRAWN_SPEED_SCALE = 1.0                 # drawing speed -> character speed

# --- bake -----------------------------------------------------------------------------
FRAME_START = 1
FACING = 'PACE'                         # 'PACE' (pace network) or 'TANGENT' (path tangent)
REJOIN = 'BLEND'                        # 'BLEND' or 'DIRECT': how the future re-joins the path
BLEND_RANGE_S = 1.0                     # time over which the future re-joins the path
SEARCH_INTERVAL_S = 0.1                 # time between searches
TRANSITION_MARGIN = 0.15                # jump only if best < (1 - margin) * cost of continuing
HALFLIFE_S = 0.1                        # inertialization of transitions
MAX_CORRECTION_SPEED_M_S = 0.5          # lateral pull of the root toward the path
MAX_CORRECTION_TURN_DEG_S = 60.0        # turn of the root toward the desired facing
MAX_CORRECTION_TURN_RAD_S = math.radians(MAX_CORRECTION_TURN_DEG_S)
GAIT_COST = 8.0                         # search cost of a frame of another gait than the path's speed asks
REPETITION_COST = 0.4                   # search cost of a frame played in the last REPETITION_WINDOW_S
REPETITION_WINDOW_S = 10.0              # how long a played frame stays costly (seconds)
USE_FOOT_LOCKING = True                 # pin planted feet with two-bone IK
FOOT_RELEASE_HALFLIFE_S = 0.08          # a released foot lock returns to the animation
MAX_DURATION_S = 0.0                    # cap on the baked length (seconds); 0: automatic, from the path
                                        # (core.matching.automatic_max_duration_s)
MAX_START_DISTANCE_M = 5.0              # a character farther than this from the path is refused
