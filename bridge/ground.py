# SPDX-License-Identifier: GPL-3.0-or-later
"""The scene's ground, read once per bake into a core.ground.HeightField.

The ground is a mesh object (scene.motion_matching.ground_object), the mesh objects of a
collection (ground_collection), or both. Their evaluated meshes (modifiers applied, in
world space) go into one mathutils.bvhtree.BVHTree, which is raycast straight down once
per cell of a grid under the path's footprint (core.ground.footprint_grid); core/ then
looks heights and normals up in that grid, with no bpy.
"""

import time

import numpy as np

from ..core import ground as core_ground
from ..core import ground_steps
from ..core.ground import GroundError

RAY_START_ABOVE_M = 1.0        # rays start this far above the ground's highest vertex


def ground_name(ground_object, ground_collection):
    """How the messages name the ground: 'Terrain', collection 'Street', or both."""
    names = ([f"'{ground_object.name}'"] if ground_object is not None else []) + \
        ([f"collection '{ground_collection.name}'"] if ground_collection is not None else [])
    return " and ".join(names)


def _deformed_by(ob, target):
    """True when mesh `ob` hangs under armature `target` or an Armature modifier of it
    deforms it by `target` (the character's own body)."""
    parent = ob.parent
    while parent is not None:
        if parent == target:
            return True
        parent = parent.parent
    return any(m.type == 'ARMATURE' and m.object == target for m in ob.modifiers)


def ground_objects(ground_object, ground_collection, target):
    """The mesh objects the ground is made of; GroundError for a ground object that is not
    a mesh, a collection with no mesh in it, or a mesh that is the character's own."""
    objects = []
    if ground_object is not None:
        if ground_object.type != 'MESH':
            raise GroundError(f"Ground '{ground_object.name}' is a {ground_object.type.lower()} object, not a mesh: "
                              f"choose the mesh the character walks on (or a collection of meshes)")
        objects.append(ground_object)
    if ground_collection is not None:
        meshes = [ob for ob in ground_collection.all_objects if ob.type == 'MESH']
        if not meshes:
            raise GroundError(f"Ground collection '{ground_collection.name}' holds no mesh objects: put the "
                              f"ground's meshes in it, or clear Ground Collection")
        objects += [ob for ob in meshes if ob not in objects]
    if target is not None:
        for ob in objects:
            if ob == target or _deformed_by(ob, target):
                raise GroundError(f"Ground '{ob.name}' is the character's own mesh (deformed by '{target.name}'): "
                                  f"choose the terrain it walks on")
    return objects


def raycast_down(objects, depsgraph, points_xy):
    """Heights (N,) (NaN where no face is under) and world normals (N, 3) of the highest
    faces of the objects' evaluated meshes (modifiers applied) under world ground points
    (N, 2). One BVHTree per object in its own space (BVHTree.FromObject, built in C); the
    rays, straight down from above every object, are taken into that space with numpy."""
    from mathutils import Vector
    from mathutils.bvhtree import BVHTree
    heights = np.full(len(points_xy), np.nan)
    normals = np.zeros((len(points_xy), 3))
    normals[:, 2] = 1.0
    tops = [max((np.array(e.matrix_world) @ np.append(corner, 1.0))[2] for corner in e.bound_box)
            for e in (ob.evaluated_get(depsgraph) for ob in objects)]
    top = max(tops) + RAY_START_ABOVE_M
    world_origins = np.column_stack([points_xy, np.full(len(points_xy), top), np.ones(len(points_xy))])
    for ob in objects:
        m = np.array(ob.evaluated_get(depsgraph).matrix_world)
        inverse = np.linalg.inv(m)
        tree = BVHTree.FromObject(ob, depsgraph)
        origins = (world_origins @ inverse.T)[:, :3].tolist()
        down = Vector((inverse[:3, :3] @ np.array([0.0, 0.0, -1.0])).tolist())
        cast = tree.ray_cast
        hits, hit_normals, index = [], [], []
        for i, origin in enumerate(origins):
            hit, normal, _, _ = cast(Vector(origin), down)
            if hit is not None:
                hits.append(hit[:])
                hit_normals.append(normal[:])
                index.append(i)
        if not index:
            continue
        index = np.array(index)
        z = np.asarray(hits) @ m[:3, :3].T[:, 2] + m[2, 3]
        n = np.asarray(hit_normals) @ inverse[:3, :3]        # normals go by the inverse transpose
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        higher = ~(heights[index] >= z)                      # NaN or lower: this object's face
        heights[index[higher]] = z[higher]
        normals[index[higher]] = n[higher]
    return heights, normals


def height_field(objects, path_xy, depsgraph, fallback_z=0.0):
    """core.ground.HeightField of the objects' evaluated meshes over the grid under the
    path's ground points (N, 2) (with where the character starts): the cells within
    core.ground.MARGIN_M of them raycast, the others left unsampled (flat)."""
    spec = core_ground.footprint_grid(path_xy)
    near = core_ground.near_cells(spec, path_xy)
    points = spec.points_xy()
    heights = np.full(len(points), np.nan)
    normals = np.zeros((len(points), 3))
    normals[:, 2] = 1.0
    heights[near], normals[near] = raycast_down(objects, depsgraph, points[near])
    return core_ground.HeightField(spec, heights, normals, fallback_z)


def for_bake(request, path, start_xy, warnings, timings_s=None):
    """The HeightField a bake walks on (None without a ground): sampled under `path` (a
    core Path, world metres) and the start ground point start_xy (2,); a warning appended
    where the ground has no faces under the path (the character walks flat, at z = 0,
    there)."""
    if request.ground_object is None and request.ground_collection is None:
        return None
    import bpy
    started = time.perf_counter()
    objects = ground_objects(request.ground_object, request.ground_collection, request.target)
    points = np.concatenate([path.points, np.asarray(start_xy, np.float64).reshape(1, 2)])
    field = height_field(objects, points, bpy.context.evaluated_depsgraph_get())
    stretches = core_ground.missing_stretches(field, path.points, path.arclength)
    if stretches:
        where = ", ".join(f"{a:.1f}-{b:.1f} m" for a, b in stretches[:3]) + (" ..." if len(stretches) > 3 else "")
        share = 100.0 * np.mean(field.missing_at(path.points))
        warnings.append(f"Ground {ground_name(request.ground_object, request.ground_collection)} has no faces under "
                        f"{share:.0f}% of the path (at {where} along it): the character walks flat (z = 0) there")
    if timings_s is not None:
        timings_s["ground"] = time.perf_counter() - started
    return field


def step_in_the_way(field, path):
    """The first core.ground_steps.Step too high to walk under `path` (a core Path, world
    metres) on the HeightField `field`, or None: the height profile under the path's points
    at its sample spacing, the stretches with no face under them left out (walked flat,
    warned about by for_bake)."""
    return ground_steps.first_step(path.arclength, field.heights_at(path.points), path.points,
                                   blocked=field.missing_at(path.points))


def append_ground(filepath, name):
    """(object, collection) of the ground `name` appended from the .blend at `filepath` and
    linked to the scene: a mesh object of that name (collection None), else a collection
    of that name (object None); GroundError when the file has neither (the batch bake's
    --ground)."""
    import bpy
    try:
        with bpy.data.libraries.load(filepath, link=False) as (src, dst):
            objects, collections = list(src.objects), list(src.collections)
            if name in objects:
                dst.objects = [name]
            elif name in collections:
                dst.collections = [name]
    except (OSError, RuntimeError) as e:
        raise GroundError(f"cannot read the ground file '{filepath}': {e}") from None
    if name in objects:
        ob = next(o for o in dst.objects if o is not None)
        bpy.context.scene.collection.objects.link(ob)
        return ob, None
    if name in collections:
        collection = next(c for c in dst.collections if c is not None)
        bpy.context.scene.collection.children.link(collection)
        return None, collection
    shown = ", ".join(sorted(objects + collections)[:10]) + (", ..." if len(objects) + len(collections) > 10 else "")
    raise GroundError(f"'{filepath}' has no object or collection '{name}' to walk on (it holds: {shown or 'nothing'})")
