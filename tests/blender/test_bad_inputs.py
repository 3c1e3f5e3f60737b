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
- level: 'ERROR' (refused), 'WARNING' (done, but the user is told what is wrong) or
  'INFO' (an input that used to break, now read as it is meant: the report says how).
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

from devkit import harness, path_suite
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


# --- bad data: import, build, cache (rows in their sections below) ---------------------------

def motion_row(row, edit):
    """A walk_with edit: motion row `row` (0-based) replaced by edit(values) (a list of str)."""
    def lines_edit(lines, motion):
        lines = list(lines)
        lines[motion + 3 + row] = " ".join(edit(lines[motion + 3 + row].split()))
        return lines
    return lines_edit


def header_line(prefix, replacement):
    """A walk_with edit: the first line starting with `prefix` (stripped) replaced."""
    def lines_edit(lines, motion):
        k = next(i for i, line in enumerate(lines) if line.strip().startswith(prefix))
        return lines[:k] + [replacement(lines[k])] + lines[k + 1:]
    return lines_edit


def import_bad_walk(edit):
    """Act: the walk edited by `edit`, as Bad.bvh next to a good file, in one import call."""
    return lambda t: with_good(t, t.bvh("Bad.bvh", t.walk_with(edit)))


def long_walk(lines, motion):
    """The walk's rows repeated to 5,000 one-second frames (83 minutes)."""
    rows = lines[motion + 3:]
    return lines[:motion + 1] + ["Frames: 5000", "Frame Time: 1"] + (rows * 33)[:5000]


def import_with_failing_importer(t):
    """Blender's importer makes a half armature of Bad.bvh and fails (a file the add-on's
    reader passes but Blender cannot import): what the call made must all go."""
    mocap = t.addon.bridge.mocap
    real = mocap._import_one

    def failing(context, path, factor, **kwargs):
        made = real(context, path, factor, **kwargs)
        if path.endswith("Bad.bvh"):
            raise mocap.bvh.BVHError(f"Blender's BVH importer failed on '{path}' (simulated after it made "
                                     f"{len(made)} object(s))")
        return made
    mocap._import_one = failing
    try:
        shutil.copy(WALK, t.tmp_path / "Bad.bvh")
        with_good(t, t.tmp_path / "Bad.bvh")
    finally:
        mocap._import_one = real


def walk_curve(data_path_end, index):
    ob = bpy.data.objects["Male2_B9_WalkTurnLeft90"]
    bag = ob.animation_data.action.layers[0].strips[0].channelbag(ob.animation_data.action_slot)
    return next(fc for fc in bag.fcurves if fc.data_path.endswith(data_path_end) and fc.array_index == index)


def setup_key(data_path_end, index, key, change):
    """The walk imported, key `key` of one of its F-curves changed by change(value)."""
    def setup(t):
        import_clips(WALK)
        point = walk_curve(data_path_end, index).keyframe_points[key]
        point.co = (point.co[0], change(point.co[1]))
        select()
    return setup


def damaged_cache(damage):
    """The baking scene's cache file replaced by a damaged copy of its database, and the
    database dropped from memory, so that Build Database reads the file."""
    def setup(t):
        import dataclasses
        store, database_cache = t.addon.bridge.store, t.addon.core.database_cache
        cache_dir = t.addon.preferences.cache_directory()
        db = store.get(t.settings.database_key, cache_dir)
        path = database_cache.cache_path(cache_dir, db.key)
        if damage == "nan_rotations":
            rotations = db.rotations.copy()
            rotations[100, 3] = np.nan
            database_cache.save(dataclasses.replace(db, rotations=rotations), path)
        elif damage == "role_out_of_range":
            database_cache.save(dataclasses.replace(db, roles={**db.roles, "left_toe": len(db.bone_names) + 5}), path)
        else:
            database_cache.save(db, path)
            with np.load(path) as data:
                arrays = dict(data)
            arrays["format_version"] = np.array(database_cache.FORMAT_VERSION - 1)
            np.savez(path, **arrays)
        store.clear()
        select()                      # Build Database then reads the database collection
    return setup


def build_and_bake(t):
    build(t)
    bake(t)


def batch(*args, bvh=(ACCAD_DIR / "Male2_B3_Walk.bvh",), path=None, path_text=None, output="out.blend",
          preview=None):
    """Act: tools/batch_bake.py on `bvh` along `path` (default: the demo path; path_text: a
    path.json or path.csv written with that text) into `output` (in the row's temp dir),
    with `args`; it must write no output file."""
    def act(t):
        path_file = REPO_DIR / "data" / "paths" / "demo_path.json" if path is None else t.tmp_path / path
        if path_text is not None:
            (path_file.write_bytes if isinstance(path_text, bytes) else path_file.write_text)(path_text)
        out = t.tmp_path / output
        cli = [*args]
        if bvh:
            cli += ["--bvh", *[t.tmp_path / b if isinstance(b, str) else b for b in bvh]]
        cli += ["--path", path_file, "--output", out]
        if preview:
            cli += ["--preview", t.tmp_path / preview]
        outcome = run_cli(cli, timeout_s=180)
        assert not out.is_file() and not [f for f in out.parent.glob(".*") if f.name.startswith("." + out.name)]
        return outcome
    return act


def a_file(name):
    """Setup: a plain file `name` in the row's temp dir (where a directory is expected)."""
    return lambda t: (t.tmp_path / name).write_text("a file, not a directory")


def add_cube(name="Cube"):
    bpy.ops.mesh.primitive_cube_add()
    ob = bpy.context.active_object
    ob.name = name
    return ob


def static_root_walk(t, name="Static_Walk.bvh"):
    """The walk under a root joint that never moves, with position channels on every joint
    (Bandai Namco's layout: the moving body is the root's child), in the row's temp dir."""
    import bvh_dialects
    return bvh_dialects.write(bvh_dialects.static_root(bvh_dialects.read(WALK)), t.tmp_path / name)


def walk_without_legs(t):
    import bvh_dialects
    return bvh_dialects.write(bvh_dialects.without(bvh_dialects.read(WALK), {"LeftUpLeg", "RightUpLeg"}),
                              t.tmp_path / "No_Legs.bvh")


def walk_without_hand(t):
    """The walk with its left hand deleted (the same capture's skeleton, a bone less)."""
    import bvh_dialects
    return bvh_dialects.write(bvh_dialects.without(bvh_dialects.read(WALK), {"LeftHand"}), t.tmp_path / "No_Hand.bvh")


def in_place(lines, motion):
    """A walk_with edit: the root's X and Z position channels held at the first frame's
    (a walk exported "In Place")."""
    rows = [line.split() for line in lines[motion + 3:]]
    first = rows[0]
    return lines[:motion + 3] + [" ".join([first[0], row[1], first[2]] + row[3:]) for row in rows]


def import_and_build_static_root(t):
    import_clips(static_root_walk(t))
    select()
    build(t)


def setup_static_root_hips_by_hand(t):
    import_clips(static_root_walk(t))
    t.settings.bone_hips = "joint_Root"          # the Hips role set by hand onto the floor joint
    select()


def setup_missing_role(t):
    import_clips(WALK)
    ob = bpy.data.objects["Male2_B9_WalkTurnLeft90"]
    ob.data.bones["LeftToeBase"].name = "Piggy"
    select(ob)


def setup_fbx_import_mirrored(t):
    """The target as other tools' FBX files import it (Rx 90 deg, scale 0.01), with a
    mirrored scale: S(-0.01, 0.01, 0.01)."""
    from mathutils import Matrix
    mirror = Matrix.Diagonal((-1.0, 1.0, 1.0, 1.0))
    harness.as_other_tools_import(t.target, matrix=Matrix.Rotation(np.radians(90.0), 4, 'X') @ Matrix.Scale(0.01, 4)
                                  @ mirror)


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


def setup_ground_curve(t):
    bpy.ops.curve.primitive_bezier_curve_add()
    bpy.context.active_object.name = "Hill Curve"
    t.settings.ground_object = bpy.context.active_object


def setup_ground_empty_collection(t):
    collection = bpy.data.collections.new("Empty Ground")
    t.scene.collection.children.link(collection)
    t.settings.ground_collection = collection


def setup_ground_far_away(t):
    """A ground plane 100 m off: no faces under the path."""
    t.settings.ground_object = add_cube("Far Ground")
    t.settings.ground_object.location = (100.0, 100.0, 0.0)


def setup_ground_is_the_body(t):
    """The character's own body: a mesh deformed by its armature."""
    body = add_cube("Body")
    body.modifiers.new("Armature", 'ARMATURE').object = t.target
    t.settings.ground_object = body


def linked_back(t, ob, file_name):
    """`ob` written to a library .blend in the test's folder and linked back into the scene
    (no override); the linked object."""
    library = t.tmp_path / file_name
    name = ob.name
    bpy.data.libraries.write(str(library), {ob}, fake_user=True)
    with bpy.data.libraries.load(str(library), link=True) as (source, linked):
        linked.objects = [name]
    linked_ob = linked.objects[0]
    t.scene.collection.objects.link(linked_ob)
    return linked_ob


def setup_linked_ground(t):
    """A ground plane written to a library .blend and linked back (read-only: only read)."""
    bpy.ops.mesh.primitive_plane_add(size=40.0)
    plane = bpy.context.active_object
    plane.name = "Library Ground"
    ob = linked_back(t, plane, "ground_library.blend")
    bpy.data.objects.remove(plane)
    t.settings.ground_object = ob


def setup_wall_across_the_path(t):
    """A 5 m walk (in the character's frame) over a 40 m plane with a wall 0.45 m high and
    0.5 m deep across it at 3 m: too high to walk."""
    position, heading = harness.character_start(t.addon, t.target)
    bpy.ops.mesh.primitive_plane_add(size=40.0, location=(*position, 0.0))
    plane = bpy.context.active_object
    corners = [(x, y) for x in (3.0, 3.5) for y in (-2.0, 2.0)]
    world = path_suite.place(np.array(corners), position, heading)
    verts = [(*xy, z) for z in (0.0, 0.45) for xy in world]
    mesh = bpy.data.meshes.new("Wall")
    mesh.from_pydata([tuple(map(float, v)) for v in verts], [],
                     [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)])
    wall = bpy.data.objects.new("Wall", mesh)
    street = bpy.data.collections.new("Street")
    t.scene.collection.children.link(street)
    street.objects.link(wall)
    for coll in list(plane.users_collection):
        coll.objects.unlink(plane)
    street.objects.link(plane)
    t.settings.ground_collection = street
    t.path([[0, 0], [5, 0]], "Wall Walk")


def setup_plain_armature(t):
    bpy.ops.object.armature_add()
    t.settings.target = bpy.context.active_object


def marks(*specs):
    """Marks on the scene's path: specs (distance m, {property: value})."""
    def setup(t):
        ob = t.settings.path
        for distance, values in specs:
            mark = ob.motion_matching_marks.add()
            mark.distance = distance
            for name, value in values.items():
                setattr(mark, name, value)
    return setup


def setup_deleted_marked_path(t):
    marks((1.0, dict(frame=40)))(t)
    bpy.data.objects.remove(t.settings.path)


def setup_curve_without_splines(t):
    curve = bpy.data.objects.new("Empty Curve", bpy.data.curves.new("Empty Curve", 'CURVE'))
    t.scene.collection.objects.link(curve)
    t.settings.path = curve


def setup_cmu_target(**attributes):
    """Another skeleton's rig (the CMU clip, baked through its bone map) as the target."""
    def setup(t):
        rig = harness.import_clips_outside([CMU_CLIP])[0]
        for name, value in attributes.items():
            setattr(rig, name, value)
        t.settings.target = rig
    return setup


def setup_linked_target(t):
    """The Character written to a library .blend and linked back (no override) as the target."""
    t.settings.target = linked_back(t, t.target, "rig_library.blend")


def bake_all(t):
    bpy.ops.motion_matching.bake_all()


def performers(*casting):
    """Bake All's cast: (path name, rig name or None) pairs; the scene's 'Suite Path' is
    kept, any other path is drawn 1 m to the character's left of it."""
    def setup(t):
        for i, (path, rig) in enumerate(casting):
            ob = bpy.data.objects.get(path) or t.path([[0, 1 + i], [4, 1 + i]], path)
            ob.motion_matching_performer.target = bpy.data.objects[rig] if rig else None
    return setup


def linked_duplicate(t, name="Extra"):
    """A copy of the Character sharing its armature (Alt+D), in the scene."""
    rig = t.target.copy()
    rig.name = name
    t.scene.collection.objects.link(rig)
    return rig


def setup_performer_rig_removed(t):
    linked_duplicate(t)
    performers(("Suite Path", "Extra"))(t)
    bpy.data.objects.remove(bpy.data.objects["Extra"])


def setup_far_performer(t):
    """Two performers, the second's path 6 m to its rig's left: refused before the first is keyed."""
    linked_duplicate(t)
    performers(("Suite Path", "Character"))(t)
    t.path([[0, 6], [4, 6]], "Far Path").motion_matching_performer.target = bpy.data.objects["Extra"]


def setup_performer_rig_deleted_from_the_scene(t):
    linked_duplicate(t)
    performers(("Suite Path", "Extra"))(t)
    select(bpy.data.objects["Extra"])
    bpy.ops.object.delete()            # the performer's pointer keeps the object, in no scene


ROWS = [
    # --- Import -------------------------------------------------------------------------
    Row("import_truncated_bvh", 'empty', nothing, lambda t: with_good(t, truncated_walk(t)), ("is truncated",)),
    Row("import_text_file", 'empty', nothing,
        lambda t: with_good(t, t.bvh("Bad.bvh", "This is a text file about walking.\n")), ("is not a bvh file",)),
    Row("import_binary_file", 'empty', nothing,
        lambda t: with_good(t, t.bvh("Bad.bvh", b"\x89PNG\r\n\x1a\n\x00\x00binary")), ("is not a bvh file",)),
    Row("import_frames_zero", 'empty', nothing,
        import_bad_walk(lambda lines, m: lines[:m + 1] + ["Frames: 0", lines[m + 2]]),
        ("bad.bvh", "holds no motion (frames: 0)")),
    Row("import_offset_nan", 'empty', nothing, import_bad_walk(header_line("OFFSET", lambda _: "OFFSET nan 0 0")),
        ("bad.bvh", "offset holds nan")),
    Row("import_unknown_channel", 'empty', nothing,
        import_bad_walk(header_line("CHANNELS 3", lambda line: line.replace("Xrotation", "Wrotation"))),
        ("bad.bvh", "unknown channel 'wrotation'")),
    Row("import_wrong_value_count_in_a_row", 'empty', nothing, import_bad_walk(motion_row(10, lambda v: v[:-1])),
        ("bad.bvh", "68 values in a motion row of 69 channels")),
    Row("import_frame_time_500_s", 'empty', nothing,
        import_bad_walk(header_line("Frame Time", lambda _: "Frame Time: 500")),
        ("bad.bvh", "frame time of 500 s", "outside 0.001 s to 1 s")),
    Row("import_nan_in_motion", 'empty', nothing, import_bad_walk(motion_row(40, lambda v: ["nan"] + v[1:])),
        ("bad.bvh", "frame 41", "nan or infinite")),
    Row("import_root_jump", 'empty', nothing, import_bad_walk(motion_row(98, lambda v: ["1000000"] + v[1:])),
        ("bad.bvh", "root jumps", "between frames 98 and 99", "over 15 m/s")),
    Row("import_clip_too_long_for_memory", 'empty', nothing, import_bad_walk(long_walk),
        ("bad.bvh", "over the 2 gb limit", "split it")),
    Row("import_blender_importer_fails", 'empty', nothing, import_with_failing_importer,
        ("blender's bvh importer failed on", "bad.bvh")),
    Row("import_bvh_without_legs", 'empty', nothing, lambda t: with_good(t, walk_without_legs(t)),
        ("no_legs.bvh' has no legs", "upper legs and feet", "whole body")),
    Row("import_root_never_moves_while_its_child_does", 'empty', nothing, import_and_build_static_root,
        ("built", "root motion from the hips bone 'hips'", "not the armature's root 'joint_root'"),
        level='INFO', unchanged=False),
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
        lambda t: (import_clips(t.bvh("Short.bvh", t.walk_with(short_clip))), select()),
        build, ("clip 'short' lasts 0.63 s", "at least 1 s")),
    Row("build_library_with_a_clip_shorter_than_1s", 'empty',
        lambda t: (import_clips(t.bvh("Short.bvh", t.walk_with(short_clip)), WALK), select()),
        build, ("built without 1 clip(s) shorter than 1 s", "'short' (0.63 s)", "lengthen or remove"),
        level='WARNING', unchanged=False),
    Row("build_clip_of_the_same_skeleton_with_bones_deleted", 'empty',
        lambda t: (import_clips(WALK, walk_without_hand(t)), select()), build,
        ("has another skeleton than", "missing bones lefthand", "same capture's with bones changed")),
    Row("build_two_libraries_of_other_skeletons", 'empty', lambda t: (import_clips(WALK, CMU_CLIP), select()),
        build, ("built", "1 clip(s) of another skeleton ('male2_b9_walkturnleft90'",
                "retargeted onto the skeleton of '16_11'"),
        level='INFO', unchanged=False),
    Row("build_missing_role", 'empty', setup_missing_role, build, ("no bone for role 'left_toe'",)),
    Row("build_root_never_moves_and_is_set_as_the_hips", 'empty', setup_static_root_hips_by_hand, build,
        ("named as walks or runs hold almost no root motion", "'joint_root'", "bone 'hips' moves",
         "set bone roles > hips to 'hips'")),
    Row("build_walks_exported_in_place", 'empty',
        lambda t: (import_clips(t.bvh("Walk_InPlace.bvh", t.walk_with(in_place))), select()), build,
        ("'walk_inplace' (0.", "hold almost no root motion", "exported 'in place'", "with root motion")),
    Row("build_nan_key", 'empty', setup_key("].location", 0, 29, lambda v: float("nan")), build,
        ("clip 'male2_b9_walkturnleft90'", "nan or infinite root location at frame 30")),
    Row("build_root_jump_key", 'empty', setup_key("].location", 0, 49, lambda v: v + 1000.0), build,
        ("clip 'male2_b9_walkturnleft90'", "root jumps", "between frames 49 and 50")),
    Row("build_source_rate_5000_fps", 'empty',
        lambda t: (import_clips(WALK), bpy.data.objects["Male2_B9_WalkTurnLeft90"].__setitem__(
            "motion_matching_fps", 5000.0), select()), build,
        ("clip 'male2_b9_walkturnleft90'", "outside 0.001 s to 1 s")),
    # --- Cache (a damaged file is deleted and rebuilt; the bake after it works) -------------
    Row("cache_nan_rotations", 'baking', damaged_cache("nan_rotations"), build_and_bake,
        ("cache file", "rotations holds nan", "rebuilt"), level='WARNING', unchanged=False),
    Row("cache_role_out_of_range", 'baking', damaged_cache("role_out_of_range"), build_and_bake,
        ("cache file", "bone roles", "rebuilt"), level='WARNING', unchanged=False),
    Row("cache_old_version", 'baking', damaged_cache("old_version"), build_and_bake,
        ("cache file", "format version", "rebuilt"), level='WARNING', unchanged=False),
    # --- Batch bake (tools/batch_bake.py: 'batch_bake: error: ...', non-zero exit, no output) --
    Row("batch_missing_bvh", 'empty', nothing, batch(bvh=("nowhere.bvh",)), ("bvh input", "nowhere.bvh' does not exist")),
    Row("batch_missing_path", 'empty', nothing, batch(path="absent.json"), ("path file", "absent.json' does not exist")),
    Row("batch_unreadable_path", 'empty', nothing, batch(path="path.json", path_text=b"\x89PNG\r\n\x1a\n\x00\x00"),
        ("cannot read the path file",)),
    Row("batch_nan_in_json_path", 'empty', nothing,
        batch(path="path.json", path_text='{"points": [[0, 0], [1, NaN], [2, 0]]}'),
        ("point 2, y is not finite (nan)", "no nan")),
    Row("batch_nan_in_csv_path", 'empty', nothing, batch(path="path.csv", path_text="x,y,t\n0,0,0\n1,0,nan\n2,0,2\n"),
        ("line 3, t is not finite (nan)",)),
    Row("batch_path_under_half_a_metre", 'empty', nothing, batch(path="path.json", path_text="[[0, 0], [0.2, 0]]"),
        ("cannot be followed", "at least 0.5 m")),
    Row("batch_decreasing_times", 'empty', nothing,
        batch(path="path.json", path_text='{"points": [[0,0],[1,0],[2,0]], "times": [0, 2, 1]}'),
        ("earlier than the one before",)),
    Row("batch_truncated_bvh", 'empty', lambda t: truncated_walk(t), batch(bvh=("Bad.bvh",)),
        ("import mocap failed", "bad.bvh", "is truncated", "nothing was imported")),
    Row("batch_output_below_a_file", 'empty', a_file("blocker"), batch(output="blocker/out.blend"),
        ("--output cannot be written", "blocker' is a file")),
    Row("batch_output_is_a_directory", 'empty', lambda t: (t.tmp_path / "dir.blend").mkdir(),
        batch(output="dir.blend"), ("--output cannot be written", "is a directory")),
    Row("batch_cache_dir_is_a_file", 'empty', a_file("blocker"), lambda t: batch("--cache-dir", t.tmp_path / "blocker")(t),
        ("--cache-dir cannot be written", "is a file, not a directory")),
    Row("batch_preview_below_a_file", 'empty', a_file("blocker"), batch(preview="blocker/preview"),
        ("--preview cannot be written", "blocker' is a file")),
    Row("batch_missing_arguments", 'empty', nothing, lambda t: run_cli(["--path", t.tmp_path / "p.json"], 60),
        ("the following arguments are required", "--bvh", "--output")),
    Row("batch_output_not_a_blend", 'empty', nothing, batch(output="out.txt"), ("--output must be a .blend file",)),
    Row("batch_speed_out_of_range", 'empty', nothing, batch("--speed", "50"), ("--speed must be between 0.1 and 8",)),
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
    Row("bake_ground_not_a_mesh", 'baking', setup_ground_curve, bake,
        ("ground 'hill curve' is a curve object, not a mesh",)),
    Row("bake_ground_empty_collection", 'baking', setup_ground_empty_collection, bake,
        ("ground collection 'empty ground' holds no mesh objects",)),
    Row("bake_ground_without_faces_under_the_path", 'baking', setup_ground_far_away, bake,
        ("ground 'far ground' has no faces under 100% of the path", "walks flat"), level='WARNING',
        unchanged=False),
    Row("bake_ground_is_the_characters_own_mesh", 'baking', setup_ground_is_the_body, bake,
        ("ground 'body' is the character's own mesh", "deformed by 'character'")),
    Row("bake_ground_linked_from_a_library", 'baking', setup_linked_ground, bake, ("to bake", "path error"),
        level='INFO', unchanged=False),
    Row("bake_ground_step_too_high_on_the_path", 'baking', setup_wall_across_the_path, bake,
        ("the path crosses a step of 0.45 m at 3.0 m along it (x ", "too high to walk", "baked as far as it goes",
         "to 2.5 m along the path", "did not reach the path's end"), level='WARNING', unchanged=False),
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
    Row("bake_curve_without_splines", 'baking', setup_curve_without_splines, bake,
        ("curve 'empty curve' has no splines",)),
    Row("bake_linked_target", 'baking', setup_linked_target, bake,
        ("is linked from", "would be lost on save", "library override")),
    Row("bake_target_scale_zero", 'baking', lambda t: setattr(t.target, "scale", (0.0, 0.0, 0.0)), bake,
        ("has scale 0",)),
    Row("bake_target_mirrored", 'baking', lambda t: setattr(t.target, "scale", (-1.0, 1.0, 1.0)), bake,
        ("is mirrored", "negative", "positive scale")),
    Row("bake_target_non_uniform_scale", 'baking', lambda t: setattr(t.target, "scale", (1.0, 2.0, 1.0)), bake,
        ("non-uniform scale", "same scale on all three axes")),
    Row("bake_retargeted_rig_scale_zero", 'baking', setup_cmu_target(scale=(0.0, 0.0, 0.0)), bake, ("has scale 0",)),
    Row("bake_retargeted_rig_mirrored", 'baking', setup_cmu_target(scale=(1.0, -1.0, 1.0)), bake,
        ("is mirrored", "negative")),
    Row("bake_fbx_imported_rig_mirrored", 'baking', setup_fbx_import_mirrored, bake, ("is mirrored", "negative")),
    Row("bake_target_nan_location", 'baking', lambda t: setattr(t.target, "location", (float("nan"), 0.0, 0.0)), bake,
        ("nan or infinite values", "reset its location")),
    Row("bake_frame_start_beyond_blender", 'baking', set_setting(frame_start=2_000_000), bake,
        ("frame start 2000000 is outside blender's frame range",)),
    Row("bake_keys_past_the_last_frame", 'baking', set_setting(frame_start=1_048_500), bake,
        ("past blender's last frame 1048574", "lower frame start or max length")),
    Row("bake_stopped_at_the_cap", 'baking', set_setting(max_duration=2.0), bake,
        ("did not reach the path's end", "max length 2 s cap", "m from it"), level='WARNING', unchanged=False),
    # --- Bake All: one path per character (issue 27) ---------------------------------------
    Row("bake_all_without_any_performer", 'baking', nothing, bake_all, ("no path in the scene has a performer",)),
    Row("bake_all_two_performers_on_one_rig", 'baking',
        performers(("Suite Path", "Character"), ("Second Path", "Character")), bake_all,
        ("paths 'second path' and 'suite path' both have rig 'character'", "one rig walks one path")),
    Row("bake_all_performer_rig_removed", 'baking', setup_performer_rig_removed, bake_all,
        ("performer of path 'suite path' lost its rig 'extra'", "deleted")),
    Row("bake_all_performer_rig_deleted_from_the_scene", 'baking', setup_performer_rig_deleted_from_the_scene,
        bake_all, ("performer of path 'suite path' holds rig 'extra'", "deleted from the scene")),
    Row("bake_all_one_performer_6m_from_its_path", 'baking',
        setup_far_performer, bake_all,
        ("path 'far path' (extra)", "6.00 m from the path's start")),
    Row("bake_all_skips_a_path_without_performer", 'baking',
        performers(("Suite Path", "Character"), ("Second Path", None)), bake_all,
        ("skipped 1 path(s) without a performer target: 'second path'", "baked 1 character(s)"),
        level='INFO', unchanged=False),
    # --- Directing marks (issue 18) -----------------------------------------------------
    Row("mark_timing_out_of_order", 'baking', marks((1.0, dict(frame=60)), (3.0, dict(frame=40))), bake,
        ("mark 2 (frame 40)", "after mark 1 (frame 60)", "frame order")),
    Row("mark_frame_before_frame_start", 'baking',
        lambda t: (set_setting(frame_start=20)(t), marks((2.0, dict(frame=10)))(t)), bake,
        ("mark 1", "frame 10, before frame start (20)")),
    Row("mark_hold_shorter_than_a_frame", 'baking', marks((2.0, dict(hold=0.01))), bake,
        ("mark 1 holds 0.010 s", "shorter than one frame")),
    Row("mark_gait_no_clip_has", 'baking', marks((2.0, dict(gait="moonwalk"))), bake,
        ("mark 1", "gait 'moonwalk'", "no clip has")),
    Row("mark_faces_the_character_itself", 'baking', lambda t: marks(
        (2.0, dict(facing_mode='TARGET', facing_target=t.target)))(t), bake,
        ("mark 1 faces the character itself ('character')",)),
    Row("mark_on_a_deleted_path", 'baking', setup_deleted_marked_path,
        lambda t: bpy.ops.motion_matching.add_mark(), ("no path", "marks live on the path object")),
    Row("mark_past_the_path_end", 'baking', marks((90.0, {})), bake, ("mark 1 is at 90.00 m", "m long")),
    Row("mark_timing_too_fast_for_the_clips", 'baking', marks((3.5, dict(frame=6))), bake,
        ("mark 1 needs", "m/s; the clips cover")),
    Row("batch_ground_without_its_blend", 'empty', nothing,
        batch("--ground", "Hill", path="path.json", path_text='{"points": [[0, 0], [4, 0]]}'),
        ("ground 'hill'", "--ground-blend")),
    Row("batch_ground_file_missing", 'empty', nothing, batch(path="path.json", path_text=(
        '{"points": [[0, 0], [4, 0]], "ground": {"name": "Hill", "blend": "missing.blend"}}')),
        ("ground file", "missing.blend", "does not exist")),
    Row("batch_mark_with_an_unknown_field", 'empty', nothing, batch(path="path.json", path_text=(
        '{"points": [[0, 0], [4, 0]], "marks": [{"distance": 1.0, "speed": 2.0}]}')),
        ("mark 1", "unknown field(s) speed")),
    Row("batch_marks_out_of_order", 'empty', nothing, batch(path="path.json", path_text=(
        '{"points": [[0, 0], [8, 0]], "marks": [{"distance": 2.0, "frame": 90}, {"distance": 6.0, "frame": 40}]}')),
        ("mark 2 (frame 40)", "frame order")),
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


def test_the_table_covers_every_area_and_its_ids_are_unique_names():
    ids = [r.id for r in ROWS]
    assert len(ids) >= 40                       # issue 16: at least 40 bad inputs
    assert {i.split("_")[0] for i in ids} >= {"import", "build", "cache", "bake", "batch", "mark"}
    assert len(ids) == len(set(ids))
    assert all(re.fullmatch(r"[a-z0-9_]+", i) for i in ids)
