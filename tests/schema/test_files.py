"""Files are written whole or not at all (:mod:`cartpole_mj.schema.files`): plant files, trajectories,
metrics and basin estimates, from the library and the command line (issue 21, item 8)."""

from __future__ import annotations

import errno
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.core.params import PlantParams
from cartpole_mj.schema import load_plant_file, save_plant_file
from cartpole_mj.schema.files import OutputError
from cartpole_mj.simulation.trajectory import Trajectory


def _full_disk_after(nbytes: int):
    """A ``write`` that writes ``nbytes`` and then fails as a full disk does."""
    def write(self: Path, data: str, *args: object, **kwargs: object) -> int:
        with open(self, "w") as fh:
            fh.write(data[:nbytes])
        raise OSError(errno.ENOSPC, "No space left on device")
    return write


def test_a_plant_file_is_never_left_half_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "plant.toml"
    save_plant_file(PlantParams(kv=100.0), path)
    before = path.read_text()
    monkeypatch.setattr(Path, "write_text", _full_disk_after(40))
    with pytest.raises(OutputError, match=r"plant\.toml"):
        save_plant_file(PlantParams(kv=200.0), path, option="--out")
    monkeypatch.undo()
    assert path.read_text() == before and load_plant_file(path).kv == 100.0
    assert [p.name for p in tmp_path.iterdir()] == ["plant.toml"]


@pytest.mark.parametrize("suffix", [".parquet", ".npz"])
def test_a_trajectory_is_never_left_half_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                 suffix: str) -> None:
    traj = Trajectory({"t": np.arange(5.0), "theta": np.zeros(5)}, {"config": {}})
    path = tmp_path / f"trajectory{suffix}"

    def fail(*args: object, **kwargs: object) -> None:
        Path(args[1] if suffix == ".parquet" else args[0]).write_bytes(b"PAR1")
        raise OSError(errno.ENOSPC, "No space left on device")

    if suffix == ".parquet":
        import pyarrow.parquet as pq

        monkeypatch.setattr(pq, "write_table", fail)
    else:
        monkeypatch.setattr(np, "savez_compressed", fail)
    with pytest.raises(OutputError, match=f"trajectory{suffix}"):
        traj.save(path)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    assert Trajectory.load(traj.save(path))["theta"].tolist() == [0.0] * 5


def test_the_command_line_says_one_line_and_exits_1(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from cartpole_mj.cli import main

    monkeypatch.setattr(Path, "write_text", _full_disk_after(10))
    out = tmp_path / "basin.json"
    assert main(["basin", "--samples", "16", "--duration", "1", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "basin.json" in err[0] and "No space left" in err[0]
    assert list(tmp_path.iterdir()) == []
