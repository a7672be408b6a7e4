"""``cartpole-mj calibrate`` on a PI drive that its default excitation drives into the force limit.

The excite stage finds the saturation (:mod:`cartpole_mj.sysid.saturation`), excites again more
gently, keeps the recording below the limit for the identification and the saturated one
(``excite/saturated.parquet``) for the force limit, which the identify stage fits alone on it.
Short version: Ts = 5 ms, an 8-s excitation (the shortest with the constant-speed moves), ``--to
excite``, a 10-N limit (the default 8-s excitation saturates it in 12 % of the rows, the limit fitted
alone within 0.1 %; 8 s of CPU, 16 s with the 12-s excitation of a 12-N limit, saturated in 4.7 %: a
12-N limit is reached in only 0.25 % of an 8-s excitation's rows, next to SATURATION_MIN). The
end-to-end judged run on a 12-N drive is the slow ``pi_loop`` case of
tests/calibrate/test_workflow.py."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import threading

from cartpole_mj.calibrate.workflow import SATURATED_RECORDING, _clear_from, _force_limit_fit
from cartpole_mj.cli import main
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.rig.emulator import RigEmulator
from cartpole_mj.sysid.identify import SATURATION_MIN

TS = 0.005
EXCITE_S = "8"
PI_DRIVE = PlantParams(m_p=0.22, r1=0.03, r2=0.8, hinge_friction=0.003, rail_friction=0.3, kv=380.0,
                       inner_loop="pi", ki=3000.0, force_limit=10.0)


def _excite(hidden: PlantParams, out) -> tuple[int, str]:
    emu = RigEmulator(hidden, TS, idle_timeout=0.5)
    thread = threading.Thread(target=emu.serve, daemon=True)
    thread.start()
    err = io.StringIO()
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
            code = main(["calibrate", "--rig", f"127.0.0.1:{emu.address[1]}", "--arm", "--yes", "--out",
                         str(out), "--json", "--control-period", str(TS), "--excite-duration", EXCITE_S,
                         "--connect-timeout", "30", "--to", "excite"])
    finally:
        emu.stop()
        thread.join(5.0)
        emu.close()
    return code, err.getvalue()


def test_a_saturating_drive_is_excited_again_below_its_limit_and_its_limit_fitted_alone(tmp_path):
    out = tmp_path / "cal"
    code, err = _excite(PI_DRIVE, out)
    assert code == 0, err
    sat = json.loads((out / "excite" / "metrics.json").read_text())["saturation"]
    checks = sat["checks"]
    assert len(checks) >= 2 and checks[0]["share"] >= SATURATION_MIN  # the default excitation saturated
    kept = checks[sat["kept"]]
    assert kept["share"] == 0.0 and kept["speed"] < checks[0]["speed"]  # the kept one is gentler, below
    assert kept["plateau_acceleration"] < checks[0]["plateau_acceleration"]
    assert sat["saturated_recording"] == SATURATED_RECORDING and (out / SATURATED_RECORDING).is_file()
    # the limit alone on the saturated recording, the rest held (here: the truth with the default limit)
    params, note = _force_limit_fit(out / SATURATED_RECORDING,
                                    dataclasses.replace(PI_DRIVE, force_limit=60.0), PlantParams())
    assert abs(params.force_limit - PI_DRIVE.force_limit) <= 0.03 * PI_DRIVE.force_limit, note
    assert note["identified"] and note["source"] == SATURATED_RECORDING
    _clear_from(out, "excite")  # a rerun from the excitation leaves no saturated recording behind
    assert not (out / SATURATED_RECORDING).exists()

