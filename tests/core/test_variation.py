"""The per-performer variation (core.variation) on a small synthetic database, without
Blender: seed 0 changes nothing, a seed is reproducible and bounded, and it moves the
matcher to other frames (the crowd measurement is tests/blender/test_crowd_variation.py)."""

from dataclasses import replace

import numpy as np

from core import database, matching, search, variation
from test_matching import FPS, straight_path, walking_clip
from test_skeleton_fk_features import leg_rig


def synthetic_db():
    rig = leg_rig()
    clips = [walking_clip(rig, f"walk_{k}", 1.3, turn, seconds=6.0) for k, turn in enumerate((0.0, 0.0, 0.3, -0.3))]
    return database.build(clips, FPS, mirror=True)


def test_seed_zero_varies_nothing():
    assert variation.row_bias(0, np.zeros(5, int), np.array([0, 5]), 30.0) is None
    assert variation.speed_factor(0) == 1.0


def test_a_seed_gives_the_same_bounded_bias_and_factor_again():
    clip_index = np.repeat(np.arange(3), 40)
    starts = np.array([0, 40, 80, 120])
    a = variation.row_bias(7, clip_index, starts, 30.0)
    assert a.shape == (120,) and a.dtype == np.float32
    np.testing.assert_array_equal(a, variation.row_bias(7, clip_index, starts, 30.0))
    assert a.min() >= 0.0 and a.max() <= variation.CLIP_COST + variation.PHASE_COST
    assert not np.array_equal(a, variation.row_bias(8, clip_index, starts, 30.0))
    # smooth along a clip: neighbouring frames differ by at most the phase cosine's slope
    step = np.abs(np.diff(a.reshape(3, 40), axis=1)).max()
    assert step <= variation.PHASE_COST * np.pi / (variation.PHASE_PERIOD_S * 30.0) + 1e-6
    factors = [variation.speed_factor(s) for s in range(1, 200)]
    assert max(abs(f - 1.0) for f in factors) <= variation.SPEED_JITTER
    assert variation.speed_factor(5) == variation.speed_factor(5)


def test_the_matcher_with_a_seed_plays_other_frames():
    db = synthetic_db()
    index = search.SearchIndex(db.normalised_features, db.candidate)
    p = straight_path(10.0)
    plain = matching.simulate(db, index, p, np.zeros(2), 0.0)
    zero = matching.simulate(db, index, p, np.zeros(2), 0.0, settings=matching.MatchSettings(variation_seed=0))
    np.testing.assert_array_equal(plain.rows, zero.rows)                   # seed 0: as before, exactly
    np.testing.assert_array_equal(plain.root_position, zero.root_position)
    seeded = [matching.simulate(db, index, p, np.zeros(2), 0.0,
                                settings=replace(matching.MatchSettings(), variation_seed=s)) for s in (1, 2, 3)]
    again = matching.simulate(db, index, p, np.zeros(2), 0.0, settings=matching.MatchSettings(variation_seed=1))
    np.testing.assert_array_equal(seeded[0].rows, again.rows)              # reproducible
    for sim in seeded:
        n = min(len(sim.rows), len(plain.rows))
        assert np.mean(np.abs(sim.rows[:n] - plain.rows[:n]) <= 2) < 0.9, "a seed should change the frames"
