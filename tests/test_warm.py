"""tests/warm.py: a ``python -m cartpole_mj.cli`` command run from the warm interpreter gives what a
fresh interpreter gives (output, exit code, signals, working directory, environment); anything else
is run by :mod:`subprocess`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from tests import warm
from tests.doubles import sigint_default

CLI = [sys.executable, "-m", "cartpole_mj.cli"]
EMULATE = [*CLI, "emulate", "--port", "0", "--lockstep", "--once", "--idle-timeout", "60"]


def test_a_command_gives_the_output_exit_code_and_environment_of_a_fresh_interpreter() -> None:
    narrow = {**os.environ, "COLUMNS": "52"}  # argparse wraps its help to the environment's COLUMNS
    runs = [(["run", "--duration", "not-a-number"], None), (["--help"], narrow)]
    for args, env in runs:
        fresh = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120, env=env)
        warmed = warm.run([*CLI, *args], capture_output=True, text=True, timeout=120, env=env)
        assert (warmed.returncode, warmed.stdout, warmed.stderr) == (fresh.returncode, fresh.stdout,
                                                                     fresh.stderr), args
    assert fresh.stdout != warm.run([*CLI, "--help"], capture_output=True, text=True, timeout=120,
                                    env={**os.environ, "COLUMNS": "200"}).stdout


def _stopped(popen, **kwargs) -> tuple[int, str, str]:
    proc = popen(EMULATE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)
    try:
        assert proc.stdout.readline().startswith("listening on 127.0.0.1:")
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    return proc.returncode, out, err


def test_the_child_is_a_process_of_its_own_in_the_callers_working_directory(tmp_path: Path) -> None:
    proc = warm.Popen(EMULATE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                      preexec_fn=sigint_default)
    try:
        assert isinstance(proc, warm._WarmPopen)
        assert proc.stdout.readline().startswith("listening on 127.0.0.1:")
        assert proc.pid not in (os.getpid(), warm._zygote.proc.pid) and proc.poll() is None
        assert Path(f"/proc/{proc.pid}/cwd").resolve() == tmp_path.resolve()
    finally:
        proc.kill()
        proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL


def test_a_stop_signal_ends_the_command_as_in_a_fresh_interpreter() -> None:
    assert _stopped(warm.Popen) == _stopped(subprocess.Popen)


def test_other_programs_and_import_time_variables_get_a_fresh_interpreter() -> None:
    assert isinstance(warm.Popen([sys.executable, "-c", "pass"]), subprocess.Popen)
    other_gl = {**os.environ, "MUJOCO_GL": "osmesa" if os.environ.get("MUJOCO_GL") != "osmesa" else "egl"}
    proc = warm.Popen([*CLI, "--help"], env=other_gl, stdout=subprocess.DEVNULL)
    assert isinstance(proc, subprocess.Popen)
    proc.wait(60)


def test_a_python_program_gives_the_output_and_exit_code_of_a_fresh_interpreter(tmp_path: Path) -> None:
    code = ("import os, sys\n"
            "print(__name__, sys.argv, os.getcwd(), os.environ['WARM_PROBE'], sys.path[0] == '')\n"
            "print('to stderr', file=sys.stderr)\nsys.exit(int(sys.argv[1]))\n")
    env = {**os.environ, "WARM_PROBE": "x"}
    fresh = subprocess.run([sys.executable, "-c", code, "3", "b"], capture_output=True, text=True,
                           timeout=120, cwd=tmp_path, env=env)
    proc = warm.python(code, "3", "b", stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                       cwd=tmp_path, env=env)
    assert isinstance(proc, warm._WarmPopen)
    out, err = proc.communicate(timeout=120)
    assert (proc.returncode, out, err) == (fresh.returncode, fresh.stdout, fresh.stderr) == (3, fresh.stdout,
                                                                                          "to stderr\n")
    assert warm.run_python(code, "0", capture_output=True, text=True, env=env).returncode == 0


def test_a_repeated_pythonpath_entry_is_the_same_import_path() -> None:
    path = os.environ.get("PYTHONPATH", "")
    first = path.split(os.pathsep)[0]
    assert first  # tests/conftest.py puts the checkout first
    repeated = {**os.environ, "PYTHONPATH": os.pathsep.join([first, path])}
    proc = warm.Popen([*CLI, "--help"], env=repeated, stdout=subprocess.DEVNULL)
    assert isinstance(proc, warm._WarmPopen)
    assert proc.wait(60) == 0
    other = {**os.environ, "PYTHONPATH": os.pathsep.join([path, "/nonexistent"])}
    assert isinstance(warm.Popen([*CLI, "--help"], env=other, stdout=subprocess.DEVNULL), subprocess.Popen)
