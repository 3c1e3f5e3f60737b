"""The test grounds of issue 26 and their read-back measures, shared by
tests/blender/test_ground.py and benchmarks/bench_ground.py.

Grounds (built in the character's frame: x forward along the walk, y to its left, from
where it stands): a 10 deg ramp, a rolling hill of smooth noise with slopes up to 15 deg,
a 0.15 m kerb up and down, a staircase of 8 steps of 0.17 m by 0.28 m, and a terrain of
about 50k triangles for the sampling cost. Measures: a bake through the operator read back
in world space (bake_read) and the surface under the feet raycast, not assumed
(ground_figures). World metres, z up.
"""

import numpy as np

from devkit import harness, path_suite

FPS = 30
WALK_M, WALK_SPEED_M_S = 8.0, 1.3       # the walk across every ground
HALF_WIDTH_M = 3.0                      # the grounds reach this far to each side of the walk
# The limits (read back from the rig)
PLANTED_MEDIAN_M, PLANTED_P95_M = 0.02, 0.04
PENETRATION_MAX_M = 0.01
HIPS_ACCEL_RATIO_MAX = 1.5
SAMPLING_MS_PER_FRAME_MAX = 0.2         # ground sampling per baked frame on a 50k-triangle terrain
TERRAIN_TRIANGLES = 50_000
RIGIFY_BONES = ["DEF-spine"] + [f"DEF-{b}.{s}" for s in "LR" for b in ("thigh", "shin", "foot", "toe")]


def mesh_object(name, verts, faces):
    """A mesh object `name` (an old one of that name removed) linked to the scene."""
    import bpy
    old = bpy.data.objects.get(name)
    if old is not None:
        bpy.data.objects.remove(old)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(map(float, v)) for v in verts], [], faces)
    mesh.update()
    ob = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def profile_mesh(name, profile_xz, frame):
    """A mesh extruded across the walk (y from -HALF_WIDTH_M to +HALF_WIDTH_M in the
    character's frame) from a profile of (x, z) points along it (a vertical step: two
    points at one x); frame: (position (2,), heading) of the character."""
    profile = np.asarray(profile_xz, np.float64)
    left, right = [], []
    for x, z in profile:
        for y, out in ((HALF_WIDTH_M, left), (-HALF_WIDTH_M, right)):
            out.append((*path_suite.place(np.array([[x, y]]), *frame)[0], z))
    n = len(profile)
    faces = [(i, i + 1, n + i + 1, n + i) for i in range(n - 1)]
    return mesh_object(name, left + right, faces)


def ramp(frame, deg=10.0, start_m=1.5, end_m=5.5):
    rise = np.tan(np.radians(deg)) * (end_m - start_m)
    return profile_mesh("Ramp", [(-3.0, 0.0), (start_m, 0.0), (end_m, rise), (WALK_M + 3.0, rise)], frame)


def kerb(frame, height_m=0.15, up_m=3.0, down_m=6.0):
    return profile_mesh("Kerb", [(-3.0, 0.0), (up_m, 0.0), (up_m, height_m), (down_m, height_m), (down_m, 0.0),
                                 (WALK_M + 3.0, 0.0)], frame)


def hill_height(x, y):
    """Smooth noise (a few sines) in the character's frame, 0 where it starts."""
    def z(x, y):
        return 0.155 * np.sin(2 * np.pi * x / 6.0 + 0.4) + 0.05 * np.sin(2 * np.pi * (0.6 * x + y) / 3.5 + 1.3) \
            + 0.035 * np.cos(2 * np.pi * y / 4.0)
    return z(x, y) - z(0.0, 0.0)


def grid_mesh(name, frame, cell_m, height=hill_height, x_range=(-3.0, WALK_M + 3.0), half_width_m=HALF_WIDTH_M):
    """A quad grid of cell_m cells over x_range x (-half_width_m, half_width_m) in the
    character's frame, at heights height(x, y)."""
    xs = np.arange(x_range[0], x_range[1] + 1e-9, cell_m)
    ys = np.arange(-half_width_m, half_width_m + 1e-9, cell_m)
    gx, gy = np.meshgrid(xs, ys)
    ground = path_suite.place(np.stack([gx.ravel(), gy.ravel()], axis=1), *frame)
    verts = np.column_stack([ground, height(gx.ravel(), gy.ravel())])
    nx = len(xs)
    faces = [(j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i)
             for j in range(len(ys) - 1) for i in range(nx - 1)]
    return mesh_object(name, verts, faces)


def hill(frame, cell_m=0.1):
    return grid_mesh("Hill", frame, cell_m)


def terrain(frame, triangles=TERRAIN_TRIANGLES):
    """The hill as a terrain of about `triangles` triangles (quads, two triangles each, as
    the BVHTree splits them), 14 m by 6 m around the walk."""
    area = (WALK_M + 6.0) * 2 * HALF_WIDTH_M
    return grid_mesh("Terrain", frame, float(np.sqrt(2.0 * area / triangles)))


def triangle_count(ob):
    return sum(len(p.vertices) - 2 for p in ob.data.polygons)


def hill_max_slope_deg():
    x, y = np.meshgrid(np.linspace(-3, 11, 600), np.linspace(-3, 3, 300))
    e = 1e-4
    gx = (hill_height(x + e, y) - hill_height(x - e, y)) / (2 * e)
    gy = (hill_height(x, y + e) - hill_height(x, y - e)) / (2 * e)
    return float(np.degrees(np.arctan(np.hypot(gx, gy).max())))


def stairs(frame, steps=8, rise_m=0.17, run_m=0.28, start_m=2.0):
    """A staircase up (the issue's 8 steps of 0.17 m by 0.28 m), a landing at its top."""
    profile = [(-3.0, 0.0)]
    for i in range(steps):
        x = start_m + run_m * i
        profile += [(x, rise_m * i), (x, rise_m * (i + 1))]
    profile += [(start_m + run_m * steps, rise_m * steps), (WALK_M + 3.0, rise_m * steps)]
    return profile_mesh("Stairs", profile, frame)


# (Stairs: the limits hold, but nothing yet steers the feet onto the treads: a foot may
# stand across a nosing, stride warping is to come.)
GROUNDS = {"ramp_10deg": ramp, "hill_15deg": hill, "kerb_0.15m": kerb, "stairs_8x0.17m": stairs}


class Surface:
    """A ground object raycast straight down (world)."""

    def __init__(self, ob):
        from mathutils.bvhtree import BVHTree
        m = ob.matrix_world
        self.tree = BVHTree.FromPolygons([m @ v.co for v in ob.data.vertices], [p.vertices for p in ob.data.polygons])

    def heights(self, points):
        """(...) surface heights under world points (..., 3); NaN where none."""
        from mathutils import Vector
        p = np.asarray(points, np.float64)
        flat = p.reshape(-1, 3)
        out = np.full(len(flat), np.nan)
        for i, (x, y, _) in enumerate(flat):
            hit = self.tree.ray_cast(Vector((x, y, 50.0)), Vector((0.0, 0.0, -1.0)))[0]
            if hit is not None:
                out[i] = hit.z
        return out.reshape(p.shape[:-1])


class FlatSurface:
    """The floor z = 0."""

    def heights(self, points):
        return np.zeros(np.shape(points)[:-1])


def capture_leg_bones(db, ob):
    """The bones bake_read reads on a rig with the capture's skeleton: hips, then per side
    upper leg, knee, ankle, toe."""
    legs = []
    for side in ("left", "right"):
        foot, toe = db.bone_names[db.roles[f"{side}_foot"]], db.bone_names[db.roles[f"{side}_toe"]]
        knee = ob.data.bones[foot].parent.name
        legs += [ob.data.bones[knee].parent.name, knee, foot, toe]
    return [db.bone_names[db.roles["hips"]]] + legs


def walk_path(addon, ob, name):
    """(path object, frame (start position (2,), heading)): the WALK_M walk at
    WALK_SPEED_M_S straight ahead of rig `ob`."""
    frame = harness.character_start(addon, ob)
    points = np.stack([np.linspace(0.0, WALK_M, 161), np.zeros(161)], axis=1)
    path = harness.make_path(addon, path_suite.place(points, *frame), points[:, 0] / WALK_SPEED_M_S, name)
    return path, frame


def bake_read(addon, w):
    """Bake walker `w` ({ob, path, bones: hips, then per side upper leg, knee, ankle, toe})
    through the operator; (hips (T, 3), leg joints (T, 2, 4, 3), toe tips (T, 2, 3),
    planted (T, 2), BakeResult) read back, its action put back after."""
    import bpy
    settings = bpy.context.scene.motion_matching
    settings.target, settings.path = w["ob"], w["path"]
    target = w["ob"]
    ad = target.animation_data
    restore = (ad.action, ad.action_slot) if ad is not None and ad.action is not None else None
    assert bpy.ops.motion_matching.bake() == {'FINISHED'}
    action = target.animation_data.action
    result = addon.bridge.bake.result_for(action.name)
    bones = w["bones"]
    heads, tips = harness.read_back(target, action, bones, [bones[4], bones[8]])
    if restore is not None:
        target.animation_data.action, target.animation_data.action_slot = restore
    else:
        target.animation_data.action = None
    db = harness.database(addon)
    planted = db.contacts[result.keyed.rows][:len(heads)]
    return heads[:, 0], heads[:, 1:].reshape(len(heads), 2, 4, 3), tips, planted, result


def ground_figures(surface, hips, joints, tips, planted, flat, fps=FPS):
    """The issue's measures on a bake over `surface` (read back: hips (T, 3), leg joints
    (T, 2, 4, 3), toe tips (T, 2, 3), planted (T, 2), at fps), against the flat bake `flat`
    (bake_read's tuple on the floor z = 0). Heights are the rig's sole's: a toe tip less
    its height in the standing pose the bake starts from (flat's first frame: Rigify's toe
    bones end 1.7 cm above its soles, the capture's 0.3 cm), a heel its ankle less the
    ankle's height there; the foot's contact is the lower of its toe tip and heel (a heel
    strike lifts the toe, a push-off the heel). Metres; the hips' ratios are of the
    largest (and 95th percentile) vertical acceleration to the flat bake's."""
    toe = tips[..., 2] - surface.heights(tips) - flat[2][0, :, 2]
    heel = joints[:, :, 2, 2] - surface.heights(joints[:, :, 2]) - flat[1][0, :, 2, 2]
    contact = np.minimum(toe, heel)[planted]
    leg_points = np.concatenate([joints, tips[:, :, None]], axis=2)
    clearance = leg_points[..., 2] - surface.heights(leg_points)
    accel = np.abs(np.diff(hips[:, 2], 2)) * fps ** 2
    flat_accel = np.abs(np.diff(flat[0][:, 2], 2)) * fps ** 2

    def pct(v, q):
        return float(np.percentile(np.abs(v), q))
    return dict(contact_median_m=pct(contact, 50), contact_p95_m=pct(contact, 95),
                toe_median_m=pct(toe[planted], 50), toe_p95_m=pct(toe[planted], 95),
                heel_median_m=pct(heel[planted], 50), heel_p95_m=pct(heel[planted], 95),
                penetration_m=float(max(0.0, -np.nanmin(clearance))),
                hips_accel_ratio=float(accel.max() / flat_accel.max()),
                hips_accel_p95_ratio=pct(accel, 95) / pct(flat_accel, 95))
