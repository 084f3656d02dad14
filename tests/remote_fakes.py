"""Unit-layer helpers for the remote core tests: a fixed-delay link direction and a scripted
operator that draws the pattern in the *twin* board's frame (twin = delayed observation)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from operator_daemon.patterns import Pattern, PatternConfig
from remote_daemon.core import RemoteCore
from shared.keys import Keys, instance_tag
from shared.transport import DataClass, MemoryNetwork, Transport
from shared.wire.kinematic import ObjectState, OperatorSample, encode_operator, next_seq
from shared.wire.messages import ROLE_OPERATOR, SessionStart, encode_message

MS = 1_000_000


class FixedDelay:
    """A link direction that delays every packet by ``delay_ms`` (no loss, no jitter)."""

    def __init__(self, delay_ms: float) -> None:
        self.delay_ns = round(delay_ms * MS)

    def submit(self, size_bytes: int, now_ns: int) -> list[int]:
        return [now_ns + self.delay_ns]


class ScriptedOperator:
    """Publishes operator samples every ms: the pattern point in the twin board's surface
    frame, pressed ``press_depth_m`` into it; the twin board pose is the real board's pose
    ``twin_delay_ms`` earlier (what a twin showing delayed observations would show)."""

    def __init__(
        self,
        transport: Transport,
        session: str,
        remote: RemoteCore,
        pattern: PatternConfig,
        twin_delay_ms: float,
        remote_offset_ns: int = 0,
    ) -> None:
        self.keys = Keys(session)
        self._transport = transport
        self.session = session
        self.tag = instance_tag(session, OPERATOR_EPOCH)
        self.remote = remote
        self.pattern = Pattern.from_config(pattern)
        self.twin_delay_ns = round(twin_delay_ms * MS)
        self.offset_ns = remote_offset_ns
        self._pub = transport.publisher(self.keys.operator_kinematics, DataClass.KINEMATIC)
        self.seq = 0
        self.virtual: list[tuple[float, float]] = []
        self.start_ns: int | None = None
        self.silent = False

    def tick(self, now_ns: int) -> None:
        if self.start_ns is None:
            self.start_ns = now_ns
            announce(self._transport, self.session)
        scene = self.remote.scene
        bid = scene.board_id
        assert bid is not None
        # the twin shows the board as observed one delay ago (remote clock)
        twin_pos, twin_q = scene.pose_at(bid, now_ns + self.offset_ns - self.twin_delay_ns)
        half = scene.objects[bid].geometry.half_extents_m  # type: ignore[union-attr]
        pt = self.pattern.sample((now_ns - self.start_ns) / 1e9)
        local = np.array([pt.x_m, pt.y_m, half[2] + pt.z_m])  # type: ignore[index]
        rot = Rotation.from_quat(twin_q)
        dev = rot.apply(local) + np.asarray(twin_pos)
        if pt.pen_down and pt.z_m < 0.0:
            self.virtual.append((pt.x_m, pt.y_m))
        if self.silent:
            return
        objs = tuple(
            ObjectState(oid, 1, *scene.pose_at(oid, now_ns + self.offset_ns - self.twin_delay_ns))
            for oid in scene.objects
        )
        sample = OperatorSample(
            self.tag,
            self.seq,
            now_ns,
            (float(dev[0]), float(dev[1]), float(dev[2])),
            (0.0, 0.0, 0.0, 1.0),
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0),
            engaged=True,
            objects=objs,
        )
        self._pub.put(encode_operator(sample))
        self.seq = next_seq(self.seq)


OPERATOR_EPOCH = 1


def announce(transport: Transport, session: str, epoch: int = OPERATOR_EPOCH) -> int:
    """Publish an operator's ``SessionStart`` (the remote binds to the first one it hears);
    returns the tag that operator's kinematic samples must carry."""
    ctl = transport.publisher(Keys(session).operator_control, DataClass.CONTROL)
    ctl.put(encode_message(SessionStart(session, ROLE_OPERATOR, epoch)))
    return instance_tag(session, epoch)


def network(delay_ms: float = 0.0) -> MemoryNetwork:
    """A simulated-clock network with operator → remote delayed by ``delay_ms``."""
    net = MemoryNetwork()
    if delay_ms:
        net.set_link("operator", "remote", FixedDelay(delay_ms))
    return net
