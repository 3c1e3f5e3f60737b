"""The database's cache file: the content key of everything a database depends on, and
its .npz format (no pickles), checked on read (format version, key, shapes, finite
values, indices in range) so that a damaged or stale file is rebuilt, never used.
"""

import hashlib
import os
import zipfile

import numpy as np

from . import defaults
from . import features as feat
from . import gait, npz
from .database import Database
from .body_map import CAPTURE_ROLES

FORMAT_VERSION = 11


def content_key(clips, fps, mirror, weights=None, role_overrides=None):
    """Hex digest of everything the database depends on."""
    h = hashlib.sha256()
    h.update(f"v{FORMAT_VERSION} fps={fps} mirror={bool(mirror)}".encode())
    h.update(repr(sorted({**defaults.FEATURE_WEIGHTS, **(weights or {})}.items())).encode())
    h.update(repr(sorted((role_overrides or {}).items())).encode())
    for clip in clips:
        h.update(clip.name.encode() + b"\0" + repr(float(clip.fps)).encode())
        h.update(b"tags:" + ",".join(clip.tags).encode())
        h.update("\0".join(clip.skeleton.names).encode())
        for a in (clip.skeleton.parents, clip.skeleton.rest, clip.rotations, clip.root_location, clip.matrix_world):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        if clip.locations is not None:         # bones other than the root with a location (before body_rooted)
            h.update(b"locations:" + np.ascontiguousarray(clip.locations, dtype=np.float64).tobytes())
    return h.hexdigest()[:32]


_SCALARS = ("fps",)
_LISTS = ("bone_names", "clip_names", "clip_tags")


def save(db, path):
    """Write `db` to an .npz file atomically (no pickles)."""
    arrays = {k: v for k, v in vars(db).items() if isinstance(v, np.ndarray)}
    arrays["fps"] = np.array(db.fps)
    arrays["bone_names"] = np.array(db.bone_names, dtype=str)
    arrays["clip_names"] = np.array(db.clip_names, dtype=str)
    arrays["clip_tags"] = np.array(db.clip_tags, dtype=str)
    arrays["role_names"] = np.array(list(db.roles), dtype=str)
    arrays["role_bones"] = np.array(list(db.roles.values()), dtype=np.int64)
    arrays["key"] = np.array(db.key)
    arrays["format_version"] = np.array(FORMAT_VERSION)
    npz.save_atomic(path, arrays)


# What np.load and the checks below raise for a missing, truncated, corrupt or foreign file.
CACHE_READ_ERRORS = (OSError, EOFError, KeyError, TypeError, ValueError, IndexError, zipfile.BadZipFile)


class CacheError(ValueError):
    """A cache file that must not be used; the message says why."""


def read(path, expected_key=None):
    """(Database, None) from the cache file `path`; (None, None) when there is no file;
    (None, reason) when the file is damaged, of another format version or key, or fails
    the consistency checks (_check_consistent): such a file must be rebuilt."""
    if not os.path.isfile(path):
        return None, None
    try:
        with np.load(path, allow_pickle=False) as data:
            version = int(data["format_version"])
            if version != FORMAT_VERSION:
                raise CacheError(f"format version {version}, this add-on writes {FORMAT_VERSION}")
            key = str(data["key"])
            if expected_key is not None and key != expected_key:
                raise CacheError(f"it holds the database {key[:8]}..., not {expected_key[:8]}...")
            fields = {}
            for name in Database.__dataclass_fields__:
                if name in ("roles", "key"):
                    continue
                value = data[name]
                fields[name] = [str(s) for s in value] if name in _LISTS else (
                    float(value) if name in _SCALARS else np.array(value))
            roles = {str(r): int(b) for r, b in zip(data["role_names"], data["role_bones"])}
        db = Database(roles=roles, key=key, **fields)
        _check_consistent(db)
        return db, None
    except CacheError as e:
        return None, str(e)
    except CACHE_READ_ERRORS as e:   # truncated, corrupt or foreign
        return None, f"unreadable ({type(e).__name__}: {str(e)[:80]})"


def load(path, expected_key=None):
    """The Database in `path`, or None if it is missing, corrupt, foreign or stale."""
    return read(path, expected_key)[0]


def _check_consistent(db):
    """Raise CacheError unless every array of `db` has its shape, finite values and
    in-range indices (what the search and the bake index with)."""
    n, bones = db.frame_count, len(db.bone_names)
    clips = len(db.clip_names)
    shapes = {"rotations": (n, bones, 4), "bone0_position": (n, 3), "bone0_rotation": (n, 4),
              "root_position": (n, 2), "root_heading": (n,), "root_velocity": (n, 2),
              "root_angular_velocity": (n,), "features": (n, feat.FEATURE_SIZE),
              "feature_mean": (feat.FEATURE_SIZE,), "feature_scale": (feat.FEATURE_SIZE,), "contacts": (n, 2),
              "toe_height": (n, 2), "toe_speed": (n, 2), "gait": (n,), "candidate": (n,), "clip_index": (n,),
              "frame_index": (n,), "parents": (bones,), "rest": (bones, 4, 4), "clip_starts": (clips + 1,),
              "clip_mirrored": (clips,), "clip_source_fps": (clips,)}
    for name, shape in shapes.items():
        if getattr(db, name).shape != shape:
            raise CacheError(f"{name} has the shape {getattr(db, name).shape}, expected {shape}")
    for name in shapes:
        value = getattr(db, name)
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise CacheError(f"{name} holds NaN or infinite values")
    if n == 0 or not np.any(db.candidate):
        raise CacheError("it holds no candidate frames")
    if not np.all(db.feature_scale > 0) or not np.all(db.clip_source_fps > 0) or db.fps <= 0:
        raise CacheError("a scale or frame rate is not positive")
    if not all(-1 <= p < i for i, p in enumerate(db.parents)):
        raise CacheError("a bone's parent index is out of range")
    if not set(CAPTURE_ROLES) <= set(db.roles) or not all(0 <= b < bones for b in db.roles.values()):
        raise CacheError(f"the bone roles {db.roles} do not index its {bones} bones")
    starts = db.clip_starts
    if starts[0] != 0 or starts[-1] != n or np.any(np.diff(starts) <= 0):
        raise CacheError("its clip table is out of order")
    if np.any(db.clip_index != np.repeat(np.arange(clips), np.diff(starts))) or \
            np.any(db.frame_index != np.arange(n) - starts[db.clip_index]):
        raise CacheError("its clip and frame indices do not match the clip table")
    if not np.all(np.isin(db.gait, (gait.STAND, gait.WALK, gait.RUN))):
        raise CacheError("a gait label is out of range")
    if len(db.clip_tags) != clips:
        raise CacheError(f"it holds gait tags for {len(db.clip_tags)} of its {clips} clips")


def cache_path(directory, key):
    return os.path.join(directory, f"database-{key}.npz")
