"""Where built databases live between operators: in memory, backed by the .npz cache."""

import os

from ..core import database, database_cache

_databases = {}


def put(db):
    _databases[db.key] = db


def get(key, cache_dir=None):
    """The database with this cache key, from memory or the cache directory; else None.
    A cache file that fails its checks (core.database_cache.read) is deleted, so that it is
    rebuilt and never read again; the reason is kept for `take_cache_problem`."""
    if not key:
        return None
    db = _databases.get(key)
    if db is None and cache_dir:
        path = database_cache.cache_path(cache_dir, key)
        db, problem = database_cache.read(path, expected_key=key)
        if problem:
            _discard(path, problem)
        if db is not None:
            _databases[key] = db
    return db


_problems = []


def _discard(path, problem):
    try:
        os.remove(path)
        _problems.append(f"the cache file '{os.path.basename(path)}' was unusable ({problem}); it was deleted "
                         f"and the database rebuilt")
    except OSError as e:
        _problems.append(f"the cache file '{path}' is unusable ({problem}) and cannot be deleted ({e.strerror}); "
                         f"the database was rebuilt")


def take_cache_problem():
    """The message about the last unusable cache file met since the last call, or None."""
    problem = _problems[-1] if _problems else None
    _problems.clear()
    return problem


def drop(key):
    """Forget the database with this cache key in memory (its cache file stays)."""
    _databases.pop(key, None)


def clear():
    _databases.clear()


def load_or_build(clips, cache_dir, fps, mirror, weights, role_overrides, progress=None):
    """(db, from_cache, cache_error): the cached database for these clips and settings, or a
    fresh build saved to the cache (over an unusable cache file, which is reported). A cache
    that cannot be written is reported, not fatal."""
    key = database_cache.content_key(clips, fps, mirror, weights, role_overrides)
    take_cache_problem()
    db = get(key, cache_dir)
    if db is not None:
        return db, True, None
    cache_error = take_cache_problem()
    db = database.build(clips, fps, mirror, weights, role_overrides, progress)
    db.key = key
    put(db)
    if cache_dir:
        try:
            database_cache.save(db, database_cache.cache_path(cache_dir, key))
        except OSError as e:
            cache_error = f"could not write the cache in '{cache_dir}' ({e.strerror}); the database is kept in memory"
    return db, False, cache_error


def cache_files(cache_dir):
    if not cache_dir or not os.path.isdir(cache_dir):
        return []
    return sorted(f for f in os.listdir(cache_dir) if f.startswith("database-") and f.endswith(".npz"))
