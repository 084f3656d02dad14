"""``teleop-bench faults``: the fault and fuzz campaign against running daemons (issue 12,
build 7): live, on loopback, through the link emulator (:class:`bench.live.LiveSession`).

Cases, each reported with: survived (both daemons alive at the end), robot displacement caused
(how far the robot's end effector moved during the fault beyond what it moved in as long a
window just before it), time to hold, time to resume, the two daemons' longest disagreement
about the state, and each daemon's RSS before and after (``/proc/PID/status``):

* ``cut`` 0.1 / 1 / 10 / 60 s: the emulator blacks out both directions (SIGUSR1 toggles,
  :mod:`netem.cut`). Hold: from the cut to the remote's first sample flagged ``holding``.
  Resume: from the link's return to the remote's first sample no longer holding
  (``remote_resume_ms``) and to the operator's first engaged sample (``operator_resume_ms``:
  the operator ends its ALARM in the tick the first remote sample arrives, and only then
  sends engaged samples, so this is "first remote sample at the operator" plus one tick).
* ``kill-remote`` / ``kill-operator``: SIGKILL, then restart, of one daemon; resume from the
  restarted daemon's readiness.
* ``fuzz``: a third Zenoh peer (its own session) connected straight to both daemons publishes
  on every key of the session: random bytes, mutated valid messages, replays of captured ones,
  and well-formed messages spoofing each role (a foreign operator or remote instance, forged
  ``SessionStart``/``SessionStop``, snapshot queries). ``--fuzz-messages`` in total (10⁶,
  10⁵ with ``--quick``) at ``--fuzz-rate`` per second; the remote's loop rate during the fuzz
  is reported beside its rate before (finding 8).
* ``second-operator``: another ``teleop-operator`` joins the same session for a few seconds.

The scripted operator holds its device still at one point above a board that stands still
(a two-row CSV path, engaged; the scene's board motion switched off), so the robot should
not move at all: any displacement is the fault's.

The observer is a second extra Zenoh peer connected straight to both daemons (the operator
listens on one more loopback port for it): it sees the operator's samples (``engaged`` is
false while the operator is in ALARM) and the remote's (``holding``), each at its sender's
send time: on one host that is ``CLOCK_MONOTONIC``, the clock the cut times are taken on,
and unlike the arrival time here it does not depend on the niced harness being scheduled.

``--soak-s 600`` adds the soak (finding 9): the session runs that long undisturbed while the
daemons' RSS is sampled; the growth after the first minute is reported per daemon (target
≤ 5 MB). Run it once, niced: ``nice -n 10 teleop-bench faults --soak-s 600 --only soak``.
"""

from __future__ import annotations

import collections
import contextlib
import csv
import datetime as _dt
import json
import math
import os
import random
import signal
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from bench.live import LiveOptions, LiveSession, read_ink_csv, stop_child
from bench.results import make_result, print_metrics, write_json
from shared.config import ZenohConfig
from shared.keys import Keys
from shared.testing import LOOPBACK, ChildProcess, free_tcp_port
from shared.transport import DataClass, Received
from shared.wire.kinematic import (
    ObjectState,
    OperatorSample,
    RemoteSample,
    decode_operator,
    decode_remote,
    encode_operator,
    encode_remote,
)
from shared.wire.messages import (
    Heartbeat,
    SessionStart,
    SessionStop,
    SnapshotRequest,
    Status,
    decode_message,
    encode_message,
)

NS = 1_000_000_000
MS = 1_000_000
CUTS_S: tuple[float, ...] = (0.1, 1.0, 10.0, 60.0)
QUICK_CUTS_S: tuple[float, ...] = (0.1, 1.0, 10.0)
SETTLE_S = 3.0  # after a fault: both back and steady before the next one
RESUME_WAIT_S = 20.0  # a recovery slower than this is reported as not resumed
SOAK_WARMUP_S = 60.0  # RSS growth of the soak counted after this (imports, caches, buffers)
SESSION = "faults"
PLAUSIBLE_SEND_NS = 30 * NS  # a sample whose send time is further off is not the daemons'
INK_POINT_BYTES = 40  # t, x, y, force (float64) and seq (int64) per recorded ink point
BASELINE_S = 10.0  # the remote's missed deadlines are counted this long before a fuzz


def rss_mb(pid: int) -> float | None:
    """Resident set size of ``pid`` in MB (``VmRSS``), None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return None


def write_still_csv(path: Path, duration_s: float) -> Path:
    """A CSV device path that holds one point 10 mm above the board centre, engaged."""
    path.write_text(f"t_s,x_m,y_m,z_m,engage\n0,0,0,0.01,1\n{duration_s:g},0,0,0.01,1\n")
    return path


def write_drawing_csv(path: Path, duration_s: float, side_m: float = 0.04) -> Path:
    """A CSV device path drawing a ``side_m`` square on the board (pressed 2 mm, 0.05 m/s)
    over and over for ``duration_s``: normal drawing, for the soak."""
    h, down, speed = side_m / 2, -0.002, 0.05
    rows = [(0.0, -h, -h, 0.01), (1.0, -h, -h, down)]
    t = 1.0
    corners = ((h, -h), (h, h), (-h, h), (-h, -h))
    while t < duration_s:
        for x, y in corners:
            t += side_m / speed
            rows.append((t, x, y, down))
    path.write_text(
        "t_s,x_m,y_m,z_m,engage\n" + "".join(f"{a:g},{b:g},{c:g},{d:g},1\n" for a, b, c, d in rows)
    )
    return path


# ---------------------------------------------------------------------------- the observer


class Probe:
    """A Zenoh peer watching both daemons' kinematic streams (and capturing recent payloads
    of every key, for the fuzzer's mutations and replays)."""

    CAPTURE = 64

    def __init__(self, keys: Keys, connect: Sequence[str]) -> None:
        from shared.zenoh_transport import ZenohTransport

        self.keys = keys
        self._lock = threading.Lock()
        # (arrival ns, engaged) / (arrival ns, holding, x, y, z)
        self.op: list[tuple[int, bool]] = []
        self.rem: list[tuple[int, bool, float, float, float]] = []
        # (arrival ns, values) of the remote's Status messages (loop_missed is cumulative)
        self.rem_status: list[tuple[int, dict[str, float]]] = []
        self.captured: dict[str, collections.deque[bytes]] = collections.defaultdict(
            lambda: collections.deque(maxlen=self.CAPTURE)
        )
        self.transport = ZenohTransport(ZenohConfig(mode="peer", connect=tuple(connect)))
        self._sub = self.transport.subscribe(keys.everything, self._on)

    def _on(self, msg: Received) -> None:
        k = self.keys
        with self._lock:
            self.captured[msg.key].append(msg.payload)
            try:
                # stamped with the sender's own send time (CLOCK_MONOTONIC, the harness's
                # clock on this host), not the arrival here: the niced harness is starved
                # under load and its callbacks then run seconds late
                if msg.key == k.operator_kinematics:
                    o = decode_operator(msg.payload)
                    if abs(o.send_ns - msg.arrival_ns) < PLAUSIBLE_SEND_NS:
                        self.op.append((o.send_ns, o.engaged))
                elif msg.key == k.remote_kinematics:
                    r = decode_remote(msg.payload)
                    if abs(r.send_ns - msg.arrival_ns) < PLAUSIBLE_SEND_NS:
                        self.rem.append((r.send_ns, r.holding, *r.ee_position_m))
                elif msg.key == k.remote_status:
                    st = decode_message(msg.payload)
                    if isinstance(st, Status) and st.role == "remote":
                        self.rem_status.append((msg.arrival_ns, dict(st.values)))
            except Exception:
                return

    def loop_missed(self, start_ns: int, end_ns: int) -> float | None:
        """The remote's missed 1 kHz deadlines between two times (from its Status)."""
        with self._lock:
            pts = [(t, v["loop_missed"]) for t, v in self.rem_status if "loop_missed" in v]
        before = [m for t, m in pts if t <= start_ns]
        upto = [m for t, m in pts if t <= end_ns]  # called at end_ns: the last one so far
        if not before or not upto:
            return None
        return upto[-1] - before[-1]

    def samples(self) -> tuple[list[tuple[int, bool]], list[tuple[int, bool, float, float, float]]]:
        with self._lock:
            return list(self.op), list(self.rem)

    def trim(self, keep_after_ns: int) -> None:
        """Forget samples older than ``keep_after_ns`` (bounded memory over a long run)."""
        with self._lock:
            self.op = [s for s in self.op if s[0] >= keep_after_ns]
            self.rem = [s for s in self.rem if s[0] >= keep_after_ns]

    def close(self) -> None:
        self.transport.close()


def _first(
    rows: Sequence[tuple[Any, ...]], after_ns: int, pred: Callable[[Any], bool]
) -> int | None:
    for r in rows:
        if r[0] >= after_ns and pred(r):
            return int(r[0])
    return None


def _ms(t_ns: int | None, ref_ns: int) -> float | None:
    return None if t_ns is None else round((t_ns - ref_ns) / MS, 1)


def flagged_ms(rows: Sequence[tuple[Any, ...]], start_ns: int, end_ns: int, flag: bool) -> float:
    """How long in [start, end] the samples' flag (``r[1]``) equalled ``flag``: the sum of
    the intervals from each such sample to the next one."""
    win = [r for r in rows if start_ns <= r[0] <= end_ns]
    total = sum(b[0] - a[0] for a, b in zip(win, win[1:], strict=False) if a[1] == flag)
    return round(total / MS, 1)


def displacement_mm(
    rem: Sequence[tuple[int, bool, float, float, float]], start_ns: int, end_ns: int
) -> float | None:
    """How far the end effector moved during [start, end] (max distance from its position
    at ``start``) beyond what it moved in as long a window just before (sensor and
    controller noise of a robot holding still); None without samples."""

    def spread(a: int, b: int) -> float | None:
        pts = np.array([r[2:] for r in rem if a <= r[0] <= b], dtype=float)
        if len(pts) == 0:
            return None
        return float(np.max(np.linalg.norm(pts - pts[0], axis=1)))

    during = spread(start_ns, end_ns)
    before = spread(start_ns - (end_ns - start_ns), start_ns) or 0.0
    if during is None:
        return None
    return round(max(0.0, during - before) * 1000.0, 3)


def disagreement_ms(
    op: Sequence[tuple[int, bool]],
    rem: Sequence[tuple[int, bool, float, float, float]],
    start_ns: int,
    end_ns: int,
) -> float | None:
    """The longest stretch in [start, end] during which the operator's state (engaged =
    running) and the remote's (not holding = following) disagree, on the observer's clock."""
    events = sorted(
        [(t, 0, e) for t, e in op if start_ns <= t <= end_ns]
        + [(r[0], 1, not r[1]) for r in rem if start_ns <= r[0] <= end_ns]
    )
    if not events:
        return None
    state: list[bool | None] = [None, None]
    since: int | None = None
    worst = 0
    for t, who, running in events:
        state[who] = running
        differ = None not in state and state[0] != state[1]
        if differ and since is None:
            since = t
        elif not differ and since is not None:
            worst = max(worst, t - since)
            since = None
    if since is not None:
        worst = max(worst, end_ns - since)
    return round(worst / MS, 1)


# ---------------------------------------------------------------------------- the fuzzer


@dataclass
class FuzzStats:
    sent: int = 0
    by_kind: collections.Counter[str] = field(default_factory=collections.Counter)
    errors: int = 0
    wall_s: float = 0.0


class Fuzzer:
    """A third Zenoh peer (its own session) publishing garbage on every key of a session."""

    KINDS = ("random", "mutated", "replayed", "spoofed")

    def __init__(
        self,
        keys: Keys,
        connect: Sequence[str],
        seed: int,
        probe: Probe,
        kinds: Sequence[str] = KINDS,
    ) -> None:
        from shared.zenoh_transport import ZenohTransport

        self.kinds = tuple(kinds)
        self.keys = keys
        self.rng = random.Random(seed)
        self.probe = probe
        self.transport = ZenohTransport(ZenohConfig(mode="peer", connect=tuple(connect)))
        self.pub_keys = [
            keys.operator_kinematics,
            keys.remote_kinematics,
            keys.model_updates,
            keys.operator_control,
            keys.remote_control,
            keys.operator_status,
            keys.remote_status,
            keys.device_state,
            keys.device_force,
        ]
        # kinematic keys best effort (as the daemons publish them), the others reliable
        self.pubs = {
            k: self.transport.publisher(
                k, DataClass.KINEMATIC if "/kin/" in k or "/device/" in k else DataClass.CONTROL
            )
            for k in self.pub_keys
        }
        self.stats = FuzzStats()
        self._seq = self.rng.randrange(1 << 16)

    def _random(self) -> bytes:
        n = self.rng.choice((0, 1, 2, 7, 16, 33, 64, 120, 300, 1400, self.rng.randrange(4096)))
        return self.rng.randbytes(n)

    def _mutated(self, key: str) -> bytes:
        seen = self.probe.captured.get(key)
        base = bytearray(self.rng.choice(seen) if seen else self._random())
        op = self.rng.randrange(4)
        if op == 0 and base:  # flip bytes
            for _ in range(1 + self.rng.randrange(4)):
                base[self.rng.randrange(len(base))] = self.rng.randrange(256)
        elif op == 1 and base:  # truncate
            del base[self.rng.randrange(len(base)) :]
        elif op == 2:  # extend
            base += self.rng.randbytes(1 + self.rng.randrange(64))
        elif base:  # extreme integer somewhere (sequence numbers, times)
            i = self.rng.randrange(max(1, len(base) - 8))
            base[i : i + 8] = struct.pack("<q", self.rng.choice((-(2**63), 2**63 - 1, 10**15)))
        return bytes(base)

    def _replayed(self, key: str) -> bytes:
        seen = self.probe.captured.get(key)
        return self.rng.choice(seen) if seen else self._random()

    def _spoofed(self, key: str) -> bytes:
        rng, k = self.rng, self.keys
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        pos = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.0, 0.5))
        q = (0.0, 0.0, 0.0, 1.0)
        tag = rng.randrange(1 << 16)
        now = time.monotonic_ns() + rng.choice((0, 0, 10**15, -(10**12)))
        if key in (k.operator_kinematics, k.device_state):
            return encode_operator(
                OperatorSample(
                    tag, self._seq, now, pos, q, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1, True
                )
            )
        if key == k.remote_kinematics:
            return encode_remote(
                RemoteSample(
                    tag,
                    self._seq,
                    now,
                    None,
                    0,
                    pos,
                    q,
                    (0.0, 0.0, 0.0),
                    objects=(ObjectState(1, 1, pos, q),),
                )
            )
        if key in (k.operator_control, k.remote_control):
            role = "operator" if key == k.operator_control else "remote"
            choice = rng.randrange(3)
            if choice == 0:
                return encode_message(SessionStart(SESSION, role, rng.randrange(1 << 62)))
            if choice == 1:
                return encode_message(SessionStop(SESSION, role, "fuzz", rng.randrange(1 << 62)))
            return encode_message(Heartbeat(role, self._seq, now, "running"))
        return encode_message(SnapshotRequest(None))

    def message(self) -> tuple[str, bytes, str]:
        key = self.rng.choice(self.pub_keys)
        kind = self.rng.choice(self.kinds)
        if kind == "random":
            data = self._random()
        elif kind == "mutated":
            data = self._mutated(key)
        elif kind == "replayed":
            data = self._replayed(key)
        else:
            try:
                data = self._spoofed(key)
            except Exception:
                self.stats.errors += 1
                kind, data = "random", self._random()
        return key, data, kind

    def pool(self, size: int) -> list[tuple[str, bytes, str]]:
        """``size`` messages made in advance (generating one costs ~40 µs of Python, which
        a niced harness on a loaded 2-core machine cannot afford at the target rate)."""
        return [self.message() for _ in range(size)]

    def run(
        self,
        count: int,
        rate_per_s: float,
        stop: threading.Event | None = None,
        pool_size: int = 30_000,
    ) -> FuzzStats:
        """Publish ``count`` messages at about ``rate_per_s`` (in 5 ms batches), drawn at
        random from a pool made in advance, each with a 1 in 4 chance of one more flipped
        byte; a few snapshot queries with garbage payloads ride along (1 in 1000)."""
        pool = self.pool(min(pool_size, count))
        rng = self.rng
        t0 = time.monotonic()
        batch_s = 0.005
        per_batch = max(1, round(rate_per_s * batch_s))
        st = self.stats
        next_t = t0
        while st.sent < count and not (stop is not None and stop.is_set()):
            for _ in range(min(per_batch, count - st.sent)):
                key, data, kind = pool[rng.randrange(len(pool))]
                if data and rng.random() < 0.25:
                    i = rng.randrange(len(data))
                    data = data[:i] + bytes((rng.randrange(256),)) + data[i + 1 :]
                try:
                    if rng.random() < 0.001:
                        self.transport.request(
                            self.keys.model_snapshot, data[:65536], lambda _r: None, 0.5
                        )
                        kind = "query"
                    else:
                        self.pubs[key].put(data)
                except Exception:
                    st.errors += 1
                st.sent += 1
                st.by_kind[kind] += 1
            next_t += batch_s
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:
                next_t = time.monotonic()  # fell behind (loaded machine): do not burst
        st.wall_s = time.monotonic() - t0
        return st

    def close(self) -> None:
        self.transport.close()


# ---------------------------------------------------------------------------- the campaign


@dataclass
class Campaign:
    """One live session with its observer; runs fault cases one after another."""

    out_dir: Path
    seed: int = 1
    duration_s: float = 3600.0
    drawing: bool = False  # the operator draws squares instead of holding still (the soak)
    session: LiveSession = field(init=False)
    probe: Probe = field(init=False)
    operator_listen: int = field(init=False)

    def __post_init__(self) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        csv = (
            write_drawing_csv(self.out_dir / "drawing.csv", self.duration_s)
            if self.drawing
            else write_still_csv(self.out_dir / "still.csv", self.duration_s)
        )
        self.operator_listen = free_tcp_port()
        from bench.conditions import BoardMotion

        # the still operator's point is in the board's frame: a sliding, tilting board (the
        # shipped scene) would carry the robot along with it, so the board stands still
        still_board = BoardMotion(amplitude_m=0.0, speed_m_s=0.0, tilt_deg=0.0)
        opts = LiveOptions(
            session=SESSION,
            seed=self.seed,
            duration_s=self.duration_s,
            board=None if self.drawing else still_board,
            csv_path=str(csv),
            operator_args=("--listen", f"tcp/{LOOPBACK}:{self.operator_listen}"),
        )
        self.session = LiveSession(opts, self.out_dir)

    # -- lifetime --

    def start(self) -> None:
        self.session.start()
        self.probe = Probe(Keys(SESSION), self.endpoints())
        self._wait_steady(RESUME_WAIT_S * 3)

    def endpoints(self) -> list[str]:
        return [
            f"tcp/{LOOPBACK}:{self.session.remote_tcp}",
            f"tcp/{LOOPBACK}:{self.operator_listen}",
        ]

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self.probe.close()
        self.session.stop()

    def pids(self) -> dict[str, int | None]:
        s = self.session
        return {
            "remote": s.remote.proc.pid if s.remote and s.remote.proc.poll() is None else None,
            "operator": s.operator.proc.pid
            if s.operator and s.operator.proc.poll() is None
            else None,
        }

    def rss(self) -> dict[str, float | None]:
        return {k: (rss_mb(p) if p else None) for k, p in self.pids().items()}

    def alive(self) -> bool:
        return all(self.pids().values())

    def _steady(self, since_ns: int) -> bool:
        if self.drawing:
            return True  # lifting the pen is a hold too: no steady state to wait for
        """Both daemons in agreement, running and following, for the last 0.5 s."""
        op, rem = self.probe.samples()
        win = time.monotonic_ns() - NS // 2
        if win < since_ns:
            return False
        o = [e for t, e in op if t >= win]
        r = [not h for t, h, *_ in rem if t >= win]
        return len(o) > 100 and len(r) > 100 and all(o) and all(r)

    def _wait_steady(self, timeout_s: float) -> bool:
        start = time.monotonic_ns()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._steady(start):
                return True
            time.sleep(0.05)
        return False

    def _settle(self) -> None:
        self._wait_steady(RESUME_WAIT_S)
        time.sleep(SETTLE_S)
        self.probe.trim(time.monotonic_ns() - 120 * NS)

    def _row(
        self, case: str, t_fault_ns: int, t_back_ns: int, rss0: dict[str, Any]
    ) -> dict[str, Any]:
        """Timings after a fault [t_fault, t_back] once both are steady again (or not)."""
        self._wait_steady(RESUME_WAIT_S)
        end = time.monotonic_ns()
        op, rem = self.probe.samples()
        hold = _first(rem, t_fault_ns, lambda r: r[1])
        alarm = _first(op, t_fault_ns, lambda r: not r[1])
        r_res = _first(rem, max(t_back_ns, hold or t_back_ns), lambda r: not r[1])
        o_res = _first(op, max(t_back_ns, alarm or t_back_ns), lambda r: r[1])
        rss1 = self.rss()
        return {
            "case": case,
            "survived": self.alive(),
            "displacement_mm": displacement_mm(rem, t_fault_ns, end),
            "remote_hold_ms": _ms(hold, t_fault_ns),
            "operator_alarm_ms": _ms(alarm, t_fault_ns),
            "remote_resume_ms": _ms(r_res, t_back_ns) if hold is not None else 0.0,
            "operator_resume_ms": _ms(o_res, t_back_ns) if alarm is not None else 0.0,
            "disagree_max_ms": disagreement_ms(op, rem, t_back_ns, end),
            "remote_rss_before_mb": _round(rss0.get("remote")),
            "remote_rss_after_mb": _round(rss1.get("remote")),
            "operator_rss_before_mb": _round(rss0.get("operator")),
            "operator_rss_after_mb": _round(rss1.get("operator")),
        }

    # -- cases --

    def cut(self, duration_s: float) -> dict[str, Any]:
        proxy = self.session.proxy
        assert proxy is not None
        rss0 = self.rss()
        os.kill(proxy.proc.pid, signal.SIGUSR1)
        t0 = time.monotonic_ns()
        time.sleep(duration_s)
        os.kill(proxy.proc.pid, signal.SIGUSR1)
        t1 = time.monotonic_ns()
        # the emulator's own record of the cut (when it acted on the signals), from its
        # stats JSON (rewritten every second); the harness's signal times if it has none
        t0, t1, source = self._proxy_cut(t0, t1)
        row = self._row(f"cut {duration_s:g} s", t0, t1, rss0)
        row["fault_s"] = round((t1 - t0) / NS, 3)
        row["cut_times_from"] = source
        self._settle()
        return row

    def _proxy_cut(self, t0: int, t1: int, wait_s: float = 3.0) -> tuple[int, int, str]:
        path = self.session.files["proxy_stats"]
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError, ValueError, KeyError, IndexError, TypeError):
                last = json.loads(path.read_text())["cut"]["cuts"][-1]
                if last["end_ns"] is not None and abs(last["start_ns"] - t0) < NS:
                    return int(last["start_ns"]), int(last["end_ns"]), "emulator"
            time.sleep(0.1)
        return t0, t1, "harness"

    def kill(self, which: str) -> dict[str, Any]:
        s = self.session
        rss0 = self.rss()
        t0 = time.monotonic_ns()
        if which == "remote":
            s.kill_remote()
            time.sleep(0.5)
            s.start_remote()
        else:
            assert s.operator is not None
            s.operator.proc.kill()
            s.operator.proc.wait()
            s.operator.stop()
            time.sleep(0.5)
            s.operator = ChildProcess(s.operator_argv())
            s._wait_line(s.operator, "teleop-operator: running session")
        t1 = time.monotonic_ns()
        row = self._row(f"kill -9 {which}", t0, t1, rss0)
        row["restart_s"] = round((t1 - t0) / NS, 2)
        if which == "remote":
            # the restarted remote's simulated robot starts at home and moves to the
            # operator's held pose: a rejoin, not a displacement the fault caused
            _, rem = self.probe.samples()
            row["rejoin_mm"] = displacement_mm(rem, t1, time.monotonic_ns())
            row["displacement_mm"] = None
        self._settle()
        return row

    def second_operator(self, hold_s: float = 5.0) -> dict[str, Any]:
        s = self.session
        rss0 = self.rss()
        argv = s.operator_argv()
        # the second one connects straight to the remote, draws the default pattern
        i = argv.index("--config")
        argv = argv[:i] + argv[i + 2 :]
        argv = [a for a in argv if not a.startswith("tcp/") and not a.startswith("udp/")]
        argv = [*_strip_flag(argv, "--connect"), "--connect", f"tcp/{LOOPBACK}:{s.remote_tcp}"]
        argv = _strip_flag(argv, "--listen")
        argv = _strip_flag(argv, "--virtual-ink-csv")
        argv = _strip_flag(argv, "--stats-json")
        t0 = time.monotonic_ns()
        child = ChildProcess(argv)
        try:
            with contextlib.suppress(TimeoutError):
                child.wait_for_line(lambda ln: ln.startswith("teleop-operator: running"), 60)
            time.sleep(hold_s)
        finally:
            stop_child(child, timeout_s=20)
        t1 = time.monotonic_ns()
        row = self._row("second operator", t0, t1, rss0)
        row["fault_s"] = round((t1 - t0) / NS, 1)
        self._settle()
        return row

    def fuzz(
        self, count: int, rate_per_s: float, kinds: Sequence[str] = Fuzzer.KINDS
    ) -> dict[str, Any]:
        rss0 = self.rss()
        b0 = time.monotonic_ns()
        rate0 = self._remote_rate_hz(BASELINE_S)
        missed_before = self.probe.loop_missed(b0, time.monotonic_ns())
        fz = Fuzzer(Keys(SESSION), self.endpoints(), self.seed, self.probe, kinds)
        t0 = time.monotonic_ns()
        try:
            st = fz.run(count, rate_per_s)
        finally:
            fz.close()
        t1 = time.monotonic_ns()
        op, rem = self.probe.samples()
        during = [r for r in rem if t0 <= r[0] <= t1]
        rate_during = len(during) / ((t1 - t0) / NS) if t1 > t0 else float("nan")
        missed_during = self.probe.loop_missed(t0, t1)
        row = self._row(f"fuzz {count} msgs ({'+'.join(kinds)})", t0, t1, rss0)
        row.update(
            fault_s=round(st.wall_s, 1),
            fuzz_sent=st.sent,
            fuzz_rate_per_s=round(st.sent / st.wall_s, 1) if st.wall_s else None,
            fuzz_put_errors=st.errors,
            fuzz_by_kind=dict(st.by_kind),
            remote_rate_before_hz=round(rate0, 1),
            remote_rate_during_hz=round(rate_during, 1),
            # the remote's missed 1 kHz deadlines per second, from its own Status (the
            # watching peer's sample count is the harness's, niced and starved, not the rate)
            remote_missed_per_s_before=_per_s(missed_before, BASELINE_S),
            remote_missed_per_s_during=_per_s(missed_during, (t1 - t0) / NS),
            remote_holds_during=sum(
                1 for a, b in zip(during, during[1:], strict=False) if b[1] and not a[1]
            ),
            remote_holding_total_ms=flagged_ms(rem, t0, t1, True),
            # operator samples are sent disengaged while it is in ALARM
            operator_alarm_total_ms=flagged_ms(op, t0, t1, False),
        )
        # the remote's own hold time during the fuzz (a tripped watchdog is finding 8)
        row["remote_hold_ms"] = _ms(_first(during, t0, lambda r: r[1]), t0)
        self._settle()
        return row

    def _remote_rate_hz(self, window_s: float) -> float:
        time.sleep(window_s)
        _, rem = self.probe.samples()
        t_end = time.monotonic_ns()
        n = sum(1 for r in rem if r[0] >= t_end - window_s * NS)
        return n / window_s

    def soak(self, duration_s: float, every_s: float = 10.0) -> dict[str, Any]:
        t0 = time.monotonic()
        series: list[tuple[float, dict[str, float | None]]] = []
        while time.monotonic() - t0 < duration_s and self.alive():
            series.append((time.monotonic() - t0, self.rss()))
            time.sleep(every_s)
            self.probe.trim(time.monotonic_ns() - 30 * NS)
        series.append((time.monotonic() - t0, self.rss()))
        row: dict[str, Any] = {"case": f"soak {duration_s:g} s", "survived": self.alive()}
        for who in ("remote", "operator"):
            pts = [(t, r[who]) for t, r in series if r[who] is not None]
            after = [(t, v) for t, v in pts if t >= min(SOAK_WARMUP_S, duration_s / 2)]
            row[f"{who}_rss_before_mb"] = _round(pts[0][1]) if pts else None
            row[f"{who}_rss_after_mb"] = _round(pts[-1][1]) if pts else None
            row[f"{who}_growth_mb"] = (
                _round(after[-1][1] - after[0][1]) if len(after) >= 2 else None  # type: ignore[operator]
            )
        row["rss_series"] = [[round(t, 1), r] for t, r in series]
        row["growth_window_s"] = round(series[-1][0] - min(SOAK_WARMUP_S, duration_s / 2), 1)
        return row

    def ink_growth_mb(self, row: dict[str, Any]) -> None:
        """After :meth:`stop`: what the ink records (the remote's real ink, the operator's
        virtual ink: 40 B per point, recorded at 1 kHz while the pen touches the board, kept
        for the session's CSV) took during the growth window, and the growth net of it."""
        window_s = float(row.get("growth_window_s") or 0.0)
        files = {"remote": "remote_ink", "operator": "virtual_ink"}
        for who, name in files.items():
            xy, _ = read_ink_csv(self.session.files[name])
            t = _ink_times(self.session.files[name])
            n = int(np.sum(t >= t.max() - window_s)) if t.size else 0
            ink_mb = n * INK_POINT_BYTES / 2**20
            row[f"{who}_ink_points"] = len(xy)
            row[f"{who}_ink_mb"] = _round(ink_mb, 2)
            growth = row.get(f"{who}_growth_mb")
            row[f"{who}_growth_net_of_ink_mb"] = (
                None if growth is None else _round(float(growth) - ink_mb, 2)
            )


def _strip_flag(argv: list[str], flag: str) -> list[str]:
    out: list[str] = []
    skip = False
    for a in argv:
        if skip:
            skip = False
            continue
        if a == flag:
            skip = True
            continue
        out.append(a)
    return out


def _ink_times(path: Path) -> np.ndarray:
    """The ``t_s`` column of an ink CSV (empty if there is none)."""
    if not path.exists():
        return np.zeros(0)
    with path.open(newline="") as fh:
        return np.array([float(r["t_s"]) for r in csv.DictReader(fh)], dtype=float)


def _per_s(count: float | None, seconds: float) -> float | None:
    return None if count is None or seconds <= 0 else round(count / seconds, 2)


def _round(v: float | None, nd: int = 1) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, nd)


# ---------------------------------------------------------------------------- summary


def metrics_of(rows: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Campaign-level figures the targets are checked against."""

    def vals(key: str, pred: Callable[[dict[str, Any]], bool] = lambda r: True) -> list[float]:
        return [float(r[key]) for r in rows if pred(r) and r.get(key) is not None]

    def worst(xs: list[float]) -> float:
        return max(xs) if xs else float("nan")

    is_cut = lambda r: str(r["case"]).startswith("cut")  # noqa: E731
    # samples with the operator's own tag (mutated, replayed) may move the robot within the
    # workspace and speed bounds: only authentication (docs/security.md) refuses them
    own = lambda r: "mutated" in str(r["case"]) or "replayed" in str(r["case"])  # noqa: E731
    m: dict[str, float] = {
        "cases": float(len(rows)),
        "crashes": float(sum(1 for r in rows if not r.get("survived"))),
        "cut_resume_max_ms": worst(
            vals("remote_resume_ms", is_cut) + vals("operator_resume_ms", is_cut)
        ),
        "cut_disagree_max_ms": worst(vals("disagree_max_ms", is_cut)),
        "cut_hold_max_ms": worst(vals("remote_hold_ms", is_cut)),
        "displacement_max_mm": worst(vals("displacement_mm", lambda r: not own(r))),
        "own_identity_fuzz_displacement_mm": worst(vals("displacement_mm", own)),
        "fuzz_messages": float(sum(vals("fuzz_sent"))),
        "fuzz_missed_per_s_before": worst(vals("remote_missed_per_s_before")),
        "fuzz_missed_per_s_during": worst(vals("remote_missed_per_s_during")),
    }
    for r in rows:
        if str(r["case"]).startswith("soak"):
            m["soak_remote_growth_mb"] = float(r.get("remote_growth_mb") or "nan")
            m["soak_operator_growth_mb"] = float(r.get("operator_growth_mb") or "nan")
            for who in ("remote", "operator"):
                net = r.get(f"{who}_growth_net_of_ink_mb")
                m[f"soak_{who}_growth_net_of_ink_mb"] = float("nan" if net is None else net)
    return m


TABLE_COLUMNS = (
    "case",
    "survived",
    "displacement_mm",
    "remote_hold_ms",
    "operator_alarm_ms",
    "remote_resume_ms",
    "operator_resume_ms",
    "disagree_max_ms",
    "remote_rss_before_mb",
    "remote_rss_after_mb",
    "operator_rss_before_mb",
    "operator_rss_after_mb",
)


def markdown_lines(result: dict[str, Any]) -> list[str]:
    """The campaign as a Markdown table (one row per case) plus the fuzz and soak lines."""
    rows = result.get("rows") or []
    out = [
        "Live, on loopback through the link emulator; the scripted operator holds still, so "
        "any robot displacement is the fault's. Times in ms from the fault (hold, alarm) or "
        "from the link's return / the restarted daemon's readiness (resume); "
        "`disagree` is the longest stretch the operator (running/alarm) and the remote "
        "(following/holding) disagreed after it (`teleop-bench faults`).",
        "",
        "| " + " | ".join(c.replace("_", " ") for c in TABLE_COLUMNS) + " |",
        "|" + "---|" * len(TABLE_COLUMNS),
    ]
    for r in rows:
        cells = ["-" if r.get(c) is None else str(r.get(c)) for c in TABLE_COLUMNS]
        out.append("| " + " | ".join(cells) + " |")
    for r in rows:
        if str(r["case"]).startswith("fuzz"):
            out += [
                "",
                f"Fuzz: {r.get('fuzz_sent')} messages at {r.get('fuzz_rate_per_s')}/s "
                f"({r.get('fuzz_by_kind')}); the remote missed "
                f"{r.get('remote_missed_per_s_before')} deadlines/s before, "
                f"{r.get('remote_missed_per_s_during')}/s during; "
                f"{r.get('remote_holds_during')} holds during.",
            ]
        if str(r["case"]).startswith("soak"):
            out += [
                "",
                f"Soak ({r['case']}, normal drawing): RSS growth after the first minute: "
                f"remote {r.get('remote_growth_mb')} MB, operator "
                f"{r.get('operator_growth_mb')} MB (target ≤ 5 MB each); of which the ink "
                f"records kept for the CSVs: {r.get('remote_ink_mb')} / "
                f"{r.get('operator_ink_mb')} MB; net of them "
                f"{r.get('remote_growth_net_of_ink_mb')} / "
                f"{r.get('operator_growth_net_of_ink_mb')} MB.",
            ]
    return [*out, ""]


# ---------------------------------------------------------------------------- CLI


CASES = ("cuts", "kills", "fuzz", "second", "soak")


def run_campaign(
    out_dir: Path,
    *,
    quick: bool,
    only: Sequence[str],
    cuts_s: Sequence[float],
    fuzz_messages: int,
    fuzz_rate: float,
    soak_s: float,
    fuzz_kinds: str = "split",
    seed: int,
    log: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    # the soak alone: normal drawing (finding 9 was measured while drawing)
    camp = Campaign(out_dir, seed=seed, drawing=tuple(only) == ("soak",))
    camp.start()
    try:
        if "cuts" in only:
            for d in cuts_s:
                rows.append(camp.cut(d))
                log(f"faults: {rows[-1]}")
        if "kills" in only:
            for which in ("remote", "operator"):
                rows.append(camp.kill(which))
                log(f"faults: {rows[-1]}")
        if "second" in only:
            rows.append(camp.second_operator())
            log(f"faults: {rows[-1]}")
        if "fuzz" in only:
            if fuzz_kinds == "split":
                groups: list[tuple[str, ...]] = [("random", "spoofed"), ("mutated", "replayed")]
            else:
                groups = [tuple(k.strip() for k in fuzz_kinds.split(",") if k.strip())]
            for g in groups:
                bad = set(g) - set(Fuzzer.KINDS)
                if bad:
                    raise typer.BadParameter(f"--fuzz-kinds: unknown {sorted(bad)}")
                n = fuzz_messages // len(groups)
                rows.append(camp.fuzz(n, fuzz_rate, g))
                log(f"faults: {rows[-1]}")
        if "soak" in only and soak_s > 0:
            rows.append(camp.soak(soak_s))
    finally:
        camp.stop()
    for r in rows:
        if str(r["case"]).startswith("soak"):
            camp.ink_growth_mb(r)
            log(f"faults: { {k: v for k, v in r.items() if k != 'rss_series'} }")
    return rows


def register(app: typer.Typer) -> None:
    @app.command("faults")
    def faults(
        quick: Annotated[bool, typer.Option(help="cuts up to 10 s, 10^5 fuzz messages")] = False,
        only: Annotated[
            str, typer.Option(help=f"comma-separated cases among {','.join(CASES)}")
        ] = "cuts,kills,second,fuzz",
        cuts: Annotated[
            str | None, typer.Option(help="cut durations in s (default 0.1,1,10,60)")
        ] = None,
        fuzz_messages: Annotated[
            int | None, typer.Option(help="fuzz messages (default 10^6, 10^5 with --quick)")
        ] = None,
        fuzz_rate: Annotated[float, typer.Option(help="fuzz messages per second")] = 10_000.0,
        fuzz_kinds: Annotated[
            str,
            typer.Option(
                help="comma-separated among random,mutated,replayed,spoofed; 'split' runs "
                "outside the operator's identity (random,spoofed) and inside it "
                "(mutated,replayed: the real tag, which only authentication can refuse) apart"
            ),
        ] = "split",
        soak_s: Annotated[
            float, typer.Option(help="soak length with 'soak' in --only (600: finding 9)")
        ] = 600.0,
        seed: Annotated[int, typer.Option(help="seed of the fuzzer and the session")] = 1,
        out_dir: Annotated[
            Path | None, typer.Option(help="the session's files (default: a temporary dir)")
        ] = None,
        json_out: Annotated[Path | None, typer.Option("--json", help="result JSON")] = None,
        md_out: Annotated[Path | None, typer.Option("--md", help="result Markdown")] = None,
    ) -> None:
        """Link cuts, daemon kills, a second operator and live fuzzing against running
        daemons on loopback; per case survived, displacement, hold/resume times, RSS."""
        import tempfile

        started = _dt.datetime.now(_dt.UTC)
        chosen = tuple(c.strip() for c in only.split(",") if c.strip())
        for c in chosen:
            if c not in CASES:
                raise typer.BadParameter(f"--only: unknown case {c!r} (known: {', '.join(CASES)})")
        cuts_s = (
            tuple(float(x) for x in cuts.split(","))
            if cuts
            else (QUICK_CUTS_S if quick else CUTS_S)
        )
        n = fuzz_messages if fuzz_messages is not None else (100_000 if quick else 1_000_000)
        with contextlib.ExitStack() as stack:
            if out_dir is None:
                out_dir = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="faults-")))
            rows = run_campaign(
                out_dir,
                quick=quick,
                only=chosen,
                cuts_s=cuts_s,
                fuzz_messages=n,
                fuzz_rate=fuzz_rate,
                fuzz_kinds=fuzz_kinds,
                soak_s=soak_s,
                seed=seed,
            )
        result = make_result(
            "faults",
            quick=quick,
            params={
                "only": list(chosen),
                "cuts_s": list(cuts_s),
                "fuzz_messages": n,
                "fuzz_rate_per_s": fuzz_rate,
                "fuzz_kinds": fuzz_kinds,
                "soak_s": soak_s if "soak" in chosen else 0.0,
                "seed": seed,
            },
            metrics=metrics_of(rows),
            rows=rows,
            started_at=started,
        )
        write_json(result, json_out)
        if md_out is not None:
            md_out.parent.mkdir(parents=True, exist_ok=True)
            md_out.write_text("## Faults\n\n" + "\n".join(markdown_lines(result)))
        print_metrics(result)
