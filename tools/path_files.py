# SPDX-License-Identifier: GPL-3.0-or-later
"""Path files for the batch bake: JSON and CSV points (and drawing times) read with plain
Python, before Blender is loaded. The formats are described in tools/batch_bake.py."""

import csv
import json
import math
import os


class PathFileError(Exception):
    """A path file that cannot be used; the message is for the user."""


def _number(value, what):
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise PathFileError(f"{what} is not a number ({value!r})")
    try:
        number = float(value)
    except ValueError:
        raise PathFileError(f"{what} is not a number ({value!r})") from None
    if not math.isfinite(number):
        raise PathFileError(f"{what} is not finite ({value}): every coordinate and time must be a finite "
                         "number (no NaN or infinity)")
    return number


def _point(values, where):
    if not isinstance(values, (list, tuple)) or len(values) not in (2, 3):
        raise PathFileError(f"{where} must be [x, y] or [x, y, z], got {values!r}")
    xyz = [_number(v, f"{where}, {axis}") for v, axis in zip(values, "xyz")]
    return xyz + [0.0] * (3 - len(xyz))


def check_times(times, count, source):
    if len(times) != count:
        raise PathFileError(f"{source}: {len(times)} times for {count} points")
    for i in range(1, count):
        if times[i] < times[i - 1]:
            raise PathFileError(f"{source}: time {i + 1} ({times[i]:g} s) is earlier than the one "
                             f"before ({times[i - 1]:g} s); drawing times must not decrease")


def read_json_points(path):
    """(points [[x, y, z]], times [t] or None) from a JSON path file."""
    source = f"path file '{path}'"
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, UnicodeDecodeError) as e:
        raise PathFileError(f"cannot read the {source}: {getattr(e, 'strerror', None) or e}") from None
    except json.JSONDecodeError as e:
        raise PathFileError(f"{source} is not valid JSON: {e}") from None
    times = None
    if isinstance(data, dict):
        if "points" not in data:
            raise PathFileError(f"{source}: a JSON object needs a \"points\" list (and optional \"times\")")
        raw_points, raw_times = data["points"], data.get("times")
    else:
        raw_points, raw_times = data, None
    if not isinstance(raw_points, list):
        raise PathFileError(f"{source}: \"points\" must be a list of [x, y] or [x, y, z]")
    points = [_point(p, f"{source}: point {i + 1}") for i, p in enumerate(raw_points)]
    if raw_times is not None:
        if not isinstance(raw_times, list):
            raise PathFileError(f"{source}: \"times\" must be a list of seconds, one per point")
        times = [_number(t, f"{source}: time {i + 1}") for i, t in enumerate(raw_times)]
        check_times(times, len(points), source)
    return points, times


CSV_COLUMNS = {"x": "x", "y": "y", "z": "z", "t": "t", "time": "t", "times": "t", "delta_time": "t"}


def read_csv_points(path):
    """(points [[x, y, z]], times [t] or None) from a CSV path file."""
    source = f"path file '{path}'"
    try:
        with open(path, encoding="utf-8", newline="") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise PathFileError(f"cannot read the {source}: {getattr(e, 'strerror', None) or e}") from None
    lines = [(n, line) for n, line in enumerate(text.splitlines(), 1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise PathFileError(f"{source} holds no points")
    first = lines[0][1]
    delimiter = ";" if ";" in first and "," not in first else ("\t" if "\t" in first and "," not in first else ",")
    rows = [(n, [c.strip() for c in cells]) for (n, _), cells in
            zip(lines, csv.reader([line for _, line in lines], delimiter=delimiter))]
    columns = None
    header = rows[0][1]

    def numeric(cell):
        try:
            float(cell)
            return True
        except ValueError:
            return cell.lower() in {"nan", "inf", "-inf", "infinity", "-infinity"}

    if not all(numeric(c) for c in header):
        names = [CSV_COLUMNS.get(c.lower()) for c in header]
        if "x" not in names or "y" not in names or any(n is None for n in names) or len(set(names)) != len(names):
            raise PathFileError(f"{source}: the header {header} must name the columns x, y and optionally z, t")
        columns = names
        rows = rows[1:]
        if not rows:
            raise PathFileError(f"{source} holds a header but no points")
    points, times = [], []
    for n, cells in rows:
        names = columns or {2: ["x", "y"], 3: ["x", "y", "z"], 4: ["x", "y", "z", "t"]}.get(len(cells))
        if names is None or len(cells) != len(names):
            raise PathFileError(f"{source}, line {n}: expected {len(columns) if columns else '2 to 4'} "
                             f"columns (x,y[,z][,t]), got {len(cells)}")
        value = {name: _number(cell, f"{source}, line {n}, {name}") for name, cell in zip(names, cells)}
        points.append([value["x"], value["y"], value.get("z", 0.0)])
        if "t" in value:
            times.append(value["t"])
    times = times or None
    if times is not None:
        check_times(times, len(points), source)
    return points, times


def read_points_file(path):
    """Points and times of a JSON or CSV path file (PathFileError with the reason otherwise)."""
    if not os.path.isfile(path):
        raise PathFileError(f"path file '{path}' does not exist")
    ext = os.path.splitext(path)[1].lower()
    points, times = read_json_points(path) if ext == ".json" else read_csv_points(path)
    if len(points) < 2:
        raise PathFileError(f"path file '{path}' holds {len(points)} point(s); a path needs at least 2")
    return points, times


# The marks of a JSON path file: {"points": [...], "marks": [{...}, ...]}, each mark with
# the names of path_object.motion_matching_marks (README, "Directing").
MARK_FIELDS = {"distance": "number", "frame": "integer", "hold": "number", "gait": "text",
               "facing_mode": "text", "facing_target": "target", "facing_angle": "number"}
FACING_MODES = ("PATH", "TARGET", "DIRECTION")


def read_marks(path):
    """The marks of a JSON path file as dicts of MARK_FIELDS (facing_target: an object name
    or a ground point [x, y]); [] for a CSV file or a JSON file without "marks"."""
    if os.path.splitext(path)[1].lower() != ".json":
        return []
    source = f"path file '{path}'"
    with open(path, encoding="utf-8") as f:
        data = json.load(f)               # read_points_file has read it already
    raw = data.get("marks", []) if isinstance(data, dict) else []
    if not isinstance(raw, list):
        raise PathFileError(f"{source}: \"marks\" must be a list of objects")
    return [_mark(m, f"{source}: mark {i + 1}") for i, m in enumerate(raw)]


def read_ground(path):
    """(name, .blend file or None) of a JSON path file's "ground": a name, or {"name": ...,
    "blend": ...} (the file relative to the JSON file's folder); (None, None) without."""
    if os.path.splitext(path)[1].lower() != ".json":
        return None, None
    with open(path, encoding="utf-8") as f:
        data = json.load(f)               # read_points_file has read it already
    raw = data.get("ground") if isinstance(data, dict) else None
    if raw is None:
        return None, None
    if isinstance(raw, str):
        return raw, None
    if not isinstance(raw, dict) or not isinstance(raw.get("name"), str) or \
            not isinstance(raw.get("blend", ""), str) or set(raw) - {"name", "blend"}:
        raise PathFileError(f"path file '{path}': \"ground\" must be a name or {{\"name\": ..., \"blend\": ...}}")
    blend = raw.get("blend")
    return raw["name"], (os.path.join(os.path.dirname(os.path.abspath(path)), blend) if blend else None)


def _mark(raw, where):
    if not isinstance(raw, dict) or "distance" not in raw:
        raise PathFileError(f"{where} must be an object with a \"distance\" (metres along the path)")
    unknown = sorted(set(raw) - set(MARK_FIELDS))
    if unknown:
        raise PathFileError(f"{where}: unknown field(s) {', '.join(unknown)} (use {', '.join(MARK_FIELDS)})")
    mark = {}
    for name, value in raw.items():
        kind = MARK_FIELDS[name]
        if kind == "number":
            mark[name] = _number(value, f"{where}, {name}")
        elif kind == "integer":
            number = _number(value, f"{where}, {name}")
            if number != int(number) or number < 0:
                raise PathFileError(f"{where}, {name} must be a whole frame number >= 0 (0: no timing), got {value}")
            mark[name] = int(number)
        elif kind == "text":
            if not isinstance(value, str) or not value.strip():
                raise PathFileError(f"{where}, {name} must be a non-empty string, got {value!r}")
            mark[name] = value.strip()
        elif isinstance(value, str) and value:
            mark[name] = value
        else:
            mark[name] = _point(value, f"{where}, {name}")[:2]
    if mark.get("facing_mode", "PATH").upper() not in FACING_MODES:
        raise PathFileError(f"{where}, facing_mode must be one of {', '.join(FACING_MODES)}")
    if "facing_mode" in mark:
        mark["facing_mode"] = mark["facing_mode"].upper()
    return mark
