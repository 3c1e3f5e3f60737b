# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators: one feature per module, each with its own classes and register()."""

from . import import_mocap, build_database, train_pace_network, add_path, bake, marks

_modules = (import_mocap, build_database, train_pace_network, add_path, bake, marks)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
