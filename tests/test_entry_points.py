"""The same plant gives the same answer from every entry point (the design source explicit).

For plant files no default was tuned for (a PI loop with delays, a distributed rod, dry friction
with ``r1`` off the design), the library call ``simulate`` (what ``run --plant-file F`` calls), a
one-row sweep with ``plant_file = F``, one with F's values in ``[base]``, in ``[grid]`` and drawn in
``[sample]`` (a one-value ``choice``), a lockstep emulator run over the rig's wire format, and the
same run inside a batch of other plants (5; 16 in the slow version) give identical
``time_to_stabilize``, switch time and final state (the batch to the last bit of its numpy
arithmetic: 1e-12), under either design source; each result says which design it used.
"""

from __future__ import annotations

import math
from dataclasses import asdict, fields, replace
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj import results
from cartpole_mj.compose.simulate import RunConfig, simulate, simulate_batch
from cartpole_mj.core.params import PlantParams
from cartpole_mj.sweep import parse_spec, run_sweep
from tests import warm

DEFAULT = PlantParams()
PLANTS = {
    "pi-delay": PlantParams(inner_loop="pi", ki=3000.0, kv=420.0, actuation_delay=0.002,
                            measurement_delay=0.001),
    "rod": PlantParams(m_p=0.15, m_rod=0.08),
    "friction-r1": PlantParams(r1=0.045, rail_friction=0.3, hinge_friction=0.0005),
}
"""Held-out plants: none of them is the design's."""
DURATION = 6.0
SWINGUP = "energy-pumping"
"""A law that swings up in about 2 s, so the handover happens within the short runs."""
LAWS = {"energy-pumping": ("energy-pumping", False), "robust": ("thesis", True), "thesis": ("thesis", False),
        "optimal": ("optimal", False)}
"""Swing-up law (and the robust preset) by test name: ``(swingup, robust)``."""
QUICK = [("energy-pumping", "pi-delay", "plant"), ("energy-pumping", "rod", "nominal"),
         ("robust", "friction-r1", "plant"), ("thesis", "rod", "plant")]
"""The default suite's cases; the whole matrix (every law, plant and design source) is marked slow."""
FULL = [(law, name, design) for law in LAWS for name in PLANTS for design in ("plant", "nominal")
        if (law, name, design) not in QUICK and (law, name, design) != ("optimal", "pi-delay", "plant")]
"""(The optimal law has no design for a PI loop with delays: it refuses one from every entry point.)"""


_RUNS: list[tuple[RunConfig, object]] = []


def _simulate(cfg: RunConfig):
    """``simulate(cfg)``, run once per distinct configuration in this module: the library's run is the
    reference the entry points are compared with, and several tests compare against the same one (a
    run is a deterministic function of its configuration)."""
    for done, result in _RUNS:
        if done == cfg:
            return result
    _RUNS.append((cfg, simulate(cfg)))
    return _RUNS[-1][1]


def _changed(p: PlantParams) -> dict[str, object]:
    return {f.name: getattr(p, f.name) for f in fields(PlantParams)
            if getattr(p, f.name) != getattr(DEFAULT, f.name)}


def _toml(values: dict[str, object]) -> str:
    def fmt(v: object) -> str:
        return f'"{v}"' if isinstance(v, str) else repr(float(v)) if isinstance(v, float) else repr(v)

    return "".join(f"{k} = {fmt(v)}\n" for k, v in values.items())


def _library(plant: PlantParams, design: str, law: str = "energy-pumping") -> dict[str, float]:
    swingup, robust = LAWS[law]
    cfg = RunConfig(plant_params=plant, duration=DURATION, swingup_law=swingup, robust=robust,
                    design_source=design)
    r = _simulate(cfg)
    assert r.metrics["design"] == design
    return _outcome(r.metrics, r.trajectory.columns)


FINAL = ("final_theta_wrapped", "final_x_c_error")


def _outcome(m: dict, cols: dict) -> dict[str, float]:
    out = {"time_to_stabilize": m["time_to_stabilize"], "switch_time": m["switch_time"],
           **{k: m[k] for k in FINAL}}
    out.update({f"final_{k}": float(cols[k][-1]) for k in ("theta", "x_c", "theta_dot", "x_c_dot")})
    return out


def _sweep(tmp: Path, tag: str, base: str, grid: str = "", sample: str = "", law: str = "energy-pumping"
           ) -> dict[str, float]:
    swingup, robust = LAWS[law]
    text = (f'[sweep]\nname = "{tag}"\n[base]\nduration = {DURATION}\nswingup = "{swingup}"\n'
            f'robust = {str(robust).lower()}\n{base}'
            + (f"[grid]\n{grid}" if grid else "") + (f"[sample]\nn = 1\n{sample}" if sample else ""))
    (tmp / f"{tag}.toml").write_text(text)
    import tomllib

    spec = parse_spec(tomllib.loads(text), str(tmp / f"{tag}.toml"), root=tmp)
    res = run_sweep(spec, tmp / tag, workers=1, progress=False)
    assert res.n_failed == 0, res.first_error
    df = results.load(tmp / tag)
    assert len(df) == 1
    row = df.iloc[0]
    return row


def _row_outcome(row) -> dict[str, float]:
    def val(k: str) -> float | None:
        v = row[k]
        return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)

    return {"time_to_stabilize": val("time_to_stabilize"), "switch_time": val("switch_time"),
            **{k: val(k) for k in FINAL}}


def _every_entry_point(tmp_path: Path, law: str, name: str, design: str) -> None:
    plant = PLANTS[name]
    want = _library(plant, design, law)
    if law != "thesis":  # the thesis law switches after 11.8 s: its rows are compared all the same
        assert want["time_to_stabilize"] is not None  # the comparison is about a real handover
    values = _changed(plant)
    (tmp_path / "plant.toml").write_text("[plant]\n" + _toml(values))
    d = f'design = "{design}"\n'
    rows = {
        "plant_file": _sweep(tmp_path, "file", d + 'plant_file = "plant.toml"\n', law=law),
        "base": _sweep(tmp_path, "base", d + _toml(values), law=law),
        "grid": _sweep(tmp_path, "grid", d, grid="".join(f"{k} = [{_toml({k: v}).split(' = ')[1].strip()}]\n"
                                                      for k, v in values.items()), law=law),
        "sample": _sweep(tmp_path, "sample", d, sample="".join(
            f"{k} = {{ choice = [{_toml({k: v}).split(' = ')[1].strip()}] }}\n" for k, v in values.items()),
            law=law),
    }
    want_row = {k: want[k] for k in ("time_to_stabilize", "switch_time", *FINAL)}
    for where, row in rows.items():
        assert row["design"] == design, where
        assert _row_outcome(row) == want_row, where


@pytest.mark.parametrize(("law", "name", "design"), QUICK)
def test_every_entry_point_gives_the_same_answer(tmp_path: Path, law: str, name: str, design: str) -> None:
    _every_entry_point(tmp_path, law, name, design)


@pytest.mark.slow
@pytest.mark.parametrize(("law", "name", "design"), FULL)
def test_every_entry_point_gives_the_same_answer_every_law(tmp_path: Path, law: str, name: str,
                                                          design: str) -> None:
    _every_entry_point(tmp_path, law, name, design)


def _same_run_inside_a_batch(design: str, size: int) -> None:
    """The run at an inner position of a batch of ``size`` runs of other plants (each its own gains: the
    batch evaluates one law per plant on its rows) equals the run alone."""
    plant = PLANTS["friction-r1"]
    cfg = RunConfig(plant_params=plant, duration=DURATION, swingup_law=SWINGUP, design_source=design)
    alone = simulate(cfg)
    others = [replace(cfg, plant_params=replace(plant, m_p=0.1 + 0.02 * i)) for i in range(size - 1)]
    at = (size - 1) // 2  # 16: the 8th, as before
    batch = simulate_batch([*others[:at], cfg, *others[at:]])
    res = batch[at]
    assert not isinstance(res, Exception)
    got = _outcome(res.metrics, res.trajectory.columns)
    want = _outcome(alone.metrics, alone.trajectory.columns)
    # the handover times are the same sample; the batch engine evaluates the same laws on (B,) arrays,
    # whose numpy arithmetic may round the last bit differently from the float path
    assert {k: got[k] for k in ("time_to_stabilize", "switch_time")} == {
        k: want[k] for k in ("time_to_stabilize", "switch_time")}
    assert got == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert res.metrics["design"] == design


@pytest.mark.parametrize("design", ["plant", "nominal"])
def test_the_same_run_inside_a_batch_of_5(design: str) -> None:
    """The default suite's batch: two plants on each side (the cost grows with the number of plants)."""
    _same_run_inside_a_batch(design, 5)


@pytest.mark.slow
@pytest.mark.parametrize("design", ["plant", "nominal"])
def test_the_same_run_inside_a_batch_of_16(design: str) -> None:
    _same_run_inside_a_batch(design, 16)


@pytest.mark.parametrize("design", ["plant", "nominal"])
@pytest.mark.parametrize("name", ["pi-delay", "rod"])
def test_a_lockstep_emulator_run_gives_the_same_answer(name: str, design: str) -> None:
    """``cartpole-mj emulate --plant-file F`` + ``cartpole-mj rig``: the rig's wire format in lockstep,
    the same scheme; the rows up to the run's end (before the rig's stop ramp) equal the library's."""
    from cartpole_mj.rig.session import default_safety, run_session
    from tests.rig.helpers import ThreadEmulator, udp_plant

    plant = PLANTS[name]
    cfg = RunConfig(plant_params=plant, duration=DURATION, swingup_law=SWINGUP, design_source=design)
    direct = _simulate(cfg)
    emu = ThreadEmulator(plant, cfg.control_period)
    safety = default_safety(cfg)
    safety.arm()
    rig = run_session(cfg, udp_plant(emu.address, plant, cfg.control_period), safety)
    emu.join()
    assert rig.metrics["design"] == design
    n = len(direct.trajectory)
    for k in ("theta", "x_c", "theta_dot", "x_c_dot", "mode"):
        assert np.array_equal(rig.trajectory[k][:n], direct.trajectory[k]), k
    # the rig knows only its measurement (here 1 ms late): its time is the simulation's measured one
    assert rig.metrics["time_to_stabilize"] == direct.metrics["time_to_stabilize_measured"]


@pytest.mark.parametrize("design", ["plant", "nominal"])
def test_emulate_plus_rig_on_the_command_line_gives_the_same_answer(tmp_path: Path, design: str,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """``cartpole-mj emulate --plant-file F --lockstep`` (its own process) + ``cartpole-mj rig
    --plant-file F --design D --arm --json``: the rig's metrics are the library's."""
    import json
    import os
    import subprocess
    import sys

    from cartpole_mj.cli import main

    plant = PLANTS["pi-delay"]
    f = tmp_path / "plant.toml"
    f.write_text("[plant]\n" + _toml(_changed(plant)))
    root = Path(__file__).resolve().parents[1]
    emu = warm.Popen([sys.executable, "-m", "cartpole_mj.cli", "emulate", "--port", "0", "--lockstep",
                      "--once", "--idle-timeout", "0.3", "--plant-file", str(f)],
                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                     env={**os.environ, "PYTHONPATH": str(root)})
    try:
        line = emu.stdout.readline()
        assert line.startswith("listening on 127.0.0.1:"), line + emu.stderr.read()
        port = line.split(":")[1].split()[0]
        code = main(["rig", "--host", "127.0.0.1", "--port", port, "--arm", "--json", "--plant-file", str(f),
                     "--design", design, "--swingup", SWINGUP, "--duration", str(DURATION)])
        emu.wait(30)
    finally:
        if emu.poll() is None:
            emu.kill()
    m = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == 0 and m["design"] == design
    direct = _simulate(RunConfig(plant_params=plant, duration=DURATION, swingup_law=SWINGUP,
                                 design_source=design))
    assert m["time_to_stabilize"] == direct.metrics["time_to_stabilize_measured"]  # the rig: measured
    assert m["switch_time"] == direct.metrics["switch_time"]


def test_the_design_source_decides_the_gains() -> None:
    plant = PLANTS["friction-r1"]
    own = RunConfig(plant_params=plant, design_source="plant")
    nominal = RunConfig(plant_params=plant, design_source="nominal")
    assert own.design.physical.r1 == plant.r1
    assert nominal.design.physical == DEFAULT.nominal()
    assert RunConfig(plant_params=plant).design_source == "plant"  # the documented default
    assert RunConfig(nominal=DEFAULT.nominal()).design_source == "nominal"
    assert asdict(own)["design_source"] == "plant"
    from cartpole_mj.core.params import ParameterError

    with pytest.raises(ParameterError, match="design"):
        RunConfig(design_source="identified")
    with pytest.raises(ParameterError, match="design"):
        RunConfig(nominal=DEFAULT.nominal(), design_source="plant")
    assert np.isfinite(plant.nominal().l)
    # with_() changes the design source from the values as given, not as resolved
    back = RunConfig(plant_params=plant, design_source="nominal").with_(design_source="plant")
    assert back.design_source == "plant" and back.design.physical == plant.nominal()
    study = RunConfig(plant_params=plant).with_(nominal=DEFAULT.nominal())
    assert study.design_source == "nominal"
    assert study.with_(duration=2.0).design_source == "nominal"


def test_the_design_source_on_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    """``--design`` where something is designed (run, rig, basin), refused where nothing is."""
    import json

    from cartpole_mj.cli import main

    assert main(["run", "--r1", "0.05", "--design", "nominal", "--duration", "0.5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["design"] == "nominal"
    args = ["basin", "--r1", "0.06", "--samples", "16", "--duration", "1", "--json"]
    assert main([*args, "--design", "nominal"]) == 0
    nominal = json.loads(capsys.readouterr().out)
    assert main(args) == 0
    own = json.loads(capsys.readouterr().out)
    assert (nominal["design"], own["design"]) == ("nominal", "plant")
    assert nominal["P"] != own["P"]  # the r1 of the design differs
    with pytest.raises(SystemExit) as exc:
        main(["emulate", "--design", "nominal"])
    assert exc.value.code == 2
    capsys.readouterr()
