"""Sweep throughput benchmark (issue 5): per-run loop vs batch engine vs the mj_step floor, parallel
efficiency of the local pool, and the Dask engine against the local pool on the same cores.

Prints, in one run on this machine (env-step = one physics step of one cart-pole, controller
included except for the floor)::

    (a) per-run loop     : simulate() + plant wrappers, one run after the other
    (b) batch engine     : cartpole_mj.sweep.runner.run_setups (simulate_batch), one thread, B runs
    (c) mj_step floor    : mujoco.mj_step(m, d, nstep=N) on one model, no controller
    parallel efficiency  : the same sweep on 1 and 2 local worker processes, T1 / (2 T2)
    dask vs local pool   : the same sweep on a local Dask cluster (scheduler + 2 worker processes)

Every ratio is printed with its goal (issue 25, :data:`GOALS`): the per-run loop within 1.5x of (c),
the batch engine within 1.3x of (c) per core; parallel efficiency >= 90 %, the workers' CPU seconds
on 2 workers within 5 % of 1 worker's, >= 90 % of the 2 cores busy, the local pool at least as fast
as Dask; with the machine's load before and after.

    python experiments/bench_sweep.py [--batch 256] [--duration 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco

from cartpole_mj.plant.model import build_model
from cartpole_mj.plant.mujoco_batch import make_batch
from cartpole_mj.sweep import SweepSpec, parse_spec, run_sweep
from cartpole_mj.sweep.runner import BATCH_MIN, run_setups, run_single
from cartpole_mj.sweep.spec import scenario_config

GOALS = {"floor_over_loop": 1.5, "floor_over_batch": 1.3, "parallel_efficiency": 0.90,
         "cpu_ratio_2_vs_1": 1.05, "core_share_2": 0.90, "dask_over_pool": 1.0}
"""Goals of issue 25: the ratios at most (floors, CPU, Dask) or at least (efficiency, core share) these."""


def _spec(n: int, duration: float, batch_size: int, name: str = "bench"):
    return parse_spec({"sweep": {"name": name, "seed": 1, "batch_size": batch_size},
                       "base": {"duration": duration, "theta_dot0": 3.0},
                       "sample": {"n": n, "m_p": {"uniform": [0.1, 0.4]},
                                  "kv": {"loguniform": [150.0, 600.0]}}}, f"{name}.toml")


def _setups(n: int, duration: float) -> list:
    return [scenario_config(s.params, s.seed) for s in _spec(n, duration, n).scenarios()]


def bench_engines(batch: int, duration: float, n_loop: int) -> dict[str, float]:
    """Env-steps per second of (a), (b), (c), by the wall clock and by this process's CPU time
    (``*_cpu_steps_per_s``: what a loaded machine cannot inflate as much), and the batch engine's CPU
    time per stage (:func:`batch_stages`)."""
    out: dict[str, float] = {}
    clock, cpu = time.perf_counter, time.process_time

    def timed(fn) -> tuple[float, float]:  # type: ignore[no-untyped-def]
        w, c = clock(), cpu()
        fn()
        return clock() - w, cpu() - c

    setups = _setups(n_loop, duration)
    steps = sum(round(s.config.duration / s.config.control_period) for s in setups)
    w, c = timed(lambda: [run_single(s) for s in setups])
    out["loop_steps_per_s"], out["loop_cpu_steps_per_s"] = steps / w, steps / c

    setups = _setups(batch, duration)
    steps = sum(round(s.config.duration / s.config.control_period) for s in setups)
    assert len(setups) >= BATCH_MIN
    # the compiled batch's machine code loaded once per process (as (a) loaded the single run's), then
    # the batch builds its models, as a fresh worker does
    out["batch_warmup_cpu_s"] = timed(lambda: run_setups(_setups(BATCH_MIN, 0.01), "batch", nthread=1))[1]
    _cold_caches()
    stages: dict[str, float] = {}
    w, c = timed(lambda: stages.update(batch_stages(setups)))
    out["batch_steps_per_s"], out["batch_cpu_steps_per_s"] = steps / w, steps / c
    out.update({f"batch_cpu_{k}_s": v for k, v in stages.items()})

    models = [build_model(s.config.plant_params) for s in setups]
    b = make_batch(models, nthread=1)
    b.bind("qpos")[:, 1] = 3.0
    ctrl = b.bind("ctrl")
    n_ctrl = round(setups[0].config.duration / setups[0].config.control_period)

    def physics() -> None:
        for _ in range(n_ctrl):
            ctrl[:, 0] = 0.1
            b.step(nstep=1)
    w, c = timed(physics)
    out["batch_physics_steps_per_s"] = n_ctrl * len(models) / w
    out["batch_physics_cpu_steps_per_s"] = n_ctrl * len(models) / c

    m = models[0]
    d = mujoco.MjData(m)
    d.qpos[1] = 3.0
    best, best_cpu = float("inf"), float("inf")
    for _ in range(3):
        w, c = timed(lambda: mujoco.mj_step(m, d, nstep=steps // 4))
        best, best_cpu = min(best, w), min(best_cpu, c)
    out["floor_steps_per_s"] = (steps // 4) / best
    out["floor_cpu_steps_per_s"] = (steps // 4) / best_cpu
    out["batch_over_floor"] = out["floor_steps_per_s"] / out["batch_steps_per_s"]  # floor / batch
    out["floor_over_batch"] = out["batch_over_floor"]
    out["floor_over_batch_cpu"] = out["floor_cpu_steps_per_s"] / out["batch_cpu_steps_per_s"]
    out["floor_over_loop"] = out["floor_steps_per_s"] / out["loop_steps_per_s"]
    out["floor_over_loop_cpu"] = out["floor_cpu_steps_per_s"] / out["loop_cpu_steps_per_s"]
    out["floor_over_batch_physics"] = out["floor_steps_per_s"] / out["batch_physics_steps_per_s"]
    out["floor_over_batch_physics_cpu"] = out["floor_cpu_steps_per_s"] / out["batch_physics_cpu_steps_per_s"]
    out["batch_over_loop"] = out["batch_steps_per_s"] / out["loop_steps_per_s"]
    out["floor_cpu_s_per_step"] = 1.0 / out["floor_cpu_steps_per_s"]
    out["batch_steps"] = steps
    return out


BATCH_STAGES = ("setup", "models", "periods", "results")
"""The batch engine's stages (:func:`batch_stages`)."""


def batch_stages(setups: list) -> dict[str, float]:
    """Run ``setups`` through :func:`run_setups` (``"batch"``) and return this process's CPU seconds
    per stage: ``models`` (the compiled MjModels, ``plant.mujoco_batch.cached_model``, and the
    per-run model fields, ``plant.mujoco_batch.parameter_values``), ``periods``
    (every control period of every run: the compiled batch, or the Python loop), ``results``
    (trajectories with energies, run metrics, design check: per run, and over the batch at once),
    ``setup`` (the rest: designs,
    schemes, the batch, stacking)."""
    from cartpole_mj.compose import simulate as sim
    from cartpole_mj.plant import mujoco_batch as mb
    from cartpole_mj.plant import mujoco_batch_compiled as mbc
    from cartpole_mj.simulation import loop

    spent = dict.fromkeys(BATCH_STAGES, 0.0)
    patched: list[tuple[object, str, object]] = []

    def count(owner: object, name: str, stage: str) -> None:
        fn = getattr(owner, name)

        def wrapper(*a, **k):  # type: ignore[no-untyped-def]
            c = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                spent[stage] += time.process_time() - c
        patched.append((owner, name, fn))
        setattr(owner, name, wrapper)

    count(mb, "build_model", "models")
    if hasattr(mb, "parameter_values"):  # the batch's per-run fields, compiled without an MjModel
        count(mb, "parameter_values", "models")
    count(mbc, "run_compiled_batch", "periods")
    count(sim, "run_loop", "periods")
    count(sim, "_result", "results")
    count(sim, "_design_check_metrics", "results")
    for name in ("batch_energies", "batch_run_metrics"):  # the batch's results over all runs at once
        if hasattr(sim, name):
            count(sim, name, "results")
    c0 = time.process_time()
    try:
        run_setups(setups, "batch", nthread=1)
    finally:
        for owner, name, fn in reversed(patched):
            setattr(owner, name, fn)
    total = time.process_time() - c0
    spent["setup"] = total - sum(v for k, v in spent.items() if k != "setup")
    del loop
    return spent


_CPU: dict[str, float] = {}
_ACC: dict[str, dict] = {}
"""Each timed sweep's ``SweepResult.accounting`` (where its CPU went), by tag (:func:`cpu_accounting`)."""


def _cold_caches() -> int:
    """Empty this process's in-memory caches of cartpole_mj (compiled models, designs): no timed sweep
    may reuse what (b) or an earlier repetition built for the same runs (the kept local pool's
    workers and Dask's are emptied too). Returns how many caches were emptied."""
    from cartpole_mj.sweep.execute import clear_caches

    return clear_caches()


def _timed_sweep(spec: SweepSpec, workers: int | None = None, scheduler: str | None = None,
                 tag: str = "") -> float:
    if tag:
        from cartpole_mj.sweep.execute import clear_worker_caches

        _cold_caches()  # every timed sweep starts cold (the kept pool's and Dask's workers, too)
        clear_worker_caches()
        if scheduler:
            from distributed import Client

            with Client(scheduler, timeout="10s") as c:
                c.run(_cold_caches)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_sweep(spec, Path(tmp) / "out", workers=workers, scheduler=scheduler, progress=False,
                        quiet=True, maps=False)
        wall = time.perf_counter() - t0
    if tag:
        _CPU[tag] = res.cpu_time_s
        _ACC[tag] = res.accounting
    return wall


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_cluster(tmp: Path) -> tuple[str, list[subprocess.Popen]]:
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    log = (tmp / "dask.log").open("w")
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host",
                               "127.0.0.1", "--port", str(port), "--no-dashboard"], stdout=log,
                              stderr=log)]
    for i in range(2):
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                       "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                       "--local-directory", str(tmp / f"w{i}")], stdout=log,
                                      stderr=log))
    deadline = time.monotonic() + 60
    while True:
        try:
            with Client(address, timeout="2s") as c:
                c.wait_for_workers(2, timeout=30)
            return address, procs
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def bench_parallel(n_chunks: int, batch_size: int, duration: float, repeat: int = 1) -> dict[str, float]:
    """Sweep wall times: 1 and 2 local workers, and a 2-worker Dask cluster (workers warmed up).

    The three are timed in alternation ``repeat`` times and the best of each is kept, so a change of
    the machine's load during the benchmark does not favour one of them.
    """
    spec = _spec(n_chunks * batch_size, duration, batch_size, "par")
    out: dict[str, float] = {"runs": n_chunks * batch_size, "repeat": repeat}
    best: dict[str, tuple[float, float]] = {}

    def keep(tag: str, wall: float) -> None:
        if tag not in best or wall < best[tag][0]:
            best[tag] = (wall, _CPU.get(tag, 0.0))
            out[f"accounting_{tag}"] = _ACC.get(tag, {})  # type: ignore[assignment]

    with tempfile.TemporaryDirectory() as tmp:
        address, procs = _start_cluster(Path(tmp))
        try:
            warm = _spec(2, 0.5, 1, "warm")
            _timed_sweep(warm, scheduler=address)  # workers import cartpole_mj once
            out.update(_warm_local_pool(warm))  # the local pool's forkserver too (cold start measured)
            for _ in range(repeat):
                keep("1", _timed_sweep(spec, workers=1, tag="1"))
                keep("2", _timed_sweep(spec, workers=2, tag="2"))
                keep("dask", _timed_sweep(spec, scheduler=address, tag="dask"))
        finally:
            for p in procs:
                p.terminate()
            for p in procs:
                try:
                    p.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    p.kill()
    out["t_workers_1"], out["cpu_workers_1"] = best["1"]
    out["t_workers_2"], out["cpu_workers_2"] = best["2"]
    out["t_dask_2"], out["cpu_dask_2"] = best["dask"]
    # share of 2 cores the workers actually got, and CPU cost of the same work on 2 workers vs 1
    out["core_share_2"] = out["cpu_workers_2"] / (2 * out["t_workers_2"])
    out["core_share_dask"] = out["cpu_dask_2"] / (2 * out["t_dask_2"])
    out["cpu_ratio_2_vs_1"] = out["cpu_workers_2"] / out["cpu_workers_1"]
    from cartpole_mj.sweep.execute import close_pool

    close_pool()  # the start-up of a fresh pool (the timed sweeps reuse the one the warm-up started)
    out["t_pool_startup"] = _timed_sweep(_spec(2, 0.01, 1, "startup"), workers=2)
    out["parallel_efficiency"] = out["t_workers_1"] / (2 * out["t_workers_2"])
    out["parallel_efficiency_warm"] = (out["t_workers_1"]
                                       / (2 * max(out["t_workers_2"] - out["t_pool_startup"], 1e-9)))
    out["dask_over_pool"] = out["t_workers_2"] / out["t_dask_2"]
    return out


def _proc_cpu(pid: int | None) -> float:
    """CPU seconds of process ``pid`` so far (Linux ``/proc``; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _warm_local_pool(warm: SweepSpec) -> dict[str, float]:
    """Warm the local pool's forkserver as Dask's workers are warmed, and measure that cold start:
    the wall time until the first pool of this process returns its first part, the forkserver's CPU."""
    from cartpole_mj.sweep.execute import prestart

    t0 = time.perf_counter()
    _timed_sweep(warm, workers=2, tag="cold")
    acc = _ACC.pop("cold", {})
    return {"t_cold_first_part": acc.get("first_part_s", float("nan")),
            "t_cold_sweep": time.perf_counter() - t0, "cpu_forkserver": _proc_cpu(prestart())}


def cpu_accounting(par: dict) -> list[str]:
    """Where the parallel sweep's CPU went, from each timed sweep's ``SweepResult.accounting``
    (worker CPU measured by the workers' own clocks, so it holds under any machine load), and the
    issue's four goals: worker CPU within 5 % of one worker's, >= 90 % of the cores busy, parallel
    efficiency >= 90 %, the local pool at least as fast as Dask."""
    one, two, dask = (par.get(f"accounting_{t}") or {} for t in ("1", "2", "dask"))
    if not (one and two):
        return ["cpu accounting    : not available (no accounting in SweepResult)"]
    lines = ["cpu accounting    : executor     wall s  worker CPU s (runs + encode + start-up/transfer)"
             "  driver CPU s (parts)  returned KB  cores busy"]
    for name, a in (("1 in-process", one), ("2 local pool", two), ("2 dask", dask)):
        if a:
            lines.append(f"                    {name:<12} {a['wall_s']:6.2f}  {a['worker_cpu_s']:6.2f} "
                         f"({a['run_cpu_s']:.2f} + {a['encode_cpu_s']:.2f} + {a['overhead_cpu_s']:.2f})"
                         f"{'':22}{a['driver_cpu_s']:5.2f} ({a['store_cpu_s']:.2f}){'':8}"
                         f"{a['nbytes'] / 1e3:7.0f}  {a['cores_busy'] * 100:6.0f} %")
    cpu_ratio = two["worker_cpu_s"] / one["worker_cpu_s"]
    # on free cores the 2-worker wall time is the busier worker's CPU: efficiency the load cannot hide
    busiest = max((two.get("pids") or {}).values(), default=two["worker_cpu_s"] / 2)
    cpu_eff = one["worker_cpu_s"] / (2 * max(busiest, 1e-9))
    total_eff = one["worker_cpu_s"] / max(two["worker_cpu_s"] + two["driver_cpu_s"], 1e-9)
    lines += [f"  goals           : worker CPU 2 vs 1 worker {cpu_ratio:.3f}x (goal <= 1.05x); cores busy "
              f"{two['cores_busy'] * 100:.0f} % (goal >= 90 %)",
              f"                    parallel efficiency {par['parallel_efficiency'] * 100:.0f} % wall clock "
              f"at this load; {cpu_eff * 100:.0f} % from CPU (one worker's CPU / 2x the busier worker's), "
              f"{total_eff * 100:.0f} % counting the driver (goal >= 90 %)",
              f"                    local pool speed {100 / par['dask_over_pool']:.0f} % of Dask's wall clock"
              + " (goal >= 100 %)" + (f"; worker CPU: pool {two['worker_cpu_s']:.2f} s, Dask "
                                        f"{dask['worker_cpu_s']:.2f} s" if dask else "")]
    for name, a in (("2 local pool", two), ("2 dask", dask)):
        if a and a.get("pid_chunks"):
            cpu = sorted(round(v, 2) for v in a["pids"].values())
            lines.append(f"  tail            : {name:<12} tasks per worker "
                         f"{sorted(a['pid_chunks'].values())} ({a.get('pieces', 0)} of them pieces), "
                         f"runs {sorted(a['pid_runs'].values())}, CPU {cpu} s: imbalance "
                         f"{a['imbalance_s']:.2f} s; {a.get('warm_workers', 0)} warm workers; "
                         f"{a.get('minor_faults', 0):,} page faults in the chunks")
    if "t_cold_first_part" in par:
        lines.append("  cold start      : the first pool of a process waited "
                     f"{par['t_cold_first_part']:.2f} s"
                     f" for its first part (forkserver imports and warm-up: {par['cpu_forkserver']:.2f} s"
                     " CPU; untimed above, as Dask's warm-up)")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run both benchmarks and print them."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=512, help="runs in the batch-engine measurement")
    p.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run")
    p.add_argument("--loop-runs", type=int, default=16, help="runs in the per-run-loop measurement")
    p.add_argument("--chunks", type=int, default=8, help="work units in the parallel measurement")
    p.add_argument("--repeat", type=int, default=1,
                   help="parallel measurement: time 1 worker, 2 workers and Dask in alternation this "
                   "many times, keep the best of each (default 1)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--engines-only", action="store_true",
                   help="only (a), (b), (c): skip the parallel and Dask measurements")
    args = p.parse_args(argv)
    load0 = os.getloadavg()[0]
    eng = bench_engines(args.batch, args.duration, args.loop_runs)
    par = ({} if args.engines_only
           else bench_parallel(args.chunks, max(16, args.batch // 8), args.duration, args.repeat))
    load1 = os.getloadavg()[0]
    if args.json:
        print(json.dumps({**eng, **par, "load_before": load0, "load_after": load1, "goals": GOALS}))
        return 0
    g = GOALS

    def met(key: str, value: float, at_least: bool = False) -> str:
        ok = value >= g[key] if at_least else value <= g[key]
        return "met" if ok else "**not met**"

    print(f"machine: {os.cpu_count()} cores, 1-min load average {load0:.1f} before, {load1:.1f} after")
    print(f"(a) per-run loop  : {eng['loop_steps_per_s']:12,.0f} env-steps/s  (floor / loop "
          f"{eng['floor_over_loop']:.2f}x, CPU {eng['floor_over_loop_cpu']:.2f}x; goal <= "
          f"{g['floor_over_loop']:g}x: {met('floor_over_loop', eng['floor_over_loop'])}; includes each "
          "run's design and metrics)")
    print(f"(b) batch engine  : {eng['batch_steps_per_s']:12,.0f} env-steps/s  (B = {args.batch}, "
          f"1 thread; {eng['batch_over_loop']:.2f}x the loop; loading it first: "
          f"{eng.get('batch_warmup_cpu_s', math.nan):.2f} s CPU, untimed)")
    per = eng["floor_cpu_s_per_step"] * eng["batch_steps"]
    print("    batch stages  : CPU s (x the floor's CPU for the same env-steps) "
          + ", ".join(f"{k} {eng[f'batch_cpu_{k}_s']:.2f} ({eng[f'batch_cpu_{k}_s'] / per:.2f}x)"
                      for k in BATCH_STAGES))
    print(f"    batch physics : {eng['batch_physics_steps_per_s']:12,.0f} env-steps/s  (Batch.step(nstep=1) "
          f"per period, no controller; floor / Batch.step {eng['floor_over_batch_physics']:.2f}x, CPU "
          f"{eng['floor_over_batch_physics_cpu']:.2f}x)")
    print(f"(c) mj_step floor : {eng['floor_steps_per_s']:12,.0f} env-steps/s")
    print(f"    floor / batch : {eng['floor_over_batch']:.2f}x wall, {eng['floor_over_batch_cpu']:.2f}x CPU "
          f"(goal <= {g['floor_over_batch']:g}x per core: wall "
          f"{met('floor_over_batch', eng['floor_over_batch'])}, CPU "
          f"{met('floor_over_batch', eng['floor_over_batch_cpu'])})")
    if args.engines_only:
        return 0
    print(f"parallel          : {par['runs']} runs, 1 worker {par['t_workers_1']:.2f} s, 2 workers "
          f"{par['t_workers_2']:.2f} s -> efficiency {par['parallel_efficiency'] * 100:.0f} % "
          f"(goal >= {g['parallel_efficiency'] * 100:.0f} %: "
          f"{met('parallel_efficiency', par['parallel_efficiency'], at_least=True)})")
    print(f"                    pool start-up {par['t_pool_startup']:.2f} s; without it "
          f"{par['parallel_efficiency_warm'] * 100:.0f} %")
    print(f"                    worker CPU: {par['cpu_workers_1']:.2f} s on 1 worker, "
          f"{par['cpu_workers_2']:.2f} s on 2 ({par['cpu_ratio_2_vs_1']:.2f}x; goal <= "
          f"{g['cpu_ratio_2_vs_1']:g}x: {met('cpu_ratio_2_vs_1', par['cpu_ratio_2_vs_1'])})")
    print(f"                    the 2 workers got {par['core_share_2'] * 100:.0f} % of 2 cores (goal >= "
          f"{g['core_share_2'] * 100:.0f} %: {met('core_share_2', par['core_share_2'], at_least=True)})")
    print(f"                    (best of {par['repeat']:g} alternated repetitions of each measurement)")
    print(f"dask (2 workers)  : {par['t_dask_2']:.2f} s -> {par['dask_over_pool'] * 100:.0f} % of the "
          f"local pool's speed (goal <= {g['dask_over_pool'] * 100:.0f} %, the pool at least as fast: "
          f"{met('dask_over_pool', par['dask_over_pool'])}); worker CPU {par['cpu_dask_2']:.2f} s, "
          f"{par['core_share_dask'] * 100:.0f} % of 2 cores")
    for line in cpu_accounting(par):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
