"""Bake: Blender data in (target rig, path object, database), keys out."""

import numpy as np
import bpy

from ..core import features as feat
from ..core import matching, metrics, output
from ..core.pace_facing import PaceFacing
from ..core.pace_speed import paced_path
from ..core.path import with_arrival
from ..core.search import SearchIndex
from ..core.skeleton import Skeleton
from . import armature, paths

_indices = {}


class BakeError(ValueError):
    pass


def search_index(db):
    """The search index of a database (built once per database key)."""
    index = _indices.get(db.key)
    if index is None:
        _indices.clear()
        index = _indices[db.key] = SearchIndex(db.normalised_features, db.candidate)
    return index


def database_speed_range(db):
    """(slowest, fastest) travel speed in m/s the database covers (candidate frames' root
    speed, 5th and 99th percentiles): drawn speeds are clamped to it."""
    speed = np.linalg.norm(db.root_velocity[db.candidate], axis=1)
    return max(0.3, float(np.percentile(speed, 5))), max(0.6, float(np.percentile(speed, 99)))


def target_skeleton(ob, db):
    """The target's skeleton in the database's bone order; BakeError if bones differ."""
    if ob.type != 'ARMATURE':
        raise BakeError(f"Target '{ob.name}' is a {ob.type.lower()} object, not an armature")
    full = armature.skeleton_of(ob)
    lookup = {n: i for i, n in enumerate(full.names)}
    missing = [n for n in db.bone_names if n not in lookup]
    if missing:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        raise BakeError(f"Target '{ob.name}' lacks bones the database needs: {shown}. "
                        f"Bake onto a rig with the motion capture's skeleton (for example an imported clip)")
    index = [lookup[n] for n in db.bone_names]
    parents = np.array([db.bone_names.index(full.names[full.parents[i]]) if full.parents[i] >= 0 and
                        full.names[full.parents[i]] in db.bone_names else -1 for i in index])
    if not np.array_equal(parents, db.parents):
        bad = int(np.flatnonzero(parents != db.parents)[0])
        raise BakeError(f"Target '{ob.name}': bone '{db.bone_names[bad]}' has another parent than in the database")
    return Skeleton(list(db.bone_names), parents, full.rest[index], full.lengths[index])


def start_state(ob, scene, db, frame):
    """Root ground position (2,), heading and pose features (15,) of the rig at `frame`."""
    saved = scene.frame_current
    try:
        scene.frame_set(frame)
        world = armature.pose_world_positions(ob)
    finally:
        scene.frame_set(saved)
    names = armature.skeleton_of(ob).names
    j = {role: world[names.index(db.bone_names[i])][None] for role, i in db.roles.items()}
    root_xy, heading = feat.root_frame(j["hips"], j["left_upleg"], j["right_upleg"])
    origin = np.array([root_xy[0, 0], root_xy[0, 1], 0.0])
    pose = np.zeros(15)
    pose[feat.LEFT_FOOT_POSITION] = feat.to_local3(j["left_foot"][0] - origin, heading[0])
    pose[feat.RIGHT_FOOT_POSITION] = feat.to_local3(j["right_foot"][0] - origin, heading[0])
    return root_xy[0], float(heading[0]), pose


def match_settings(settings):
    return matching.MatchSettings(
        search_interval_s=settings.search_interval, transition_margin=settings.transition_margin,
        halflife_s=settings.inertialize_halflife, max_correction_speed=settings.max_correction_speed,
        max_correction_turn=np.radians(settings.max_correction_turn), trajectory_mode=settings.trajectory_mode,
        blend_range_s=settings.blend_range, max_duration_s=settings.max_duration)


class BakeJob:
    """One bake, in steps: prepare() validates and reads Blender data, steps() runs the
    simulation (a generator of progress fractions), finish() writes the action."""

    def __init__(self, context, db, facing=None):
        self.scene = context.scene
        self.settings = self.scene.motion_matching
        self.db = db
        self.facing = facing

    def prepare(self):
        s = self.settings
        if s.target is None:
            raise BakeError("No target: choose the armature to animate in Bake > Target")
        if s.path is None:
            raise BakeError("No path: draw one with Add Path, or choose a Grease Pencil or curve object in Path")
        self.target = s.target
        self.skeleton = target_skeleton(self.target, self.db)
        path = paths.path_from_object(s.path, s, speed_limits=database_speed_range(self.db))
        if isinstance(self.facing, PaceFacing) and s.speed_mode == 'DRAWN':
            path = paced_path(path, self.facing.network)   # untimed strokes slow before corners
        self.path = with_arrival(path)
        self.start = start_state(self.target, self.scene, self.db, s.frame_start)
        self.match_settings = match_settings(s)
        self.steps = matching.simulation_steps(self.db, search_index(self.db), self.path, self.start[0],
                                               self.start[1], self.start[2], self.match_settings, self.facing)
        self.simulation = None

    def run_steps(self, max_chunks=None):
        """Advance the simulation; returns the progress fraction, or None when done."""
        chunks = 0
        while max_chunks is None or chunks < max_chunks:
            try:
                fraction = next(self.steps)
            except StopIteration as done:
                self.simulation = done.value
                return None
            chunks += 1
        return fraction

    def evaluate(self, skip_s=1.0):
        """Assemble the pose and clean up the feet (when the setting says so), and measure
        it (core.metrics.bake_metrics, path errors after skip_s); returns (baked, figures)."""
        sim = self.simulation
        db = self.db
        world = np.array(self.target.matrix_world)
        baked = output.assemble(db, sim, self.skeleton, world, self.match_settings.halflife_s)
        if self.settings.use_foot_locking:
            from ..core import footlock
            baked = footlock.lock_feet(db, baked, self.skeleton, world)
        roles = db.roles
        toe = [roles["left_toe"], roles["right_toe"]]
        # Sliding is measured at the toe tips (the toe bones' tails), which touch the floor.
        toes = self.skeleton.tails(baked.world_rotations, baked.world_positions)[:, toe]
        self.hips_trajectory = baked.world_positions[:, roles["hips"]]
        figures = metrics.bake_metrics(self.path, baked.world_positions[:, roles["hips"]], toes,
                                       baked.world_positions, roles["hips"], sim.root_heading,
                                       len(sim.transitions), db.fps, skip_s=skip_s, progress=sim.path_s)
        figures["arrived"] = bool(sim.arrived)
        figures["capped"] = bool(sim.capped)
        return baked, figures

    def finish(self):
        """Assemble the pose, clean up the feet, write the action; returns (action, figures)."""
        from . import action_writer
        baked, figures = self.evaluate()
        db = self.db
        fps = self.scene.render.fps / self.scene.render.fps_base
        rotations, location = output.resample_channels(baked.rotations, baked.root_location, db.fps, fps)
        name = f"{self.target.name}_{self.settings.path.name}_MotionMatching"
        action = action_writer.write_action(self.target, name, db.bone_names, rotations, location,
                                            self.settings.frame_start)
        figures["keyed_frames"] = len(rotations)
        return action, figures
