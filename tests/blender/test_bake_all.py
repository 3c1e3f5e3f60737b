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
        a, b = harness.action_keys(first[name]), harness.action_keys(second[name])
        assert a.keys() == b.keys()
        assert all(np.array_equal(a[k], b[k]) for k in a), name


def test_the_performer_request_falls_back_to_the_scene(addon, crowd):
    _, rigs, paths, _, _ = crowd
    scene, request = bpy.context.scene, addon.bridge.request
    ob = paths["Path C"]
    performer = ob.motion_matching_performer
    base = request.for_performer(scene, ob, seed=0)     # the seed's speed factor aside (test_crowd_variation)
    assert (base.target, base.path_object) == (rigs["Path C"], ob)
    seeded = request.for_performer(scene, ob)
    factor = addon.core.variation.speed_factor(performer.seed)
    assert (seeded.seed, seeded.match.variation_seed) == (performer.seed, performer.seed) == (33, 33)
    assert seeded.speed_m_s == pytest.approx(base.speed_m_s * factor) and abs(factor - 1.0) <= 0.05
    settings = scene.motion_matching
    assert (base.speed_mode, base.speed_m_s, base.facing) == (settings.speed_mode, settings.speed,
                                                              settings.direction_mode)
    performer.speed_mode, performer.speed, performer.facing = 'CONSTANT', 1.25, 'PACE'
    try:
        own = request.for_performer(scene, ob, seed=0)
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


@pytest.mark.parametrize("escape", [False, True])
def test_the_modal_bake_all_steps_to_the_end_or_escapes(addon, crowd, escape):
    """The operator's modal loop (timer events, one step each): one progress bar from 0 to
    100 over every character, reported like execute(); Esc once the first character is
    keyed and the second under way puts every rig back (nothing changed)."""
    from types import SimpleNamespace
    _, rigs, _, _, _ = crowd
    op_class = importlib.import_module(addon.__name__ + ".operators.bake_all").MOTION_MATCHING_OT_bake_all

    Operator = harness.modal_stand_in(op_class)

    progress = []
    context = SimpleNamespace(scene=bpy.context.scene, window_manager=SimpleNamespace(progress_update=progress.append))
    before = {name: (rig.animation_data.action, rig.animation_data.action_slot) for name, rig in rigs.items()}
    actions = len(bpy.data.actions)
    op = Operator()
    op._job = addon.bridge.performers.BakeAllJob(bpy.context.scene)
    op._steps = op._job.run()
    state = {'RUNNING_MODAL'}
    try:
        while state == {'RUNNING_MODAL'}:
            state = op.modal(context, SimpleNamespace(type='ESC' if escape and progress and progress[-1] > 50 else
                                                      'TIMER'))
        assert op.ended and progress == sorted(progress) and len(progress) > 30
        if escape:
            assert state == {'CANCELLED'} and op.reports == [('WARNING', "Bake All cancelled; nothing was changed")]
            assert len(bpy.data.actions) == actions
            assert {name: (rig.animation_data.action, rig.animation_data.action_slot)
                    for name, rig in rigs.items()} == before
        else:
            assert state == {'FINISHED'} and progress[-1] == 100
            assert op.reports[-1][0] == 'INFO' and op.reports[-1][1].startswith("Baked 3 character(s)")
            assert [r.action for r in bpy.context.scene.motion_matching.results] == \
                [rigs[name].animation_data.action.name for name in CAST]
    finally:
        for name, rig in rigs.items():
            rig.animation_data.action, rig.animation_data.action_slot = before[name]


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


class DrawnLayout:
    """Records a panel's labels and fails on a property or operator Blender does not have."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):         # row, column, split, ...: a sub-layout
        return lambda *args, **kwargs: DrawnLayout(self.log)

    def label(self, text="", **kwargs):
        self.log.append(("label", text))

    def prop(self, data, prop, **kwargs):
        assert prop in data.bl_rna.properties, prop
        self.log.append(("prop", prop))

    def operator(self, idname, **kwargs):
        assert hasattr(bpy.types, "MOTION_MATCHING_OT_" + idname.split(".")[1]), idname
        self.log.append(("operator", idname))


def draw(panel_name):
    log = []
    panel = type("Drawn", (), {"layout": DrawnLayout(log)})()
    getattr(bpy.types, panel_name).draw(panel, bpy.context)
    return log


def test_the_performer_and_characters_panels_draw(crowd):
    _, _, paths, _, _ = crowd
    view_layer = bpy.context.view_layer
    active = view_layer.objects.active
    try:
        view_layer.objects.active = paths["Path B"]
        log = draw("MOTION_MATCHING_PT_path_performer")
        assert {("prop", p) for p in ("target", "seed", "speed_mode", "speed", "drawn_speed_scale", "facing")} <= \
            set(log) and ("operator", "motion_matching.bake_all") in log
        view_layer.objects.active = None
        assert ("label", "Select a path object to give it a performer") in draw("MOTION_MATCHING_PT_path_performer")
    finally:
        view_layer.objects.active = active
    labels = [text for kind, text in draw("MOTION_MATCHING_PT_results_characters") if kind == "label"]
    assert [text for text in labels if text.startswith("Path ") and ": " in text] == \
        [f"{name}: Rig {name[-1]}, error {r.path_error_mean:.2f} m" for name, r in
         zip(CAST, bpy.context.scene.motion_matching.results)]
    assert "Path Error" in labels and "Seed" in labels


def test_two_library_overrides_of_one_rig_each_get_their_own_action(addon, crowd, tmp_path):
    """One character asset linked from a library, overridden twice (Object > Library
    Override > Make): two performers, two actions."""
    db, rigs, _, _, _ = crowd
    scene = bpy.context.scene
    library = tmp_path / "character_asset.blend"
    bpy.data.libraries.write(str(library), {rigs["Path C"]}, fake_user=True)
    with bpy.data.libraries.load(str(library), link=True) as (_, linked):
        linked.objects = ["Rig C"]
    asset = linked.objects[0]
    overrides, paths = [], []
    for i in range(2):
        rig = asset.override_create(remap_local_usages=False)
        rig.name = f"Extra {i}"
        scene.collection.objects.link(rig)
        rig.location = (0.0, -SPACING_M * (i + 1), 0.0)
        overrides.append(rig)
    bpy.context.view_layer.update()
    hidden = [ob for ob in scene.objects if ob.type in ('GREASEPENCIL', 'CURVE')]
    saved = {ob.name: ob.motion_matching_performer.target for ob in hidden}
    for ob in hidden:                         # only the two extras bake here
        ob.motion_matching_performer.target = None
    try:
        for i, rig in enumerate(overrides):
            assert rig.override_library is not None and rig.data == asset.data
            position, heading = harness.character_start(addon, rig)
            points, times = path_suite.SUITE["straight_walk"]()
            ob = harness.make_path(addon, path_suite.place(points, position, heading), times, f"Extra Path {i}")
            ob.motion_matching_performer.target = rig
            paths.append(ob)
        assert bpy.ops.motion_matching.bake_all() == {'FINISHED'}
        actions = [rig.animation_data.action for rig in overrides]
        assert actions[0] != actions[1] and all(a.library is None for a in actions)
        assert [r.path for r in scene.motion_matching.results] == ["Extra Path 0", "Extra Path 1"]
        for rig, action, ob, row in zip(overrides, actions, paths, scene.motion_matching.results):
            heads, _ = harness.read_back(rig, action, db.bone_names, [])
            path = path_as_baked(addon, ob, db)
            error = addon.core.metrics.distance_to_polyline(heads[:, db.roles["hips"], :2], path.points)[FPS:]
            assert error.mean() <= goals.PATH_ERROR_MEAN_M and row.path_error_mean == pytest.approx(error.mean(),
                                                                                                     abs=1e-4)
    finally:
        for ob in paths + overrides:
            bpy.data.objects.remove(ob)
        for name, rig in saved.items():
            bpy.data.objects[name].motion_matching_performer.target = rig


def test_performers_and_results_are_saved_with_the_blend(crowd, tmp_path):
    """(Last in the file: it opens the saved copy in place of the module's scene.)"""
    saved = tmp_path / "crowd.blend"

    def rows():
        return [(r.path, r.target, r.seed, r.action, r.frames, r.path_error_mean, r.arrived)
                for r in bpy.context.scene.motion_matching.results]
    before = rows()
    assert before
    bpy.ops.wm.save_as_mainfile(filepath=str(saved), copy=True)
    bpy.ops.wm.open_mainfile(filepath=str(saved))
    for name, (_, seed, _) in CAST.items():
        performer = bpy.data.objects[name].motion_matching_performer
        assert (performer.target.name, performer.seed) == ("Rig " + name[-1], seed)
    assert rows() == before
