"""The manifest passes Blender's strict validator; `make package` output installs and enables."""

import glob
import os
import pathlib
import subprocess
import sys
import zipfile

import bpy
import pytest

from conftest import REPO_DIR

SCRIPTS = pathlib.Path(bpy.utils.system_resource('SCRIPTS'))


def test_manifest_validates_strict_with_tags(addon):
    from bl_pkg import bl_extension_cli  # Blender's own `blender -c extension` handler
    assert bl_extension_cli.cli_extension_handler(["validate", str(REPO_DIR)]) == 0


def test_manifest_rejects_an_invalid_tag(tmp_path, addon):
    from bl_pkg import bl_extension_cli
    manifest = (REPO_DIR / "blender_manifest.toml").read_text()
    (tmp_path / "blender_manifest.toml").write_text(manifest.replace('"Grease Pencil"', '"NotARealTag"'))
    (tmp_path / "__init__.py").write_text("")
    assert bl_extension_cli.cli_extension_handler(["validate", str(tmp_path)]) != 0


@pytest.fixture(scope="module")
def package_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    # Only linux-x64: one scipy wheel (cached in wheels/ after the first download); `make
    # package` alone builds all four platforms.
    done = subprocess.run(["make", "--no-print-directory", "package", f"DIST={out}", "PLATFORMS=linux-x64"],
                          cwd=REPO_DIR, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert done.returncode == 0, done.stdout[-4000:]
    zips = sorted(glob.glob(str(out / "path_motion_matching-*.zip")))
    assert zips, "make package produced no zip"
    return zips


def test_package_leaves_dev_files_out(package_zip):
    names = zipfile.ZipFile(package_zip[0]).namelist()
    assert "blender_manifest.toml" in names and "__init__.py" in names
    assert not [n for n in names if n.startswith(("tests/", "benchmarks/", "devkit/", ".venv/", ".ci/", ".git/"))]
    assert "data/mocap/LICENSE-DATA.md" in names
    wheels = sorted(n for n in names if n.endswith(".whl"))
    # One scipy wheel per Python of the supported Blenders: 3.11 (4.5, 5.0, 5.1), 3.13 (5.2).
    assert [w.split("-")[2] for w in wheels] == ["cp311", "cp313"], wheels
    assert all(w.startswith("wheels/scipy-") and "manylinux" in w for w in wheels), wheels
    assert not [n for n in names if n.startswith((".venv", "requirements"))]


def test_committed_manifest_lists_no_wheels():
    """Wheels are listed only in the staged copy that tools/package.py builds from, so the
    source tree validates (and loads as a local extension) without downloaded wheels."""
    import tomllib
    manifest = tomllib.loads((REPO_DIR / "blender_manifest.toml").read_text())
    assert "wheels" not in manifest and "platforms" not in manifest


def test_package_installs_and_enables(addon, package_zip):
    import addon_utils
    from conftest import MODULE
    zip_path = [z for z in package_zip if "linux_x64" in z or "linux-x64" in z] or package_zip
    module_name = "bl_ext.user_default.path_motion_matching"
    # Two copies cannot own the same RNA names at once: hand over to the installed one.
    addon_utils.disable(MODULE, default_set=True)
    try:
        bpy.ops.extensions.package_install_files(filepath=zip_path[0], repo="user_default", enable_on_install=True)
        installed = pathlib.Path(bpy.utils.user_resource('EXTENSIONS')) / "user_default" / "path_motion_matching"
        assert (installed / "blender_manifest.toml").is_file()
        assert not (installed / "tests").exists()
        assert str(installed).startswith(os.environ["BLENDER_USER_RESOURCES"])
        assert module_name in bpy.context.preferences.addons
        assert sys.modules[module_name].__file__.startswith(str(installed))
        assert hasattr(bpy.types.Scene, "motion_matching")
        assert bpy.ops.motion_matching.bake.idname() == "MOTION_MATCHING_OT_bake"
    finally:
        addon_utils.disable(module_name, default_set=True)
        assert addon_utils.enable(MODULE, default_set=True) is not None


# The scipy wheel file names pip downloads for each Blender platform (tools/package.py).
WHEEL_PLATFORM_TAGS = {
    "linux-x64": "manylinux_2_27_x86_64.manylinux_2_28_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_12_0_arm64",
    "macos-x64": "macosx_10_14_x86_64",
}
# sysconfig.get_platform() of Blender on each platform.
SYSCONFIG_PLATFORMS = {
    "linux-x64": "linux-x86_64",
    "windows-x64": "win-amd64",
    "macos-arm64": "macosx-11.0-arm64",
    "macos-x64": "macosx-10.15-x86_64",
}


def _package_tool():
    import importlib.util
    spec = importlib.util.spec_from_file_location("pmm_package_tool_m", REPO_DIR / "tools" / "package.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("platform", list(WHEEL_PLATFORM_TAGS))
def test_blender_installs_the_one_scipy_wheel_for_its_python_and_platform(addon, platform, tmp_path, monkeypatch):
    """Every platform's zip carries a wheel per Python; Blender's own wheel filter (as run
    at install) takes exactly the one for the running Python on that platform."""
    import sysconfig
    from bl_pkg import bl_extension_ops
    package = _package_tool()
    names = [f"scipy-{package.SCIPY_VERSION}-{package.abi_tag(py)}-{package.abi_tag(py)}-{tag}.whl"
             for py in package.PYTHON_VERSIONS for tag in WHEEL_PLATFORM_TAGS.values()]
    for name in names:
        (tmp_path / name).touch()
    chosen = {p: [package.wheel_for(p, tmp_path, py).name for py in package.PYTHON_VERSIONS] for p in WHEEL_PLATFORM_TAGS}
    assert sorted(n for v in chosen.values() for n in v) == sorted(names)     # each file for one platform
    monkeypatch.setattr(sysconfig, "get_platform", lambda: SYSCONFIG_PLATFORMS[platform])
    zip_wheels = [f"./wheels/{n}" for n in chosen[platform]]
    installed = bl_extension_ops._extensions_wheel_filter_for_this_system(zip_wheels)
    this_python = f"{sys.version_info[0]}.{sys.version_info[1]}"
    assert installed == [f"./wheels/{chosen[platform][package.PYTHON_VERSIONS.index(this_python)]}"], installed
