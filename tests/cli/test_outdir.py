"""Output directories of `run` and `sweep`: one owner, full disks and unwritable paths in one line."""

from __future__ import annotations

import contextlib
import errno
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cartpole_mj.cli import main
from cartpole_mj.simulation.outdir import LOCK_NAME, claim

RUN = ["run", "--duration", "0.05"]
SPEC = ('[sweep]\nname = "disk"\nseed = 2\nbatch_size = 2\n[base]\nduration = 0.05\n'
        '[grid]\nm_p = [0.1, 0.2, 0.3, 0.4]\n')


def _enospc(*_: object, **__: object) -> None:
    raise OSError(errno.ENOSPC, "No space left on device")


def _files(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*")) if d.exists() else []


def _one_line(capsys: pytest.CaptureFixture[str]) -> str:
    # the error is one line; a short run's design-check warning (said before the run) is not the error
    err = [e for e in capsys.readouterr().err.strip().splitlines()
           if not e.startswith("cartpole-mj: design check")]
    assert len(err) == 1, err
    return err[0]


def test_run_into_a_claimed_directory_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    with claim(out):
        assert main([*RUN, "--out", str(out)]) == 2
        line = _one_line(capsys)
        assert str(out) in line and "in use by pid" in line
        assert _files(out) == [LOCK_NAME]
    assert main([*RUN, "--out", str(out), "--json"]) == 0
    assert _files(out) == ["metrics.json", "trajectory.parquet"]


@pytest.mark.parametrize("where", ["stream", "save", "metrics"])
def test_run_on_a_full_disk_is_one_line_and_leaves_nothing(tmp_path: Path, where: str,
                                                           monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "new" / "out"
    argv = [*RUN, "--out", str(out)]
    if where == "stream":  # the rows streamed to trajectory.parquet during the run
        monkeypatch.setattr(pq.ParquetWriter, "write_table", _enospc)
    elif where == "save":  # a kept trajectory (--rerun) saved at the end
        argv += ["--rerun", str(tmp_path / "r.rrd")]
        monkeypatch.setattr(pq, "write_table", _enospc)
    else:
        real = Path.write_text

        def write_text(self: Path, *a: object, **k: object) -> int:
            if "metrics.json" in self.name:
                _enospc()
            return real(self, *a, **k)

        monkeypatch.setattr(Path, "write_text", write_text)
    assert main(argv) == 1
    line = _one_line(capsys)
    name = "metrics.json" if where == "metrics" else "trajectory.parquet"
    assert str(out / name) in line and "No space left on device" in line
    assert not (tmp_path / "new").exists()  # the directories it created are gone again


def test_rerun_on_a_full_disk_keeps_the_previous_results(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main([*RUN, "--out", str(out), "--json"]) == 0
    before = {p: (out / p).read_bytes() for p in _files(out)}
    capsys.readouterr()
    monkeypatch.setattr(pq.ParquetWriter, "write_table", _enospc)
    assert main(["run", "--duration", "0.1", "--out", str(out)]) == 1
    assert "trajectory.parquet" in _one_line(capsys)
    assert {p: (out / p).read_bytes() for p in _files(out)} == before


@contextlib.contextmanager
def _immutable(path: Path) -> Iterator[None]:
    """``path`` unwritable even for root (chattr +i), or chmod 0o500 for a normal user."""
    if subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode != 0:
        path.chmod(0o500)
        try:
            (path / ".probe").touch()
        except OSError:
            pass
        else:
            (path / ".probe").unlink()
            path.chmod(0o700)
            pytest.skip("cannot make a directory unwritable here")
    try:
        yield
    finally:
        subprocess.run(["chattr", "-i", str(path)], capture_output=True)
        path.chmod(0o700)


def test_run_and_sweep_into_a_directory_unwritable_after_the_checks(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch,
                                                                    capsys: pytest.CaptureFixture[str]
                                                                    ) -> None:
    import cartpole_mj.cli.run as run_cli
    import cartpole_mj.cli.sweep as sweep_cli

    monkeypatch.setattr(run_cli, "check_output_dir", lambda *a: None)  # it changed after the check
    monkeypatch.setattr(sweep_cli, "check_output_dir", lambda *a: None)
    ro = tmp_path / "ro"
    ro.mkdir()
    spec = tmp_path / "disk.toml"
    spec.write_text(SPEC)
    with _immutable(ro):
        for argv in ([*RUN, "--out", str(ro)], [*RUN, "--out", str(ro / "sub")],
                     ["sweep", str(spec), "--out", str(ro), "--workers", "1", "--no-progress"]):
            assert main(argv) == 1, argv
            line = _one_line(capsys)
            assert str(ro) in line, line
        assert _files(ro) == []


def test_sweep_on_a_full_disk_in_consolidate_then_resume(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "disk.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    real = pq.write_table

    def write_table(table: object, where: object, *a: object, **k: object) -> None:
        if "results.parquet" in str(where):
            real(table, where, *a, **k)  # a partial file, then the disk is full
            _enospc()
        real(table, where, *a, **k)

    monkeypatch.setattr(pq, "write_table", write_table)
    argv = ["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress", "--no-maps"]
    assert main(argv) == 1
    line = _one_line(capsys)
    assert str(out / "results.parquet") in line and "No space left" in line and "--resume" in line
    assert not (out / "results.parquet").exists()
    assert not [p for p in _files(out) if p.endswith(".tmp") or LOCK_NAME in p]
    monkeypatch.setattr(pq, "write_table", real)
    assert main([*argv, "--resume"]) == 0
    assert pq.read_table(out / "results.parquet").column("run_id").to_pylist() == [0, 1, 2, 3]
