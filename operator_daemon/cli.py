"""``teleop-operator``: the operator daemon's command line (a thin layer over daemon.run)."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Annotated, Any

import typer

from operator_daemon import daemon
from operator_daemon.config import OperatorConfig
from shared.cli import (
    ConfigFileOpt,
    ConnectOpt,
    ListenOpt,
    ModeOpt,
    SessionOpt,
    ZenohConfigOpt,
    cli_errors,
    zenoh_overrides,
)
from shared.config import load

app = typer.Typer(
    name="teleop-operator",
    help="Operator daemon: haptic device, PyBullet digital twin with 1 kHz haptic rendering, "
    "model updater, operator kinematics over Zenoh.",
    no_args_is_help=True,
    add_completion=False,
)


def build_config(
    config: Path | None,
    overrides: dict[str, Any],
) -> OperatorConfig:
    return load(OperatorConfig, config, overrides)


@app.callback()
def _root() -> None:
    """Operator daemon of the model-mediated teleoperation system."""


@app.command()
def run(
    config: ConfigFileOpt = None,
    mode: ModeOpt = None,
    connect: ConnectOpt = None,
    listen: ListenOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    session: SessionOpt = None,
    duration_s: Annotated[
        float | None,
        typer.Option(
            "--duration-s", help="Stop after this many seconds (default: until SIGINT/SIGTERM)."
        ),
    ] = None,
    device: Annotated[
        str | None,
        typer.Option(
            "--device",
            help="Haptic device: scripted (built-in pattern), csv (a path file), replay (a recording) or bridge (external driver over Zenoh).",
        ),
    ] = None,
    pattern: Annotated[
        str | None,
        typer.Option("--pattern", help="Built-in pattern of the scripted device: square-circle."),
    ] = None,
    csv_path: Annotated[
        Path | None,
        typer.Option("--csv-path", help="Path file t_s,x_m,y_m,z_m[,engage] for --device csv."),
    ] = None,
    replay_path: Annotated[
        Path | None,
        typer.Option(
            "--replay-path", help="Recording (from --record-device-csv) for --device replay."
        ),
    ] = None,
    updater: Annotated[
        str | None,
        typer.Option(
            "--updater", help="Model update strategy: immediate, smoothed or defer-while-contact."
        ),
    ] = None,
    virtual_ink_csv: Annotated[
        Path | None,
        typer.Option(
            "--virtual-ink-csv",
            help="Write the virtual ink (t_s,x_m,y_m,force_n, twin board frame) here at exit.",
        ),
    ] = None,
    stats_json: Annotated[
        Path | None,
        typer.Option(
            "--stats-json",
            help="Write stats here at exit: loop period, loop A p50/p99, RTT, clock offset, jitter buffer, alarm and drop counters.",
        ),
    ] = None,
    record_device_csv: Annotated[
        Path | None,
        typer.Option(
            "--record-device-csv", help="Record every device state to this CSV (replayable)."
        ),
    ] = None,
) -> None:
    """Run the operator daemon (a 1 kHz loop) until SIGINT/SIGTERM or --duration-s."""
    overrides: dict[str, Any] = zenoh_overrides(mode, connect, listen, zenoh_config, session)
    for key, value in (
        ("duration_s", duration_s),
        ("device.kind", device),
        ("device.pattern.name", pattern),
        ("device.csv_path", None if csv_path is None else str(csv_path)),
        ("device.replay_path", None if replay_path is None else str(replay_path)),
        ("updater.strategy", updater),
        ("outputs.virtual_ink_csv", None if virtual_ink_csv is None else str(virtual_ink_csv)),
        ("outputs.stats_json", None if stats_json is None else str(stats_json)),
        (
            "outputs.device_record_csv",
            None if record_device_csv is None else str(record_device_csv),
        ),
    ):
        if value is not None:
            overrides[key] = value
    with cli_errors():
        cfg = build_config(config, overrides)
        asyncio.run(daemon.run(cfg))


def main() -> None:
    with cli_errors():
        app()


if __name__ == "__main__":
    main()
