"""Real-time benchmark of the rig path on loopback (not a timed test; prints what this machine gives).

Starts ``cartpole-mj emulate --realtime --rate HZ`` in its own process (the clock master), runs the
full explicit scheme with the safety envelope through
:class:`cartpole_mj.plant.rig.udp_plant.UDPPlant` against it,
and prints the latency from measurement receipt to command send (p50 / p99 / max), the period jitter,
and the deadline misses: commands later than one period, measurements skipped because a newer one had
arrived, and commands the emulator flagged as arriving after its next tick. Goals (issue 6):
p99 latency <= 200 us and deadline misses <= 0.1 % at 1 kHz.

Usage::

    python experiments/bench_rig.py [--rate 1000] [--duration 20] [--stale-periods 5] [--rt-priority N]
                                    [--json]
    python experiments/bench_rig.py --loop-cost
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from cartpole_mj.blocks.integrator import CommandLimits
from cartpole_mj.blocks.safety import SafetyConfig, SafetyEnvelope
from cartpole_mj.compose.simulate import RunConfig
from cartpole_mj.core.coords import ExplicitState
from cartpole_mj.plant.rig.realtime import set_realtime_priority
from cartpole_mj.plant.rig.udp_plant import UDPPlant
from cartpole_mj.rig.session import run_session

GOAL_P99_US = 200.0
GOAL_MISS_RATE = 0.001


def bench(rate: float, duration: float, stale_periods: int = 5, rt_priority: int | None = None,
          spin: float = 2e-4) -> dict:
    ts = 1.0 / rate
    prio = [] if rt_priority is None else ["--rt-priority", str(rt_priority)]
    if rt_priority is not None:
        set_realtime_priority(rt_priority)
    emu = subprocess.Popen([sys.executable, "-m", "cartpole_mj.cli", "emulate", "--port", "0", "--realtime",
                            "--rate", f"{rate:g}", "--once", "--idle-timeout", "0.5", "--spin", f"{spin:g}",
                            *prio],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = emu.stdout.readline()
        if not line.startswith("listening on "):
            raise RuntimeError(f"emulator did not start: {line}{emu.stderr.read()}")
        host, port = line.split()[2].split(":")
        # a swing-up through the bottom and the catch, so both laws and the selector run
        config = RunConfig(x0=ExplicitState(0.3, 0.0, -1.0, 0.0), duration=duration, control_period=ts)
        p = config.plant_params
        plant = UDPPlant(host, int(port), ts, CommandLimits(p.velocity_limit, p.acceleration_limit),
                         stale_periods=stale_periods)
        safety = SafetyEnvelope(SafetyConfig.for_plant(p, ts, stale_periods=stale_periods))
        safety.arm()
        result = run_session(config, plant, safety)
        emu.wait(10)
        counters = json.loads(emu.stderr.read().strip().splitlines()[-1])
    finally:
        if emu.poll() is None:
            emu.kill()
    rt = result.metrics["realtime"]
    return {"rate_hz": rate, "duration_s": duration, "stale_periods": stale_periods,
            "rt_priority": rt_priority, "emulator_spin_s": spin, "cpus": os.cpu_count(),
            "load_avg_1min": os.getloadavg()[0], "realtime": rt, "emulator": counters,
            "safety": result.metrics["safety"], "stabilized": result.metrics["stabilized"],
            "goal_p99_us": GOAL_P99_US, "goal_miss_rate": GOAL_MISS_RATE,
            "meets_p99": rt["latency_us"]["p99"] is not None and rt["latency_us"]["p99"] <= GOAL_P99_US,
            "meets_misses": rt["deadline_miss_rate"] <= GOAL_MISS_RATE}


def loop_cost(duration: float = 10.0, repeat: int = 5) -> dict:
    """Cost per control step of ``run_loop`` on MuJoCo without and with the safety envelope."""
    import time

    from cartpole_mj.compose.simulate import make_plant, make_scheme
    from cartpole_mj.simulation.loop import run_loop

    config = RunConfig(duration=duration)
    plant = make_plant(config)
    scheme = make_scheme(config, plant)
    n = round(duration / config.control_period)
    best = {"without": float("inf"), "with": float("inf")}
    for _ in range(repeat):
        for key in best:
            safety = None
            if key == "with":
                safety = SafetyEnvelope(SafetyConfig.for_plant(config.plant_params, config.control_period))
                safety.arm()
            t0 = time.perf_counter()
            run_loop(plant, scheme, config.x0, duration, config.x_ref, safety=safety)
            best[key] = min(best[key], time.perf_counter() - t0)
    us = {k: v / n * 1e6 for k, v in best.items()}
    return {"control_steps": n, "us_per_step_without_safety": us["without"],
            "us_per_step_with_safety": us["with"], "safety_overhead_us": us["with"] - us["without"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="rig rate [Hz] (default 1000)")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds (default 20)")
    ap.add_argument("--stale-periods", type=int, default=5,
                    help="periods without a measurement before the safety stop (default 5, as "
                    "'cartpole-mj rig'; raise it to measure through scheduling stalls of a busy machine)")
    ap.add_argument("--rt-priority", type=int, default=None, metavar="N",
                    help="run loop and emulator under SCHED_FIFO priority N (Linux, CAP_SYS_NICE)")
    ap.add_argument("--spin", type=float, default=2e-4,
                    help="emulator busy-wait before each tick [s] (default 0.0002)")
    ap.add_argument("--loop-cost", action="store_true",
                    help="instead: cost per step of run_loop on MuJoCo without / with the safety envelope")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    if args.loop_cost:
        res = loop_cost()
        if args.json:
            print(json.dumps(res))
        else:
            print(f"run_loop on MuJoCo, {res['control_steps']} steps, best of 5: "
                  f"{res['us_per_step_without_safety']:.3f} us/step without the safety envelope, "
                  f"{res['us_per_step_with_safety']:.3f} with (+{res['safety_overhead_us']:.3f} us)")
        return 0
    res = bench(args.rate, args.duration, args.stale_periods, args.rt_priority, args.spin)
    if args.json:
        print(json.dumps(res))
        return 0
    rt, lat, jit = res["realtime"], res["realtime"]["latency_us"], res["realtime"]["period_jitter_us"]
    print(f"rig loopback benchmark: {args.rate:g} Hz, {args.duration:g} s, stale after "
          f"{args.stale_periods} periods, SCHED_FIFO {args.rt_priority or 'off'}, {res['cpus']} CPUs, "
          f"load {res['load_avg_1min']:.2f}; "
          f"run ended: {res['safety']['fault'] or 'normally'}")
    print(f"  latency meas->cmd [us]: p50 {lat['p50']:.1f}  p99 {lat['p99']:.1f}  max {lat['max']:.1f}"
          f"   (goal p99 <= {GOAL_P99_US:g}: {'met' if res['meets_p99'] else 'NOT met'})")
    print(f"  deadline misses: {rt['deadline_misses']} of {rt['periods'] + rt['skipped_measurements']} "
          f"= {100 * rt['deadline_miss_rate']:.3f} %  (late {rt['late_commands']}, skipped "
          f"{rt['skipped_measurements']}, rig-flagged {rt['rig_late_commands']})   "
          f"(goal <= {100 * GOAL_MISS_RATE:g} %: {'met' if res['meets_misses'] else 'NOT met'})")
    print(f"  period jitter at the PC [us]: std {jit['std']:.1f}  p99 |.| {jit['p99_abs']:.1f}  "
          f"max |.| {jit['max_abs']:.1f}")
    e = res["emulator"]
    print(f"  emulator: {e['measurements_sent']} measurements, overruns {e['overruns']}, "
          f"late commands {e['late_commands']}, watchdog trips {e['watchdog_trips']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
