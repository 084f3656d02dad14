"""Live end-to-end sessions: ``teleop-remote``, the ``teleop-netem`` proxy and
``teleop-operator`` as three processes on loopback, the operator reaching the remote *only*
through the proxy.

Topology (every port free, picked at start; scouting off in both daemons because they are
given explicit endpoints, so the emulator cannot be bypassed)::

    teleop-operator --connect tcp/127.0.0.1:PT --connect udp/127.0.0.1:PU
         │  (a_to_b: operator → remote)
    teleop-netem proxy --tcp 127.0.0.1:PT=127.0.0.1:RT --udp 127.0.0.1:PU=127.0.0.1:RU
         │  (b_to_a: remote → operator)
    teleop-remote --listen tcp/127.0.0.1:RT --listen udp/127.0.0.1:RU

Reliable model/control traffic rides the TCP link, best-effort kinematics the UDP link.

With ``LiveOptions.tls`` the session runs through ``teleop-router`` with TLS, mutual
authentication and the default-deny access control (docs/security.md): a CA and one
certificate per role are made in ``<out>/certs`` (:func:`shared.certs.make_deployment`), and
both daemons are clients with their role's security file::

    teleop-operator --mode client --connect tls/127.0.0.1:PT --security certs/operator.toml
         │
    teleop-netem proxy --tcp 127.0.0.1:PT=127.0.0.1:RR   (forwards the TLS byte stream)
         │
    teleop-router --listen tls/127.0.0.1:RR --security certs/router.toml
         │
    teleop-remote --mode client --connect tls/127.0.0.1:RR --security certs/remote.toml

TLS runs over TCP only, so the kinematics ride the one TLS link with the reliable traffic
(no UDP link); the emulator sees ciphertext, so its kinematic tap stays empty.
The proxy runs with ``--warmup-s`` (``LiveOptions.warmup_s``, 2 s, whatever the profile):
delay only for that long after the first packet, because zenoh's UDP link handshake lost to
the emulated loss is retried only every 11-14 s, and meanwhile the kinematics ride TCP
(docs/netem.md). ``LiveOptions.tcp_loss`` ("none") can exempt the TCP link from the loss.

:class:`LiveSession` is a context manager: ``start()`` brings the three up in order (remote,
proxy, operator) and waits for each to say it is ready (the daemons' ``running session``
line, the proxy's ``--ready-file``); ``wait_operator()`` waits for the operator to end its
``--duration-s``; ``stop()`` stops every child still running (SIGINT, wait, SIGTERM, SIGKILL)
and :meth:`LiveSession.result` reads the files they wrote. :func:`run_live_drawing` is the
``teleop-bench drawing --live`` row of one condition.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from shared.errors import TeleopError
from shared.realtime import DEFAULT_FIFO_PRIORITY
from shared.testing import LOOPBACK, ChildProcess, free_tcp_port, free_udp_port

READY_TIMEOUT_S = 60.0  # start-up of a daemon (PyBullet, URDF, Zenoh) on a loaded 2-core box


class LiveError(TeleopError):
    """A live session's process did not start, failed, or wrote no output."""


# ---------------------------------------------------------------------------- TOML writer


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if isinstance(value, float) and not math.isfinite(value):
            raise LiveError(f"cannot write {value!r} to TOML")
        return repr(value)
    if isinstance(value, str | Path):
        return json.dumps(str(value))  # a JSON string is a valid TOML basic string
    if isinstance(value, Mapping):
        items = [f"{k} = {_toml_value(v)}" for k, v in value.items() if v is not None]
        return "{ " + ", ".join(items) + " }"
    if isinstance(value, Sequence):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise LiveError(f"cannot write {type(value).__name__} {value!r} to TOML")


def to_toml(data: Mapping[str, Any]) -> str:
    """A small TOML writer: top-level scalars and inline tables, ``[[name]]`` for top-level
    lists of tables; ``None`` values are left out (every field here has a default)."""
    lines: list[str] = []
    tables: list[tuple[str, Mapping[str, Any]]] = []
    for key, value in data.items():
        if value is None:
            continue
        if isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
            tables.extend((key, v) for v in value)
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    for key, table in tables:
        lines.append(f"\n[[{key}]]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items() if v is not None)
    return "\n".join(lines) + "\n"


def write_profile_toml(profile: Any, path: Path) -> Path:
    """Write a :class:`netem.config.Profile` as a user-profile TOML ``teleop-netem`` loads."""
    path.write_text(to_toml(profile.model_dump(mode="json")))
    return path


def write_scene_toml(board: Any, path: Path, base: Path | None = None) -> Path:
    """The default scene (or ``base``) with the board's motion replaced by ``board`` (a
    :class:`bench.drawing.BoardMotion`)."""
    from remote_daemon.scene import DEFAULT_SCENE

    src = base or DEFAULT_SCENE
    data = tomllib.loads(src.read_text())
    for obj in data.get("objects", []):
        for k in ("mesh_file",):
            if k in obj and not Path(obj[k]).is_absolute():
                obj[k] = str((src.parent / obj[k]).resolve())
        if not obj.get("board"):
            continue
        if board.motion_file:
            obj["motion"] = {"file": str(Path(board.motion_file).resolve())}
            continue
        motion: dict[str, Any] = {}
        if board.amplitude_m and board.speed_m_s:
            motion["lateral"] = {
                "axis": [0.0, 1.0, 0.0],
                "amplitude_m": board.amplitude_m,
                "speed_m_s": board.speed_m_s,
                "profile": board.profile,
            }
        if board.tilt_deg:
            motion["tilt"] = {
                "axis": [1.0, 0.0, 0.0],
                "amplitude_deg": board.tilt_deg,
                "period_s": board.tilt_period_s,
                "profile": "sine",
            }
        if motion:
            obj["motion"] = motion
        else:
            obj.pop("motion", None)
            obj["static"] = True
    path.write_text(to_toml(data))
    return path


# ---------------------------------------------------------------------------- the session


@dataclass(frozen=True, slots=True)
class LiveOptions:
    """What a live session runs (units in the names)."""

    profile: str = "ideal"  # a built-in emulator profile name or a .toml profile file
    delay_ms: float = 0.0  # added one-way delay (each direction unless both_directions=False)
    loss_pct: float | None = None  # replaces the profile's loss (None: keep it)
    loss_model: str = "bernoulli"
    both_directions: bool = True
    seed: int = 1
    algorithm: bool = True
    measurement_delay_ms: float = 0.0
    duration_s: float = 20.0  # the session's length, from the operator's readiness
    board: Any = None  # bench.drawing.BoardMotion (None: the shipped scene)
    side_m: float = 0.10
    drawing_speed_m_s: float = 0.05
    session: str = "live"
    viz_rrd: bool = False  # both daemons --viz save into the output directory
    direct: bool = False  # no proxy: the operator connects to the remote (loops baseline)
    # the proxy's --warmup-s (any profile): delay only for this long after the first packet,
    # so zenoh's UDP link handshake completes before loss starts (see netem.proxy)
    warmup_s: float = 2.0
    # what the loss does to the TCP link: None keeps the profile's tcp_loss ("retransmit"
    # unless the profile says otherwise); "none" limits the loss to the UDP link
    tcp_loss: str | None = None
    jitter_mode: str | None = None  # both daemons' jitter.mode ("passthrough": no buffer)
    # both daemons' realtime.sched_fifo_priority (every thread of the process SCHED_FIFO:
    # a thread holding the GIL is then never preempted by ordinary load), the emulator one
    # above; 0 or None: the normal class for all three
    sched_fifo_priority: int | None = DEFAULT_FIFO_PRIORITY
    # a reference path t_s,x_m,y_m,z_m[,engage] the operator draws instead of the pattern,
    # in the twin board's frame (device.kind = "csv", csv_frame = "board", as bench.sim does)
    csv_path: str | None = None
    operator_args: tuple[str, ...] = ()
    remote_args: tuple[str, ...] = ()
    # through teleop-router with TLS + mTLS + access control (the module docstring)
    tls: bool = False


@dataclass
class LiveResult:
    """What a finished session wrote (the ink as (n, 2) arrays in their board frames)."""

    out_dir: Path
    real_xy: np.ndarray
    real_force_n: np.ndarray
    virtual_xy: np.ndarray
    virtual_force_n: np.ndarray
    operator_stats: dict[str, Any]
    remote_stats: dict[str, Any]
    proxy_stats: dict[str, Any] | None
    recordings: list[Path] = field(default_factory=list)
    operator_log: list[str] = field(default_factory=list)
    remote_log: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    proxy_tap: dict[str, Any] | None = None  # the emulator's kinematic hand-off times
    # the scheduling class each process ran in: "SCHED_FIFO <priority>" or "normal …"
    scheduling: dict[str, str] = field(default_factory=dict)
    # per ink point, the operator sample that made it (None: not recorded)
    real_seq: np.ndarray | None = None
    virtual_seq: np.ndarray | None = None
    # with LiveOptions.tls: every link the router saw (src, dst, reliable)
    router_links: list[dict[str, Any]] | None = None
    router_log: list[str] = field(default_factory=list)


def scheduling_of(log: Sequence[str], requested: int | None) -> str:
    """A daemon's scheduling class from its log (:func:`shared.realtime.loop_thread_setup`
    logs either the SCHED_FIFO set-up or the refusal)."""
    if not requested:
        return "normal"
    for line in log:
        if "in SCHED_FIFO, priority" in line:
            return f"SCHED_FIFO {requested}"
        if "sched_fifo_priority" in line and "refused" in line:
            return "normal (SCHED_FIFO refused)"
    return "unknown"


def stage_scheduling_of(log: Sequence[str]) -> str:
    """The controller process's scheduling class, from the remote's log (the stage logs
    through ``logging``: ``INFO shared.realtime: …`` for its SCHED_FIFO set-up, a warning when
    its nice value is refused)."""
    fifo = re.compile(r"^INFO shared\.realtime: 1 kHz thread in SCHED_FIFO, priority (\d+)")
    nice_refused = False
    for line in log:
        m = fifo.match(line)
        if m:
            return f"SCHED_FIFO {m.group(1)}"
        nice_refused = nice_refused or ("stage_nice" in line and "refused" in line)
    return "normal (nice refused)" if nice_refused else "normal"


def read_ink_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(xy (n, 2), force_n (n,)) from an ink CSV (t_s,x_m,y_m,force_n)."""
    if not path.exists():
        return np.zeros((0, 2)), np.zeros(0)
    with path.open(newline="") as fh:
        rows = [(float(r["x_m"]), float(r["y_m"]), float(r["force_n"])) for r in csv.DictReader(fh)]
    if not rows:
        return np.zeros((0, 2)), np.zeros(0)
    arr = np.asarray(rows, dtype=float)
    return arr[:, :2], arr[:, 2]


def read_ink_seq(path: Path) -> np.ndarray | None:
    """The operator sequence number of each ink point (the CSV's ``seq`` column: the operator
    sample that made it, for the paired error), or None for a CSV without one."""
    if not path.exists():
        return None
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or "seq" not in reader.fieldnames:
            return None
        return np.asarray([int(r["seq"]) for r in reader], dtype=np.int64)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except json.JSONDecodeError as err:
        raise LiveError(f"{path}: not valid JSON: {err}") from None
    return data if isinstance(data, dict) else None


def _router_links(path: Path) -> list[dict[str, Any]] | None:
    """Every link ``teleop-router --links-json`` saw during the run (None: no file)."""
    data = _read_json(path)
    return None if data is None else list(data.get("seen") or [])


#: the operator's own --duration-s is the session's plus this (a safety net: the session is
#: ended by LiveSession.wait_operator, both daemons at once)
OPERATOR_DURATION_MARGIN_S = 10.0


def fifo_process(pid: int, priority: int) -> bool:
    """Every thread of process ``pid`` SCHED_FIFO at ``priority``; False if the OS refused
    (no root / CAP_SYS_NICE). Threads started later inherit it from the one that starts them."""
    try:
        param = os.sched_param(priority)
        for tid in os.listdir(f"/proc/{pid}/task"):
            with contextlib.suppress(ProcessLookupError):
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, param)
    except (OSError, AttributeError):
        return False
    return True


def stop_child(child: ChildProcess, timeout_s: float = 45.0, *, interrupted: bool = False) -> int:
    """SIGINT (the daemons' clean shutdown: outputs written, session closed), wait, then
    SIGTERM, then SIGKILL; returns the exit code. The grace is long: with a core kept busy
    the daemons' Rerun workers (nice +5) flush a 30 s recording slowly, and a remote
    SIGTERMed after 15 s then wrote no stats."""
    proc = child.proc
    if proc.poll() is None:
        if not interrupted:
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return child.stop()


def _cli(module: str) -> list[str]:
    """``python -c`` calling the console script's ``main()`` (what .venv/bin/teleop-* runs;
    not every CLI module has a ``__main__`` guard)."""
    return [sys.executable, "-c", f"from {module} import main; main()"]


class LiveSession:
    """Remote, emulator and operator as three processes on loopback (module docstring)."""

    def __init__(self, opts: LiveOptions, out_dir: Path | None = None) -> None:
        self.opts = opts
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if out_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="teleop-live-")
            out_dir = Path(self._tmp.name)
        self.out_dir = out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        self.remote_tcp = free_tcp_port()
        self.remote_udp = free_udp_port()
        self.proxy_tcp = free_tcp_port()
        self.proxy_udp = free_udp_port()
        self.router_tls = free_tcp_port() if opts.tls else 0
        self.files = {
            "remote_ink": out_dir / "real_ink.csv",
            "virtual_ink": out_dir / "virtual_ink.csv",
            "remote_stats": out_dir / "remote_stats.json",
            "operator_stats": out_dir / "operator_stats.json",
            "proxy_stats": out_dir / "proxy_stats.json",
            "proxy_tap": out_dir / "proxy_tap.json",
            "proxy_ready": out_dir / "proxy_ready.json",
            "remote_rrd": out_dir / "remote.rrd",
            "operator_rrd": out_dir / "operator.rrd",
            "profile": out_dir / "profile.toml",
            "scene": out_dir / "scene.toml",
            "operator_config": out_dir / "operator.toml",
            "remote_config": out_dir / "remote.toml",
            "certs": out_dir / "certs",
            "router_ready": out_dir / "router_ready.json",
            "router_links": out_dir / "router_links.json",
        }
        self.remote: ChildProcess | None = None
        self.proxy: ChildProcess | None = None
        self.proxy_scheduling = "none (no emulator)"
        self.router_scheduling = "none (no router)"
        self.operator: ChildProcess | None = None
        self.router: ChildProcess | None = None
        self.remote_starts = 0
        self._started = 0.0
        self._operator_ready = 0.0
        self._interrupted: set[int] = set()  # pids end_session already sent SIGINT

    # -- argument lists -------------------------------------------------------------------

    def profile_arg(self) -> str:
        """The proxy's --profile: the named one, or a written TOML with delay/loss applied."""
        from netem.profiles import get, profile_with

        o = self.opts
        if not o.delay_ms and o.loss_pct is None:
            return o.profile
        base = get(o.profile)
        prof = profile_with(
            base,
            delay_ms=o.delay_ms or None,
            loss_pct=o.loss_pct,
            loss_model=o.loss_model,  # type: ignore[arg-type]
        )
        if not o.both_directions and o.delay_ms:
            prof = prof.model_copy(update={"b_to_a": base.b_to_a})
        return str(write_profile_toml(prof, self.files["profile"]))

    def remote_argv(self) -> list[str]:
        o, f = self.opts, self.files
        rcfg: dict[str, Any] = {"observer": {"seed": o.seed}}
        if o.jitter_mode is not None:
            rcfg["jitter"] = {"mode": o.jitter_mode}
        rcfg["realtime"] = {"sched_fifo_priority": o.sched_fifo_priority or 0}
        f["remote_config"].write_text(to_toml(rcfg))
        argv = [
            *_cli("remote_daemon.cli"),
            "run",
            "--config",
            str(f["remote_config"]),
            "--session",
            o.session,
            *self._remote_endpoints(),
            "--ink-csv",
            str(f["remote_ink"]),
            "--stats-json",
            str(f["remote_stats"]),
            "--measurement-delay-ms",
            str(o.measurement_delay_ms),
        ]
        if o.board is not None:
            argv += ["--scene", str(write_scene_toml(o.board, f["scene"]))]
        if not o.algorithm:
            argv.append("--no-algorithm")
        if o.viz_rrd:
            argv += ["--viz", "save", "--viz-rrd", str(f["remote_rrd"])]
        return [*argv, *o.remote_args]

    def security_file(self, role: str) -> Path:
        """The ``--security`` file of ``role`` (``LiveOptions.tls``; made by :meth:`start`)."""
        return self.files["certs"] / f"{role}.toml"

    def make_certificates(self) -> None:
        """A CA and the operator, remote and router certificates in ``<out>/certs`` (a new
        CA each run; valid one day, for 127.0.0.1)."""
        from shared.certs import make_deployment, parse_roles

        certs = self.files["certs"]
        if certs.exists():
            shutil.rmtree(certs)
        make_deployment(certs, parse_roles("operator,remote,router"), days=1)

    def _remote_endpoints(self) -> list[str]:
        if self.opts.tls:
            return [
                "--mode",
                "client",
                "--connect",
                f"tls/{LOOPBACK}:{self.router_tls}",
                "--security",
                str(self.security_file("remote")),
            ]
        return [
            "--listen",
            f"tcp/{LOOPBACK}:{self.remote_tcp}",
            "--listen",
            f"udp/{LOOPBACK}:{self.remote_udp}",
        ]

    def router_argv(self) -> list[str]:
        f = self.files
        return [
            *_cli("shared.router"),
            "--listen",
            f"tls/{LOOPBACK}:{self.router_tls}",
            "--security",
            str(self.security_file("router")),
            "--ready-file",
            str(f["router_ready"]),
            "--links-json",
            str(f["router_links"]),
        ]

    def proxy_argv(self) -> list[str]:
        f = self.files
        if self.opts.tls:  # the TLS byte stream to the router; no UDP link exists
            links = ["--tcp", f"{LOOPBACK}:{self.proxy_tcp}={LOOPBACK}:{self.router_tls}"]
        else:
            links = [
                "--tcp",
                f"{LOOPBACK}:{self.proxy_tcp}={LOOPBACK}:{self.remote_tcp}",
                "--udp",
                f"{LOOPBACK}:{self.proxy_udp}={LOOPBACK}:{self.remote_udp}",
            ]
        return [
            *_cli("netem.cli"),
            "proxy",
            "--profile",
            self.profile_arg(),
            "--seed",
            str(self.opts.seed),
            *links,
            "--ready-file",
            str(f["proxy_ready"]),
            "--stats-json",
            str(f["proxy_stats"]),
            "--tap-json",
            str(f["proxy_tap"]),
            "--quiet",
            "--warmup-s",
            str(self.opts.warmup_s),
            *(() if self.opts.tcp_loss is None else ("--tcp-loss", self.opts.tcp_loss)),
        ]

    def operator_argv(self) -> list[str]:
        o, f = self.opts, self.files
        device: dict[str, Any] = {
            "pattern": {"side_m": o.side_m, "drawing_speed_m_s": o.drawing_speed_m_s}
        }
        if o.csv_path is not None:
            device.update(kind="csv", csv_path=str(Path(o.csv_path).resolve()), csv_frame="board")
        ocfg: dict[str, Any] = {"device": device}
        if o.jitter_mode is not None:
            ocfg["jitter"] = {"mode": o.jitter_mode}
        ocfg["realtime"] = {"sched_fifo_priority": o.sched_fifo_priority or 0}
        f["operator_config"].write_text(to_toml(ocfg))
        tcp, udp = (
            (self.remote_tcp, self.remote_udp) if o.direct else (self.proxy_tcp, self.proxy_udp)
        )
        if o.tls:
            port = self.router_tls if o.direct else self.proxy_tcp
            endpoints = [
                "--mode",
                "client",
                "--connect",
                f"tls/{LOOPBACK}:{port}",
                "--security",
                str(self.security_file("operator")),
            ]
        else:
            endpoints = ["--connect", f"tcp/{LOOPBACK}:{tcp}", "--connect", f"udp/{LOOPBACK}:{udp}"]
        argv = [
            *_cli("operator_daemon.cli"),
            "run",
            "--config",
            str(f["operator_config"]),
            "--session",
            o.session,
            *endpoints,
            "--duration-s",
            str(o.duration_s + OPERATOR_DURATION_MARGIN_S),
            "--virtual-ink-csv",
            str(f["virtual_ink"]),
            "--stats-json",
            str(f["operator_stats"]),
        ]
        if o.viz_rrd:
            argv += ["--viz", "save", "--viz-rrd", str(f["operator_rrd"])]
        return [*argv, *o.operator_args]

    # -- lifetime -------------------------------------------------------------------------

    def start_remote(self) -> ChildProcess:
        """Start (or restart) the remote daemon and wait for its ``running session`` line."""
        self.remote = ChildProcess(self.remote_argv())
        self.remote_starts += 1
        self._wait_line(self.remote, "teleop-remote: running session")
        return self.remote

    def start_router(self) -> ChildProcess:
        """Start ``teleop-router`` (``LiveOptions.tls``) and wait for its ready file."""
        self.router = ChildProcess(self.router_argv())
        self.router_scheduling = "normal"
        if self.opts.sched_fifo_priority:
            # the router stands for the network too (it runs on its own machine in a
            # deployment): the emulator's priority, above the daemons, or they starve it
            prio = self.opts.sched_fifo_priority + 1
            ok = fifo_process(self.router.proc.pid, prio)
            self.router_scheduling = f"SCHED_FIFO {prio}" if ok else "normal (refused)"
        self._wait_file(self.router, self.files["router_ready"], "teleop-router did not start")
        return self.router

    def _wait_file(self, child: ChildProcess, path: Path, what: str) -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not path.exists():
            if child.proc.poll() is not None or time.monotonic() > deadline:
                raise LiveError(self._tail(child, what))
            time.sleep(0.02)

    def start(self) -> Self:
        """(With ``tls``: certificates, then the router,) remote, then proxy (waits for its
        ready file), then operator; each ready."""
        self._started = time.monotonic()
        for k in (
            "remote_stats",
            "operator_stats",
            "proxy_stats",
            "proxy_tap",
            "proxy_ready",
            "router_ready",
            "router_links",
        ):
            self.files[k].unlink(missing_ok=True)
        if self.opts.tls:
            self.make_certificates()
            self.start_router()
        self.start_remote()
        if not self.opts.direct:
            self.proxy = ChildProcess(self.proxy_argv())
            self.proxy_scheduling = "normal"
            if self.opts.sched_fifo_priority:
                # the emulator stands for the network, which the endpoints' CPU load never
                # delays: one priority above the daemons, or they starve its delivery thread
                prio = self.opts.sched_fifo_priority + 1
                ok = fifo_process(self.proxy.proc.pid, prio)
                self.proxy_scheduling = f"SCHED_FIFO {prio}" if ok else "normal (refused)"
            self._wait_file(
                self.proxy, self.files["proxy_ready"], "teleop-netem proxy did not start"
            )
        self.operator = ChildProcess(self.operator_argv())
        self._wait_line(self.operator, "teleop-operator: running session")
        self._operator_ready = time.monotonic()
        return self

    def _wait_line(self, child: ChildProcess, prefix: str) -> None:
        try:
            child.wait_for_line(lambda line: line.startswith(prefix), READY_TIMEOUT_S)
        except TimeoutError as err:
            raise LiveError(str(err)) from None

    @staticmethod
    def _tail(child: ChildProcess | None, what: str) -> str:
        tail = "" if child is None else "\n".join(child.stderr_lines[-15:])
        return f"{what}; stderr tail:\n{tail}"

    def elapsed_s(self) -> float:
        return time.monotonic() - self._started if self._started else 0.0

    def operator_running(self) -> bool:
        return self.operator is not None and self.operator.proc.poll() is None

    def wait_operator(self, timeout_s: float | None = None) -> int:
        """End the session ``duration_s`` after the operator came up; the operator's exit code.

        At that moment both daemons get SIGINT together (:meth:`end_session`); the operator's
        own ``--duration-s`` is only a safety net a little later. Letting the operator end on
        its own first would leave the robot held by its watchdog, marker pressed on the
        sliding board, for as long as the operator takes to exit: a stroke nobody drew."""
        if self.operator is None:
            raise LiveError("the session was not started")
        end = self._operator_ready + self.opts.duration_s
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.operator.proc.wait(timeout=max(0.0, end - time.monotonic()))
        self.end_session()
        timeout = timeout_s if timeout_s is not None else 60.0
        try:
            code = self.operator.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise LiveError(self._tail(self.operator, "teleop-operator did not end")) from None
        if code != 0:
            raise LiveError(self._tail(self.operator, f"teleop-operator exited with {code}"))
        return code

    def kill_remote(self) -> None:
        """SIGKILL the remote (the crash case: no shutdown, no outputs)."""
        if self.remote is not None and self.remote.proc.poll() is None:
            self.remote.proc.kill()
            self.remote.proc.wait()
            self.remote.stop()

    def end_session(self) -> None:
        """SIGINT to the operator and the remote together (their clean shutdown), once per
        process: a daemon removes its signal handlers while it shuts down, so a second
        SIGINT would kill it before it wrote its outputs."""
        for child in (self.operator, self.remote):
            if (
                child is not None
                and child.proc.poll() is None
                and child.proc.pid not in self._interrupted
            ):
                child.proc.send_signal(signal.SIGINT)
                self._interrupted.add(child.proc.pid)

    def stop(self) -> None:
        """Stop every child still running: both daemons at once (:meth:`end_session`), each
        waited for, then the proxy and the router."""
        self.end_session()
        for child in (self.operator, self.remote, self.proxy, self.router):
            if child is not None:
                stop_child(child, interrupted=child.proc.pid in self._interrupted)

    def result(self) -> LiveResult:
        """The files the children wrote (call after :meth:`stop`)."""
        f = self.files
        op = _read_json(f["operator_stats"])
        rem = _read_json(f["remote_stats"])
        if op is None or rem is None:
            missing = "operator" if op is None else "remote"
            child = self.operator if op is None else self.remote
            raise LiveError(self._tail(child, f"the {missing} wrote no stats JSON"))
        real_xy, real_f = read_ink_csv(f["remote_ink"])
        virt_xy, virt_f = read_ink_csv(f["virtual_ink"])
        recs = [p for p in (f["remote_rrd"], f["operator_rrd"]) if p.exists()]
        o_fifo = self.opts.sched_fifo_priority
        return LiveResult(
            self.out_dir,
            real_xy,
            real_f,
            virt_xy,
            virt_f,
            op,
            rem,
            _read_json(f["proxy_stats"]),
            recs,
            list(self.operator.stderr_lines) if self.operator else [],
            list(self.remote.stderr_lines) if self.remote else [],
            self.elapsed_s(),
            _read_json(f["proxy_tap"]),
            {
                "operator": scheduling_of(
                    self.operator.stderr_lines if self.operator else [], o_fifo
                ),
                "remote": scheduling_of(self.remote.stderr_lines if self.remote else [], o_fifo),
                "controller process": stage_scheduling_of(
                    self.remote.stderr_lines if self.remote else []
                ),
                "emulator": self.proxy_scheduling,
                **({"router": self.router_scheduling} if self.opts.tls else {}),
            },
            read_ink_seq(f["remote_ink"]),
            read_ink_seq(f["virtual_ink"]),
            _router_links(f["router_links"]) if self.opts.tls else None,
            [*self.router.lines, *self.router.stderr_lines] if self.router else [],
        )

    def close(self) -> None:
        self.stop()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Self:
        try:
            return self.start()
        except BaseException:
            self.close()
            raise

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


# ---------------------------------------------------------------------------- drawing


def drawing_duration_s(side_m: float, drawing_speed_m_s: float) -> float:
    """How long the scripted operator needs for the pattern (plus a margin for the twin to
    load before the script starts)."""
    from operator_daemon.patterns import Pattern, PatternConfig

    pat = Pattern.from_config(PatternConfig(side_m=side_m, drawing_speed_m_s=drawing_speed_m_s))
    return pat.duration_s + 3.0


def csv_duration_s(path: str | Path) -> float:
    """How long the operator needs for a CSV reference path (plus the same margin)."""
    from operator_daemon.patterns import CsvPath

    return CsvPath.load(Path(path)).duration_s + 3.0


def options_for(cond: Any, **overrides: Any) -> LiveOptions:
    """The live options of a :class:`bench.drawing.Condition`; a ``path_csv`` is drawn in the
    twin board's frame, like the scripted pattern (and like :mod:`bench.sim`)."""
    if cond.duration_s:
        duration = cond.duration_s
    elif cond.path_csv is not None:
        duration = csv_duration_s(cond.path_csv)
    else:
        duration = drawing_duration_s(cond.side_m, cond.drawing_speed_m_s)
    opts = LiveOptions(
        profile=cond.profile,
        delay_ms=cond.network_delay_ms,
        loss_pct=cond.loss_pct if cond.loss_pct else None,
        loss_model=cond.loss_model,
        both_directions=cond.both_directions,
        seed=cond.seed,
        algorithm=cond.algorithm,
        measurement_delay_ms=cond.measurement_delay_ms,
        duration_s=duration,
        board=cond.board,
        side_m=cond.side_m,
        drawing_speed_m_s=cond.drawing_speed_m_s,
        csv_path=cond.path_csv,
    )
    if overrides:
        opts = LiveOptions(
            **{**{k: getattr(opts, k) for k in opts.__dataclass_fields__}, **overrides}
        )
    return opts


def summary_of(res: LiveResult) -> dict[str, Any]:
    """Scalar extras of a live run for a drawing row (the row's ``wall_s`` etc.)."""
    op, rem = res.operator_stats, res.remote_stats
    return {
        "wall_s": round(res.wall_s, 2),
        "real_ink_points": len(res.real_xy),
        "virtual_ink_points": len(res.virtual_xy),
        "alarms": op.get("counters", {}).get("alarms"),
        "rtt_echo_p50_ms": op.get("rtt_echo_ms", {}).get("p50"),
        "remote_lost": rem.get("counters", {}).get("lost"),
        "operator_lost": op.get("counters", {}).get("lost"),
        "max_command_step_m": rem.get("max_command_step_m"),
        # why a robot drew little: its controller starved, or held (and for what)
        "controller_rate_hz": rem.get("controller_rate_hz"),
        "commands": rem.get("counters", {}).get("commands"),
        "hold_reasons": ",".join((rem.get("watchdog") or {}).get("hold_reasons") or ()),
        "watchdog_holds": rem.get("counters", {}).get("watchdog_holds"),
        "disengaged_holds": rem.get("counters", {}).get("disengaged_holds"),
    }


def proxy_loss_of(snap: dict[str, Any] | None) -> dict[str, Any]:
    """The emulator's impaired-traffic counters per protocol: packets submitted after the
    warm-up, dropped (UDP) and retransmitted (TCP chunks), and the UDP drop fraction."""
    out: dict[str, Any] = {"udp_packets": 0, "udp_dropped": 0, "tcp_chunks": 0, "tcp_retx": 0}
    for f in (snap or {}).get("forwarders", []):
        for d in ("a_to_b", "b_to_a"):
            st = f[d]
            n = int(st["packets"]) - int(st.get("unimpaired", 0))
            if f["proto"] == "udp":
                out["udp_packets"] += n
                out["udp_dropped"] += int(st["dropped_loss"])
            else:
                out["tcp_chunks"] += n
                out["tcp_retx"] += int(st["retransmitted"])
    n = out["udp_packets"]
    out["udp_drop_pct"] = round(100.0 * out["udp_dropped"] / n, 2) if n else None
    return out


def run_live_drawing(cond: Any, out_dir: Path | None = None, **overrides: Any) -> dict[str, Any]:
    """One drawing condition live (three processes through the emulator, real time); the
    same row as :func:`bench.drawing.run_sim` with ``mode = "live"``. ``overrides`` replace
    :class:`LiveOptions` fields (e.g. ``warmup_s``, ``tcp_loss``)."""
    from bench.conditions import drawing_row, pattern_polyline
    from bench.scoring import score_drawing

    opts = options_for(cond, **overrides)
    with LiveSession(opts, out_dir) as live:
        live.wait_operator()
        live.stop()
        res = live.result()
    pattern = pattern_polyline(cond)
    score = score_drawing(res.real_xy, res.virtual_xy, pattern, res.real_force_n)
    row = drawing_row(cond, "live", score.as_dict())
    row.update(summary_of(res))
    row["warmup_s"] = opts.warmup_s
    row["tcp_loss"] = opts.tcp_loss or "profile"
    row.update(proxy_loss_of(res.proxy_stats))
    row["_real_xy"] = res.real_xy.tolist()
    row["_virtual_xy"] = res.virtual_xy.tolist()
    return row


def copy_outputs(res: LiveResult, dest: Path) -> None:
    """Copy a session's files into ``dest`` (when it ran in a temporary directory)."""
    dest.mkdir(parents=True, exist_ok=True)
    for p in res.out_dir.iterdir():
        if p.is_file():
            with contextlib.suppress(OSError):
                shutil.copy2(p, dest / p.name)
