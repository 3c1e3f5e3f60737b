"""BVH import onto armatures with Blender's own importer, units detected from the skeleton."""

import os

import bpy

from ..core import bvh
from .armature import SOURCE_FPS_PROP

DATABASE_COLLECTION = "Motion Database"


def database_collection(scene, create=True):
    """The scene's "Motion Database" collection (created and linked when missing)."""
    coll = bpy.data.collections.get(DATABASE_COLLECTION)
    if coll is None and create:
        coll = bpy.data.collections.new(DATABASE_COLLECTION)
    if coll is not None and create and coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll


def check_files(paths, scale=None, database_fps=30.0, mirror=True):
    """[(path, BVHHeader, unit name, metres per unit)] for BVH files, each read in full and
    checked (core.bvh.read_header, check_motion); raises bvh.BVHError for the first bad file."""
    if not paths:
        raise bvh.BVHError("No files chosen: pick one or more .bvh files")
    checked = []
    for path in paths:
        if not os.path.isfile(path):
            raise bvh.BVHError(f"'{path}' does not exist")
        header = bvh.read_header(path)
        unit, factor = ("manual", scale) if scale else bvh.detect_unit(header)
        bvh.check_motion(path, header, factor, database_fps, mirror)
        checked.append((path, header, unit, factor))
    return checked


def _ids():
    """The data-blocks an import may create, by kind (to remove them if it fails)."""
    return {kind: set(getattr(bpy.data, kind)) for kind in ("objects", "armatures", "actions", "collections")}


def _remove_new(before):
    """Remove every data-block created since `before` (_ids())."""
    for kind in ("objects", "armatures", "actions", "collections"):
        store = getattr(bpy.data, kind)
        for block in [b for b in store if b not in before[kind]]:
            store.remove(block)


def _importer_message(error):
    lines = [ln.strip() for ln in str(error).splitlines() if ln.strip() and not ln.strip().startswith("Location:")]
    return lines[-1] if lines else "unknown error"


def _import_one(context, path, factor):
    """Blender's BVH importer on one file, into the context's scene; returns the new objects."""
    before = set(bpy.data.objects)
    try:
        with context.temp_override(collection=context.scene.collection):
            bpy.ops.import_anim.bvh(filepath=path, target='ARMATURE', global_scale=factor, frame_start=1,
                                    use_fps_scale=False, update_scene_fps=False, update_scene_duration=False,
                                    rotate_mode='NATIVE', axis_forward='-Z', axis_up='Y')
    except (RuntimeError, ValueError, TypeError) as e:
        raise bvh.BVHError(f"Blender's BVH importer failed on '{path}' ({_importer_message(e)})") from None
    new = [ob for ob in bpy.data.objects if ob not in before]
    if not any(ob.type == 'ARMATURE' for ob in new):
        raise bvh.BVHError(f"Blender's BVH importer made no armature from '{path}'")
    return new


class _StagingScene:
    """An empty scene shown in the window while Blender's importer runs, each clip moved
    out of it into the database collection at once: the scene updates the importer's
    operators run then cost as little for the 200th clip as for the first. Without a
    window (nothing to show it in) the import runs in the scene itself."""

    def __init__(self, context):
        self.window = context.window
        self.scene = None

    def __enter__(self):
        if self.window is not None:
            shown = self.window.scene
            self.scene = bpy.data.scenes.new("Motion Matching Import")
            self.scene.render.fps, self.scene.render.fps_base = shown.render.fps, shown.render.fps_base
            self.shown = shown
            self.window.scene = self.scene
        return self

    def __exit__(self, *exc):
        if self.scene is not None:
            self.window.scene = self.shown
            bpy.data.scenes.remove(self.scene)
        return False


def import_bvh_files(context, paths, scale=None, fps=None, progress=None, database_fps=30.0, mirror=True):
    """Import BVH files, one armature per clip, into the "Motion Database" collection.

    scale: metres per file unit, or None to detect it per file; fps: the clips' frame rate,
    or None for each file's own. All or nothing: every file is read and checked first
    (check_files), and if Blender's importer still fails on one, everything this call
    created is removed again and the BVHError names the file. progress(fraction) is called
    after each file. Returns [(object, unit name, scale)].
    """
    checked = check_files(paths, scale, database_fps, mirror)
    scene = context.scene
    view_layer = context.view_layer
    before = _ids()
    coll = database_collection(scene, create=False)
    was_linked = coll is not None and coll.name in scene.collection.children
    imported = []
    try:
        coll = database_collection(scene)
        with _StagingScene(context):
            for n, (path, header, unit, factor) in enumerate(checked):
                for ob in _import_one(bpy.context, path, factor):
                    for other in list(ob.users_collection):
                        other.objects.unlink(ob)
                    if ob.type != 'ARMATURE':
                        bpy.data.objects.remove(ob)
                        continue
                    coll.objects.link(ob)
                    ob[SOURCE_FPS_PROP] = fps or header.fps
                    ob["motion_matching_source"] = os.path.basename(path)
                    ob["motion_matching_unit"] = unit
                    imported.append((ob, unit, factor))
                if progress:
                    progress((n + 1) / len(checked))
    except BaseException:
        if not was_linked and coll in before["collections"] and coll.name in scene.collection.children:
            scene.collection.children.unlink(coll)     # an existing collection linked by this call
        _remove_new(before)
        raise
    _select_last(scene, view_layer, imported)
    return imported


def _select_last(scene, view_layer, imported):
    """Leave the selection as Blender's importer does: only the last clip, active."""
    if not imported:
        return
    for ob in scene.objects:
        ob.select_set(False, view_layer=view_layer)
    last = imported[-1][0]
    if last.name in view_layer.objects:
        last.select_set(True, view_layer=view_layer)
        view_layer.objects.active = last
