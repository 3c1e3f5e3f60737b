"""The batch bake's exit statuses and Ctrl-C (its bad inputs are rows of test_bad_inputs.py)."""

import json
import os
import signal
import subprocess
import sys
import time

from conftest import ACCAD_DIR, REPO_DIR

BATCH = REPO_DIR / "tools" / "batch_bake.py"


def start(args):
    env = dict(os.environ)
    env.pop("BLENDER_USER_RESOURCES", None)                  # the command isolates its own
    return subprocess.Popen([sys.executable, str(BATCH), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=str(REPO_DIR))


def test_argument_errors_exit_2_and_failures_exit_1(tmp_path):
    done = subprocess.run([sys.executable, str(BATCH), "--path", str(tmp_path / "p.json")], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and "batch_bake: error: the following arguments are required" in done.stderr
    done = subprocess.run([sys.executable, str(BATCH), "--bvh", str(tmp_path / "none.bvh"), "--path",
                           str(tmp_path / "p.json"), "--output", str(tmp_path / "o.blend")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and done.stderr.startswith("batch_bake: error: BVH input")


def interrupt_at(tmp_path, marker, delay_s):
    """Run a bake along a long path, send SIGINT `delay_s` after the line holding `marker`;
    (exit status, seconds from the signal to the exit, stderr, files left in the output dir)."""
    path = tmp_path / "long.json"
    path.write_text(json.dumps([[x, 0.0] for x in range(0, 200, 2)]))
    out_dir = tmp_path / "out"
    process = start(["--bvh", ACCAD_DIR, "--path", path, "--output", out_dir / "baked.blend",
                     "--preview", out_dir / "preview", "--direction-mode", "TANGENT", "--max-duration", "150"])
    lines = []
    for line in process.stdout:
        lines.append(line)
        if marker in line:
            break
    assert marker in lines[-1], "".join(lines)[-3000:] + process.stderr.read()[-3000:]
    time.sleep(delay_s)
    sent = time.perf_counter()
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    seconds = time.perf_counter() - sent
    left = sorted(os.listdir(out_dir)) if out_dir.exists() else []
    return process.returncode, seconds, err, left


def test_ctrl_c_during_the_bake_stops_at_once_with_130_and_no_output(tmp_path):
    status, seconds, err, left = interrupt_at(tmp_path, "baking onto", 0.3)
    assert status == 130, err
    assert "batch_bake: error: interrupted (Ctrl-C); no output was written" in err and "Traceback" not in err
    assert seconds < 1.0, seconds
    assert left == [], left


def test_ctrl_c_inside_blenders_importer_stops_cleanly(tmp_path):
    """Blender's own BVH importer is Python too: the interrupt waits until it returns (an
    error inside it would print a traceback), then the import removes what it made."""
    status, seconds, err, left = interrupt_at(tmp_path, "importing", 0.3)
    assert status == 130 and "Traceback" not in err, err
    assert seconds < 1.0, seconds
    assert left == [], left
