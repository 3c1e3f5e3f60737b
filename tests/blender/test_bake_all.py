"""One path per character (issue 27 item 1): each path object carries its performer (rig,
seed, speed and facing over the scene's); Bake All bakes every performer in one call, each
onto its own rig (linked duplicates too), and lists the results per character. Read back
from Blender in world space (frame_set) and held to the suite's limits."""

import importlib

import bpy
import numpy as np
import pytest

from devkit import goals, harness, path_suite

FPS = goals.FPS
# path name -> (suite path, performer seed, the rig: 'own' a rig of its own, 'duplicate' a
# linked duplicate of the first rig, sharing its armature)
CAST = {"Path A": ("straight_walk", 11, 'own'), "Path B": ("s_curve", 22, 'duplicate'),
        "Path C": ("circle_r4", 33, 'own')}
SPACING_M = 3.0            # the rigs stand this far apart, side by side


@pytest.fixture(scope="module")
def crowd(addon):
    """The ACCAD database, three rigs (A, a linked duplicate of A, C) and three suite paths,
    each path's performer holding one rig; then Bake All, twice (the second run to compare)."""
    db = harness.sample_scene(addon, FPS)
    scene = bpy.context.scene
    first = harness.make_character("Rig A")
    rigs = {"Path A": first}
    for i, (name, (suite, seed, kind)) in enumerate(CAST.items()):
        if kind == 'duplicate':
            rig = first.copy()                  # Alt+D: a new object sharing the armature data
            rig.name = "Rig B"
            scene.collection.objects.link(rig)
        elif name not in rigs:
            rig = harness.make_character("Rig " + name[-1])
        else:
            rig = rigs[name]
        rig.location = (0.0, SPACING_M * i, 0.0)
        rigs[name] = rig
    bpy.context.view_layer.update()
    paths = {}
    for name, (suite, seed, _) in CAST.items():
        position, heading = harness.character_start(addon, rigs[name])
        points, times = path_suite.SUITE[suite]()
        ob = harness.make_path(addon, path_suite.place(points, position, heading), times, name)
        ob.motion_matching_performer.target = rigs[name]
        ob.motion_matching_performer.seed = seed
        paths[name] = ob
    scene.motion_matching.path = scene.motion_matching.target = None      # Bake All needs neither
    standing = {name: (rig.animation_data.action, rig.animation_data.action_slot) for name, rig in rigs.items()}
    assert bpy.ops.motion_matching.bake_all() == {'FINISHED'}
    first_run = {name: rigs[name].animation_data.action for name in CAST}
    for name, rig in rigs.items():       # a bake starts from the rig's pose at Frame Start: the same again
        rig.animation_data.action, rig.animation_data.action_slot = standing[name]
    assert bpy.ops.motion_matching.bake_all() == {'FINISHED'}
    second_run = {name: rigs[name].animation_data.action for name in CAST}
    return db, rigs, paths, first_run, second_run


def path_as_baked(addon, ob, db):
    """The core Path the performer on `ob` followed (the one its figures are measured on)."""
    request = addon.bridge.request.for_performer(bpy.context.scene, ob)
    return addon.bridge.bake.path_as_baked(ob, request, db)


def keys(action):
    """{(data path, index): (K, 2) keys} of an action."""
    out = {}
    for bag in action.layers[0].strips[0].channelbags:
        for fc in bag.fcurves:
            co = np.empty(2 * len(fc.keyframe_points), np.float32)
            fc.keyframe_points.foreach_get("co", co)
            out[fc.data_path, fc.array_index] = co.reshape(-1, 2)
    return out


def test_each_performer_walks_its_own_path_onto_its_own_rig(addon, crowd):
    db, rigs, paths, _, baked = crowd
    assert rigs["Path B"].data == rigs["Path A"].data                 # the linked duplicate shares the rig
    assert len({a.name for a in baked.values()}) == 3
    skip = int(round(1.0 * FPS))
    results = {row.path: row for row in bpy.context.scene.motion_matching.results}
    assert sorted(results) == sorted(CAST)
    for name, (suite, seed, _) in CAST.items():
        rig, action = rigs[name], baked[name]
        assert action.name.startswith(f"{rig.name}_{name}_MotionMatching")
        toes = [db.bone_names[db.roles[side]] for side in ("left_toe", "right_toe")]
        heads, _ = harness.read_back(rig, action, db.bone_names, toes)
        hips = heads[:, db.roles["hips"], :2]
        path = path_as_baked(addon, paths[name], db)
        error = addon.core.metrics.distance_to_polyline(hips, path.points)[skip:]
        end = float(np.linalg.norm(hips[-1] - path.points[-1]))
        print(f"{name} ({suite}, {rig.name}): path error mean {error.mean():.3f} max {error.max():.3f} m, "
              f"end {end:.2f} m, {len(hips)} frames")
        assert error.mean() <= goals.PATH_ERROR_MEAN_M, (name, error.mean())
        assert error.max() <= goals.path_error_max_m(suite), (name, error.max())
        assert end <= goals.END_DISTANCE_M, (name, end)
        row = results[name]          # the list's figures are the read-back's
        assert (row.target, row.action, row.seed, row.frames) == (rig.name, action.name, seed, len(hips))
        assert row.path_error_mean == pytest.approx(error.mean(), abs=1e-4)
        assert row.path_error_max == pytest.approx(error.max(), abs=1e-4)
        assert row.end_distance == pytest.approx(end, abs=1e-4)
        assert row.arrived


def test_a_second_bake_all_from_the_same_start_gives_the_same_keys(crowd):
    _, _, _, first, second = crowd
    for name in CAST:
        assert first[name] != second[name]
        a, b = keys(first[name]), keys(second[name])
        assert a.keys() == b.keys()
        assert all(np.array_equal(a[k], b[k]) for k in a), name


def test_the_performer_request_falls_back_to_the_scene(addon, crowd):
    _, rigs, paths, _, _ = crowd
    scene, request = bpy.context.scene, addon.bridge.request
    ob = paths["Path C"]
    performer = ob.motion_matching_performer
    base = request.for_performer(scene, ob)
    assert (base.target, base.path_object) == (rigs["Path C"], ob)
    settings = scene.motion_matching
    assert (base.speed_mode, base.speed_m_s, base.facing) == (settings.speed_mode, settings.speed,
                                                              settings.direction_mode)
    performer.speed_mode, performer.speed, performer.facing = 'CONSTANT', 1.25, 'PACE'
    try:
        own = request.for_performer(scene, ob)
        assert (own.speed_mode, own.speed_m_s, own.facing, own.pace_untimed) == ('CONSTANT', 1.25, 'PACE', False)
        assert own == base.but(speed_mode='CONSTANT', speed_m_s=1.25, drawn_speed_scale=performer.drawn_speed_scale,
                               facing='PACE', pace_untimed=False)
    finally:
        performer.speed_mode, performer.facing = 'SCENE', 'SCENE'


def test_esc_puts_every_rig_back(addon, crowd):
    """A Bake All closed half-way (Esc) leaves every rig with the action it had."""
    _, rigs, _, _, _ = crowd
    before = {name: (rig.animation_data.action, len(bpy.data.actions)) for name, rig in rigs.items()}
    job = addon.bridge.performers.BakeAllJob(bpy.context.scene)
    steps = job.run()
    for fraction in steps:
        if fraction > 0.5:                     # the first performer baked, the second under way
            break
    assert len(bpy.data.actions) > before["Path A"][1]
    steps.close()
    assert {name: (rig.animation_data.action, len(bpy.data.actions)) for name, rig in rigs.items()} == before
    assert job.results == []


def test_the_panels_list_performers_and_characters(addon, crowd):
    crowd_panels = importlib.import_module(addon.__name__ + ".panels.crowd")
    scene = bpy.context.scene
    assert crowd_panels.performer_rows(scene) == [("Path A", "Rig A"), ("Path B", "Rig B"), ("Path C", "Rig C")]
    rows = dict(crowd_panels.character_rows(scene, 1))
    assert rows["Path"] == "Path B" and rows["Target"] == "Rig B" and rows["Seed"] == "22"
    assert rows["Arrived"] == "yes" and rows["Path Error"].startswith("mean ")
    assert crowd_panels.character_rows(scene, 5) == []
    assert crowd_panels.character_label(scene.motion_matching.results[0]).startswith("Path A: Rig A, error ")
    for name in ("MOTION_MATCHING_PT_path_performer", "MOTION_MATCHING_PT_results_characters"):
        assert getattr(bpy.types, name).bl_parent_id in ("MOTION_MATCHING_PT_path", "MOTION_MATCHING_PT_results")


def test_performers_and_results_are_saved_with_the_blend(crowd, tmp_path):
    """(Last in the file: it opens the saved copy in place of the module's scene.)"""
    _, rigs, _, _, _ = crowd
    saved = tmp_path / "crowd.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(saved), copy=True)
    bpy.ops.wm.open_mainfile(filepath=str(saved))
    for name, (_, seed, _) in CAST.items():
        performer = bpy.data.objects[name].motion_matching_performer
        assert (performer.target.name, performer.seed) == ("Rig " + name[-1], seed)
    assert [(r.path, r.target, r.seed) for r in bpy.context.scene.motion_matching.results] == \
        [(name, "Rig " + name[-1], seed) for name, (_, seed, _) in CAST.items()]
