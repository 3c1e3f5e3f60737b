"""A rendered preview of a baked result: a contact sheet of frames from a side and a top
camera that follow the character, rendered headless (Workbench; Cycles CPU if Workbench
cannot render here).

A character with a skinned mesh (a mesh whose Armature modifier names the target) renders
as that mesh, in its materials' colours. Otherwise, as the armature itself does not render,
each bone gets a simple mesh (a tapered stick from head to tail and a ball at the head,
parented to the bone with parent_type 'BONE'), coloured by side. The ground is a 1 m
checker, and the path a bevelled curve. The side camera frames a character up to
FRAMED_HEIGHT_M tall as it is, a taller one scaled to fit.
"""

import math
import pathlib
import time

import numpy as np

TILE_PX = 300
STICK_RADIUS_M = 0.028
JOINT_RADIUS_M = 0.036
HEAD_RADIUS_M = 0.10
COLOURS = {"left": (0.16, 0.38, 0.85, 1.0), "right": (0.85, 0.2, 0.16, 1.0), "centre": (0.82, 0.80, 0.74, 1.0)}
MAX_PNG_BYTES = 300_000
FRAMED_HEIGHT_M = 1.75        # the side camera's view (SIDE_VIEW_M high) fits this tall a character
SIDE_VIEW_M = 2.6
SIDE_AIM_M = 0.8              # ...aimed at this height


def side_of(name):
    n = name.lower()
    if n.startswith("left") or n.endswith((".l", "_l")) or "left" in n:
        return "left"
    if n.startswith("right") or n.endswith((".r", "_r")) or "right" in n:
        return "right"
    return "centre"


def bone_mesh(name, length, radius, joint_radius, head_ball=0.0):
    """Mesh in bone space: a stick along +Y from 0 to length, a ball at the head."""
    import bmesh
    import bpy
    from mathutils import Matrix
    bm = bmesh.new()
    if length > 1e-6:
        geom = bmesh.ops.create_cone(bm, cap_ends=True, segments=10, radius1=radius, radius2=radius * 0.6,
                                     depth=length)
        bmesh.ops.transform(bm, verts=geom["verts"],
                            matrix=Matrix.Translation((0, length / 2, 0)) @ Matrix.Rotation(-math.pi / 2, 4, 'X'))
    bmesh.ops.create_uvsphere(bm, u_segments=12, v_segments=8, radius=joint_radius)
    if head_ball:
        geom = bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=10, radius=head_ball)
        bmesh.ops.translate(bm, verts=geom["verts"], vec=(0, length * 0.6, 0))
    mesh = bpy.data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    for poly in mesh.polygons:
        poly.use_smooth = True
    return mesh


def build_stick_figure(ob, collection):
    """One mesh object per bone of armature `ob`, parented to the bone."""
    import bpy
    from mathutils import Matrix
    scale = float(np.mean(np.array(ob.matrix_world.to_scale())))
    made = []
    # A control rig (Rigify) draws its deformation bones only; a capture armature all of them.
    bones = [b for b in ob.data.bones if b.use_deform] or list(ob.data.bones)
    for bone in bones:
        length = bone.length
        is_head = bone.name.lower() in {"head", "head_end"} or bone.name.lower().endswith(":head")
        mesh = bone_mesh("stick_" + bone.name, length, STICK_RADIUS_M / scale, JOINT_RADIUS_M / scale,
                         HEAD_RADIUS_M / scale if is_head else 0.0)
        child = bpy.data.objects.new("stick_" + bone.name, mesh)
        collection.objects.link(child)
        child.parent = ob
        child.parent_type = 'BONE'
        child.parent_bone = bone.name
        child.matrix_parent_inverse = Matrix.Identity(4)
        # A bone child sits at the bone's tail: move it back to the head.
        child.matrix_basis = Matrix.Translation((0.0, -length, 0.0))
        paint(child, COLOURS[side_of(bone.name)])
        made.append(child)
    return made


def paint(ob, colour):
    """Colour (RGBA) `ob` for Workbench's material colours: a material of its own."""
    import bpy
    ob.color = colour
    material = bpy.data.materials.new(f"preview_{ob.name}")
    material.diffuse_color = colour
    ob.data.materials.append(material)


def skinned_meshes(target, scene):
    """The scene's renderable meshes deformed by armature `target` (its character's body)."""
    return [ob for ob in scene.objects if ob.type == 'MESH' and not ob.hide_render and
            any(m.type == 'ARMATURE' and m.object == target for m in ob.modifiers)]


def character_height(target):
    """World height (m) of armature `target`'s rest bones above their lowest point."""
    mw = np.array(target.matrix_world)
    ends = np.array([v for b in target.data.bones for v in (b.head_local, b.tail_local)]) @ mw[:3, :3].T
    return float(np.ptp(ends[:, 2])) if len(ends) else FRAMED_HEIGHT_M


def build_ground(collection, centre, half_size):
    """A light ground plane and a darker 1 m checker on it (z = 0)."""
    import bpy
    x0, y0 = np.floor(np.asarray(centre) - half_size)
    n = int(2 * half_size)
    verts, faces = [], []
    for i in range(n):
        for j in range(n):
            if (i + j) % 2:
                continue
            base = len(verts)
            x, y = x0 + i, y0 + j
            verts += [(x, y, 0.001), (x + 1, y, 0.001), (x + 1, y + 1, 0.001), (x, y + 1, 0.001)]
            faces.append((base, base + 1, base + 2, base + 3))
    mesh = bpy.data.meshes.new("checker")
    mesh.from_pydata(verts, [], faces)
    checker = bpy.data.objects.new("checker", mesh)
    paint(checker, (0.62, 0.64, 0.66, 1.0))
    plane_mesh = bpy.data.meshes.new("ground")
    plane_mesh.from_pydata([(x0, y0, 0), (x0 + n, y0, 0), (x0 + n, y0 + n, 0), (x0, y0 + n, 0)], [], [(0, 1, 2, 3)])
    plane = bpy.data.objects.new("ground", plane_mesh)
    paint(plane, (0.86, 0.87, 0.88, 1.0))
    for o in (plane, checker):
        collection.objects.link(o)
    return [plane, checker]


def build_path_curve(collection, points_xy):
    import bpy
    curve = bpy.data.curves.new("path_preview", type='CURVE')
    curve.dimensions = '3D'
    curve.bevel_depth = 0.025
    curve.bevel_resolution = 2
    spline = curve.splines.new('POLY')
    spline.points.add(len(points_xy) - 1)
    co = np.zeros((len(points_xy), 4))
    co[:, :2] = points_xy
    co[:, 2] = 0.01
    co[:, 3] = 1.0
    spline.points.foreach_set("co", co.ravel())
    ob = bpy.data.objects.new("path_preview", curve)
    paint(ob, (0.95, 0.6, 0.1, 1.0))
    collection.objects.link(ob)
    return ob


def make_camera(collection, name, ortho_scale):
    import bpy
    cam = bpy.data.cameras.new(name)
    cam.type = 'ORTHO'
    cam.ortho_scale = ortho_scale
    cam.clip_start, cam.clip_end = 0.1, 100.0
    ob = bpy.data.objects.new(name, cam)
    collection.objects.link(ob)
    return ob


def place_side(cam, hips, heading, aim_m=SIDE_AIM_M, distance=8.0, tilt_deg=12.0):
    """From the character's right, slightly above, aimed at `aim_m` above the floor: it
    walks to the right of the image."""
    from mathutils import Vector
    right = np.array([math.sin(heading), -math.cos(heading)])
    target = Vector((hips[0], hips[1], aim_m))
    cam.location = Vector((hips[0] + distance * right[0], hips[1] + distance * right[1],
                           aim_m + distance * math.tan(math.radians(tilt_deg))))
    cam.rotation_euler = (target - cam.location).to_track_quat('-Z', 'Y').to_euler()


def place_top(cam, hips, heading, height=12.0):
    cam.location = (hips[0], hips[1], height)
    cam.rotation_euler = (0.0, 0.0, heading)   # image right = the character's heading


def setup_render(scene, engine):
    import bpy
    scene.render.engine = engine
    scene.render.resolution_x = scene.render.resolution_y = TILE_PX
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'PNG'
    scene.render.film_transparent = False
    if scene.world is None:
        scene.world = bpy.data.worlds.new("preview_world")
    scene.world.color = (0.93, 0.94, 0.96)   # Workbench's background
    tree = getattr(scene.world, "node_tree", None)
    for node in (tree.nodes if tree else ()):      # Cycles': a soft light grey sky
        if node.type == 'BACKGROUND':
            node.inputs["Color"].default_value = (0.93, 0.94, 0.96, 1.0)
            node.inputs["Strength"].default_value = 1.0
    if engine == 'BLENDER_WORKBENCH':
        shading = scene.display.shading
        shading.light = 'STUDIO'
        shading.color_type = 'MATERIAL'
        shading.show_shadows = True
        shading.shadow_intensity = 0.35
        shading.show_cavity = False
        scene.display.render_aa = '8'
    else:
        scene.cycles.device = 'CPU'
        scene.cycles.samples = 8
        scene.cycles.use_denoising = False


def render_frames(scene, cam, frames, placements, folder, prefix):
    import bpy
    paths = []
    scene.camera = cam
    for f, place in zip(frames, placements):
        scene.frame_set(f)
        place()
        scene.render.filepath = str(folder / f"{prefix}_{f:04d}.png")
        bpy.ops.render.render(write_still=True)
        paths.append(scene.render.filepath)
    return paths


def compose(rows, labels, row_titles, out_path, title):
    """Contact sheet PNG from rows of image paths; quantised if it would exceed MAX_PNG_BYTES."""
    from PIL import Image, ImageDraw
    cols = max(len(r) for r in rows)
    header, left = 28, 64
    sheet = Image.new("RGB", (left + cols * TILE_PX, header + len(rows) * (TILE_PX + 18)), "white")
    draw = ImageDraw.Draw(sheet)
    draw.text((8, 8), title, fill="black")
    for r, (paths, row_title) in enumerate(zip(rows, row_titles)):
        y = header + r * (TILE_PX + 18)
        draw.text((6, y + TILE_PX // 2), row_title, fill="black")
        for c, (p, label) in enumerate(zip(paths, labels)):
            img = Image.open(p).convert("RGB").resize((TILE_PX, TILE_PX))
            sheet.paste(img, (left + c * TILE_PX, y))
            draw.text((left + c * TILE_PX + 4, y + TILE_PX + 3), label, fill="black")
    sheet.save(out_path, optimize=True)
    if pathlib.Path(out_path).stat().st_size > MAX_PNG_BYTES:
        sheet.quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(out_path, optimize=True)
    return str(out_path)


def render_preview(target, data, out_dir, frame_start=1, columns=6, title="", engines=('BLENDER_WORKBENCH', 'CYCLES')):
    """Render `columns` frames spread over the bake from a side and a top camera; returns a
    dict: sheet path, engine used, seconds, errors of engines that failed."""
    import bpy
    scene = bpy.context.scene
    out_dir = pathlib.Path(out_dir)
    frames_dir = out_dir / "preview_frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    collection = bpy.data.collections.new("Preview")
    scene.collection.children.link(collection)
    body = skinned_meshes(target, scene)
    hidden = []
    for ob in scene.objects:           # the GP path and anything else renders only as built here
        if not ob.hide_render and ob.type not in {'ARMATURE'} and ob not in body:
            hidden.append(ob)
            ob.hide_render = True
    started = time.perf_counter()
    built = [] if body else build_stick_figure(target, collection)
    pts = np.asarray(data["path_points"])
    centre = 0.5 * (pts.min(0) + pts.max(0))
    half = float(np.max(pts.max(0) - pts.min(0))) / 2 + 14.0
    built += build_ground(collection, centre, half)
    built.append(build_path_curve(collection, pts))
    sun = bpy.data.objects.new("preview_sun", bpy.data.lights.new("preview_sun", 'SUN'))
    sun.data.energy = 3.0
    sun.rotation_euler = (math.radians(40), math.radians(10), math.radians(30))
    collection.objects.link(sun)
    built.append(sun)
    fit = max(1.0, character_height(target) / FRAMED_HEIGHT_M)
    side = make_camera(collection, "preview_side", SIDE_VIEW_M * fit)
    top = make_camera(collection, "preview_top", 4.0)
    count = len(data["hips"])
    index = np.linspace(0, count - 1, columns + 2)[1:-1].round().astype(int)
    frames = [frame_start + int(i) for i in index]
    hips, heading = np.asarray(data["hips"]), np.asarray(data["heading"])
    # Cameras follow the travel direction (smoothed), not every sway of the body.
    travel = np.unwrap(heading)
    kernel = np.ones(15) / 15
    travel = np.convolve(np.pad(travel, 7, mode="edge"), kernel, mode="valid")
    result = dict(frames=frames, errors={}, engine=None)
    saved_frame, saved_camera = scene.frame_current, scene.camera
    try:
        for engine in engines:
            try:
                setup_render(scene, engine)
                side_paths = render_frames(scene, side, frames,
                                           [lambda i=i: place_side(side, hips[i], travel[i], SIDE_AIM_M * fit) for i in index],
                                           frames_dir, "side")
                top_paths = render_frames(scene, top, frames,
                                          [lambda i=i: place_top(top, hips[i], travel[i]) for i in index],
                                          frames_dir, "top")
                result["engine"] = engine
                break
            except Exception as e:  # noqa: BLE001  (report the error; try the next engine)
                result["errors"][engine] = f"{type(e).__name__}: {e}"
        if result["engine"] is None:
            return result
        fps = scene.render.fps / scene.render.fps_base
        labels = [f"frame {f} ({(f - frame_start) / fps:.1f} s)" for f in frames]
        result["sheet"] = compose([side_paths, top_paths], labels, ["side", "top"], out_dir / "preview_sheet.png",
                                  title or f"Baked motion, {engine.replace('BLENDER_', '').title()} render")
        result["seconds"] = time.perf_counter() - started
        return result
    finally:
        scene.frame_set(saved_frame)
        scene.camera = saved_camera
        for ob in hidden:
            ob.hide_render = False
        stores = {'MESH': bpy.data.meshes, 'CURVE': bpy.data.curves, 'CAMERA': bpy.data.cameras,
                  'LIGHT': bpy.data.lights}
        for ob in built + [side, top]:
            block, store = ob.data, stores.get(ob.type)
            materials = [m for m in getattr(block, "materials", ()) if m is not None]
            bpy.data.objects.remove(ob)
            if block is not None and store is not None and block.users == 0:
                store.remove(block)
            for material in materials:
                if material.users == 0:
                    bpy.data.materials.remove(material)
        bpy.data.collections.remove(collection)
