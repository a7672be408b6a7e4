"""``cartpole-mj bench``: cost per control step of the full scheme against MuJoCo's own mj_step."""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path
from types import ModuleType

from cartpole_mj.cli._args import bounded_int, positive_float
from cartpole_mj.core import jsonsafe

__all__ = ["load_benchmark", "register"]


def _duration(text: str) -> float:
    value = positive_float(text)
    if not 0.01 <= value <= 3600.0:
        raise argparse.ArgumentTypeError(f"must be in [0.01, 3600] s, got {text!r}")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmark the control loop against mj_step (ratios, one run)")
    p.add_argument("--duration", type=_duration, default=30.0,
                   help="simulated seconds per measurement, 0.01-3600 (default 30)")
    p.add_argument("--repeat", type=bounded_int(1, 1000), default=3,
                   help="repetitions, the best is kept (default 3)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_bench)


def load_benchmark(name: str) -> ModuleType:
    """The benchmark module ``name`` from ``benchmarks/`` (checkout) or ``cartpole_mj/_benchmarks``
    (installed wheel); benchmarks are not part of the library."""
    from importlib import resources

    from cartpole_mj.cli import UsageError

    packaged = Path(str(resources.files("cartpole_mj") / "_benchmarks" / f"{name}.py"))
    repo = Path(__file__).resolve().parents[2] / "benchmarks" / f"{name}.py"
    path = packaged if packaged.is_file() else repo
    if not path.is_file():
        raise UsageError(f"bench: benchmarks/{name}.py is neither installed nor in a checkout")
    spec = importlib.util.spec_from_file_location(f"cartpole_mj_benchmarks.{name}", path)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def _bench(args: argparse.Namespace) -> int:
    bench_loop = load_benchmark("bench_loop").bench_loop
    res = bench_loop(duration=args.duration, repeat=args.repeat)
    if args.json:
        print(jsonsafe.dumps(res))
    else:
        for line in res["lines"]:
            print(line)
    return 0
