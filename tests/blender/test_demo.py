"""`make demo` (tools/batch_bake.py --demo) bakes onto a skinned character in the import
convention of other tools' FBX files (issue 23, Demo): its output .blend, read back in a
fresh Blender, holds the body mesh deforming with the baked rig, its soles on the floor
where a foot is planted; the preview sheet is written."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO_DIR

BATCH = REPO_DIR / "tools" / "batch_bake.py"
CONTACT_HEIGHT_M = 0.02       # the mesh's lowest vertex this close to the floor where a foot is planted
PLANTED_SPEED_M_S = 0.15      # a toe tip slower than this, and low, is planted

# Run in a fresh Blender on the saved file: what a user opening out/demo.blend gets.
READ_BACK = r"""
import json, sys
from devkit import harness
import bpy
import numpy as np
bpy.ops.wm.open_mainfile(filepath=sys.argv[2])
rig = bpy.data.objects["Character"]
bodies = [ob for ob in bpy.data.objects if ob.type == 'MESH' and ob.parent == rig and
          any(m.type == 'ARMATURE' and m.object == rig for m in ob.modifiers)]
body = bodies[0]
action = rig.animation_data.action
start, end = (int(round(f)) for f in action.frame_range)
hips, tips = harness.read_back(rig, action, ["spine"], ["toe.L", "toe.R"])
frames = np.arange(start, end + 1)
weighted = sorted(g.name for g in body.vertex_groups)
centres = []
for f in (start, (start + end) // 2, end):
    bpy.context.scene.frame_set(f)
    evaluated = body.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    co = np.array([evaluated.matrix_world @ v.co for v in mesh.vertices])
    centres.append(co.mean(axis=0).tolist())
    evaluated.to_mesh_clear()
print("READ_BACK " + json.dumps({
    "matrix_world": [list(r) for r in rig.matrix_world], "bodies": [b.name for b in bodies],
    "body_vertices": len(body.data.vertices), "groups": weighted, "action": action.name,
    "frames": frames.tolist(), "hips": hips[:, 0].tolist(), "tips": tips.tolist(),
    "lowest": harness.read_back_mesh_lowest(body, frames).tolist(), "centres": centres,
    "hidden": body.hide_render or body.hide_viewport, "fps": bpy.context.scene.render.fps,
    "stand": [(rig.matrix_world @ rig.data.bones[t].tail_local).z for t in ("toe.L", "toe.R")]}))
"""


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """(log, read-back dict, preview sheet path) of `batch_bake.py --demo` into a temporary folder."""
    out = tmp_path_factory.mktemp("demo")
    env = dict(os.environ)
    env.pop("BLENDER_USER_RESOURCES", None)                  # the command isolates its own
    done = subprocess.run([sys.executable, str(BATCH), "--demo", "--output", str(out / "demo.blend")],
                          capture_output=True, text=True, timeout=600, env=env, cwd=str(REPO_DIR))
    assert done.returncode == 0, done.stderr[-3000:]
    read = subprocess.run([sys.executable, "-c", READ_BACK, str(REPO_DIR), str(out / "demo.blend")],
                          capture_output=True, text=True, timeout=300, cwd=str(REPO_DIR))
    line = next((x for x in read.stdout.splitlines() if x.startswith("READ_BACK ")), None)
    assert read.returncode == 0 and line, read.stderr[-3000:]
    return done.stdout, json.loads(line[len("READ_BACK "):]), out / "demo_preview" / "preview_sheet.png"


def test_the_demo_character_is_a_skinned_rigify_character_as_an_fbx_import(demo):
    """The armature object at scale 0.01 rotated 90 deg about X (its local Y is the world's
    up; a turn about Z stands it at the path's start), a body mesh parented and skinned to
    the meta-rig's deformation bones; the bake's action on it."""
    log, read, _ = demo
    assert "target: a Rigify character as an FBX import" in log, log[-3000:]
    m = np.array(read["matrix_world"])
    scale = np.linalg.norm(m[:3, :3], axis=0)
    assert np.allclose(scale, 0.01, atol=1e-6), scale
    rotation = m[:3, :3] / scale
    assert np.allclose(rotation[:, 1], (0.0, 0.0, 1.0), atol=1e-5), rotation      # Y up: Rz . Rx(90)
    assert abs(rotation[2, 0]) < 1e-5 and abs(rotation[2, 2]) < 1e-5, rotation
    assert read["bodies"] == ["Character_Body"] and not read["hidden"], read["bodies"]
    assert read["body_vertices"] > 1000, read["body_vertices"]
    assert {"spine", "spine.006", "thigh.L", "shin.R", "foot.L", "toe.R", "upper_arm.L", "hand.R"} <= \
        set(read["groups"]), read["groups"]
    assert read["action"].endswith("_MotionMatching"), read["action"]


def test_the_demo_body_walks_with_the_baked_rig_its_soles_on_the_floor(demo):
    """Read back from the saved file: the evaluated mesh's lowest vertex on the floor
    (within 2 cm) at frames where a toe is planted (slow, within 2 cm of the height it
    stands at in the rest pose), never below it by more, and the body
    travels the path with the rig (it is no mesh left standing at the start)."""
    _, read, _ = demo
    tips, lowest = np.array(read["tips"]), np.array(read["lowest"])
    hips = np.array(read["hips"])
    fps = float(read["fps"])
    speed = np.linalg.norm(np.diff(tips[..., :2], axis=0), axis=-1) * fps
    planted = np.zeros(tips.shape[:2], bool)
    planted[1:] = (speed < PLANTED_SPEED_M_S) & (tips[1:, :, 2] < np.array(read["stand"]) + CONTACT_HEIGHT_M)
    frames = planted.any(axis=1)
    assert frames.sum() > 0.5 * len(frames), frames.sum()
    soles = lowest[frames]
    assert np.all(np.abs(soles) <= CONTACT_HEIGHT_M), np.percentile(soles, [0, 5, 50, 95, 100])
    assert lowest.min() > -CONTACT_HEIGHT_M, lowest.min()
    travelled = float(np.linalg.norm(hips[-1, :2] - hips[0, :2]))
    assert travelled > 8.0, travelled                 # the demo path is an S-curve 13 m long
    centres = np.array(read["centres"])               # the body's mean vertex at the start, middle, end
    at = [0, len(hips) // 2, len(hips) - 1]
    assert np.all(np.linalg.norm(centres[:, :2] - hips[at, :2], axis=1) < 0.15), (centres, hips[at])
    assert lowest.max() < 0.15, lowest.max()          # some foot on the floor all along the walk


def test_the_demo_preview_sheet_is_written(demo):
    log, _, sheet = demo
    assert sheet.is_file() and sheet.stat().st_size > 20_000, sheet
    assert "preview: " in log and "BLENDER_WORKBENCH" in log, log[-2000:]


def test_the_demo_character_stands_in_its_modelled_pose_on_the_floor(addon, scene):
    """bridge.staging.demo_character alone: the FBX convention leaves the world pose the
    meta-rig's (its hips at 1.01 m, toe tips 1.7 cm up), the body's soles touch the floor
    under it and reach up to the head (1.98 m), every vertex weighted to bones summing to 1,
    and the T-pose action on the rig."""
    import importlib
    import bpy
    from devkit import harness
    staging = importlib.import_module(f"{addon.__name__}.bridge.staging")     # the batch bake's own module
    rig, body = staging.demo_character(scene, "Demo")
    m = np.array(rig.matrix_world)
    assert np.allclose(m[:3, :3], [[0.01, 0, 0], [0, 0, -0.01], [0, 0.01, 0]], atol=1e-9), m
    hips = rig.matrix_world @ rig.pose.bones["spine"].head
    toe = rig.matrix_world @ rig.pose.bones["toe.L"].tail
    assert np.allclose(hips, (0.0, 0.055, 1.01), atol=2e-3) and abs(toe.z - 0.0167) < 1e-3, (hips, toe)
    assert rig.animation_data.action.name == "Demo|TPose" and body.parent == rig
    lowest = harness.read_back_mesh_lowest(body, [1])[0]
    evaluated = body.evaluated_get(bpy.context.evaluated_depsgraph_get())
    top = max((evaluated.matrix_world @ v.co).z for v in evaluated.data.vertices)
    assert abs(lowest) < 1e-3 and 1.95 < top < 2.05, (lowest, top)
    totals = np.zeros(len(body.data.vertices))
    for v in body.data.vertices:
        totals[v.index] = sum(g.weight for g in v.groups)
    assert np.allclose(totals, 1.0, atol=1e-6), (totals.min(), totals.max())
