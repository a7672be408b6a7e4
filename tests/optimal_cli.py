"""``cartpole-mj run --swingup optimal --plant-file PLANT.toml --duration 4 --json`` on a plant given
as fields: the metrics it prints (shared by the optimal law's CLI tests)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def run_optimal_on_plant(plant: dict[str, Any], tmp_path: Path, capsys: Any) -> dict[str, Any]:
    """Write ``plant`` as a ``[plant]`` file, run the optimal law on it through the CLI and return the
    run's metrics (the command must succeed)."""
    from cartpole_mj.cli import main

    lines = ["[plant]"] + [f"{k} = {json.dumps(v)}" for k, v in plant.items()]
    (tmp_path / "plant.toml").write_text("\n".join(lines) + "\n")
    rc = main(["run", "--swingup", "optimal", "--plant-file", str(tmp_path / "plant.toml"),
               "--duration", "4", "--json"])
    assert rc in (0, None)
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    return out.get("metrics", out)
