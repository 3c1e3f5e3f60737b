# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators: one feature per module, each with its own classes and register()."""

from .. import preferences
from ..bridge import preview
from . import import_mocap, build_database, train_pace_network, add_path, bake, bake_all, marks, live

_modules = (import_mocap, build_database, train_pace_network, add_path, bake, bake_all, marks, live)


def register():
    for module in _modules:
        module.register()
    # The overlay's bake preview reads the cache directory from the preferences through this
    # (bridge/ reads no preferences).
    preview.cache_directory = preferences.usable_cache_directory


def unregister():
    preview.cache_directory = None
    for module in reversed(_modules):
        module.unregister()
