"""Per-performer variation: characters on similar paths do not move in lockstep.

The same query finds the same frames: ten characters on parallel straight paths would
play the same clip at the same phase, a marching crowd. A performer's seed (an int; 0: no
variation) gives it

- a search bias: a small non-negative cost per database row, added once per bake to the
  matcher's dense row costs (core.search.RowCost, so no per-frame work): a seeded cost per
  clip (this character prefers some takes over others) plus a seeded cosine over each clip's
  frames with about a gait cycle's period (it prefers some phases of a take). Both are
  small against the gait cost (core.defaults.GAIT_COST, 8) and a good match's own cost: a
  preference among near-equal matches, which still meets the suite's path, speed and pop
  limits (tests/blender/test_crowd_variation.py);
- a speed jitter: a seeded constant factor on the drawn (or constant) speed, within
  +-SPEED_JITTER (the drawn speeds are still clamped to what the database covers).

Seed 0 returns no bias and a factor of exactly 1, so a single bake is unchanged. The values
come from numpy's PCG64 stream of the seed (stable across numpy versions), so a re-bake with
the same seeds reproduces the crowd exactly.
"""

import numpy as np

# --- tunables ---------------------------------------------------------------------------
CLIP_COST = 1.0             # most a seeded per-clip preference adds (normalised feature units)
PHASE_COST = 1.0            # most the seeded per-phase preference adds (same units)
PHASE_PERIOD_S = 1.1        # period of the phase preference (seconds; about a gait cycle)
SPEED_JITTER = 0.05         # the speed factor lies within 1 +- this (relative)


def _rng(seed, stream):
    """The seed's generator for one use (`stream`: 0 the search bias, 1 the speed)."""
    return np.random.default_rng([int(seed) % 2 ** 63, stream])


def row_bias(seed, clip_index, clip_starts, fps):
    """The seed's search cost (N,) float32 >= 0 per database row, or None for seed 0.

    clip_index (N,) int: each row's clip; clip_starts (C + 1,): first row of each clip, then N;
    fps: the database's frame rate. Row i of clip c costs
    CLIP_COST * u_c + PHASE_COST * (1 + cos(2 pi t_i / PHASE_PERIOD_S + phi_c)) / 2, with
    u_c ~ U(0, 1), phi_c ~ U(0, 2 pi) drawn per clip and t_i the row's time in its clip (s).
    """
    if not seed:
        return None
    clip_index = np.asarray(clip_index)
    clips = len(clip_starts) - 1
    rng = _rng(seed, 0)
    clip_u = rng.uniform(0.0, 1.0, clips)
    clip_phase = rng.uniform(0.0, 2.0 * np.pi, clips)
    t_s = (np.arange(len(clip_index)) - np.asarray(clip_starts)[clip_index]) / fps
    phase = 0.5 * (1.0 + np.cos(2.0 * np.pi * t_s / PHASE_PERIOD_S + clip_phase[clip_index]))
    return (CLIP_COST * clip_u[clip_index] + PHASE_COST * phase).astype(np.float32)


def speed_factor(seed):
    """The seed's constant speed factor (float) in [1 - SPEED_JITTER, 1 + SPEED_JITTER];
    exactly 1.0 for seed 0."""
    if not seed:
        return 1.0
    return float(1.0 + SPEED_JITTER * _rng(seed, 1).uniform(-1.0, 1.0))
