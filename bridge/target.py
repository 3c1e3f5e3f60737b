# SPDX-License-Identifier: GPL-3.0-or-later
"""The rig a bake keys, as one of two strategies with one interface (`target_for`):

    CaptureTarget     a rig with the capture's own skeleton (uses_capture_skeleton),
                      keyed directly; at a uniform object scale k
                      it is matched at the capture's size and scaled back.
    RetargetedTarget  any other humanoid, through its bone map (bridge.retarget,
                      core.retarget.Retargeter): matched on the capture skeleton at the
                      capture's size (k: the legs' ratio), then transferred onto its bones.

Both give the start (start_roles, scale, start), the animation before Frame Start
(continued), the pose of a baked simulation (pose_stages, at_target_size), what is keyed
(keyed_names, switches, keyed_motion) and what the figures measure (hips_index, toe_tips).
`start_roles` is the one choice of the bones a bake starts from, for every caller.
"""

from dataclasses import replace

import numpy as np

from ..core import features as feat
from ..core import fk, footlock, inertialize, output, quat, stride_warp
from ..core.ground import scaled_about as ground_scaled_about
from ..core.errors import MotionMatchingError
from ..core.retarget import about_start, object_scale, scaled_about
from ..core.skeleton import Skeleton, skeleton_difference
from . import armature, retarget


class TargetError(MotionMatchingError):
    pass


def target_for(ob, db, scene, fps, world, bone_map=None, reference_frame=None):
    """The strategy that bakes onto object `ob` (posed in `scene` at `fps` frames per second,
    its world matrix `world` (4, 4)): a CaptureTarget for a rig with the database's own
    skeleton and no bone map set (bone_map: role -> bone, None: the one stored on `ob`),
    else a RetargetedTarget (reference_frame: its reference pose's frame, None for the
    rest pose; read from `ob` when bone_map is None)."""
    if ob.type == 'ARMATURE' and not uses_capture_skeleton(ob, db, bone_map):
        return RetargetedTarget(ob, db, scene, fps, world, bone_map, reference_frame)
    return CaptureTarget(ob, db, scene, fps, world)


def uses_capture_skeleton(ob, db, bone_map=None):
    """True when armature `ob` has the database's skeleton (its bones, parents and bone
    lengths: core.skeleton.skeleton_difference with rest=False, within
    SAME_BONE_TOLERANCE_M) and no bone map was set by hand (bone_map: role -> bone, None:
    the one stored on `ob`): the plain bake keys it directly. Another actor's skeleton
    under the same names (another capture of the same studio) is retargeted, at its own
    proportions."""
    if ob is None or ob.type != 'ARMATURE' or (retarget.stored_map(ob) if bone_map is None else bone_map):
        return False
    try:
        bones = target_skeleton(ob, db)
    except TargetError:
        return False
    return skeleton_difference(retarget.source_skeleton(db), bones, rest=False) is None


def start_roles(ob, db, scene):
    """role -> bone name of armature `ob` that a bake reads its start from (hips, upper legs,
    feet; its stored bone map)."""
    return target_for(ob, db, scene, None, np.array(ob.matrix_world)).start_roles


def character_start(ob, db, scene, frame):
    """(ground position (2,), heading in radians) of armature `ob` at `frame`, as the bake
    reads its start (start_roles, start_state)."""
    position, heading, _ = start_state(ob, scene, frame, start_roles(ob, db, scene))
    return position, heading


def start_state(ob, scene, frame, roles, fps=None, in_draw=False):
    """Root ground position (2,), heading (radians) and pose features (15,) of armature
    `ob` posed at `frame` (bridge.armature.world_heads_at; in_draw: while the viewport
    draws). roles: role -> bone name on `ob` (hips, upper legs, feet). fps: the scene's
    frames per second, for the velocities of a rig animated before `frame` (None: left 0)."""
    world, names = armature.world_heads_at(ob, scene, frame, in_draw)
    j = {role: world[names.index(bone)][None] for role, bone in roles.items()}
    root_xy, heading = feat.root_frame(j["hips"], j["left_thigh"], j["right_thigh"])
    origin = np.array([root_xy[0, 0], root_xy[0, 1], 0.0])
    pose = np.zeros(15)
    if "left_foot" in j and "right_foot" in j:
        pose[feat.LEFT_FOOT_POSITION] = feat.to_local3(j["left_foot"][0] - origin, heading[0])
        pose[feat.RIGHT_FOOT_POSITION] = feat.to_local3(j["right_foot"][0] - origin, heading[0])
        if not in_draw and fps is not None and animated_before(ob, frame):
            # Animation before the start: the bake continues its velocities (the first search
            # matches a moving pose, not a standing start).
            before, _ = armature.world_heads_at(ob, scene, frame - 1)
            for role, part in (("left_foot", feat.LEFT_FOOT_VELOCITY), ("right_foot", feat.RIGHT_FOOT_VELOCITY),
                               ("hips", feat.HIP_VELOCITY)):
                pose[part] = feat.to_local3((j[role][0] - before[names.index(roles[role])]) * fps, heading[0])
    return root_xy[0], float(heading[0]), pose


def animated_before(ob, frame):
    """True when armature `ob`'s action has keys before `frame` (a bake there continues it)."""
    action = ob.animation_data.action if ob.animation_data else None
    return action is not None and action.frame_range[0] < frame - 1e-3


class CaptureTarget:
    """A rig with the capture's own skeleton (the database's bones, parents and offsets),
    keyed directly at its object matrix. At a uniform object scale k it is matched at the
    capture's size, as a retarget by k: the path scaled by 1/k about where it stands, the
    pose scaled back by k (at_target_size)."""

    def __init__(self, ob, db, scene, fps, world):
        self.ob, self.db, self.scene, self.fps = ob, db, scene, fps
        self.world = np.asarray(world, dtype=np.float64)
        self.skeleton = target_skeleton(ob, db)
        self.scale = object_scale(self.world)
        self.start_roles = {role: db.bone_names[i] for role, i in db.roles.items()}

    def start(self, frame):
        """(ground position (2,), heading, pose features (15,) at the capture's size) at `frame`."""
        position, heading, pose = start_state(self.ob, self.scene, frame, self.start_roles, self.fps)
        return position, heading, pose / self.scale

    def capture_size_world(self, origin_xy):
        """(4, 4) the object matrix without its scale about the start origin_xy (2,): the
        capture skeleton's pose at the capture's size."""
        return np.linalg.inv(about_start(origin_xy, self.scale)) @ self.world

    def continued(self, frame, origin_xy, warnings):
        """(root-relative rotations (B, 4), angular velocities (B, 3) rad/s, root bone
        relative position (3,) and velocity (3,) m/s) of the rig at `frame` from its
        animation (frames frame - 1 and frame), in the database's bone order and root
        frame, at the capture's size (core.inertialize.inertialized_pose's start)."""
        clip = armature.read_clip(self.ob, self.scene, frame_range=(frame - 1, frame))
        grot, gpos = fk.to_world(self.capture_size_world(origin_xy),
                                 *fk.forward(clip.skeleton, clip.rotations, clip.root_location))
        index = [clip.skeleton.names.index(n) for n in self.db.bone_names]
        grot, gpos = grot[:, index], gpos[:, index]
        roles = self.db.roles
        root_xy, heading = feat.root_frame(gpos[:, roles["hips"]], gpos[:, roles["left_thigh"]],
                                           gpos[:, roles["right_thigh"]])
        unyaw = quat.inv(quat.from_angle_z(heading))
        g = quat.mul(unyaw[:, None], grot)
        origin = np.concatenate([root_xy, np.zeros((2, 1))], axis=1)
        p = quat.mul_vec(unyaw, gpos[:, 0] - origin)
        return inertialize.state_between(g, p, self.fps)

    def pose_stages(self, sim, origin_xy, continued, halflife_s, use_foot_locking, ground=None):
        """The pose of simulation `sim` as (stage name, BakedMotion at the capture's size)
        after each stage: 'pose' (core.output.assemble, from `continued`), then with foot
        locking 'foot_locking' (core.footlock.lock_feet, eased in from a continued pose, on
        `ground`, a core.ground.HeightField in world metres, when given)."""
        world = self.capture_size_world(origin_xy)
        baked = output.assemble(self.db, sim, self.skeleton, world, halflife_s, continued)
        yield "pose", baked
        if use_foot_locking:
            ease_in_s = footlock.CONTINUE_EASE_IN_S if continued is not None else 0.0
            yield "foot_locking", footlock.lock_feet(self.db, baked, self.skeleton, world, ease_in_s=ease_in_s,
                                                     ground=ground_scaled_about(ground, origin_xy, self.scale),
                                                     settings=stride_warp.foot_lock_settings(sim.stride_scale))

    def at_target_size(self, baked, origin_xy):
        """`baked` scaled from the capture's size to the rig's (by its object scale about origin_xy)."""
        if self.scale == 1.0:
            return baked
        return replace(baked, world_positions=scaled_about(baked.world_positions, origin_xy, self.scale))

    def keyed_names(self):
        """The bones the bake keys, the root (which gets the location) first."""
        return list(self.db.bone_names)

    def switches(self):
        """Custom properties held over the action: none."""
        return ()

    def hips_index(self):
        """Index of the hips in BakedMotion.world_positions."""
        return self.db.roles["hips"]

    def keyed_motion(self, rotations, location, rows, fps):
        """BakedMotion of the keyed channels (rotations (T, B, 4), root location (T, 3)) posed
        in world space at the object matrix."""
        grot, gpos = fk.to_world(self.world, *fk.forward(self.skeleton, rotations, location))
        return output.BakedMotion(fps, rotations, location, grot, gpos, rows)

    def toe_tips(self, keyed):
        """World toe tips (T, 2, 3) (left, right; the toe bones' tails, which touch the floor)."""
        tips = self.skeleton.scaled(fk.world_scale(self.world)).tails(keyed.world_rotations, keyed.world_positions)
        return tips[:, [self.db.roles["left_toe"], self.db.roles["right_toe"]]]


class RetargetedTarget:
    """Any other humanoid, through its bone map: matched on the capture skeleton in capture
    space (the path scaled by 1/k about where it stands, k the legs' ratio), the bake then
    transferred onto its keyed bones (bridge.retarget.transfer, its feet planted there)."""

    def __init__(self, ob, db, scene, fps, world, bone_map=None, reference_frame=None):
        self.ob, self.db, self.scene, self.fps = ob, db, scene, fps
        self.retargeter = retarget.retargeter(ob, db, scene, bone_map, reference_frame, world)
        self.skeleton = retarget.source_skeleton(db)
        self.scale = self.retargeter.scale
        self.start_roles = retarget.start_roles(self.retargeter)

    def start(self, frame):
        """(ground position (2,), heading, pose features (15,) at the capture's size) at `frame`."""
        position, heading, pose = start_state(self.ob, self.scene, frame, self.start_roles, self.fps)
        return position, heading, pose / self.scale

    def continued(self, frame, origin_xy, warnings):
        """The keyed channels' pose and velocities at `frame` (bridge.retarget.continue_from),
        or None with a warning appended when the animation is not on what the bake keys."""
        unkeyed = retarget.unkeyed_before(self.retargeter, self.ob, self.scene, frame)
        if unkeyed:
            shown = ", ".join(unkeyed[:4]) + (f" and {len(unkeyed) - 4} more" if len(unkeyed) > 4 else "")
            warnings.append(f"'{self.ob.name}' is animated before Frame Start, but not on what the "
                            f"bake keys ({shown}): the bake starts from a standing start, not from its pose")
            return None
        return retarget.continue_from(self.retargeter, self.ob, self.scene, frame, self.fps)

    def pose_stages(self, sim, origin_xy, continued, halflife_s, use_foot_locking, ground=None):
        """The pose of simulation `sim` as (stage name, BakedMotion) after each stage: 'pose'
        (core.output.assemble on the capture skeleton in capture space), 'retarget' (the
        transfer onto the target, from `continued`, its feet planted with foot locking, on
        `ground`, a core.ground.HeightField in world metres, when given)."""
        baked = output.assemble(self.db, sim, self.skeleton, np.eye(4), halflife_s)
        yield "pose", baked
        lock = stride_warp.foot_lock_settings(sim.stride_scale)
        if ground is None or not use_foot_locking:
            yield "retarget", retarget.transfer(self.retargeter, self.db, baked, origin_xy, use_foot_locking,
                                                continued, halflife_s, lock_settings=lock)
            return
        moved = retarget.transfer(self.retargeter, self.db, baked, origin_xy, False, continued, halflife_s)
        ease_in_s = footlock.CONTINUE_EASE_IN_S if continued is not None else 0.0
        yield "retarget", self.retargeter.plant_feet(moved, self.db, ease_in_s=ease_in_s, ground=ground,
                                                     settings=lock)

    def at_target_size(self, baked, origin_xy):
        """`baked` as it is: the transfer posed it at the target's size."""
        return baked

    def keyed_names(self):
        """The target bones the bake keys, the hips (which gets the location) first."""
        return retarget.keyed_names(self.retargeter)

    def switches(self):
        """Custom properties held over the action (FK switches of a Rigify rig)."""
        return retarget.switches(self.ob)

    def hips_index(self):
        """Index of the target's hips in a transferred BakedMotion.world_positions."""
        return 0

    def keyed_motion(self, rotations, location, rows, fps):
        """BakedMotion of the keyed channels posed on the target in world space."""
        return self.retargeter.posed(rotations, location, rows, fps)

    def toe_tips(self, keyed):
        """World toe tips (T, 2, 3) of the target (left, right)."""
        return retarget.toe_tips(self.retargeter, keyed)


def target_skeleton(ob, db):
    """The target's skeleton in the database's bone order; TargetError if bones differ."""
    if ob.type != 'ARMATURE':
        raise TargetError(f"Target '{ob.name}' is a {ob.type.lower()} object, not an armature")
    full = armature.skeleton_of(ob)
    lookup = {n: i for i, n in enumerate(full.names)}
    missing = [n for n in db.bone_names if n not in lookup]
    if missing:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        raise TargetError(f"Target '{ob.name}' lacks bones the database needs: {shown}. "
                          f"Bake onto a rig with the motion capture's skeleton (for example an imported clip)")
    index = [lookup[n] for n in db.bone_names]
    parents = np.array([db.bone_names.index(full.names[full.parents[i]]) if full.parents[i] >= 0 and
                        full.names[full.parents[i]] in db.bone_names else -1 for i in index])
    if not np.array_equal(parents, db.parents):
        bad = int(np.flatnonzero(parents != db.parents)[0])
        raise TargetError(f"Target '{ob.name}': bone '{db.bone_names[bad]}' has another parent than in the database")
    return Skeleton(list(db.bone_names), parents, full.rest[index], full.lengths[index])
