"""Issue 23: the robust preset on the realistic and harsh envelopes, before / after the estimate.

``before``: the preset as it was (``RobustPreset(estimator=False, drive_limits=False)``: the basin
selector on the measurement, differenced rates). ``after``: the observer of
:mod:`cartpole_mj.blocks.estimator` and the derived margins of
:func:`cartpole_mj.compose.robust.handover_design`, without the drive design
(``drive_limits=False``). ``drive``: the default preset (also the drive design of
:func:`cartpole_mj.compose.robust.drive_design`: the basin with the achievable acceleration and the
loop delay, energy pumping on a weak motor; docs/notes/handover.md section 5).
Every scenario of ``experiments/sweeps/envelope_{realistic,harsh}_{pi,p}.toml`` runs through the ordinary
per-run path (the sweep's sensors, delay and plant wrappers, :func:`cartpole_mj.sweep.runner.row_metrics`);
only the preset differs.

Run::

    nice -n 10 python experiments/handover_study.py after  --out /tmp/after.json
    nice -n 10 python experiments/handover_study.py before --out /tmp/before.json
    nice -n 10 python experiments/handover_study.py drive  --out /tmp/drive.json
    python experiments/handover_study.py --table /tmp/before.json /tmp/after.json

(``--quick``: 2 scenarios per spec, for the CI test.)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_mj.compose.robust import RobustPreset, build_swingup_scheme
from cartpole_mj.compose.simulate import make_plant, simulate
from cartpole_mj.sweep.report import user_stats
from cartpole_mj.sweep.runner import RUN_ERRORS, _wrap, row_metrics
from cartpole_mj.sweep.spec import load_spec, scenario_config

ROOT = Path(__file__).resolve().parents[1]
ENVELOPES = {"realistic": ("envelope_realistic_pi", "envelope_realistic_p"),
             "harsh": ("envelope_harsh_pi", "envelope_harsh_p"),
             "harsh-heldout": ("envelope_harsh_heldout_pi", "envelope_harsh_heldout_p"),
             "harsh-heldout2": ("envelope_harsh_heldout2_pi", "envelope_harsh_heldout2_p"),
             "harsh-heldout3": ("envelope_harsh_heldout3_pi", "envelope_harsh_heldout3_p"),
             "harsh-friction": ("envelope_harsh_friction_pi", "envelope_harsh_friction_p")}
DEFAULT_ENVELOPES = ("realistic", "harsh")
PRESETS = {"before": RobustPreset(estimator=False, drive_limits=False),
           "after": RobustPreset(drive_limits=False),
           "drive": RobustPreset()}


def run_one(params: Any, seed: int, preset: RobustPreset) -> dict[str, Any]:
    """One scenario with ``preset``: its metric row (``error`` set if it failed)."""
    st = scenario_config(params, seed)
    c = st.config
    plant = _wrap([st], make_plant(c))
    try:
        p = c.plant_params
        from cartpole_mj.blocks.integrator import CommandLimits

        scheme = build_swingup_scheme(c.swingup_law, c.scheme, c.stabilizer, c.swingup, c.selector, c.design,
                                      c.control_period, CommandLimits(p.velocity_limit, p.acceleration_limit),
                                      c.mode, c.robust, c.x0, None, preset=preset, sensors=st.sensors,
                                      drive=p)
        row = row_metrics(simulate(c, plant=plant, scheme=scheme).trajectory, st)
        row["error"] = ""
    except RUN_ERRORS as exc:
        row = {"success": False, "success_measured": False, "error": f"{type(exc).__name__}: {exc}"}
    finally:
        plant.close()
    row.update({k: params[k] for k in ("force_limit", "noise_theta", "inner_loop", "theta_dot0")})
    return row


def run(which: str, quick: bool, envelopes: tuple[str, ...] = DEFAULT_ENVELOPES,
        only: tuple[str, ...] = ()) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for env in envelopes:
        specs = ENVELOPES[env]
        rows = []
        for name in specs:
            scen = load_spec(ROOT / "experiments" / "sweeps" / f"{name}.toml").scenarios()
            for s in scen[:2] if quick else scen:
                if only and f"{name}:{s.run_id}" not in only:
                    continue
                r = run_one(s.params, s.seed, PRESETS[which])
                r.update(spec=name, run_id=s.run_id)
                rows.append(r)
        out[env] = rows
    return out


def _cols(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    keys = ("success", "success_measured", "time_to_stabilize", "stabilizer_entries", "max_abs_x_c",
            "end_stop_contacts", "max_abs_force")
    return {k: np.array([r.get(k, math.nan) for r in rows], dtype=float if k != "success" else bool)
            for k in keys} | {"run_id": np.arange(len(rows))}


def table(files: list[Path]) -> list[str]:
    head = ("| preset | envelope | runs | success (true state) | success (measured) | time to stabilise "
            "median / p95 / max [s] | entries median / p95 / max | runs with > 3 entries | peak abs(x_c) "
            "median / max [m] | end-stop runs |")
    lines = [head, "|" + "---|" * 10]
    for f in files:
        data = json.loads(Path(f).read_text())
        for env, rows in data["rows"].items():
            cols = _cols(rows)
            u = user_stats(cols, np.ones(len(rows), dtype=bool))
            many = int(np.count_nonzero(cols["stabilizer_entries"] > 3))
            lines.append(f"| {data['preset']} | {env} | {u['runs']} | {round(u['success'] * u['runs'])} "
                         f"({u['success'] * 100:.1f} %) | {u['success_measured'] * 100:.1f} % | "
                         f"{u['tts_median']:.2f} / {u['tts_p95']:.2f} / {u['tts_max']:.2f} | "
                         f"{u['entries_median']:.0f} / {u['entries_p95']:.1f} / {u['entries_max']:.0f} | "
                         f"{many} | "
                         f"{u['x_c_median']:.3f} / {u['x_c_max']:.3f} | {u['end_stop_runs']:.0f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("which", nargs="?", choices=sorted(PRESETS))
    ap.add_argument("--out", type=Path)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--table", nargs="+", type=Path)
    ap.add_argument("--set", nargs="+", default=[], metavar="FIELD=VALUE",
                    help="RobustPreset fields for the chosen preset, e.g. weak_motor=30 pump_floor=8.5")
    ap.add_argument("--envelopes", nargs="+", choices=sorted(ENVELOPES), default=list(DEFAULT_ENVELOPES),
                    help="which envelopes to run (default: realistic harsh; harsh-heldout: other seeds)")
    ap.add_argument("--only", nargs="+", default=[], metavar="SPEC:RUN_ID",
                    help="only these runs, e.g. envelope_harsh_p:10 (a subset: say so next to its numbers)")
    a = ap.parse_args(argv)
    if a.table:
        print("\n".join(table(a.table)))
        return 0
    if a.which is None or a.out is None:
        ap.error("give before/after and --out, or --table FILES")
    if a.set:
        from dataclasses import replace

        changes: dict[str, Any] = {}
        for item in a.set:
            key, _, value = item.partition("=")
            if not hasattr(PRESETS[a.which], key) or not value:
                ap.error(f"--set: {item!r} is not FIELD=VALUE of a RobustPreset field")
            if value.lower() in ("true", "false"):
                changes[key] = json.loads(value.lower())
            elif isinstance(getattr(PRESETS[a.which], key), str):
                changes[key] = value  # e.g. weak_swingup=optimal
            else:
                changes[key] = float(value)
        PRESETS[a.which] = replace(PRESETS[a.which], **changes)
    t = time.time()
    rows = run(a.which, a.quick, tuple(a.envelopes), tuple(a.only))
    wall = time.time() - t
    label = a.which + "".join(f" {item}" for item in a.set)
    a.out.write_text(json.dumps({"preset": label, "wall_s": wall, "rows": rows}, default=float))
    print(f"{a.which}: {sum(len(r) for r in rows.values())} runs in {wall:.0f} s -> {a.out}")
    print("\n".join(table([a.out])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
