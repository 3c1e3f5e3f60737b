# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators: one feature per module, each with its own classes and register()."""

from . import import_mocap, build_database, train_pace_network, add_path, bake, marks, live

_modules = (import_mocap, build_database, train_pace_network, add_path, bake, marks, live)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
