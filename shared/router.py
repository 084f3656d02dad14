"""``teleop-router``: a Zenoh router for multi-host and multi-session deployments.

No ``zenohd`` package is installable from PyPI or Debian, and zenoh-python opens a session in
router mode just as well: this is that session, listening on the given endpoints, and nothing
else. Daemons then run in client (or peer) mode with ``--connect tcp/<router>:<port>``. Several
sessions share one router without crosstalk because every key lives under
``teleop/<session>/`` (:mod:`shared.keys`).

    teleop-router --listen tls/0.0.0.0:7447 --security certs/router.toml

A non-loopback ``--listen`` needs ``--security`` (TLS with mTLS, and the role access control
enforced here on every client: docs/security.md) or an explicit ``--insecure``.

It runs until SIGINT/SIGTERM (or ``--duration-s``), then closes the session. ``--ready-file``
is written once listening (for scripts and tests); ``--links-json`` is rewritten whenever the
router's links change (``current`` and every link ``seen`` since the start, each ``src``,
``dst``, ``reliable``: which protocol the clients used) and each change is printed as a ``teleop-router: links …`` line.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
from pathlib import Path
from typing import Annotated, Any

import typer

from shared.cli import (
    InsecureOpt,
    ListenOpt,
    SecurityOpt,
    ZenohConfigOpt,
    check_hosts_resolve,
    run_cli,
)
from shared.config import ZenohConfig, validate
from shared.errors import ConfigError
from shared.zenoh_transport import LinkInfo, ZenohTransport


def router_config(
    listen: list[str] | tuple[str, ...],
    connect: list[str] | tuple[str, ...] = (),
    config_file: Path | None = None,
    security: Path | None = None,
    insecure: bool = False,
) -> ZenohConfig:
    """The router's Zenoh settings (router mode, scouting off); every ``connect`` host must
    resolve. ``security`` is a security TOML's path."""
    if not listen:
        raise ConfigError("listen = []: a router needs at least one --listen endpoint")
    check_hosts_resolve(connect, "--connect")
    return validate(
        ZenohConfig,
        {
            "mode": "router",
            "listen": tuple(listen),
            "connect": tuple(connect),
            "config_file": config_file,
            "security": None if security is None else str(security),
            "insecure": insecure,
        },
    )


#: how often the router looks at its links for ``--links-json``
LINKS_POLL_S = 0.25


def links_record(links: list[LinkInfo]) -> list[dict[str, Any]]:
    """The router's links as JSON rows, sorted (so a change is a difference)."""
    rows = [{"src": li.src, "dst": li.dst, "reliable": li.reliable} for li in links]
    return sorted(rows, key=lambda r: (str(r["src"]), str(r["dst"])))


async def run(
    cfg: ZenohConfig,
    duration_s: float | None = None,
    ready_file: Path | None = None,
    links_json: Path | None = None,
) -> None:
    """Open the router session and keep it until a signal or ``duration_s``."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    end = None if duration_s is None else loop.time() + duration_s
    try:
        with ZenohTransport(cfg) as zt:
            if ready_file is not None:
                ready_file.write_text(json.dumps({"listen": list(cfg.listen)}) + "\n")
            if links_json is None:
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), timeout=duration_s)
                return
            current: list[dict[str, Any]] | None = None
            seen: list[dict[str, Any]] = []
            while not stop.is_set() and (end is None or loop.time() < end):
                rows = links_record(zt.links())
                if rows != current:
                    current = rows
                    seen += [r for r in rows if r not in seen]
                    record = {"current": rows, "seen": seen}
                    links_json.write_text(json.dumps(record) + "\n")
                    shown = ", ".join(f"{r['dst']} -> {r['src']}" for r in rows) or "none"
                    print(f"teleop-router: links {shown}", flush=True)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), timeout=LINKS_POLL_S)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)


app = typer.Typer(name="teleop-router", add_completion=False, help=__doc__.split("\n\n")[0])


@app.command()
def serve(
    listen: ListenOpt = None,
    connect: Annotated[
        list[str] | None, typer.Option("--connect", help="another router to join (repeatable)")
    ] = None,
    zenoh_config: ZenohConfigOpt = None,
    security: SecurityOpt = None,
    insecure: InsecureOpt = False,
    duration_s: Annotated[float | None, typer.Option(help="stop after this long")] = None,
    ready_file: Annotated[Path | None, typer.Option(help="written once listening")] = None,
    links_json: Annotated[
        Path | None, typer.Option(help="rewritten with the router's links when they change")
    ] = None,
) -> None:
    """Run a Zenoh router on the --listen endpoints until Ctrl-C / SIGTERM."""
    cfg = router_config(listen or (), connect or (), zenoh_config, security, insecure)
    asyncio.run(run(cfg, duration_s, ready_file, links_json))


def main() -> None:
    run_cli(app)
