"""Issue 24 item 5 and issue 25 item 7: Live re-bakes when anything a bake reads changes
(the settings, the marks, the target's Bone Map), from Python as from the UI, and never
dies silently. Driven as the other live tests are: headless, the depsgraph handler bakes
at once on `view_layer.update()`; the UI's live session is driven with fake events."""

import dataclasses
from types import SimpleNamespace

import bpy
import pytest

from devkit import directing as bench_directing, harness

FPS = 24


@pytest.fixture(scope="module")
def world(addon):
    """(target, path object, the target's own action and slot) on the sample scene, Constant speed."""
    harness.sample_scene(addon, FPS)
    target = harness.make_character()
    bpy.context.scene.motion_matching.speed_mode = 'CONSTANT'
    ob = bench_directing.straight(addon, harness, target, 6.0)
    ad = target.animation_data
    return target, ob, (ad.action, ad.action_slot)


@pytest.fixture
def live_on(addon, world):
    """(target, path object, the first live result's digest) with Live on and its first bake
    done; every setting, mark and Bone Map value put back after."""
    target, ob, (action, slot) = world
    settings = bpy.context.scene.motion_matching
    names = ("speed_mode", "speed", "direction_mode", "use_foot_locking", "frame_start", "max_duration",
             "use_mirror", "show_overlay")
    saved = {name: getattr(settings, name) for name in names}
    bone_map = target.data.motion_matching_bone_map
    saved_map = {name: getattr(bone_map, name) for name in ("hips", "use_reference_frame", "reference_frame")}
    addon.bridge.live.forget()                                       # the last test's live bake is gone
    settings.live = True
    bpy.context.view_layer.update()                                   # the handler bakes
    first = live_result(addon, target)
    try:
        yield target, ob, first
    finally:
        settings.live = False
        for name, value in saved.items():
            setattr(settings, name, value)
        for name, value in saved_map.items():
            setattr(bone_map, name, value)
        ob.motion_matching_marks.clear()
        target.animation_data.action, target.animation_data.action_slot = action, slot
        for a in [a for a in bpy.data.actions if a.get(addon.bridge.live.LIVE_MARK)]:
            bpy.data.actions.remove(a)


def live_result(addon, target):
    """The digest of the live result the target wears, asserting it is the only live result,
    the bake of the scene as it is now, and named by the status."""
    live = addon.bridge.live
    action = target.animation_data.action
    assert action.get(live.LIVE_MARK), (action.name, live.status())
    assert [a for a in bpy.data.actions if a.get(live.LIVE_MARK)] == [action]       # the last one replaced
    assert action[live.LIVE_KEY] == live.key_digest(live.signature(bpy.context.scene)), live.status()
    assert live.status()[0] == f"Live: baked '{action.name}' in {live.status()[1]:.2f} s", live.status()
    return action[live.LIVE_KEY]


def rebaked(addon, target, before):
    """The digest of the live result after a depsgraph update, asserting it is not `before`'s."""
    bpy.context.view_layer.update()
    after = live_result(addon, target)
    assert after != before
    return after


SETTING_CHANGES = [("speed_mode", 'DRAWN'), ("speed", 1.1), ("direction_mode", 'PACE'),
                   ("use_foot_locking", False), ("frame_start", 5), ("max_duration", 20.0)]


@pytest.mark.parametrize("name, value", SETTING_CHANGES, ids=[name for name, _ in SETTING_CHANGES])
def test_live_rebakes_when_a_bake_setting_changes_from_python(addon, live_on, name, value):
    target, _, first = live_on
    settings = bpy.context.scene.motion_matching
    end = target.animation_data.action.frame_range[1]
    assert getattr(settings, name) != value
    setattr(settings, name, value)
    rebaked(addon, target, first)
    after = target.animation_data.action
    if name == "frame_start":                                          # the bake read the new value
        assert abs(after.frame_range[1] - (end + 4)) <= 2, (end, tuple(after.frame_range))
    bpy.context.view_layer.update()                                    # nothing changed since: no bake
    assert target.animation_data.action == after


def test_live_rebakes_when_a_mark_is_added_and_when_it_is_edited(addon, live_on):
    target, ob, first = live_on
    assert bpy.ops.motion_matching.add_mark(distance=3.0) == {'FINISHED'}
    with_mark = rebaked(addon, target, first)
    end = target.animation_data.action.frame_range[1]
    ob.motion_matching_marks[0].hold = 1.0
    rebaked(addon, target, with_mark)
    held = target.animation_data.action.frame_range[1]
    assert held > end + 0.5 * FPS, (end, held)                          # the bake read the hold


def test_live_rebakes_when_the_targets_bone_map_is_edited(addon, live_on):
    target, _, first = live_on
    bone_map = target.data.motion_matching_bone_map
    bone_map.use_reference_frame = True
    with_reference = rebaked(addon, target, first)
    bone_map.reference_frame = 2
    with_frame = rebaked(addon, target, with_reference)
    bone_map.hips = addon.bridge.target.start_roles(target, harness.database(addon), bpy.context.scene)["hips"]
    rebaked(addon, target, with_frame)


def test_settings_a_bake_does_not_read_do_not_rebake(addon, live_on):
    target, _, first = live_on
    live = addon.bridge.live
    settings = bpy.context.scene.motion_matching
    key = live.signature(bpy.context.scene)
    settings.use_mirror = not settings.use_mirror                     # the database's, until it is built again
    settings.show_overlay = not settings.show_overlay
    bpy.context.view_layer.update()
    now = live.signature(bpy.context.scene)
    assert now == key, [(a, b) for a, b in zip(key, now) if a != b]
    assert target.animation_data.action[live.LIVE_KEY] == first


def test_the_live_signature_holds_every_request_field_the_bake_reads(addon, world):
    request, live = addon.bridge.request, addon.bridge.live
    scene = bpy.context.scene
    not_read = set(live.NOT_SCENE_INPUTS)
    fields = {f.name for f in dataclasses.fields(request.BakeRequest)}
    assert not_read < fields
    scene.motion_matching.live = True
    try:
        names = {name for name, _ in live.signature(scene)[1:]}
    finally:
        scene.motion_matching.live = False
    assert names == fields - not_read, names ^ (fields - not_read)


def test_a_failed_live_bake_says_why_and_the_next_edit_bakes_again(addon, live_on, monkeypatch):
    """A bug in the bake (not a MotionMatchingError): Live is not left busy, its status says
    what failed, the last live result stays on the target, and the next edit bakes again."""
    target, _, first = live_on
    live = addon.bridge.live
    settings = bpy.context.scene.motion_matching
    shown = target.animation_data.action

    def broken(_request):
        raise ZeroDivisionError("a bug in the bake")
    monkeypatch.setattr(addon.bridge.bake, "bake", broken)
    settings.speed = 1.2
    with pytest.raises(ZeroDivisionError):                            # it propagates: the bug is seen
        live.rebake_if_changed(bpy.context.scene)
    assert not live._state["busy"]
    assert "ZeroDivisionError: a bug in the bake" in live.status()[0], live.status()
    assert target.animation_data.action == shown and shown[live.LIVE_KEY] == first
    monkeypatch.undo()
    settings.speed = 1.3
    rebaked(addon, target, first)


def test_a_user_error_in_a_live_bake_is_its_status_and_the_next_edit_bakes_again(addon, live_on):
    target, ob, first = live_on
    live = addon.bridge.live
    assert bpy.ops.motion_matching.add_mark(distance=3.0) == {'FINISHED'}
    marked = rebaked(addon, target, first)
    shown = target.animation_data.action
    ob.motion_matching_marks[0].frame = 2                             # 3 m in 2 frames: impossible
    bpy.context.view_layer.update()
    assert target.animation_data.action == shown and shown[live.LIVE_KEY] == marked
    assert not live._state["busy"] and live.status()[0].startswith("Live: ") and "baked" not in live.status()[0]
    ob.motion_matching_marks[0].frame = 90                            # 3 m in 3.7 s: it bakes again
    rebaked(addon, target, marked)


def test_the_live_session_bakes_a_change_no_property_reports(addon, live_on):
    """In the UI the live session checks the signature on its timer: a mark removed (a
    collection change, no property update) is baked on the session's next timer event."""
    target, ob, first = live_on
    assert bpy.ops.motion_matching.add_mark(distance=3.0) == {'FINISHED'}
    with_mark = rebaked(addon, target, first)
    ob.motion_matching_marks.remove(0)
    bpy.context.view_layer.update()                                    # nothing reports a collection change
    assert target.animation_data.action[addon.bridge.live.LIVE_KEY] == with_mark
    session = SimpleNamespace(report=lambda *_: None)
    context = SimpleNamespace(scene=bpy.context.scene)
    op_class = addon.operators.live.MOTION_MATCHING_OT_live_session
    assert op_class.modal(session, context, SimpleNamespace(type='TIMER', value='NOTHING')) == {'PASS_THROUGH'}
    assert live_result(addon, target) == first != with_mark            # headless the check bakes at once


@pytest.mark.parametrize("operator", ["remove_mark", "move_mark"])
def test_live_rebakes_when_a_mark_is_removed_or_moved_with_its_operator(addon, live_on, operator):
    target, ob, first = live_on
    assert bpy.ops.motion_matching.add_mark(distance=3.0) == {'FINISHED'}
    ob.motion_matching_marks[0].hold = 1.0
    with_mark = rebaked(addon, target, first)
    assert getattr(bpy.ops.motion_matching, operator)() == {'FINISHED'}
    rebaked(addon, target, with_mark)


def test_a_request_field_holding_an_array_or_matrix_is_a_comparable_key(addon):
    """A BakeRequest field may hold numbers as an array or matrix (a world matrix): its key
    compares with == (an array's == would not give one truth value) and reads the same later."""
    import mathutils
    import numpy as np
    key = addon.bridge.live._value_key
    assert key(np.eye(2)) == key(mathutils.Matrix.Identity(2)) == (1.0, 0.0, 0.0, 1.0)
    assert (key(np.arange(3.0)), 1) == (key(np.arange(3.0)), 1) and repr(key(np.arange(3.0))) == "(0.0, 1.0, 2.0)"


def test_a_marks_collection_edited_from_python_bakes_after_an_update_tag(addon, live_on):
    """What the README says for a collection edit no property reports (marks.remove(i))."""
    target, ob, first = live_on
    assert bpy.ops.motion_matching.add_mark(distance=3.0) == {'FINISHED'}
    with_mark = rebaked(addon, target, first)
    ob.motion_matching_marks.remove(0)
    ob.update_tag()
    assert rebaked(addon, target, with_mark) == first
