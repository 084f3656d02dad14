"""``teleop-bench faults``: the fault and fuzz campaign against running daemons (issue 12,
build 7): live, on loopback, through the link emulator (:class:`bench.live.LiveSession`), or
through a TLS ``teleop-router`` for the router restarts.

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
  well-formed messages under a foreign identity (a foreign operator or remote instance, one in
  three claiming the other role on its key; forged ``SessionStart``/``SessionStop``, snapshot
  queries), and implausible ones under the operator's own identity (its tag, sequence numbers
  just ahead of its own: positions outside the workspace, jumps, absurd forces and
  velocities, far twin objects). ``--fuzz-messages`` in total (10⁶, 10⁵ with ``--quick``;
  the unit tests run none) at up to ``--fuzz-rate`` per second, outside the operator's
  identity and inside it in two halves: outside it the robot must not move at all; inside it
  (only authentication refuses the operator's own tag, docs/security.md) it must stay inside
  the workspace and the command's speed limit (the end effector's speed over 20 and 100 ms,
  the remote's fastest command). The remote's missed deadlines during the fuzz are reported
  beside those before it (finding 8).
* ``second-operator``: another ``teleop-operator`` joins the same session for a few seconds.
* ``router``: both daemons TLS clients of a ``teleop-router`` (:class:`RouterSession`, no
  emulator), the router SIGKILLed and a new one started on its port ``--router-down-s``
  later, each in a session of its own. Hold, resume and the outage come from the daemons'
  own records (nothing can watch a router client while its router is dead).

The scripted operator holds its device still at one point above a board that stands still
(a two-row CSV path, engaged; the scene's board motion switched off), so the robot should
not move at all: any displacement is the fault's. A case starts once the robot has reached
that point.

The observer is a second extra Zenoh peer connected straight to both daemons (the operator
listens on one more loopback port for it): it sees the operator's samples (``engaged`` is
false while the operator is in ALARM) and the remote's (``holding``), each at its sender's
send time: on one host that is ``CLOCK_MONOTONIC``, the clock the cut times are taken on,
and unlike the arrival time here it does not depend on the niced harness being scheduled.

``soak`` (finding 9): a session of its own in which the operator draws squares (normal
drawing) for ``--soak-s`` while each daemon's RSS (and the remote's stage process's) is
sampled every 10 s; growth and slope after the first minute and the RSS at each minute are
reported (target ≤ 5 MB per daemon). Run it once, niced:
``nice -n 10 teleop-bench faults --only soak --soak-s 600``.

Each session's files, with every child's stdout and stderr, are kept under ``--out-dir``
(``emulator/``, ``router-<d>s/``, ``soak/``).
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
import shutil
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
from shared.config import ZenohConfig, read_security_file, validate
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
STILL_WAIT_S = 30.0  # at the start: the robot reaches the held point within this
# ... and then stays this close to its mean position for a second: two 5 µm position
# quanta. A robot holding still reads 0 µm; at 0.2 mm a case could start while it still
# crept onto the point, and the creep read as the fault's displacement (25 µm, 1 s cut)
STILL_SPREAD_M = 0.00001
RESUME_WAIT_S = 20.0  # a recovery slower than this is reported as not resumed
SOAK_WARMUP_S = 60.0  # RSS growth of the soak counted after this (imports, caches, buffers)
SESSION = "faults"
PLAUSIBLE_SEND_NS = 30 * NS  # a sample whose send time is further off is not the daemons'
INK_POINT_BYTES = 40  # t, x, y, force (float64) and seq (int64) per recorded ink point
BASELINE_S = 10.0  # the remote's missed deadlines are counted this long before a fuzz
# the fuzz groups: outside the operator's identity (must never move the robot) and inside it
# (its real tag: only authentication refuses them, docs/security.md; the robot must stay
# inside the workspace and the command's speed limit)
FOREIGN_KINDS: tuple[str, ...] = ("random", "spoofed")
OWN_KINDS: tuple[str, ...] = ("mutated", "replayed", "implausible")
SPEED_MIN_DT_NS = 20 * MS  # the end effector's speed from positions at least this far apart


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


def child_pids(pid: int) -> list[int]:
    """Every descendant of ``pid`` (``/proc/PID/task/*/children``), depth first."""
    out: list[int] = []
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return out
    for task in tasks:
        try:
            kids = [int(k) for k in (task / "children").read_text().split()]
        except (OSError, ValueError):
            continue
        for k in kids:
            out += [k, *child_pids(k)]
    return out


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

    def __init__(
        self,
        keys: Keys,
        connect: Sequence[str],
        zenoh: ZenohConfig | None = None,
        key_expr: str | None = None,
    ) -> None:
        from shared.zenoh_transport import ZenohTransport

        self.keys = keys
        self._lock = threading.Lock()
        # (arrival ns, engaged) / (arrival ns, holding, x, y, z)
        self.op: list[tuple[int, bool]] = []
        self.rem: list[tuple[int, bool, float, float, float]] = []
        # (arrival ns, values) of the remote's Status messages (loop_missed is cumulative)
        self.rem_status: list[tuple[int, dict[str, float]]] = []
        self.reopens = 0  # new sessions the harness opened (router restarts, lost sessions)
        self.captured: dict[str, collections.deque[bytes]] = collections.defaultdict(
            lambda: collections.deque(maxlen=self.CAPTURE)
        )
        zcfg = zenoh or ZenohConfig(mode="peer", connect=tuple(connect))
        self.key_expr = key_expr or keys.everything
        self.transport = ZenohTransport(zcfg)
        self._sub = self.transport.subscribe(self.key_expr, self._on)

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

    def status_max(self, key: str, start_ns: int, end_ns: int) -> float | None:
        """The largest value of ``key`` in the remote's Status messages that arrived in
        [start, end] and the one after (each covers the period before it); None without."""
        with self._lock:
            pts = [(t, v[key]) for t, v in self.rem_status if key in v]
        vals = [x for t, x in pts if start_ns <= t <= end_ns]
        later = [x for t, x in pts if t > end_ns]
        if later:
            vals.append(later[0])
        return max(vals) if vals else None

    def samples(self) -> tuple[list[tuple[int, bool]], list[tuple[int, bool, float, float, float]]]:
        with self._lock:
            return list(self.op), list(self.rem)

    def trim(self, keep_after_ns: int) -> None:
        """Forget samples older than ``keep_after_ns`` (bounded memory over a long run)."""
        with self._lock:
            self.op = [s for s in self.op if s[0] >= keep_after_ns]
            self.rem = [s for s in self.rem if s[0] >= keep_after_ns]

    def reopen(self, zenoh: ZenohConfig) -> None:
        """A new session (its router was restarted), keeping what was seen so far."""
        from shared.zenoh_transport import ZenohTransport

        with contextlib.suppress(Exception):
            self.transport.close()
        self.transport = ZenohTransport(zenoh)
        self._sub = self.transport.subscribe(self.key_expr, self._on)

    def last_remote_ns(self) -> int | None:
        with self._lock:
            return self.rem[-1][0] if self.rem else None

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


def held_and_resume_mm(
    rem: Sequence[tuple[int, bool, float, float, float]],
    fault_ns: int,
    resume_ns: int | None,
    end_ns: int,
) -> tuple[float | None, float | None]:
    """For a fault the remote held through: how far the robot moved from the fault until
    it resumed (it must not: :func:`displacement_mm`), and how far it moved from the resume
    to ``end_ns`` (following again, without a jump: for a still operator the IK's re-solve,
    a few 5 µm quanta). Without a resume (a fuzz case, no hold) the whole window is the
    displacement and there is no resume figure."""
    if resume_ns is None or not fault_ns < resume_ns < end_ns:
        return displacement_mm(rem, fault_ns, end_ns), None
    # from where it was held (its mean position while held), beyond its spread then
    deviation = displacement_from_before_mm(rem, resume_ns, end_ns, resume_ns - fault_ns)
    if deviation is None:
        return displacement_mm(rem, fault_ns, end_ns), None
    return displacement_mm(rem, fault_ns, resume_ns - 1), deviation


def displacement_from_before_mm(
    rem: Sequence[tuple[int, bool, float, float, float]],
    start_ns: int,
    end_ns: int,
    before_ns: int = NS // 2,
) -> float | None:
    """How far the end effector was during [start, end] from where it was before ``start``
    (its mean position over ``before_ns``), beyond its spread around that mean then: for a
    fault during which the watching peer sees nothing (the router restart), so that the
    first sample seen after it is no reference. None without samples on either side."""
    ref = np.array([r[2:] for r in rem if start_ns - before_ns <= r[0] < start_ns], dtype=float)
    pts = np.array([r[2:] for r in rem if start_ns <= r[0] <= end_ns], dtype=float)
    if len(ref) == 0 or len(pts) == 0:
        return None
    centre = ref.mean(axis=0)
    noise = float(np.max(np.linalg.norm(ref - centre, axis=1)))
    during = float(np.max(np.linalg.norm(pts - centre, axis=1)))
    return round(max(0.0, during - noise) * 1000.0, 3)


def ee_speed_max_m_s(
    rem: Sequence[tuple[int, bool, float, float, float]],
    start_ns: int,
    end_ns: int,
    min_dt_ns: int = SPEED_MIN_DT_NS,
) -> float | None:
    """The end effector's fastest speed in [start, end]: from each sample to the first one at
    least ``min_dt_ns`` later (position noise over 1 ms steps would read as speed)."""
    win = [r for r in rem if start_ns <= r[0] <= end_ns]
    if len(win) < 2:
        return None
    t = np.array([r[0] for r in win], dtype=np.int64)
    p = np.array([r[2:] for r in win], dtype=float)
    j = np.searchsorted(t, t + min_dt_ns)
    i = np.nonzero(j < len(t))[0]
    if len(i) == 0:
        return None
    j = j[i]
    v = np.linalg.norm(p[j] - p[i], axis=1) / ((t[j] - t[i]) / NS)
    return round(float(v.max()), 4)


def outside_workspace(
    rem: Sequence[tuple[int, bool, float, float, float]],
    start_ns: int,
    end_ns: int,
    lo: Sequence[float],
    hi: Sequence[float],
) -> int:
    """Samples in [start, end] whose end effector lies outside the box [lo, hi]."""
    return sum(
        1
        for r in rem
        if start_ns <= r[0] <= end_ns
        and not all(a <= x <= b for a, x, b in zip(lo, r[2:], hi, strict=True))
    )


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

    KINDS = ("random", "mutated", "replayed", "spoofed", "implausible")
    FRESH_S = 0.2  # implausible operator samples are remade at most this often ...
    FRESH_N = 200  # ... this many at a time (~40 µs each), once as many were sent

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
        """Well-formed messages under a foreign identity; one in three claims the other
        role on this key (a remote sample on the operator's kinematic key, an operator's
        SessionStart on the remote's control key, ...)."""
        rng, k = self.rng, self.keys
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        pos = (rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(0.0, 0.5))
        q = (0.0, 0.0, 0.0, 1.0)
        tag = rng.randrange(1 << 16)
        # now, far ahead, or 1000 s back (at least 0: on a machine up for less than that
        # the send time went negative and the fuzzer died on its own encoder)
        now = max(0, time.monotonic_ns() + rng.choice((0, 0, 10**15, -(10**12))))
        cross = rng.random() < 1 / 3
        operator_key = key in (k.operator_kinematics, k.device_state)
        if operator_key != cross and key in (
            k.operator_kinematics,
            k.device_state,
            k.remote_kinematics,
        ):
            return encode_operator(
                OperatorSample(
                    tag, self._seq, now, pos, q, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1, True
                )
            )
        if key in (k.operator_kinematics, k.device_state, k.remote_kinematics):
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
            role = "operator" if (key == k.operator_control) != cross else "remote"
            choice = rng.randrange(3)
            if choice == 0:
                return encode_message(SessionStart(SESSION, role, rng.randrange(1 << 62)))
            if choice == 1:
                return encode_message(SessionStop(SESSION, role, "fuzz", rng.randrange(1 << 62)))
            return encode_message(Heartbeat(role, self._seq, now, "running"))
        return encode_message(SnapshotRequest(None))

    def _implausible(self, key: str) -> bytes:
        """The operator's own identity (its tag, sequence numbers and send times just ahead
        of its latest sample) carrying what physics rules out: a position outside the
        workspace, a jump no hand makes in the time claimed, an absurd force or velocity,
        twin objects far away. Off the operator's kinematic key: a mutated message."""
        k = self.keys
        seen = self.probe.captured.get(k.operator_kinematics)
        if key != k.operator_kinematics or not seen:
            return self._mutated(key)
        try:
            base = decode_operator(seen[-1])
        except Exception:
            return self._mutated(key)
        rng = self.rng
        ahead = rng.randrange(1, 2000)
        p = base.ee_position_m
        variant = rng.randrange(5)
        pos, vel, force, objs = p, base.ee_velocity_m_s, base.predicted_force_n, base.objects
        if variant == 0:  # outside the workspace box
            far = [
                rng.choice((-1.0, 1.0)) * rng.uniform(2.0, 40.0) for _ in range(3)
            ]  # the wire takes ±41.9 m
            pos = (far[0], far[1], far[2])
        elif variant == 1:  # inside it, but 0.2-1 m away from a millisecond ago
            d = rng.uniform(0.2, 1.0)
            pos = (p[0] + rng.choice((-d, d)), p[1], p[2])
        elif variant == 2:  # an absurd force
            force = (rng.uniform(-1e6, 1e6), rng.uniform(-1e6, 1e6), 1e6)
        elif variant == 3:  # an absurd velocity, a few cm off
            pos = (p[0] + 0.03, p[1] - 0.03, p[2])
            vel = (1e3, -1e3, 1e3)
        else:  # the twin's objects far away
            objs = tuple(
                ObjectState(o.object_id, o.version, (5.0, -5.0, 3.0), o.orientation_xyzw)
                for o in base.objects
            )
        return encode_operator(
            OperatorSample(
                base.session_tag,
                (base.seq + ahead) % 0xFFFFFFFF,  # 0xFFFFFFFF is no sequence number
                base.send_ns + ahead * MS,
                pos,
                base.ee_orientation_xyzw,
                vel,
                force,
                base.buttons,
                True,
                objs,
            )
        )

    def message(self) -> tuple[str, bytes, str]:
        key = self.rng.choice(self.pub_keys)
        kind = self.rng.choice(self.kinds)
        if kind == "implausible" and self.rng.random() < 0.5:
            key = self.keys.operator_kinematics  # where physics is the only gate left
        if kind == "random":
            data = self._random()
        elif kind == "mutated":
            data = self._mutated(key)
        elif kind == "replayed":
            data = self._replayed(key)
        elif kind == "implausible":
            data = self._implausible(key)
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
        byte; a few snapshot queries with garbage payloads ride along (1 in 1000). An
        implausible operator sample is drawn instead from a small set remade every
        ``FRESH_S`` from the operator's latest sample (made in advance, its sequence
        numbers would soon be behind the operator's and be refused as old), and only once
        as many were sent: remade by the clock alone, they took most of a starved harness's
        CPU (3 % of a core at load 10) and the fuzz crawled."""
        pool = self.pool(min(pool_size, count))
        rng = self.rng
        t0 = time.monotonic()
        batch_s = 0.005
        per_batch = max(1, round(rate_per_s * batch_s))
        st = self.stats
        next_t = t0
        op_key = self.keys.operator_kinematics
        fresh: list[bytes] = []
        fresh_t = -math.inf
        fresh_sent = 0
        while st.sent < count and not (stop is not None and stop.is_set()):
            for _ in range(min(per_batch, count - st.sent)):
                key, data, kind = pool[rng.randrange(len(pool))]
                if kind == "implausible" and key == op_key:
                    if not fresh or (
                        fresh_sent >= self.FRESH_N and time.monotonic() - fresh_t > self.FRESH_S
                    ):
                        fresh = [self._implausible(op_key) for _ in range(self.FRESH_N)]
                        fresh_t, fresh_sent = time.monotonic(), 0
                    data = fresh[rng.randrange(len(fresh))]
                    fresh_sent += 1
                elif data and rng.random() < 0.25:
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


# ---------------------------------------------------------------------------- the router


class RouterSession(LiveSession):
    """The live session through ``teleop-router`` with TLS, mutual authentication and the
    access control (``LiveOptions(tls=True, direct=True)``): both daemons are clients of the
    router, as deployed (docs/security.md), and no emulator sits in between (the router's
    death is the fault). A ``viewer`` certificate is made beside the roles' for the watching
    peer, itself a client of the router: a zenoh client accepts no connection, so nothing can
    watch a daemon but through its router, and while the router is down nobody sees the
    daemons. The remote's hold time then comes from its own record (``watchdog.last_hold_ns``
    in its stats JSON), which :meth:`stop` keeps by stopping the remote first."""

    def make_certificates(self) -> None:
        from shared.certs import make_deployment, parse_roles

        certs = self.files["certs"]
        if certs.exists():
            shutil.rmtree(certs)
        make_deployment(certs, parse_roles("operator,remote,router,viewer"), days=1)

    def viewer_config(self) -> ZenohConfig:
        """The watching peer's settings: a viewer client of the router (subscribe only)."""
        return validate(
            ZenohConfig,
            {
                "mode": "client",
                "connect": (f"tls/{LOOPBACK}:{self.router_tls}",),
                "security": read_security_file(self.security_file("viewer")),
            },
        )

    def restart_router(self) -> int:
        """Start a new router on the same port (after :meth:`kill_router`); the CLOCK_MONOTONIC
        time it was listening (its ready file's mtime, not when the niced harness saw it)."""
        self.files["router_ready"].unlink(missing_ok=True)
        self.start_router()
        return _mtime_monotonic_ns(self.files["router_ready"])

    def kill_router(self) -> int:
        """SIGKILL the router; the CLOCK_MONOTONIC time just before the signal (so times from
        it are never short for the harness being descheduled after the kill)."""
        assert self.router is not None
        t = time.monotonic_ns()
        self.router.proc.kill()
        self.router.proc.wait()
        self.router.stop()
        return t

    def stop(self) -> None:
        """The remote first (SIGINT, waited for): its stats then record the fault's hold, not
        the one the operator's shutdown would cause; then the rest."""
        if self.remote is not None and self.remote.proc.poll() is None:
            self.remote.proc.send_signal(signal.SIGINT)
            self._interrupted.add(self.remote.proc.pid)
            stop_child(self.remote, interrupted=True)
        super().stop()


def _mtime_monotonic_ns(path: Path) -> int:
    """A file's modification time on CLOCK_MONOTONIC (mtime is CLOCK_REALTIME)."""
    offset = time.time_ns() - time.monotonic_ns()
    return path.stat().st_mtime_ns - offset


# ---------------------------------------------------------------------------- the campaign


@dataclass
class Campaign:
    """One live session with its observer; runs fault cases one after another."""

    out_dir: Path
    seed: int = 1
    duration_s: float = 3600.0
    drawing: bool = False  # the operator draws squares instead of holding still (the soak)
    router: bool = False  # through teleop-router (TLS, both daemons its clients), no emulator
    session: LiveSession = field(init=False)
    probe: Probe = field(init=False)
    operator_listen: int = field(init=False)
    # whether the robot was at rest (STILL_SPREAD_M) when the current case began (None: drawing)
    _started_still: bool | None = field(init=False, default=None)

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
        self._router_faults: list[tuple[dict[str, Any], int, int]] = []
        if self.router:
            opts = LiveOptions(
                session=SESSION,
                seed=self.seed,
                duration_s=self.duration_s,
                board=None if self.drawing else still_board,
                csv_path=str(csv),
                tls=True,
                direct=True,
            )
            self.session = RouterSession(opts, self.out_dir)
            return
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
        if isinstance(self.session, RouterSession):
            # the kinematics only: through the TLS router the niced harness, given a tenth of
            # a core beside the real-time daemons and router, fell behind with every key
            keys = Keys(SESSION)
            kin = f"{keys.prefix}/kin/*"
            self.probe = Probe(keys, (), zenoh=self.session.viewer_config(), key_expr=kin)
        else:
            self.probe = Probe(Keys(SESSION), self.endpoints())
        self._wait_steady(RESUME_WAIT_S * 3)
        if not self.drawing:
            self._started_still = self._wait_still(STILL_WAIT_S)

    def _wait_still(self, timeout_s: float, window_s: float = 1.0) -> bool:
        """Until the robot has reached the held point: its end effector within
        ``STILL_SPREAD_M`` for ``window_s`` (from home it moves there at the command's speed
        limit, and a fault case must not start while it still does)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            _, rem = self.probe.samples()
            since = time.monotonic_ns() - int(window_s * NS)
            pts = np.array([r[2:] for r in rem if r[0] >= since], dtype=float)
            full = len(pts) > 100 and rem[0][0] < since
            if (
                full
                and float(np.max(np.linalg.norm(pts - pts.mean(axis=0), axis=1))) < STILL_SPREAD_M
            ):
                return True
            time.sleep(0.1)
        return False

    def endpoints(self) -> list[str]:
        return [
            f"tcp/{LOOPBACK}:{self.session.remote_tcp}",
            f"tcp/{LOOPBACK}:{self.operator_listen}",
        ]

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self.probe.close()
        try:
            self.session.stop()
        finally:
            self.save_logs()

    def save_logs(self) -> None:
        """Each child's stderr and stdout into ``<out>/<name>.stderr.log`` / ``.stdout.log``
        (why one died, if one did; the router's link changes)."""
        s = self.session
        for name, child in (
            ("remote", s.remote),
            ("operator", s.operator),
            ("proxy", s.proxy),
            ("router", s.router),
        ):
            if child is not None:
                (self.out_dir / f"{name}.stderr.log").write_text(
                    "\n".join(child.stderr_lines) + "\n"
                )
                (self.out_dir / f"{name}.stdout.log").write_text("\n".join(child.lines) + "\n")

    def died(self) -> dict[str, str]:
        """The last stderr lines of each daemon that is no longer running."""
        s = self.session
        out = {}
        for name, child in (("remote", s.remote), ("operator", s.operator)):
            if child is not None and child.proc.poll() is not None:
                out[name] = f"exit {child.proc.returncode}: " + " | ".join(child.stderr_lines[-8:])
        return out

    def pids(self) -> dict[str, int | None]:
        s = self.session
        return {
            "remote": s.remote.proc.pid if s.remote and s.remote.proc.poll() is None else None,
            "operator": s.operator.proc.pid
            if s.operator and s.operator.proc.poll() is None
            else None,
        }

    def rss(self) -> dict[str, float | None]:
        """Each daemon's RSS in MB, and the remote's stage process (its child: the command
        pipeline and the simulated robot) as ``stage``."""
        out = {k: (rss_mb(p) if p else None) for k, p in self.pids().items()}
        remote = self.pids()["remote"]
        kids = child_pids(remote) if remote else []
        stage = [v for v in (rss_mb(k) for k in kids) if v is not None]
        out["stage"] = sum(stage) if stage else None
        router = self.session.router
        if router is not None:
            out["router"] = rss_mb(router.proc.pid) if router.proc.poll() is None else None
        return out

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
        if not self.drawing:
            # the next case starts from a robot at rest (its row says whether it was)
            self._started_still = self._wait_still(STILL_WAIT_S)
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
        moved, deviation = held_and_resume_mm(
            rem, t_fault_ns, None if case.startswith("fuzz") else r_res, end
        )
        return {
            "case": case,
            "survived": self.alive(),
            **({"died": died} if (died := self.died()) else {}),
            "displacement_mm": moved,
            "resume_deviation_mm": deviation,
            "started_still": self._started_still,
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

    def router_restart(self, down_s: float) -> dict[str, Any]:
        """SIGKILL the router, ``down_s`` later a new one on its port (a :class:`Campaign`
        with ``router=True``). Resume: from the new router listening to the remote's first
        sample no longer holding and the operator's first engaged one; the watching peer
        reconnects at once, and ``*_first_seen_ms`` say when it saw each daemon again (a
        resume equal to it is an upper bound: the daemon may have resumed unseen)."""
        s = self.session
        if not isinstance(s, RouterSession):
            raise TypeError("router_restart needs a Campaign with router=True")
        self._fresh_probe(s)
        rss0 = self.rss()
        t0 = s.kill_router()
        time.sleep(down_s)
        t_back = s.restart_router()
        self.probe.reopen(s.viewer_config())
        t_probe = time.monotonic_ns()
        self._wait_steady(RESUME_WAIT_S)
        end = time.monotonic_ns()
        op, rem = self.probe.samples()
        r_res = _first(rem, t_back, lambda r: not r[1])
        o_res = _first(op, t_back, lambda r: r[1])
        rss1 = self.rss()
        row: dict[str, Any] = {
            "case": f"router restart ({down_s:g} s down)",
            "survived": self.alive(),
            **({"died": died} if (died := self.died()) else {}),
            "displacement_mm": displacement_from_before_mm(rem, t0, end),
            "remote_hold_ms": None,  # the remote's own record, read once it stopped
            "operator_alarm_ms": None,  # unseen: the operator's only way out is the router
            "remote_resume_ms": _ms(r_res, t_back),
            "operator_resume_ms": _ms(o_res, t_back),
            "disagree_max_ms": disagreement_ms(op, rem, max(t_back, t_probe), end),
            "remote_rss_before_mb": _round(rss0.get("remote")),
            "remote_rss_after_mb": _round(rss1.get("remote")),
            "operator_rss_before_mb": _round(rss0.get("operator")),
            "operator_rss_after_mb": _round(rss1.get("operator")),
            "router_rss_before_mb": _round(rss0.get("router")),
            "router_rss_after_mb": _round(rss1.get("router")),
            "fault_s": round((t_back - t0) / NS, 3),
            "router_down_s": down_s,
            "probe_connected_ms": _ms(t_probe, t_back),
            "probe_reopens": self.probe.reopens,
            "remote_first_seen_ms": _ms(_first(rem, t_back, lambda r: True), t_back),
            "operator_first_seen_ms": _ms(_first(op, t_back, lambda r: True), t_back),
        }
        self._router_faults.append((row, t0, t_back))
        return row

    def _fresh_probe(self, s: RouterSession, timeout_s: float = 20.0) -> None:
        """The watching peer sees the remote now (its reference before the fault): if it
        has seen nothing for a second (its session closed under load), a new one."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            last = self.probe.last_remote_ns()
            if last is not None and time.monotonic_ns() - last < NS:
                time.sleep(0.6)  # half a second of reference at least
                return
            self.probe.reopen(s.viewer_config())
            self.probe.reopens += 1
            time.sleep(1.0)

    def finish_router_rows(self) -> None:
        """After :meth:`stop`: each router restart's times from the daemons' own records
        (CLOCK_MONOTONIC, the clock of the kill and of the new router's ready file), which
        unlike the watching peer see the outage itself:

        * ``remote_hold_ms``: the remote's last watchdog hold (its stats), if inside the
          outage; ``remote_link_back_ms``: the first operator sample it received after the
          outage, from the new router listening (its arrival log; negative: before the new
          router wrote its ready file); ``remote_resume_ms``: the first one it released to the robot not held (its
          loop-B release log: the robot follows again);
        * ``operator_resume_ms``: the first remote sample the operator received after the
          outage (its arrival log; its ALARM ends in that tick);
        * ``*_gap_ms``: each daemon's silence: last arrival before the kill to the first
          after it; ``*_outage_ms``: from the kill to the remote following again / the
          operator's first remote sample (the new router listens some time before it writes
          its ready file, so the resume after it can be negative; the outage bounds it).

        The watching peer's figures stay beside them as ``*_seen_ms``."""
        if not self._router_faults:
            return
        rem = _read_json_or_none(self.session.files["remote_stats"]) or {}
        ops = _read_json_or_none(self.session.files["operator_stats"]) or {}
        wd = rem.get("watchdog") or {}
        last = wd.get("last_hold_ns")
        rem_arr = _arrival_ns(rem)
        op_arr = _arrival_ns(ops)
        released = np.asarray(rem.get("loop_b_released") or [], dtype=np.int64).reshape(-1, 5)
        for row, t0, t_back in self._router_faults:
            inside = isinstance(last, int) and t0 <= last <= t_back + RESUME_WAIT_S * NS
            row["remote_hold_ms"] = _ms(last, t0) if inside else None
            row["remote_watchdog_trips"] = wd.get("trips")
            row["operator_alarms"] = (ops.get("counters") or {}).get("alarms")
            row["remote_resume_seen_ms"] = row.get("remote_resume_ms")
            row["operator_resume_seen_ms"] = row.get("operator_resume_ms")
            r_last, r_back = _outage(rem_arr, t0)
            o_last, o_back = _outage(op_arr, t0)
            row["remote_last_before_ms"] = _ms(r_last, t0)
            row["remote_link_back_ms"] = _ms(r_back, t_back)
            follow = released[(released[:, 3] >= (r_back or t_back)) & (released[:, 4] == 0), 3]
            row["remote_resume_ms"] = _ms(int(follow.min()), t_back) if len(follow) else None
            row["operator_last_before_ms"] = _ms(o_last, t0)
            row["operator_resume_ms"] = _ms(o_back, t_back)
            # the whole outage, from the kill: an upper bound of the resume after the new
            # router listened, whenever that was (its ready file comes later than that)
            row["remote_outage_ms"] = _ms(int(follow.min()), t0) if len(follow) else None
            row["operator_outage_ms"] = _ms(o_back, t0)
            row["remote_gap_ms"] = None if None in (r_last, r_back) else _ms(r_back, r_last or 0)
            row["operator_gap_ms"] = None if None in (o_last, o_back) else _ms(o_back, o_last or 0)
            row["resume_times_from"] = "daemons' records"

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
        # where the robot went and how fast, against the remote's bounds (its defaults,
        # which the live session keeps): the command's rate limit, the plausibility box
        from remote_daemon.config import RemoteConfig

        box = RemoteConfig.model_fields["plausibility"].default
        end = time.monotonic_ns()
        tool = self.probe.status_max("tool_speed_max_m_s", t0, end)
        row.update(
            # the robot's own: its tool over 20 ms on its measurement times (Status)
            tool_speed_max_m_s=None if tool is None else round(tool, 4),
            # on the remote's key: the samples' poses on their send stamps, the fuzzer's own
            # forged remote samples (mutated, replayed under the remote's tag) among them, so
            # this reads faster than the robot moved (0.42 vs 0.245 m/s in one run)
            ee_speed_max_m_s=ee_speed_max_m_s(rem, t0, end),
            ee_speed_max_100ms_m_s=ee_speed_max_m_s(rem, t0, end, 100 * MS),
            ee_speed_limit_m_s=RemoteConfig.model_fields["max_speed_m_s"].default,
            ee_outside_workspace=outside_workspace(
                rem, t0, end, box.workspace_min_m, box.workspace_max_m
            ),
        )
        self._settle()
        return row

    def _remote_rate_hz(self, window_s: float) -> float:
        time.sleep(window_s)
        _, rem = self.probe.samples()
        t_end = time.monotonic_ns()
        n = sum(1 for r in rem if r[0] >= t_end - window_s * NS)
        return n / window_s

    def soak(self, duration_s: float, every_s: float = 10.0) -> dict[str, Any]:
        """The session undisturbed for ``duration_s``, each daemon's RSS every ``every_s``;
        growth and least-squares slope from the end of the warm-up (the first minute) on,
        and the RSS at each whole minute."""
        t0 = time.monotonic()
        series: list[tuple[float, dict[str, float | None]]] = []
        while time.monotonic() - t0 < duration_s and self.alive():
            series.append((time.monotonic() - t0, self.rss()))
            time.sleep(max(0.0, every_s - (time.monotonic() - t0) % every_s))
            self.probe.trim(time.monotonic_ns() - 30 * NS)
        series.append((time.monotonic() - t0, self.rss()))
        warm = min(SOAK_WARMUP_S, duration_s / 2)
        row: dict[str, Any] = {"case": f"soak {duration_s:g} s", "survived": self.alive()}
        if died := self.died():
            row["died"] = died
        for who in ("remote", "operator", "stage"):
            pts = [(t, float(v)) for t, r in series if (v := r.get(who)) is not None]
            row.update(soak_growth(pts, warm, who))
        row["rss_series"] = [[round(t, 1), r] for t, r in series]
        row["growth_window_s"] = round(series[-1][0] - warm, 1)
        return row

    def ink_growth_mb(self, row: dict[str, Any]) -> None:
        """After :meth:`stop`: how much ink each daemon recorded during the growth window
        (the remote's real ink, the operator's virtual ink: 40 B per point at 1 kHz while the
        pen touches the board), whether its record keeps it in memory (a
        :class:`shared.ink.InkStore` spills it to disk), and the growth net of what it kept."""
        window_s = float(row.get("growth_window_s") or 0.0)
        files = {"remote": "remote_ink", "operator": "virtual_ink"}
        for who, name in files.items():
            xy, _ = read_ink_csv(self.session.files[name])
            t = _ink_times(self.session.files[name])
            n = int(np.sum(t >= t.max() - window_s)) if t.size else 0
            ink_mb = n * INK_POINT_BYTES / 2**20
            in_memory = not ink_is_spilled(who)
            row[f"{who}_ink_points"] = len(xy)
            row[f"{who}_ink_mb"] = _round(ink_mb, 2)
            row[f"{who}_ink_in_memory"] = in_memory
            growth = row.get(f"{who}_growth_mb")
            kept = ink_mb if in_memory else 0.0
            row[f"{who}_growth_net_of_ink_mb"] = (
                None if growth is None else _round(float(growth) - kept, 2)
            )


def ink_is_spilled(who: str) -> bool:
    """Whether the daemon's ink record (the class its core makes) is a memory-bounded
    :class:`shared.ink.InkStore`."""
    from shared.ink import InkStore

    if who == "remote":
        from remote_daemon.ink import InkRecorder

        return issubclass(InkRecorder, InkStore)
    from operator_daemon.ink import VirtualInk

    return issubclass(VirtualInk, InkStore)


def soak_growth(
    pts: Sequence[tuple[float, float]], warmup_s: float, who: str
) -> dict[str, float | list[float | None] | None]:
    """RSS figures of one daemon from ``(t_s, rss_mb)`` samples: first and last, growth
    and slope (MB/min, least squares) after ``warmup_s``, and the RSS at each whole minute
    (the sample nearest to it, None where there is none within 15 s)."""
    after = [(t, v) for t, v in pts if t >= warmup_s]
    slope = None
    if len(after) >= 2:
        ts = np.array([t for t, _ in after]) / 60.0
        vs = np.array([v for _, v in after])
        slope = float(np.polyfit(ts, vs, 1)[0]) if np.ptp(ts) > 0 else None
    minutes: list[float | None] = []
    if pts:
        for m in range(int(pts[-1][0] // 60) + 1):
            t_near, v_near = min(pts, key=lambda p: abs(p[0] - 60 * m))
            minutes.append(_round(v_near) if abs(t_near - 60 * m) <= 15 else None)
    return {
        f"{who}_rss_before_mb": _round(pts[0][1]) if pts else None,
        f"{who}_rss_after_mb": _round(pts[-1][1]) if pts else None,
        f"{who}_growth_mb": _round(after[-1][1] - after[0][1]) if len(after) >= 2 else None,
        f"{who}_slope_mb_per_min": _round(slope, 3),
        f"{who}_rss_per_minute_mb": minutes,
    }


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


def _arrival_ns(stats: dict[str, Any]) -> np.ndarray:
    """The arrival times of a daemon's ``arrivals`` log (its stats JSON), sorted."""
    arr = (stats.get("arrivals") or {}).get("arrival_ns") or []
    return np.sort(np.asarray(arr, dtype=np.int64))


def _outage(times: np.ndarray, t_fault_ns: int) -> tuple[int | None, int | None]:
    """The last arrival at (or within 1 ms after) the fault and the first one after it."""
    before = times[times <= t_fault_ns + MS]
    if len(before) == 0:
        return None, None
    after = times[times > before[-1]]
    return int(before[-1]), (int(after[0]) if len(after) else None)


def _read_json_or_none(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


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
    is_router = lambda r: str(r["case"]).startswith("router")  # noqa: E731
    is_fuzz = lambda r: str(r["case"]).startswith("fuzz")  # noqa: E731
    # samples with the operator's own tag (mutated, replayed, implausible) may move the
    # robot within the workspace and speed bounds: only authentication refuses them
    own = lambda r: is_fuzz(r) and any(k in str(r["case"]) for k in OWN_KINDS)  # noqa: E731
    m: dict[str, float] = {
        "cases": float(len(rows)),
        "crashes": float(sum(1 for r in rows if not r.get("survived"))),
        "cut_resume_max_ms": worst(
            vals("remote_resume_ms", is_cut) + vals("operator_resume_ms", is_cut)
        ),
        "cut_disagree_max_ms": worst(vals("disagree_max_ms", is_cut)),
        "cut_hold_max_ms": worst(vals("remote_hold_ms", is_cut)),
        "displacement_max_mm": worst(vals("displacement_mm", lambda r: not own(r))),
        "resume_deviation_max_mm": worst(vals("resume_deviation_mm", lambda r: not own(r))),
        "foreign_fuzz_displacement_mm": worst(
            vals("displacement_mm", lambda r: is_fuzz(r) and not own(r))
        ),
        "own_identity_fuzz_displacement_mm": worst(vals("displacement_mm", own)),
        "own_identity_tool_speed_max_m_s": worst(vals("tool_speed_max_m_s", own)),
        "own_identity_ee_speed_max_m_s": worst(vals("ee_speed_max_m_s", own)),
        "own_identity_ee_speed_max_100ms_m_s": worst(vals("ee_speed_max_100ms_m_s", own)),
        "fuzz_command_speed_max_m_s": worst(vals("command_speed_max_m_s", is_fuzz)),
        "ee_speed_limit_m_s": worst(vals("ee_speed_limit_m_s", is_fuzz)),
        "fuzz_ee_outside_workspace": worst(vals("ee_outside_workspace", is_fuzz)),
        "fuzz_messages": float(sum(vals("fuzz_sent"))),
        "fuzz_missed_per_s_before": worst(vals("remote_missed_per_s_before")),
        "fuzz_missed_per_s_during": worst(vals("remote_missed_per_s_during")),
    }
    if any(is_router(r) for r in rows):
        resumes = [
            r.get(k)
            for r in rows
            if is_router(r)
            for k in ("remote_resume_ms", "operator_resume_ms")
        ]
        # a restart the daemons never resumed from counts as infinitely slow
        m["router_resume_max_ms"] = max(
            (math.inf if v is None else float(v) for v in resumes), default=math.nan
        )
        # the outage a restart at once costs (a router left dead longer costs that long)
        outages = [
            r.get(k)
            for r in rows
            if is_router(r) and not r.get("router_down_s")
            for k in ("remote_outage_ms", "operator_outage_ms")
        ]
        m["router_at_once_outage_max_ms"] = max(
            (math.inf if v is None else float(v) for v in outages), default=math.nan
        )
        m["router_hold_max_ms"] = worst(vals("remote_hold_ms", is_router))
        m["router_displacement_max_mm"] = worst(vals("displacement_mm", is_router))
    for r in rows:
        if str(r["case"]).startswith("soak"):
            for who in ("remote", "operator", "stage"):
                for key in ("growth_mb", "slope_mb_per_min", "growth_net_of_ink_mb"):
                    v = r.get(f"{who}_{key}")
                    m[f"soak_{who}_{key}"] = float("nan" if v is None else v)
    return m


TABLE_COLUMNS = (
    "case",
    "survived",
    "displacement_mm",
    "resume_deviation_mm",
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
        "Live, on loopback through the link emulator (the router restarts: through a TLS "
        "teleop-router, no emulator); the scripted operator holds still, so "
        "any robot displacement is the fault's. Times in ms from the fault (hold, alarm) or "
        "from the link's return / the restarted daemon's or router's readiness (resume); "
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
        case = str(r["case"])
        if case.startswith("fuzz"):
            own = any(k in case for k in OWN_KINDS)
            out += [
                "",
                f"Fuzz ({'inside' if own else 'outside'} the operator's identity): "
                f"{r.get('fuzz_sent')} messages at {r.get('fuzz_rate_per_s')}/s "
                f"({r.get('fuzz_by_kind')}); the remote missed "
                f"{r.get('remote_missed_per_s_before')} deadlines/s before, "
                f"{r.get('remote_missed_per_s_during')}/s during; "
                f"{r.get('remote_holds_during')} holds during "
                f"({r.get('remote_holding_total_ms')} ms holding in all); the robot's "
                f"tool at most {r.get('tool_speed_max_m_s')} m/s over 20 ms as the robot "
                f"measured it; on the remote's key as the probe saw it (poses on their send "
                f"stamps, the fuzzer's own forged remote samples among them) "
                f"{r.get('ee_speed_max_m_s')} m/s over 20 ms, "
                f"{r.get('ee_speed_max_100ms_m_s')} m/s over 100 ms; its fastest command "
                f"all session {r.get('command_speed_max_m_s')} m/s (the command's limit "
                f"{r.get('ee_speed_limit_m_s')} m/s); {r.get('ee_outside_workspace')} samples "
                "outside the workspace.",
            ]
        if case.startswith("router"):
            out += [
                "",
                f"Router restart ({r.get('router_down_s')} s down; {r.get('fault_s')} s from "
                "the kill to the new router's ready file): both daemons are TLS clients of the "
                "router. Hold, resume and outage come from the daemons' own records (the "
                "remote's watchdog, both arrival logs, the remote's release log); the remote "
                f"heard nothing for {r.get('remote_gap_ms')} ms, the operator for "
                f"{r.get('operator_gap_ms')} ms; from the kill the robot followed again after "
                f"{r.get('remote_outage_ms')} ms and the operator had the remote back after "
                f"{r.get('operator_outage_ms')} ms (resume times from the ready file are "
                "negative when the daemons were back before the router wrote it). The "
                "watching peer, itself a router client, saw the remote again "
                f"{r.get('remote_first_seen_ms')} ms after the ready file (it reconnected "
                f"{r.get('probe_connected_ms')} ms after it); {r.get('remote_watchdog_trips')} "
                f"watchdog trips and {r.get('operator_alarms')} operator alarms in the session "
                "(one at its end: the remote is stopped first); router RSS "
                f"{r.get('router_rss_before_mb')} → {r.get('router_rss_after_mb')} MB "
                "(the new process).",
            ]
        if case.startswith("soak"):
            out += [
                "",
                f"Soak ({case}, normal drawing): RSS growth after the first minute: "
                f"remote {r.get('remote_growth_mb')} MB ({r.get('remote_slope_mb_per_min')} "
                f"MB/min), operator {r.get('operator_growth_mb')} MB "
                f"({r.get('operator_slope_mb_per_min')} MB/min) (target ≤ 5 MB each); the "
                f"ink recorded meanwhile: {r.get('remote_ink_mb')} / "
                f"{r.get('operator_ink_mb')} MB at 40 B per point; growth net of it "
                f"{r.get('remote_growth_net_of_ink_mb')} / "
                f"{r.get('operator_growth_net_of_ink_mb')} MB. The remote's stage process "
                f"(its child): {r.get('stage_growth_mb')} MB "
                f"({r.get('stage_slope_mb_per_min')} MB/min).",
                "",
                "| minute | "
                + " | ".join(str(m) for m in range(len(r.get("remote_rss_per_minute_mb") or [])))
                + " |",
                "|---|" + "---|" * len(r.get("remote_rss_per_minute_mb") or []),
                *(
                    f"| {who} RSS MB | "
                    + " | ".join(
                        "-" if v is None else str(v)
                        for v in r.get(f"{who}_rss_per_minute_mb") or []
                    )
                    + " |"
                    for who in ("remote", "operator", "stage")
                ),
            ]
    return [*out, ""]


# ---------------------------------------------------------------------------- CLI


STILL_CASES = ("cuts", "kills", "second", "fuzz")  # one held-still session through the emulator
CASES = (*STILL_CASES, "router", "soak")
ROUTER_DOWN_S: tuple[float, ...] = (0.0, 10.0)  # restarted at once / after 10 s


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
    router_down_s: Sequence[float] = ROUTER_DOWN_S,
    seed: int,
    log: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    """The chosen cases, each kind in its own session: the held-still cases through the
    emulator (one session), each router restart through a TLS router (one session each),
    the soak while drawing (one session)."""
    rows: list[dict[str, Any]] = []
    if any(c in only for c in STILL_CASES):
        rows += _still_cases(
            out_dir / "emulator", only, cuts_s, fuzz_messages, fuzz_rate, fuzz_kinds, seed, log
        )
    if "router" in only:
        for d in router_down_s:
            camp = Campaign(out_dir / f"router-{d:g}s", seed=seed, router=True)
            camp.start()
            try:
                rows.append(camp.router_restart(d))
            finally:
                camp.stop()
            camp.finish_router_rows()
            log(f"faults: {rows[-1]}")
    if "soak" in only and soak_s > 0:
        # normal drawing (finding 9 was measured while drawing)
        camp = Campaign(out_dir / "soak", seed=seed, drawing=True)
        camp.start()
        try:
            row = camp.soak(soak_s)
        finally:
            camp.stop()
        camp.ink_growth_mb(row)
        rows.append(row)
        log(f"faults: { {k: v for k, v in row.items() if k != 'rss_series'} }")
    return rows


def _still_cases(
    out_dir: Path,
    only: Sequence[str],
    cuts_s: Sequence[float],
    fuzz_messages: int,
    fuzz_rate: float,
    fuzz_kinds: str,
    seed: int,
    log: Callable[[str], None],
) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    if fuzz_kinds == "split":
        groups: list[tuple[str, ...]] = [FOREIGN_KINDS, OWN_KINDS]
    else:
        groups = [tuple(k.strip() for k in fuzz_kinds.split(",") if k.strip())]
    for g in groups:
        bad = set(g) - set(Fuzzer.KINDS)
        if bad:
            raise typer.BadParameter(f"--fuzz-kinds: unknown {sorted(bad)}")
    camp = Campaign(out_dir, seed=seed)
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
            for g in groups:
                rows.append(camp.fuzz(fuzz_messages // len(groups), fuzz_rate, g))
                log(f"faults: {rows[-1]}")
    finally:
        camp.stop()
    # the fastest command the remote (the one running at the end: the fuzz's) sent its robot
    # all session: its largest step per controller tick (its stats), against the rate limit
    stats = _read_json_or_none(camp.session.files["remote_stats"]) or {}
    step, hz = stats.get("max_command_step_m"), stats.get("controller_hz")
    for r in rows:
        if str(r["case"]).startswith("fuzz") and step is not None and hz:
            r["command_speed_max_m_s"] = _round(float(step) * float(hz), 4)
    return rows


def register(app: typer.Typer) -> None:
    @app.command("faults")
    def faults(
        quick: Annotated[bool, typer.Option(help="cuts up to 10 s, 10^5 fuzz messages")] = False,
        only: Annotated[
            str, typer.Option(help=f"comma-separated cases among {','.join(CASES)}")
        ] = "cuts,kills,second,fuzz,router",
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
                help="comma-separated among random,mutated,replayed,spoofed,implausible; "
                "'split' runs outside the operator's identity (random,spoofed) and inside it "
                "(mutated,replayed,implausible: the real tag, which only authentication can "
                "refuse) apart"
            ),
        ] = "split",
        soak_s: Annotated[
            float, typer.Option(help="soak length with 'soak' in --only (600: finding 9)")
        ] = 600.0,
        router_down: Annotated[
            str,
            typer.Option(
                "--router-down-s",
                help="'router': how long the router stays dead before its restart, in s, "
                "each in a session of its own (0: restarted at once)",
            ),
        ] = ",".join(f"{d:g}" for d in ROUTER_DOWN_S),
        seed: Annotated[int, typer.Option(help="seed of the fuzzer and the session")] = 1,
        out_dir: Annotated[
            Path | None, typer.Option(help="the session's files (default: a temporary dir)")
        ] = None,
        json_out: Annotated[Path | None, typer.Option("--json", help="result JSON")] = None,
        md_out: Annotated[Path | None, typer.Option("--md", help="result Markdown")] = None,
    ) -> None:
        """Link cuts, daemon kills, a second operator, live fuzzing and router restarts
        against running daemons on loopback (and, with 'soak', a memory soak while
        drawing); per case survived, displacement, hold/resume times, RSS."""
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
        router_down_s = tuple(float(x) for x in router_down.split(",") if x.strip())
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
                router_down_s=router_down_s,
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
                "router_down_s": list(router_down_s) if "router" in chosen else [],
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
