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
import math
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
    directory: Path, session: str = "browser-check", seconds: float = 3.0
) -> list[Path]:
    """Both daemons' view of a short drawing session, one .rrd per daemon (same recording)."""
    paths = [directory / "operator.rrd", directory / "remote.rrd"]
    op = VizSink(VizConfig(mode="save", rrd_path=paths[0]), session, wall_offset_ns=0)
    rem = VizSink(VizConfig(mode="save", rrd_path=paths[1]), session, wall_offset_ns=0)
    table = {"half_extents": (0.25, 0.3, 0.02)}
    board = {"half_extents": (0.15, 0.10, 0.005)}
    for sink, domain in ((op, "operator"), (rem, "remote")):
        sink.object_geometry(domain, 1, table, 0)
        sink.object_geometry(domain, 2, board, 0)
        sink.object_pose(domain, 1, "table", (0.35, 0.0, -0.02), (0, 0, 0, 1), 0)
    steps = int(seconds * 1000)
    for k in range(steps):
        now_ns = k * 1_000_000
        t = k / 1000
        slide = 0.05 * math.sin(2 * math.pi * t / 4)
        lag = 0.05 * math.sin(2 * math.pi * (t - 0.1) / 4)
        tilt = math.radians(5) * math.sin(2 * math.pi * t / 10)
        quat = (math.sin(tilt / 2), 0.0, 0.0, math.cos(tilt / 2))
        op.object_pose("operator", 2, "whiteboard (twin)", (0.35, slide, 0.04), quat, now_ns)
        rem.object_pose("remote", 2, "whiteboard", (0.35, lag, 0.04), quat, now_ns)
        angle = 2 * math.pi * t / seconds
        pen = (0.04 * math.cos(angle), 0.04 * math.sin(angle), 0.005)
        op.ink("operator", pen, now_ns, object_id=2)
        rem.ink("remote", (pen[0] + 0.002, pen[1], pen[2]), now_ns, object_id=2)
        device = (0.35 + pen[0], slide + pen[1], 0.043)
        op.point("operator/device", device, now_ns, radius_m=0.008)
        op.point("operator/proxy", (device[0], device[1], 0.047), now_ns, radius_m=0.006)
        op.arrow("operator/force", (device[0], device[1], 0.047), (0.0, 0.0, 0.08), now_ns)
        tool = (0.35 + pen[0], lag + pen[1], 0.047)
        links = [(0.0, 0.0, 0.0), (0.0, 0.0, 0.27), (0.15, 0.0, 0.5), (0.3, 0.0, 0.3), tool]
        rem.robot("remote", links, now_ns)
        rem.arrow("remote/force", tool, (0.0, 0.0, 0.06), now_ns)
        op.scalar("operator/rtt_ms", 20 + 2 * math.sin(t * 5), now_ns)
        op.scalar("operator/jitter_depth_ms", 8 + math.sin(t * 3), now_ns)
        rem.scalar("remote/oneway_delay_ms", 10 + math.sin(t * 5), now_ns)
        rem.scalar("remote/force_n", 2 + 0.3 * math.sin(t * 7), now_ns)
        op.scalar("operator/twin_error_mm", abs(slide - lag) * 1000, now_ns)
        rem.scalar("remote/loop_period_ms", 1.0, now_ns)
        if k % 10 == 0:
            time.sleep(0.01)  # let the sinks' threads run at their decimated rate
    rem.event("remote", "monitor: slow-down near the table", steps * 1_000_000, level="WARN")
    op.close()
    rem.close()
    assert op.error is None and rem.error is None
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
                time.sleep(5)  # the viewer plays the recording back: let it reach the end
                shot = browser.call("Page.captureScreenshot", {"format": "png"}, session)
                png = base64.b64decode(shot["data"])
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
