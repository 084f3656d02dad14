"""Python code run by a child interpreter (``sys.executable -c``), for what a test must not do
to the runner's own process: a new session, a scheduling class, threads made real-time."""

from __future__ import annotations

import subprocess
import sys

import pytest


def run_python(code: str, *, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a child interpreter of this Python, from the current directory, its
    output captured as text. A non-zero exit fails the test with the child's stderr (the end
    of it) in the message; more than ``timeout_s`` raises :class:`subprocess.TimeoutExpired`."""
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout_s
    )
    if proc.returncode != 0:
        pytest.fail(f"child interpreter exited {proc.returncode}:\n{proc.stderr[-2000:]}")
    return proc
