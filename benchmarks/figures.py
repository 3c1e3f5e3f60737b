"""The benchmark's figures (matplotlib, Agg): the paper's Fig. 3 and Fig. 4, and a
top-down plot per suite path. Inputs are the plot data bench_bake.py collects (the
bakes' BakeResult: the path as baked, the recorded future trajectories); Fig. 3 (a)
evaluates the add-on's core.trajectory on an illustrative path of its own.

matplotlib is a development dependency (requirements-dev.txt); the add-on never imports it.
"""



import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from devkit import goals  # noqa: E402

PATH_STYLE = dict(color="0.72", lw=5, solid_capstyle="round", zorder=1)
HIPS_STYLE = dict(color="k", lw=1.2, zorder=3)
LEFT, RIGHT = "tab:blue", "tab:red"
DIRECT_C, BLEND_C = "tab:orange", "tab:green"
TANGENT_C, PACE_C = "tab:orange", "tab:blue"
DPI = 100


def to_frame(points, start, heading):
    """World ground points (..., 2) in the character's start frame (origin, facing +X)."""
    c, s = np.cos(heading), np.sin(heading)
    d = np.asarray(points, dtype=np.float64)[..., :2] - np.asarray(start)[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def rotate_dirs(v, heading):
    c, s = np.cos(heading), np.sin(heading)
    v = np.asarray(v, dtype=np.float64)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)


def _min_span(ax, points, span=3.0, margin=0.4):
    """Limits around points (N, 2) with at least `span` metres on each axis."""
    lo, hi = np.min(points, axis=0) - margin, np.max(points, axis=0) + margin
    mid, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), span / 2)
    ax.set_xlim(mid[0] - half[0], mid[0] + half[0])
    ax.set_ylim(mid[1] - half[1], mid[1] + half[1])


def _finish(ax, title=None):
    ax.set_aspect("equal")
    ax.grid(True, color="0.92", lw=0.6)
    ax.spines[["top", "right"]].set_visible(False)
    if title:
        ax.set_title(title, fontsize=10)


def save(fig, path, dpi=DPI):
    """Write figure `fig` to `path` (PNG at dpi) and close it; the path as a string."""
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return str(path)


# ---------------------------------------------------------------------------------------
# Fig. 3: DIRECT vs BLEND re-connection

def fig3(core, out_path, rejoin=None, offset_m=2.0, speed=None, blend_range_s=None):
    """Future trajectory positions, DIRECT vs BLEND, for a character `offset_m` off a
    straight path: (a) evaluated with core.trajectory (core: the add-on's core package,
    addon.core) at several instants of a rejoin, at the default speed and blend range;
    (b, c) the futures a bake of the off-path start actually queried (rejoin: plot data
    per trajectory mode from bench_bake.rejoin_comparison; optional)."""
    core_path, trajectory = core.path, core.trajectory
    speed = core.defaults.SPEED_M_S if speed is None else speed
    blend_range_s = core.defaults.BLEND_RANGE_S if blend_range_s is None else blend_range_s
    times_s = core.features.FUTURE_TIMES_S
    panels = 1 + (2 if rejoin else 0)
    fig, axes = plt.subplots(panels, 1, figsize=(10, 2.9 * panels), squeeze=False)
    axes = axes[:, 0]

    # (a) synthetic: path along y = 0; the character rejoins from y = -offset along a smooth curve.
    pts = np.stack([np.linspace(0, 12, 241), np.zeros(241)], axis=1)
    path = core_path.path_from_points(np.c_[pts, np.zeros(len(pts))], speed_mode='CONSTANT', constant_speed=speed)
    ax = axes[0]
    ax.plot(path.points[:, 0], path.points[:, 1], label="drawn path", **PATH_STYLE)
    instants = [(0.0, 1.0), (1.2, 0.72), (2.4, 0.42), (3.6, 0.18)]  # (x, fraction of the offset left)
    for k, (x, left) in enumerate(instants):
        p = np.array([x, -offset_m * left])
        s_now = core_path.nearest_forward(path, p, 0.0, 12.0)
        for mode, colour in (("DIRECT", DIRECT_C), ("BLEND", BLEND_C)):
            dense = trajectory.dense_future(path, s_now, p, horizon_s=times_s[-1], dt=1.0 / goals.FPS, mode=mode,
                                            blend_range_s=blend_range_s)
            q = trajectory.future_trajectory(path, s_now, p, times_s, mode, blend_range_s)
            ax.plot(dense.positions[:, 0], dense.positions[:, 1], color=colour, lw=1.6,
                    ls="--" if mode == "DIRECT" else "-", label=(mode.lower() if k == 0 else None), zorder=4)
            ax.plot(q.positions[:, 0], q.positions[:, 1], "o", ms=4, color=colour, zorder=5)
            ax.quiver(q.positions[:, 0], q.positions[:, 1], q.directions[:, 0], q.directions[:, 1], color=colour,
                      angles="xy", scale_units="xy", scale=3.5, width=0.003, zorder=5)
        ax.plot(*p, "ks", ms=5, zorder=6, label="character now" if k == 0 else None)
    ax.set_xlim(-0.5, 6.5)
    ax.legend(loc="lower right", fontsize=8, frameon=False, ncol=4)
    dots = ", ".join(f"{t:.2f}" for t in times_s)
    _finish(ax, f"(a) future trajectory ({times_s[-1]:g} s, dots at the query's {dots} s) of a character "
                f"{offset_m:g} m off the path: direct (corner) vs cosine blend (range {blend_range_s:g} s)")

    if rejoin:
        for ax, mode, colour, tag in ((axes[1], "DIRECT", DIRECT_C, "(b)"), (axes[2], "BLEND", BLEND_C, "(c)")):
            d = rejoin[mode]
            start, heading = d["start"], d["start_heading"]
            p = to_frame(d["path_points"], start, heading)
            hips = to_frame(d["hips"], start, heading)
            ax.plot(p[:, 0], p[:, 1], label="drawn path", **PATH_STYLE)
            ax.plot(hips[:, 0], hips[:, 1], label="baked hips", **HIPS_STYLE)
            shown = [r for r in d["futures"] if r["frame"] <= 4 * goals.FPS][::3]
            for k, r in enumerate(shown):
                q = to_frame(np.vstack([r["position"], r["positions"]]), start, heading)
                ax.plot(q[:, 0], q[:, 1], "-o", color=colour, ms=3, lw=1.0, alpha=0.85, zorder=4,
                        label="queried future" if k == 0 else None)
            ax.set_xlim(-0.5, 8.0)
            ax.legend(loc="lower right", fontsize=8, frameon=False, ncol=3)
            _finish(ax, f"{tag} bake of the off-path start with the {mode.lower()} future: the queried "
                        f"futures (every 0.3 s, first 4 s) and the hips")
    fig.tight_layout()
    return save(fig, out_path)


# ---------------------------------------------------------------------------------------
# Fig. 4: future facing, TANGENT vs PACE

def fig4(out_path, examples, pace_available=True):
    """Future facing along curvy paths: the path tangent (the TANGENT heuristic) and the
    pace network's prediction, at the query's future positions, as arrows.

    examples: [(title, plot data of a PACE bake, or of a TANGENT bake without the network)].
    """
    rows = len(examples)
    fig, axes = plt.subplots(rows, 2, figsize=(13, 4.2 * rows), squeeze=False,
                             gridspec_kw=dict(width_ratios=[1.5, 1]))
    for (title, d), (ax, ax2) in zip(examples, axes):
        start, heading = d["start"], d["start_heading"]
        p = to_frame(d["path_points"], start, heading)
        hips = to_frame(d["hips"], start, heading)
        ax.plot(p[:, 0], p[:, 1], label="drawn path", **PATH_STYLE)
        ax.plot(hips[:, 0], hips[:, 1], label="baked hips", **HIPS_STYLE)
        records = d["futures"]
        shown = records[::6]
        for k, r in enumerate(shown):
            q = to_frame(r["positions"], start, heading)
            t = rotate_dirs(r["tangent"], heading)
            ax.quiver(q[:, 0], q[:, 1], t[:, 0], t[:, 1], color=TANGENT_C, angles="xy", scale_units="xy",
                      scale=2.2, width=0.007, zorder=4, label="path tangent" if k == 0 else None)
            if pace_available:
                f = rotate_dirs(r["facing"], heading)
                ax.quiver(q[:, 0], q[:, 1], f[:, 0], f[:, 1], color=PACE_C, angles="xy", scale_units="xy",
                          scale=2.2, width=0.003, zorder=5, label="pace network" if k == 0 else None)
        _min_span(ax, np.vstack([p, hips]))
        ax.legend(loc="best", fontsize=8, frameon=False)
        _finish(ax, f"{title}: future facing at the queried positions (every 6th query)")

        # Right: offset of each queried facing from the tangent, and the body's own offset.
        frames = np.array([r["frame"] for r in records]) / goals.FPS
        times_s = records[0]["times"] if records else ()
        for j, (tau, ls) in enumerate(zip(times_s, (":", "--", "-"))):
            if not pace_available:
                break
            off = [np.degrees(np.arctan2(np.cross(r["tangent"][j], r["facing"][j]),
                                         np.dot(r["tangent"][j], r["facing"][j]))) for r in records]
            ax2.plot(frames, off, ls, color=PACE_C, lw=1.2, label=f"network in the query, +{tau:.2f} s")
            raw = [r["raw_offsets"][j] for r in records if r.get("raw_offsets") is not None]
            if pace_available and len(raw) == len(records) and j == len(times_s) - 1:
                ax2.plot(frames, np.degrees(raw), color="tab:purple", lw=0.8, alpha=0.8,
                         label=f"raw network output, +{tau:.2f} s")
        body = np.degrees(np.arctan2(np.sin(d["heading"] - np.arctan2(d["tangent"][:, 1], d["tangent"][:, 0])),
                                     np.cos(d["heading"] - np.arctan2(d["tangent"][:, 1], d["tangent"][:, 0]))))
        ax2.plot(np.arange(len(body)) / goals.FPS, body, color="k", lw=0.8, alpha=0.7, label="baked body facing")
        ax2.axhline(0.0, color=TANGENT_C, lw=1.5, label="tangent")
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel("facing minus path tangent (deg)")
        ax2.legend(fontsize=7, frameon=False, ncol=2)
        ax2.grid(True, color="0.92", lw=0.6)
        ax2.spines[["top", "right"]].set_visible(False)
        if not pace_available:
            ax2.set_title("pace network not available: tangent only", fontsize=10)
    fig.suptitle("Fig. 4: future facing from the path tangent vs the pace network"
                 + ("" if pace_available else " (pace network not available: TANGENT only)"), fontsize=11)
    fig.tight_layout()
    return save(fig, out_path)


# ---------------------------------------------------------------------------------------
# Suite: top-down plots

def topdown(ax, d, title=None, legend=False):
    start, heading = d["start"], d["start_heading"]
    p = to_frame(d["path_points"], start, heading)
    hips = to_frame(d["hips"], start, heading)
    ax.plot(p[:, 0], p[:, 1], label="drawn path", **PATH_STYLE)
    ax.plot(hips[:, 0], hips[:, 1], label="hips", **HIPS_STYLE)
    for prints, colour, side in zip(d["footprints"], (LEFT, RIGHT), ("left", "right")):
        if len(prints):
            f = to_frame(prints, start, heading)
            ax.plot(f[:, 0], f[:, 1], "o", ms=3.2, mfc="none", mew=1.0, color=colour, zorder=4,
                    label=f"{side} toe contacts")
    ax.plot(0, 0, "k>", ms=7, zorder=6, label="start")
    ax.plot(hips[-1, 0], hips[-1, 1], "ks", ms=5, zorder=6, label="end")
    _min_span(ax, np.vstack([p, hips]))
    if legend:
        ax.legend(fontsize=7, frameon=False, loc="best")
    _finish(ax, title)


def suite_plot(out_path, name, d, record):
    q = record["quality"]
    fig, ax = plt.subplots(figsize=(7, 5))
    topdown(ax, d, legend=True)
    ax.set_title(f"{name} ({record['mode']}): path error mean {q['path_error_mean_m']:.3f} m, max "
                 f"{q['path_error_max_m']:.2f} m; toe sliding {q['foot_sliding_m_s']:.3f} m/s", fontsize=9)
    ax.set_xlabel("m (character's start frame)")
    fig.tight_layout()
    return save(fig, out_path)


def suite_grid(out_path, items):
    """items: [(name, data, record)] in a grid of top-down plots."""
    cols = 3
    rows = int(np.ceil(len(items) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 3.9 * rows), squeeze=False)
    for ax, (name, d, record) in zip(axes.ravel(), items):
        q = record["quality"]
        topdown(ax, d, f"{name}: path error mean {q['path_error_mean_m']:.2f} m, max {q['path_error_max_m']:.2f} m")
    for ax in axes.ravel()[len(items):]:
        ax.axis("off")
    mode = items[0][2]["mode"] if items else ""
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False)
    fig.suptitle(f"Path suite from above ({mode} facing), in the character's start frame (m)", fontsize=11)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return save(fig, out_path)
