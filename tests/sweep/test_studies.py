"""CI-size versions of the four shipped studies (experiments/sweep_studies.py --quick)."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import pytest

from experiments import sweep_studies as studies

from .conftest import REPO


def _rows(out: Path, name: str) -> list[dict]:
    return pq.read_table(out / name / "results.parquet").to_pylist()


@pytest.mark.parametrize("name", studies.STUDIES)
def test_quick_study_runs_and_draws_its_maps(name: str, tmp_path: Path) -> None:
    lines = studies.run_study(name, tmp_path, workers=1, quick=True, docs=False)
    rows = _rows(tmp_path, name)
    assert rows and any(line.startswith(f"sweep {name}:") for line in lines)
    pngs = list((tmp_path / name / "maps").glob("*.png"))
    assert pngs and all(p.stat().st_size > 1000 for p in pngs)
    if name in ("basin", "noise_delay"):
        # every stabiliser the registry has is in the study
        assert {r["stabilizer"] for r in rows} == {"pid-pbc", "lqr", "ida-pbc"}
    if name == "basin":
        assert {r["engine"] for r in rows} == {"batch"}  # 27 runs in one chunk: the batch engine
        assert any("entry-gate grid points" in line for line in lines)
        rest = [r for r in rows if r["theta0"] == 0.0 and r["theta_dot0"] == 0.0]
        assert len(rest) == 3 and all(r["success"] for r in rest)  # the upright at rest is kept
        far = [r for r in rows if abs(r["theta0"]) > 1.0 and abs(r["theta_dot0"]) == 4.0]
        assert far and not all(r["success"] for r in far)  # 60 deg, 4 rad/s: outside some basin
    if name == "noise_delay":
        clean = [r for r in rows if r["noise_theta"] == 0.0 and r["delay_ms"] == 0.0]
        assert clean and all(r["success"] for r in clean)
        worst = [r for r in rows if r["noise_theta"] == 0.1 and r["delay_ms"] == 80.0]
        assert worst and not any(r["success"] for r in worst)


@pytest.mark.slow
@pytest.mark.parametrize("name", studies.STUDIES)
def test_full_study_reproduces_its_published_summary(name: str, tmp_path: Path) -> None:
    """The long study itself (minutes on 2 cores; ``-m slow``): its full-size run reproduces the
    summary CSV published in docs/results/ exactly. The default suite runs the CI-size version above."""
    from cartpole_mj.sweep import load_spec
    from cartpole_mj.sweep.report import columns_of, summary_csv
    from cartpole_mj.sweep.store import ResultStore

    studies.run_study(name, tmp_path, workers=None, quick=False, docs=False)
    spec = load_spec(REPO / "experiments" / "sweeps" / f"{name}.toml")
    cols = columns_of(ResultStore(tmp_path / name, spec, spec.scenarios(), resume=True).table())
    summary_csv(cols, tuple(spec.grid), tmp_path / "summary.csv")
    published = REPO / "docs" / "results" / f"sweeps_{name}.csv"
    assert (tmp_path / "summary.csv").read_text() == published.read_text()
