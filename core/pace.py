"""The pace network (PAPER.md, "Directions"; after QuaterNet's locomotion pace network,
Pavllo et al. 2018): a single GRU that, fed every frame with how the character has been
travelling, predicts how it will face relative to where it travels, how fast it goes and
how often it steps. Causal, because the bake runs forward in time.

Per frame t of a clip (or of the bake), from the root's ground positions p (F, 2) metres
and headings theta (F,) radians at `fps`:

inputs (INPUT_NAMES): how the character has moved (only the past) and, last, where the
path goes next:
  curvature_rad_per_m  signed curvature of the path travelled so far: the turn of the
                       travel direction over the last CURVATURE_WINDOW_S divided by the
                       arc length travelled meanwhile (left turns positive)
  speed_m_s            average ground speed over the last SPEED_WINDOW_S
  offset_cos, offset_sin  the facing of the motion being played relative to its travel
                       direction (the chord p(t) - p(t - DIRECTION_WINDOW_S); while
                       standing, the last direction travelled, so a pause between
                       sidesteps remembers them): the paper's "facing history" condition
  turn_rate_rad_s      how fast the facing turned over the last TURN_WINDOW_S (tells a
                       turn, where facing and travel both rotate, from a sidestep)
  turn_ahead_rad       how far the path turns in the next TURN_AHEAD_S: the travel
                       tangent then less the travel direction now (in training the
                       clip's own path; in a bake the drawn path, known in advance, so
                       the bake stays causal): people slow down before a sharp corner

targets (output_names(horizons)), the future:
  offset_cos_k, offset_sin_k  facing relative to the travel tangent at t + horizon_k,
                       less the offset of the input (the change from the offset now, so
                       that by default it persists); the tangent of the travelled path is
                       smoothed over TANGENT_SIGMA_S (the drawn path's tangent is smooth)
                       and the facing over FACING_SIGMA_S (no per-stride yaw swing);
                       horizons are the next frame and the query's future 1/3, 2/3, 1 s
  speed_m_s            average ground speed around t + SPEED_AHEAD_S
  step_frequency_hz    foot-contact onsets per second (both feet), smoothed

A facing offset of +90 degrees means the body faces left of where it travels (a
sidestep to the right); 180 degrees is walking backwards.

The GRU follows PyTorch's equations and weight layout exactly (weight_ih_l0 (3H, I),
weight_hh_l0 (3H, H), biases (3H,), gate blocks ordered r, z, n):

  r = sigmoid(W_ir x + b_ir + W_hr h + b_hr)
  z = sigmoid(W_iz x + b_iz + W_hz h + b_hz)
  n = tanh(W_in x + b_in + r * (W_hn h + b_hn))
  h' = (1 - z) * n + z * h

followed by a linear head y = W_o h' + b_o, on normalised inputs and outputs.
"""

import copy
import os
import tempfile
from dataclasses import dataclass

import numpy as np

from . import turn_limit

FORMAT_VERSION = 2   # 2: the turn-rate envelope (core.turn_limit) is saved with the weights
INPUT_NAMES = ("curvature_rad_per_m", "speed_m_s", "offset_cos", "offset_sin", "turn_rate_rad_s", "turn_ahead_rad")
HORIZONS_S = (1.0 / 30.0, 1.0 / 3.0, 2.0 / 3.0, 1.0)

DIRECTION_WINDOW_S = 0.5        # travel direction: chord over this much past
CURVATURE_WINDOW_S = 0.5        # curvature: turn of the travel direction over this much past
SPEED_WINDOW_S = 0.5            # "average speed of the motion being played"
TURN_WINDOW_S = 0.25            # facing turn rate over this much past
MIN_CURVATURE_ARC_M = 0.3       # below this arc length the turn is divided by this instead
MAX_CURVATURE_RAD_PER_M = 6.0   # turning on the spot: clamped
MIN_CHORD_M = 0.1               # shorter chords have no direction: the last one is held
TANGENT_SIGMA_S = 0.25          # Gaussian smoothing of the travelled path for the targets
FACING_SIGMA_S = 0.3            # and of the facing: the pelvis' yaw swing in each stride is
                                # not something the query should ask for
MOVING_SPEED_M_S = 0.3          # below this the travel tangent is undefined (no target)
STEP_SIGMA_S = 0.5              # Gaussian smoothing of contact onsets
HISTORY_S = 2.0                 # how much past the inputs see (a direction is held this long)
TURN_AHEAD_S = 1.0              # the path's turn over this much future is an input
SPEED_AHEAD_S = 0.5             # the predicted speed is this far ahead (the next frame's
                                # speed is the current one: nothing to learn)
GATE_START_DEG = 30.0           # bakes take predicted offsets below this as 0 and those
GATE_FULL_DEG = 60.0            # above this as they are (offset_gate): on forward gaits the
                                # tangent is right, small wobbles in the query only cost path
                                # accuracy, and the body's lead into a corner is the turn-rate
                                # envelope's job (measured: it does it better); sidesteps and
                                # backward walking come through

# The constants a trained network depends on; a network trained with others is stale.
DEFINITION = {
    "direction_window_s": DIRECTION_WINDOW_S, "curvature_window_s": CURVATURE_WINDOW_S,
    "speed_window_s": SPEED_WINDOW_S, "turn_window_s": TURN_WINDOW_S, "min_curvature_arc_m": MIN_CURVATURE_ARC_M,
    "max_curvature_rad_per_m": MAX_CURVATURE_RAD_PER_M, "min_chord_m": MIN_CHORD_M,
    "tangent_sigma_s": TANGENT_SIGMA_S, "facing_sigma_s": FACING_SIGMA_S,
    "moving_speed_m_s": MOVING_SPEED_M_S, "step_sigma_s": STEP_SIGMA_S, "history_s": HISTORY_S,
    "turn_ahead_s": TURN_AHEAD_S, "speed_ahead_s": SPEED_AHEAD_S,
}


class PaceNetworkError(ValueError):
    """A network file that cannot be used; the message says why."""


def output_names(horizons_s=HORIZONS_S):
    names = []
    for k in range(len(horizons_s)):
        names += [f"offset_cos_{k}", f"offset_sin_{k}"]
    return tuple(names) + ("speed_m_s", "step_frequency_hz")


def wrap_angle(a):
    """Angles (...) wrapped into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def window_frames(window_s, fps):
    return max(1, int(round(window_s * fps)))


def lagged(x, lag):
    """x[t - lag] (F, ...), the first row standing in for times before the start."""
    return np.concatenate([np.repeat(x[:1], min(lag, len(x)), axis=0), x[:max(len(x) - lag, 0)]], axis=0)


def hold_last_valid(values, valid, fallback, max_age):
    """values (F, ...) where `valid` (F,), else the last valid value at most max_age rows
    before, else `fallback` (F, ...); and (F,) bool, True where a valid value was used."""
    rows = np.arange(len(valid))
    index = np.maximum.accumulate(np.where(valid, rows, -1))
    found = (index >= 0) & (rows - index <= max_age)
    shape = (-1,) + (1,) * (values.ndim - 1)
    return np.where(found.reshape(shape), values[np.maximum(index, 0)], fallback), found


# ---------------------------------------------------------------------------------------
# Inputs (causal)

def travelled_arclength(positions):
    """Cumulative ground distance (F,) metres along positions (F, 2)."""
    step = np.linalg.norm(np.diff(positions, axis=0), axis=-1)
    return np.concatenate([[0.0], np.cumsum(step)])


def travel_direction(positions, headings, fps, window_s=DIRECTION_WINDOW_S):
    """Causal travel direction angle (F,) radians, unwrapped: the chord from window_s ago
    to now; the last direction is held while the chord is too short to have one (for at
    most what HISTORY_S leaves), else the facing stands in for it (and `travelled` (F,)
    bool is False there)."""
    lag = window_frames(window_s, fps)
    chord = positions - lagged(positions, lag)
    valid = np.linalg.norm(chord, axis=-1) >= MIN_CHORD_M
    max_age = window_frames(HISTORY_S, fps) - lag - window_frames(CURVATURE_WINDOW_S, fps)
    held, travelled = hold_last_valid(np.arctan2(chord[:, 1], chord[:, 0]), valid, headings, max_age)
    return np.unwrap(held), travelled


def travelled_curvature(direction, travelled, arclength, fps, window_s=CURVATURE_WINDOW_S):
    """Signed curvature (F,) rad/m of the travelled path: the turn of the travel direction
    (F,) (unwrapped radians) over the last window_s per metre of arc length (F,); no turn
    is counted from before the first direction travelled (`travelled` (F,) bool)."""
    lag = window_frames(window_s, fps)
    turn = np.where(lagged(travelled, lag), direction - lagged(direction, lag), 0.0)
    travelled = arclength - lagged(arclength, lag)
    curvature = turn / np.maximum(travelled, MIN_CURVATURE_ARC_M)
    return np.clip(curvature, -MAX_CURVATURE_RAD_PER_M, MAX_CURVATURE_RAD_PER_M)


def average_speed(arclength, fps, window_s=SPEED_WINDOW_S):
    """Average ground speed (F,) m/s over the last window_s (causal)."""
    lag = window_frames(window_s, fps)
    return (arclength - lagged(arclength, lag)) / (lag / fps)


def turn_rate(headings, fps, window_s=TURN_WINDOW_S):
    """Facing turn rate (F,) rad/s over the last window_s (causal), headings (F,) radians."""
    lag = window_frames(window_s, fps)
    headings = np.unwrap(headings)
    return (headings - lagged(headings, lag)) / (lag / fps)


def pace_inputs(positions, headings, fps, turn_ahead=None):
    """Network inputs (F, I) (INPUT_NAMES) of a root trajectory: positions (F, 2) metres,
    headings (F,) radians at fps, and the path's turn ahead (F,) radians (None: 0, a
    straight path; see turn_ahead_of). Apart from turn_ahead, row t depends only on rows
    <= t, and only on the last HISTORY_S, so the bake can compute it from a short history
    buffer."""
    positions = np.asarray(positions, dtype=np.float64)
    headings = np.asarray(headings, dtype=np.float64)
    arclength = travelled_arclength(positions)
    direction, travelled = travel_direction(positions, headings, fps)
    offset = headings - direction
    ahead = np.zeros(len(positions)) if turn_ahead is None else np.asarray(turn_ahead, dtype=np.float64)
    return np.stack([travelled_curvature(direction, travelled, arclength, fps), average_speed(arclength, fps),
                     np.cos(offset), np.sin(offset), turn_rate(headings, fps), ahead], axis=-1)


def turn_ahead_of(positions, headings, fps, ahead_s=TURN_AHEAD_S):
    """The turn (F,) radians of a travelled path over the next ahead_s: the smoothed
    travel tangent (travel_tangent) at t + ahead_s (the last frame's past the end) less
    the causal travel direction at t (travel_direction), wrapped."""
    direction, _ = travel_direction(positions, headings, fps)
    tangent, _ = travel_tangent(positions, fps)
    later = np.minimum(np.arange(len(positions)) + window_frames(ahead_s, fps), len(positions) - 1)
    return wrap_angle(np.arctan2(tangent[later, 1], tangent[later, 0]) - direction)


# ---------------------------------------------------------------------------------------
# Targets (may look ahead: they are what happened)

def gaussian_smooth(x, sigma_frames):
    """x (F, ...) smoothed along axis 0 by a Gaussian, edges padded by repetition."""
    if sigma_frames <= 0 or len(x) < 2:
        return np.array(x, dtype=np.float64)
    radius = int(np.ceil(3 * sigma_frames))
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma_frames) ** 2)
    kernel /= kernel.sum()
    flat = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    padded = np.pad(flat, ((radius, radius), (0, 0)), mode="edge")
    out = np.stack([np.convolve(padded[:, j], kernel, mode="valid") for j in range(flat.shape[1])], axis=-1)
    return out.reshape(np.shape(x))


def travel_tangent(positions, fps, sigma_s=TANGENT_SIGMA_S):
    """Unit tangent (F, 2) of the travelled path smoothed over sigma_s, and its speed (F,)
    m/s; where slower than MOVING_SPEED_M_S the tangent is the nearest moving one's."""
    smooth = gaussian_smooth(positions, sigma_s * fps)
    velocity = np.gradient(smooth, axis=0) * fps if len(smooth) > 1 else np.zeros_like(smooth)
    speed = np.linalg.norm(velocity, axis=-1)
    tangent = velocity / np.maximum(speed, 1e-9)[:, None]
    moving = speed >= MOVING_SPEED_M_S
    if not np.any(moving):
        return np.tile([1.0, 0.0], (len(positions), 1)), speed
    idx = np.flatnonzero(moving)
    nearest = idx[np.clip(np.searchsorted(idx, np.arange(len(speed))), 0, len(idx) - 1)]
    return np.where(moving[:, None], tangent, tangent[nearest]), speed


def step_frequency(contacts, fps, sigma_s=STEP_SIGMA_S):
    """Steps per second (F,) Hz: contact onsets (F, 2) bool of both feet, smoothed."""
    contacts = np.asarray(contacts, dtype=bool)
    onsets = np.zeros(len(contacts))
    if len(contacts) > 1:
        onsets[1:] = np.sum(contacts[1:] & ~contacts[:-1], axis=-1)
    return gaussian_smooth(onsets, sigma_s * fps) * fps


def centred_speed(positions, fps, window_s=SPEED_WINDOW_S):
    """Ground speed (F,) m/s averaged over a centred window."""
    arclength = travelled_arclength(positions)
    half = window_frames(window_s / 2, fps)
    idx = np.arange(len(arclength))
    hi, lo = np.minimum(idx + half, len(idx) - 1), np.maximum(idx - half, 0)
    return (arclength[hi] - arclength[lo]) / np.maximum(hi - lo, 1) * fps


def horizon_frames(horizons_s, fps):
    return tuple(max(1, int(round(h * fps))) for h in horizons_s)


def pace_targets(positions, headings, contacts, fps, horizons_s=HORIZONS_S):
    """Targets (F, O) (output_names(horizons_s)) and their mask (F, O) bool (False where
    the horizon is past the clip's end or the root is not moving there)."""
    count = len(positions)
    tangent, speed_now = travel_tangent(positions, fps)
    facing = gaussian_smooth(np.unwrap(headings), FACING_SIGMA_S * fps)
    offset = wrap_angle(facing - np.arctan2(tangent[:, 1], tangent[:, 0]))
    moving = speed_now >= MOVING_SPEED_M_S
    speed = centred_speed(positions, fps)
    frequency = step_frequency(contacts, fps)
    names = output_names(horizons_s)
    targets = np.zeros((count, len(names)))
    mask = np.zeros((count, len(names)), dtype=bool)
    index = np.arange(count)
    for k, lead in enumerate(horizon_frames(horizons_s, fps)):
        ahead = np.minimum(index + lead, count - 1)
        valid = (index + lead < count) & moving[ahead]
        targets[:, 2 * k] = np.cos(offset[ahead])
        targets[:, 2 * k + 1] = np.sin(offset[ahead])
        mask[:, 2 * k:2 * k + 2] = valid[:, None]
    nxt = np.minimum(index + 1, count - 1)
    later = index + window_frames(SPEED_AHEAD_S, fps)
    targets[:, -2], targets[:, -1] = speed[np.minimum(later, count - 1)], frequency[nxt]
    mask[:, -2], mask[:, -1] = later < count, index + 1 < count
    return targets, mask


def input_offset(inputs):
    """The facing offset (...) radians of the motion being played, from inputs (..., I)."""
    return np.arctan2(inputs[..., 3], inputs[..., 2])


def relative_to_input(targets, inputs, horizon_count):
    """Targets (F, O) with the facing offsets made relative to the input offset: the
    network predicts how the offset will change, so that by default it persists."""
    out = np.array(targets)
    base = input_offset(inputs)[:, None]
    angle = np.arctan2(targets[:, 1:2 * horizon_count:2], targets[:, 0:2 * horizon_count:2]) - base
    out[:, 0:2 * horizon_count:2], out[:, 1:2 * horizon_count:2] = np.cos(angle), np.sin(angle)
    return out


# ---------------------------------------------------------------------------------------
# Training data from a Database

@dataclass
class PaceSequence:
    """One clip as training data: inputs (F, I), targets (F, O) (offsets relative to the
    input's, see relative_to_input), mask (F, O) bool; for the turn-rate envelope the
    smoothed facing's turn rate (F,) rad/s and ground speed (F,) m/s; and for evaluation the
    root's true headings (F,), smoothed travel tangents (F, 2) and where it moves (F,) bool."""
    name: str
    inputs: np.ndarray
    targets: np.ndarray
    mask: np.ndarray
    headings: np.ndarray
    tangents: np.ndarray
    moving: np.ndarray
    turn_rates: np.ndarray
    speeds: np.ndarray


def clip_sequence(db, clip, horizons_s=HORIZONS_S):
    """The PaceSequence of clip number `clip` of a core.database.Database."""
    a, b = int(db.clip_starts[clip]), int(db.clip_starts[clip + 1])
    positions, headings = db.root_position[a:b], db.root_heading[a:b]
    targets, mask = pace_targets(positions, headings, db.contacts[a:b], db.fps, horizons_s)
    tangents, speed = travel_tangent(positions, db.fps)
    inputs = pace_inputs(positions, headings, db.fps, turn_ahead_of(positions, headings, db.fps))
    targets = relative_to_input(targets, inputs, len(horizons_s))
    return PaceSequence(name=db.clip_names[clip], inputs=inputs,
                        targets=targets, mask=mask, headings=np.array(headings), tangents=tangents,
                        moving=speed >= MOVING_SPEED_M_S, turn_rates=facing_turn_rate(headings, db.fps),
                        speeds=speed)


def facing_turn_rate(headings, fps):
    """Turn rate (F,) rad/s of the facing (F,) radians smoothed over FACING_SIGMA_S, as the
    targets see it (the stride's yaw swing is not a turn)."""
    facing = gaussian_smooth(np.unwrap(np.asarray(headings, dtype=np.float64)), FACING_SIGMA_S * fps)
    return np.gradient(facing) * fps if len(facing) > 1 else np.zeros(len(facing))


def turn_envelope(sequences):
    """(band speeds (B,) m/s, turn-rate limits (B,) rad/s) over the sequences' moving and
    standing frames: core.turn_limit.turn_rate_envelope of their facing turn rates."""
    return turn_limit.turn_rate_envelope(np.concatenate([s.turn_rates for s in sequences]),
                                         np.concatenate([s.speeds for s in sequences]))


def base_clip_name(name):
    """The clip a mirrored copy was made from ('X (mirror)' -> 'X')."""
    return name[:-len(" (mirror)")] if name.endswith(" (mirror)") else name


def training_sequences(db, leave_out=(), horizons_s=HORIZONS_S):
    """PaceSequences of every clip and mirror of `db` except those named in leave_out
    (a clip's name leaves out its mirror too)."""
    left = {base_clip_name(n) for n in leave_out}
    return [clip_sequence(db, c, horizons_s) for c, name in enumerate(db.clip_names)
            if base_clip_name(name) not in left]


def normalisation(sequences):
    """(input_mean (I,), input_scale (I,), output_mean (O,), output_scale (O,)) over the
    sequences. Facing cosines and sines are left as they are (mean 0, scale 1) so that
    their errors weigh alike; speeds and frequencies are standardised."""
    x = np.concatenate([s.inputs for s in sequences])
    y = np.concatenate([s.targets for s in sequences])
    m = np.concatenate([s.mask for s in sequences])
    input_mean, input_scale = x.mean(axis=0), np.maximum(x.std(axis=0), 1e-3)
    output_mean, output_scale = np.zeros(y.shape[1]), np.ones(y.shape[1])
    for j in (-2, -1):
        values = y[m[:, j], j]
        output_mean[j], output_scale[j] = values.mean(), max(values.std(), 1e-3)
    return input_mean, input_scale, output_mean, output_scale


# ---------------------------------------------------------------------------------------
# The network (numpy inference)

def sigmoid(x):
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def gru_cell(x, h, weight_ih, weight_hh, bias_ih, bias_hh):
    """One GRU step, PyTorch's equations: x (..., I), h (..., H) -> h' (..., H)."""
    size = h.shape[-1]
    gi = x @ weight_ih.T + bias_ih
    gh = h @ weight_hh.T + bias_hh
    r = sigmoid(gi[..., :size] + gh[..., :size])
    z = sigmoid(gi[..., size:2 * size] + gh[..., size:2 * size])
    n = np.tanh(gi[..., 2 * size:] + r * gh[..., 2 * size:])
    return (1.0 - z) * n + z * h


def gru_forward(xs, h0, weight_ih, weight_hh, bias_ih, bias_hh):
    """GRU over a sequence xs (T, ..., I) from h0 (..., H): hidden states (T, ..., H)."""
    hs = np.empty(xs.shape[:-1] + (h0.shape[-1],))
    h = h0
    for t in range(len(xs)):
        h = hs[t] = gru_cell(xs[t], h, weight_ih, weight_hh, bias_ih, bias_hh)
    return hs


_WEIGHTS = ("weight_ih", "weight_hh", "bias_ih", "bias_hh", "head_weight", "head_bias",
            "input_mean", "input_scale", "output_mean", "output_scale")


class PaceNetwork:
    """A trained pace network: GRU (hidden H) + linear head on normalised data, and the
    turn-rate envelope of its training motion (turn_speeds_m_s (B,), turn_limits_rad_s
    (B,), core.turn_limit; empty: no limit).

    step(x (I,)) -> y (O,) raw outputs (output_names), keeping the hidden state; reset()
    zeroes it. forward(xs (T, I)) runs a whole sequence from a zero state.
    """

    def __init__(self, weight_ih, weight_hh, bias_ih, bias_hh, head_weight, head_bias,
                 input_mean, input_scale, output_mean, output_scale, fps=30.0,
                 horizons_s=HORIZONS_S, definition=None, trained_on=(), turn_speeds_m_s=(),
                 turn_limits_rad_s=()):
        self.weight_ih = np.asarray(weight_ih, dtype=np.float64)   # (3H, I)
        self.weight_hh = np.asarray(weight_hh, dtype=np.float64)   # (3H, H)
        self.bias_ih = np.asarray(bias_ih, dtype=np.float64)       # (3H,)
        self.bias_hh = np.asarray(bias_hh, dtype=np.float64)       # (3H,)
        self.head_weight = np.asarray(head_weight, dtype=np.float64)  # (O, H)
        self.head_bias = np.asarray(head_bias, dtype=np.float64)      # (O,)
        self.input_mean = np.asarray(input_mean, dtype=np.float64)
        self.input_scale = np.asarray(input_scale, dtype=np.float64)
        self.output_mean = np.asarray(output_mean, dtype=np.float64)
        self.output_scale = np.asarray(output_scale, dtype=np.float64)
        self.fps = float(fps)
        self.horizons_s = tuple(float(h) for h in horizons_s)
        self.definition = dict(DEFINITION if definition is None else definition)
        self.trained_on = tuple(trained_on)
        self.turn_speeds_m_s = np.asarray(turn_speeds_m_s, dtype=np.float64).ravel()
        self.turn_limits_rad_s = np.asarray(turn_limits_rad_s, dtype=np.float64).ravel()
        self._check_shapes()
        self.reset()

    def _check_shapes(self):
        h3, i = self.weight_ih.shape
        o = len(output_names(self.horizons_s))
        h = h3 // 3
        expected = {"weight_ih": (3 * h, len(INPUT_NAMES)), "weight_hh": (3 * h, h), "bias_ih": (3 * h,),
                    "bias_hh": (3 * h,), "head_weight": (o, h), "head_bias": (o,),
                    "input_mean": (i,), "input_scale": (i,), "output_mean": (o,), "output_scale": (o,)}
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise PaceNetworkError(f"pace network array '{name}' has shape {getattr(self, name).shape}, "
                                       f"expected {shape}")
        if self.turn_speeds_m_s.shape != self.turn_limits_rad_s.shape or np.any(self.turn_limits_rad_s < 0) \
                or np.any(np.diff(self.turn_speeds_m_s) <= 0):
            raise PaceNetworkError("pace network turn-rate envelope: speeds must increase and match "
                                   "non-negative limits one for one")

    def turn_limits(self, speeds):
        """Turn-rate limits (...) rad/s at ground speeds (...) m/s; None without an envelope."""
        if len(self.turn_speeds_m_s) == 0:
            return None
        return turn_limit.turn_limit_at(speeds, self.turn_speeds_m_s, self.turn_limits_rad_s)

    @property
    def hidden_size(self):
        return self.weight_hh.shape[1]

    def reset(self):
        self.hidden = np.zeros(self.hidden_size)

    def copy(self):
        """The same network with its own (zeroed) stepping state; the weights are shared."""
        other = copy.copy(self)
        other.reset()
        return other

    def _gru(self):
        return self.weight_ih, self.weight_hh, self.bias_ih, self.bias_hh

    def step(self, x):
        """Raw outputs (O,) after feeding raw inputs x (I,); the hidden state advances."""
        xn = (np.asarray(x, dtype=np.float64) - self.input_mean) / self.input_scale
        self.hidden = gru_cell(xn, self.hidden, *self._gru())
        return self.head(self.hidden)

    def head(self, hidden):
        return (hidden @ self.head_weight.T + self.head_bias) * self.output_scale + self.output_mean

    def forward(self, xs, h0=None):
        """Raw outputs (T, ..., O) for raw inputs xs (T, ..., I) from h0 (zeros by default);
        does not touch the stepping state."""
        xn = (np.asarray(xs, dtype=np.float64) - self.input_mean) / self.input_scale
        if h0 is None:
            h0 = np.zeros(xn.shape[1:-1] + (self.hidden_size,))
        return self.head(gru_forward(xn, h0, *self._gru()))

    def is_compatible(self):
        """True when this network's inputs are defined as this code computes them."""
        return (self.definition == DEFINITION and self.weight_ih.shape[1] == len(INPUT_NAMES))

    # --- files ---------------------------------------------------------------------

    def to_arrays(self):
        arrays = {name: getattr(self, name).astype(np.float32) for name in _WEIGHTS}
        arrays.update(
            format_version=np.array(FORMAT_VERSION), fps=np.array(self.fps),
            horizons_s=np.array(self.horizons_s), input_names=np.array(INPUT_NAMES, dtype=str),
            output_names=np.array(output_names(self.horizons_s), dtype=str),
            definition_names=np.array(sorted(self.definition), dtype=str),
            definition_values=np.array([self.definition[k] for k in sorted(self.definition)], dtype=np.float64),
            trained_on=np.array(self.trained_on, dtype=str), turn_speeds_m_s=self.turn_speeds_m_s,
            turn_limits_rad_s=self.turn_limits_rad_s)
        return arrays

    def save(self, path):
        """Write the network to an .npz file atomically (no pickles)."""
        directory = os.path.dirname(os.path.abspath(path))
        os.makedirs(directory, exist_ok=True)
        fd, tmp = tempfile.mkstemp(suffix=".npz", dir=directory)
        os.close(fd)
        try:
            np.savez(tmp, **self.to_arrays())
            os.chmod(tmp, 0o644)   # mkstemp makes it private; the network is not a secret
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)

    @classmethod
    def load(cls, path):
        """The network in an .npz file; PaceNetworkError if it is missing, corrupt or of
        another format."""
        try:
            with np.load(path, allow_pickle=False) as data:
                version = int(data["format_version"])
                if version != FORMAT_VERSION:
                    raise PaceNetworkError(f"'{path}' is pace network format {version}, expected {FORMAT_VERSION}")
                if tuple(str(s) for s in data["input_names"]) != INPUT_NAMES:
                    raise PaceNetworkError(f"'{path}' has other inputs than {INPUT_NAMES}")
                weights = {name: np.array(data[name]) for name in _WEIGHTS}
                definition = {str(k): float(v) for k, v in zip(data["definition_names"], data["definition_values"])}
                return cls(**weights, fps=float(data["fps"]), horizons_s=tuple(data["horizons_s"]),
                           definition=definition, trained_on=tuple(str(s) for s in data["trained_on"]),
                           turn_speeds_m_s=np.array(data["turn_speeds_m_s"]),
                           turn_limits_rad_s=np.array(data["turn_limits_rad_s"]))
        except PaceNetworkError:
            raise
        except (OSError, KeyError, ValueError, TypeError) as e:
            raise PaceNetworkError(f"cannot read the pace network '{path}': {e}") from e


def facing_offsets(outputs, inputs, horizon_count):
    """Predicted facing offsets (..., K) radians relative to the travel tangent, from raw
    outputs (..., O) and the inputs (..., I) they were predicted from."""
    c = outputs[..., 0:2 * horizon_count:2]
    s = outputs[..., 1:2 * horizon_count:2]
    return np.arctan2(s, c) + input_offset(inputs)[..., None]


def offset_gate(offsets, start_rad, full_rad):
    """Offsets (...) radians with the small ones taken as 0: o * smoothstep((|o| - start) /
    (full - start)), so exactly 0 below start_rad, as they are beyond full_rad, and
    continuous between (no jump when a sidestep begins). start_rad <= 0: unchanged."""
    offsets = np.asarray(offsets, dtype=np.float64)
    if start_rad <= 0:
        return offsets
    x = np.clip((np.abs(offsets) - start_rad) / max(full_rad - start_rad, 1e-9), 0.0, 1.0)
    return offsets * x * x * (3.0 - 2.0 * x)


def gate_radians(gate_deg=(GATE_START_DEG, GATE_FULL_DEG)):
    """(start, full) of offset_gate in radians from degrees; None or 0: no gate."""
    if not gate_deg:
        return 0.0, 0.0
    return float(np.radians(gate_deg[0])), float(np.radians(gate_deg[1]))


def predicted_facing(tangents, offsets):
    """Unit facing (..., 2): travel tangents (..., 2) rotated by offsets (...) radians."""
    c, s = np.cos(offsets), np.sin(offsets)
    return np.stack([c * tangents[..., 0] - s * tangents[..., 1], s * tangents[..., 0] + c * tangents[..., 1]],
                    axis=-1)


# ---------------------------------------------------------------------------------------
# Evaluation (the paper's Fig. 4: predicted against real facing)

def facing_errors(network, sequence):
    """Angular errors (radians) of future facing on one clip, per horizon of the network:
    dict of 'network', 'bake', 'tangent', 'limited_tangent', 'hold' -> list of (M_k,)
    arrays, one per horizon, and 'moving_now' -> list of (M_k,) bool, True where the root
    already moved at t (before a motion starts no causal model can know which way the body
    will face).

    At every frame t the network (run from a zero state at the clip's start) predicts the
    facing at t + h as the true travel tangent at t + h rotated by its predicted offset.
    'bake' is that as bakes use it: through offset_gate, then turned from the true facing
    at t no faster than the network's turn-rate envelope allows (at the true speeds ahead);
    'tangent' is the tangent itself (the TANGENT heuristic) and 'limited_tangent' the
    tangent under the envelope alone; 'hold' keeps the facing offset the motion has now
    (the input offset). Frames whose t + h is past the end or not moving are skipped."""
    outputs = network.forward(sequence.inputs)
    offsets = facing_offsets(outputs, sequence.inputs, len(network.horizons_s))
    hold = input_offset(sequence.inputs)
    count = len(sequence.inputs)
    tangent_angle = np.arctan2(sequence.tangents[:, 1], sequence.tangents[:, 0])
    errors = {"network": [], "bake": [], "tangent": [], "limited_tangent": [], "hold": [], "moving_now": []}
    gated = offset_gate(wrap_angle(offsets), *gate_radians())
    leads = horizon_frames(network.horizons_s, network.fps)
    for k, lead in enumerate(leads):
        t = np.arange(count - lead)
        t = t[sequence.moving[t + lead]]
        truth = sequence.headings[t + lead]
        ahead = t[:, None] + np.asarray(leads[:k + 1])[None, :]            # (M, k + 1) frames
        errors["moving_now"].append(sequence.moving[t])
        errors["network"].append(np.abs(wrap_angle(tangent_angle[t + lead] + offsets[t, k] - truth)))
        errors["tangent"].append(np.abs(wrap_angle(tangent_angle[t + lead] - truth)))
        errors["hold"].append(np.abs(wrap_angle(tangent_angle[t + lead] + hold[t] - truth)))
        for key, angle in (("bake", tangent_angle[ahead] + gated[t, :k + 1]), ("limited_tangent", tangent_angle[ahead])):
            errors[key].append(np.abs(wrap_angle(limited_angle(network, sequence, t, angle, k) - truth)))
    return errors


def limited_angle(network, sequence, t, angles, k):
    """The facing angle (M,) at horizon k from frames t (M,) when the wanted angles (M, k+1)
    at horizons 0..k are followed from the true heading at t under the network's envelope
    (at the true speeds then); the wanted angle itself without an envelope."""
    leads = np.asarray(horizon_frames(network.horizons_s, network.fps)[:k + 1])
    limits = network.turn_limits(sequence.speeds[t[:, None] + leads[None, :]])
    if limits is None:
        return angles[:, -1]
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    facing = turn_limit.limit_turn(sequence.headings[t], directions, network.horizons_s[:k + 1], limits)
    return np.arctan2(facing[:, -1, 1], facing[:, -1, 0])
