"""The bundled ACCAD walk rewritten as other exporters write BVH, for the import tests:
the same motion under a static root joint on the floor with position channels on every
joint (Bandai Namco's layout), with Z up, or without its legs.

A clip is read with core.bvh.read_header and written back by `write`; each dialect is a
function from one BVHHeader to another that Blender's importer reads into the same
world motion (except `without`, which drops joints).
"""

import dataclasses

import numpy as np

from core import bvh

# File axes (x, y, z) of a Y-up BVH to those of the same clip written Z up: what
# bridge.mocap's Y-up import turns them by (BVH -Z forward, Y up -> Blender's Z up).
Y_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def read(path):
    return bvh.read_header(str(path))


def _columns(header):
    """Per joint, the motion columns of its channels."""
    out, column = [], 0
    for channels in header.channels:
        out.append(list(range(column, column + len(channels))))
        column += len(channels)
    return out


def static_root(header, root="joint_Root"):
    """A root joint `root` that never moves (6 channels, all 0) above the file's own root,
    and 6 channels (position, then the joint's rotations) on every joint, each joint's
    position channels holding its OFFSET: Bandai Namco's layout."""
    columns = _columns(header)
    frames = header.frame_count
    channels, motion = [["xposition", "yposition", "zposition", "zrotation", "xrotation", "yrotation"]], \
        [np.zeros((frames, 6))]
    for j, names in enumerate(header.channels):
        values = header.motion[:, columns[j]]
        rotations = [n for n in names if n.endswith("rotation")]
        if all(a + "position" in names for a in "xyz"):
            position = values[:, [names.index(a + "position") for a in "xyz"]]
        else:
            position = np.broadcast_to(header.offsets[j], (frames, 3))
        channels.append(["xposition", "yposition", "zposition"] + rotations)
        motion.append(np.concatenate([position, values[:, [names.index(n) for n in rotations]]], axis=1))
    motion = np.concatenate(motion, axis=1)
    return dataclasses.replace(
        header, joint_names=[root] + list(header.joint_names), parents=np.r_[-1, np.asarray(header.parents) + 1],
        offsets=np.concatenate([np.zeros((1, 3)), header.offsets]), end_parents=np.asarray(header.end_parents) + 1,
        channels=channels, channel_count=motion.shape[1], motion=motion)


def z_up(header):
    """The clip written with Z up (file axes turned by Y_TO_Z_UP): offsets and positions
    turned, each rotation channel about the axis it turns into (Z becomes -Y, Y becomes Z)."""
    turn = Y_TO_Z_UP
    motion = header.motion.copy()
    channels = []
    for j, (names, cols) in enumerate(zip(header.channels, _columns(header))):
        renamed = list(names)
        if any(n.endswith("position") for n in names):
            old = np.stack([header.motion[:, cols[names.index(a + "position")]] if a + "position" in names
                            else np.zeros(header.frame_count) for a in "xyz"], axis=1)
            new = old @ turn.T
            for k, a in enumerate("xyz"):
                if a + "position" in names:
                    motion[:, cols[names.index(a + "position")]] = new[:, k]
        for k, name in enumerate(names):
            if name == "yrotation":
                renamed[k] = "zrotation"
            elif name == "zrotation":
                renamed[k], motion[:, cols[k]] = "yrotation", -header.motion[:, cols[k]]
        channels.append(renamed)
    return dataclasses.replace(header, offsets=header.offsets @ turn.T, end_sites=header.end_sites @ turn.T,
                               channels=channels, motion=motion)


def without(header, joints):
    """The clip without the joints named in `joints` and every joint below them."""
    names = list(header.joint_names)
    drop = np.zeros(len(names), dtype=bool)
    for j, parent in enumerate(header.parents):
        drop[j] = names[j] in joints or (parent >= 0 and drop[parent])
    keep = np.flatnonzero(~drop)
    index = np.full(len(names), -1)
    index[keep] = np.arange(len(keep))
    columns = _columns(header)
    ends = np.flatnonzero(~drop[header.end_parents])
    motion = header.motion[:, [c for j in keep for c in columns[j]]]
    return dataclasses.replace(
        header, joint_names=[names[j] for j in keep], parents=np.array([index[p] if p >= 0 else -1
                                                                         for p in np.asarray(header.parents)[keep]]),
        offsets=header.offsets[keep], end_sites=header.end_sites[ends], end_parents=index[header.end_parents[ends]],
        channels=[header.channels[j] for j in keep], channel_count=motion.shape[1], motion=motion)


def scaled(header, factor):
    """The clip with every length (offsets, end sites, position channels) times `factor`."""
    motion = header.motion.copy()
    for names, cols in zip(header.channels, _columns(header)):
        for name, col in zip(names, cols):
            if name.endswith("position"):
                motion[:, col] *= factor
    return dataclasses.replace(header, offsets=header.offsets * factor, end_sites=header.end_sites * factor,
                               motion=motion)


def renamed(header, names):
    """The clip with joints renamed: names maps old -> new."""
    return dataclasses.replace(header, joint_names=[names.get(n, n) for n in header.joint_names])


def write(header, path):
    """Write `header` (its hierarchy and motion) as a BVH file at `path`; returns the path."""
    children = {j: [c for c, p in enumerate(header.parents) if p == j] for j in range(len(header.joint_names))}
    ends = {int(p): header.end_sites[k] for k, p in enumerate(header.end_parents)}
    lines = ["HIERARCHY"]

    def numbers(values):
        return " ".join(f"{v:.6f}" for v in values)

    def joint(j, depth):
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if header.parents[j] < 0 else 'JOINT'} {header.joint_names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {numbers(header.offsets[j])}")
        names = [n[0].upper() + n[1:] for n in header.channels[j]]
        lines.append(f"{pad}  CHANNELS {len(names)} {' '.join(names)}")
        for c in children[j]:
            joint(c, depth + 1)
        if j in ends:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {numbers(ends[j])}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(0, 0)
    lines += ["MOTION", f"Frames: {header.frame_count}", f"Frame Time: {header.frame_time_s:.7f}"]
    lines += [numbers(row) for row in header.motion]
    path.write_text("\n".join(lines) + "\n")
    return path
