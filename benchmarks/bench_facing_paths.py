"""PACE against TANGENT facing, path by path: the bake suite and random corner and smooth
walks, baked both ways (simulated and posed as the operator does, foot locking on, no
action written), compared pair by pair on path error and facing error.

    python benchmarks/bench_facing_paths.py [--count 20] [--json out.json]

One motion-matching decision that goes another way changes a whole bake, so single paths
differ by chance in both directions (the suite's zigzag and its mirror image differ by 4
degrees of facing error under the same model); the random sets show what is systematic.
Used by run_all.py.
"""

import argparse
import json
import pathlib

from devkit.facing_paths import compare, path_sets


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=20, help="random paths of each kind")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    from devkit import harness
    import bpy
    addon = harness.load_addon()
    harness.import_database_scene()
    target = harness.make_character()
    db = addon.bridge.store.get(bpy.context.scene.motion_matching.database_key)
    result = compare(addon, db, target, path_sets(args.count))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
