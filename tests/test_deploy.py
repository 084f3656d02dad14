"""Static checks of deploy/: the compose file, the Dockerfile and the entrypoint's tc commands;
and the compose file's Rerun viewer service run outside Docker, on loopback, with two real
sinks streaming to it as the daemons do."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml

from netem import profiles
from netem.tc import commands

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"


def _compose() -> dict[str, Any]:
    data = yaml.safe_load((DEPLOY / "docker-compose.yml").read_text())
    assert isinstance(data, dict)
    return data


def _scripts() -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return set(project["scripts"])


def _default(value: str) -> str:
    """``${VAR:-default}`` -> ``default`` (what compose substitutes when VAR is unset)."""
    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", value)


def test_compose_has_remote_operator_and_optional_services() -> None:
    services = _compose()["services"]
    assert {"remote", "operator"} <= set(services)
    assert services["netem"]["profiles"] == ["userspace"]
    assert services["router"]["profiles"] == ["router"]
    assert "profiles" not in services["remote"] and "profiles" not in services["operator"]


def test_shaped_services_have_net_admin_and_a_profile_variable() -> None:
    services = _compose()["services"]
    for name in ("remote", "operator"):
        assert "NET_ADMIN" in services[name]["cap_add"], name
        assert "TELEOP_PROFILE" in services[name]["environment"], name
    assert "${TELEOP_PROFILE" in services["remote"]["environment"]["TELEOP_PROFILE"]
    profile = _default(services["remote"]["environment"]["TELEOP_PROFILE"])
    assert profile in profiles.names()


def _dependencies() -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return {re.split(r"[<>=!~\[; ]", dep, maxsplit=1)[0] for dep in project["dependencies"]}


# commands the image has from a dependency rather than from [project.scripts]
_DEPENDENCY_COMMANDS = {"rerun": "rerun-sdk"}


def test_every_command_is_a_console_script_and_every_profile_exists() -> None:
    scripts = _scripts()
    for name, service in _compose()["services"].items():
        command = [_default(str(part)) for part in service["command"]]
        if command[0] in _DEPENDENCY_COMMANDS:
            assert _DEPENDENCY_COMMANDS[command[0]] in _dependencies(), name
            continue
        assert command[0] in scripts, f"{name}: {command[0]} is not in [project.scripts]"
        if "--profile" in command:
            assert command[command.index("--profile") + 1] in profiles.names(), name
    assert "teleop-router" in scripts


def test_operator_reaches_the_remote_or_the_proxy() -> None:
    services = _compose()["services"]
    assert "tcp/remote:7447" in services["operator"]["command"]
    assert "tcp/netem:7447" in services["operator-userspace"]["command"]
    assert "0.0.0.0:7447=remote:7447" in services["netem"]["command"]


def test_dockerfile_is_slim_non_root_and_installs_the_project() -> None:
    text = (DEPLOY / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim", text, re.M)
    users = re.findall(r"^USER\s+(\S+)", text, re.M)
    assert users and users[-1] not in ("root", "0"), users
    assert re.search(r"pip install[^\n]* \.", text)
    for part in ("shared", "operator_daemon", "remote_daemon", "netem"):
        assert f"COPY {part} " in text, part
    assert "ENTRYPOINT" in text and "entrypoint.sh" in text


@pytest.mark.parametrize(
    ("name", "side"), [*((n, "b") for n in profiles.names()), ("5g-single", "a")]
)
def test_entrypoint_runs_exactly_what_teleop_netem_tc_generates(
    name: str, side: str, tmp_path: Path
) -> None:
    """Run entrypoint.sh with a fake ``sh`` that records what it would execute."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    record = tmp_path / "ran.txt"
    (bin_dir / "teleop-netem").write_text(
        f"#!/bin/sh\nexec {sys.executable} -c 'from netem.cli import main; main()' \"$@\"\n"
    )
    (bin_dir / "teleop-netem").chmod(0o755)
    env = {
        **os.environ,
        "PATH": f"{bin_dir}:{os.environ['PATH']}",
        "TELEOP_PROFILE": name,
        "TELEOP_SIDE": side,
        "RECORD": str(record),
    }
    # the entrypoint pipes into `sh`: replace that sh by `cat > RECORD` via a wrapper script
    script = (DEPLOY / "entrypoint.sh").read_text().replace("| sh", '> "$RECORD"')
    script = script.replace('if [ "$(id -u)" = "0" ]; then', "if false; then")
    wrapper = tmp_path / "entrypoint.sh"
    wrapper.write_text(script)
    done = subprocess.run(
        ["sh", str(wrapper), "true"], env=env, cwd=ROOT, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    expected = commands(profiles.get(name), "eth0", side=side)  # type: ignore[arg-type]
    assert record.read_text().splitlines() == expected


def test_entrypoint_without_profile_only_runs_the_command(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "TELEOP_PROFILE"}
    script = (DEPLOY / "entrypoint.sh").read_text().replace('"$(id -u)" = "0"', "1 = 0")
    wrapper = tmp_path / "entrypoint.sh"
    wrapper.write_text(script)
    done = subprocess.run(
        ["sh", str(wrapper), "echo", "started"], env=env, capture_output=True, text=True
    )
    assert done.returncode == 0 and done.stdout == "started\n", done


def test_every_compose_command_parses_with_the_real_cli() -> None:
    # click parses every argument before it acts on --help, so an unknown option or a
    # missing value fails here as it would in the container
    from typer.main import get_command

    from netem.cli import app as netem_app
    from operator_daemon.cli import app as operator_app
    from remote_daemon.cli import app as remote_app

    apps = {"teleop-remote": remote_app, "teleop-operator": operator_app, "teleop-netem": netem_app}
    for name, service in _compose()["services"].items():
        command = [_default(str(part)) for part in service["command"]]
        if command[0] not in apps:
            continue
        cli = get_command(apps[command[0]])
        with pytest.raises(SystemExit) as exit_info:
            cli.main(args=[*command[1:], "--help"], prog_name=command[0], standalone_mode=True)
        assert exit_info.value.code == 0, f"{name}: {' '.join(command)} does not parse"


def _networks(service: dict[str, Any]) -> dict[str, int]:
    """A service's networks and their priorities (a list means priority 0 each)."""
    networks = service.get("networks", [])
    if isinstance(networks, list):
        return dict.fromkeys(networks, 0)
    return {name: int((opts or {}).get("priority", 0)) for name, opts in networks.items()}


def test_the_viewer_starts_with_compose_up_and_both_daemons_stream_to_it() -> None:
    services = _compose()["services"]
    viewer = services["viewer"]
    assert "profiles" not in viewer  # `docker compose up` starts it
    command = [_default(str(part)) for part in viewer["command"]]
    assert command[:2] == ["rerun", "--serve-web"]
    assert command[command.index("--bind") + 1] == "0.0.0.0"  # reachable from the daemons
    grpc = command[command.index("--port") + 1]
    web = command[command.index("--web-viewer-port") + 1]
    published = {_default(str(p)).split(":")[-1] for p in viewer["ports"]}
    assert {grpc, web} <= published, "the browser needs the page and the gRPC proxy"
    for name in ("remote", "operator", "operator-userspace"):
        daemon = [_default(str(part)) for part in services[name]["command"]]
        assert daemon[daemon.index("--viz") + 1] == "connect", name
        assert daemon[daemon.index("--viz-address") + 1] == f"rerun+http://viewer:{grpc}/proxy"
        assert "viewer" in services[name]["depends_on"], name
        # one recording: both use the same session (the recording id is derived from it)
        assert _default(daemon[daemon.index("--session") + 1]) == "demo", name


def test_view_traffic_stays_off_the_shaped_link() -> None:
    """eth0 (the network connected first) is the shaped teleop link; the view goes over a
    network per daemon, so the daemons still share only `teleop` and resolve each other there."""
    services = _compose()["services"]
    viewer = _networks(services["viewer"])
    assert "teleop" not in viewer
    own: dict[str, set[str]] = {}
    for name in ("remote", "operator", "operator-userspace"):
        networks = _networks(services[name])
        first = max(networks, key=lambda n: networks[n])
        assert first == "teleop", f"{name}: eth0 would be {first}"
        assert len(set(networks.values())) == len(networks), f"{name}: ties leave eth0 open"
        own[name] = set(networks) - {"teleop"}
        assert own[name] and own[name] <= set(viewer), name
    assert not own["remote"] & own["operator"], "the daemons would share a view network"
    assert set(viewer) <= set(_compose()["networks"])


@pytest.mark.integration
@pytest.mark.slow
def test_the_viewer_service_outside_docker_gets_both_domains_in_one_recording(
    tmp_path: Path,
) -> None:
    """The compose viewer command on loopback, a real operator and a real remote VizSink
    streaming to it at the compose daemons' --viz-address, and a recorder the viewer's proxy
    replays everything to (as to a browser that connects late): one recording, the session's
    id, both domains, the robot from its URDF, the session timeline on every entity."""
    import warnings

    from rerun.chunk import RrdReader
    from rerun.error_utils import RerunWarning

    from shared.viz import VizConfig, VizSink, recording_id
    from tests.viewer_service import RERUN, Viewer, free_port, stop_group

    session = "compose-view"
    out = tmp_path / "received.rrd"
    with Viewer(tmp_path / "viewer.log") as viewer:
        op = VizSink(VizConfig(mode="connect", address=viewer.address("operator")), session)
        rem = VizSink(VizConfig(mode="connect", address=viewer.address("remote")), session)
        try:
            rem.robot_model("remote", "xarm/xarm6_robot.urdf")
            for k in range(40):
                now_ns = time.monotonic_ns()
                op.point("operator/device", (0.4, 0.0, 0.15 + 0.001 * k), now_ns)
                op.point("operator/proxy", (0.4, 0.0, 0.155), now_ns, radius_m=0.004)
                op.arrow("operator/force", (0.4, 0.0, 0.155), (0.0, 0.0, 0.04), now_ns)
                rem.robot("remote", [0.01 * k, 0.2, -0.8, 0.0, 0.6, 0.0], now_ns)
                rem.point("remote/tool", (0.4, 0.0, 0.155), now_ns)
                time.sleep(0.02)
        finally:
            op.close()
            rem.close()
        assert op.error is None and rem.error is None, (op.error, rem.error)
        assert op.dropped == 0 and rem.dropped == 0
        proxy = f"rerun+http://127.0.0.1:{viewer.grpc_port}/proxy"
        own = ["--bind", "127.0.0.1", "--port", str(free_port())]  # its own server: loopback
        recorder = subprocess.Popen(
            [str(RERUN), "--connect", proxy, "--save", str(out), *own],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        want = ("/operator/device", "/operator/force", "/remote/robot/joint_transforms")
        try:
            deadline = time.monotonic() + 60
            printed = ""
            while not all(entity in printed for entity in want):
                assert time.monotonic() < deadline, f"not received: {want}\n{printed[-2000:]}"
                time.sleep(0.5)
                if out.exists():
                    printed = subprocess.run(
                        [str(RERUN), "rrd", "print", str(out)], capture_output=True, text=True
                    ).stdout
        finally:
            stop_group(recorder)
    with warnings.catch_warnings():  # the stopped recorder wrote no footer: that is all
        warnings.simplefilter("ignore", RerunWarning)
        reader = RrdReader(out)
    recordings = {(r.application_id, r.recording_id) for r in reader.recordings()}
    assert recordings == {("teleop", recording_id(session))}
    entities: set[str] = set()
    for chunk in reader.stream():
        path = str(chunk.entity_path)
        entities.add(path)
        if not chunk.is_static and not path.startswith("/__"):
            # live sinks: seconds since the session started, and the wall clock
            assert {"session", "wall_time"} <= set(chunk.timeline_names), path
    assert any("/remote/robot/" in e and "visual_geometries" in e for e in entities), entities
    assert not any("collision_geometries" in e for e in entities)
    assert {"/operator/proxy", "/remote/tool"} <= entities
