"""The browser check: a short recorded session of both domains, served by Rerun's web viewer,
loaded in headless Chromium; the screenshot must show the operator domain (blue) in the left
view and the remote domain (orange) in the right one.

Chromium is driven over ``--remote-debugging-pipe`` (the DevTools protocol as NUL-separated
JSON on fds 3/4, no extra package): ``--screenshot`` alone fires at the page's load event, long
before the viewer's WebAssembly has started, and ``--virtual-time-budget`` does not wait for
it either. WebGL runs on SwiftShader (``--use-angle=swiftshader --enable-unsafe-swiftshader``).

Set ``TELEOP_VIZ_SCREENSHOT=docs/rerun-view.png`` to keep the screenshot.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shared.viz import VizConfig, VizSink

CHROMIUM = Path("/usr/bin/chromium")
RERUN = Path(sys.executable).parent / "rerun"

pytestmark = [
    pytest.mark.integration,
    pytest.mark.slow,
    pytest.mark.skipif(
        not CHROMIUM.exists(),
        reason="/usr/bin/chromium is absent (apt-get install -y chromium to run the browser check)",
    ),
    pytest.mark.skipif(not RERUN.exists(), reason=f"{RERUN} (rerun-sdk's viewer) is absent"),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def record_session(
    directory: Path, session: str = "browser-check", seconds: float = 4.0
) -> list[Path]:
    """Both daemons' view of a short drawing session — the real operator and remote cores in
    simulated time, each logging through its own VizSink exactly as in the daemons — one
    .rrd per daemon, the same recording."""
    from bench.conditions import Condition, link_profile
    from bench.sim import SimSession

    paths = [directory / "operator.rrd", directory / "remote.rrd"]
    op = VizSink(VizConfig(mode="save", rrd_path=paths[0]), session, wall_offset_ns=0)
    # the simulated remote clock runs ahead of the operator's: log both on the operator's
    rem = VizSink(
        VizConfig(mode="save", rrd_path=paths[1]),
        session,
        wall_offset_ns=-SimSession.remote_offset_ns,
    )
    cond = Condition(network_delay_ms=50.0, side_m=0.06, drawing_speed_m_s=0.1)
    with SimSession.for_drawing(cond, link_profile(cond), operator_viz=op, remote_viz=rem) as sim:
        for _ in range(int(seconds * 1000)):
            sim.step()
            if sim.now_ns % 10_000_000 == 0:
                time.sleep(0.002)  # let the sinks' threads run at their decimated rate
    op.close()
    rem.close()
    return paths


class Chromium:
    """Headless Chromium driven over the DevTools pipe."""

    def __init__(self, extra_args: list[str]) -> None:
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()
        self.profile = tempfile.mkdtemp(prefix="chromium-")
        self.log = open(Path(self.profile) / "stderr.log", "wb")  # noqa: SIM115 (closed in close)
        args = [
            str(CHROMIUM),
            "--headless",
            "--no-sandbox",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--remote-debugging-pipe",
            f"--user-data-dir={self.profile}",
            *extra_args,
            "about:blank",
        ]
        # a tiny trampoline puts the pipe ends on fds 3 and 4, where chromium expects them
        trampoline = (
            "import os, sys; "
            f"os.dup2({to_child_r}, 3); os.dup2({from_child_w}, 4); "
            "os.execv(sys.argv[1], sys.argv[1:])"
        )
        self.proc = subprocess.Popen(
            [sys.executable, "-c", trampoline, *args],
            pass_fds=(to_child_r, from_child_w),
            stdout=subprocess.DEVNULL,
            stderr=self.log,
            start_new_session=True,  # chromium's renderer and GPU processes go with it
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self._buffer = b""
        self._next_id = 0

    def call(
        self, method: str, params: dict[str, Any] | None = None, session: str | None = None
    ) -> Any:
        self._next_id += 1
        message: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        os.write(self._to_child, json.dumps(message).encode() + b"\0")
        while True:
            while b"\0" not in self._buffer:
                chunk = os.read(self._from_child, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"chromium closed the pipe (exit {self.proc.poll()})")
                self._buffer += chunk
            raw, self._buffer = self._buffer.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def close(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)
        os.close(self._to_child)
        os.close(self._from_child)
        self.log.close()
        shutil.rmtree(self.profile, ignore_errors=True)


def domain_pixels(png: bytes) -> tuple[int, int, float]:
    """(blue pixels in the left half, orange pixels in the right half, grey-level std)."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    blue = (b > 150) & (b - r > 60)
    orange = (r > 150) & (r - b > 80) & (g > 60)
    half = img.shape[1] // 2
    return int(blue[:, :half].sum()), int(orange[:, half:].sum()), float(img.std())


def _wait_http(url: str, deadline_s: float) -> None:
    end = time.monotonic() + deadline_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=1):
                return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            if time.monotonic() > end:
                raise
            time.sleep(0.1)


def test_web_viewer_shows_both_domains(tmp_path: Path) -> None:
    rrds = record_session(tmp_path)
    web_port, grpc_port = _free_port(), _free_port()
    server = subprocess.Popen(
        [
            str(RERUN),
            "--serve-web",
            "--bind",
            "127.0.0.1",
            "--web-viewer-port",
            str(web_port),
            "--port",
            str(grpc_port),
            *map(str, rrds),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        # the `rerun` script runs the viewer binary as its child: give them a process group
        # of their own so the whole group is stopped (the binary alone kept a core busy)
        start_new_session=True,
    )
    browser: Chromium | None = None
    try:
        _wait_http(f"http://127.0.0.1:{web_port}/", 30)
        proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
        browser = Chromium(["--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
        target = browser.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = browser.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        browser.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": 1600, "height": 900, "deviceScaleFactor": 1, "mobile": False},
            session,
        )
        browser.call("Page.navigate", {"url": f"http://127.0.0.1:{web_port}/?url={proxy}"}, session)
        deadline = time.monotonic() + 120
        blue = orange = 0
        std = 0.0
        png = b""
        while time.monotonic() < deadline:
            time.sleep(2)
            shot = browser.call("Page.captureScreenshot", {"format": "png"}, session)
            png = base64.b64decode(shot["data"])
            blue, orange, std = domain_pixels(png)
            if blue > 2000 and orange > 2000:
                # the viewer plays the recording back: wait until the picture stops changing
                settle = time.monotonic() + 15
                while time.monotonic() < settle:
                    time.sleep(1)
                    shot = browser.call("Page.captureScreenshot", {"format": "png"}, session)
                    again = base64.b64decode(shot["data"])
                    if again == png:
                        break
                    png = again
                blue, orange, std = domain_pixels(png)
                break
        (tmp_path / "rerun-view.png").write_bytes(png)
        keep = os.environ.get("TELEOP_VIZ_SCREENSHOT")
        if keep:
            Path(keep).write_bytes(png)
        assert std > 10, f"screenshot is blank (grey-level std {std:.1f})"
        assert blue > 2000, f"operator domain not visible: {blue} blue pixels in the left view"
        assert orange > 2000, f"remote domain not visible: {orange} orange pixels in the right view"
    finally:
        if browser is not None:
            browser.close()
        with contextlib.suppress(ProcessLookupError):
            os.killpg(server.pid, signal.SIGTERM)
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait(10)
