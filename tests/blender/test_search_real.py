"""The search with the matcher's row costs on the real bundled database: every search that
bakes of suite paths make (query, exclusions, gait and repetition costs) gets the exhaustive
best from the index the bake uses, from the brute scan and from the k-d boxes."""

import bpy  # noqa: F401  (Blender tests: the add-on fixture loads it)
import pytest

from devkit import harness, path_suite
from devkit.search_features import exhaustive

PATHS = ("zigzag", "run_20m", "slow_then_fast")   # walks, a run and a change of gait: gait costs matter


@pytest.fixture(scope="module")
def world(addon):
    db = harness.sample_scene(addon, 30)
    return db, harness.make_character()


@pytest.mark.parametrize("facing", ["TANGENT", "PACE"])
def test_every_search_of_a_bake_is_the_exhaustive_best(addon, world, facing, monkeypatch):
    db, target = world
    search, bake = addon.core.search, addon.bridge.bake
    features = db.normalised_features
    used = bake.search_index(db)
    others = [search.SearchIndex(features, db.candidate, method=m) for m in ("brute", "boxes")]
    checked = {"searches": 0, "costed": 0}

    class Checked:
        """The bake's index; each search is also answered by the others and exhaustively."""
        method = used.method

        def __init__(self):
            self.prepared = {}

        def row_cost(self, cost):
            prepared = used.row_cost(cost)
            self.prepared[id(prepared.per_frame)] = [o.row_cost(cost) for o in others]
            return prepared

        def nearest(self, query, exclude=(), cost=None):
            got = used.nearest(query, exclude, cost)
            want = exhaustive(search, features, db.candidate, query, exclude, cost.dense())
            assert got == want
            for other, base in zip(others, self.prepared[id(cost.per_frame)]):
                same = base.plus(cost.sparse_frames, cost.sparse_max) if len(cost.sparse_frames) else base
                assert other.nearest(query, exclude, same) == want, other.method
            checked["searches"] += 1
            checked["costed"] += bool(cost.dense().any())
            return got

    wrapper = Checked()
    monkeypatch.setattr(bake, "search_index", lambda db: wrapper)
    position, heading = harness.character_start(addon, target)
    for name in PATHS:
        points, times = path_suite.SUITE[name]()
        harness.make_path(addon, path_suite.place(points, position, heading), times)
        result = harness.bake(addon, target=target, facing=facing, write_action=False)
        assert result.simulation.search_count > 50
    assert checked["searches"] > 200 and checked["costed"] > 100
