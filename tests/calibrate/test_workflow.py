"""``cartpole-mj calibrate`` end to end against the lockstep emulator on loopback (issue 22 items 3-4).

The hidden plants are served by :class:`~cartpole_mj.plant.rig.emulator.RigEmulator` (what
``cartpole-mj emulate --lockstep --plant-file`` runs) from a thread; ``calibrate`` sees only the wire
format. Judged per plant: the rig run stabilises, the identifiable combinations are within 5 % of
the hidden ones, the predicted ``time_to_stabilize`` is within 0.5 s of the measured one.

The default suite runs one plant (dry and viscous friction on both joints, P loop) with a short
excitation (7 s at Ts = 10 ms: ``identify`` with its defaults takes most of the test's time) and
reuses its directory for the ``--from`` reruns, the poor-verdict gate and the stop signal; the other
plants (rod, PI loop, delay, short and long pendulum, the independent MJCF) are ``slow``.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from cartpole_mj.cli import main
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.rig.emulator import RigEmulator
from cartpole_mj.schema import load_plant_file, save_plant_file
from cartpole_mj.sysid.combinations import relative_errors

TS = 0.01
DRY = PlantParams(m_p=0.25, r1=0.04, r2=1.2, hinge_friction=0.004, rail_friction=0.4, kv=420.0)
"""The default suite's hidden plant: viscous and dry friction on both joints, P loop."""


class Emulator:
    """A lockstep emulator serving any number of sessions from a thread (until :meth:`close`).

    The calls give ``--connect-timeout 30``: in lockstep it is also the stale limit, and on a loaded
    machine a thread of this process can wait seconds for the interpreter (a 2-s stall was seen)."""

    def __init__(self, params: PlantParams, period: float = TS, **kw) -> None:
        self.emu = RigEmulator(params, period, idle_timeout=0.5, **kw)
        self.thread = threading.Thread(target=self.emu.serve, daemon=True)
        self.thread.start()
        self._address = f"127.0.0.1:{self.emu.address[1]}"

    @property
    def rig(self) -> str:
        """The address, once the previous session (if any) has ended: the emulator ends a session
        ``idle_timeout`` after its last command and refuses another client before that ("busy"), so
        a rerun waits for that state instead of racing it."""
        deadline = time.monotonic() + 30.0
        while self.emu._session is not None and time.monotonic() < deadline:
            time.sleep(0.02)
        return self._address

    def close(self) -> None:
        self.emu.stop()
        self.thread.join(5.0)
        self.emu.close()


def _calibrate(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["calibrate", *argv])
    return code, out.getvalue(), err.getvalue()


def _judge(summary: dict, hidden: PlantParams, out: Path) -> dict:
    """The judged numbers of one calibration (asserted by the callers)."""
    errors = relative_errors(load_plant_file(out / "plant.toml"), hidden)
    c = summary["comparison"]
    return {"errors": errors, "worst": max(errors.values()), "rig_success": summary["rig"]["success"],
            "dt": c["time_to_stabilize"]["difference"], "t_measured": c["time_to_stabilize"]["measured"],
            "t_predicted": c["time_to_stabilize"]["predicted"]}


@pytest.fixture(scope="module")
def dry(tmp_path_factory):
    """One calibration of :data:`DRY` (the emulator keeps serving for the reruns)."""
    out = tmp_path_factory.mktemp("calibrate") / "dry"
    emu = Emulator(DRY)
    code, stdout, stderr = _calibrate(["--rig", emu.rig, "--arm", "--yes", "--out", str(out), "--json",
                                       "--control-period", str(TS), "--excite-duration", "7",
                                       "--connect-timeout", "30", "--duration", "8"])
    yield {"out": out, "code": code, "stdout": stdout, "stderr": stderr, "emu": emu}
    emu.close()


def test_calibrate_end_to_end_on_a_plant_with_dry_friction(dry):
    assert dry["code"] == 0, dry["stderr"]
    lines = dry["stdout"].strip().splitlines()
    assert len(lines) == 1  # exactly one JSON object
    s = json.loads(lines[0])
    for key in ("plant", "combinations", "predicted", "rig"):
        assert s[key] is not None, key
    for run in ("predicted", "rig"):
        assert "time_to_stabilize" in s[run] and "success" in s[run]
    # identify's output as is: combinations with 95 % intervals, the scale and the length stated
    for name, c in s["combinations"].items():
        assert set(c) >= {"value", "ci95", "unit"}, name
    kv = s["combinations"]["kv_per_mass"]
    assert kv["ci95"][0] <= kv["value"] <= kv["ci95"][1]
    assert s["scale"]["reference"] == "relative" and "relative" in s["scale"]["note"]  # no base plant file
    # a point mass at the default l: kept (assumed) or fitted (l = l_eq), the same plant either way
    ln = s["length"]
    assert ln["source"].startswith(("assumed", "fitted")) and "--base-plant-file" in ln["note"], ln
    assert ln["fixed_by_convention"] in (["l"], ["m_rod"]) and abs(ln["l"] - 0.484) < 0.01, ln
    assert s["structure"]["inner_loop"] == "p" and s["structure"]["actuation_delay"] == 0.0
    j = _judge(s, DRY, dry["out"])
    assert j["rig_success"] is True
    assert j["worst"] <= 0.05, j["errors"]
    assert abs(j["dt"]) <= 0.5, j
    out = dry["out"]
    for name in ("excite/trajectory.parquet", "excite/metrics.json", "plant.toml", "identification.json",
                 "design.json", "predicted/trajectory.parquet", "predicted/metrics.json",
                 "rig/trajectory.parquet", "rig/metrics.json", "summary.json", "report.md", "report.png"):
        assert (out / name).is_file(), name
    assert (out / "report.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (out / "report.md").read_text()
    assert "predicted vs measured" in report and "**relative**" in report
    assert f"l = {ln['l']:g} m, {ln['source']}; fixed by convention: {ln['fixed_by_convention'][0]}" in report
    assert "| `kv_per_mass` |" in report and "95 % interval" in report
    design = json.loads((out / "design.json").read_text())
    assert design["stabilizer"] == "lqr" and design["scheme"]["robust"] is True
    assert design["basin"]["certified"] > 0 and len(design["gains"]["lqr"]["K"]) == 4
    # progress per stage on stderr
    for i, stage in enumerate(("excite", "identify", "design", "predict", "run"), start=1):
        assert f"[{i}/5] {stage}: done" in dry["stderr"]
    assert not list(out.rglob(".*.tmp*"))  # no temporary file left behind


def _copy(dry, tmp_path: Path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(dry["out"], out)
    return out


def test_from_run_reruns_only_the_rig_stage(dry, tmp_path):
    out = _copy(dry, tmp_path)
    before = {n: (out / n).read_bytes() for n in ("excite/trajectory.parquet", "plant.toml", "design.json")}
    (out / "rig" / "metrics.json").write_text("{}")
    code, stdout, stderr = _calibrate(["--rig", dry["emu"].rig, "--arm", "--yes", "--out", str(out), "--json",
                                       "--control-period", str(TS), "--duration", "8", "--from", "run"])
    assert code == 0, stderr
    assert "[1/5]" not in stderr and "[5/5] run: done" in stderr
    assert all((out / n).read_bytes() == b for n, b in before.items())
    assert json.loads((out / "rig" / "metrics.json").read_text())["success"] is True
    assert json.loads(stdout)["rig"]["success"] is True


def test_from_design_redoes_design_prediction_and_run(dry, tmp_path):
    out = _copy(dry, tmp_path)
    (out / "design.json").unlink()
    code, stdout, stderr = _calibrate(["--rig", dry["emu"].rig, "--arm", "--yes", "--out", str(out),
                                       "--control-period", str(TS), "--duration", "8", "--from", "design"])
    assert code == 0, stderr
    assert "[2/5]" not in stderr and "[3/5] design: done" in stderr
    # the text output states the assumed scale and length and gives the intervals
    ln = json.loads((out / "summary.json").read_text())["length"]
    assert "masses relative to m_c = 1 kg, assumed" in stdout
    assert f"l = {ln['l']:g} m: {ln['source']}" in stdout
    assert "kv_per_mass" in stdout and "95 % [" in stdout
    assert json.loads((out / "design.json").read_text())["stabilizer"] == "lqr"


@pytest.mark.parametrize(("stage", "missing"), [("identify", "excite/trajectory.parquet"),
                                                ("design", "plant.toml"), ("predict", "design.json"),
                                                ("run", "predicted/metrics.json")])
def test_from_a_stage_whose_inputs_are_missing_names_the_file(dry, tmp_path, stage, missing):
    out = _copy(dry, tmp_path)
    (out / missing).unlink()
    listing = sorted(p.relative_to(out) for p in out.rglob("*"))
    code, stdout, stderr = _calibrate(["--rig", "127.0.0.1:9", "--arm", "--yes", "--out", str(out),
                                       "--control-period", str(TS), "--from", stage])
    assert code == 2 and stdout == ""
    assert stderr.startswith("cartpole-mj: error: --from") and missing in stderr and stderr.count("\n") == 1
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == listing  # nothing touched


def test_to_stops_after_a_stage_and_one_stage_runs_alone(dry, tmp_path):
    out = _copy(dry, tmp_path)
    # --to predict: no rig run, so neither --yes nor --arm is needed (nothing moves)
    code, stdout, stderr = _calibrate(["--rig", "127.0.0.1:9", "--out", str(out), "--json",
                                       "--control-period", str(TS), "--duration", "8", "--from", "design",
                                       "--to", "predict"])
    assert code == 0, stderr
    s = json.loads(stdout)
    assert s["predicted"]["success"] is True and s["rig"] is None
    assert "[5/5]" not in stderr and not (out / "rig" / "metrics.json").exists()
    code, _, stderr = _calibrate(["--rig", "127.0.0.1:9", "--out", str(out), "--control-period", str(TS),
                                  "--from", "design", "--to", "design"])
    assert code == 0 and "[3/5] design: done" in stderr and "[4/5]" not in stderr
    assert not (out / "predicted" / "metrics.json").exists()  # stale after a new design
    code, _, stderr = _calibrate(["--rig", "127.0.0.1:9", "--out", str(out), "--from", "predict", "--to",
                                  "identify"])
    assert code == 2 and "--to" in stderr


def test_a_safety_stop_of_the_rig_run_exits_1_with_what_was_measured(dry, tmp_path):
    """The envelope of ``rig``: a soft track limit 0.1 m from the centre (``--soft-margin 0.9``) stops
    the swing-up's first excursion; the run is kept with its fault, the report says so."""
    out = _copy(dry, tmp_path)
    code, stdout, stderr = _calibrate(["--rig", dry["emu"].rig, "--arm", "--yes", "--out", str(out), "--json",
                                       "--control-period", str(TS), "--duration", "8", "--from", "run",
                                       "--soft-margin", "0.9"])
    assert code == 1
    assert "cartpole-mj: calibrate: safety stop at t = " in stderr
    s = json.loads(stdout)
    assert s["rig"]["safety"]["fault"] and s["rig"]["success"] is False
    assert json.loads((out / "rig" / "metrics.json").read_text())["safety"]["fault"]
    assert "| success | yes | no |" in (out / "report.md").read_text()


def test_a_failing_identification_is_a_stated_stop_not_a_traceback(dry, tmp_path, monkeypatch):
    import cartpole_mj.sysid.identify as ident

    def overflow(*args, **kwargs):
        raise OverflowError("math range error")

    monkeypatch.setattr(ident, "identify", overflow)
    out = _copy(dry, tmp_path)
    code, stdout, stderr = _calibrate(["--rig", "127.0.0.1:9", "--arm", "--yes", "--out", str(out), "--json",
                                       "--control-period", str(TS), "--from", "identify"])
    assert code == 1 and "Traceback" not in stderr
    assert "the identification failed (OverflowError: math range error)" in stderr
    s = json.loads(stdout)
    assert s["stopped"]["stage"] == "identify" and s["plant"] is None
    assert not (out / "plant.toml").exists() and (out / "excite" / "trajectory.parquet").is_file()


def test_a_poor_verdict_stops_before_the_rig_run(dry, tmp_path):
    out = _copy(dry, tmp_path)
    info = json.loads((out / "identification.json").read_text())
    info["verdict"], info["noise_ratio"] = "poor", 8.8
    (out / "identification.json").write_text(json.dumps(info))
    code, stdout, stderr = _calibrate(["--rig", dry["emu"].rig, "--arm", "--yes", "--out", str(out), "--json",
                                       "--control-period", str(TS), "--duration", "8", "--from", "run"])
    assert code == 3
    assert "poor identification verdict" in stderr and "--accept-poor" in stderr
    s = json.loads(stdout)
    assert s["rig"] is None and s["stopped"]["stage"] == "identify"
    assert not (out / "rig" / "metrics.json").exists()
    code, _, stderr = _calibrate(["--rig", dry["emu"].rig, "--arm", "--yes", "--out", str(out),
                                  "--accept-poor", "--control-period", str(TS), "--duration", "8",
                                  "--from", "run"])
    assert code == 0, stderr
    assert (out / "rig" / "metrics.json").is_file()


def test_without_yes_and_without_a_terminal_it_refuses_before_anything(monkeypatch, tmp_path):
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    out = tmp_path / "never"
    code, stdout, stderr = _calibrate(["--rig", "127.0.0.1:9", "--arm", "--out", str(out)])
    assert code == 2 and stdout == ""
    assert stderr.startswith("cartpole-mj: error: --yes") and stderr.count("\n") == 1
    assert not out.exists()


def test_a_declined_confirmation_moves_nothing(dry, tmp_path, monkeypatch):
    out = _copy(dry, tmp_path)

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stdin", Terminal("n\n"))
    sessions = dry["emu"].emu.counters["sessions"]
    code, _, stderr = _calibrate(["--rig", dry["emu"].rig, "--arm", "--out", str(out),
                                  "--control-period", str(TS), "--duration", "8", "--from", "run"])
    assert code == 1 and "[y/N]" in stderr and "not confirmed: nothing moved" in stderr
    assert dry["emu"].emu.counters["sessions"] == sessions
    assert not (out / "rig" / "metrics.json").exists()


@pytest.mark.parametrize(("argv", "field"), [
    (["--rig", "localhost", "--arm", "--yes"], "--rig"),
    (["--rig", "127.0.0.1:9", "--yes"], "--arm"),
    (["--rig", "127.0.0.1:9", "--arm", "--yes", "--excite-duration", "5"], "duration"),
    (["--rig", "127.0.0.1:9", "--arm", "--yes", "--base-plant-file", "missing.toml"], "missing.toml"),
    (["--rig", "127.0.0.1:9", "--arm", "--yes", "--stale-periods", "0"], "--stale-periods"),
    (["--rig", "127.0.0.1:9", "--arm", "--yes", "--control-period", "0.0015"], "control_period"),
])
def test_bad_input_is_one_line_naming_the_field_and_nothing_is_written(argv, field, tmp_path):
    out = tmp_path / "never"
    code, stdout, stderr = _calibrate([*argv, "--out", str(out)])
    assert code == 2 and stdout == ""
    assert stderr.startswith("cartpole-mj: error:") and field in stderr and stderr.count("\n") == 1
    assert not out.exists()


def test_a_rig_that_does_not_answer_stops_the_first_stage_with_nothing_moved(tmp_path):
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        code, _, stderr = _calibrate(["--rig", f"127.0.0.1:{s.getsockname()[1]}", "--arm", "--yes",
                                      "--out", str(tmp_path / "o"), "--connect-timeout", "0.2",
                                      "--control-period", str(TS), "--excite-duration", "7"])
    finally:
        s.close()
    assert code == 1 and "no answer to HELLO" in stderr and "nothing moved" in stderr
    assert not (tmp_path / "o" / "excite" / "trajectory.parquet").exists()


def test_sigterm_in_process_during_the_rig_run_is_a_controlled_stop(dry, tmp_path):
    """The same stop in this process (fast): SIGTERM once the emulator counts 200 commands of the run."""
    import os

    out = _copy(dry, tmp_path)
    emu = dry["emu"].emu
    start = emu.counters["commands"]
    done = threading.Event()

    def watch() -> None:
        end = time.monotonic() + 120
        while not done.is_set() and time.monotonic() < end:
            if emu.counters["commands"] >= start + 200:
                os.kill(os.getpid(), signal.SIGTERM)
                return
            time.sleep(0.005)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        code, _, stderr = _calibrate(["--rig", dry["emu"].rig, "--arm", "--yes", "--out", str(out),
                                      "--control-period", str(TS), "--duration", "300", "--from", "run"])
    finally:
        done.set()
        watcher.join(5)
    assert code == 128 + signal.SIGTERM, stderr
    assert "interrupted (SIGTERM)" in stderr and "controlled stop" in stderr
    m = json.loads((out / "rig" / "metrics.json").read_text())
    assert m["stop_reason"] == "SIGTERM" and "interrupted" in m["safety"]["fault"]
    assert json.loads((out / "summary.json").read_text())["stopped"]["stage"] == "run"
    assert emu.counters["commands"] < start + 30000  # it did not run to the end


@pytest.mark.slow
def test_sigterm_during_the_rig_run_is_a_controlled_stop_and_whole_files(dry, tmp_path):
    """``calibrate --from run`` as a process against ``emulate`` as a process; SIGTERM once the
    emulator has received commands: the last command disables at v_bar = 0, the run's files are
    whole with the stop reason, the report is written, exit 128 + SIGTERM."""
    from tests import warm
    from tests.doubles import sigint_default
    from tests.rig.helpers import assert_commands_safe

    out = _copy(dry, tmp_path)
    hidden = tmp_path / "hidden.toml"
    save_plant_file(DRY, hidden)
    log = tmp_path / "cmds.bin"
    cli = [sys.executable, "-m", "cartpole_mj.cli"]
    emu = warm.Popen([*cli, "emulate", "--port", "0", "--lockstep", "--once", "--idle-timeout", "0.5",
                            "--control-period", str(TS), "--plant-file", str(hidden),
                            "--log-commands", str(log)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=sigint_default)
    try:
        line = emu.stdout.readline()
        assert line.startswith("listening on 127.0.0.1:"), line + emu.stderr.read()
        port = line.split(":")[1].split()[0]
        proc = warm.Popen([*cli, "calibrate", "--rig", f"127.0.0.1:{port}", "--arm", "--yes", "--out",
                                 str(out), "--control-period", str(TS), "--duration", "300", "--from", "run"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                preexec_fn=sigint_default)
        end = time.monotonic() + 120
        while not (log.exists() and log.stat().st_size > 64 * 100):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < end, "no commands"
            time.sleep(0.02)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=60)
        emu.wait(30)
    finally:
        for p in (emu, locals().get("proc")):
            if p is not None and p.poll() is None:
                p.kill()
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert "interrupted (SIGTERM)" in stderr and "controlled stop" in stderr
    assert_commands_safe(log, DRY, TS)
    m = json.loads((out / "rig" / "metrics.json").read_text())
    assert m["stop_reason"] == "SIGTERM"
    assert json.loads((out / "summary.json").read_text())["stopped"]["stage"] == "run"
    assert not list(out.rglob(".*.tmp*"))


# --- plants no one tuned for (slow) --------------------------------------------------------------------
# The judged command (issue 22): `calibrate --rig 127.0.0.1:P --arm --yes --out DIR --json` and nothing
# else, against the lockstep emulator at the default control period (1 ms), 20-s excitation, 15-s run.
# Only `--connect-timeout 30` is added (the lockstep link's stall limit: a loaded machine can stall a
# thread for seconds; it changes nothing when nothing stalls). Without a base plant file the scale is
# m_c = 1; the length l = 0.484 m is kept while the recorded l_eq is within its reach (these hidden
# plants), else l is fitted as an equivalent point mass (identify.length_rule): the short and long
# pendulums run both without and with their measured l in `--base-plant-file`.

HIDDEN = {
    "rod": PlantParams(m_p=0.25, m_rod=0.06, r1=0.04, r2=1.2, hinge_friction=0.004, rail_friction=0.4,
                       kv=420.0),
    "pi_loop": PlantParams(m_p=0.22, r1=0.03, r2=0.8, hinge_friction=0.003, rail_friction=0.3, kv=380.0,
                           inner_loop="pi", ki=3000.0, force_limit=12.0),
    "delay": PlantParams(m_p=0.3, r1=0.05, r2=1.0, hinge_friction=0.002, rail_friction=0.25, kv=450.0,
                         actuation_delay=0.02),
    # held-out PI drives that the default excitation drives into their 10- and 11-N limits
    "pi_sat10": PlantParams(m_p=0.3, m_rod=0.04, r1=0.04, r2=1.0, hinge_friction=0.004, rail_friction=0.4,
                            kv=300.0, inner_loop="pi", ki=1500.0, force_limit=10.0, actuation_delay=0.002),
    "pi_sat11": PlantParams(m_p=0.3, m_rod=0.05, r1=0.04, r2=1.0, hinge_friction=0.004, rail_friction=0.35,
                            kv=300.0, inner_loop="pi", ki=2000.0, force_limit=11.0, actuation_delay=0.003),
    "rod_delay_4ms": PlantParams(m_p=0.2, m_rod=0.05, r1=0.03, r2=1.0, hinge_friction=0.003,
                                 rail_friction=0.3, kv=400.0, actuation_delay=0.004),
}
"""Hidden plants with the default cart mass and length (the judged command needs no base plant file)."""
HIDDEN_LENGTH = {
    "short_pendulum": PlantParams(l=0.3, m_p=0.15, r1=0.03, r2=0.9, hinge_friction=0.002, rail_friction=0.3,
                                  kv=400.0),
    "long_pendulum": PlantParams(l=0.7, m_p=0.3, r1=0.05, r2=1.1, hinge_friction=0.005, rail_friction=0.35,
                                 kv=430.0),
}
"""Hidden pendulums of another length: the base plant file gives what a lab measures (m_c, l, limits)."""


def _known(p: PlantParams) -> PlantParams:
    """What a lab knows of a rig: the cart mass (the scale), the length, the limits and the track."""
    return PlantParams(m_c=p.m_c, l=p.l, velocity_limit=p.velocity_limit,
                       acceleration_limit=p.acceleration_limit, track_half_length=p.track_half_length)


def _calibrate_plant(hidden: PlantParams, tmp_path: Path, period: float = 0.001, plant=None,
                     base_file: bool = False) -> dict:
    extra = []
    if base_file:
        base = tmp_path / "known.toml"
        save_plant_file(_known(hidden), base)
        extra = ["--base-plant-file", str(base)]
    emu = Emulator(hidden, period, plant=plant)
    out = tmp_path / "out"
    try:
        code, stdout, stderr = _calibrate(["--rig", emu.rig, "--arm", "--yes", "--out", str(out), "--json",
                                           "--connect-timeout", "30", *extra])
    finally:
        emu.close()
    assert code == 0, stderr
    s = json.loads(stdout)
    assert s["scale"]["reference"] == ("m_c" if base_file else "relative")
    j = _judge(s, hidden, out)
    print(json.dumps(j))  # the measured numbers (pytest -s)
    return j


def _assert_judged(j: dict) -> None:
    assert j["rig_success"] is True
    assert j["worst"] <= 0.05, j["errors"]
    assert abs(j["dt"]) <= 0.5, j


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(HIDDEN))
def test_the_judged_command_on_hidden_plants(name, tmp_path):
    _assert_judged(_calibrate_plant(HIDDEN[name], tmp_path))


@pytest.mark.slow
def test_a_p_drive_with_a_20_ms_delay_keeps_its_force_limit_and_is_predicted_exactly(tmp_path):
    """The judged command on the 20-ms delay P drive: the saturation check must not take it for a
    saturating PI drive (before the fix it did, 0.37 % of the rows, and a 14.6-N limit was fitted for a
    60-N drive the excitation never got near, so the prediction clipped the force and missed the
    lockstep rig run by 0.083 s); with the true limit kept the prediction is the rig run."""
    hidden = HIDDEN["delay"]
    j = _calibrate_plant(hidden, tmp_path)
    _assert_judged(j)
    assert load_plant_file(tmp_path / "out" / "plant.toml").force_limit == hidden.force_limit
    assert abs(j["dt"]) <= 1e-3, j


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(HIDDEN_LENGTH))
def test_the_judged_command_with_the_measured_length_on_other_pendulums(name, tmp_path):
    _assert_judged(_calibrate_plant(HIDDEN_LENGTH[name], tmp_path, base_file=True))


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(HIDDEN_LENGTH))
def test_the_judged_command_without_a_base_file_on_other_pendulums(name, tmp_path):
    """No base plant file: l is fitted (the recorded l_eq is outside the default l's reach), the output
    says so and what was fixed by convention; the rig run stabilises as predicted."""
    j = _calibrate_plant(HIDDEN_LENGTH[name], tmp_path)
    _assert_judged(j)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["length"]["fixed_by_convention"] == ["m_rod"] and s["length"]["source"].startswith("fitted")


@pytest.mark.slow
def test_the_judged_command_on_the_independent_mjcf_over_the_wire_format(tmp_path):
    """``tests/data/independent_cartpole.xml`` (a hand-written MJCF with its own ``mj_step`` loop and a
    command buffer: a capsule rod and a tip mass, dry and viscous friction on both joints) served behind
    the wire format by the emulator (``RigEmulator(plant=MJCFPlant(...))``, what ``cartpole-mj emulate
    --mjcf F --mjcf-delay-periods 10`` serves at 1 ms: the 10-ms command delay of tests/sysid_cases)."""
    from cartpole_mj.blocks.integrator import CommandLimits
    from cartpole_mj.plant.rig.mjcf_plant import MJCFPlant
    from tests.sysid_cases import INDEPENDENT_DELAY_PERIODS, INDEPENDENT_TRUTH, INDEPENDENT_XML
    from tests.sysid_cases import TS as TS_IND

    t = INDEPENDENT_TRUTH
    periods = round(INDEPENDENT_DELAY_PERIODS * TS_IND / 0.001)
    plant = MJCFPlant(INDEPENDENT_XML, 0.001, CommandLimits(t.velocity_limit, t.acceleration_limit), periods)
    _assert_judged(_calibrate_plant(t, tmp_path, plant=plant))
