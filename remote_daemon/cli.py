"""``teleop-remote``: the remote daemon's command line (a thin layer over daemon.run)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Annotated, Any

import typer

from remote_daemon import daemon
from remote_daemon.config import RemoteConfig
from remote_daemon.scene import Scene, load_scene
from shared.cli import (
    ConfigFileOpt,
    ConnectOpt,
    InsecureOpt,
    ListenOpt,
    ModeOpt,
    SecurityOpt,
    SessionOpt,
    VizAddressOpt,
    VizOpt,
    VizRrdOpt,
    VizWebPortOpt,
    ZenohConfigOpt,
    cli_errors,
    given_overrides,
    path_text,
    run_cli,
    viz_overrides,
    zenoh_overrides,
)
from shared.config import load

app = typer.Typer(
    name="teleop-remote",
    help="Remote daemon: simulated robot with a compliant marker, moving scene, observer, "
    "imitation controller with the demonstration-mismatch algorithm and the state monitor, "
    "over Zenoh.",
    no_args_is_help=True,
    add_completion=False,
)


@app.callback()
def _root() -> None:
    """Remote daemon of the model-mediated teleoperation system."""


@app.command()
def run(
    config: ConfigFileOpt = None,
    mode: ModeOpt = None,
    connect: ConnectOpt = None,
    listen: ListenOpt = None,
    zenoh_config: ZenohConfigOpt = None,
    security: SecurityOpt = None,
    insecure: InsecureOpt = False,
    session: SessionOpt = None,
    duration_s: Annotated[
        float | None, typer.Option("--duration-s", help="Stop after this many seconds.")
    ] = None,
    scene: Annotated[
        Path | None,
        typer.Option("--scene", help="Scene TOML (default: the shipped whiteboard scene)."),
    ] = None,
    ink_csv: Annotated[
        Path | None,
        typer.Option("--ink-csv", help="Write the real ink (board frame, force) here at the end."),
    ] = None,
    stats_json: Annotated[
        Path | None,
        typer.Option("--stats-json", help="Write counters, jitter, watchdog, monitor stats here."),
    ] = None,
    no_algorithm: Annotated[
        bool,
        typer.Option(
            "--no-algorithm",
            help="Switch the mismatch algorithm off: the robot follows the operator directly.",
        ),
    ] = False,
    measurement_delay_ms: Annotated[
        float | None,
        typer.Option("--measurement-delay-ms", help="Observer latency of the object poses S."),
    ] = None,
    controller_hz: Annotated[
        float | None,
        typer.Option("--controller-hz", help="Robot controller rate (10-1000 Hz, default 250)."),
    ] = None,
    no_monitor: Annotated[
        bool, typer.Option("--no-monitor", help="Switch the state monitor off.")
    ] = False,
    controller: Annotated[
        str | None,
        typer.Option(
            "--controller",
            help="Where the command pipeline and the simulated robot run: process (default: "
            "their own process beside the daemon) or inline (in the daemon's 1 kHz tick).",
        ),
    ] = None,
    stage_sched_fifo: Annotated[
        int | None,
        typer.Option(
            "--stage-sched-fifo",
            help="SCHED_FIFO priority of the controller process (1-99; default 0: the normal "
            "class at stage_nice). See docs/e2e.md before raising it: on 2 cores the real-time "
            "processes then near the kernel's real-time limit.",
        ),
    ] = None,
    viz: VizOpt = None,
    viz_address: VizAddressOpt = None,
    viz_rrd: VizRrdOpt = None,
    viz_web_port: VizWebPortOpt = None,
) -> None:
    """Run the remote daemon (a 1 kHz loop) until SIGINT/SIGTERM or --duration-s."""
    overrides: dict[str, Any] = zenoh_overrides(
        mode, connect, listen, zenoh_config, session, security=security, insecure=insecure
    )
    overrides.update(viz_overrides(viz, viz_address, viz_rrd, viz_web_port))
    overrides.update(
        given_overrides(
            (
                ("duration_s", duration_s),
                ("scene_file", path_text(scene)),
                ("outputs.ink_csv", path_text(ink_csv)),
                ("outputs.stats_json", path_text(stats_json)),
                ("mismatch.enabled", False if no_algorithm else None),
                ("monitor.enabled", False if no_monitor else None),
                ("observer.measurement_delay_ms", measurement_delay_ms),
                ("robot.controller_hz", controller_hz),
                ("controller", controller),
                ("stage_sched_fifo_priority", stage_sched_fifo),
            )
        )
    )
    with cli_errors():
        cfg = load(RemoteConfig, config, overrides)
        asyncio.run(daemon.run(cfg))


@app.command("check-scene")
def check_scene(
    path: Annotated[Path, typer.Argument(help="Scene TOML to validate.")],
) -> None:
    """Validate a scene file and print its objects; a bad file prints one line, exit 1."""
    with cli_errors():
        scene = Scene(load_scene(path))
        typer.echo(json.dumps(scene.describe(), indent=2))


def main() -> None:
    run_cli(app)


if __name__ == "__main__":
    main()
