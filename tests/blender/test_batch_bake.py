"""The batch bake's exit statuses and Ctrl-C (its bad inputs are rows of test_bad_inputs.py)."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ACCAD_DIR, REPO_DIR

BATCH = REPO_DIR / "tools" / "batch_bake.py"


def _as_from_a_shell():
    """The child starts with SIGINT at its default, as a shell starts it: a pytest-xdist
    worker ignores SIGINT and a child inherits that (SIG_IGN survives exec); so started, the
    batch bake lost a Ctrl-C sent inside Blender's BVH importer (the test timed out under
    `make test`'s two workers, and passed on one)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(args):
    env = dict(os.environ)
    env.pop("BLENDER_USER_RESOURCES", None)                  # the command isolates its own
    return subprocess.Popen([sys.executable, str(BATCH), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=str(REPO_DIR),
                            preexec_fn=_as_from_a_shell)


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


def log_lines(stdout):
    """The run's own log lines ('batch_bake: ...'), without the bake's figures (indented)."""
    return [line for line in stdout.splitlines() if line.startswith("batch_bake: ") and
            not line.startswith("batch_bake:   ")]


def speed_lines(stdout):
    """The log lines that say how fast the character goes."""
    return [line for line in log_lines(stdout) if "speed" in line or "m/s" in line]


def test_the_log_says_once_how_fast_an_untimed_path_is_walked(tmp_path):
    """Issue 24 item 8: an untimed JSON path in the default Drawn speed mode goes at Speed
    (1.4 m/s); the log said 'constant 1.4 m/s', then 'speed drawn'."""
    path = tmp_path / "untimed.json"
    path.write_text(json.dumps([[0.25 * i, 0.0] for i in range(17)]))
    done = subprocess.run([sys.executable, str(BATCH), "--bvh", str(ACCAD_DIR), "--path", str(path), "--output",
                           str(tmp_path / "out.blend")], capture_output=True, text=True, timeout=300, cwd=str(REPO_DIR))
    assert done.returncode == 0, done.stderr[-3000:]
    said = speed_lines(done.stdout)
    assert len(said) == 1, said
    assert said[0].endswith("4.00 m, 1.4 m/s, slower before sharp corners (no drawing times)"), said


README = REPO_DIR / "README.md"


def readme_batch_command():
    """The arguments of the README's batch example (the first command of its batch section)."""
    import shlex
    section = README.read_text().split("## Headless batch bake", 1)[1]
    block = section.split("```sh", 1)[1].split("```", 1)[0]
    command = shlex.split(block.strip())
    assert command[:2] == [".venv/bin/python", "tools/batch_bake.py"], command
    return command[2:]


def test_the_readme_batch_example_runs_on_shipped_files(tmp_path):
    """Issue 24 item 8: the README's example named a route.json that is not shipped. Its
    inputs are files of the repository, and it runs (into a temporary --output)."""
    args = readme_batch_command()
    for flag in ("--bvh", "--path"):
        shipped = REPO_DIR / args[args.index(flag) + 1]
        assert shipped.exists(), f"the README's {flag} {shipped.relative_to(REPO_DIR)} is not shipped"
    args[args.index("--output") + 1] = str(tmp_path / "walk.blend")
    done = subprocess.run([sys.executable, str(BATCH), *args], capture_output=True, text=True, timeout=300,
                          cwd=str(REPO_DIR))
    assert done.returncode == 0, done.stderr[-3000:]
    assert (tmp_path / "walk.blend").is_file()
    said = speed_lines(done.stdout)                     # the demo path is timed: its speed is the drawing's
    assert len(said) == 1 and said[0].endswith(" m, the drawn speed"), said


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc (a folder that takes no new files)")
def test_an_output_in_a_folder_that_takes_no_files_says_what_is_wrong_and_what_to_do(tmp_path):
    """Issue 24 item 8: an --output in a folder that exists but takes no files (/proc)
    said "No such file or directory" of a folder that is there."""
    done = subprocess.run([sys.executable, str(BATCH), "--bvh", str(ACCAD_DIR / "Male2_B3_Walk.bvh"), "--path",
                           str(REPO_DIR / "data" / "paths" / "demo_path.json"), "--output", "/proc/pmm/out.blend"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, done.stderr
    message = done.stderr.strip().splitlines()[-1]
    assert message.startswith("batch_bake: error: --output cannot be written: ") and "'/proc'" in message, message
    assert "No such file or directory" not in message and "a folder you can write to" in message, message
