"""``cartpole-mj calibrate``: excite, identify, design, predict, run on the rig and compare (one command)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cartpole_mj.cli._args import MAX_SEED, bounded_float, bounded_int, check_output_dir, positive_float
from cartpole_mj.schema.limits import MAX_DURATION

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    from cartpole_mj.calibrate import STAGES
    from cartpole_mj.cli.rig import add_link_options

    p = sub.add_parser("calibrate", help="from an unknown rig to a stabilised pendulum: excite, identify, "
                       "design, predict, run and compare",
                       description="Five stages, each writing its files to --out (docs/guide/rig.md): (1) a "
                       "safe excitation on the rig (again more gently if the drive reached its force limit), "
                       "(2) identify with its defaults (the base plant file "
                       "gives the cart mass, the length and the limits), (3) the robust preset designed on "
                       "the identified plant, (4) the closed-loop run predicted in simulation, (5) after a "
                       "confirmation (--yes skips it), the run on the rig with the safety envelope and arm "
                       "step of `rig`, compared with the prediction (report.md, report.png). A poor "
                       "identification verdict stops before the rig run (exit 3). --from reruns one stage "
                       "and the later ones from the files in --out.")
    p.add_argument("--rig", required=True, metavar="HOST:PORT", help="the rig (or cartpole-mj emulate)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--base-plant-file", type=Path, default=None, metavar="KNOWN.toml",
                   help="what is known of the rig: m_c (the scale of the identification), l, the limits and "
                   "track of the safety envelope, the timestep; default: the project's default plant")
    p.add_argument("--from", dest="start", choices=STAGES[1:], default=STAGES[0], metavar="STAGE",
                   help=f"rerun from this stage ({', '.join(STAGES[1:])}) with the earlier stages' files in "
                   "--out (checked first)")
    p.add_argument("--to", dest="stop", choices=STAGES, default=STAGES[-1], metavar="STAGE",
                   help="stop after this stage (default run); e.g. --to predict: everything but the rig run "
                   "(no --yes needed), --from design --to design: one stage alone")
    p.add_argument("--yes", action="store_true", help="run on the rig without the confirmation prompt "
                   "(needed without a terminal)")
    p.add_argument("--accept-poor", action="store_true",
                   help="run on the rig even after a poor identification verdict")
    p.add_argument("--control-period", type=bounded_float(1e-5, 0.1), default=0.001,
                   help="Ts of the rig [s] (default 0.001)")
    p.add_argument("--excite-duration", type=bounded_float(1.0, MAX_DURATION), default=20.0,
                   help="excitation length [s] (default 20)")
    p.add_argument("--no-plateaus", action="store_true",
                   help="excitation without the constant-speed moves (they need 0.4 x duration + 4.05 s)")
    p.add_argument("--seed", type=bounded_int(0, MAX_SEED), default=0, help="multisine phases (default 0)")
    p.add_argument("--duration", type=positive_float, default=15.0,
                   help="closed-loop run length [s], predicted and on the rig (default 15)")
    add_link_options(p)
    p.add_argument("--json", action="store_true", help="print exactly one JSON object (the summary)")
    p.set_defaults(func=_calibrate)


def host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` with a port in 1..65535 (``--rig``)."""
    from cartpole_mj.cli import UsageError

    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--rig: expected HOST:PORT with a port in 1..65535, got {text!r}")
    return host, int(port)


def _confirm(predicted: dict, where: str) -> bool:
    t = predicted.get("time_to_stabilize")
    peak = predicted.get("max_abs_x_c", float("nan"))
    print(f"calibrate: predicted: success {predicted.get('success')}, time to stabilise "
          f"{'never' if t is None else f'{t:.3f} s'}, max |x_c| {peak:.3f} m", file=sys.stderr)
    print(f"calibrate: run the scheme on the rig at {where} now? The cart will move. [y/N] ", end="",
          file=sys.stderr, flush=True)
    answer = sys.stdin.readline().strip().lower()
    return answer in ("y", "yes")


def _calibrate(args: argparse.Namespace) -> int:
    from cartpole_mj.calibrate import STAGES, CalibrationSettings, calibrate, check_stage_inputs
    from cartpole_mj.cli import UsageError
    from cartpole_mj.cli.rig import check_armed, link_from, set_priority
    from cartpole_mj.core import jsonsafe
    from cartpole_mj.core.params import PlantParams
    from cartpole_mj.schema import load_plant_file

    host, port = host_port(args.rig)
    link = link_from(args, host, port)
    base = load_plant_file(args.base_plant_file) if args.base_plant_file is not None else PlantParams()
    settings = CalibrationSettings(link, base, control_period=args.control_period,
                                   excite_duration=args.excite_duration, plateaus=not args.no_plateaus,
                                   seed=args.seed, duration=args.duration, accept_poor=args.accept_poor,
                                   base_known=args.base_plant_file is not None)
    settings.check()  # every input error before anything is sent
    check_output_dir(args.out, "--out")
    check_stage_inputs(args.out, args.start)
    stages = STAGES[STAGES.index(args.start):STAGES.index(args.stop) + 1]
    if not stages:
        raise UsageError(f"--to: {args.stop} comes before --from {args.start}")
    if "excite" in stages or "run" in stages:  # the stages that move the rig
        check_armed(args)
    if "run" in stages and not args.yes and not sys.stdin.isatty():
        raise UsageError("--yes: the rig run needs a confirmation and there is no terminal to ask on; "
                         "pass --yes to run without it")
    set_priority(args)

    def say(line: str) -> None:
        print(f"calibrate: {line}", file=sys.stderr, flush=True)

    summary, code = calibrate(settings, args.out, args.start,
                              confirm=(lambda predicted: True) if args.yes else
                              (lambda predicted: _confirm(predicted, args.rig)),
                              progress=say, stop=args.stop)
    if summary.get("stopped"):
        stop = summary["stopped"]
        print(f"cartpole-mj: calibrate: stopped at {stop['stage']}: {stop['reason']}", file=sys.stderr)
    fault = ((summary.get("rig") or {}).get("safety") or {}).get("fault")
    if fault:
        t_fault = summary["rig"]["safety"]["t_fault"]
        print(f"cartpole-mj: calibrate: safety stop at t = {t_fault:.3f} s: {fault}", file=sys.stderr)
    if args.json:
        print(jsonsafe.dumps(summary))
        return code
    _print_text(summary)
    return code


def _print_text(s: dict) -> None:
    from cartpole_mj.calibrate.workflow import interval_text

    if s["combinations"] is not None:
        v, sc, ln = s["verdict"], s["scale"], s["length"]
        scale = (f"m_c = {sc['m_c']:g} kg measured" if sc["reference"] == "m_c" else
                 f"masses relative to m_c = {sc['m_c']:g} kg, assumed")
        print(f"identified ({v['verdict']}, residual {v['noise_ratio']:.3g} x the noise floor; {scale}): "
              f"{s['plant_file']}")
        conv = ", ".join(ln.get("fixed_by_convention") or []) or "nothing"
        print(f"  l = {ln['l']:g} m: {ln['source']}; fixed by convention: {conv}; {ln['note']}")
        for k, c in s["combinations"].items():
            print(f"  {k:<28} = {c['value']:.6g} {c['unit']:<6} 95 % {interval_text(c)}")
    for key, label in (("predicted", "predicted"), ("rig", "measured ")):
        m = s[key]
        if m is not None:
            t = m.get("time_to_stabilize")
            ts = "never" if t is None else f"{t:.3f} s"
            print(f"{label}: success {m['success']}, time to stabilise {ts}, "
                  f"max |x_c| {m['max_abs_x_c']:.3f} m")
    c = s["comparison"]
    if c is not None and c["time_to_stabilize"]["difference"] is not None:
        print(f"measured - predicted time to stabilise: {c['time_to_stabilize']['difference']:+.3f} s")
    print(f"report: {Path(s['out']) / 'report.md'}")
