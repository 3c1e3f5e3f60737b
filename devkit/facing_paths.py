"""PACE against TANGENT facing, path by path (benchmarks/bench_facing_paths.py's, which its
docstring explains; the bake tests compare the two the same way)."""

import numpy as np

from . import goals, path_suite

MODES = ("TANGENT", "PACE")
FIGURES = ("path_error_mean_m", "path_error_max_m", "facing_error_mean_deg", "speed_mean_m_s",
           "desired_speed_mean_m_s")
SKIP_S = goals.SKIP_S_BY_PATH
FINISHED_M = goals.END_DISTANCE_M    # a bake that ends further from the path's end did not finish it


def path_sets(count=20, seed=7):
    """{set name: {path name: (points, times)}}: the bake suite, `count` corner walks,
    `count` smooth walks, and the corner walks again without drawing time (times None:
    the scene's Speed, shaped by the pace network under PACE)."""
    suite = {name: make() for name, make in path_suite.SUITE.items()}
    random = path_suite.random_paths(count, seed)
    corners = {n: p for n, p in random.items() if n.startswith("corner")}
    return {"suite": suite, "corners": corners,
            "smooth": {n: p for n, p in random.items() if n.startswith("smooth")},
            "corners_untimed": {n: (points, None) for n, (points, _) in corners.items()}}


def compare(addon, db, target, sets, log=print):
    """{set: {"paths": {path: {mode: figures}}, "summary": {figure: paired summary}}}."""
    from . import harness
    out = {}
    for set_name, paths in sets.items():
        per_path = {}
        for name, (points, times) in paths.items():
            per_path[name] = {mode: harness.bake_figures(addon, db, target, points, times, mode,
                                                         skip_s=goals.skip_s(name)) for mode in MODES}
        out[set_name] = {"paths": per_path, "summary": paired_summary(per_path)}
        s = out[set_name]["summary"]
        log(f"  {set_name:15s} finished {s['finished']['TANGENT']}->{s['finished']['PACE']} of {len(per_path)}"
            + ("" if s["stall_recoveries"] is None else
               f", stall recoveries {s['stall_recoveries']['TANGENT']}->{s['stall_recoveries']['PACE']}")
            + "  " + "  ".join(f"{k} {s[k]['tangent_mean']:.3f}->{s[k]['pace_mean']:.3f} "
                               f"(lower {s[k]['better']}, higher {s[k]['worse']})" for k in FIGURES))
    return out


def paired_summary(per_path, tolerance=1e-9):
    """Per figure: mean under each mode, the mean PACE - TANGENT difference and on how
    many paths PACE is better (lower), worse (higher) or equal."""
    summary = {}
    for key in FIGURES:
        t = np.array([p["TANGENT"][key] for p in per_path.values()])
        p = np.array([p["PACE"][key] for p in per_path.values()])
        d = p - t
        summary[key] = dict(tangent_mean=float(t.mean()), pace_mean=float(p.mean()), mean_difference=float(d.mean()),
                            better=int(np.sum(d < -tolerance)), worse=int(np.sum(d > tolerance)),
                            equal=int(np.sum(np.abs(d) <= tolerance)), paths=len(d))
    summary["finished"] = {mode: int(sum(p[mode]["end_distance_m"] <= FINISHED_M for p in per_path.values()))
                           for mode in MODES}
    # Forced jumps out of a stall (core.matching.Simulation.stall_recoveries), where the
    # figures carry them; None where they do not.
    known = all("stall_recoveries" in f for p in per_path.values() for f in p.values())
    summary["stall_recoveries"] = {mode: int(sum(p[mode]["stall_recoveries"] for p in per_path.values()))
                                   for mode in MODES} if known else None
    return summary
