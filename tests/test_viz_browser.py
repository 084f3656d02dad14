"""The browser check, live: deploy/docker-compose.yml's viewer service run on loopback
(tests/viewer_service.py), both daemons' views of a short drawing session streamed to it as the
compose daemons do (``--viz connect`` at their ``--viz-address``), and headless Chromium opening
the address the viewer prints; the screenshot must show the operator domain (blue) in the left
view, with the device point (green), and the remote domain (orange) with the robot drawn from
its URDF in the right one.

Chromium is driven over ``--remote-debugging-pipe`` (the DevTools protocol as NUL-separated
JSON on fds 3/4, no extra package): ``--screenshot`` alone fires at the page's load event, long
before the viewer's WebAssembly has started, and ``--virtual-time-budget`` does not wait for
it either. WebGL runs on SwiftShader (``--use-angle=swiftshader --enable-unsafe-swiftshader``).

The check passes as soon as both domains, the device point and the robot show. Set
``TELEOP_VIZ_SCREENSHOT=docs/rerun-view.png`` to keep the screenshot: it then also waits until
the page has taken in the whole session (the picture below the top bar, whose latency figure
keeps counting, stops changing), which on a software rasterizer on a busy machine can take
many minutes.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shared.viz import VizConfig, VizSink
from tests.viewer_service import RERUN, Viewer

CHROMIUM = Path("/usr/bin/chromium")
SECONDS = 3.5  # the drawing's last side, pen on the board: the force arrows are drawn

pytestmark = [
    pytest.mark.integration,
    pytest.mark.slow,
    pytest.mark.timeout(1800),  # only with TELEOP_VIZ_SCREENSHOT (module doc); else minutes
    pytest.mark.skipif(
        not CHROMIUM.exists(),
        reason="/usr/bin/chromium is absent (apt-get install -y chromium to run the browser check)",
    ),
    pytest.mark.skipif(not RERUN.exists(), reason=f"{RERUN} (rerun-sdk's viewer) is absent"),
]


def record_session(
    operator: VizConfig,
    remote: VizConfig,
    session: str = "browser-check",
    seconds: float = SECONDS,
) -> None:
    """Both daemons' view of a short drawing session — the real operator and remote cores in
    simulated time, each logging through its own VizSink exactly as in the daemons (to a
    viewer, or to an .rrd each: the same recording either way). Raises what a sink met."""
    from bench.conditions import Condition, link_profile
    from bench.sim import SimSession

    op = VizSink(operator, session, wall_offset_ns=0)
    # the simulated remote clock runs ahead of the operator's: log both on the operator's
    rem = VizSink(remote, session, wall_offset_ns=-SimSession.remote_offset_ns)
    cond = Condition(network_delay_ms=50.0, side_m=0.06, drawing_speed_m_s=0.1)
    try:
        with SimSession.for_drawing(
            cond, link_profile(cond), operator_viz=op, remote_viz=rem
        ) as sim:
            for _ in range(int(seconds * 1000)):
                sim.step()
                if sim.now_ns % 10_000_000 == 0:
                    time.sleep(0.002)  # let the sinks' threads run at their decimated rate
    finally:
        op.close()
        rem.close()
    for sink in (op, rem):
        if sink.error is not None:
            raise sink.error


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


def domain_pixels(png: bytes) -> dict[str, float]:
    """Pixel counts: ``blue`` in the left half (the operator domain's objects), ``green`` there
    (the device point and its label), ``orange`` in the right half (the remote domain's
    objects), ``yellow`` there (the xArm's second link, in its URDF's colour: no other remote
    entity is yellow); ``std`` the grey-level standard deviation (a blank page has none)."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    blue = (b > 150) & (b - r > 60)
    orange = (r > 150) & (r - b > 80) & (g > 60)
    green = (g > 150) & (g - r > 80) & (g - b > 60)
    yellow = (r > 120) & (b < 40) & (g > 0.65 * r) & (g < 0.95 * r)  # shaded (180, 144, 7)
    half = img.shape[1] // 2
    top = int(img.shape[0] * 0.7)  # the 3D views, above the plots
    return {
        "blue": int(blue[:top, :half].sum()),
        "green": int(green[:top, :half].sum()),
        "orange": int(orange[:top, half:].sum()),
        "yellow": int(yellow[:top, half:].sum()),
        "std": float(img.std()),
    }


def _shown(px: dict[str, float]) -> bool:
    return px["blue"] > 2000 and px["green"] > 30 and px["orange"] > 2000 and px["yellow"] > 2000


def _below_top_bar(png: bytes) -> bytes:
    from PIL import Image

    img = Image.open(io.BytesIO(png))
    return img.crop((0, 40, img.width, img.height)).tobytes()


def test_web_viewer_shows_both_domains_live(tmp_path: Path) -> None:
    with Viewer(tmp_path / "viewer.log") as viewer:
        record_session(
            VizConfig(mode="connect", address=viewer.address("operator")),
            VizConfig(mode="connect", address=viewer.address("remote")),
        )
        _check_in_browser(viewer.browser_url(), tmp_path)


def _check_in_browser(url: str, tmp_path: Path) -> None:
    browser: Chromium | None = None
    try:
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
        browser.call("Page.navigate", {"url": url}, session)
        # the page loads, then takes in what the viewer's proxy kept (the URDF's meshes and
        # every frame so far), rendering as it goes on a software rasterizer
        keep = os.environ.get("TELEOP_VIZ_SCREENSHOT")
        deadline = time.monotonic() + (1500 if keep else 240)
        px: dict[str, float] = {}
        png = b""
        while time.monotonic() < deadline:
            time.sleep(2)
            shot = browser.call("Page.captureScreenshot", {"format": "png"}, session)
            png = base64.b64decode(shot["data"])
            px = domain_pixels(png)
            if _shown(px):
                break
        if keep and _shown(px):
            # the whole session: until the picture stops changing
            while time.monotonic() < deadline:
                time.sleep(10)
                shot = browser.call("Page.captureScreenshot", {"format": "png"}, session)
                again = base64.b64decode(shot["data"])
                if _below_top_bar(again) == _below_top_bar(png):
                    break
                png = again
            px = domain_pixels(png)
        (tmp_path / "rerun-view.png").write_bytes(png)
        if keep:
            Path(keep).write_bytes(png)
        assert px["std"] > 10, f"screenshot is blank: {px}"
        assert px["blue"] > 2000, f"operator domain not visible in the left view: {px}"
        assert px["green"] > 30, f"no device point in the operator view: {px}"
        assert px["orange"] > 2000, f"remote domain not visible in the right view: {px}"
        assert px["yellow"] > 2000, f"no URDF robot in the remote view: {px}"
    finally:
        if browser is not None:
            browser.close()
