"""Cost of rerun logging: a default run with and without logging to a ``.rrd`` file, in one process.

Printed by ``python benchmarks/bench_rerun.py`` (``experiments/bench_rerun.py`` calls it). Three
variants of the same run are timed in alternation, best of ``repeat`` after one warm-up each:

``plain``       :func:`cartpole_mj.compose.simulate.simulate` only;
``file``        the same, then :func:`cartpole_mj.viz.rerun_log.log_trajectory` to a file
                (column-wise; what ``cartpole-mj run --rerun FILE.rrd`` does);
``streaming``   the loop with ``Recorder(sink=RerunLogger)`` writing 100-ms blocks to a file as the
                run goes (what ``--spawn`` does for a live viewer).

The goal is ``file / plain <= 1.25``. Memory: a long streaming run with ``Recorder(keep=False)``
keeps no rows; the resident-set growth of the process is printed for two durations to show that it
does not grow with the run length.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.compose.simulate import RunConfig, make_plant, make_scheme, simulate
from cartpole_mj.simulation.loop import run_loop
from cartpole_mj.simulation.trajectory import Recorder
from cartpole_mj.viz.meta import LogMeta
from cartpole_mj.viz.rerun_log import RerunLogger, log_trajectory, open_recording

__all__ = ["bench_rerun", "main"]

GOAL = 1.25
LIVE_BLOCK = 0.1
"""Block length [s] of the streaming variant (the viewer updates at 10 Hz)."""


def _rss_mb() -> float:
    """Resident set size of this process [MB] (Linux ``/proc``; 0 elsewhere)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _plain(config: RunConfig, _: Path) -> float:
    t0 = time.perf_counter()
    simulate(config)
    return time.perf_counter() - t0


_LOG_TIMES: list[float] = []
"""Wall time of the logging step alone in each ``file`` run (reported as the median)."""


def _file(config: RunConfig, path: Path) -> float:
    t0 = time.perf_counter()
    result = simulate(config)
    t1 = time.perf_counter()
    log_trajectory(result.trajectory, path)
    t2 = time.perf_counter()
    _LOG_TIMES.append(t2 - t1)
    return t2 - t0


def _streaming(config: RunConfig, path: Path, keep: bool = True) -> float:
    t0 = time.perf_counter()
    plant = make_plant(config)
    scheme = make_scheme(config, plant)
    rec = open_recording(path, footer=keep)  # long runs (keep=False) skip the growing chunk manifest
    logger = RerunLogger(rec, LogMeta.from_trajectory({"config": config.to_dict()}), storages=scheme.storages)
    recorder = Recorder(chunk=max(1, round(LIVE_BLOCK / config.control_period)), sink=logger, keep=keep)
    if keep:
        simulate(config, plant=plant, recorder=recorder)
    else:
        run_loop(plant, scheme, config.x0, config.duration, config.x_ref, recorder)
        recorder.flush()
    rec.flush()
    rec.disconnect()
    return time.perf_counter() - t0


def bench_rerun(duration: float = 30.0, repeat: int = 3, long_duration: float = 120.0) -> dict[str, Any]:
    """Time the three variants (module docstring) and the memory of long streaming runs."""
    config = RunConfig(duration=duration)
    variants = {"plain": _plain, "file": _file, "streaming": _streaming}
    best = dict.fromkeys(variants, float("inf"))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        for fn in variants.values():  # warm-up: imports, model compilation, rerun's first stream
            fn(config.with_(duration=1.0), path)
        size_mb = 0.0
        _LOG_TIMES.clear()
        for _ in range(repeat):
            for name, fn in variants.items():
                best[name] = min(best[name], fn(config, path))
                if name == "file":
                    size_mb = path.stat().st_size / 1e6
        memory = {}
        for d in (long_duration / 4.0, long_duration):
            before = _rss_mb()
            _streaming(config.with_(duration=d), path, keep=False)
            memory[f"{d:g}"] = _rss_mb() - before
    log_median = float(np.median(_LOG_TIMES))
    ratio_file = best["file"] / best["plain"]
    ratio_stream = best["streaming"] / best["plain"]
    lines = [
        f"default run, {duration:g} s simulated ({round(duration / config.control_period)} control steps), "
        f"best of {repeat}",
        f"without rerun logging        : {best['plain']:7.3f} s",
        f"with logging to a .rrd file  : {best['file']:7.3f} s   ratio {ratio_file:5.2f}x (goal <= {GOAL}x)",
        f"  the logging step alone     : {log_median * 1e3:7.1f} ms (median of {len(_LOG_TIMES)}), "
        f"{log_median / best['plain']:.0%} of the plain run",
        f"streaming 0.1-s blocks (live): {best['streaming']:7.3f} s   ratio {ratio_stream:5.2f}x",
        f".rrd size (column-wise file) : {size_mb:7.2f} MB",
        "RSS growth of a streaming run with Recorder(keep=False): "
        + ", ".join(f"{k} s -> {v:+.1f} MB" for k, v in memory.items()),
    ]
    return {"duration": duration, "plain_s": best["plain"], "file_s": best["file"],
            "streaming_s": best["streaming"], "log_step_median_s": log_median,
            "ratio_file": ratio_file, "ratio_streaming": ratio_stream,
            "goal": GOAL, "rrd_mb": size_mb, "rss_growth_mb": memory, "lines": lines}


def main(argv: list[str] | None = None) -> int:
    """Command line of ``experiments/bench_rerun.py``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=30.0, help="simulated seconds (default 30)")
    p.add_argument("--repeat", type=int, default=3, help="repetitions, best kept (default 3)")
    p.add_argument("--long", type=float, default=120.0, help="long streaming run for memory [s]")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    res = bench_rerun(args.duration, args.repeat, args.long)
    if args.json:
        print(json.dumps({k: v for k, v in res.items() if k != "lines"}))
    else:
        print("\n".join(res["lines"]))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
