"""BVH import onto armatures with Blender's own importer, units detected from the skeleton.

All or nothing per call: every file is read in full and checked by core.bvh first, and
whatever Blender's importer made is removed again if it fails on one. Blender's importer
runs in an empty staging scene (its operators' scene updates stay cheap however many clips
the file holds) on a one-frame copy of each file, and the add-on keys all frames itself.
"""

import os
import tempfile

import bpy
import numpy as np

from ..core import bvh, clip_checks, quat
from . import armature
from .armature import SOURCE_FPS_PROP

DATABASE_COLLECTION = "Motion Database"
# Blender's importer writes every keyframe from Python one by one, which is most of an
# import's time; with FAST_KEYS it imports a one-frame copy of each file (the armature,
# rotation modes, F-curves and axis conversion exactly as it makes them) and the add-on
# writes the keys of all frames at once from its own parse of the file (_write_keys).
FAST_KEYS = True
AXIS_CONVERSION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # BVH Y up, -Z forward -> Z up
# Per up axis of the file (core.bvh.Stature.up_axis): Blender's importer's axis_forward and
# axis_up, and the matrix it turns the file's axes by (Z up files: none).
IMPORT_AXES = {1: ('-Z', 'Y', AXIS_CONVERSION), 2: ('Y', 'Z', np.eye(3))}
LINEAR = 1                      # Keyframe.interpolation 'LINEAR' as foreach_set takes it


def database_collection(scene, create=True):
    """The scene's "Motion Database" collection (created and linked when missing)."""
    coll = bpy.data.collections.get(DATABASE_COLLECTION)
    if coll is None and create:
        coll = bpy.data.collections.new(DATABASE_COLLECTION)
    if coll is not None and create and coll.name not in scene.collection.children:
        scene.collection.children.link(coll)
    return coll


def check_files(paths, scale=None, database_fps=30.0, mirror=True, fps=None):
    """[(path, BVHHeader, unit name, metres per unit, up axis)] for BVH files, each read in
    full and checked (core.bvh.read_header, check_legs, check_motion; fps: the rate set by
    hand, else each file's own; the up axis, Y or Z, and the units from the posed skeleton:
    core.bvh.stature, detect_unit), all together within the import's memory limit; raises
    bvh.BVHError for the first bad file."""
    if not paths:
        raise bvh.BVHError("No files chosen: pick one or more .bvh files")
    checked = []
    values = 0
    for path in paths:
        if not os.path.isfile(path):
            raise bvh.BVHError(f"'{path}' does not exist")
        header = bvh.read_header(path, fps)
        found = bvh.stature(header)
        bvh.check_legs(path, header, found)
        unit, factor = ("manual", scale) if scale else bvh.detect_unit(header)
        bvh.check_motion(path, header, factor, database_fps, mirror)
        checked.append((path, header, unit, factor, found.up_axis))
        values += header.frame_count * header.channel_count
    need = values * clip_checks.IMPORT_BYTES_PER_VALUE
    if need > clip_checks.MEMORY_LIMIT_BYTES:
        raise bvh.BVHError(f"{len(paths)} files of {values:,} motion values need about {need / 1e9:.1f} GB to "
                           f"import, over the {clip_checks.MEMORY_LIMIT_BYTES / 1e9:g} GB limit; import them in parts")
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


def _import_fast(context, path, header, factor, folder, up_axis=1):
    """_import_one of a one-frame copy, then every frame keyed by _write_keys; Blender's
    full import of the file when that cannot key it."""
    if FAST_KEYS and header.motion is not None:
        made = _import_one(context, _one_frame_copy(path, header, folder), factor, shown=path, up_axis=up_axis)
        arm = [ob for ob in made if ob.type == 'ARMATURE']
        if len(arm) == 1 and _write_keys(arm[0], header, factor, IMPORT_AXES[up_axis][2]):
            return made
        for ob in made:
            data, action = ob.data, ob.animation_data.action if ob.animation_data else None
            bpy.data.objects.remove(ob)
            if data is not None and data.users == 0:
                bpy.data.armatures.remove(data)
            if action is not None and action.users == 0:
                bpy.data.actions.remove(action)
    return _import_one(context, path, factor, up_axis=up_axis)


def _import_one(context, path, factor, shown=None, up_axis=1):
    """Blender's BVH importer on one file, into the context's scene; returns the new
    objects. shown: the file to name in messages (default `path`); up_axis: the file's
    (1: Y, the BVH convention; 2: Z), turned to Blender's Z up (IMPORT_AXES)."""
    before = set(bpy.data.objects)
    shown = shown or path
    forward, up, _ = IMPORT_AXES[up_axis]
    try:
        with context.temp_override(collection=context.scene.collection):
            bpy.ops.import_anim.bvh(filepath=path, target='ARMATURE', global_scale=factor, frame_start=1,
                                    use_fps_scale=False, update_scene_fps=False, update_scene_duration=False,
                                    rotate_mode='NATIVE', axis_forward=forward, axis_up=up)
    except (RuntimeError, ValueError, TypeError) as e:
        raise bvh.BVHError(f"Blender's BVH importer failed on '{shown}' ({_importer_message(e)})") from None
    new = [ob for ob in bpy.data.objects if ob not in before]
    if not any(ob.type == 'ARMATURE' for ob in new):
        raise bvh.BVHError(f"Blender's BVH importer made no armature from '{shown}'")
    return new


def _one_frame_copy(path, header, folder):
    """A copy of the BVH file `path` holding only its first motion row, named as the file
    (Blender names the armature and action after it), in `folder`."""
    with open(path, "rb") as f:
        text = f.read().decode("utf-8", errors="replace")
    lines = text.splitlines()
    motion = next(i for i, line in enumerate(lines) if line.strip().upper() == "MOTION")
    first = " ".join(repr(float(v)) for v in header.motion[0])
    copy = os.path.join(folder, os.path.basename(path))
    with open(copy, "w", encoding="utf-8") as f:
        f.write("\n".join(lines[:motion + 1] + ["Frames: 1", f"Frame Time: {header.frame_time_s!r}", first]) + "\n")
    return copy


def _bone_eulers(angles_rad, file_order, rest, mode):
    """Blender Eulers (..., F, 3) (x, y, z) in pose-bone rotation `mode` of the BVH rotations
    `angles_rad` (..., F, 3) (x, y, z; applied in the reverse of the file's channel order
    `file_order`, as Blender's importer reads them) about the bones' rest axes `rest`
    (..., 3, 3), each axis unwrapped over the frames (Blender keeps successive keys
    compatible). Bones of one order and mode go in one call (the call overhead dominates)."""
    q_rest = quat.from_matrix(rest)[..., None, :]
    q = quat.mul(quat.mul(quat.inv(q_rest), quat.from_euler(angles_rad, file_order[::-1])), q_rest)
    return np.unwrap(quat.to_euler(q, mode), axis=-2)


def _set_keys(curve, co):
    """Key `curve` at co (F, 2) float32 (frame, value), linear, as Blender's importer does."""
    points = curve.keyframe_points
    if len(points) < len(co):
        points.add(len(co) - len(points))
    points.foreach_set("co", co.ravel())
    points.foreach_set("interpolation", np.full(len(co), LINEAR, dtype=np.int32))


def _write_keys(ob, header, factor, axes=AXIS_CONVERSION):
    """Key every frame of the BVH motion (header.motion) on armature `ob`, imported by
    Blender's importer from a one-frame copy: the values its importer would key (locations
    relative to the rest head in the bone's rest frame, Eulers in the pose bone's mode of
    the rotation about the bone's rest axes; axes: the turn from the file's axes to
    Blender's that the importer applied, IMPORT_AXES). False, keying nothing, when a joint
    has no bone or curve of its name (Blender renamed it)."""
    bag = armature.channelbag_of(ob)
    if bag is None:
        return False
    curves = {(fc.data_path, fc.array_index): fc for fc in bag.fcurves}
    frames = header.frame_count
    column = 0
    plan = []              # (data path, values (F, 3))
    rotations = {}         # (file order, mode) -> [(data path, angles (F, 3), rest (3, 3))]
    for j, name in enumerate(header.joint_names):
        channels = header.channels[j]
        index = {c: column + k for k, c in enumerate(channels)}
        column += len(channels)
        pose_bone = ob.pose.bones.get(name)
        if pose_bone is None:
            return False
        base = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
        rest = axes.T @ np.array(ob.data.bones[name].matrix_local)[:3, :3]   # before the axis turn
        if any(c.endswith("position") for c in channels):
            loc = np.stack([header.motion[:, index[a + "position"]] if a + "position" in index
                            else np.zeros(frames) for a in "xyz"], axis=1) * factor
            plan.append((f"{base}.location", (loc - factor * header.offsets[j]) @ rest))  # rest^-1 = rest^T
        if any(c.endswith("rotation") for c in channels):
            order = "".join(c[0].upper() for c in channels if c.endswith("rotation"))
            angles = np.radians(header.motion[:, [index[a + "rotation"] for a in "xyz"]])
            rotations.setdefault((order, pose_bone.rotation_mode), []).append((f"{base}.rotation_euler", angles, rest))
    for (order, mode), group in rotations.items():
        eulers = _bone_eulers(np.stack([g[1] for g in group]), order, np.stack([g[2] for g in group]), mode)
        plan += [(data_path, values) for (data_path, _, _), values in zip(group, eulers)]
    targets = [(curves.get((data_path, k)), values[:, k]) for data_path, values in plan for k in range(3)]
    if any(curve is None for curve, _ in targets):
        return False
    co = np.empty((frames, 2), dtype=np.float32)
    co[:, 0] = np.arange(1, frames + 1)
    for curve, values in targets:
        co[:, 1] = values
        _set_keys(curve, co)
    return True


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
    checked = check_files(paths, scale, database_fps, mirror, fps)
    scene = context.scene
    view_layer = context.view_layer
    before = _ids()
    coll = database_collection(scene, create=False)
    was_linked = coll is not None and coll.name in scene.collection.children
    imported = []
    try:
        coll = database_collection(scene)
        with _StagingScene(context), tempfile.TemporaryDirectory(prefix="pmm_bvh_") as folder:
            for n, (path, header, unit, factor, up_axis) in enumerate(checked):
                for ob in _import_fast(bpy.context, path, header, factor, folder, up_axis):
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
