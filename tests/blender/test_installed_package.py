"""The built linux-x64 package, installed into a clean Blender user directory, imports
mocap, builds a database and bakes from the installed copy with torch unimportable.

The install runs in a fresh Python process (this file run as a script): the test session
already has the add-on enabled from the source tree, and two copies cannot own the same
RNA names. That process blocks `import torch` before anything else is imported, refuses
network connections, and runs with its own HOME, TMPDIR and working directory, so that
anything the add-on writes outside `extension_path_user` shows up.
"""

import sys

if __name__ == "__main__":
    class _BlockTorch:
        """Meta-path finder: `import torch` (or torch.*) raises ImportError, and is recorded."""
        attempts = []

        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                import traceback
                self.attempts.append((name, "".join(traceback.format_stack(limit=8))))
                raise ModuleNotFoundError(f"No module named '{name}' (blocked by the test)", name=name)
            return None

    class _ScipyFromWheelsOnly:
        """Meta-path finder: `scipy` is found only where Blender installs extension wheels
        (like a stock Blender, whose Python has no scipy), not in this venv."""
        attempts = []

        def find_spec(self, name, path=None, target=None):
            if name != "scipy":
                return None
            import importlib.machinery
            self.attempts.append(name)
            wheels = [d for d in sys.path if d.replace("\\", "/").endswith(f"/extensions/.local/lib/{_PYTHON_DIR}/site-packages")]
            spec = importlib.machinery.PathFinder.find_spec(name, wheels) if wheels else None
            if spec is None:
                raise ModuleNotFoundError("No module named 'scipy' (only the extension's wheels count)", name=name)
            return spec

    _PYTHON_DIR = f"python{sys.version_info[0]}.{sys.version_info[1]}"   # python3.11, python3.13
    _TORCH_BLOCKER = _BlockTorch()
    _SCIPY_FINDER = _ScipyFromWheelsOnly()
    sys.meta_path[:0] = [_TORCH_BLOCKER, _SCIPY_FINDER]
    for _name in [m for m in sys.modules if m.split(".")[0] in ("torch", "scipy")]:
        del sys.modules[_name]

import json
import os
import pathlib
import shutil
import socket
import subprocess
import tempfile

REPO_DIR = pathlib.Path(__file__).resolve().parents[2]
ADDON_ID = "path_motion_matching"
MODULE = f"bl_ext.user_default.{ADDON_ID}"
CLIPS = ["Male2_A1_Stand.bvh", "Male2_B1_StandToWalk.bvh", "Male2_B3_Walk.bvh", "Male2_B2_WalkToStand.bvh",
         "Male2_B9_WalkTurnLeft90.bvh", "Male2_B12_WalkTurnRight90.bvh"]
PATH_LENGTH_M = 4.0
WALK_SPEED = 1.4


# ----------------------------------------------------------------------------------------
# The child process: everything below `child` runs from the installed copy.

def _no_network(*args, **kwargs):
    raise OSError("network access attempted by the add-on (blocked by the test)")


def _files(root):
    root = pathlib.Path(root)
    return {str(p) for p in root.rglob("*") if p.is_file()} if root.exists() else set()


def child(zip_path, report_path):
    import numpy as np
    socket.socket.connect = _no_network
    socket.socket.connect_ex = _no_network
    socket.create_connection = _no_network

    user_dir = pathlib.Path(os.environ["BLENDER_USER_RESOURCES"])
    sandbox = [pathlib.Path(os.environ["HOME"]), pathlib.Path(os.environ["TMPDIR"]), pathlib.Path.cwd()]
    data_dir = REPO_DIR / "data"
    data_before = {p: os.stat(p).st_mtime_ns for p in _files(data_dir)}
    report = {"torch_attempts": [], "checks": []}

    import bpy
    import addon_utils
    bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo="user_default", enable_on_install=True)
    installed = pathlib.Path(bpy.utils.user_resource('EXTENSIONS')) / "user_default" / ADDON_ID
    installed_files = _files(installed)
    assert MODULE in bpy.context.preferences.addons, "the installed add-on is not enabled"
    module = sys.modules[MODULE]
    assert pathlib.Path(module.__file__).resolve().is_relative_to(installed.resolve()), module.__file__
    assert installed.resolve().is_relative_to(user_dir.resolve()), installed
    assert not str(module.__file__).startswith(str(REPO_DIR) + os.sep), module.__file__
    assert not [name for name in addon_utils.modules() if name.__name__.endswith(ADDON_ID)
                and not name.__name__.startswith("bl_ext.user_default.")], "another copy is visible"
    report["module_file"] = module.__file__

    # The bundled wheel was installed where Blender keeps extension wheels, in the user dir.
    site = pathlib.Path(bpy.utils.user_resource('EXTENSIONS')) / ".local" / "lib" / _PYTHON_DIR / "site-packages"
    assert (site / "scipy" / "__init__.py").is_file(), f"the scipy wheel was not installed into {site}"
    assert str(site) in sys.path, sys.path
    # The zip carries a scipy wheel per Python (cp311, cp313); Blender installed only its own.
    assert [d.name for d in site.parents[1].iterdir()] == [_PYTHON_DIR], list(site.parents[1].iterdir())
    scipy_dists = sorted(d.name for d in site.glob("scipy-*.dist-info"))
    assert len(scipy_dists) == 1, scipy_dists
    report["python"] = sys.version.split()[0]
    report["blender"] = bpy.app.version_string
    report["numpy"] = np.__version__

    from importlib import import_module
    paths = import_module(MODULE + ".bridge.paths")
    target_bridge = import_module(MODULE + ".bridge.target")
    store = import_module(MODULE + ".bridge.store")
    preferences = import_module(MODULE + ".preferences")

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.0
    accad = REPO_DIR / "data" / "mocap" / "accad_male2"
    for name in CLIPS:
        bpy.ops.motion_matching.import_mocap(filepath=str(accad / name))
    bpy.ops.object.select_all(action='DESELECT')
    bpy.ops.motion_matching.build_database()
    settings = scene.motion_matching
    db = store.get(settings.database_key)
    assert db is not None and db.candidate_count > 0

    # The database cache went into the extension's user directory, inside the clean user dir.
    cache_dir = pathlib.Path(preferences.cache_directory())
    ext_user = pathlib.Path(bpy.utils.extension_path_user(MODULE, create=False))
    assert cache_dir.resolve().is_relative_to(ext_user.resolve()), (cache_dir, ext_user)
    assert ext_user.resolve().is_relative_to(user_dir.resolve()), ext_user
    assert store.cache_files(str(cache_dir)), f"no database cache in {cache_dir}"

    # Target rig: the standing clip again, outside the database collection.
    before = set(bpy.data.objects)
    bpy.ops.motion_matching.import_mocap(filepath=str(accad / CLIPS[0]))
    target = next(ob for ob in bpy.data.objects if ob not in before)
    for coll in list(target.users_collection):
        coll.objects.unlink(target)
    scene.collection.objects.link(target)
    target.name = "Character"
    settings.target = target

    # A 4 m straight stroke from the rig's feet along its heading, drawn at walking speed.
    position, heading = target_bridge.character_start(target, db, scene, settings.frame_start)
    s = np.linspace(0.0, PATH_LENGTH_M, int(PATH_LENGTH_M / 0.05) + 1)
    points = np.asarray(position)[:2] + s[:, None] * np.array([np.cos(heading), np.sin(heading)])
    path = paths.new_path_object(scene, "Straight Path")
    scene.collection.objects.link(path)
    paths.write_stroke(path, points, s / WALK_SPEED)
    settings.path = path

    modes = [item.identifier for item in type(settings).bl_rna.properties["direction_mode"].enum_items]
    baked = {}
    for mode in ("TANGENT", "PACE"):
        if mode not in modes:
            continue
        settings.direction_mode = mode
        if mode == "PACE":   # the network shipped in data/, run with numpy (nothing trained here)
            network, source, warning = import_module(MODULE + ".bridge.pace").network_for(db)
            assert source == "shipped" and network.is_compatible() and warning is None, source
        assert bpy.ops.motion_matching.bake() == {'FINISHED'}
        action = target.animation_data.action
        assert action is not None and action.name == settings.result_action, (mode, action)
        bag = action.layers[0].strips[0].channelbag(target.animation_data.action_slot)
        keys = [len(fc.keyframe_points) for fc in bag.fcurves]
        assert keys and min(keys) == settings.result_frames > 30, (mode, len(keys), settings.result_frames)
        assert settings.result_end_distance < 1.0, (mode, settings.result_end_distance)
        baked[mode] = {"action": action.name, "fcurves": len(keys), "frames": settings.result_frames,
                       "path_error_mean_m": round(settings.result_path_error_mean, 3),
                       "end_distance_m": round(settings.result_end_distance, 3)}
    report["baked"] = baked

    # torch: never imported, never even tried. scipy: the bake uses it (core.path, core.sampling),
    # from the wheel that Blender installed for this Python, never from this venv.
    report["torch_attempts"] = [stack for _, stack in _TORCH_BLOCKER.attempts]
    assert "torch" not in sys.modules
    try:                                   # the blocker is in force: this is a torch-less Python
        import torch  # noqa: F401
    except ImportError:
        pass
    else:
        raise AssertionError("torch could be imported despite the blocker")
    report["scipy_imported_by_bake"] = "scipy" in sys.modules or bool(_SCIPY_FINDER.attempts)
    report["scipy_file"] = sys.modules["scipy"].__file__ if "scipy" in sys.modules else None
    # The bundled scipy works in this process (it comes from the installed wheel).
    import scipy.spatial
    assert pathlib.Path(scipy.__file__).resolve().is_relative_to(site.resolve()), scipy.__file__
    assert scipy.spatial.cKDTree(np.eye(3)).query([1.0, 0.0, 0.0])[1] == 0

    # Writes: only into the extension's user directory (and Blender's own config and
    # Python byte code); nothing in the installed package, the sandbox or the mocap data.
    new_installed = [f for f in _files(installed) - installed_files if "__pycache__" not in f]
    assert not new_installed, new_installed
    for place in sandbox:
        assert not _files(place), (place, sorted(_files(place))[:10])
    assert {p: os.stat(p).st_mtime_ns for p in _files(data_dir)} == data_before, "files in data/ changed"
    report["user_dir_files"] = sorted(os.path.relpath(f, user_dir) for f in _files(user_dir)
                                      if "site-packages" not in f and "__pycache__" not in f
                                      and not f.startswith(str(installed) + os.sep))
    pathlib.Path(report_path).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    child(pathlib.Path(sys.argv[1]), sys.argv[2])
    sys.exit(0)


# ----------------------------------------------------------------------------------------
# The test session.

import pytest  # noqa: E402


def _load_package_tool():
    import importlib.util
    spec = importlib.util.spec_from_file_location("pmm_package_tool", REPO_DIR / "tools" / "package.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


package = _load_package_tool()


@pytest.fixture(scope="module")
def linux_package(tmp_path_factory):
    """The linux-x64 zip built by tools/package.py (the scipy wheel cached in wheels/)."""
    if not sys.platform.startswith("linux"):
        pytest.skip("the installed-copy test runs the linux-x64 package")
    try:
        zips = package.build(tmp_path_factory.mktemp("dist"), REPO_DIR / "wheels", ["linux-x64"], log=lambda s: None)
    except package.PackageError as e:
        pytest.fail(f"building the linux-x64 package failed: {e}")
    return zips["linux-x64"]


def test_installed_package_imports_builds_and_bakes_without_torch(linux_package, tmp_path):
    user_dir, sandbox = tmp_path / "user", tmp_path / "sandbox"
    home, tmp, cwd = sandbox / "home", sandbox / "tmp", sandbox / "cwd"
    for d in (user_dir, home, tmp, cwd):
        d.mkdir(parents=True)
    report_path = tmp_path / "report.json"
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "BLENDER_"))}
    env.update(BLENDER_USER_RESOURCES=str(user_dir), HOME=str(home), TMPDIR=str(tmp), PYTHONNOUSERSITE="1",
               PYTHONDONTWRITEBYTECODE="1")
    done = subprocess.run([sys.executable, __file__, str(linux_package), str(report_path)], cwd=cwd, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-6000:]
    report = json.loads(report_path.read_text())
    assert report["module_file"].startswith(str(user_dir))
    assert not report["torch_attempts"], report["torch_attempts"][0]
    if report["scipy_file"] is not None:                    # loaded by the bake: from the wheel
        assert "/extensions/.local/lib/python" in report["scipy_file"].replace("\\", "/"), report["scipy_file"]
    assert set(report["baked"]) >= {"TANGENT"}
    if (REPO_DIR / "bridge" / "pace.py").exists():
        assert "PACE" in report["baked"], report["baked"]
    for mode, result in report["baked"].items():
        assert result["frames"] > 30 and result["fcurves"] > 3, (mode, result)
