import pathlib
import re

import numpy as np
import pytest

from core import bvh, clip_checks, database

DATA = pathlib.Path(__file__).resolve().parents[2] / "data" / "mocap"
WALK = DATA / "accad_male2" / "Male2_B9_WalkTurnLeft90.bvh"   # centimetres
CMU = DATA / "cmu" / "16_11.bvh"                                # CMU units


def rescaled(tmp_path, factor):
    """The ACCAD walk with every OFFSET and position channel scaled by `factor`."""
    text = WALK.read_text()
    head, motion = text.split("MOTION")
    head = re.sub(r"OFFSET\s+(\S+)\s+(\S+)\s+(\S+)",
                  lambda m: "OFFSET " + " ".join(f"{float(v) * factor:.6f}" for v in m.groups()), head)
    path = tmp_path / f"scaled_{factor}.bvh"
    path.write_text(head + "MOTION" + motion)
    return path


@pytest.mark.parametrize("factor, unit", [(1.0, "centimetres"), (0.01, "metres"), (1 / 2.54, "inches"),
                                          (10.0, "millimetres")])
def test_units_are_detected_from_the_skeleton(tmp_path, factor, unit):
    header = bvh.read_header(str(rescaled(tmp_path, factor)))
    name, metres = bvh.detect_unit(header)
    assert name == unit
    assert 0.85 < bvh.hip_height(header) * metres < 1.05


def test_real_files_headers():
    walk = bvh.read_header(str(WALK))
    assert walk.frame_count == 152 and walk.fps == pytest.approx(30.0, rel=1e-4)
    assert len(walk.joint_names) == 22 and walk.channel_count == 6 + 21 * 3
    cmu = bvh.read_header(str(CMU))
    assert cmu.fps == pytest.approx(120.0, rel=1e-3) and cmu.frame_count == 534
    assert bvh.detect_unit(cmu)[0] == "CMU units"
    assert 0.9 < bvh.hip_height(cmu) * 0.056444 < 1.0


@pytest.mark.parametrize("mutate, message", [
    (lambda t: t[: len(t) // 2], "truncated"),
    (lambda t: t.replace("Frames:\t152", "Frames:\t400").replace("Frames: 152", "Frames: 400"), "truncated"),
    (lambda t: "hello world\n", "not a BVH file"),
    (lambda t: t.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 4 Zrotation Xrotation Yrotation", 1),
     "CHANNELS says 4 but lists 3"),
    (lambda t: t.split("MOTION")[0], "never ends in a MOTION section"),
    (lambda t: t.rstrip("\n").rsplit("\n", 1)[0] + "\n" + " ".join(["nan"] * 69) + "\n", "NaN or infinite"),
    (lambda t: t.rstrip("\n").rsplit("\n", 1)[0] + "\n" + " ".join(["x"] * 69) + "\n", "not a number"),
])
def test_broken_files_say_what_is_wrong(tmp_path, mutate, message):
    path = tmp_path / "broken.bvh"
    path.write_text(mutate(WALK.read_text()))
    with pytest.raises(bvh.BVHError, match=message):
        bvh.read_header(str(path))


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(bvh.BVHError, match="Cannot read"):
        bvh.read_header(str(tmp_path / "nope.bvh"))
    (tmp_path / "b.bvh").write_bytes(bytes(range(256)) * 4)
    with pytest.raises(bvh.BVHError, match="not a BVH file"):
        bvh.read_header(str(tmp_path / "b.bvh"))


# --- the whole file is read as Blender's importer will, and its motion must be sane ---------

def _set_row(text, row, edit):
    """The text with motion row `row` (0-based) replaced by edit(values)."""
    head, motion = text.split("MOTION\n")
    lines = motion.splitlines()
    values = lines[2 + row].split()
    lines[2 + row] = " ".join(edit(values))
    return head + "MOTION\n" + "\n".join(lines) + "\n"


@pytest.mark.parametrize("mutate, message", [
    (lambda t: re.sub(r"Frames:\s*152", "Frames: 0", t).split("Frame Time")[0] + "Frame Time: 0.0333333\n",
     r"holds no motion \(Frames: 0\)"),
    (lambda t: t.replace("OFFSET", "OFFSET nan", 1).replace("OFFSET nan ", "OFFSET nan 0 0 #", 1),
     "OFFSET needs 3 numbers|OFFSET holds NaN"),
    (lambda t: re.sub(r"OFFSET\s+\S+\s+\S+\s+\S+", "OFFSET nan 0 0", t, count=2), r"line \d+: OFFSET holds NaN"),
    (lambda t: t.replace("Xrotation", "Wrotation", 1), "unknown channel 'Wrotation'"),
    (lambda t: t.replace("Zrotation Xrotation Yrotation", "Zrotation Zrotation Yrotation", 1), "listed twice"),
    (lambda t: _set_row(t, 10, lambda v: v[:-1]), r"line \d+: 68 values in a motion row of 69 channels"),
    (lambda t: t + " ".join(["0"] * 69) + "\n", "Frames says 152 but the file holds 153 motion rows"),
    (lambda t: re.sub(r"Frame Time:\s*\S+", "Frame Time: 500", t), r"frame time of 500 s .* outside 0.001 s to 1 s"),
    (lambda t: re.sub(r"Frame Time:\s*\S+", "Frame Time: 0.00001", t), "outside 0.001 s to 1 s"),
    (lambda t: re.sub(r"Frame Time:\s*\S+", "Frame Time: 0", t), "outside 0.001 s to 1 s"),
    (lambda t: _set_row(t, 40, lambda v: ["inf"] + v[1:]), r"\(frame 41\): the motion data holds NaN or infinite"),
    (lambda t: t.replace("ROOT Hips", "ROOT Hips\n{\n}\nROOT Other", 1), "a second ROOT|must be followed"),
    (lambda t: t.replace("Frame Time", "Frame Tim", 1), "'Frames: N' and 'Frame Time: T' must follow MOTION"),
])
def test_blender_importer_failures_are_caught_first(tmp_path, mutate, message):
    """Files Blender's importer fails on (with a traceback) or misreads: the add-on's reader
    says what is wrong, with the line or frame."""
    path = tmp_path / "bad.bvh"
    path.write_text(mutate(WALK.read_text()))
    with pytest.raises(bvh.BVHError, match=message):
        bvh.read_header(str(path))


def test_motion_is_kept_for_the_checks():
    header = bvh.read_header(str(WALK))
    assert header.motion.shape == (152, 69) and header.channels[0][:3] == ["xposition", "yposition", "zposition"]
    assert header.root_position_columns == [0, 1, 2]
    bvh.check_motion(str(WALK), header, 0.01, 30.0)            # the real walk passes


def test_a_root_jump_names_the_frames(tmp_path):
    path = tmp_path / "glitch.bvh"
    path.write_text(_set_row(WALK.read_text(), 99, lambda v: ["1000000"] + v[1:]))
    header = bvh.read_header(str(path))
    with pytest.raises(bvh.BVHError, match=r"root jumps at [\d,.]+ m/s between frames 99 and 100 \(over 15 m/s"):
        bvh.check_motion(str(path), header, 0.01, 30.0)
    # The same step is fine in a file a hundred thousand times smaller (checked after the scale).
    bvh.check_motion(str(path), header, 1e-7, 30.0)


def test_clips_too_long_for_memory_are_refused_before_import(tmp_path):
    """Refused from the Frames count, before the rows are read (and from the file size unread)."""
    path = tmp_path / "huge.bvh"
    path.write_text(re.sub(r"Frames:\s*152", "Frames: 20000000", WALK.read_text()))
    with pytest.raises(bvh.BVHError, match=r"20,000,000 frames of 69 channels need about 345.0 GB to import, "
                                           r"over the 2 GB limit"):
        bvh.read_header(str(path))
    big = tmp_path / "big.bvh"
    with open(big, "wb") as f:
        f.truncate(bvh.MAX_FILE_BYTES + 1)
    with pytest.raises(bvh.BVHError, match=r"MB, more than a clip that fits"):
        bvh.read_header(str(big))
    problem = clip_checks.clip_size_problem(76_000.0, 22, 30.0, True)
    assert "over the 2 GB limit" in problem and "may last up to" in problem
    assert clip_checks.clip_size_problem(3600.0, 22, 30.0, True) is None      # an hour in one clip builds


# --- build: the same limits on clips read from armatures (F-curves edited in the scene) ------

def _clip(**changes):
    from test_matching import walking_clip
    from test_skeleton_fk_features import leg_rig
    clip = walking_clip(leg_rig(), "walk", 1.3, 0.0, seconds=2.0)
    for name, value in changes.items():
        setattr(clip, name, value)
    return clip


def test_build_refuses_non_finite_and_jumping_clips_naming_the_frame():
    clip = _clip()
    rotations = clip.rotations.copy()
    rotations[12, 3, 0] = np.nan
    with pytest.raises(database.DatabaseError, match=r"Clip 'walk' has a NaN or infinite rotation at frame 13"):
        database.build([_clip(rotations=rotations)])
    location = clip.root_location.copy()
    location[30] += 1e6
    with pytest.raises(database.DatabaseError, match=r"root jumps at .* between frames 30 and 31"):
        database.build([_clip(root_location=location, first_frame=1)])
    with pytest.raises(database.DatabaseError, match=r"frame time of 0.002 s \(500 fps\)|outside 0.001 s"):
        database.build([_clip(fps=0.002)])


@pytest.mark.parametrize("bones", [10, 40])
def test_build_memory_per_row_stays_below_the_limit_used(bones):
    """The build's peak (tracemalloc) per database row is below build_bytes_per_row, the
    figure the clip-length limit is computed from (and the stored arrays below theirs), for
    the 10-bone leg rig and the same with 30 extra spine bones."""
    import tracemalloc
    from test_matching import walking_clip
    from test_skeleton_fk_features import leg_rig
    rig = leg_rig()
    if bones > rig.bone_count:
        rig = _with_extra_bones(rig, bones - rig.bone_count)
    clip = walking_clip(rig, "walk", 1.3, 0.2, seconds=40.0)
    tracemalloc.start()
    try:
        db = database.build([clip], 30.0, mirror=True)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak / db.frame_count < clip_checks.build_bytes_per_row(bones), peak / db.frame_count
    assert db.nbytes / db.frame_count < clip_checks.stored_bytes_per_row(bones)


def _with_extra_bones(rig, count):
    """The rig with a chain of `count` more bones above its spine."""
    from core import skeleton
    rest = list(rig.rest)
    names, parents, lengths = list(rig.names), list(rig.parents), list(rig.lengths)
    for k in range(count):
        m = np.array(rig.rest[1])
        m[2, 3] += 0.3 + 0.01 * k
        rest.append(m)
        names.append(f"Extra{k}")
        parents.append(1 if k == 0 else len(names) - 2)
        lengths.append(0.01)
    return skeleton.Skeleton(names, np.array(parents), np.array(rest), np.array(lengths))


def test_a_frame_rate_set_by_hand_replaces_a_wrong_frame_time(tmp_path):
    path = tmp_path / "slow.bvh"
    path.write_text(re.sub(r"Frame Time:\s*\S+", "Frame Time: 500", WALK.read_text()))
    with pytest.raises(bvh.BVHError, match="outside 0.001 s to 1 s"):
        bvh.read_header(str(path))
    header = bvh.read_header(str(path), fps=30.0)
    assert header.fps == pytest.approx(30.0)
    bvh.check_motion(str(path), header, 0.01, 30.0)


def test_line_endings_tabs_and_blank_lines_read_alike(tmp_path):
    plain = bvh.read_header(str(WALK))
    text = WALK.read_text()
    head, motion = text.split("MOTION")
    variants = {"crlf": text.replace("\n", "\r\n"),
                "tabs_and_blank_lines": head + "MOTION" + motion.replace(" ", "\t").replace("\n", "\n\n  \n")}
    for name, variant in variants.items():
        path = tmp_path / f"{name}.bvh"
        path.write_bytes(variant.encode())
        header = bvh.read_header(str(path))
        np.testing.assert_array_equal(header.motion, plain.motion)
        assert header.joint_names == plain.joint_names and header.frame_count == 152


def test_running_out_of_memory_in_a_build_is_a_clear_error(monkeypatch):
    def no_memory(*args, **kwargs):
        raise MemoryError
    monkeypatch.setattr(database, "_clip_rows", no_memory)
    with pytest.raises(database.DatabaseError, match=r"Not enough memory to build a database of 1 clips"):
        database.build([_clip()])


# --- BVH dialects (issue 23 item 3): units, up axis and the body's root from the posed skeleton --

BANDAI = DATA.parents[1].parent / "shared" / "data" / "mocap" / "bandai_dataset1"   # CC BY-NC: tests only


def test_a_static_root_above_the_hips_and_6_channels_everywhere_read_as_the_plain_file(tmp_path):
    """The walk under a root joint that never moves, every joint with position channels
    (Bandai Namco's layout): the same units, hips, hip height and body motion as the walk;
    before, the units were refused ("no joint below its root")."""
    import bvh_dialects
    plain = bvh.read_header(str(WALK))
    path = bvh_dialects.write(bvh_dialects.static_root(plain), tmp_path / "static_root.bvh")
    header = bvh.read_header(str(path))
    assert header.joint_names[:2] == ["joint_Root", "Hips"] and all(len(c) == 6 for c in header.channels)
    np.testing.assert_allclose(header.motion[:, :6], 0.0)
    assert bvh.detect_unit(header) == ("centimetres", 0.01)
    found = bvh.stature(header)
    assert (found.up_axis, header.joint_names[found.hips], found.legs) == (1, "Hips", True)
    assert found.hip_height == pytest.approx(bvh.stature(plain).hip_height, abs=1e-3)
    np.testing.assert_allclose(bvh.posed_positions(header)[0][:, 1:], bvh.posed_positions(plain)[0], atol=1e-4)
    # The body's motion (the jump check's) is the hips', not the motionless root's.
    np.testing.assert_allclose(bvh.body_root_positions(header), plain.motion[:, :3], atol=1e-4)
    bvh.check_motion(str(path), header, 0.01, 30.0)
    bvh.check_legs(str(path), header)


def test_a_z_up_file_is_found_z_up_with_the_same_units(tmp_path):
    import bvh_dialects
    plain = bvh.read_header(str(WALK))
    header = bvh.read_header(str(bvh_dialects.write(bvh_dialects.z_up(plain), tmp_path / "z_up.bvh")))
    found = bvh.stature(header)
    assert found.up_axis == 2 and bvh.detect_unit(header) == ("centimetres", 0.01)
    assert found.hip_height == pytest.approx(bvh.stature(plain).hip_height, abs=1e-3)
    np.testing.assert_allclose(bvh.posed_positions(header)[0],
                               bvh.posed_positions(plain)[0] @ bvh_dialects.Y_TO_Z_UP.T, atol=1e-3)


def test_units_come_from_the_posed_skeleton_not_the_rest_pose(tmp_path):
    """Units from the hips above the toes as captured: a file whose root OFFSET puts it on
    the floor and whose rest pose holds the legs sideways reads as the walk does."""
    import bvh_dialects
    plain = bvh.read_header(str(WALK))
    header = bvh_dialects.static_root(plain)
    # Measured in the rest pose from the root (on the floor now), nothing lies below it.
    pos, ends = bvh.rest_positions(header)
    assert -np.min(np.concatenate([pos, ends])[:, 1]) < 0.05 * bvh.stature(header).hip_height
    for factor, unit in ((1.0, "centimetres"), (0.01, "metres"), (1 / 2.54, "inches")):
        scaled = bvh_dialects.write(bvh_dialects.scaled(header, factor), tmp_path / f"s{factor}.bvh")
        assert bvh.detect_unit(bvh.read_header(str(scaled)))[0] == unit


def test_a_bvh_without_legs_is_refused_saying_so(tmp_path):
    import bvh_dialects
    plain = bvh.read_header(str(WALK))
    path = bvh_dialects.write(bvh_dialects.without(plain, {"LeftUpLeg", "RightUpLeg"}), tmp_path / "no_legs.bvh")
    header = bvh.read_header(str(path))
    assert not bvh.stature(header).legs
    with pytest.raises(bvh.BVHError, match=r"'.*no_legs.bvh' has no legs: no joints named as upper legs and feet"):
        bvh.check_legs(str(path), header)
    # Legs under names no pattern knows still hang below the hips: not refused for that.
    renamed = bvh_dialects.write(bvh_dialects.renamed(plain, {"LeftUpLeg": "Bein_Links", "RightUpLeg": "Bein_Rechts",
                                                              "LeftFoot": "Fuss_L", "RightFoot": "Fuss_R"}),
                                 tmp_path / "renamed.bvh")
    bvh.check_legs(str(renamed), bvh.read_header(str(renamed)))


@pytest.mark.skipif(not BANDAI.is_dir(), reason="the Bandai Namco dataset is not in ../shared")
def test_the_bandai_namco_files_read_in_centimetres_with_their_hips():
    for path in sorted(BANDAI.glob("*.bvh")):
        header = bvh.read_header(str(path))
        found = bvh.stature(header)
        assert bvh.detect_unit(header)[0] == "centimetres", path.name
        assert (header.joint_names[0], header.joint_names[found.hips], found.up_axis) == ("joint_Root", "Hips", 1)
        assert 0.75 < found.hip_height * 0.01 < 0.95, (path.name, found.hip_height)
        # The body travels: its hips under a root that stays on the floor (17 files), or, in
        # the library's few short clips of another export, under a root that travels itself.
        moved = np.linalg.norm(np.ptp(bvh.body_root_positions(header)[:, [0, 2]], axis=0)) * 0.01
        assert moved > 0.5, path.name
    static = [p.name for p in BANDAI.glob("*.bvh") if not np.any(bvh.read_header(str(p)).motion[:, :6])]
    assert len(static) == 17, static
