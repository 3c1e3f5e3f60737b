"""The body on the ground (core.ground's height field): where the hips go, which floor
each foot stands on or swings over, and how a planted foot tilts to the surface.

After Unreal's Foot Placement: the pelvis follows the ground under the character,
low-passed so that a kerb or a step is no jolt, and goes down so that the lower foot
reaches its contact; planted feet stand on the surface at their contact point, pitched
and rolled to its normal within a natural range; swing feet pass from one plant's floor
to the next and never below the ground under them. World metres, z up; F frames.
"""

import numpy as np
from scipy.ndimage import maximum_filter1d

from . import ik, quat
from .sampling import gaussian_smooth

HIPS_GROUND_SMOOTHING_S = 0.2   # Gaussian sigma of the hips' ground height (a 0.15 m kerb: no jolt)
PELVIS_LOWER_SHARE = 1.0        # the hips go down this share of how far the lower foot's floor lies below
                                # the ground under them (a slope: the back foot's plant is lower)
SWING_CLEARANCE_S = 0.1         # a swinging foot stays above the highest ground under it within +-this
FOOT_TILT_MAX_DEG = 20.0        # a planted foot pitches and rolls to the surface at most this much
FOOT_TILT_SMOOTHING_FRAMES = 2.0  # Gaussian sigma of the tilt's ease in and out of a plant
GROUND_HIPS_DROP_MAX_M = 0.15   # on a ground, the foot lock lowers the hips up to this (not the flat 0.06)


def under_foot(ground, tip_xy, sole_xy=()):
    """(F,) the ground a foot stands on: under its toe tip (ground points tip_xy (F, 2)),
    raised by how far the ground under the other points of its sole (each (F, 2): the
    ball, the heel) rises above the surface's plane at the tip (which the planted foot
    tilts to), so that a foot at a kerb's or a step's edge stands on the edge, not through
    it, and one on a slope or a hill on the slope."""
    tip = ground.heights_at(tip_xy)
    normal = ground.normals_at(tip_xy)
    gradient = -normal[:, :2] / np.maximum(normal[:, 2:3], 1e-6)
    above = [ground.heights_at(xy) - tip - np.sum(gradient * (xy - tip_xy), axis=1) for xy in sole_xy]
    return tip + np.maximum(np.max(above, axis=0), 0.0) if above else tip


def plant_floors(ground, tip_xy, contact, sole_xy=()):
    """(F,) the floor of one foot: during each plant the ground at its contact point (the
    highest under its toe tip, ground points tip_xy (F, 2), and sole_xy at the plant's
    first frame; under_foot); between plants a smoothstep from the last plant's floor to
    the next's. No plant: the ground under the foot."""
    under = under_foot(ground, tip_xy, sole_xy)
    runs = ik.contact_runs(contact)
    if not len(runs):
        return under
    floor = np.empty(len(under))
    levels = under[runs[:, 0]]
    for k, (start, stop) in enumerate(runs):
        floor[start:stop] = levels[k]
    floor[:runs[0, 0]] = levels[0]
    floor[runs[-1, 1]:] = levels[-1]
    for k in range(len(runs) - 1):
        a, b = runs[k, 1], runs[k + 1, 0]
        u = (np.arange(a, b) - a + 1) / (b - a + 1)
        floor[a:b] = levels[k] + (levels[k + 1] - levels[k]) * u * u * (3.0 - 2.0 * u)
    return floor


def foot_floor(ground, tip_xy, contact, fps, sole_xy=()):
    """(F,) the floor a foot's toe tip keeps its clip's height above: plant_floors, raised
    where it swings over ground higher than that (the highest ground under the tip within
    +-SWING_CLEARANCE_S, eased), so that no toe goes below the surface; planted, the floor
    of its plant. sole_xy: the sole's other ground points (under_foot)."""
    floor = plant_floors(ground, tip_xy, contact, sole_xy)
    under = under_foot(ground, tip_xy, sole_xy)
    radius = max(int(round(SWING_CLEARANCE_S * fps)), 1)
    high = maximum_filter1d(under, 2 * radius + 1, mode="nearest")
    # The Gaussian of the max-filtered ground stays above the ground (its support lies
    # inside the max filter's window), and the swing rises to it smoothly.
    clear = gaussian_smooth(maximum_filter1d(high, 2 * radius + 1, mode="nearest"), radius / 3.0)
    return np.where(contact, floor, np.maximum(floor, clear))


def hips_ground_offset(ground, hips_xy, floors, floor_z, fps):
    """(F,) how far (m) the body moves up from the flat floor floor_z: the ground under the
    hips (ground points hips_xy (F, 2)), lowered by PELVIS_LOWER_SHARE of how far the lower
    of the feet's floors (F, 2) (foot_floor) lies below it, low-passed with
    HIPS_GROUND_SMOOTHING_S."""
    under = ground.heights_at(hips_xy)
    lower = np.maximum(under - np.min(floors, axis=1), 0.0)
    return gaussian_smooth(under - PELVIS_LOWER_SHARE * lower, HIPS_GROUND_SMOOTHING_S * fps) - floor_z


def foot_tilt(ground, tip_xy, contact, max_deg=FOOT_TILT_MAX_DEG):
    """(F, 4) rotations of a planted foot about its toe tip that turn world up onto the
    ground's normal at the tip (ground points tip_xy (F, 2)), clamped to max_deg, eased
    in and out of each plant (contact (F,) bool) and the identity in the air."""
    normal = ground.normals_at(tip_xy)
    up = np.broadcast_to([0.0, 0.0, 1.0], normal.shape)
    axis = np.cross(up, normal)
    sin = np.linalg.norm(axis, axis=1)
    angle = np.minimum(np.arctan2(sin, normal[:, 2]), np.radians(max_deg))
    # Eased in and out of the plant, holding its plant's normal through the ease out (the
    # tip leaves the ground tilted as it stood).
    axis = gaussian_smooth(np.where(contact[:, None], axis, 0.0), FOOT_TILT_SMOOTHING_FRAMES)
    angle = gaussian_smooth(np.where(contact, angle, 0.0), FOOT_TILT_SMOOTHING_FRAMES)
    norm = np.linalg.norm(axis, axis=1, keepdims=True)
    tilted = norm[:, 0] > 1e-9
    axis = np.where(tilted[:, None], axis / np.maximum(norm, 1e-12), (1.0, 0.0, 0.0))
    return quat.from_axis_angle(axis, np.where(tilted, angle, 0.0))
