"""Motion matching along a drawn path: the simulation loop.

Each step plays the next database frame and moves the character's root by the frame's
root motion. Every search interval (and at once when the path's demand changes sharply
or the clip ends) it builds the query (the current frame's pose features plus the future
trajectory from the path), searches, and jumps when the best candidate beats continuing
by a margin. The result is the sequence of database rows and root transforms; the pose
itself (with inertialized transitions) is assembled afterwards by `core.inertialize`.
"""

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import defaults
from . import features as feat
from . import gait
from . import stride_warp
from . import variation
from .errors import MotionMatchingError
from .path import nearest_forward
from .spring import decay_spring_damper_exact
from .trajectory import future_trajectory


class MatchingError(MotionMatchingError):
    pass


END_FACING_TOLERANCE_RAD = np.radians(10.0)   # the end pose has turned to end_facing_rad within this


@dataclass(frozen=True)
class MatchSettings:
    """The matcher's tunables; the user-facing ones default to core.defaults."""
    search_interval_s: float = defaults.SEARCH_INTERVAL_S
    transition_margin: float = defaults.TRANSITION_MARGIN
    halflife_s: float = defaults.HALFLIFE_S
    max_correction_speed_m_s: float = defaults.MAX_CORRECTION_SPEED_M_S
    max_correction_turn_rad_s: float = defaults.MAX_CORRECTION_TURN_RAD_S
    correction_rate_per_s: float = 1.5    # how fast corrections act (proportional gain)
    trajectory_mode: str = defaults.REJOIN
    blend_range_s: float = defaults.BLEND_RANGE_S
    max_duration_s: float = defaults.MAX_DURATION_S   # 0: automatic_max_duration_s
    # The automatic cap: the longer of the path's own duration (its speed profile) and its
    # length at the database's slowest walk, times 1 + max_duration_margin, plus
    # max_duration_extra_s (a stall recovery or an off-path start takes time too).
    max_duration_margin: float = 0.25
    max_duration_extra_s: float = 10.0
    # Costs added to a frame's matching cost (normalised feature units): a frame whose gait
    # (core.gait, db.gait) is not the one the path's speed asks for, and a frame played in
    # the last repetition_window_s (Unreal's pose history: a straight walk varies its strides).
    gait_cost: float = defaults.GAIT_COST
    repetition_cost: float = defaults.REPETITION_COST
    repetition_window_s: float = defaults.REPETITION_WINDOW_S
    # A frame played this many times in the repetition window is left out of the search
    # (and is not continued) while the path asks for motion: where every alternative
    # costs more than the repetition cost, a cycle of a few snippets would replay (the
    # circle's turning clips), not only replay once.
    max_plays_in_window: int = 2
    progress_window_m: float = 2.0
    exclude_s: float = 0.25               # never jump within this of the current frame
    demand_turn_rad: float = np.radians(30.0)  # path turn since the last search forcing a search
    demand_speed_ratio: float = 0.3       # relative speed change forcing a search
    arrival_radius_m: float = 0.5
    settle_s: float = 0.6                 # still this long at the end: the bake ends
    arrival_timeout_s: float = 5.0        # after the future reached the end, stop at the latest
    # Stall: under stall_progress_m of progress along the path in stall_window_s while the
    # path asks for motion (desired speed above stall_min_speed_m_s, its end not in the
    # future) means the search is cycling (at a sharp corner, between the pivot frames of
    # turn clips). Then a forced jump leaves out the clips played in the window, and they
    # stay out of every search for stall_ban_s.
    stall_window_s: float = 3.0
    stall_progress_m: float = 0.2
    stall_min_speed_m_s: float = 0.2
    stall_ban_s: float = 2.0
    # A jump that would move a planted foot (db.contacts of the frame now playing) by more
    # than plant_shift_m relative to the root waits for the next frame's search, for at most
    # plant_wait_s: the clip switch comes when the foot lifts, not while it stands. Walking
    # only (the path asks for a walk and a walk plays): a run's plants are short, and
    # delaying its jumps made pops (run_20m, slow_then_fast's stop).
    plant_shift_m: float = 0.05
    plant_wait_s: float = 0.0             # off: foot locking holds planted toes (core.footlock), and the
                                          # delayed jumps made pops
    # follow_clock: the future (and the speed the gait cost reads) starts where the path's
    # own timing is at the current time, not where the character is (timing marks and
    # holds, core.marks): a late character catches up and a hold ends on time. A path with
    # pauses in its drawing (core.path Path.pauses, holds too) is always followed so.
    follow_clock: bool = False
    # end_facing_rad: the world facing the end pose turns to (the last mark's), None: the
    # heading it arrives with.
    end_facing_rad: Optional[float] = None
    # tag_segments: ((from_m, to_m, tag), ...) along the path where a gait mark asks for
    # clips with that tag (core.marks.gait_segments); a frame of a clip without it costs
    # tag_cost more there (a bias, so that the gait changes through natural transitions).
    tag_segments: tuple = ()
    tag_cost: float = 4.0
    # correction_segments: ((from_m, to_m, factor), ...) along the path where the pull
    # toward the path (its rate and its speed limit) is `factor` times stronger: facing a
    # target (core.marks.directed) the sidestep and backward clips drift off a straight line.
    correction_segments: tuple = ()
    # stride_warp: the root motion of the clip playing scaled toward the speed the path asks
    # for, and to rest at the end (core.stride_warp; foot locking plants the changed
    # strides). 'AUTO': for a library without stopping motion (core.stride_warp.has_stops),
    # one of locomotion takes alone (Bandai Namco's), whose few turning walks are slower than
    # the drawn speed and which cannot stop at the end; a library that stops (the bundled
    # ACCAD clips) keeps its drawn speeds itself and plays as captured. 'ON', 'OFF'.
    stride_warp: str = 'AUTO'
    # variation_seed: the performer's seed (core.variation): a small seeded cost per clip and
    # phase added to the dense row costs, so that characters on similar paths prefer
    # different frames. 0: none (a single bake).
    variation_seed: int = 0


@dataclass
class Simulation:
    """The baked sequence, one entry per database frame (fps)."""
    fps: float
    rows: np.ndarray            # (T,) database rows played
    root_position: np.ndarray   # (T, 2) world ground position of the root
    root_heading: np.ndarray    # (T,) radians
    path_s: np.ndarray          # (T,) progress along the path, metres
    transitions: list = field(default_factory=list)  # frames where a jump happened
    arrived: bool = False
    capped: bool = False
    max_duration_s: float = 0.0  # the cap the bake ran under (seconds)
    end_reason: str = ""         # 'arrived', 'cap', 'walked_past_end', 'arrival_timeout' (stopped away from the end)
    search_count: int = 0
    stride_scale: np.ndarray = None   # (T,) the root motion's stride scale per frame (core.stride_warp)
    stall_recoveries: int = 0   # forced jumps out of a stall (MatchSettings.stall_window_s)
    queries: list = field(default_factory=list)   # record=True: (normalised query, exclude ranges) per search
    futures: list = field(default_factory=list)   # record=True: one dict per future trajectory built


class FacingModel:
    """Hook for the future facing (direction_mode): the default is the path tangent.

    `update` is called every frame with the root's state; `directions` may replace the
    Future's world facing directions (K, 2).
    """

    def reset(self, position, heading):
        pass

    def update(self, position, heading, velocity_world, dt):
        pass

    def directions(self, future, position, heading):
        return future.directions

    def details(self, future):
        """What the model saw or predicted for `future`, for recording (benchmarks)."""
        return {}


def build_query(db, row, future, position, heading):
    """Raw 27-feature query: the pose part of frame `row`, the trajectory from `future`."""
    query = db.features[row].copy()
    local_positions = feat.to_local(future.positions - position, heading)
    local_directions = feat.to_local(future.directions, heading)
    query[feat.TRAJECTORY_POSITIONS] = local_positions.ravel()
    query[feat.TRAJECTORY_DIRECTIONS] = local_directions.ravel()
    return query


def root_motion(db, row):
    """(3,) root-local velocity (x, y m/s) and turn rate (rad/s) of database frame `row`."""
    return np.array([db.root_velocity[row, 0], db.root_velocity[row, 1], db.root_angular_velocity[row]])


def slowest_walk_m_s(db, percentile=25.0, floor_m_s=0.3):
    """The database's slowest walking speed (m/s): a low percentile of the root speed of its
    walking candidate frames (core.gait; lower ones are the starts, stops and turns on the
    spot), at least floor_m_s; floor_m_s without any."""
    walking = db.candidate & (np.asarray(db.gait) == gait.WALK)
    if not np.any(walking):
        return floor_m_s
    return max(floor_m_s, float(np.percentile(np.linalg.norm(db.root_velocity[walking], axis=1), percentile)))


def automatic_max_duration_s(path, db, settings=None):
    """The cap (seconds) on a bake along `path` when none is set: the longer of the path's
    duration at its own speeds and its length at the database's slowest walk, with the
    settings' margin (MatchSettings.max_duration_margin, max_duration_extra_s)."""
    settings = settings or MatchSettings()
    duration_s = max(float(path.time_at(path.length)), path.length / slowest_walk_m_s(db))
    return duration_s * (1.0 + settings.max_duration_margin) + settings.max_duration_extra_s


def simulate(db, index, path, start_position, start_heading, start_pose=None, settings=None, facing=None):
    """Run motion matching along `path` to the end; returns a Simulation (see simulation_steps)."""
    steps = simulation_steps(db, index, path, start_position, start_heading, start_pose, settings, facing)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def simulation_steps(db, index, path, start_position, start_heading, start_pose=None, settings=None,
                     facing=None, chunk_frames=30, record=False):
    """Motion matching along `path` (core.path.Path) as a generator (a Matcher stepped to the end).

    db: core.database.Database; index: core.search.SearchIndex over db.normalised_features.
    start_position (2,) metres, start_heading radians: where the character stands.
    start_pose: optional (15,) pose features of the starting pose (feet and hip velocity).
    Yields the fraction of the path done every `chunk_frames` frames (so a modal operator
    can show progress and cancel); returns the Simulation at db.fps. record: keep every
    search's query and every future trajectory in the Simulation (queries, futures).
    """
    matcher = Matcher(db, index, path, start_position, start_heading, start_pose, settings, facing, record)
    while matcher.step():
        if matcher.frame % chunk_frames == 0:
            yield matcher.fraction_done()
    return matcher.simulation()


class Matcher:
    """Motion matching along `path`, one database frame per `step()`.

    Each step records the frame playing, moves the root by its root motion (the velocity
    change of the last jump smoothed out, _play_root_motion), pulls it toward the path
    (_correct_toward_path), picks the next row (the next frame, or a search's better
    candidate: _search, _transition), watches for a stall (_stalled) and for the end
    (_arrival). Arguments as simulation_steps'; the first search runs on construction
    (MatchingError when no frame can start).
    """

    def __init__(self, db, index, path, start_position, start_heading, start_pose=None, settings=None,
                 facing=None, record=False):
        self.db, self.index, self.path, self.record = db, index, path, record
        self.settings = settings = settings or MatchSettings()
        self.facing = facing or FacingModel()
        self.fps = fps = db.fps
        self.dt = 1.0 / fps
        self.max_duration_s = settings.max_duration_s if settings.max_duration_s > 0 else \
            automatic_max_duration_s(path, db, settings)
        self.max_frames = int(self.max_duration_s * fps)
        self.search_frames = max(1, int(round(settings.search_interval_s * fps)))
        self.exclude_frames = max(self.search_frames, int(round(settings.exclude_s * fps)))
        self.norm = db.normalised_features
        self._prepare_costs()

        self.position = np.array(start_position, dtype=np.float64)[:2]
        self.heading = float(start_heading)
        self.facing.reset(self.position, self.heading)
        self.s = nearest_forward(path, self.position, 0.0, max(settings.progress_window_m, 3.0))
        self.queries, self.futures = [], []
        self.follow_clock = settings.follow_clock or bool(path.pauses)
        self.wait_frames = int(round(settings.plant_wait_s * fps))
        self.waited = 0

        self.rows, self.positions, self.headings, self.progress_s, self.transitions = [], [], [], [], []
        self.future = self._make_future()
        self.row = self._first_row(start_pose)

        self.vel_offset = np.zeros(3)       # inertialized root velocity (x, y local m/s; turn rad/s)
        self.vel_offset_v = np.zeros(3)
        self.warp = stride_warp.StrideWarp(self.dt)
        self.library_stops = stride_warp.has_stops(db)
        self.warping = settings.stride_warp == 'ON' or (settings.stride_warp == 'AUTO' and not self.library_stops)
        self.stride_scales = []
        self.timer = self.search_frames
        self.last_tangent = path.tangent_at(self.s)
        self.last_speed = path.speed_at(self.s)
        self.still_s = 0.0
        self.arrival_s = 0.0
        self.arrived = self.capped = False
        self.end_reason = 'cap'
        self.searches = 1
        self.stall_frames = max(1, int(round(settings.stall_window_s * fps)))
        self.ban_frames = int(round(settings.stall_ban_s * fps))
        self.progress_frame, self.progress_mark_s = 0, self.s   # last frame progress was made (or none asked)
        self.banned, self.ban_until = (), -1                     # clip row ranges left out of searches, until frame
        self.recoveries = 0
        self.end = path.position_at(path.length)
        self.end_tangent = path.tangent_at(path.length)
        self.played = np.zeros(max(self.max_frames, 1), np.int64)   # rows as an array (the repetition cost's slices)
        self.frame = 0

    # --- costs added to the matching cost ---------------------------------------------------

    def _prepare_costs(self):
        """A frame costs what the frames it leads to before the next search cost: a stand
        that a run starts from is a run's frame for a walking path. Prepared once per gait
        for the index (core.search.RowCost: the search bounds whole boxes of frames by their
        least cost); the performer's variation bias (core.variation) joins them there; the
        repetition cost is a sparse addition per search, on the rows played lately."""
        db, settings = self.db, self.settings
        bias = variation.row_bias(settings.variation_seed, db.clip_index, db.clip_starts, db.fps)
        self.variation = 0.0 if bias is None else bias      # seed 0: the costs as they were, bit for bit
        self.gait_costs = {g: self.index.row_cost(settings.gait_cost * gait.mismatch_ahead(
            g, db.gait, db.clip_index, self.search_frames) + self.variation) for g in (gait.STAND, gait.WALK, gait.RUN)}
        self.untagged = {tag: settings.tag_cost * ~gait.rows_with_tag(db.clip_tags, db.clip_index, tag)
                         for _, _, tag in settings.tag_segments}
        self.tagged_costs = {}                  # (gait, tag) -> RowCost, made when first asked for
        self.repetition_frames = float(np.float32(settings.repetition_window_s * self.fps))
        self.repetition_cost = np.float32(settings.repetition_cost)

    def _gait_row_cost(self, g, s_now):
        settings = self.settings
        tag = next((t for lo, hi, t in settings.tag_segments if lo <= s_now < hi), None)
        if tag is None:
            return self.gait_costs[g]
        if (g, tag) not in self.tagged_costs:
            self.tagged_costs[g, tag] = self.index.row_cost(settings.gait_cost * gait.mismatch_ahead(
                g, self.db.gait, self.db.clip_index, self.search_frames) + self.untagged[tag] + self.variation)
        return self.tagged_costs[g, tag]

    def _recent_rows(self, frame):
        """The played rows within the repetition window of `frame` (the played-rows array's
        slice: per-search work does not grow with the bake)."""
        return self.played[max(0, int(np.floor(frame - self.repetition_frames)) + 1):len(self.rows)]

    def _replayed_ranges(self, frame):
        """Row ranges ((start, stop), ...) played max_plays_in_window times in the window."""
        settings = self.settings
        if settings.repetition_cost <= 0.0 or settings.max_plays_in_window <= 0 or not self.rows:
            return ()
        seen, counts = np.unique(self._recent_rows(frame), return_counts=True)
        over = seen[counts >= settings.max_plays_in_window]
        if not len(over):
            return ()
        gaps = np.flatnonzero(np.diff(over) > 1)
        starts = np.concatenate([over[:1], over[gaps + 1]])
        stops = np.concatenate([over[gaps], over[-1:]]) + 1
        return tuple(zip(starts.tolist(), stops.tolist()))

    def _row_costs(self, frame, speed_m_s):
        cost = self._gait_row_cost(int(gait.desired_gait(speed_m_s)), self._demand_s())
        if self.settings.repetition_cost > 0.0 and self.rows:
            # played[k] at frame k: the ones within the window (frame - k < window)
            cost = cost.plus(self._recent_rows(frame), self.repetition_cost)
        return cost

    # --- the path's demand ------------------------------------------------------------------

    def _demand_s(self):
        """Arc length the path asks for now: the clock's (the frame about to play) or the character's."""
        return float(self.path.arclength_after(0.0, len(self.rows) * self.dt)) if self.follow_clock else self.s

    def _clock_at_end(self):
        """True when the path's clock (follow_clock) has reached the end, or there is no clock."""
        return not self.follow_clock or self._demand_s() >= self.path.length - 1e-9

    def _make_future(self):
        path, settings, position, heading = self.path, self.settings, self.position, self.heading
        times = feat.FUTURE_TIMES_S
        future = future_trajectory(path, self._demand_s(), position, times, settings.trajectory_mode,
                                   settings.blend_range_s, on_clock=self.follow_clock)
        tangents = future.directions
        future.directions = self.facing.directions(future, position, heading)
        if self.record:
            self.futures.append(dict(frame=len(self.rows), position=position.copy(), heading=heading,
                                     times=np.array(future.times_s), positions=np.array(future.positions),
                                     tangent=np.array(tangents), facing=np.array(future.directions),
                                     **self.facing.details(future)))
        if future.arrived and self._clock_at_end() and \
                np.linalg.norm(path.position_at(path.length) - position) < settings.arrival_radius_m:
            # Close enough: ask to stand where we are, facing on, rather than for the small
            # shuffling steps that would bring the root onto the exact end point. On a
            # clock only once the clock is there: a timing mark at the end is met on time.
            future.positions = np.tile(position, (len(times), 1))
            end = heading if settings.end_facing_rad is None else settings.end_facing_rad
            future.directions = np.tile([np.cos(end), np.sin(end)], (len(times), 1))
        return future

    def _first_row(self, start_pose):
        """The row to start from: the best match of the start pose (or the mean pose) and the future."""
        db = self.db
        query = build_query(db, 0, self.future, self.position, self.heading)
        query[feat.POSE] = db.feature_mean[feat.POSE] if start_pose is None else start_pose
        row, _ = self.index.nearest(db.normalise(query), (), self._row_costs(0, self.path.speed_at(self._demand_s())))
        if row < 0:
            raise MatchingError("The motion database has no frame that can start a motion: "
                                "every clip is shorter than the trajectory horizon")
        return row

    # --- one step ---------------------------------------------------------------------------

    def step(self):
        """Play one frame; False once the run has ended (arrived, stopped, walked past the
        end, or at the duration cap: self.end_reason), True while it goes on."""
        frame = self.frame
        if frame >= self.max_frames:
            self.capped = True
            return False
        self._record_frame()
        velocity_world = self._play_root_motion()
        tangent = self._correct_toward_path(velocity_world)
        next_row, forced = self._next_frame_row()
        speed_now = self.path.speed_at(self._demand_s())
        asks_motion = not self.future.arrived and speed_now > self.settings.stall_min_speed_m_s
        stalled = self._stalled(frame, next_row, asks_motion)
        self.timer -= 1
        if self.timer <= 0 or forced or stalled or self._demand_changed(tangent, speed_now):
            next_row = self._search(frame, next_row, forced, stalled, tangent, speed_now, asks_motion)
        self.row = next_row
        self.frame = frame + 1
        return not (self.future.arrived and self._arrival(velocity_world))

    def _record_frame(self):
        self.rows.append(self.row)
        self.played[self.frame] = self.row
        self.positions.append(self.position.copy())
        self.headings.append(self.heading)
        self.progress_s.append(self.s)

    def _play_root_motion(self):
        """Move the root by this frame's root motion, with the velocity change of the last
        jump smoothed out and scaled by the stride warp (_stride_scale); returns the world
        velocity (2,) m/s."""
        self.vel_offset, self.vel_offset_v = decay_spring_damper_exact(self.vel_offset, self.vel_offset_v,
                                                                       self.settings.halflife_s, self.dt)
        motion = root_motion(self.db, self.row) + self.vel_offset
        motion = motion * self._stride_scale(float(np.linalg.norm(motion[:2])))
        velocity_world = feat.to_world(motion[:2], self.heading)
        self.position = self.position + velocity_world * self.dt
        self.heading = self.heading + motion[2] * self.dt
        return velocity_world

    def _stride_scale(self, root_speed_m_s):
        """This frame's stride scale (core.stride_warp): toward the speed the path asks for
        now; on the final approach of a library that cannot stop, down to rest."""
        if not self.warping:
            scale = 1.0
        else:
            stopping = self.future.arrived and not self.library_stops
            scale = self.warp.step(self.path.speed_at(self._demand_s()), root_speed_m_s, stopping)
        self.stride_scales.append(scale)
        return scale

    def _correct_toward_path(self, velocity_world):
        """Small bounded corrections toward the path (lateral) and the desired facing;
        returns the path's tangent (2,) at the new progress."""
        path, settings, dt = self.path, self.settings, self.dt
        self.s = s = nearest_forward(path, self.position, self.s, settings.progress_window_m)
        tangent = path.tangent_at(s)
        offset = path.position_at(s) - self.position
        lateral = offset - np.dot(offset, tangent) * tangent
        if self.follow_clock:                # on a schedule: also along the path, toward where it is now
            lateral = lateral + np.dot(path.position_at(self._demand_s()) - self.position, tangent) * tangent
        boost = next((f for lo, hi, f in settings.correction_segments if lo <= s < hi), 1.0)
        pull = lateral * (settings.correction_rate_per_s * boost)
        pull_speed = np.linalg.norm(pull)
        if pull_speed > settings.max_correction_speed_m_s * boost:
            pull *= settings.max_correction_speed_m_s * boost / pull_speed
        self.position = self.position + pull * dt
        self.facing.update(self.position, self.heading, velocity_world, dt)
        if not self.future.arrived or settings.end_facing_rad is not None:
            want = self.future.directions[0]
            error = feat.wrap_angle(np.arctan2(want[1], want[0]) - self.heading)
            turn = np.clip(error * settings.correction_rate_per_s, -settings.max_correction_turn_rad_s,
                           settings.max_correction_turn_rad_s)
            self.heading = self.heading + turn * dt
        return tangent

    def _next_frame_row(self):
        """(the next database frame, forced): forced at the end of its clip (the row stays)."""
        next_row = self.row + 1
        forced = next_row >= self.db.clip_end(self.row)
        return (self.row if forced else next_row), forced

    def _demand_changed(self, tangent, speed_now):
        """True when the path turned or changed speed sharply since the last search."""
        settings = self.settings
        turned = np.arccos(np.clip(np.dot(tangent, self.last_tangent), -1.0, 1.0)) > settings.demand_turn_rad
        sped = abs(speed_now - self.last_speed) > settings.demand_speed_ratio * max(self.last_speed, 0.1)
        return turned or sped

    def _stalled(self, frame, next_row, asks_motion):
        """Stall recovery: no progress along the path for stall_window_s although the path
        asks for motion; then the clips played since the last progress are banned from the
        searches for stall_ban_s. True on the frame the stall is found."""
        settings, db = self.settings, self.db
        if not asks_motion or self.s - self.progress_mark_s >= settings.stall_progress_m:
            self.progress_frame, self.progress_mark_s = frame, self.s
        if frame - self.progress_frame < self.stall_frames:
            return False
        cycled = np.unique(db.clip_index[np.array(self.rows[self.progress_frame:] + [next_row])])
        self.banned = tuple((int(db.clip_starts[c]), int(db.clip_starts[c + 1])) for c in cycled)
        self.ban_until = frame + self.ban_frames
        self.progress_frame, self.progress_mark_s = frame, self.s
        self.recoveries += 1
        return True

    def _search(self, frame, next_row, forced, stalled, tangent, speed_now, asks_motion):
        """Search for a better frame than `next_row` (the query: its pose, a new future);
        returns the row to play next (_transition when the best beats continuing by the
        transition margin)."""
        db, settings = self.db, self.settings
        self.timer = self.search_frames
        self.last_tangent, self.last_speed = tangent, speed_now
        self.future = self._make_future()
        query = db.normalise(build_query(db, next_row, self.future, self.position, self.heading))
        clip_start = int(db.clip_starts[db.clip_index[self.row]])
        exclude = ((max(clip_start, next_row - self.exclude_frames), next_row + self.exclude_frames + 1),)
        if frame <= self.ban_until:
            exclude = exclude + self.banned
        replayed = self._replayed_ranges(frame) if asks_motion else ()
        exclude = exclude + replayed
        extra = self._row_costs(frame, speed_now)
        best, best_cost = self.index.nearest(query, exclude, extra)
        if best < 0 and len(exclude) > 1:     # the banned clips were all there is
            best, best_cost = self.index.nearest(query, exclude[:1], extra)
        if self.record:
            self.queries.append((np.array(query, dtype=np.float32), exclude))
        self.searches += 1
        current_cost = float(np.sum((self.norm[next_row] - query) ** 2)) + extra.at(next_row) \
            if db.candidate[next_row] and not forced and not stalled else np.inf
        if any(a <= next_row < b for a, b in replayed):
            current_cost = np.inf             # continuing would play it a third time
        better = best >= 0 and best_cost < (1.0 - settings.transition_margin) * current_cost
        if better and np.isfinite(current_cost) and self.waited < self.wait_frames and \
                gait.desired_gait(speed_now) == gait.WALK == db.gait[next_row] and \
                self._moves_planted_foot(next_row, best):
            better, self.timer = False, 1     # wait for the foot to lift (next frame's search)
            self.waited += 1
        elif not (better and np.isfinite(current_cost)):
            self.waited = 0
        if not better:
            return next_row
        self.waited = 0
        return self._transition(frame, next_row, best)

    def _moves_planted_foot(self, current, candidate):
        """True when jumping from `current` to `candidate` moves a planted foot (db.contacts)
        by more than plant_shift_m relative to the root."""
        db = self.db
        for k, sl in enumerate((feat.LEFT_FOOT_POSITION, feat.RIGHT_FOOT_POSITION)):
            if db.contacts[current, k] and np.linalg.norm(
                    db.features[current, sl][:2] - db.features[candidate, sl][:2]) > self.settings.plant_shift_m:
                return True
        return False

    def _transition(self, frame, next_row, best):
        """Jump to row `best`: the root velocity's change is inertialized (vel_offset decays it)."""
        self.vel_offset = self.vel_offset + (root_motion(self.db, next_row) - root_motion(self.db, best))
        self.transitions.append(frame + 1)
        return best

    def _arrival(self, velocity_world):
        """Arrival: settle at the end of the path, then stop; True when the run ends here
        (end_reason set). A database without stopping motion cannot settle: the timeout
        ends the bake anyway."""
        settings, dt, position = self.settings, self.dt, self.position
        self.arrival_s += dt
        near_end = np.linalg.norm(self.end - position) < settings.arrival_radius_m
        if self.s >= self.path.length - 1e-6 and np.dot(position - self.end, self.end_tangent) > \
                settings.arrival_radius_m:
            self.end_reason = 'walked_past_end'
            return True                       # walked past the end: no stop to play
        facing_done = settings.end_facing_rad is None or \
            abs(feat.wrap_angle(settings.end_facing_rad - self.heading)) < END_FACING_TOLERANCE_RAD
        settled = near_end and facing_done and self._clock_at_end() and np.linalg.norm(velocity_world) < 0.25
        self.still_s = self.still_s + dt if settled else 0.0
        if self.still_s >= settings.settle_s or self.arrival_s >= settings.arrival_timeout_s:
            self.arrived = bool(near_end)
            self.end_reason = 'arrived' if self.arrived else 'arrival_timeout'
            return True
        return False

    # --- results ----------------------------------------------------------------------------

    def fraction_done(self):
        """Progress along the path, 0..1."""
        return min(self.s / self.path.length, 1.0)

    def simulation(self):
        """The Simulation of the frames played so far."""
        return Simulation(fps=self.fps, rows=np.array(self.rows), root_position=np.array(self.positions),
                          root_heading=np.array(self.headings), path_s=np.array(self.progress_s),
                          transitions=self.transitions, arrived=self.arrived, capped=self.capped,
                          search_count=self.searches, stride_scale=np.array(self.stride_scales),
                          max_duration_s=float(self.max_duration_s),
                          end_reason=self.end_reason, stall_recoveries=self.recoveries, queries=self.queries,
                          futures=self.futures)
