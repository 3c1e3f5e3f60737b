"""Every bad input in one table: a clear message, its report level, the scene as it was.

A new bad input is one `Row`:

    Row(id, scene, setup, act, words, level='ERROR', unchanged=True)

- scene: 'empty' (an empty scene: import and build cases) or 'baking' (a fresh copy of
  a scene with the bundled ACCAD database built, a 'Character' rig as the target and a
  4 m straight 'Suite Path' in front of it: bake cases). Every row starts from its own
  fresh scene, so a row's set-up never leaks into the next.
- setup(t): makes the bad input (t is the `Toolkit` below: scene, settings, tmp_path,
  addon, files). Runs before the scene is snapshot.
- act(t): the user's action, usually an operator call. A command-line row returns
  (level, message) itself (see `run_cli`); operator rows return nothing and their
  report is read: an ERROR report raises RuntimeError, a WARNING is printed.
- words: the key words the message must hold, all of them, case-insensitive.
- level: 'ERROR' (refused) or 'WARNING' (done, but the user is told what is wrong).
- unchanged: the scene must be as before act (objects, actions and their keys, the
  target's action, collections, Grease Pencils, the database key). A WARNING row whose
  result is kept sets it False.
No row may print a traceback.
"""

import pathlib
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from typing import Callable

import bpy
import numpy as np
import pytest

from benchmarks import harness, path_suite
from conftest import ACCAD_DIR, CMU_CLIP, REPO_DIR, grease_pencils

WALK = ACCAD_DIR / "Male2_B9_WalkTurnLeft90.bvh"
FPS = 30


@dataclass(frozen=True)
class Row:
    id: str
    scene: str
    setup: Callable
    act: Callable
    words: tuple
    level: str = 'ERROR'
    unchanged: bool = True


@dataclass
class Toolkit:
    addon: object
    tmp_path: pathlib.Path

    @property
    def scene(self):
        return bpy.context.scene

    @property
    def settings(self):
        return bpy.context.scene.motion_matching

    @property
    def target(self):
        return bpy.data.objects["Character"]

    def bvh(self, name, text):
        """Write a BVH file `name` with `text` into the row's temp dir; returns its path."""
        path = self.tmp_path / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)
        return path

    def walk_with(self, edit):
        """The walking clip's text with `edit(lines, motion_index)` applied (returns lines)."""
        lines = WALK.read_text().splitlines()
        return "\n".join(edit(lines, lines.index("MOTION"))) + "\n"

    def path(self, points_character, name="Bad Path", times=None):
        """A GP path of points given in the character's frame (x forward, y left), as the scene's path."""
        position, heading = harness.character_start(self.addon, self.target)
        return harness.make_path(self.addon, path_suite.place(np.asarray(points_character, float), position,
                                                              heading), times, name)


def nothing(t):
    pass


def select(*obs):
    bpy.ops.object.select_all(action='DESELECT')
    for ob in obs:
        ob.select_set(True)


def import_files(*paths):
    """The import operator on several files of one directory, as the file browser calls it."""
    directory = pathlib.Path(paths[0]).parent
    for p in paths[1:]:
        if pathlib.Path(p).parent != directory:
            shutil.copy(p, directory / pathlib.Path(p).name)
    bpy.ops.motion_matching.import_mocap(directory=str(directory),
                                         files=[{"name": pathlib.Path(p).name} for p in paths])


def import_clips(*paths):
    for p in paths:
        bpy.ops.motion_matching.import_mocap(filepath=str(p))


def build(t):
    bpy.ops.motion_matching.build_database()


def bake(t):
    bpy.ops.motion_matching.bake()


def run_cli(args, timeout_s=300):
    """Run tools/batch_bake.py with `args`: (level, message) as a command-line row reports
    it: 'ERROR' with the 'batch_bake: error:' line when it exits non-zero, else 'INFO'."""
    done = subprocess.run([sys.executable, str(REPO_DIR / "tools" / "batch_bake.py"), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout_s)
    text = done.stdout + done.stderr
    assert "Traceback" not in text, text
    if done.returncode != 0:
        errors = [line for line in text.splitlines() if line.startswith("batch_bake: error:")]
        assert errors, text
        return 'ERROR', "\n".join(errors)
    return 'INFO', text


def truncated_walk(t):
    text = WALK.read_text()
    return t.bvh("Bad.bvh", text[: len(text) // 2])


def with_good(t, bad):
    """The bad file next to a good one, imported in one call (nothing of either may stay)."""
    good = t.tmp_path / "Good.bvh"
    shutil.copy(WALK, good)
    import_files(good, bad)


def short_clip(lines, motion):
    return lines[:motion + 1] + ["Frames: 20", lines[motion + 2]] + lines[motion + 3:motion + 23]


def add_cube(name="Cube"):
    bpy.ops.mesh.primitive_cube_add()
    ob = bpy.context.active_object
    ob.name = name
    return ob


def setup_missing_role(t):
    import_clips(WALK)
    ob = bpy.data.objects["Male2_B9_WalkTurnLeft90"]
    ob.data.bones["LeftToeBase"].name = "Piggy"
    select(ob)


def setup_nan_path(t):
    line = path_suite.straight(4.0)[0].copy()
    line[10, 0] = np.nan
    t.path(line, "Broken")


def setup_empty_gp(t):
    empty = t.addon.bridge.paths.new_path_object(t.scene, "Empty")
    t.scene.collection.objects.link(empty)
    t.settings.path = empty


def set_setting(**values):
    def setup(t):
        for name, value in values.items():
            setattr(t.settings, name, value)
    return setup


def cube_as(field):
    def setup(t):
        setattr(t.settings, field, add_cube())
    return setup


def setup_plain_armature(t):
    bpy.ops.object.armature_add()
    t.settings.target = bpy.context.active_object


def setup_curve_without_splines(t):
    curve = bpy.data.objects.new("Empty Curve", bpy.data.curves.new("Empty Curve", 'CURVE'))
    t.scene.collection.objects.link(curve)
    t.settings.path = curve


def setup_linked_target(t):
    """The Character written to a library .blend and linked back (no override) as the target."""
    library = t.tmp_path / "rig_library.blend"
    bpy.data.libraries.write(str(library), {t.target}, fake_user=True)
    with bpy.data.libraries.load(str(library), link=True) as (source, linked):
        linked.objects = ["Character"]
    ob = linked.objects[0]
    t.scene.collection.objects.link(ob)
    t.settings.target = ob


ROWS = [
    # --- Import -------------------------------------------------------------------------
    Row("import_truncated_bvh", 'empty', nothing, lambda t: with_good(t, truncated_walk(t)), ("is truncated",)),
    Row("import_text_file", 'empty', nothing,
        lambda t: with_good(t, t.bvh("Bad.bvh", "This is a text file about walking.\n")), ("is not a bvh file",)),
    Row("import_binary_file", 'empty', nothing,
        lambda t: with_good(t, t.bvh("Bad.bvh", b"\x89PNG\r\n\x1a\n\x00\x00binary")), ("is not a bvh file",)),
    # --- Build --------------------------------------------------------------------------
    Row("build_nothing", 'empty', nothing, build, ("no motion to build from",)),
    Row("build_mesh_selected", 'empty',
        lambda t: (import_clips(WALK), select(add_cube(), bpy.data.objects["Male2_B9_WalkTurnLeft90"])),
        build, ("'cube' is a mesh object, not an armature",)),
    Row("build_armature_without_action", 'empty',
        lambda t: (import_clips(WALK), setattr(bpy.data.objects["Male2_B9_WalkTurnLeft90"].animation_data,
                                               "action", None), select(bpy.data.objects["Male2_B9_WalkTurnLeft90"])),
        build, ("has no action",)),
    Row("build_clip_shorter_than_1s", 'empty',
        lambda t: (import_clips(t.bvh("Short.bvh", t.walk_with(short_clip)), WALK), select()),
        build, ("clip 'short' lasts 0.63 s", "at least 1 s")),
    Row("build_clips_of_different_skeletons", 'empty',
        lambda t: (import_clips(WALK, CMU_CLIP), select()), build, ("has another skeleton than", "missing bones")),
    Row("build_missing_role", 'empty', setup_missing_role, build, ("no bone for role 'left_toe'",)),
    # --- Bake ---------------------------------------------------------------------------
    Row("bake_no_target", 'baking', set_setting(target=None), bake, ("no target",)),
    Row("bake_no_path", 'baking', set_setting(path=None), bake, ("no path",)),
    Row("bake_mesh_as_path", 'baking', cube_as("path"), bake,
        ("'cube' is a mesh object", "grease pencil or curve")),
    Row("bake_mesh_as_target", 'baking', cube_as("target"), bake, ("target 'cube' is a mesh object, not an armature",)),
    Row("bake_path_under_half_a_metre", 'baking', lambda t: t.path([[0, 0], [0.3, 0]], "Short"), bake,
        ("at least 0.5 m",)),
    Row("bake_gp_path_without_strokes", 'baking', setup_empty_gp, bake, ("grease pencil object 'empty' has no strokes",)),
    Row("bake_path_with_nan_point", 'baking', setup_nan_path, bake, ("1 point(s) with nan or infinite coordinates",)),
    Row("bake_target_not_a_humanoid", 'baking', setup_plain_armature, bake, ("does not look like a humanoid armature",)),
    Row("bake_no_database", 'baking', set_setting(database_key=""), bake, ("motion database is empty",)),
    Row("bake_character_6m_from_path", 'baking', lambda t: t.path([[0, 6], [4, 6]], "Far"), bake,
        ("6.00 m from the path's start", "farther than 5 m", "move the character or the path")),
    Row("bake_path_1km_away", 'baking', lambda t: t.path([[1000, 0], [1010, 0]], "Far"), bake,
        ("1000.00 m from the path's start", "move the character or the path")),
    Row("bake_path_drawn_toward_the_character", 'baking', lambda t: t.path([[3, 0], [0.2, 0]], "Toward"), bake,
        ("only 0.00 m of the path lies ahead", "at least 0.5 m", "ends at or behind the character")),
    Row("bake_long_path_drawn_toward_the_character", 'baking', lambda t: t.path([[10, 0], [0, 0]], "Toward"), bake,
        ("from the path's start", "before the path's end", "move the character or the path")),
    Row("bake_path_ending_behind_the_character", 'baking', lambda t: t.path([[-5, 0], [-0.1, 0]], "Behind"), bake,
        ("only 0.00 m of the path lies ahead", "ends at or behind the character")),
    Row("bake_curve_without_splines", 'baking', setup_curve_without_splines, bake, ("curve 'empty curve' has no splines",)),
    Row("bake_linked_target", 'baking', setup_linked_target, bake,
        ("is linked from", "would be lost on save", "library override")),
    Row("bake_target_scale_zero", 'baking', lambda t: setattr(t.target, "scale", (0.0, 0.0, 0.0)), bake,
        ("has scale 0",)),
    Row("bake_target_mirrored", 'baking', lambda t: setattr(t.target, "scale", (-1.0, 1.0, 1.0)), bake,
        ("is mirrored", "negative")),
    Row("bake_target_non_uniform_scale", 'baking', lambda t: setattr(t.target, "scale", (1.0, 2.0, 1.0)), bake,
        ("non-uniform scale", "apply the scale")),
    Row("bake_frame_start_beyond_blender", 'baking', set_setting(frame_start=2_000_000), bake,
        ("frame start 2000000 is outside blender's frame range",)),
    Row("bake_keys_past_the_last_frame", 'baking', set_setting(frame_start=1_048_500), bake,
        ("past blender's last frame 1048574", "lower frame start or max length")),
    Row("bake_stopped_at_the_cap", 'baking', set_setting(max_duration=2.0), bake,
        ("did not reach the path's end", "max length 2 s cap", "m from it"), level='WARNING', unchanged=False),
]


def action_keys(action):
    """(name, frame range, key count) of an action (layered actions: 4.4 and later)."""
    count = 0
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                count += sum(len(fc.keyframe_points) for fc in bag.fcurves)
    return action.name, tuple(round(f, 3) for f in action.frame_range), count


def snapshot():
    """What a refused input must leave as it was."""
    return {
        "objects": sorted(ob.name for ob in bpy.data.objects),
        "assigned": sorted((ob.name, ob.animation_data.action.name if ob.animation_data and ob.animation_data.action
                            else None) for ob in bpy.data.objects),
        "actions": sorted(action_keys(a) + (a.use_fake_user,) for a in bpy.data.actions),
        "armatures": sorted(a.name for a in bpy.data.armatures),
        "collections": sorted(c.name for c in bpy.data.collections),
        "grease_pencils": sorted(g.name for g in grease_pencils()),
        "database_key": bpy.context.scene.motion_matching.database_key,
    }


@pytest.fixture(scope="module")
def baking_blend(addon, tmp_path_factory):
    """A saved scene with the ACCAD database built, the Character and a 4 m straight path;
    the database stays in memory (bridge.store), so each row opens a fresh copy fast."""
    harness.sample_scene(addon, FPS)
    target = harness.make_character()
    harness.suite_path(addon, "straight_walk", target)
    path = tmp_path_factory.mktemp("bad_inputs") / "baking.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def fresh_scene(kind, request):
    if kind == 'empty':
        bpy.ops.wm.read_homefile(use_empty=True)
    elif kind == 'baking':
        bpy.ops.wm.open_mainfile(filepath=str(request.getfixturevalue("baking_blend")))
    else:
        raise ValueError(kind)


def reported(act, t, capfd):
    """(level, message) of the user's action: its ERROR (raised), else its WARNING lines."""
    outcome = None
    try:
        outcome = act(t)
    except RuntimeError as e:
        outcome = ('ERROR', str(e))
    out, err = capfd.readouterr()
    assert "Traceback" not in out + err, out + err
    if outcome is not None:
        return outcome
    warnings = [line for line in out.splitlines() if line.startswith("Warning:")]
    return ('WARNING', "\n".join(warnings)) if warnings else ('INFO', out)


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_bad_input(addon, row, tmp_path, capfd, request):
    fresh_scene(row.scene, request)
    t = Toolkit(addon, tmp_path)
    row.setup(t)
    before = snapshot()
    capfd.readouterr()
    level, message = reported(row.act, t, capfd)
    assert level == row.level, (level, message)
    missing = [w for w in row.words if w.lower() not in message.lower()]
    assert not missing, (missing, message)
    if row.unchanged:
        assert snapshot() == before


def test_row_ids_are_unique_names():
    ids = [r.id for r in ROWS]
    assert len(ids) == len(set(ids))
    assert all(re.fullmatch(r"[a-z0-9_]+", i) for i in ids)
