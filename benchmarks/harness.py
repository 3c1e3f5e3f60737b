"""Headless set-up shared by benchmarks: load the add-on as Blender loads an extension,
import the bundled clips, build the database, make a target rig and suite paths."""

import os
import pathlib
import sys
import tempfile

REPO_DIR = pathlib.Path(__file__).resolve().parents[1]
ACCAD_DIR = REPO_DIR / "data" / "mocap" / "accad_male2"
ADDON_ID = "path_motion_matching"

os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="pmm_bench_user_"))

import bpy  # noqa: E402  (after BLENDER_USER_RESOURCES is set)
import numpy as np  # noqa: E402

sys.path.insert(0, str(REPO_DIR / "benchmarks"))
import path_suite  # noqa: E402


def load_addon(repo_module="bench_repo"):
    """Enable the add-on from a local extension repository; returns its module."""
    import addon_utils
    repo_dir = tempfile.mkdtemp(prefix="pmm_bench_repo_")
    os.symlink(REPO_DIR, os.path.join(repo_dir, ADDON_ID))
    bpy.context.preferences.extensions.repos.new(name="bench", module=repo_module, custom_directory=repo_dir,
                                                 source='USER')
    errors = []
    module = addon_utils.enable(f"bl_ext.{repo_module}.{ADDON_ID}", default_set=True, handle_error=errors.append)
    if module is None or errors:
        raise RuntimeError(f"could not enable the add-on: {errors}")
    return module


def import_database_scene(files=None):
    """Empty scene, every bundled ACCAD clip imported, database built; returns the clip objects."""
    bpy.ops.wm.read_homefile(use_empty=True)
    files = files or sorted(ACCAD_DIR.glob("*.bvh"))
    before = set(bpy.data.objects)
    for path in files:
        bpy.ops.motion_matching.import_mocap(filepath=str(path))
    bpy.ops.object.select_all(action='DESELECT')
    bpy.ops.motion_matching.build_database()
    return [ob for ob in bpy.data.objects if ob not in before]


def make_character(name="Character", clip="Male2_A1_Stand.bvh"):
    """A target rig outside the database collection: the standing clip imported again."""
    before = set(bpy.data.objects)
    bpy.ops.motion_matching.import_mocap(filepath=str(ACCAD_DIR / clip))
    ob = next(o for o in bpy.data.objects if o not in before)
    for coll in list(ob.users_collection):
        coll.objects.unlink(ob)
    bpy.context.scene.collection.objects.link(ob)
    ob.name = name
    bpy.context.scene.motion_matching.target = ob
    return ob


def make_path(addon, points_world, times, name="Suite Path"):
    """A GP path object with one timed stroke; set as the scene's path."""
    from importlib import import_module
    add_path = import_module(addon.__name__ + ".operators.add_path")
    paths = import_module(addon.__name__ + ".bridge.paths")
    scene = bpy.context.scene
    old = bpy.data.objects.get(name)
    if old is not None:
        bpy.data.objects.remove(old)
    ob = add_path.new_path_object(scene, name)
    scene.collection.objects.link(ob)
    paths.write_stroke(ob, points_world, times)
    scene.motion_matching.path = ob
    return ob


def character_start(addon, target):
    bake = __import__(addon.__name__ + ".bridge.bake", fromlist=["bake"])
    store = __import__(addon.__name__ + ".bridge.store", fromlist=["store"])
    scene = bpy.context.scene
    db = store.get(scene.motion_matching.database_key)
    position, heading, _ = bake.start_state(target, scene, db, scene.motion_matching.frame_start)
    return position, heading


def suite_path(addon, name, target):
    position, heading = character_start(addon, target)
    points, times = path_suite.SUITE[name]()
    return make_path(addon, path_suite.place(points, position, heading), times)


def import_clips_outside(paths):
    """Import BVH files and move them out of the database collection; returns the objects."""
    before = set(bpy.data.objects)
    for path in paths:
        bpy.ops.motion_matching.import_mocap(filepath=str(path))
    new = [ob for ob in bpy.data.objects if ob not in before]
    for ob in new:
        for coll in list(ob.users_collection):
            coll.objects.unlink(ob)
        bpy.context.scene.collection.objects.link(ob)
    return new


def bake_figures(addon, db, target, points, times, facing_mode, skip_s=1.0):
    """Quality figures (core.metrics.bake_metrics) of a bake along a path given in the
    character's frame (points (N, 2) m, drawing times (N,) s or None), simulated and posed
    as the bake operator does (BakeJob.evaluate) but without writing an action: for
    comparing facing models over many paths quickly. facing_mode: 'TANGENT' or 'PACE'."""
    from importlib import import_module
    bake = import_module(addon.__name__ + ".bridge.bake")
    pace = import_module(addon.__name__ + ".bridge.pace")
    position, heading = character_start(addon, target)
    make_path(addon, path_suite.place(points, position, heading), times)
    job = bake.BakeJob(bpy.context, db, pace.facing_model(db) if facing_mode == 'PACE' else None)
    job.prepare()
    job.run_steps()
    return job.evaluate(skip_s)[1]
