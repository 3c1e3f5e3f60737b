"""The bake's quality goals: one set of limits for the benchmarks (bench_bake.py,
bench_facing_paths.py, run_all.py's report) and the bake tests (tests/blender/test_bake.py).

Every limit is in the units its name says; per-path exceptions are in the *_BY_PATH
tables (a path not named there takes the general limit). The report's goal column is
written from these constants (`goal_text`), never typed by hand.
"""

FPS = 30                      # benchmarks and tests bake at the database rate (no resampling)

# Path errors (hips to the path as baked) count after this much of the bake, per path.
SKIP_S = 1.0
SKIP_S_BY_PATH = {"off_path_start": 3.0}     # it starts 2 m off the path and must re-join first

PATH_ERROR_MEAN_M = 0.15
PATH_ERROR_MAX_M = 0.5
PATH_ERROR_MAX_M_BY_PATH = {"zigzag": 0.7}   # 90-degree corners are cut
END_DISTANCE_M = 0.75         # hips to the path's end after the bake; further: it did not finish
SPEED_RATIO_TOLERANCE = 0.2   # walked speed / drawn speed within 1 +- this
MAX_JOINT_ACCELERATION_M_S2 = 150.0           # above it a joint pops
FACING_ERROR_MEAN_DEG = 20.0
FACING_ERROR_MEAN_DEG_BY_PATH = {"zigzag": 30.0}
MS_PER_FRAME = 2.0            # operator bake time per keyed frame
BUILD_S = 2.0                 # database build through the operator, BVH parsing excluded
SEARCH_US_PER_QUERY = 100.0   # accelerated exact search, per query
REJOIN_M = 0.15               # the off-path start has re-joined once the hips are this close


def skip_s(path):
    return SKIP_S_BY_PATH.get(path, SKIP_S)


def path_error_max_m(path):
    return PATH_ERROR_MAX_M_BY_PATH.get(path, PATH_ERROR_MAX_M)


def facing_error_mean_deg(path):
    return FACING_ERROR_MEAN_DEG_BY_PATH.get(path, FACING_ERROR_MEAN_DEG)


def suite_limits(paths):
    """[(path, skip_s, max path error m, max mean facing error deg)] for the named paths."""
    return [(p, skip_s(p), path_error_max_m(p), facing_error_mean_deg(p)) for p in paths]


def _exceptions(general, by_path, digits, unit=""):
    extra = ", ".join(f"{v:.{digits}f} {p}" for p, v in sorted(by_path.items()))
    return f"{general:.{digits}f}{unit}" + (f" ({extra})" if extra else "")


def goal_text(key):
    """The goal column of the report for a measure (`key`), from the constants above."""
    texts = {
        "build": f"< {BUILD_S:g} s",
        "search": f"< {SEARCH_US_PER_QUERY:g} us accelerated",
        "ms_per_frame": f"<= {MS_PER_FRAME:g} ms/frame",
        "path_error": f"<= {PATH_ERROR_MEAN_M:.2f} / " + _exceptions(PATH_ERROR_MAX_M, PATH_ERROR_MAX_M_BY_PATH, 1)
                      + " m",
        "end_speed": f"<= {END_DISTANCE_M:.2f} m; {1 - SPEED_RATIO_TOLERANCE:.1f}-{1 + SPEED_RATIO_TOLERANCE:.1f}",
        "acceleration_facing": f"<= {MAX_JOINT_ACCELERATION_M_S2:.0f}; <= "
                               + _exceptions(FACING_ERROR_MEAN_DEG, FACING_ERROR_MEAN_DEG_BY_PATH, 0),
        "skip": f"after the first {SKIP_S:g} s ("
                + ", ".join(f"{v:g} s for {p}" for p, v in sorted(SKIP_S_BY_PATH.items())) + ")",
    }
    return texts[key]


def misses(path, figures, ms_per_frame=None, source_sliding_m_s=None):
    """The goals a bake of `path` misses (short names); figures: bench_bake.quality's
    (or core.metrics.bake_metrics's) keys."""
    out = []
    if figures["path_error_mean_m"] > PATH_ERROR_MEAN_M:
        out.append("mean path error")
    if figures["path_error_max_m"] > path_error_max_m(path):
        out.append("max path error")
    if figures["end_distance_m"] > END_DISTANCE_M:
        out.append("end distance")
    if "speed_ratio" in figures and abs(figures["speed_ratio"] - 1.0) > SPEED_RATIO_TOLERANCE:
        out.append("speed")
    if source_sliding_m_s is not None and figures["foot_sliding_m_s"] > source_sliding_m_s:
        out.append("toe sliding")
    if figures["max_joint_acceleration_m_s2"] > MAX_JOINT_ACCELERATION_M_S2:
        out.append("pops")
    if figures["facing_error_mean_deg"] > facing_error_mean_deg(path):
        out.append("facing")
    if ms_per_frame is not None and ms_per_frame > MS_PER_FRAME:
        out.append("speed per frame")
    return out
