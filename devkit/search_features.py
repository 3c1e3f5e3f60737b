"""A motion-like feature database and controller-like queries for core.search (the tests'
and benchmarks/bench_search.py's; its docstring says how they are made), and the exhaustive
search the accelerated methods are checked against."""

import numpy as np

FPS = 60.0
TRAJECTORY_FRAMES = (20, 40, 60)
FEATURE_GROUPS = (6, 6, 3, 6, 6)  # foot positions, foot velocities, hip velocity, traj pos, traj dir
EXCLUDE_HALF_WIDTH_FRAMES = 20


def smooth_noise(n, sigma_frames, rng):
    """A smooth random signal (n,) with unit standard deviation (Gaussian-filtered noise)."""
    radius = int(3 * sigma_frames)
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma_frames) ** 2)
    x = np.convolve(rng.normal(size=n + 2 * radius), kernel, mode="valid")
    return x / (np.std(x) + 1e-12)


def locomotion_clip(n, rng):
    """Features (n, 27) and valid mask (n,) of one synthetic locomotion clip of n frames."""
    dt_s = 1.0 / FPS
    speed_m_s = np.clip(rng.uniform(0.5, 3.5) + 0.8 * smooth_noise(n, 60, rng), 0.0, 6.0)
    turn_radps = rng.uniform(0.2, 1.5) * smooth_noise(n, 45, rng)
    heading = np.cumsum(turn_radps) * dt_s
    root = np.cumsum(speed_m_s[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1), 0) * dt_s
    phase = np.cumsum(2 * np.pi * (1.1 + 0.3 * speed_m_s)) * dt_s + rng.uniform(0, 2 * np.pi)
    stride_m = 0.2 + 0.25 * speed_m_s

    feet = []
    for side, offset in ((1.0, 0.0), (-1.0, np.pi)):
        p = phase + offset
        feet.append(np.stack([
            side * 0.12 + 0.02 * np.sin(2 * p),
            0.5 * stride_m * np.sin(p) + 0.05 * np.sin(2 * p + 0.3),
            0.08 * np.maximum(np.sin(p + 0.5 * np.pi), 0.0) ** 2 * (0.5 + 0.2 * speed_m_s),
        ], -1))
    foot_pos = np.concatenate(feet, -1)
    foot_vel = np.gradient(foot_pos, axis=0) * FPS
    foot_vel[:, [1, 4]] += speed_m_s[:, None] * 0.3  # some of the root motion shows in the feet
    hip_vel = np.stack([turn_radps * speed_m_s * 0.1, speed_m_s,
                        0.1 * np.cos(2 * phase) * speed_m_s], -1)

    valid = np.arange(n) + max(TRAJECTORY_FRAMES) < n
    last = n - 1
    traj_pos, traj_dir = [], []
    c, s = np.cos(heading), np.sin(heading)
    for k in TRAJECTORY_FRAMES:
        j = np.minimum(np.arange(n) + k, last)
        d = root[j] - root
        traj_pos.append(np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], -1))
        dh = heading[j] - heading
        traj_dir.append(np.stack([np.cos(dh), np.sin(dh)], -1))
    features = np.concatenate([foot_pos, foot_vel, hip_vel] + traj_pos + traj_dir, -1)
    features += 0.002 * rng.normal(size=features.shape)  # capture noise
    return features, valid


def normalise_groups(features, groups=FEATURE_GROUPS, weights=None):
    """Holden's normalisation: per dimension mean, per group mean standard deviation."""
    weights = np.ones(len(groups)) if weights is None else np.asarray(weights)
    out = features - features.mean(0)
    start = 0
    for size, w in zip(groups, weights):
        block = slice(start, start + size)
        out[:, block] *= w / (out[:, block].std(0).mean() + 1e-8)
        start += size
    return out


def motion_like_features(n_frames, seed=0, clip_frames=(300, 2400)):
    """(features (n, 27) float32, candidate_mask (n,) bool, clip starts (C,)) of n frames."""
    rng = np.random.default_rng(seed)
    chunks, masks, starts, total = [], [], [], 0
    while total < n_frames:
        n = int(min(rng.integers(*clip_frames), n_frames - total))
        n = max(n, 2)
        f, m = locomotion_clip(n, rng)
        chunks.append(f)
        masks.append(m)
        starts.append(total)
        total += n
    features = normalise_groups(np.concatenate(chunks)[:n_frames])
    return features.astype(np.float32), np.concatenate(masks)[:n_frames], np.array(starts)


def controller_queries(features, mask, n_queries, kind="blend", seed=1):
    """Queries (Q, 27) float32 and their exclusion ranges, each around a random source frame."""
    rng = np.random.default_rng(seed)
    frames = np.flatnonzero(mask)
    src = rng.choice(frames, n_queries)
    queries = features[src].copy()
    if kind == "blend":
        other = rng.choice(frames, n_queries)
        t = rng.uniform(0.0, 1.0, size=(n_queries, 1)).astype(np.float32)
        traj = slice(sum(FEATURE_GROUPS[:3]), None)
        queries[:, traj] += t * (features[other, traj] - queries[:, traj])
    elif kind == "noisy":
        queries += 0.3 * rng.normal(size=queries.shape).astype(np.float32)
    else:
        raise ValueError(kind)
    h = EXCLUDE_HALF_WIDTH_FRAMES
    exclude = [((int(i) - h, int(i) + h),) for i in src]
    return queries, exclude


def exhaustive(search, features, mask, query, exclude, cost_per_frame):
    """The definition the search is checked against: float32 search.squared_distance + row
    cost over every allowed frame (mask (N,), minus the exclude ranges), the lowest frame
    among equal costs; (frame, cost) or (-1, inf). search: a core.search module."""
    cost = search.squared_distance(features, query) + cost_per_frame
    allowed = mask.copy()
    for start, stop in exclude:
        allowed[max(start, 0):max(stop, 0)] = False
    cost[~allowed] = np.inf
    i = int(np.argmin(cost))
    return (i, float(cost[i])) if np.isfinite(cost[i]) else (-1, float("inf"))
