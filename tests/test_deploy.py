"""Static checks of deploy/: the compose file, the Dockerfile and the entrypoint's tc commands."""

from __future__ import annotations

import os
import re
import subprocess
import sys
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


def test_every_command_is_a_console_script_and_every_profile_exists() -> None:
    scripts = _scripts()
    for name, service in _compose()["services"].items():
        command = [_default(str(part)) for part in service["command"]]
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
