"""Cache files are checked on load (core.database_cache.read): a damaged one says why and is not used."""

import dataclasses

import numpy as np
import pytest

from core import database, database_cache
from test_matching import walking_clip
from test_skeleton_fk_features import leg_rig


@pytest.fixture(scope="module")
def db():
    rig = leg_rig()
    built = database.build([walking_clip(rig, "walk", 1.3, 0.0), walking_clip(rig, "turn", 1.3, 0.4)], 30.0)
    built.key = "k" * 32
    return built


def damaged(db, **changes):
    return dataclasses.replace(db, **changes)


def with_nan(array, index):
    out = np.array(array, dtype=np.float64 if array.dtype.kind == "f" else array.dtype)
    out[index] = np.nan
    return out.astype(array.dtype)


@pytest.mark.parametrize("change, reason", [
    (lambda d: damaged(d, rotations=with_nan(d.rotations, (5, 2, 0))), "rotations holds NaN"),
    (lambda d: damaged(d, features=with_nan(d.features, (7, 3))), "features holds NaN"),
    (lambda d: damaged(d, feature_scale=with_nan(d.feature_scale, 0)), "feature_scale holds NaN"),
    (lambda d: damaged(d, roles={**d.roles, "left_toe": 40}), "bone roles"),
    (lambda d: damaged(d, roles={k: v for k, v in d.roles.items() if k != "hips"}), "bone roles"),
    (lambda d: damaged(d, parents=np.array([-1, 0, 0, 2, 3, 4, 0, 6, 7, 12])), "parent index is out of range"),
    (lambda d: damaged(d, rotations=d.rotations[:-3]), "rotations has the shape"),
    (lambda d: damaged(d, clip_starts=d.clip_starts[::-1].copy()), "clip table"),
    (lambda d: damaged(d, clip_index=np.zeros_like(d.clip_index)), "clip and frame indices"),
    (lambda d: damaged(d, frame_index=d.frame_index + 1), "clip and frame indices"),
    (lambda d: damaged(d, candidate=np.zeros_like(d.candidate)), "no candidate frames"),
    (lambda d: damaged(d, gait=np.full_like(d.gait, 9)), "gait label"),
    (lambda d: damaged(d, feature_scale=np.zeros_like(d.feature_scale)), "not positive"),
])
def test_a_damaged_cache_is_refused_with_the_reason(db, tmp_path, change, reason):
    path = str(tmp_path / "db.npz")
    database_cache.save(change(db), path)
    loaded, problem = database_cache.read(path, expected_key=db.key)
    assert loaded is None and reason in problem, problem
    assert database_cache.load(path) is None


def test_version_key_and_missing_file(db, tmp_path):
    path = str(tmp_path / "db.npz")
    assert database_cache.read(path) == (None, None)              # no file: nothing to report
    database_cache.save(db, path)
    loaded, problem = database_cache.read(path, expected_key=db.key)
    assert problem is None and loaded.frame_count == db.frame_count
    assert "not jjjjjjjj" in database_cache.read(path, expected_key="j" * 32)[1]
    with np.load(path) as data:
        arrays = dict(data)
    arrays["format_version"] = np.array(database_cache.FORMAT_VERSION - 1)
    np.savez(path, **arrays)
    assert f"format version {database_cache.FORMAT_VERSION - 1}" in database_cache.read(path)[1]
    with open(path, "wb") as f:
        f.write(b"not a cache")
    assert "unreadable" in database_cache.read(path)[1]
