"""The paper's Fig. 4 as numbers: future facing from the pace network against the path
tangent heuristic, on clips the network never saw.

    python benchmarks/bench_pace.py [--output out/bench] [--database db.npz] [--epochs N]

Leave-one-clip-out per gait: fold i trains without the i-th held-out clip of every gait
(walk, run, turn, sideways, backwards) and their mirrors, then runs the network causally
over each held-out clip and its mirror. At every moving frame t + h (h = the query's
future times 1/3, 2/3, 1 s) the predicted facing is the true travel tangent at t + h
rotated by the offset predicted at t ('bake': as bakes use it, after the offset gate and
turned from the true facing at t no faster than the network's turn-rate envelope); the
tangent heuristic is the tangent itself ('limited_tangent': under the envelope alone);
'hold' keeps the facing offset the motion has at t (a simple persistence baseline). The error is the absolute angle to the real facing,
in degrees, over every moving frame t + h, and again over those where the root already
moved at t (before a motion starts, no causal model can tell a sidestep from a walk).
Also reported per gait: the mean absolute error of the predicted speed (SPEED_AHEAD_S
ahead).

Writes pace_facing.json and pace_facing.png to the output directory. Everything runs on
the add-on's own core modules (loaded once, as Blender loads the extension, by
harness.load_addon): without --database it imports the bundled ACCAD clips and builds
the database; with it, it loads that .npz with the add-on's core.database. Runs in about
a minute on two CPU cores.
"""

import argparse
import importlib
import json
import pathlib
import platform
import sys
import time


import numpy as np  # noqa: E402

# Held-out clips per gait; fold i leaves out the i-th clip of every gait at once.
GAITS = {
    "walk": ("Male2_B3_Walk", "Male2_B2_WalkToStand", "Male2_B1_StandToWalk"),
    "run": ("Male2_C3_Run", "Male2_C4_RunToWalk", "Male2_C5_WalkToRun"),
    "turn": ("Male2_B9_WalkTurnLeft90", "Male2_C13_RunTurnLeft135", "Male2_B12_WalkTurnRight90"),
    "sideways": ("Male2_B22_SideStepLeft", "Male2_C25_QuickSidestepRight", "Male2_B23_SideStepRight"),
    "backwards": ("Male2_B5_WalkBackwards", "Male2_C7_RunBackwards", "Male2_B4_StandToWalkBackwards"),
}
METHODS = ("network", "bake", "tangent", "limited_tangent", "hold")


def core_module(addon, name):
    """The add-on's core module `name` (core.pace_data, core.pace_train, ...)."""
    return importlib.import_module(f"{addon.__name__}.core.{name}")


def train_settings(addon, **changes):
    """The add-on's pace_train.TrainSettings, with the fields given (not None) changed."""
    return core_module(addon, "pace_train").TrainSettings(**{k: v for k, v in changes.items() if v is not None})


def evaluate_fold(addon, db, held_out, settings):
    """Errors (degrees) per held-out clip name: {name: {method: (M,) array}} pooled over the
    query's future horizons, and the training seconds."""
    pace = core_module(addon, "pace_data")
    result = core_module(addon, "pace_train").train(db, leave_out=held_out, settings=settings)
    network = result.network
    query_horizons = [k for k, h in enumerate(network.horizons_s) if h > 0.2]
    out = {}
    for c, name in enumerate(db.clip_names):
        if pace.base_clip_name(name) not in held_out:
            continue
        sequence = pace.clip_sequence(db, c, network.horizons_s)
        errors = pace.facing_errors(network, sequence)
        out[name] = {m: np.degrees(np.concatenate([errors[m][k] for k in query_horizons])) for m in METHODS}
        out[name]["moving_now"] = np.concatenate([errors["moving_now"][k] for k in query_horizons])
        out[name]["per_horizon"] = {m: [float(np.degrees(np.mean(errors[m][k]))) if len(errors[m][k]) else None
                                        for k in range(len(network.horizons_s))] for m in METHODS}
        out[name]["pace"] = pace_errors(network, sequence)
    return out, result.seconds


def pace_errors(network, sequence):
    """Mean absolute error of the predicted speed (m/s, the last output, SPEED_AHEAD_S
    ahead), network vs keeping the current average speed (the input)."""
    outputs = network.forward(sequence.inputs)
    valid = sequence.mask[:, -1]
    speed = sequence.targets[valid, -1]
    return {"speed_mae_m_s": float(np.mean(np.abs(outputs[valid, -1] - speed))),
            "speed_hold_mae_m_s": float(np.mean(np.abs(sequence.inputs[valid, 1] - speed)))}


def summarise(addon, per_clip):
    """Per gait: mean and median error per method, sample count, and per-clip means."""
    pace = core_module(addon, "pace_data")
    gait_of = {clip: gait for gait, clips in GAITS.items() for clip in clips}
    summary = {}
    for gait in GAITS:
        names = [n for n in per_clip if gait_of[pace.base_clip_name(n)] == gait]
        pooled = {m: np.concatenate([per_clip[n][m] for n in names]) for m in METHODS}
        moving = np.concatenate([per_clip[n]["moving_now"] for n in names])
        summary[gait] = {
            "clips": names,
            "samples": int(len(pooled["network"])),
            "mean_deg": {m: float(np.mean(pooled[m])) for m in METHODS},
            "median_deg": {m: float(np.median(pooled[m])) for m in METHODS},
            "moving_now_samples": int(np.count_nonzero(moving)),
            "moving_now_mean_deg": {m: float(np.mean(pooled[m][moving])) if moving.any() else None
                                    for m in METHODS},
            "pace": {k: float(np.mean([per_clip[n]["pace"][k] for n in names])) for k in per_clip[names[0]]["pace"]},
            "per_clip_mean_deg": {n: {m: float(np.mean(per_clip[n][m])) for m in METHODS} for n in names},
            "per_clip_per_horizon_deg": {n: per_clip[n]["per_horizon"] for n in names},
        }
    return summary


def plot(addon, summary, path):
    pace = core_module(addon, "pace_facing")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    gaits = list(summary)
    x = np.arange(len(gaits))
    width = 0.16
    colours = {"network": "tab:blue", "bake": "tab:cyan", "tangent": "tab:orange", "limited_tangent": "tab:olive",
               "hold": "tab:gray"}
    labels = {"network": "pace network",
              "bake": f"as baked (gate {pace.GATE_START_DEG:.0f}-{pace.GATE_FULL_DEG:.0f} deg, turn-rate envelope)",
              "tangent": "path tangent", "limited_tangent": "path tangent under the envelope",
              "hold": "hold current offset"}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4), sharey=True)
    panels = (("mean_deg", "every moving frame ahead"), ("moving_now_mean_deg", "already moving now"))
    for ax, (key, title) in zip(axes, panels):
        for j, m in enumerate(METHODS):
            values = [summary[g][key][m] or 0.0 for g in gaits]
            bars = ax.bar(x + (j - 2.0) * width, values, width, label=labels[m], color=colours[m])
            ax.bar_label(bars, fmt="%.0f", fontsize=7, padding=1)
        ax.set_xticks(x, gaits)
        ax.set_title(title, fontsize=10)
        ax.spines[["top", "right"]].set_visible(False)
    axes[0].set_ylabel("future facing error (degrees, mean)")
    axes[0].legend(frameon=False)
    fig.suptitle("Future facing on held-out clips, 1/3 to 1 s ahead (the paper's Fig. 4): "
                 "pace network vs path tangent")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default="out/bench", help="directory for pace_facing.json and .png")
    parser.add_argument("--database", help="a database .npz (core.database_cache.save); default: build ACCAD")
    parser.add_argument("--epochs", type=int, default=None, help="default: pace_train.TrainSettings'")
    parser.add_argument("--hidden", type=int, default=None, help="default: pace_train.TrainSettings'")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--folds", type=int, default=None, help="run only the first N folds")
    args = parser.parse_args(argv)

    started = time.perf_counter()
    from devkit import harness
    addon = harness.load_addon()
    if args.database:
        db = addon.core.database_cache.load(args.database)
    else:
        harness.import_database_scene()
        db = harness.database(addon)
    if db is None:
        raise SystemExit(f"cannot read the database {args.database}")
    settings = train_settings(addon, epochs=args.epochs, hidden_size=args.hidden, seed=args.seed)
    fold_count = min(len(c) for c in GAITS.values())
    if args.folds:
        fold_count = min(fold_count, args.folds)
    per_clip, train_seconds = {}, []
    for fold in range(fold_count):
        held_out = tuple(clips[fold] for clips in GAITS.values())
        out, seconds = evaluate_fold(addon, db, held_out, settings)
        per_clip.update(out)
        train_seconds.append(seconds)
        print(f"fold {fold + 1}/{fold_count}: trained in {seconds:.1f} s without {', '.join(held_out)}",
              flush=True)
    summary = summarise(addon, per_clip)
    report = {
        "description": "Future facing error (degrees) on held-out clips and their mirrors, pooled over "
                       "1/3, 2/3 and 1 s ahead; network vs path tangent vs holding the current offset",
        "settings": vars(settings), "folds": fold_count, "training_seconds": train_seconds,
        "total_seconds": time.perf_counter() - started, "python": sys.version.split()[0],
        "machine": platform.machine(), "gaits": summary,
    }
    output = pathlib.Path(args.output)
    output.mkdir(parents=True, exist_ok=True)
    (output / "pace_facing.json").write_text(json.dumps(report, indent=2))
    plot(addon, summary, output / "pace_facing.png")
    heading = " ".join(f"{m:>8s}" for m in METHODS)
    print(f"{'gait':10s} {heading}   already moving: {heading}  (mean degrees)")
    for gait, s in summary.items():
        print(f"{gait:10s} " + " ".join(f"{s['mean_deg'][m]:8.1f}" for m in METHODS) + " " * 19
              + " ".join(f"{s['moving_now_mean_deg'][m]:8.1f}" for m in METHODS))
    print(f"wrote {output / 'pace_facing.json'} and {output / 'pace_facing.png'} "
          f"in {report['total_seconds']:.0f} s")
    return report


if __name__ == "__main__":
    main()
