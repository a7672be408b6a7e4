"""``cartpole-mj emulate`` and ``cartpole-mj rig`` end to end on loopback."""

from __future__ import annotations

import json

import pytest

from cartpole_mj.cli import main


def test_rig_against_the_emulator_prints_metrics_and_realtime_stats(emulator, capsys, tmp_path):
    rrd = tmp_path / "rig.rrd"
    code = main(["rig", "--host", "127.0.0.1", "--port", str(emulator), "--arm", "--json", "--mode",
                 "stabilizer", "--theta0", "0.05", "--theta-dot0", "0", "--duration", "2",
                 "--rerun", str(rrd), "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0 and len(out) == 1
    m = json.loads(out[0])
    assert m["stabilized"] is True and m["safety"]["fault"] is None
    assert m["realtime"]["periods"] == 2000 and m["realtime"]["latency_us"]["p99"] > 0
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["realtime"]["periods"] == 2000
    from cartpole_mj.rig.session import REALTIME_ENTITY, SAFETY_ENTITY
    from cartpole_mj.viz.rrd_read import read_recording

    entities = read_recording(rrd)
    lat = entities["/" + REALTIME_ENTITY]
    assert lat["time"].size == 2000 and all(v[0] > 0 for v in lat["Scalars:scalars"])
    assert '"latency_us"' in entities["/" + SAFETY_ENTITY]["TextLog:text"][0][0]


def test_rig_safety_stop_exits_1_with_the_reason(capsys):
    # nobody answers: the handshake fails with a clear message before anything moves
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    code = main(["rig", "--host", "127.0.0.1", "--port", str(port), "--arm", "--connect-timeout", "0.2",
                 "--duration", "1"])
    s.close()
    assert code == 1
    assert "no answer to HELLO" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "field"), [
    (["rig", "--host", "127.0.0.1", "--port", "9", "--duration", "1"], "--arm"),
    (["rig", "--host", "127.0.0.1", "--port", "9", "--arm", "--velocity-limit", "1e300"], "velocity_limit"),
    (["rig", "--host", "127.0.0.1", "--port", "9", "--arm", "--stale-periods", "0"], "--stale-periods"),
    (["rig", "--host", "127.0.0.1", "--port", "9", "--arm", "--velocity-limit", "-1"], "velocity_limit"),
    (["rig", "--host", "127.0.0.1", "--port", "9", "--arm", "--track-half-length", "0.2", "--x-ref", "0.5"],
     "x_ref"),
    (["emulate", "--port", "0", "--acceleration-limit", "nan"], "acceleration_limit"),
    (["rig", "--host", "127.0.0.1", "--port", "9", "--arm", "--encoder-scale", "1e-3"], "--encoder-scale"),
    (["rig", "--host", "127.0.0.1", "--port", "9", "--arm", "--encoder-scale", "0,1e-5"],
     "theta_per_count"),
    (["emulate", "--port", "0", "--rate", "500"], "--rate"),
    (["emulate", "--port", "0", "--realtime", "--rate", "500", "--control-period", "0.001"], "--rate"),
    (["emulate", "--port", "0", "--realtime", "--rate", "300"], "control_period"),
])
def test_bad_input_names_the_field_and_exits_2(argv, field, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("cartpole-mj: error:") and field in err and err.count("\n") == 1


@pytest.mark.parametrize("argv", [["rig", "--host", "h", "--port", "70000", "--arm"],
                                  ["emulate", "--port", "0", "--drop", "1.5"],
                                  ["emulate", "--port", "0", "--lockstep", "--realtime"]])
def test_argparse_errors_exit_2(argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


def test_stale_periods_sets_the_safety_envelope_too(monkeypatch):
    """``--stale-periods`` is one limit: the link's and the safety envelope's stale check alike."""
    import cartpole_mj.blocks.safety as safety

    seen = []

    class StopError(Exception):
        pass

    def envelope(config):
        seen.append(config)
        raise StopError

    monkeypatch.setattr(safety, "SafetyEnvelope", envelope)
    with pytest.raises(StopError):
        main(["rig", "--host", "127.0.0.1", "--port", "9", "--arm", "--stale-periods", "40"])
    assert seen[0].stale_periods == 40
