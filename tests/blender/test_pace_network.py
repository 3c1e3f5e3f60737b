"""Pace network in Blender: training (deterministic), the train operator with and without
torch, the shipped network, and held-out facing against the tangent heuristic."""

import os
import sys

import bpy
import numpy as np
import pytest

from conftest import ACCAD_DIR, import_clips, requires_torch

ACCAD_FILES = sorted(ACCAD_DIR.glob("*.bvh"))
HELD_OUT = ("Male2_B9_WalkTurnLeft90", "Male2_B5_WalkBackwards", "Male2_C25_QuickSidestepRight")


@pytest.fixture(scope="module")
def accad_db(addon):
    """The database of every bundled ACCAD clip (and mirrors)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    import_clips(ACCAD_FILES)
    bpy.ops.object.select_all(action='DESELECT')
    bpy.ops.motion_matching.build_database()
    return addon.bridge.store.get(bpy.context.scene.motion_matching.database_key)


@pytest.fixture
def db_scene(addon, accad_db):
    """A fresh scene whose database is the ACCAD one; no trained network remembered."""
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.scene.motion_matching.database_key = accad_db.key
    addon.bridge.pace.clear()
    yield bpy.context.scene
    addon.bridge.pace.clear()
    path = addon.bridge.pace.network_path(addon.preferences.cache_directory(), accad_db.key)
    if os.path.exists(path):
        os.remove(path)


def short_settings(addon, **kw):
    return addon.core.pace_train.TrainSettings(**{"epochs": 3, "hidden_size": 16, **kw})


@requires_torch
def test_training_is_deterministic(addon, accad_db):
    train = addon.core.pace_train.train
    leave = [n for n in accad_db.clip_names if "Run" in n]         # a quick subset: the walks
    a = train(accad_db, leave_out=leave, settings=short_settings(addon)).weights
    b = train(accad_db, leave_out=leave, settings=short_settings(addon)).weights
    c = train(accad_db, leave_out=leave, settings=short_settings(addon, seed=1)).weights
    for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh", "head_weight", "head_bias"):
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["weight_hh"], c["weight_hh"])
    assert not any("Run" in n for n in a["trained_on"]) and len(a["trained_on"]) > 20


@requires_torch
def test_the_turn_rate_envelope_is_learned_from_the_clips(addon, accad_db):
    pace = addon.core.pace_data
    leave = [n for n in accad_db.clip_names if "Run" in n]
    sequences = pace.training_sequences(accad_db, leave)
    speeds, limits = pace.turn_envelope(sequences)
    trained = addon.core.pace_train.train(accad_db, leave_out=leave, settings=short_settings(addon)).network
    np.testing.assert_allclose(trained.turn_limits_rad_s, limits)
    np.testing.assert_allclose(trained.turn_speeds_m_s, speeds)
    # The shipped network carries the envelope of every bundled clip and mirror (to the
    # float32 precision of the imported keys, which Import Mocap writes itself).
    shipped = addon.core.pace_network.PaceNetwork.load(addon.bridge.pace.SHIPPED_PATH)
    full = pace.turn_envelope(pace.training_sequences(accad_db))
    np.testing.assert_allclose(shipped.turn_limits_rad_s, full[1], rtol=1e-6)
    # Without the runs the fastest band (4 m/s) has no frames and takes its neighbour's limit.
    assert limits[-1] == limits[-2] and not np.allclose(limits, full[1])
    walking = np.degrees(full[1][list(full[0]).index(1.4)])
    assert 40.0 < walking < 120.0       # measured 68 deg/s at 1.2-1.6 m/s


@requires_torch
def test_full_training_is_fast_and_learns(addon, accad_db):
    progress = []
    result = addon.core.pace_train.train(accad_db, settings=addon.core.pace_train.TrainSettings(epochs=10),
                                         progress=lambda f, loss: progress.append((f, loss)))
    assert [round(f, 3) for f, _ in progress] == [round((i + 1) / 10, 3) for i in range(10)]
    assert progress[-1][1] < 0.6 * progress[0][1]
    # 10 of the default epochs; the whole default training is 8 times this.
    assert result.seconds * addon.core.pace_train.TrainSettings.epochs / 10 < 120
    assert result.sample_count == accad_db.frame_count


def test_shipped_network_loads_in_a_fresh_scene(scene, addon, accad_db, tmp_path):
    pace_bridge = addon.bridge.pace
    pace_bridge.clear()
    network = pace_bridge.shipped_network()
    assert network.is_compatible()
    used, source, warning = pace_bridge.network_for(accad_db, cache_dir=str(tmp_path))
    assert source == "shipped" and used is network and warning is None
    assert "Shipped" in pace_bridge.status_text(accad_db, str(tmp_path))


def test_a_corrupt_trained_network_is_reported_before_the_shipped_one_stands_in(db_scene, addon, accad_db,
                                                                               capsys):
    """The file beside the database cache names itself in a warning of the bake; the bake
    still runs, with the shipped network."""
    path = addon.bridge.pace.network_path(addon.preferences.cache_directory(), accad_db.key)
    with open(path, "wb") as f:
        f.write(b"not a network")
    network, source, warning = addon.bridge.pace.network_for(accad_db, os.path.dirname(path))
    assert source == "shipped" and path in warning and "cannot be read" in warning
    assert path in addon.bridge.pace.status_text(accad_db, os.path.dirname(path))


@requires_torch
def test_train_operator_saves_beside_the_database_cache(db_scene, addon, accad_db):
    assert bpy.ops.motion_matching.train_pace_network(epochs=2) == {'FINISHED'}
    cache_dir = addon.preferences.cache_directory()
    path = addon.bridge.pace.network_path(cache_dir, accad_db.key)
    assert os.path.isfile(path) and os.path.dirname(path) == os.path.abspath(cache_dir)
    assert db_scene["motion_matching_pace_status"].startswith("Trained on this database")
    network, source, _ = addon.bridge.pace.network_for(accad_db, cache_dir)
    assert source == "trained"
    addon.bridge.pace.clear()                       # a new session reads the file
    network, source, warning = addon.bridge.pace.network_for(accad_db, cache_dir)
    assert source == "trained" and warning is None and len(network.trained_on) == len(accad_db.clip_names)


def test_train_operator_without_torch_says_how_to_install_it(db_scene, addon, accad_db, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(RuntimeError, match=r"-m pip install torch[\s\S]*shipped"):
        bpy.ops.motion_matching.train_pace_network()
    assert "shipped" in db_scene["motion_matching_pace_status"].lower()
    network, source, _ = addon.bridge.pace.network_for(accad_db)   # baking still has a network
    assert source == "shipped" and network.is_compatible()


def test_train_operator_without_a_database(scene):
    with pytest.raises(RuntimeError, match="Build Database"):
        bpy.ops.motion_matching.train_pace_network()


def held_out_errors(addon, db, network, name):
    """Mean future facing error (degrees, 1/3 to 1 s ahead) on a clip and its mirror."""
    pace = addon.core.pace_data
    errors = {m: [] for m in ("network", "tangent", "hold")}
    for clip in (db.clip_names.index(name), db.clip_names.index(name + " (mirror)")):
        e = pace.facing_errors(network, pace.clip_sequence(db, clip))
        for m in errors:
            errors[m] += [e[m][k] for k, h in enumerate(network.horizons_s) if h > 0.2]
    return {m: float(np.degrees(np.mean(np.concatenate(v)))) for m, v in errors.items()}


@requires_torch
def test_held_out_facing_beats_the_tangent(addon, accad_db):
    settings = addon.core.pace_train.TrainSettings(epochs=40)
    network = addon.core.pace_train.train(accad_db, leave_out=HELD_OUT, settings=settings).network
    assert not any(addon.core.pace_data.base_clip_name(n) in HELD_OUT for n in network.trained_on)
    turn, back, side = (held_out_errors(addon, accad_db, network, n) for n in HELD_OUT)
    # Measured (40 epochs): turn 4.8 vs 5.4; backwards 9.5 vs 175; sidestep 55 vs 92 degrees.
    assert turn["network"] <= turn["tangent"] + 0.5 and turn["network"] < 8.0
    assert back["network"] < 25.0 and back["tangent"] > 150.0
    assert side["network"] < side["tangent"] - 15.0


def test_pace_bake_follows_a_straight_path_with_the_shipped_network(addon, accad_db):
    core = addon.core
    x = np.linspace(0.0, 8.0, 81)
    path = core.path.path_from_points(np.c_[x, 0 * x, 0 * x], speed_mode='CONSTANT', constant_speed=1.4)
    index = addon.bridge.bake.search_index(accad_db)
    addon.bridge.pace.clear()
    facing = core.pace_facing.PaceFacing(addon.bridge.pace.network_for(accad_db)[0].copy())
    sim = core.matching.simulate(accad_db, index, path, np.zeros(2), 0.0, None, core.matching.MatchSettings(),
                                 facing)
    assert sim.arrived and not sim.capped
    moving = (sim.path_s > 1.0) & (sim.path_s < path.length - 1.0)
    assert np.max(np.abs(sim.root_position[moving, 1])) < 0.3
    heading_error = np.degrees(np.abs(core.features.wrap_angle(sim.root_heading[moving])))
    assert np.mean(heading_error) < 10.0
