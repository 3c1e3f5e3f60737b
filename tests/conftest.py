"""Test harness.

Pure ``core`` tests import ``core`` directly (repo root on ``pythonpath``) and need no bpy.
Blender tests use the ``addon`` fixture: the add-on is loaded the way Blender loads an
installed extension, from a local extension repository, as
``bl_ext.pytest_repo.path_motion_matching``. ``BLENDER_USER_RESOURCES`` points at a temp
dir (set before bpy is imported) so tests never touch a real user's configuration.
"""

import importlib.util
import os
import pathlib
import shutil
import sys
import tempfile

# On pytest-xdist's workers (make test: one per core) numpy's OpenBLAS and torch compute on
# one thread each: two workers each starting a thread per core spin against each other
# (test_every_corner_walk_finishes_with_both_facing_models: 53 -> 43 s CPU). Set before
# numpy or torch is first imported in the worker.
if "PYTEST_XDIST_WORKER" in os.environ:
    for _threads in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_threads, "1")

import pytest  # noqa: E402

REPO_DIR = pathlib.Path(__file__).resolve().parents[1]
DATA_DIR = REPO_DIR / "data" / "mocap"
ACCAD_DIR = DATA_DIR / "accad_male2"
CMU_CLIP = DATA_DIR / "cmu" / "16_11.bvh"
ADDON_ID = "path_motion_matching"
REPO_MODULE = "pytest_repo"
MODULE = f"bl_ext.{REPO_MODULE}.{ADDON_ID}"

_USER_RESOURCES = tempfile.mkdtemp(prefix="pmm_user_")

# torch trains the pace network. It is in the bpy 5.0.1 and 4.5.17 venvs; the Python 3.13 one
# (bpy 5.2.3) has none (no CPU build for it here), and there the tests that train are skipped
# while test_train_operator_without_torch_says_how_to_install_it and the bakes with the
# shipped network run as everywhere.
HAS_TORCH = importlib.util.find_spec("torch") is not None
requires_torch = pytest.mark.skipif(not HAS_TORCH, reason="torch is not installed for this Python "
                                    "(training says how to install it: tested without torch)")
os.environ["BLENDER_USER_RESOURCES"] = _USER_RESOURCES

# A folder shared by every process of one run (pytest-xdist's workers inherit it from the
# process that starts them): what is made once per run, such as the Rigify rig
# (devkit.harness.share_rigify_rigs), is kept there; the process that made it removes it.
_SHARED_ENV = "PMM_TEST_SHARED_DIR"
_OWNS_SHARED = _SHARED_ENV not in os.environ
if _OWNS_SHARED:
    os.environ[_SHARED_ENV] = tempfile.mkdtemp(prefix="pmm_run_")
SHARED_DIR = os.environ[_SHARED_ENV]


def _bpy():
    import bpy  # imported lazily so that pure core tests run without Blender
    return bpy


@pytest.fixture(scope="session")
def addon():
    """The enabled add-on module (``bl_ext.pytest_repo.path_motion_matching``), loaded once
    by the development harness (devkit/harness.py) as Blender loads an extension."""
    _bpy()
    from devkit import harness
    module = harness.load_addon(REPO_MODULE)
    harness.share_rigify_rigs(SHARED_DIR)
    yield module
    harness.unload_addon(module)


@pytest.fixture
def scene(addon):
    """An empty scene with the add-on enabled."""
    bpy = _bpy()
    bpy.ops.wm.read_homefile(use_empty=True)
    return bpy.context.scene


_EXIT_STATUS = {}

# PMM_TEST_CPU_LOG=file: each test's CPU seconds (setup, call and teardown, this process and
# the Blenders it started) appended to `file`, a line "seconds<TAB>node id" per test: for
# comparing the cost of tests on a machine whose wall times are noisy.
_CPU_LOG = os.environ.get("PMM_TEST_CPU_LOG")


def _cpu_seconds():
    import resource
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    before = _cpu_seconds() if _CPU_LOG else 0.0
    yield
    if _CPU_LOG:
        with open(_CPU_LOG, "a") as log:
            log.write(f"{_cpu_seconds() - before:.2f}\t{item.nodeid}\n")


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(_USER_RESOURCES, ignore_errors=True)
    if _OWNS_SHARED:
        shutil.rmtree(SHARED_DIR, ignore_errors=True)
    _EXIT_STATUS["status"] = int(exitstatus)


def pytest_unconfigure(config):
    """bpy 4.5 can deadlock in its static destructors at interpreter exit (the main thread
    destroys the condition variable its delayed-close thread still waits on; seen with
    gdb after a full run): once pytest has reported everything, leave at once there."""
    bpy = sys.modules.get("bpy")
    if bpy is not None and bpy.app.version < (5, 0, 0) and "status" in _EXIT_STATUS:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["status"])


# `make test` runs on pytest-xdist workers with --dist loadgroup --no-loadscope-reorder. Each
# test file is one group (all its tests on one worker, its module fixtures made once, as with
# --dist loadfile), except the heavy files in GROUPS, cut before the tests named there into
# groups of consecutive tests (each group makes the file's module fixtures on its worker: a
# few seconds, against tens of seconds of bakes; tests that share a module's cached bakes stay
# in one group). Groups are handed out heaviest first, by the seconds below (single-process
# durations, rounded; a file not listed counts as 1 s), so that the two workers finish
# together; the figures only order the groups, nothing depends on them being exact.
GROUPS = {   # file: [(first test of the group, seconds)]; None: the file's first test
    "blender/test_directing.py": [(None, 40), ("test_a_facing_target_is_kept_within_20_degrees_while_strafing_past_it", 35),
                                  ("test_a_bake_continues_a_walk_baked_onto_a_rigify_rig", 30),
                                  ("test_a_target_moved_by_a_parent_or_constraint_is_faced_where_it_is_at_each_frame", 30)],
    "blender/test_bake.py": [(None, 28), ("test_pace_is_no_worse_than_tangent_and_better_at_corners", 13),
                             ("test_every_corner_walk_finishes_with_both_facing_models", 30),
                             ("test_a_long_path_is_not_cut_by_a_fixed_cap", 14)],
    "blender/test_bake_onto_rigs.py": [(None, 30), ("test_a_reference_frame_aligns_a_rig_whose_rest_pose_leans", 40)],
    "blender/test_drawn_paths.py": [(None, 11), ("test_gait_and_facing_marks_still_arrive", 33),
                                    ("test_running_curves_and_a_walk_into_a_run_do_not_pop", 8)],
}
WEIGHTS = {"blender/test_real_characters.py": 60, "blender/test_shot_review.py": 40, "blender/test_demo.py": 30,
           "blender/test_capture_libraries.py": 25, "blender/test_bake_all.py": 20, "blender/test_pace_network.py": 20,
           "blender/test_bad_inputs.py": 14, "blender/test_search_real.py": 12, "blender/test_live.py": 12,
           "blender/test_ground.py": 10, "core/test_search.py": 10, "blender/test_live_file.py": 8,
           "blender/test_ui.py": 8, "blender/test_database_fbx.py": 8, "blender/test_database.py": 7,
           "blender/test_operators_context.py": 6, "blender/test_installed_package.py": 6}


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """Under --dist loadgroup (xdist's workers): each test's xdist_group, and the order,
    heaviest group first (GROUPS, WEIGHTS)."""
    if not getattr(config.option, "loadgroup", False):
        return
    group_of, weight = {}, {}
    for item in items:
        path = item.nodeid.split("::", 1)[0]
        cuts = GROUPS.get(path)
        if cuts is None:
            name, seconds = path, WEIGHTS.get(path, 1.0)
        else:
            test = getattr(item, "originalname", item.name)
            starts = [first for first, _ in cuts]
            if test in starts:
                group_of[path] = starts.index(test)
            index = group_of.setdefault(path, 0)
            name, seconds = f"{path}#{index}", cuts[index][1]
        item.add_marker(pytest.mark.xdist_group(name))
        weight[id(item)] = (-seconds, name)
    order = {id(item): n for n, item in enumerate(items)}
    items.sort(key=lambda item: (weight[id(item)], order[id(item)]))


def pytest_report_header(config):
    return f"BLENDER_USER_RESOURCES={_USER_RESOURCES}; python {sys.version.split()[0]}"


def grease_pencils():
    """Grease Pencil v3 data: `bpy.data.grease_pencils_v3` in 4.5 (as in bridge/compat.py)."""
    bpy = _bpy()
    return bpy.data.grease_pencils_v3 if hasattr(bpy.data, "grease_pencils_v3") else bpy.data.grease_pencils


def scene_snapshot():
    """What bad input must leave untouched: objects, their actions, actions and collections."""
    bpy = _bpy()
    return {
        "objects": sorted(ob.name for ob in bpy.data.objects),
        "assigned": sorted((ob.name, ob.animation_data.action.name if ob.animation_data and ob.animation_data.action
                            else None) for ob in bpy.data.objects),
        "actions": sorted((a.name, a.use_fake_user) for a in bpy.data.actions),
        "collections": sorted(c.name for c in bpy.data.collections),
        "grease_pencils": sorted(g.name for g in grease_pencils()),
    }


def import_clips(paths, scale=None):
    """Import BVH files through the add-on's operator; returns the new armatures by name."""
    bpy = _bpy()
    before = set(bpy.data.objects)
    kwargs = {"scale_mode": 'MANUAL', "scale": scale} if scale else {}
    for path in paths:
        bpy.ops.motion_matching.import_mocap(filepath=str(path), **kwargs)
    return {ob.name: ob for ob in bpy.data.objects if ob not in before}
