"""A light stand-in remote for measuring the operator alone (``teleop-bench operator``,
bench/operator.py, and the operator daemon's process test): it announces itself like the
real remote (``SessionStart`` with its epoch every second, samples with its instance tag),
serves the scene snapshot (a sliding whiteboard), replies to clock probes and publishes
remote kinematics at 1 kHz on a DeadlineLoop — without a robot, a monitor or a mismatch
query, so the operator's figures are not shared with a second heavy process.

    python -m bench.standin_remote --listen tcp/127.0.0.1:P --listen udp/127.0.0.1:Q \
        --session S --duration-s 20
"""

from __future__ import annotations

import argparse
import math
import threading
import time

from shared.config import ZenohConfig
from shared.keys import Keys, instance_tag
from shared.loop import DeadlineLoop
from shared.transport import DataClass, FifoInbox, Transport
from shared.wire.kinematic import ObjectState, RemoteSample, encode_remote, next_seq
from shared.wire.messages import (
    ROLE_REMOTE,
    ClockProbe,
    ClockReply,
    Impedance,
    ObjectAdded,
    Primitive,
    SceneSnapshot,
    SessionStart,
    decode_message,
    encode_message,
)
from shared.zenoh_transport import ZenohTransport

BOARD = ObjectAdded(
    1,
    1,
    "whiteboard",
    Primitive.box(0.15, 0.10, 0.005),
    Impedance(2000.0, 5.0, 0.3, 0.0),
    (0.35, 0.0, 0.05),
    (0.0, 0.0, 0.0, 1.0),
    False,
    # shared.motion schema: the sine slide of board_y (law time = the stand-in's clock)
    {
        "type": "composite",
        "epoch_ns": 0,
        "base_position_m": [0.35, 0.0, 0.05],
        "lateral": {
            "axis": [0.0, 1.0, 0.0],
            "amplitude_m": 0.05,
            "speed_m_s": 0.05,
            "profile": "sine",
            "phase_s": 0.0,
        },
    },
)


class StandinRemote:
    def __init__(self, transport: Transport, session: str, board_speed_m_s: float = 0.05) -> None:
        self.keys = Keys(session)
        self.epoch: int | None = None  # announced at the first tick, and every second
        self.tag = 0
        self.board_speed = board_speed_m_s
        self._t = transport
        self._q = transport.queryable(self.keys.model_snapshot, self._serve)
        self._kin = transport.publisher(self.keys.remote_kinematics, DataClass.KINEMATIC)
        self._ctl = transport.publisher(self.keys.remote_control, DataClass.CONTROL)
        self._ctl_in = FifoInbox()
        transport.subscribe(self.keys.operator_control, self._ctl_in)
        self.seq = 0
        self._next_announce_ns = 0

    def _serve(self, _payload: bytes) -> bytes:
        return encode_message(SceneSnapshot(1, (BOARD,)))

    def board_y(self, now_ns: int) -> float:
        a = 0.05
        return a * math.sin(self.board_speed / a * now_ns / 1e9)

    def tick(self, now_ns: int) -> None:
        if self.epoch is None:
            self.epoch = now_ns
            self.tag = instance_tag(self.keys.session, now_ns)
            self._next_announce_ns = now_ns
        if now_ns >= self._next_announce_ns:
            self._next_announce_ns = now_ns + 1_000_000_000
            self._ctl.put(encode_message(SessionStart(self.keys.session, ROLE_REMOTE, self.epoch)))
        for rec in self._ctl_in.drain():
            msg = decode_message(rec.payload)
            if isinstance(msg, ClockProbe):
                self._ctl.put(
                    encode_message(
                        ClockReply(msg.probe_id, msg.t1_ns, rec.arrival_ns, self._t.now_ns())
                    )
                )
        pos = (0.35, self.board_y(now_ns), 0.05)
        s = RemoteSample(
            self.tag,
            self.seq,
            now_ns,
            None,
            0,
            (0.3, 0.0, 0.2),
            (0.0, 0.0, 0.0, 1.0),
            (0.0, 0.0, 0.0),
            objects=(ObjectState(1, 1, pos, (0.0, 0.0, 0.0, 1.0)),),
        )
        self._kin.put(encode_remote(s))
        self.seq = next_seq(self.seq)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--listen", action="append", default=[])
    ap.add_argument("--session", default="bench")
    ap.add_argument("--duration-s", type=float, default=30.0)
    args = ap.parse_args()
    cfg = ZenohConfig(mode="peer", listen=tuple(args.listen), multicast_scouting=False)
    with ZenohTransport(cfg) as transport:
        remote = StandinRemote(transport, args.session)
        loop = DeadlineLoop(1_000_000, remote.tick)
        loop.start("standin-remote")
        print("standin-remote: ready", flush=True)
        done = threading.Event()
        done.wait(args.duration_s)
        loop.stop()
        s = loop.stats.summary()
        print(f"standin-remote: rate {s.rate_hz:.1f} Hz p99 {s.period_p99_ms:.3f} ms", flush=True)
    time.sleep(0.0)


if __name__ == "__main__":
    main()
