"""Every numeric option of every subcommand is bounded before the run (issue 21 item 11).

The table is built from the parser itself: every option whose value is a number (an argparse
``type`` other than a path, or a numeric text option listed in :data:`TEXT_NUMERIC`) gets absurd
values (huge, hugely negative, zero/negative where a count or a size, NaN); each must end in exit 2
with one line naming the option, nothing written, before any run (a guard alarm fails a case
that starts running instead).
"""

from __future__ import annotations

import argparse
import os
import signal
from pathlib import Path

import pytest

from cartpole_mj.cli import build_parser, main

REPO = Path(__file__).resolve().parents[2]

BASE = {  # arguments that make each command valid and short (an accepted absurd value would run)
    "run": ["--duration", "0.01"],
    "design": [],
    "bench": ["--duration", "0.01", "--repeat", "1"],
    "experiment": [str(REPO / "experiments" / "fig4_6_swingup_no_damping.toml"), "--check"],
    "view": ["RRD"],
    "sweep": [str(REPO / "experiments" / "sweeps" / "smoke.toml"), "--out", "OUT"],
    "dmc": ["--seeds", "1", "--candidates", "0", "--refine", "0"],
    "basin": ["--samples", "4", "--duration", "0.1"],
    "emulate": ["--port", "0"],
    "rig": ["--host", "127.0.0.1", "--port", "9", "--duration", "0.01"],  # no --arm: refused at the end
    "replay": ["REC"],
    "identify": ["REC", "--out", "OUT.toml"],
    "excite": ["--out", "OUT", "--duration", "0.1"],
    "calibrate": ["--rig", "127.0.0.1:9", "--out", "OUT"],  # no --arm: refused at the end
}
TEXT_NUMERIC = {"--x-ref": "0:1e300", "--encoder-scale": "1e300,1e-5", "--peer": "127.0.0.1:1e12",
                "--rig": "127.0.0.1:1e12", "--scheduler": "127.0.0.1:1e12"}
"""Options whose text holds numbers: an absurd instance of each."""
ABSURD = ("1e300", "-1e300", "1e12", "1000000000000", "-1000000000000", "-1", "0", "nan")
TINY = {("rig", "--connect-timeout"), ("rig", "--deadline"), ("rig", "--soft-margin"), ("rig", "--duration"),
        ("rig", "--control-period"), ("emulate", "--watchdog"), ("emulate", "--idle-timeout"),
        ("emulate", "--control-period"), ("excite", "--amplitude"), ("excite", "--speed"),
        ("excite", "--duration"), ("excite", "--control-period"), ("run", "--duration"),
        ("run", "--control-period"), ("basin", "--duration"), ("identify", "--window"),
        ("replay", "--window"), ("calibrate", "--connect-timeout"), ("calibrate", "--deadline"),
        ("calibrate", "--soft-margin"), ("calibrate", "--duration"), ("calibrate", "--control-period"),
        ("calibrate", "--excite-duration")}
"""Options where a vanishing positive value (1e-300) is absurd too (a timeout, a period, a size)."""
ALLOWED = {  # values of an option that are legitimately accepted (documented meaning)
    ("--theta0", "0"), ("--theta-dot0", "0"), ("--target-energy", "0"), ("--r1", "0"), ("--r2", "0"),
    ("--seed", "0"), ("--first-seed", "0"), ("--delay-ms", "0"), ("--ref-range", "0"), ("--spin", "0"),
    ("--candidates", "0"), ("--refine", "0"), ("--max-delay-periods", "0"), ("--nan-at", "0"),
    ("--jump-at", "0"), ("--silent-after", "0"), ("--port", "0"), ("--web-port", "0"), ("--grpc-port", "0"),
    ("--nudge", "0"), ("--nudge", "-1"), ("--theta0", "-1"), ("--theta-dot0", "-1"),
    ("--drop", "0"), ("--duplicate", "0"), ("--reorder", "0"), ("--corrupt", "0"),
    ("--mjcf-delay-periods", "0"),
}


def _numeric_options() -> list[tuple[str, str]]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = []
    for name, p in sub.choices.items():
        for action in p._actions:
            if not action.option_strings or action.nargs == 0:
                continue
            opt = max(action.option_strings, key=len)
            kind = action.type
            if opt in TEXT_NUMERIC or (kind is not None and getattr(kind, "__name__", "") not in
                                       ("Path", "output_path", "str")):
                out.append((name, opt))
    return sorted(set(out))


OPTIONS = _numeric_options()
CASES = [(cmd, opt, v) for cmd, opt in OPTIONS
         for v in ((TEXT_NUMERIC[opt],) if opt in TEXT_NUMERIC
                   else ABSURD + ("1e-300",) * ((cmd, opt) in TINY))
         if (opt, v) not in ALLOWED]


def test_the_table_covers_the_known_options() -> None:
    from cartpole_mj.cli import SUBCOMMANDS

    assert set(BASE) == set(SUBCOMMANDS)
    found = set(OPTIONS)
    assert found >= TINY
    for expected in [("rig", "--stale-periods"), ("rig", "--rt-priority"), ("run", "--duration"),
                     ("emulate", "--seed"), ("excite", "--nudge"), ("view", "--web-port"),
                     ("identify", "--window"), ("rig", "--velocity-limit"), ("run", "--x-ref")]:
        assert expected in found, expected


class _RanError(Exception):
    pass


@pytest.fixture
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from cartpole_mj.compose.simulate import RunConfig, simulate

    path = tmp_path_factory.getbasetemp() / "bounds_rec.parquet"
    if not path.exists():
        simulate(RunConfig(duration=3.0, control_period=0.005)).trajectory.save(path)
    return path


def _refusal(command: str, option: str, value: str, tmp: Path, recording: Path,
             capsys: pytest.CaptureFixture[str]) -> str | None:
    """None if ``option=value`` is refused properly, else what went wrong."""
    tmp.mkdir()
    rrd = recording.with_suffix(".rrd")
    rrd.touch()  # view checks the name before the ports, the content after them
    base = [a.replace("OUT", str(tmp / "out")).replace("REC", str(recording)).replace("RRD", str(rrd))
            for a in BASE[command]]
    if command == "dmc" and option in ("--seeds", "--candidates", "--refine"):
        base = []
    if option in ("--web-port", "--grpc-port"):
        base.append("--web")  # the ports are used (and checked) with --web only
    argv = [command, *base, f"{option}={value}"]

    def ran(*_: object) -> None:
        raise _RanError(f"{argv} was accepted and ran for the guard's time")

    old = signal.signal(signal.SIGALRM, ran)
    signal.alarm(int(os.environ.get("BOUNDS_ALARM", "20")))
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code)
    except _RanError as exc:
        return str(exc)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    written = list(tmp.rglob("*"))
    if code != 2 or len(lines) != 1 or option not in lines[0] or "Traceback" in err or written:
        return f"{argv}: rc {code}, stderr {err!r}, written {written}"
    return None


@pytest.mark.parametrize("command", sorted(BASE))
def test_an_absurd_value_is_refused_before_the_run(command: str, tmp_path: Path, recording: Path,
                                                   capsys: pytest.CaptureFixture[str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    cases = [(o, v) for c, o, v in CASES if c == command]
    assert cases or command == "experiment", command  # experiment: no numeric option
    bad = [r for i, (o, v) in enumerate(cases)
           if (r := _refusal(command, o, v, tmp_path / str(i), recording, capsys)) is not None]
    assert bad == [], "\n".join(bad)
