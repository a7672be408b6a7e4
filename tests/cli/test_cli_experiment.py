"""CLI: ``experiment`` (metrics JSON + .rrd + PNG, validation before running), ``view``, ``run --rerun``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cartpole_mj.cli import main
from cartpole_mj.viz.rrd_read import read_recording

CONFIG = """
title = "short stabiliser check"
thesis = "Fig. 4.9"
thesis_result = "converges, PID-PBC ~ LQR"
[run]
mode = "stabilizer"
duration = 1.0
x0 = { theta_deg = 10.0, theta_dot = 0.0 }
[plant]
r1 = 0.0
[[variants]]
label = "PID-PBC"
stabilizer = "pid-pbc"
[[variants]]
label = "LQR"
stabilizer = "lqr"
"""


def test_experiment_writes_metrics_rrd_png(tmp_path, capsys):
    cfg = tmp_path / "short.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "out"
    assert main(["experiment", str(cfg), "--out", str(out)]) == 0
    target = out / "short"
    summary = json.loads((target / "metrics.json").read_text())
    assert summary["thesis"] == "Fig. 4.9" and set(summary["runs"]) == {"PID-PBC", "LQR"}
    for label, slug in (("PID-PBC", "pid_pbc"), ("LQR", "lqr")):
        m = summary["runs"][label]["metrics"]
        assert m["switch_time"] is None and np.isfinite(m["max_abs_velocity_command"])
        assert summary["runs"][label]["config"]["stabilizer"] == label.lower()
        rrd = target / f"short_{slug}.rrd"
        ent = read_recording(rrd)
        assert len(ent["/state"]["time"]) == 1001
        assert [s[0] for s in ent["/mode"]["StateChange:state"]] == ["stabilize"]
    png = target / "short.png"
    assert png.is_file() and 10_000 < png.stat().st_size < 150_000
    assert "short" in capsys.readouterr().out


def test_bad_config_stops_everything(tmp_path, capsys):
    good = tmp_path / "good.toml"
    good.write_text(CONFIG)
    bad = tmp_path / "bad.toml"
    bad.write_text(CONFIG.replace("duration = 1.0", "duration = 1.0\nspeed = 2"))
    out = tmp_path / "out"
    assert main(["experiment", str(good), str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml: run.speed: unknown key" in err[0]
    assert not out.exists()  # nothing run, nothing written


def test_experiment_check_all(capsys):
    assert main(["experiment", "--all", "--check"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) >= 7 and all(line.startswith("ok ") for line in lines)


def test_view_validates_and_builds_command(tmp_path, capsys):
    assert main(["view", str(tmp_path / "x.txt")]) == 2
    assert "FILE.rrd" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing.rrd")]) == 2
    assert "does not exist" in capsys.readouterr().err
    rrd = tmp_path / "a.rrd"
    assert main(["run", "--duration", "0.5", "--plant", "snf", "--rerun", str(rrd), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    ent = read_recording(rrd)
    assert len(ent["/state"]["time"]) == 501 and metrics["switch_time"] is None
    assert main(["view", str(rrd), "--print-command"]) == 0
    cmd = capsys.readouterr().out.split()
    assert Path(cmd[0]).name == "rerun" and cmd[-1] == str(rrd)


def test_run_rerun_rejects_bad_path(tmp_path, capsys):
    assert main(["run", "--duration", "0.1", "--rerun", str(tmp_path / "a.txt")]) == 2
    assert "--rerun" in capsys.readouterr().err
    # one rule for every output path (docs/notes/hardening.md): missing parents are created, but a
    # parent that cannot be created (a file in the way) is refused before anything runs
    (tmp_path / "no").write_text("a file")
    assert main(["run", "--duration", "0.1", "--rerun", str(tmp_path / "no" / "sub" / "a.rrd")]) == 2
    assert "--rerun" in capsys.readouterr().err
    assert (tmp_path / "no").read_text() == "a file"


def test_markdown_gallery(tmp_path, capsys):
    cfg = tmp_path / "short.toml"
    cfg.write_text(CONFIG)
    md = tmp_path / "docs" / "results" / "gallery.md"
    figs = tmp_path / "docs" / "figures"
    assert main(["experiment", str(cfg), "--out", str(tmp_path / "out"), "--no-rrd",
                 "--markdown", str(md), "--figures", str(figs)]) == 0
    text = md.read_text()
    rows = [line for line in text.splitlines() if line.startswith("| ")]
    assert len(rows) == 1 + 2  # header + one row per variant
    summary = json.loads((tmp_path / "out" / "short" / "metrics.json").read_text())
    for row, label in zip(rows[1:], ("PID-PBC", "LQR"), strict=True):
        run = summary["runs"][label]
        stab = "yes" if run["metrics"]["stabilized"] else "no"
        closest = run["orbit"]["closest_to_upright_deg"]
        assert f"| {label} | n/a (stabilizer only) | {stab} | {closest:.2f} deg" in row
        assert f"| {run['orbit']['E_final_mean']:+.3f} |" in row
    assert "`short`" in rows[1] and "`short`" not in rows[2]
    assert (figs / "short.png").is_file() and 'src="../figures/short.png"' in rows[1]
    assert not list((tmp_path / "out" / "short").glob("*.rrd"))


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # live streams skip the manifest
def test_run_spawn_streams_blocks(tmp_path, monkeypatch, capsys):
    """--spawn streams 0.1-s blocks through RerunLogger; here the viewer is replaced by a file."""
    import cartpole_mj.viz.rerun_log as rl

    target = tmp_path / "live.rrd"
    real_open = rl.open_recording
    calls = []

    def fake_open(path=None, *, spawn=False, **kw):
        calls.append((path, spawn))
        return real_open(target, **kw)  # no viewer in CI: stream to a file instead

    monkeypatch.setattr(rl, "open_recording", fake_open)
    assert main(["run", "--duration", "0.35", "--plant", "snf", "--spawn", "--json"]) == 0
    assert calls == [(None, True)]
    metrics = json.loads(capsys.readouterr().out)
    ent = read_recording(target)
    assert len(ent["/state"]["time"]) == 351 and metrics["switch_time"] is None
    assert len(ent["/storage/U"]["time"]) == 351  # storages computed per streamed block
