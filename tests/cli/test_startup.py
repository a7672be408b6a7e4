"""The command line starts without the heavy modules (issue 25): building the parser, the top-level
``--help`` and every subcommand's ``--help``, and the commands that need neither python-control nor
dm_control (``view FILE.rrd``, ``emulate``) import none of python-control, scipy.signal, MuJoCo (except
where the command simulates) or dm_control, nor the design code. Checked on ``sys.modules`` in a
fresh interpreter (the start-up time itself is measured by ``experiments/bench_startup.py``, never
here)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

HEAVY = ("mujoco", "control", "dm_control", "scipy.signal", "cartpole_mj.design.lqr",
         "cartpole_mj.compose.registry")
"""Modules (and their submodules) a light command must not import: the design code loads
python-control and scipy.signal (about a second), MuJoCo and dm_control load their native libraries."""
PARSER_HEAVY = (*HEAVY, "numpy", "pydantic", "cartpole_mj.schema.core", "cartpole_mj.core.params")
"""What building the parser and printing a help must not import either: numpy and pydantic with the
schema's records were 0.33 of the 0.44 s of ``import cartpole_mj`` (issue 25, ``python -X importtime``)."""

_PROBE = """
import contextlib, io, json, sys
from cartpole_mj.cli import SUBCOMMANDS, build_parser, main
HEAVY = {heavy!r}

def heavy():
    return sorted(m for m in sys.modules if any(m == h or m.startswith(h + ".") for h in HEAVY))

build_parser()
seen = {{"build_parser": heavy()}}
for argv in {argvs!r}:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    seen[" ".join(argv)] = {{"code": code, "heavy": heavy(), "out": out.getvalue()[:200],
                            "err": err.getvalue()[-300:], "modules": sorted(sys.modules)}}
print(json.dumps(seen))
"""


def _probe(argvs: list[list[str]], heavy: tuple[str, ...] = HEAVY) -> dict:
    code = _PROBE.format(heavy=heavy, argvs=argvs)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_the_parser_and_every_help_import_no_heavy_module() -> None:
    from cartpole_mj.cli import SUBCOMMANDS

    argvs = [["--help"], *([name, "--help"] for name in SUBCOMMANDS)]
    seen = _probe(argvs, heavy=PARSER_HEAVY)
    assert seen.pop("build_parser") == []
    assert set(seen) == {" ".join(a) for a in argvs}
    for argv, got in seen.items():
        assert got["code"] == 0, (argv, got["err"])
        assert got["out"].startswith("usage: cartpole-mj"), (argv, got["out"])
        assert got["heavy"] == [], argv


def test_view_and_emulate_run_without_the_design_code(tmp_path: Path) -> None:
    rrd = tmp_path / "run.rrd"
    rrd.write_bytes(b"")
    seen = _probe([["view", str(rrd), "--print-command"]], heavy=PARSER_HEAVY)
    got = seen[f"view {rrd} --print-command"]
    assert got["code"] == 0 and got["out"].rstrip().endswith(str(rrd)), got
    assert got["heavy"] == []
    # emulate simulates (MuJoCo), but designs nothing: its input checks run after its modules load
    light = tuple(h for h in HEAVY if h != "mujoco")
    seen = _probe([["emulate", "--port", "0", "--rate", "100"]], heavy=light)
    got = seen["emulate --port 0 --rate 100"]
    assert got["code"] == 2 and "--rate: only with --realtime" in got["err"], got["err"]
    assert "cartpole_mj.plant.rig.emulator" in got["modules"]  # the command's own modules did load
    assert got["heavy"] == []


def test_the_swingup_choices_are_the_registry_s_laws() -> None:
    """``--swingup`` lists the built-in laws without the registry, the same names and lines the
    registry has once loaded, and a law registered at run time too."""
    from cartpole_mj.cli import build_parser
    from cartpole_mj.compose import simulate  # noqa: F401 - loads every law (compose.laws)
    from cartpole_mj.compose.law_names import BUILTIN_SWINGUP_LAWS, swingup_law_help
    from cartpole_mj.compose.registry import SWINGUP_LAW_HELP, SWINGUP_LAWS, register_swingup_law

    assert {k: SWINGUP_LAW_HELP[k] for k in BUILTIN_SWINGUP_LAWS} == BUILTIN_SWINGUP_LAWS
    assert list(swingup_law_help()) == list(SWINGUP_LAWS)

    def swingup_choices() -> tuple[str, ...]:
        run = build_parser()._subparsers._group_actions[0].choices["run"]  # type: ignore[union-attr]
        return next(a.choices for a in run._actions if a.dest == "swingup")

    register_swingup_law("test-startup-law", SWINGUP_LAWS["thesis"], "a law registered at run time")
    try:
        assert swingup_choices() == (*BUILTIN_SWINGUP_LAWS, "test-startup-law")
    finally:
        del SWINGUP_LAWS["test-startup-law"], SWINGUP_LAW_HELP["test-startup-law"]
    assert swingup_choices() == tuple(BUILTIN_SWINGUP_LAWS)


_IMPORT_PROBE = """
import json, sys
import cartpole_mj
before = sorted(m for m in sys.modules if m.split(".")[0] in ("numpy", "pydantic", "cartpole_mj"))
from cartpole_mj import schema
light = sorted(m for m in sys.modules if m.split(".")[0] in ("numpy", "pydantic"))
from cartpole_mj.schema import MAX_DURATION, ParameterError
after_light = sorted(m for m in sys.modules if m.split(".")[0] in ("numpy", "pydantic"))
print(json.dumps({"before": before, "light": light, "after_light": after_light}))
"""


def test_import_cartpole_mj_loads_neither_numpy_nor_pydantic() -> None:
    """``import cartpole_mj`` (and the schema's error type and limits) import only the standard
    library; the records, numpy and pydantic load when a name needs them."""
    out = subprocess.run([sys.executable, "-c", _IMPORT_PROBE], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["before"] == ["cartpole_mj"]
    assert seen["light"] == [] and seen["after_light"] == []


def test_the_lazy_names_are_the_modules_own() -> None:
    """Every name the lazy packages serve is the object of the module that defines it (one class, one
    value), and the light modules' constants are the records' defaults."""
    import cartpole_mj
    import cartpole_mj.calibrate as calibrate_pkg
    import cartpole_mj.schema as schema_pkg
    import cartpole_mj.viz as viz_pkg
    from cartpole_mj.calibrate import stages, workflow
    from cartpole_mj.compose import simulate
    from cartpole_mj.core import coords, params, reference
    from cartpole_mj.schema import core, documents, errors, limits, plant_file
    from cartpole_mj.schema import params as schema_params
    from cartpole_mj.sysid import fit_names, identify
    from cartpole_mj.viz import meta

    for name in cartpole_mj.__all__:
        owner = {"RunConfig": simulate, "RunResult": simulate, "simulate": simulate, "ParameterError": errors,
                 "ExplicitState": coords, "ImplicitState": coords, "Schedule": reference,
                 "parse_schedule": reference}.get(name, params)
        assert getattr(cartpole_mj, name) is getattr(owner, name), name
    for name in schema_pkg.__all__:
        value = getattr(schema_pkg, name)
        owners = (core, errors, limits, schema_params, plant_file)
        assert any(getattr(m, name, None) is value for m in owners), name
    assert core.ParameterError is errors.ParameterError is params.ParameterError is cartpole_mj.ParameterError
    assert documents.MAX_RUNS is limits.MAX_RUNS and schema_params.MAX_DURATION is limits.MAX_DURATION
    d = params.PlantParams()
    assert (d.velocity_limit, d.acceleration_limit, d.track_half_length) == (
        limits.VELOCITY_LIMIT, limits.ACCELERATION_LIMIT, limits.TRACK_HALF_LENGTH)
    for name in fit_names.__all__:
        assert getattr(identify, name) is getattr(fit_names, name), name
    for name in calibrate_pkg.__all__:
        owner = stages if name in stages.__all__ else workflow
        assert getattr(calibrate_pkg, name) is getattr(owner, name), name
    assert workflow.STAGES is stages.STAGES and workflow.STAGE_FILES is stages.STAGE_FILES
    assert viz_pkg.LogMeta is meta.LogMeta
    for pkg in (cartpole_mj, schema_pkg, calibrate_pkg, viz_pkg):
        with pytest.raises(AttributeError, match="no attribute 'nope'"):
            pkg.nope  # noqa: B018


def test_jsonsafe_still_cleans_numpy_values() -> None:
    """:func:`cartpole_mj.core.jsonsafe.sanitise` looks numpy up in ``sys.modules`` (no numpy value
    exists before numpy loads): numpy values (arrays, scalars, non-finite) are still made plain."""
    import numpy as np

    from cartpole_mj.core.jsonsafe import dumps

    got = json.loads(dumps({"a": np.array([1.0, np.inf]), "b": np.float32(0.5), "c": (1, float("nan"))}))
    assert got == {"a": [1.0, None], "b": 0.5, "c": [1, None],
                   "null_reasons": {"a[1]": "not finite: inf", "c[1]": "not finite: nan"}}
