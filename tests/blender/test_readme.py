"""The README says where the settings are as the panels draw them (issue 24 item 8: Foot
Locking was documented under *Bake > Matching*, but the Bake panel itself draws it).
(The README's batch example is run by test_batch_bake.py.)"""

import re

import bpy

from conftest import REPO_DIR
from test_ui import CheckedLayout, FakePanel

PANELS = {"Bake": "MOTION_MATCHING_PT_bake", "Bake > Matching": "MOTION_MATCHING_PT_bake_advanced"}


def drawn_labels(panel):
    """{UI name: property} of the scene settings the panel draws."""
    log = []
    getattr(bpy.types, panel).draw(FakePanel(CheckedLayout(log)), bpy.context)
    rna = bpy.types.Scene.bl_rna.properties["motion_matching"].fixed_type.properties
    return {rna[prop].name: prop for kind, prop in log if kind == "prop" and prop in rna}


def settings_paragraph():
    """The README's paragraph on the bake settings, cut where it names a panel (*Bake*,
    *Bake > Matching*): [(panel, the text after it up to the next panel named)]."""
    text = REPO_DIR.joinpath("README.md").read_text()
    paragraph = next(p for p in text.split("\n\n") if p.startswith("Settings worth knowing"))
    pieces = re.split(r"\*(Bake(?: > \w+)?)\*", " ".join(paragraph.split()))
    return list(zip(pieces[1::2], pieces[2::2]))


def test_the_readme_names_each_bake_setting_under_the_panel_that_draws_it(addon, scene):
    drawn = {panel: drawn_labels(cls) for panel, cls in PANELS.items()}
    assert "Foot Locking" in drawn["Bake"] and "Foot Locking" not in drawn["Bake > Matching"], drawn
    every = set().union(*drawn.values())
    named = {}
    for panel, text in settings_paragraph():
        assert panel in PANELS, panel
        for label in every:
            if re.search(rf"(?<![\w-]){re.escape(label)}(?![\w-])", text, re.IGNORECASE):
                named.setdefault(label, set()).add(panel)
    assert "Foot Locking" in named, named
    wrong = {label: panels for label, panels in named.items() if any(label not in drawn[p] for p in panels)}
    assert not wrong, f"the README names these under a panel that does not draw them: {wrong}"
