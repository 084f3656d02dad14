"""``teleop-bench``: one command, one sub-command per suite.

Each suite lives in its own module under ``bench/`` and exposes a typer ``app`` or a
``register(app)`` function; add its module name to ``SUITES``.
"""

from __future__ import annotations

import importlib

import typer

from shared.errors import TeleopError

SUITES: tuple[str, ...] = (
    "report",
    "transport",
    "netem",
    "monitor",
    "rerun",
    "operator",
    "drawing",
    "loops",
    "demo",
    "profile",
    "ticks",
    "faults",
    "stage",
    "wire",
)

app = typer.Typer(
    name="teleop-bench",
    help="Benchmarks and reproductions of the published experiments. "
    "Every suite prints percentiles and writes spec-08 JSON with --json FILE.",
    no_args_is_help=True,
    add_completion=False,
)

for _name in SUITES:
    importlib.import_module(f"bench.{_name}").register(app)


def main() -> None:
    try:
        app()
    except TeleopError as err:
        typer.echo(f"{type(err).__name__}: {err}", err=True)
        raise SystemExit(1) from None
