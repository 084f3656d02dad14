"""``teleop-netem``: the userspace link emulator (``proxy``), kernel netem commands (``tc``)
and the profile registry (``profiles list`` / ``profiles show``)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Annotated

import typer

from netem import profiles
from netem.cut import parse_cut
from netem.proxy import ProxyConfig, parse_forward, run
from netem.tc import commands
from shared.cli import run_cli
from shared.errors import ConfigError

app = typer.Typer(
    name="teleop-netem",
    help="Userspace 5G link emulator between the teleoperation daemons, and tc netem commands.",
    no_args_is_help=True,
    add_completion=False,
)
profiles_app = typer.Typer(help="List and show link profiles.", no_args_is_help=True)
app.add_typer(profiles_app, name="profiles")

ProfileOpt = Annotated[
    str, typer.Option("--profile", "-p", help="a built-in profile name or a .toml profile file")
]


@app.command()
def proxy(
    profile: ProfileOpt = "ideal",
    udp: Annotated[
        list[str] | None,
        typer.Option(help="LISTEN=TARGET, e.g. 127.0.0.1:7448=127.0.0.1:7558 (repeatable)"),
    ] = None,
    tcp: Annotated[
        list[str] | None, typer.Option(help="LISTEN=TARGET for a TCP link (repeatable)")
    ] = None,
    seed: Annotated[int, typer.Option(help="seed of every random stream")] = 0,
    stats_json: Annotated[
        Path | None, typer.Option(help="write JSON stats here every interval and at exit")
    ] = None,
    stats_interval_s: Annotated[float, typer.Option(help="stats refresh period")] = 1.0,
    ready_file: Annotated[
        Path | None, typer.Option(help="write the bound addresses as JSON once listening")
    ] = None,
    quiet: Annotated[bool, typer.Option(help="no live table on the terminal")] = False,
    warmup_s: Annotated[
        float,
        typer.Option(
            help="seconds after the first packet with the profile's delay but no loss, "
            "duplication or reordering (so zenoh's UDP link handshake completes)"
        ),
    ] = 0.0,
    tap_json: Annotated[
        Path | None,
        typer.Option(
            help="at exit, JSON of when each UDP datagram carrying a teleop kinematic sample "
            "was handed to the socket (for the receive-latency measurement)"
        ),
    ] = None,
    cut: Annotated[
        list[str] | None,
        typer.Option(
            help="AT_S:DURATION_S: black out both directions from AT_S to AT_S+DURATION_S "
            "after the first packet (repeatable); SIGUSR1 toggles a cut on demand"
        ),
    ] = None,
    cut_file: Annotated[
        Path | None,
        typer.Option(help="the link is cut while this file exists (an on-demand cut)"),
    ] = None,
    tcp_loss: Annotated[
        str | None,
        typer.Option(
            help="override both directions' tcp_loss: 'retransmit' (a lost chunk arrives "
            "one RTO later) or 'none' (TCP is exempt from loss)"
        ),
    ] = None,
) -> None:
    """Forward UDP/TCP links through the emulated link until Ctrl-C / SIGTERM."""
    prof = profiles.get(profile)
    if tcp_loss is not None:
        if tcp_loss not in ("retransmit", "none"):
            raise ConfigError(f"--tcp-loss must be 'retransmit' or 'none', got {tcp_loss!r}")
        prof = profiles.profile_with(prof, tcp_loss=tcp_loss, name=prof.name)  # type: ignore[arg-type]
    if warmup_s < 0:
        raise ConfigError(f"--warmup-s must be ≥ 0, got {warmup_s}")
    udp_specs = tuple(udp or ())
    tcp_specs = tuple(tcp or ())
    for spec in (*udp_specs, *tcp_specs):
        parse_forward(spec)
    if not udp_specs and not tcp_specs:
        raise ConfigError("give at least one --udp LISTEN=TARGET or --tcp LISTEN=TARGET")
    cfg = ProxyConfig(
        profile=prof,
        udp=udp_specs,
        tcp=tcp_specs,
        seed=seed,
        stats_json=stats_json,
        stats_interval_s=stats_interval_s,
        ready_file=ready_file,
        live=not quiet,
        warmup_s=warmup_s,
        tap_json=tap_json,
        cuts=tuple(parse_cut(c) for c in cut or ()),
        cut_file=cut_file,
    )
    asyncio.run(run(cfg))


@app.command()
def tc(
    profile: ProfileOpt,
    dev: Annotated[str, typer.Option(help="network interface, e.g. eth0")],
    side: Annotated[
        str, typer.Option(help="a: this interface is the operator (A) end; b: the remote end")
    ] = "a",
    direction: Annotated[
        str, typer.Option(help="both, egress or ingress (ingress goes through an ifb device)")
    ] = "both",
    ifb: Annotated[str, typer.Option(help="ifb device for ingress shaping")] = "ifb0",
    size_bytes: Annotated[
        int, typer.Option(help="packet size used for the size-dependent delay")
    ] = 64,
    seed: Annotated[int | None, typer.Option(help="netem seed (kernel ≥ 5.19)")] = None,
) -> None:
    """Print the tc/netem commands equivalent to a profile (run them as root)."""
    if side not in ("a", "b"):
        raise ConfigError(f"--side must be 'a' or 'b', got {side!r}")
    if direction not in ("both", "egress", "ingress"):
        raise ConfigError(f"--direction must be both, egress or ingress, got {direction!r}")
    prof = profiles.get(profile)
    for line in commands(
        prof,
        dev,
        side=side,  # type: ignore[arg-type]
        which=direction,  # type: ignore[arg-type]
        ifb=ifb,
        size_bytes=size_bytes,
        seed=seed,
    ):
        typer.echo(line)


@profiles_app.command("list")
def profiles_list() -> None:
    """One line per registered profile."""
    for p in profiles.all_profiles():
        typer.echo(f"{p.name:<18} v{p.version}  {p.description}")


@profiles_app.command("show")
def profiles_show(
    name: Annotated[str, typer.Argument(help="profile name or .toml file")],
) -> None:
    """The full validated parameters of a profile, as JSON."""
    p = profiles.get(name)
    typer.echo(json.dumps(p.model_dump(mode="json"), indent=2))


def main() -> None:
    run_cli(app)


if __name__ == "__main__":
    main()
