"""``cartpole-mj calibrate`` on hidden plants no one tuned for (issue 22, "How it will be judged").

Each plant is served by the lockstep emulator (``RigEmulator``, what ``cartpole-mj emulate --lockstep
--plant-file HIDDEN.toml`` runs; the independent MJCF through ``MJCFPlant``, what ``emulate --mjcf``
runs) from a thread; ``calibrate`` runs through :func:`cartpole_mj.cli.main` with ``--arm --yes
--json --accept-poor`` (so the rig run happens whatever the verdict, to measure it) and a base plant
file of what a lab knows (``m_c``, ``l``, the limits and the track). Prints per plant: the verdict, the
worst relative error of the identifiable combinations (:func:`cartpole_mj.sysid.combinations.
relative_errors`) and which, the rig run's success, predicted and measured ``time_to_stabilize`` and
their difference, and the wall time of the calibration.

Run: ``nice -n 10 python experiments/calibrate_hidden.py [--plants dry,rod,...] [--control-period 0.005]
[--excite-duration 20]`` (minutes per plant on a loaded 2-core machine: ``identify`` dominates).
``--judged``: the judged command exactly (``calibrate --rig 127.0.0.1:P --arm --yes --out DIR --json``,
no base plant file, 1 ms, the default durations; plus ``--accept-poor`` unless ``--no-accept-poor``);
``--with-base`` adds the base plant file, ``--drive-known`` puts the drive's loop and force limit in it.
The table of docs/guide/rig.md was measured with ``--judged`` (and ``--judged --with-base``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

from cartpole_mj.cli import main
from cartpole_mj.core.params import PlantParams
from cartpole_mj.plant.rig.emulator import RigEmulator
from cartpole_mj.schema import load_plant_file, save_plant_file
from cartpole_mj.sysid.combinations import relative_errors

HIDDEN = {
    "dry": PlantParams(m_p=0.25, r1=0.04, r2=1.2, hinge_friction=0.004, rail_friction=0.4, kv=420.0),
    "rod": PlantParams(m_p=0.25, m_rod=0.06, r1=0.04, r2=1.2, hinge_friction=0.004, rail_friction=0.4,
                       kv=420.0),
    "pi_loop": PlantParams(m_p=0.22, r1=0.03, r2=0.8, hinge_friction=0.003, rail_friction=0.3, kv=380.0,
                           inner_loop="pi", ki=3000.0, force_limit=12.0),
    "pi_rod_delay": PlantParams(m_p=0.25, m_rod=0.05, r1=0.04, r2=1.1, hinge_friction=0.004,
                                rail_friction=0.35, kv=250.0, inner_loop="pi", ki=8000.0, force_limit=20.0,
                                actuation_delay=0.003),
    "pi_sat10": PlantParams(m_p=0.3, m_rod=0.04, r1=0.04, r2=1.0, hinge_friction=0.004, rail_friction=0.4,
                            kv=300.0, inner_loop="pi", ki=1500.0, force_limit=10.0, actuation_delay=0.002),
    "pi_sat11": PlantParams(m_p=0.3, m_rod=0.05, r1=0.04, r2=1.0, hinge_friction=0.004, rail_friction=0.35,
                            kv=300.0, inner_loop="pi", ki=2000.0, force_limit=11.0, actuation_delay=0.003),
    "delay": PlantParams(m_p=0.3, r1=0.05, r2=1.0, hinge_friction=0.002, rail_friction=0.25, kv=450.0,
                         actuation_delay=0.02),
    "short_pendulum": PlantParams(l=0.3, m_p=0.15, r1=0.03, r2=0.9, hinge_friction=0.002, rail_friction=0.3,
                                  kv=400.0),
    "long_pendulum": PlantParams(l=0.7, m_p=0.3, r1=0.05, r2=1.1, hinge_friction=0.005, rail_friction=0.35,
                                 kv=430.0),
    "short_rod": PlantParams(l=0.25, m_p=0.1, m_rod=0.04, r1=0.02, r2=1.0, hinge_friction=0.003,
                             rail_friction=0.3, kv=380.0, actuation_delay=0.003),
    "long_rod": PlantParams(l=0.9, m_p=0.2, m_rod=0.1, r1=0.05, r2=1.0, hinge_friction=0.004,
                            rail_friction=0.3, kv=450.0, actuation_delay=0.002),
    "rod_delay_4ms": PlantParams(m_p=0.2, m_rod=0.05, r1=0.03, r2=1.0, hinge_friction=0.003,
                                 rail_friction=0.3, kv=400.0, actuation_delay=0.004),
}
"""The hidden plants (the same as the slow tests of tests/calibrate/test_workflow.py; ``pi_rod_delay``: a
PI drive with other gains, a rod and a 3-ms delay, whose 20-N limit the excitation never reaches;
``pi_sat10``, ``pi_sat11``: held-out PI drives with a rod, a delay and other gains that the default
excitation drives into their 10- and 11-N limits, made for the saturation fix and tuned on by no one), plus
``independent`` (tests/data/independent_cartpole.xml, 2-period command delay)."""


def known(p: PlantParams, drive: bool = False) -> PlantParams:
    """What a lab knows of a rig: the cart mass (the scale), the length, the limits and the track;
    with ``drive`` also the drive's loop type and current (force) limit, from its datasheet (``ki``
    is left to ``identify``, from 1000 N/m)."""
    extra = {"inner_loop": p.inner_loop, "force_limit": p.force_limit} if drive else {}
    if extra.get("inner_loop") == "pi":
        extra["ki"] = 1000.0  # a plant file needs some ki > 0: only the start of the fit (not the truth)
    return PlantParams(m_c=p.m_c, l=p.l, velocity_limit=p.velocity_limit,
                       acceleration_limit=p.acceleration_limit, track_half_length=p.track_half_length,
                       **extra)


def calibrate_one(name: str, period: float, excite_duration: float, duration: float, work: Path,
                  judged: bool = False, accept_poor: bool = True, with_base: bool = False,
                  drive: bool = False) -> dict:
    """One calibration of the plant ``name``; returns the judged numbers. ``judged``: the command of
    issue 22 exactly (``calibrate --rig 127.0.0.1:P --arm --yes --out DIR --json``, no base plant file,
    the default control period and durations), plus ``--accept-poor`` if ``accept_poor`` and
    ``--base-plant-file`` (m_c, l, limits) if ``with_base``."""
    plant = None
    if name == "independent":
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from cartpole_mj.blocks.integrator import CommandLimits
        from cartpole_mj.plant.rig.mjcf_plant import MJCFPlant
        from tests.sysid_cases import INDEPENDENT_DELAY_PERIODS, INDEPENDENT_TRUTH, INDEPENDENT_XML

        hidden = INDEPENDENT_TRUTH
        plant = MJCFPlant(INDEPENDENT_XML, period,
                          CommandLimits(hidden.velocity_limit, hidden.acceleration_limit),
                          round(INDEPENDENT_DELAY_PERIODS * 0.005 / period))
    else:
        hidden = HIDDEN[name]
    base = work / f"{name}_known.toml"
    save_plant_file(known(hidden, drive), base)
    emu = RigEmulator(hidden, period, idle_timeout=0.5, plant=plant)
    thread = threading.Thread(target=emu.serve, daemon=True)
    thread.start()
    out = work / name
    wall, cpu = time.perf_counter(), time.process_time()
    stdout, stderr = io.StringIO(), io.StringIO()
    argv = ["calibrate", "--rig", f"127.0.0.1:{emu.address[1]}", "--arm", "--yes", "--out", str(out),
            "--json"]
    if not judged:
        argv += ["--base-plant-file", str(base), "--control-period", str(period), "--excite-duration",
                 str(excite_duration), "--duration", str(duration), "--connect-timeout", "30"]
    elif with_base:
        argv += ["--base-plant-file", str(base)]
    if accept_poor:
        argv.append("--accept-poor")
    try:
        with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = main(argv)
    finally:
        emu.stop()
        thread.join(5)
        emu.close()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    if not stdout.getvalue().strip():
        return {"plant": name, "code": code, "error": stderr.getvalue().strip().splitlines()[-1:]}
    s = json.loads(stdout.getvalue())
    if not (out / "plant.toml").is_file():  # stopped before the identification wrote a plant
        return {"plant": name, "code": code, "error": [f"stopped at {s['stopped']['stage']}: "
                                                      f"{s['stopped']['reason']}"]}
    errors = relative_errors(load_plant_file(out / "plant.toml"), hidden)
    worst = max(errors, key=errors.get)
    c = s["comparison"] or {"time_to_stabilize": {}}
    return {"plant": name, "code": code, "verdict": s["verdict"]["verdict"],
            "noise_ratio": s["verdict"]["noise_ratio"], "worst_combination": worst,
            "worst_error": errors[worst], "errors": errors,
            "rig_success": (s["rig"] or {}).get("success"),
            "t_predicted": c["time_to_stabilize"].get("predicted"),
            "t_measured": c["time_to_stabilize"].get("measured"),
            "dt": c["time_to_stabilize"].get("difference"), "wall_s": wall, "cpu_s": cpu,
            "structure": {k: (s.get("structure") or {}).get(k) for k in ("inner_loop", "actuation_delay")}}


def main_(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", default=",".join([*HIDDEN, "independent"]))
    ap.add_argument("--control-period", type=float, default=0.005)
    ap.add_argument("--excite-duration", type=float, default=20.0)
    ap.add_argument("--duration", type=float, default=15.0)
    ap.add_argument("--judged", action="store_true", help="the judged command exactly: no base plant file, "
                    "default control period (1 ms) and durations")
    ap.add_argument("--with-base", action="store_true", help="with --judged: add --base-plant-file (what a "
                    "lab measures: m_c, l, the limits)")
    ap.add_argument("--drive-known", action="store_true", help="the base plant file also gives the drive's "
                    "loop type and force limit")
    ap.add_argument("--no-accept-poor", action="store_true", help="a poor verdict stops before the rig run")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.plants.split(","):
            period = 0.001 if args.judged else args.control_period
            r = calibrate_one(name, period, args.excite_duration, args.duration, Path(tmp), args.judged,
                              not args.no_accept_poor, args.with_base, args.drive_known)
            if "error" in r:
                print(f"{name:<15} exit {r['code']}: {r['error']}", flush=True)
                continue
            dt = "-" if r["dt"] is None else f"{r['dt']:+.3f}"
            print(f"{name:<15} verdict {r['verdict']:<4} ({r['noise_ratio']:.3g} x noise)  worst combination "
                  f"{r['worst_combination']} {100 * r['worst_error']:.2f} %  rig success {r['rig_success']}  "
                  f"t_stab predicted {r['t_predicted']} measured {r['t_measured']} (diff {dt} s)  "
                  f"structure {r['structure']}  wall {r['wall_s']:.0f} s CPU {r['cpu_s']:.0f} s", flush=True)
            print("  " + json.dumps({k: round(v, 5) for k, v in r["errors"].items()}), flush=True)


if __name__ == "__main__":
    main_()
