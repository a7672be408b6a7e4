"""The same plant gives the same answer from every entry point (the design source explicit).

For plant files no default was tuned for (a PI loop with delays, a distributed rod, dry friction
with ``r1`` off the design), the library call ``simulate`` (what ``run --plant-file F`` calls), a
one-row sweep with ``plant_file = F``, one with F's values in ``[base]``, in ``[grid]`` and drawn in
``[sample]`` (a one-value ``choice``), and the same run inside a batch of 16 give identical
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


def _changed(p: PlantParams) -> dict[str, object]:
    return {f.name: getattr(p, f.name) for f in fields(PlantParams)
            if getattr(p, f.name) != getattr(DEFAULT, f.name)}


def _toml(values: dict[str, object]) -> str:
    def fmt(v: object) -> str:
        return f'"{v}"' if isinstance(v, str) else repr(float(v)) if isinstance(v, float) else repr(v)

    return "".join(f"{k} = {fmt(v)}\n" for k, v in values.items())


def _library(plant: PlantParams, design: str) -> dict[str, float]:
    cfg = RunConfig(plant_params=plant, duration=DURATION, swingup_law=SWINGUP, design_source=design)
    r = simulate(cfg)
    assert r.metrics["design"] == design
    return _outcome(r.metrics, r.trajectory.columns)


FINAL = ("final_theta_wrapped", "final_x_c_error")


def _outcome(m: dict, cols: dict) -> dict[str, float]:
    out = {"time_to_stabilize": m["time_to_stabilize"], "switch_time": m["switch_time"],
           **{k: m[k] for k in FINAL}}
    out.update({f"final_{k}": float(cols[k][-1]) for k in ("theta", "x_c", "theta_dot", "x_c_dot")})
    return out


def _sweep(tmp: Path, tag: str, base: str, grid: str = "", sample: str = "") -> dict[str, float]:
    text = (f'[sweep]\nname = "{tag}"\n[base]\nduration = {DURATION}\nswingup = "{SWINGUP}"\n{base}'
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


@pytest.mark.parametrize("design", ["plant", "nominal"])
@pytest.mark.parametrize("name", list(PLANTS))
def test_every_entry_point_gives_the_same_answer(tmp_path: Path, name: str, design: str) -> None:
    plant = PLANTS[name]
    want = _library(plant, design)
    assert want["time_to_stabilize"] is not None  # the comparison is about a real handover
    values = _changed(plant)
    (tmp_path / "plant.toml").write_text("[plant]\n" + _toml(values))
    d = f'design = "{design}"\n'
    rows = {
        "plant_file": _sweep(tmp_path, "file", d + 'plant_file = "plant.toml"\n'),
        "base": _sweep(tmp_path, "base", d + _toml(values)),
        "grid": _sweep(tmp_path, "grid", d, grid="".join(f"{k} = [{_toml({k: v}).split(' = ')[1].strip()}]\n"
                                                      for k, v in values.items())),
        "sample": _sweep(tmp_path, "sample", d, sample="".join(
            f"{k} = {{ choice = [{_toml({k: v}).split(' = ')[1].strip()}] }}\n" for k, v in values.items())),
    }
    want_row = {k: want[k] for k in ("time_to_stabilize", "switch_time", *FINAL)}
    for where, row in rows.items():
        assert row["design"] == design, where
        assert _row_outcome(row) == want_row, where


@pytest.mark.parametrize("design", ["plant", "nominal"])
def test_the_same_run_inside_a_batch_of_16(design: str) -> None:
    plant = PLANTS["friction-r1"]
    cfg = RunConfig(plant_params=plant, duration=DURATION, swingup_law=SWINGUP, design_source=design)
    alone = simulate(cfg)
    others = [replace(cfg, plant_params=replace(plant, m_p=0.1 + 0.02 * i)) for i in range(15)]
    batch = simulate_batch([*others[:7], cfg, *others[7:]])
    res = batch[7]
    assert not isinstance(res, Exception)
    got = _outcome(res.metrics, res.trajectory.columns)
    want = _outcome(alone.metrics, alone.trajectory.columns)
    # the handover times are the same sample; the batch engine evaluates the same laws on (B,) arrays,
    # whose numpy arithmetic may round the last bit differently from the float path
    assert {k: got[k] for k in ("time_to_stabilize", "switch_time")} == {
        k: want[k] for k in ("time_to_stabilize", "switch_time")}
    assert got == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert res.metrics["design"] == design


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
