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
    name="teleop-operator",
    help="Operator daemon: haptic device, PyBullet digital twin with 1 kHz haptic rendering, "
    "model updater, operator kinematics over Zenoh.",
    no_args_is_help=True,
    add_completion=False,
)


def _cpu_list(text: str) -> list[Any]:
    """``"0,1"`` → [0, 1]; a non-integer entry is passed through for the config to reject."""
    out: list[Any] = []
    for part in text.split(","):
        part = part.strip()
        out.append(int(part) if part.isdigit() else part)
    return out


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
    security: SecurityOpt = None,
    insecure: InsecureOpt = False,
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
    prediction: Annotated[
        str | None,
        typer.Option(
            "--prediction",
            help="Model updater forward prediction: none, constant-velocity or motion-law "
            "(the object's declared motion law, else constant velocity).",
        ),
    ] = None,
    mode_control: Annotated[
        str | None,
        typer.Option(
            "--mode-control",
            help="Control mode at start: direct (MMT default), proportional or velocity "
            "(--mode is the Zenoh mode).",
        ),
    ] = None,
    axis_lock: Annotated[
        str | None,
        typer.Option(
            "--axis-lock", help="Axis lock at start: none, translation, rotation or tool_z."
        ),
    ] = None,
    env_force: Annotated[
        bool | None,
        typer.Option(
            "--env-force/--no-env-force",
            help="Environment-induced force near twin obstacles (default on).",
        ),
    ] = None,
    viz: VizOpt = None,
    viz_address: VizAddressOpt = None,
    viz_rrd: VizRrdOpt = None,
    viz_web_port: VizWebPortOpt = None,
    sched_fifo_priority: Annotated[
        int | None,
        typer.Option(
            "--sched-fifo-priority",
            help="SCHED_FIFO priority of the daemon's threads (1-99, default 10 when the OS "
            "permits: root or CAP_SYS_NICE, else a warning); 0: the normal class.",
        ),
    ] = None,
    sched_fifo_scope: Annotated[
        str | None,
        typer.Option(
            "--sched-fifo-scope",
            help="With --sched-fifo-priority: loop (the 1 kHz thread) or process (every "
            "thread, zenoh's too, so no GIL holder is preempted by other load).",
        ),
    ] = None,
    cpu_affinity: Annotated[
        str | None,
        typer.Option(
            "--cpu-affinity", help="Opt-in: pin the 1 kHz thread to these CPUs, e.g. 1 or 0,1."
        ),
    ] = None,
) -> None:
    """Run the operator daemon (a 1 kHz loop) until SIGINT/SIGTERM or --duration-s."""
    overrides: dict[str, Any] = zenoh_overrides(
        mode, connect, listen, zenoh_config, session, security=security, insecure=insecure
    )
    overrides.update(viz_overrides(viz, viz_address, viz_rrd, viz_web_port))
    overrides.update(
        given_overrides(
            (
                ("duration_s", duration_s),
                ("device.kind", device),
                ("device.pattern.name", pattern),
                ("device.csv_path", path_text(csv_path)),
                ("device.replay_path", path_text(replay_path)),
                ("updater.strategy", updater),
                ("updater.prediction", prediction),
                ("modes.mode", mode_control),
                ("modes.lock", axis_lock),
                ("env_force.enabled", env_force),
                ("realtime.sched_fifo_priority", sched_fifo_priority),
                ("realtime.sched_fifo_scope", sched_fifo_scope),
                (
                    "realtime.cpu_affinity",
                    None if cpu_affinity is None else _cpu_list(cpu_affinity),
                ),
                ("outputs.virtual_ink_csv", path_text(virtual_ink_csv)),
                ("outputs.stats_json", path_text(stats_json)),
                ("outputs.device_record_csv", path_text(record_device_csv)),
            )
        )
    )
    with cli_errors():
        cfg = load(OperatorConfig, config, overrides)
        asyncio.run(daemon.run(cfg))


def main() -> None:
    run_cli(app)


if __name__ == "__main__":
    main()
