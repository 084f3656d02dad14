"""shared.cli: the shared Zenoh options, their overrides, and the error printing."""

from __future__ import annotations

from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from shared.cli import (
    ConnectOpt,
    ListenOpt,
    ModeOpt,
    SessionOpt,
    ZenohConfigOpt,
    cli_errors,
    error_line,
    run_cli,
    zenoh_overrides,
)
from shared.config import ZenohConfig, load
from shared.errors import ConfigError, TransportError


def test_overrides_only_for_given_options() -> None:
    assert zenoh_overrides() == {}
    out = zenoh_overrides(
        "client", ["tcp/10.0.0.2:7447"], ["udp/0.0.0.0:9000"], Path("z.json5"), "lab1"
    )
    assert out == {
        "zenoh.mode": "client",
        "zenoh.connect": ["tcp/10.0.0.2:7447"],
        "zenoh.listen": ["udp/0.0.0.0:9000"],
        "zenoh.config_file": "z.json5",
        "session": "lab1",
    }


def test_overrides_load_into_a_zenoh_config() -> None:
    overrides = zenoh_overrides(mode="peer", connect=["tcp/127.0.0.1:9000"], zenoh_prefix="")
    cfg = load(ZenohConfig, None, overrides)
    assert cfg.connect == ("tcp/127.0.0.1:9000",)


def test_bad_override_is_config_error_naming_field() -> None:
    with pytest.raises(ConfigError, match="mode"):
        load(ZenohConfig, None, zenoh_overrides(mode="pear", zenoh_prefix=""))


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.command()
    def run(
        mode: ModeOpt = None,
        connect: ConnectOpt = None,
        listen: ListenOpt = None,
        zenoh_config: ZenohConfigOpt = None,
        session: SessionOpt = None,
    ) -> None:
        with cli_errors():
            cfg = load(
                ZenohConfig,
                None,
                zenoh_overrides(mode, connect, listen, zenoh_config, None, zenoh_prefix=""),
            )
            typer.echo(f"{cfg.mode} {list(cfg.connect)} {list(cfg.listen)} {session}")

    return app


def test_options_parse_and_repeat() -> None:
    result = CliRunner().invoke(
        _app(),
        [
            "--mode",
            "client",
            "--connect",
            "tcp/127.0.0.1:1",
            "--connect",
            "udp/127.0.0.1:2",
            "--session",
            "s1",
        ],
    )
    assert result.exit_code == 0, result.output
    assert result.output.strip() == "client ['tcp/127.0.0.1:1', 'udp/127.0.0.1:2'] [] s1"


def test_teleop_error_prints_type_and_message_and_exits_1() -> None:
    result = CliRunner().invoke(_app(), ["--listen", "nonsense"])
    assert result.exit_code == 1
    assert "ConfigError: listen" in result.output


def test_run_cli_passes_value_and_maps_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli(lambda: 7) == 7

    def fail() -> None:
        raise TransportError("port in use")

    with pytest.raises(SystemExit) as exc:
        run_cli(fail)
    assert exc.value.code == 1
    assert capsys.readouterr().err.strip() == "TransportError: port in use"
    assert error_line(ConfigError("x = 1: bad")) == "ConfigError: x = 1: bad"


def test_viz_overrides_only_carry_given_options() -> None:
    from pathlib import Path

    from shared.cli import viz_overrides

    assert viz_overrides(None, None, None, None) == {}
    assert viz_overrides("save", None, Path("a.rrd"), 9091) == {
        "viz.mode": "save",
        "viz.rrd_path": "a.rrd",
        "viz.web_port": 9091,
    }
