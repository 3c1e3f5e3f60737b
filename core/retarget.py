"""Retargeting: the motion matched on the capture skeleton, transferred onto another
humanoid's own bones (pure numpy).

The bone map is one bone per body role (core.body_map.BODY_ROLES); the spine is the
chain of bones from the hips up to the chest, the neck the chain from the chest up to the
head, of any length on either side (rotation is spread along chains of different length).

Transfer, per mapped bone, in world space (after the offsets of Unreal's IK Retargeter
and of Auto-Rig Pro's remap, written here from the idea, not their code):
    target_world(t) = D(t) . A . Y . target_reference
where D(t) = source_world(t) . source_reference^-1 is the source bone's rotation away
from its reference pose, Y turns the target's reference about the vertical so it faces
where the source's faces, and A (limbs only) turns the target bone's reference direction
onto the source bone's, so a T-pose rig follows an A-pose capture (twist is kept as the
target's reference has it). The hips, spine, neck and head have no A: their references
must be the same pose. The target's is its rest pose unless another is given (a frame of
the target); the source's is whichever of the capture's poses (capture_references: its
rest, and its standing pose) holds its torso as the target's does (closest_reference).
An upright rig (Rigify, Mixamo, Unreal) is so matched against the capture standing: the
ACCAD files' rest bends the spine about 60 degrees forward, and against it an upright
rig's torso would bend back by as much; a copy of the capture's own skeleton against its
rest.

Proportions: the scale k = target leg length / source leg length. The path is matched
in capture space (scaled by 1/k about the start), and hips translation and root motion
come back scaled by k about the start, so the drawn path and speed stay in world metres.
Feet are then solved on the target's own legs by core.footlock.lock_feet: toe tips
locked while in contact and at the capture's toe height (scaled; moved so that where the
captured stand's toes touch its floor, the target's touch where its reference pose has
them), two-bone IK on the target's thigh, shin and foot.
"""

from dataclasses import dataclass, is_dataclass, replace

import numpy as np

from . import fk, ik, quat
from .body_map import BODY_ROLES, MIN_BONE_M, SIDES, RetargetError, chain_between
from .footlock import lock_feet, stand_toe_height_m
from .inertialize import continued_channels
from .output import BakedMotion
from .skeleton import Skeleton

STANDS_ON_FLOOR_BELOW_M = 0.03   # a reference pose with its toe tips higher above z = 0 does not stand
                                 # on the floor (a capture's rest pose: toe tips 4-6 cm up, feet tilted)


def global_pose(skeleton, rotations=None, root_location=None):
    """Armature-space rotations (B, 4) and heads (B, 3) of one pose (rest when None)."""
    b = skeleton.bone_count
    rot = quat.identity((1, b)) if rotations is None else rotations[None]
    loc = np.zeros((1, 3)) if root_location is None else root_location[None]
    grot, gpos = fk.forward(skeleton, rot, loc)
    return grot[0], gpos[0]


def _keyed_skeleton(target, keyed):
    """The keyed bones of `target` as a skeleton of their own, each parented to its nearest
    keyed ancestor: with the bones between at rest relative to their parents (they are
    never keyed), its forward kinematics is the target's."""
    where = {bone: k for k, bone in enumerate(keyed)}
    parents = []
    for bone in keyed:
        p = target.parents[bone]
        while p >= 0 and p not in where:
            p = target.parents[p]
        parents.append(where.get(p, -1))
    lengths = target.lengths[keyed] if target.lengths is not None else None
    return Skeleton([target.names[i] for i in keyed], np.array(parents), target.rest[keyed], lengths)


def _facing(heads, left_thigh, right_thigh):
    across = heads[right_thigh] - heads[left_thigh]
    return float(np.arctan2(across[0], -across[1]))


@dataclass
class _Rig:
    skeleton: object
    index: dict          # role -> bone index
    spine: list          # bone indices hips (excluded) .. chest (included)
    neck: list           # chest (excluded) .. head (excluded)


def _rig(skeleton, index):
    spine = chain_between(skeleton.parents, index["chest"], index["hips"]) if "chest" in index else []
    neck = chain_between(skeleton.parents, index["head"], index["chest"])[:-1] \
        if "chest" in index and "head" in index else []
    return _Rig(skeleton, index, spine or [], neck or [])


def _next_head(rig, role, heads, rot):
    """Unit reference direction (3,) of a role's bone: to the next role's head, else its y axis."""
    nxt = {"clavicle": "upperarm", "upperarm": "forearm", "forearm": "hand", "thigh": "shin", "shin": "foot",
           "foot": "toe"}
    part = role.split("_", 1)[1]
    i = rig.index[role]
    child = f"{role.split('_')[0]}_{nxt[part]}" if part in nxt else None
    if child in rig.index:
        d = heads[rig.index[child]] - heads[i]
        if np.linalg.norm(d) > MIN_BONE_M:
            return d / np.linalg.norm(d)
    return quat.mul_vec(rot[i], np.array([0.0, 1.0, 0.0]))


def torso_up(rig, heads):
    """Unit vector (3,) from the hips' head to the head's (else the chest's) in a pose of
    heads (B, 3)."""
    top = rig.index.get("head", rig.index.get("chest"))
    if top is None:
        return np.array([0.0, 0.0, 1.0])
    up = heads[top] - heads[rig.index["hips"]]
    return up / max(np.linalg.norm(up), 1e-12)


def closest_reference(rig, candidates, target_up):
    """The pose (rotations (B, 4), heads (B, 3)) among candidates whose torso (torso_up)
    leans from the vertical (+z) as much as target_up (3,) does."""
    tilt = np.arccos(np.clip(target_up[2], -1.0, 1.0))
    return min(candidates, key=lambda pose: abs(np.arccos(np.clip(torso_up(rig, pose[1])[2], -1.0, 1.0)) - tilt))


def standing_row(db):
    """The database row in the middle of its longest standing run (core.gait.STAND frames
    within one clip), or None when no frame stands."""
    from .gait import STAND
    best, where = 0, None
    for c in range(len(db.clip_names)):
        lo, hi = int(db.clip_starts[c]), int(db.clip_starts[c + 1])
        standing = np.concatenate([[False], db.gait[lo:hi] == STAND, [False]])
        edges = np.flatnonzero(standing[1:] != standing[:-1]).reshape(-1, 2)
        for a, b in edges:
            if b - a > best:
                best, where = b - a, lo + (a + b) // 2
    return where


def capture_references(db, skeleton):
    """The capture's candidate reference poses on `skeleton` (its own, the database's), as
    (rotations (B, 4), heads (B, 3)) in capture space: its rest, and its standing pose
    (standing_row) when it has one (see closest_reference)."""
    from .output import rows_world_pose
    poses = [global_pose(skeleton)]
    row = standing_row(db)
    if row is not None:
        rot, pos = rows_world_pose(db, np.array([row]), skeleton)
        poses.append((rot[0], pos[0]))
    return tuple(poses)


def leg_length(rig, heads):
    """Mean of both legs' thigh-to-shin-to-foot head distances, metres."""
    total = 0.0
    for side in SIDES:
        t, s, f = (heads[rig.index[f"{side}_{p}"]] for p in ("thigh", "shin", "foot"))
        total += np.linalg.norm(s - t) + np.linalg.norm(f - s)
    return total / 2.0


class Retargeter:
    """Transfer from a source skeleton (the database's) onto a target skeleton.

    source, target: core.skeleton.Skeleton (armature space); source_index, target_index:
    role -> bone index (check_body_map). source_references: candidate reference poses of
    the source, each armature-space (rotations (B, 4), heads (B, 3)) (capture_references;
    None: its rest), of which the one closest to the target's is used (closest_reference);
    target_reference: the target's (None: rest). target_world: the target object's
    matrix_world (4, 4).
    """

    def __init__(self, source, source_index, target, target_index, target_world, source_references=None,
                 target_reference=None):
        self.source = _rig(source, source_index)
        self.target = _rig(target, target_index)
        m = np.asarray(target_world, dtype=np.float64)
        self.world = m
        self.object_scale = float(np.cbrt(np.linalg.det(m[:3, :3])))
        self.object_rot = quat.from_matrix(m[:3, :3] / self.object_scale)
        t_rot, t_pos = target_reference if target_reference is not None else global_pose(target)
        self.reference_toe_height = self._toe_tip_heights(target, target_index, t_rot, t_pos, m)
        # The target's reference in world space, then turned to face where the source faces.
        t_rot = quat.mul(self.object_rot, t_rot)
        t_pos = t_pos @ m[:3, :3].T + m[:3, 3]
        s_rot, s_pos = closest_reference(self.source, source_references or (global_pose(source),),
                                         torso_up(self.target, t_pos))
        yaw = _facing(s_pos, source_index["left_thigh"], source_index["right_thigh"]) - \
            _facing(t_pos, target_index["left_thigh"], target_index["right_thigh"])
        y = quat.from_angle_z(yaw)
        t_rot = quat.mul(y, t_rot)
        t_pos = quat.mul_vec(y, t_pos)
        self.scale = leg_length(self.target, t_pos) / leg_length(self.source, s_pos)
        self.source_ref_inv = quat.inv(s_rot)
        # Per target bone: (source bones, weights) whose reference deltas it follows, and its offset.
        self.pairs = []        # (target bone, source bone a, source bone b, weight of b, offset (4,))
        src, tgt = self.source.index, self.target.index
        for role in BODY_ROLES:
            if role in ("chest", "head") or role not in tgt or role not in src:
                continue
            i, j = tgt[role], src[role]
            if role == "hips":
                offset = t_rot[i]
            else:
                align = ik.minimal_rotation(_next_head(self.target, role, t_pos, t_rot),
                                            _next_head(self.source, role, s_pos, s_rot))
                offset = quat.mul(align, t_rot[i])
            self.pairs.append((i, j, j, 0.0, offset))
        self._spread(self.target.spine, [src["hips"]] + self.source.spine, t_rot)
        if "head" in tgt and "head" in src and "chest" in src:
            if self.target.neck and self.source.neck:
                self._spread(self.target.neck, [self.source.spine[-1]] + self.source.neck, t_rot)
            self.pairs.append((tgt["head"], src["head"], src["head"], 0.0, t_rot[tgt["head"]]))
        self.pairs.sort(key=lambda p: p[0])
        self.keyed = [p[0] for p in self.pairs]          # target bones that get keys, hips first
        if self.keyed[0] != tgt["hips"]:
            raise RetargetError("Every mapped bone must be below the hips: fix the Bone Map")
        self.skeleton = _keyed_skeleton(target, self.keyed)
        self.local_rest = fk.rest_locals(self.skeleton)
        where = {bone: k for k, bone in enumerate(self.keyed)}
        self.reduced_roles = {"hips": 0}
        for side in SIDES:
            foot = where[tgt[f"{side}_foot"]]
            self.reduced_roles.update({f"{side}_thigh": where[tgt[f"{side}_thigh"]], f"{side}_foot": foot,
                                       f"{side}_toe": where.get(tgt.get(f"{side}_toe"), foot)})
        # Pelvis centres (between the thighs) relative to the hips head, in reference.
        self.source_pelvis = 0.5 * (s_pos[src["left_thigh"]] + s_pos[src["right_thigh"]]) - s_pos[src["hips"]]
        self.target_pelvis = 0.5 * (t_pos[tgt["left_thigh"]] + t_pos[tgt["right_thigh"]]) - t_pos[tgt["hips"]]
        self.source_hips_ref_rot = s_rot[src["hips"]]

    @staticmethod
    def _toe_tip_heights(rig, index, rot, heads, world):
        """(2,) world heights (m) of the toe tips (left, right; the foot's tail without a toe)
        of skeleton `rig` in a reference pose: armature-space rotations rot (B, 4) and heads
        (B, 3), placed by `world` (4, 4)."""
        out = []
        for side in SIDES:
            bone = index.get(f"{side}_toe", index[f"{side}_foot"])
            tip = rig.tail(bone, rot[bone], heads[bone])
            out.append(float(tip @ np.asarray(world)[2, :3] + world[2, 3]))
        return np.array(out)

    def _spread(self, target_chain, source_chain, t_rot):
        """Target chain bones follow the source chain (its first entry the bone below the
        chain) at the same fraction of its length, slerping between neighbours."""
        n = len(source_chain) - 1
        m = len(target_chain)
        for k, bone in enumerate(target_chain):
            u = (k + 1) * n / m
            a = min(int(np.floor(u)), n)
            b = min(a + 1, n)
            self.pairs.append((bone, source_chain[a], source_chain[b], u - a, t_rot[bone]))

    def world_rotations(self, source_rot):
        """World rotations (T, K, 4) of the keyed target bones from source world rotations (T, Bs, 4)."""
        out = np.empty((len(source_rot), len(self.pairs), 4))
        for k, (_, a, b, w, offset) in enumerate(self.pairs):
            delta = quat.mul(source_rot[:, a], self.source_ref_inv[a])
            if w > 0.0:
                delta = quat.slerp(delta, quat.mul(source_rot[:, b], self.source_ref_inv[b]), w)
            out[:, k] = quat.mul(delta, offset)
        return out

    def to_world_space(self, positions, origin_xy):
        """Capture-space positions (..., 3) -> world: scaled by k about (origin, floor z = 0)."""
        return scaled_about(positions, origin_xy, self.scale)

    def transfer(self, source_rot, source_pos, origin_xy, rows=None, fps=30.0):
        """BakedMotion on the keyed target bones (self.skeleton: hips first): pose-bone
        rotations (T, K, 4), hips location (T, 3), world rotations and heads. source_rot,
        source_pos: the source's world rotations (T, Bs, 4) and heads (T, Bs, 3) in capture
        space; origin_xy: where the character started (the capture space's scaling centre)."""
        src = self.source.index
        world_rot = self.world_rotations(source_rot)
        src_hips_delta = quat.mul(source_rot[:, src["hips"]], quat.inv(self.source_hips_ref_rot))
        pelvis = self.to_world_space(source_pos[:, src["hips"]] + quat.mul_vec(src_hips_delta, self.source_pelvis),
                                     origin_xy)
        hips_world = pelvis - quat.mul_vec(src_hips_delta, self.target_pelvis)
        # World -> armature space, then pose-bone channels on the keyed bones alone (the
        # bones between them stay at rest relative to their parents: never keyed).
        arm_rot = quat.mul(quat.inv(self.object_rot), world_rot)
        inv_m = np.linalg.inv(self.world)
        hips_arm = hips_world @ inv_m[:3, :3].T + inv_m[:3, 3]
        rotations, location = fk.inverse(self.skeleton, arm_rot, hips_arm, self.local_rest)
        rotations = quat.unroll(quat.normalize(rotations), axis=0)
        rows = np.zeros(len(rotations), int) if rows is None else rows
        return self.posed(rotations, location, rows, fps)

    def posed(self, rotations, location, rows, fps):
        """BakedMotion of pose-bone rotations (T, K, 4) and hips location (T, 3) on the keyed
        bones, their world rotations and heads by forward kinematics."""
        grot, gpos = fk.to_world(self.world, *fk.forward(self.skeleton, rotations, location, self.local_rest))
        return BakedMotion(fps, rotations, location, grot, gpos, rows)

    def continued(self, baked, start, halflife_s):
        """BakedMotion `baked` (transfer's) starting from `start`: the keyed bones' channels
        where the target's animation before the bake leaves off (rotations (K, 4), angular
        velocities (K, 3) rad/s, hips location (3,) and velocity (3,) per second;
        core.inertialize.continued_channels, with the bake's halflife_s)."""
        rotations, location = continued_channels(baked.rotations, baked.root_location, start, baked.fps, halflife_s)
        return self.posed(rotations, location, baked.rows, baked.fps)

    def plant_feet(self, baked, db, ease_in_s=0.0, ground=None, settings=None):
        """The target's legs re-solved by core.footlock.lock_feet (two-bone IK on its thigh,
        shin and foot), with the database `db` (a core.database.Database, or anything with
        roles, contacts and toe_height (N, 2)) the bake played: toe tips in contact stay
        where they landed, every toe tip at the capture's toe height scaled by k; feet
        keep their world rotation. ease_in_s, ground, settings: lock_feet's (a bake
        continuing an animation; a core.ground.HeightField to stand on; a FootLockSettings)."""
        toe_height = np.asarray(db.toe_height) * self.scale
        stand = stand_toe_height_m(db) if all(hasattr(db, n) for n in ("clip_starts", "clip_names", "gait")) \
            else None
        reference = self.reference_toe_height
        if stand is not None and np.all((reference >= 0.0) & (reference <= STANDS_ON_FLOOR_BELOW_M)):
            # The contact height from the data: a rig whose reference pose stands on the floor
            # (toe tips just above z = 0; Rigify's toe bones end 1.7 cm above its soles, the
            # capture's 0.3 cm) stands with its toe tips there where the captured stand
            # stands with its own `stand` above its floor; every toe height moves with it.
            toe_height = toe_height + (reference - stand * self.scale)[None, :]
        changes = dict(roles=self.reduced_roles, toe_height=toe_height)
        legs = replace(db, **changes) if is_dataclass(db) else _LegData(contacts=db.contacts, **changes)
        return lock_feet(legs, baked, self.skeleton, self.world, ease_in_s=ease_in_s, ground=ground,
                         settings=settings)

    def toe_tips(self, baked):
        """World toe tips (T, 2, 3) (left, right) of a BakedMotion on self.skeleton."""
        tips = self.skeleton.scaled(self.object_scale).tails(baked.world_rotations, baked.world_positions)
        return tips[:, [self.reduced_roles["left_toe"], self.reduced_roles["right_toe"]]]


@dataclass
class _LegData:
    """What core.footlock.lock_feet reads of a database, for the target's legs."""
    roles: dict
    contacts: np.ndarray
    toe_height: np.ndarray


def scaled_about(positions, origin_xy, scale):
    """Positions (..., 3) scaled by `scale` about the ground point origin_xy (2,) (floor z = 0)."""
    out = np.asarray(positions, dtype=np.float64) * scale
    out[..., :2] += np.asarray(origin_xy, dtype=np.float64)[:2] * (1.0 - scale)
    return out


def about_start(position_xy, scale):
    """(4, 4) world matrix of the scaling by `scale` about the ground point position_xy (2,)
    (scaled_about as a matrix)."""
    m = np.diag([scale, scale, scale, 1.0])
    m[:2, 3] = np.asarray(position_xy, dtype=np.float64)[:2] * (1.0 - scale)
    return m


def object_scale(world):
    """The uniform scale of an object of world matrix `world` (4, 4) (a bake refuses any
    other); exactly 1.0 within 1e-6."""
    scale = float(np.cbrt(np.linalg.det(np.array(world)[:3, :3])))
    return 1.0 if abs(scale - 1.0) < 1e-6 else scale


def path_in_capture_space(path, origin_xy, scale):
    """A core.path.Path scaled by 1/scale about origin_xy (positions, arc lengths, speeds,
    where its drawing paused; the pauses keep their seconds)."""
    if abs(scale - 1.0) < 1e-12:
        return path
    o = np.asarray(origin_xy, dtype=np.float64)
    return replace(path, points=o + (path.points - o) / scale, arclength=path.arclength / scale,
                   speed=path.speed / scale, length=path.length / scale,
                   pauses=tuple((s / scale, seconds) for s, seconds in path.pauses))
