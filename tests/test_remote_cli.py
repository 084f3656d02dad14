"""teleop-remote's command line: help, scene checking, and the daemon as a real process."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from typer.testing import CliRunner

from remote_daemon.cli import app
from remote_daemon.scene import DEFAULT_SCENE

runner = CliRunner()

RUN_OPTIONS = (
    "--config",
    "--mode",
    "--connect",
    "--listen",
    "--zenoh-config",
    "--session",
    "--duration-s",
    "--scene",
    "--ink-csv",
    "--stats-json",
    "--no-algorithm",
    "--measurement-delay-ms",
    "--controller-hz",
    "--no-monitor",
    "--viz",
    "--viz-address",
    "--viz-rrd",
    "--viz-web-port",
)


def test_help_describes_every_option() -> None:
    top = runner.invoke(app, ["--help"])
    assert top.exit_code == 0 and "run" in top.output and "check-scene" in top.output
    res = runner.invoke(app, ["run", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    for opt in RUN_OPTIONS:
        assert opt in res.output, opt


def test_check_scene_accepts_the_shipped_scene() -> None:
    res = runner.invoke(app, ["check-scene", str(DEFAULT_SCENE)])
    assert res.exit_code == 0, res.output
    names = [o["name"] for o in json.loads(res.output)["objects"]]
    assert names == ["table", "whiteboard"]


def test_bad_scene_fails_naming_the_problem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('[[objects]]\nname = "b"\nshape = "box"\nsize_m = [0.3, -0.2, 0.01]\n')
    res = runner.invoke(app, ["check-scene", str(bad)])
    assert res.exit_code == 1
    assert "SceneError" in res.output and "size_m" in res.output
    motion = tmp_path / "motion.toml"
    motion.write_text(
        '[[objects]]\nname = "b"\nsize_m = [0.3, 0.2, 0.01]\n'
        '[objects.motion]\nlateral = { profile = "square" }\n'
    )
    res = runner.invoke(app, ["check-scene", str(motion)])
    assert res.exit_code == 1 and "profile" in res.output and "square" in res.output
    # run fails at start with one line (before any Zenoh session is opened)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "remote_daemon.cli",
            "run",
            "--scene",
            str(bad),
            "--duration-s",
            "1",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("SceneError")]
    assert len(lines) == 1 and "size_m" in lines[0]


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_remote_process_serves_snapshot_and_publishes_kinematics(tmp_path: Path) -> None:
    """teleop-remote run as a process over real Zenoh on loopback: a snapshot query is
    answered and remote kinematics arrive; the stats file is written at the end."""
    from shared.keys import Keys
    from shared.testing import loopback_pair, spawn_python, wait_until
    from shared.wire.kinematic import decode_remote
    from shared.wire.messages import SceneSnapshot, SnapshotRequest, decode_message, encode_message
    from shared.zenoh_transport import ZenohTransport

    listener, connector = loopback_pair()
    listen = [a for e in listener.listen for a in ("--listen", e)]
    session = "remote-proc"
    stats = tmp_path / "stats.json"
    child = spawn_python(
        module="remote_daemon.cli",
        args=[
            "run",
            *listen,
            "--session",
            session,
            "--duration-s",
            "8",
            "--stats-json",
            str(stats),
        ],
    )
    with child:
        child.wait_for_line(lambda ln: "running session" in ln, timeout_s=60)
        keys = Keys(session)
        kin: list[bytes] = []
        replies: list[list[bytes]] = []
        got = threading.Event()
        with ZenohTransport(connector) as t:
            t.subscribe(keys.remote_kinematics, lambda r: kin.append(r.payload))

            def on_replies(rs: list[bytes]) -> None:
                replies.append(rs)
                got.set()

            def ask() -> bool:
                if not replies:
                    got.clear()
                    t.request(
                        keys.model_snapshot,
                        encode_message(SnapshotRequest(None)),
                        on_replies,
                        timeout_s=2.0,
                    )
                    got.wait(2.5)
                    if replies and not replies[-1]:
                        replies.clear()
                return bool(replies) and len(kin) > 100

            assert wait_until(ask, timeout_s=30)
        snap = decode_message(replies[0][0])
        assert isinstance(snap, SceneSnapshot)
        assert {o.name for o in snap.objects} == {"table", "whiteboard"}
        # every object is in the samples (the static table at least every 100 ms, the
        # moving board whenever the stage's estimate of it moved: shared.deadband)
        samples = [decode_remote(k) for k in kin[-200:]]
        assert {o.object_id for s in samples for o in s.objects} == {1, 2}
        with_board = sum(2 in {o.object_id for o in s.objects} for s in samples)
        assert with_board >= 0.9 * len(samples), (with_board, len(samples))
        assert child.wait(timeout_s=30) == 0
    data = json.loads(stats.read_text())
    assert data["counters"]["published"] > 1000 and data["counters"]["snapshots_served"] >= 1
