"""One output directory, one owner: racing sweeps, stale claims, foreign parts on load."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cartpole_mj import results
from cartpole_mj.cli import main
from cartpole_mj.simulation.outdir import LOCK_NAME, ClaimError, claim
from cartpole_mj.sweep import parse_spec, run_sweep
from cartpole_mj.sweep.store import StoreError, rows_digest
from tests import warm

from .conftest import REPO, read_rows


def _spec(name: str, m_p: list[float]) -> dict[str, Any]:
    return {"sweep": {"name": name, "seed": 5, "batch_size": 2}, "base": {"duration": 0.05},
            "grid": {"m_p": m_p}}


SPEC_A = _spec("race-a", [0.1, 0.15, 0.2, 0.25])
SPEC_B = _spec("race-b", [0.3, 0.35, 0.4, 0.45])


RACER = """
import json, sys, time
from pathlib import Path
from cartpole_mj.sweep import parse_spec, run_sweep
from cartpole_mj.sweep.store import StoreError
spec, outs, sync = json.loads(sys.argv[1]), json.loads(sys.argv[2]), Path(sys.argv[3])
name = spec["sweep"]["name"]
for i, out in enumerate(outs):
    (sync / f"ready-{name}-{i}").touch()
    deadline = time.monotonic() + 60
    while not (sync / f"go-{i}").exists() and time.monotonic() < deadline:
        time.sleep(0.0005)
    try:
        run_sweep(parse_spec(spec, "race.toml"), out, workers=1, progress=False, quiet=True, maps=False)
        what = "ok"
    except StoreError as exc:
        what = f"refused: {exc}"
    print(json.dumps([name, out, what]), flush=True)
"""


def test_two_sweeps_racing_into_one_new_directory_one_wins(tmp_path: Path) -> None:
    """Two processes released together (a file both wait on), four rounds: exactly one owner each."""
    outs = [str(tmp_path / f"out{i}") for i in range(4)]
    sync = tmp_path / "sync"
    sync.mkdir()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    procs = [warm.python(RACER, json.dumps(spec), json.dumps(outs), str(sync), env=env,
                         stdout=subprocess.PIPE, text=True) for spec in (SPEC_A, SPEC_B)]
    try:
        for i in range(len(outs)):
            deadline = time.monotonic() + 60
            while len(list(sync.glob(f"ready-*-{i}"))) < 2 and time.monotonic() < deadline:
                time.sleep(0.001)
            (sync / f"go-{i}").touch()
        outputs = [p.communicate(timeout=90)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    got = [json.loads(line) for text in outputs for line in text.splitlines()]
    assert len(got) == 2 * len(outs), outputs
    for out in outs:
        mine = [(name, what) for name, o, what in got if o == out]
        winners = [name for name, what in mine if what == "ok"]
        assert len(winners) == 1, mine
        (loser,) = [what for _, what in mine if what != "ok"]
        assert out in loser and "\n" not in loser
        spec = SPEC_A if winners[0] == "race-a" else SPEC_B
        rows = read_rows(Path(out) / "results.parquet")
        assert [r["m_p"] for r in rows] == spec["grid"]["m_p"]
        assert json.loads((Path(out) / "sweep.json").read_text())["name"] == winners[0]
        assert not (Path(out) / LOCK_NAME).exists()  # released at the end


def test_a_claimed_directory_is_refused_and_nothing_written(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "new" / "out"
    spec = tmp_path / "a.toml"
    spec.write_text('[sweep]\nname = "a"\nbatch_size = 2\n[base]\nduration = 0.05\n'
                    '[grid]\nm_p = [0.1, 0.2]\n')
    held = claim(out)  # another sweep (or run) owns it
    try:
        with pytest.raises(StoreError, match="in use by pid"):
            run_sweep(parse_spec(SPEC_A, "a.toml"), out, workers=1, progress=False, quiet=True)
        assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(out) in err[0] and "in use" in err[0]
        assert [p.name for p in out.iterdir()] == [LOCK_NAME]
        with pytest.raises(ClaimError):
            claim(out)
    finally:
        held.release()
    res = run_sweep(parse_spec(SPEC_A, "a.toml"), out, workers=1, progress=False, quiet=True, maps=False)
    assert res.n_runs == 4


def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_a_stale_claim_of_a_dead_process_is_taken_over_and_resume_works(tmp_path: Path) -> None:
    spec = parse_spec(SPEC_A, "a.toml")
    out = tmp_path / "out"
    first = run_sweep(spec, out, workers=1, progress=False, quiet=True, maps=False)
    shutil.rmtree(out / "parts")
    (out / "results.parquet").unlink()  # as after a kill -9 before the first part
    (out / LOCK_NAME).write_text(json.dumps({"pid": _dead_pid(), "host": socket.gethostname()}))
    res = run_sweep(spec, out, workers=1, resume=True, progress=False, quiet=True, maps=False)
    assert rows_digest(read_rows(res.results)) == rows_digest(read_rows(first.results))
    assert not (out / LOCK_NAME).exists()
    (out / LOCK_NAME).write_text(json.dumps({"pid": os.getppid(), "host": socket.gethostname()}))
    with pytest.raises(StoreError, match=f"in use by pid {os.getppid()}"):  # a live owner is respected
        run_sweep(spec, out, workers=1, resume=True, progress=False, quiet=True, maps=False)


@pytest.fixture(scope="module")
def two_sweeps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("claim")
    a, b = base / "a", base / "b"
    run_sweep(parse_spec(SPEC_A, "a.toml"), a, workers=1, progress=False, quiet=True, maps=False)
    run_sweep(parse_spec(SPEC_B, "b.toml"), b, workers=1, progress=False, quiet=True, maps=False)
    return a, b


def test_load_refuses_a_part_of_another_sweep(two_sweeps: tuple[Path, Path], tmp_path: Path) -> None:
    a, b = two_sweeps
    out = tmp_path / "a"
    shutil.copytree(a, out)
    (out / "results.parquet").unlink()  # still running: the parts are read
    assert len(results.load(out)) == 4
    shutil.copy(b / "parts" / "chunk-000001.parquet", out / "parts" / "chunk-000001.parquet")
    with pytest.raises(results.ResultsError, match=r"chunk-000001.parquet: refused.*another sweep spec"):
        results.load(out)
    shutil.copy(a / "parts" / "chunk-000000.parquet", out / "parts" / "chunk-000001.parquet")
    with pytest.raises(results.ResultsError, match=r"chunk-000001.parquet: refused.*holds chunk 0"):
        results.load(out)
    (out / "parts" / "chunk-000001.parquet").write_bytes(b"PAR1 garbage")
    with pytest.raises(results.ResultsError, match=r"chunk-000001.parquet: refused.*unreadable"):
        results.load(out)


def test_load_refuses_results_of_another_sweep(two_sweeps: tuple[Path, Path], tmp_path: Path) -> None:
    a, b = two_sweeps
    out = tmp_path / "a"
    shutil.copytree(a, out)
    shutil.copy(b / "results.parquet", out / "results.parquet")
    with pytest.raises(results.ResultsError, match=r"results.parquet: refused.*another sweep spec"):
        results.load(out)
    table = pq.read_table(a / "results.parquet")  # one value edited, the record kept
    edited = table.set_column(table.column_names.index("m_p"), "m_p",
                              pa.array([0.5, *table.column("m_p").to_pylist()[1:]]))
    pq.write_table(edited.replace_schema_metadata(table.schema.metadata), out / "results.parquet")
    with pytest.raises(results.ResultsError, match="checksum mismatch in chunk 0"):
        results.load(out)
    # a record-less file holding a run twice
    pq.write_table(pa.concat_tables([table.replace_schema_metadata(None)] * 2), out / "results.parquet")
    with pytest.raises(results.ResultsError, match="more than once"):
        results.load(out)

