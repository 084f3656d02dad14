"""RemoteCore through the in-memory transport: drawing accuracy with and without the
mismatch algorithm, the watchdog, malformed/foreign messages, snapshot, clock replies."""

from __future__ import annotations

import numpy as np
import pytest

from bench.scoring import score_drawing
from operator_daemon.patterns import PatternConfig, square_circle_strokes
from remote_daemon.config import RemoteConfig
from remote_daemon.core import RemoteCore
from shared.keys import Keys, session_tag
from shared.transport import DataClass, FifoInbox, RingInbox
from shared.wire.kinematic import ObjectState, OperatorSample, decode_remote, encode_operator
from shared.wire.messages import (
    ClockProbe,
    ClockReply,
    ObjectAdded,
    SceneSnapshot,
    SessionStart,
    SnapshotRequest,
    Status,
    decode_message,
    encode_message,
)
from tests.remote_fakes import MS, ScriptedOperator, announce, network

SESSION = "rt"
OFFSET_NS = 7_000_000_000  # the remote clock runs 7 s ahead of the network's


def make(delay_ms: float = 0.0, **cfg: object) -> tuple[object, RemoteCore]:
    net = network(delay_ms)
    base: dict[str, object] = {
        "session": SESSION,
        "epoch": 42,
        "jitter": {"mode": "fixed", "fixed_delay_ms": 2.0},
    }
    base.update(cfg)
    core = RemoteCore(RemoteConfig.model_validate(base), net.node("remote"))
    return net, core


def draw(algorithm: bool) -> tuple[dict[str, float], RemoteCore]:
    net, core = make(100.0, mismatch={"enabled": algorithm})
    pattern = PatternConfig(drawing_speed_m_s=0.1)
    op = ScriptedOperator(net.node("operator"), SESSION, core, pattern, 100.0, OFFSET_NS)  # type: ignore[attr-defined]
    ticks = int((op.pattern.duration_s + 0.4) * 1000)
    for k in range(ticks):
        t = k * MS
        net.deliver_due(t)  # type: ignore[attr-defined]
        op.tick(t)
        core.tick(t + OFFSET_NS)
    nominal = np.array([p for s in square_circle_strokes(0.10) for p in s])
    score = score_drawing(core.ink.xy(), np.array(op.virtual), nominal, core.ink.force_n)
    core.close()
    return score.as_dict(), core


@pytest.mark.timeout(120)
def test_drawing_on_moving_board_with_100ms_delay() -> None:
    """Board sliding at 0.05 m/s and tilting 5°; 100 ms one-way delay; twin = S(t − τ):
    with the algorithm the real ink (real board frame) lies on the virtual ink (twin board
    frame) within 1 mm on average, and ≥ 5× closer than without it."""
    on, core_on = draw(True)
    off, _ = draw(False)
    print("with", on, "\nwithout", off)
    assert on["mean_error_mm"] <= 1.0
    assert off["mean_error_mm"] >= 5.0 * on["mean_error_mm"]
    assert on["coverage_2mm_pct"] > 90.0
    assert 0.5 < on["force_mean_n"] < 5.0  # k_tool · press depth ≈ 1000 · 0.002
    st = core_on.stats()
    assert st["counters"]["malformed_dropped"] == 0
    # the tool moved (drawing at 0.1 m/s, faster between strokes) and never beyond the cap
    assert 0.05 < st["tool_speed_max_m_s"] <= 0.25
    assert st["loop_c_ms"]["count"] > 0
    # no measurement delay: only the wait for the next 250 Hz controller tick (0 … 3 ms)
    assert st["loop_c_ms"]["mean"] == pytest.approx(1.5, abs=0.3)


def _operator_sample(
    seq: int,
    now_ns: int,
    pos: tuple[float, float, float],
    tag: int,
    objects: tuple[ObjectState, ...] = (),
    *,
    engaged: bool = True,
) -> bytes:
    return encode_operator(
        OperatorSample(
            tag,
            seq,
            now_ns,
            pos,
            (0.0, 0.0, 0.0, 1.0),
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0),
            engaged=engaged,
            objects=objects,
        )
    )


def test_watchdog_holds_then_resumes_without_a_jump() -> None:
    net, core = make(0.0, watchdog_timeout_ms=50.0, robot={"controller_hz": 250.0})
    pub = net.node("op").publisher(Keys(SESSION).operator_kinematics, DataClass.KINEMATIC)  # type: ignore[attr-defined]
    tag = announce(net.node("op"), SESSION)  # type: ignore[attr-defined]
    robot = core.robot
    period_ms = robot.control_period_ns / MS
    seq = 0
    t = 0
    # follow a target moving at 0.05 m/s for 1 s
    for k in range(1000):
        t = k * MS
        y = 0.05 * k / 1000
        pub.put(_operator_sample(seq, t, (0.40, y, 0.25), tag))
        seq += 1
        net.deliver_due(t)  # type: ignore[attr-defined]
        core.tick(t)
    assert not core.holding and robot.commanded_speed_m_s > 0.03  # type: ignore[attr-defined]
    last_sample_ns = t
    # silence: commanded speed zero within timeout + one control period
    held_at = None
    for k in range(1000, 1400):
        t = k * MS
        net.deliver_due(t)  # type: ignore[attr-defined]
        core.tick(t)
        if held_at is None and core.holding:
            held_at = t
        if t >= last_sample_ns + (50.0 + period_ms) * MS + MS:
            assert robot.commanded_speed_m_s == 0.0  # type: ignore[attr-defined]
    assert held_at is not None and held_at - last_sample_ns <= 50 * MS + MS
    assert core.stats()["watchdog"]["trips"] == 1
    held = np.array(robot.state().tool_position_m)
    # the operator comes back 5 cm further: no commanded step above the speed limit
    core.max_command_step_m = 0.0
    for k in range(1400, 2400):
        t = k * MS
        pub.put(_operator_sample(seq, t, (0.40, 0.10, 0.25), tag))
        seq += 1
        net.deliver_due(t)  # type: ignore[attr-defined]
        core.tick(t)
    assert not core.holding and core.counters["watchdog_resumes"] == 1
    dt_s = robot.control_period_ns / 1e9
    assert core.max_command_step_m <= core.config.max_speed_m_s * dt_s + 1e-9
    final = np.array(robot.state().tool_position_m)
    assert np.linalg.norm(final - [0.40, 0.10, 0.25]) < 1e-3  # converged to the target
    assert np.linalg.norm(held - [0.40, 0.05, 0.25]) < 0.01
    core.close()


def test_malformed_and_foreign_messages_are_counted_and_dropped() -> None:
    net, core = make(0.0)
    keys = Keys(SESSION)
    node = net.node("op")  # type: ignore[attr-defined]
    kin = node.publisher(keys.operator_kinematics, DataClass.KINEMATIC)
    ctl = node.publisher(keys.operator_control, DataClass.CONTROL)
    rx = RingInbox(maxlen=4096)
    node.subscribe(keys.remote_kinematics, rx)
    tag = announce(node, SESSION)
    for k in range(50):
        t = k * MS
        kin.put(b"\x00garbage")
        kin.put(_operator_sample(k, t, (0.4, 0.0, 0.25), session_tag("other-session")))
        kin.put(_operator_sample(k, t, (0.4, 0.0, 0.25), tag))
        ctl.put(b"\xc1not msgpack")
        ctl.put(encode_message(SessionStart("other-session", "operator", 1)))
        net.deliver_due(t)  # type: ignore[attr-defined]
        core.tick(t)
    net.deliver_due(50 * MS)  # type: ignore[attr-defined]
    c = core.counters
    assert c["malformed_dropped"] == 100
    assert c["foreign_dropped"] == 100
    assert c["operator_samples"] == 50
    assert c["ticks"] == 50 and len(rx.drain()) == 50  # kept publishing every tick
    core.close()


def test_snapshot_model_clock_status_and_echo() -> None:
    net, core = make(0.0, status_interval_ms=10.0)
    keys = Keys(SESSION)
    node = net.node("op")  # type: ignore[attr-defined]
    model, ctl_in, status = FifoInbox(), FifoInbox(), FifoInbox()
    kin_in = RingInbox(maxlen=64)
    node.subscribe(keys.model_updates, model)
    node.subscribe(keys.remote_control, ctl_in)
    node.subscribe(keys.remote_status, status)
    node.subscribe(keys.remote_kinematics, kin_in)
    ctl = node.publisher(keys.operator_control, DataClass.CONTROL)
    kin = node.publisher(keys.operator_kinematics, DataClass.KINEMATIC)
    replies: list[list[bytes]] = []
    for k in range(30):
        t = k * MS
        if k == 5:
            node.request(keys.model_snapshot, encode_message(SnapshotRequest(None)), replies.append)
            ctl.put(encode_message(ClockProbe(7, t)))
        if k == 6:
            kin.put(_operator_sample(123, t, (0.4, 0.0, 0.25), announce(node, SESSION)))
        net.deliver_due(t)  # type: ignore[attr-defined]
        core.tick(t + OFFSET_NS)
    added = [decode_message(r.payload) for r in model.drain()]
    assert {a.name for a in added if isinstance(a, ObjectAdded)} == {"table", "whiteboard"}
    board = next(a for a in added if isinstance(a, ObjectAdded) and a.name == "whiteboard")
    assert board.motion is not None and board.motion["epoch_ns"] == OFFSET_NS
    assert replies and isinstance(decode_message(replies[0][0]), SceneSnapshot)
    ctl_msgs = [decode_message(r.payload) for r in ctl_in.drain()]
    start = [m for m in ctl_msgs if isinstance(m, SessionStart)]
    assert start and start[0].epoch == 42 and start[0].role == "remote"
    reply = next(m for m in ctl_msgs if isinstance(m, ClockReply))
    # sent before the network clock reached 5 ms: arrival 4 ms, on the remote clock
    assert reply.probe_id == 7 and reply.t2_ns == 4 * MS + OFFSET_NS and reply.t3_ns >= reply.t2_ns
    sts = [decode_message(r.payload) for r in status.drain()]
    assert sts and all(isinstance(s, Status) and s.role == "remote" for s in sts)
    samples = [decode_remote(r.payload) for r in kin_in.drain()]
    last = samples[-1]
    assert last.echo_seq == 123 and last.echo_hold_us > 0
    # the first sample carries every object; later ones the moving board (the static table
    # again only at its refresh: shared.deadband)
    assert {o.object_id for o in samples[0].objects} == {1, 2}
    assert {o.object_id for o in last.objects} == {2}
    core.close()


def test_60hz_controller_and_measurement_delay() -> None:
    """The controller also runs at 60 Hz; a measurement delay shows in loop C."""
    net, core = make(0.0, robot={"controller_hz": 60.0}, observer={"measurement_delay_ms": 20.0})
    pub = net.node("op").publisher(Keys(SESSION).operator_kinematics, DataClass.KINEMATIC)  # type: ignore[attr-defined]
    tag = announce(net.node("op"), SESSION)  # type: ignore[attr-defined]
    for k in range(600):
        t = k * MS
        board = ObjectState(2, 1, *core.scene.pose_at(2, t))
        pub.put(_operator_sample(k, t, (0.40, 0.03 * k / 600, 0.25), tag, (board,)))
        net.deliver_due(t)  # type: ignore[attr-defined]
        core.tick(t)
    st = core.stats()
    assert st["controller_hz"] == pytest.approx(60.0, rel=0.01)
    # measured from the control ticks over the 599 ms between the first and the last tick
    assert st["controller_rate_hz"] == pytest.approx(60.0, rel=0.05)
    # 20 ms of measurement delay plus the wait for the next 60 Hz tick (0 … 16 ms)
    assert st["loop_c_ms"]["mean"] == pytest.approx(20.0 + 7.8, abs=0.8)
    pos = np.array(core.robot.state().tool_position_m)
    assert np.linalg.norm(pos - [0.40, 0.03 * 599 / 600, 0.25]) < 2e-3
    core.close()


def _drive(core, net, pub, tag, seq, t0_ms, n_ms, pos, *, engaged=True):  # type: ignore[no-untyped-def]
    """Send one operator sample per 1 ms tick for ``n_ms`` ticks; returns (seq, tool path)."""
    path = []
    for k in range(t0_ms, t0_ms + n_ms):
        t = k * MS
        pub.put(_operator_sample(seq, t, pos(k) if callable(pos) else pos, tag, engaged=engaged))
        seq += 1
        net.deliver_due(t)
        core.tick(t)
        path.append(core.robot.state().tool_position_m)
    return seq, np.asarray(path)


def test_disengaged_samples_hold_the_robot_and_engaged_ones_resume_without_a_jump() -> None:
    """Issue finding: samples with engaged = false moved the robot 0.112 m. The operator in
    ALARM sends every sample disengaged, so this also holds the robot then."""
    net, core = make(0.0, robot={"controller_hz": 250.0})
    pub = net.node("op").publisher(Keys(SESSION).operator_kinematics, DataClass.KINEMATIC)  # type: ignore[attr-defined]
    tag = announce(net.node("op"), SESSION)  # type: ignore[attr-defined]
    seq, _ = _drive(core, net, pub, tag, 0, 0, 500, (0.40, 0.0, 0.25))
    start = np.array(core.robot.state().tool_position_m)
    # disengaged: the operator's target is 10 cm away, the robot must not go there
    seq, path = _drive(core, net, pub, tag, seq, 500, 1000, (0.40, 0.10, 0.25), engaged=False)
    assert core.holding and core.counters["disengaged_holds"] == 1
    assert float(np.max(np.linalg.norm(path - start, axis=1))) < 1e-3
    assert core.stats()["watchdog"]["hold_reasons"] == ["disengaged"]
    # engaged again: it follows, no command step above the rate limit
    core.max_command_step_m = 0.0
    seq, path = _drive(core, net, pub, tag, seq, 1500, 1000, (0.40, 0.10, 0.25))
    assert not core.holding
    dt_s = core.robot.control_period_ns / 1e9
    assert core.max_command_step_m <= core.config.max_speed_m_s * dt_s + 1e-9
    assert np.linalg.norm(path[-1] - [0.40, 0.10, 0.25]) < 1e-3
    core.close()


def test_the_tools_measured_speed_stays_within_the_cap() -> None:
    """Issue finding: the tool reached 0.32 m/s toward one far target (only the command was
    limited). Measured here as the tool's own 1 kHz displacement, toward far targets."""
    net, core = make(0.0, robot={"controller_hz": 250.0})
    pub = net.node("op").publisher(Keys(SESSION).operator_kinematics, DataClass.KINEMATIC)  # type: ignore[attr-defined]
    tag = announce(net.node("op"), SESSION)  # type: ignore[attr-defined]
    seq, path = _drive(core, net, pub, tag, 0, 0, 1500, (0.40, 0.20, 0.15))
    seq, path2 = _drive(core, net, pub, tag, seq, 1500, 2500, (0.30, -0.20, 0.30))
    both = np.concatenate([path, path2])
    speed = np.linalg.norm(np.diff(both, axis=0), axis=1) / 1e-3
    cap = core.config.max_speed_m_s  # the one speed limit
    assert float(speed.max()) <= cap * 1.01, float(speed.max())
    assert float(speed.max()) > 0.5 * cap  # it did move fast: the cap, not a stall
    assert np.linalg.norm(both[-1] - [0.30, -0.20, 0.30]) < 0.02
    core.close()


def test_static_monitor_obstacles_sit_where_the_scene_puts_them() -> None:
    """A static obstacle (the table) used to stay at the origin: only moving objects were
    ever placed, so the monitor never saw the table where it is."""
    _, core = make(0.0)
    for oid, obs in core._obstacles.items():
        pos, _ = core.scene.pose_at(oid, 0)
        np.testing.assert_allclose(obs.pos, pos, atol=1e-12)
        assert not np.allclose(obs.pos, 0.0)
    assert core._obstacles, "the default scene has a table obstacle"
    core.close()


class _ViewCalls:
    """Records the VizSink calls the core makes (unit-layer fake of shared.viz.VizSink)."""

    enabled = True

    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple[object, ...]]] = []

    def __getattr__(self, name: str) -> object:
        return lambda *args, **kwargs: self.calls.append((name, args))

    def of(self, name: str) -> list[tuple[object, ...]]:
        return [args for kind, args in self.calls if kind == name]


def test_the_view_gets_the_urdf_once_and_the_joint_positions_each_frame() -> None:
    """The robot is drawn from its URDF by the Rerun worker: the core names the URDF once and
    each frame hands over the stage's measured joint vector, no forward kinematics."""
    view = _ViewCalls()
    cfg = RemoteConfig.model_validate({"session": SESSION, "epoch": 42})
    core = RemoteCore(cfg, network(0.0).node("remote"), viz=view)  # type: ignore[arg-type]
    try:
        for k in range(200):
            core.tick(k * MS + OFFSET_NS)
        assert view.of("robot_model") == [("remote", cfg.robot.urdf)]
        frames = view.of("robot")
        assert len(frames) == 200 // round(cfg.viz_interval_ms)
        domain, q, _ = frames[-1]
        assert domain == "remote"
        assert np.array_equal(q, core.stage.state().q) and len(q) == 6  # type: ignore[arg-type]
        assert len(view.of("point")) == len(frames)  # the tool
    finally:
        core.close()


class _LaggingStage:
    """The real in-process stage, but its state and observations are ``lag_ns`` older than
    the tick that publishes them (as a stage in its own process is), with known
    velocities."""

    def __init__(self, stage: object, lag_ns: int, ee_v: tuple[float, float, float]) -> None:
        self._stage = stage
        self.lag_ns = lag_ns
        self.ee_v = ee_v
        self.now_ns = 0

    def __getattr__(self, name: str) -> object:
        return getattr(self._stage, name)

    def step(self, now_ns: int) -> None:
        self.now_ns = now_ns
        self._stage.step(now_ns)  # type: ignore[attr-defined]

    def state(self) -> object:
        from dataclasses import replace

        st = self._stage.state()  # type: ignore[attr-defined]
        return replace(st, now_ns=self.now_ns - self.lag_ns, tool_velocity_m_s=self.ee_v)

    def observed_objects(self) -> dict[int, object]:
        from dataclasses import replace

        obs = self._stage.observed_objects()  # type: ignore[attr-defined]
        self.handed = {oid: o.position_m for oid, o in obs.items()}
        return {oid: replace(o, velocity_m_s=(0.0, 0.05, 0.0)) for oid, o in obs.items()}


def test_a_published_state_older_than_its_tick_is_predicted_to_the_send_time() -> None:
    """A sample stamped with its tick carries the pose at that tick: a 3 ms old state moving
    at a known velocity is published 3 ms further along (tool and objects), and the state's
    age is in the stats; a state of the tick itself (inline, as in the simulated sessions)
    is published as it is."""
    net, core = make(0.0)
    keys = Keys(SESSION)
    node = net.node("op")  # type: ignore[attr-defined]
    rx = RingInbox(maxlen=64)
    node.subscribe(keys.remote_kinematics, rx)
    lag = _LaggingStage(core.stage, 3 * MS, (0.1, -0.2, 0.05))
    core.stage = lag  # type: ignore[assignment]
    core._inline = False  # publish first in the tick, as with a stage process
    for k in range(30):
        net.deliver_due(k * MS)  # type: ignore[attr-defined]
        core.tick(k * MS)
    net.deliver_due(30 * MS)  # type: ignore[attr-defined]
    got = [decode_remote(r.payload) for r in rx.drain()]
    last = got[-1]
    # the sample of tick 29 read the state stepped in tick 28 (publish first): lagged by the
    # fake's 3 ms on top → predicted over (29 − (28 − 3)) ms = 4 ms with ee_v
    assert last.send_ns == 29 * MS
    age_s = (29 * MS - (28 * MS - 3 * MS)) / 1e9
    prev = core.stage._stage.robot.state()  # same pose (holding: no operator)
    want = np.add(prev.tool_position_m, np.multiply(lag.ee_v, age_s))
    assert np.allclose(last.ee_position_m, want, atol=6e-6)
    # every object of the last sample: its observation as handed over, 4 ms further along
    assert last.objects
    for o in last.objects:
        seen = lag.handed[o.object_id]
        assert o.position_m[1] == pytest.approx(seen[1] + 0.05 * age_s, abs=6e-6)
        assert o.position_m[0] == pytest.approx(seen[0], abs=6e-6)
    ages = core.stats()["state_age_ms"]
    assert ages["p50"] == pytest.approx(4.0) and ages["max"] == pytest.approx(4.0)
    core.close()


def test_an_inline_state_is_published_as_it_is() -> None:
    net, core = make(0.0)
    keys = Keys(SESSION)
    node = net.node("op")  # type: ignore[attr-defined]
    rx = RingInbox(maxlen=64)
    node.subscribe(keys.remote_kinematics, rx)
    for k in range(10):
        net.deliver_due(k * MS)  # type: ignore[attr-defined]
        core.tick(k * MS)
    net.deliver_due(10 * MS)  # type: ignore[attr-defined]
    last = decode_remote(rx.drain()[-1].payload)
    st = core.stage.state()
    assert np.allclose(last.ee_position_m, st.tool_position_m, atol=6e-6)
    ages = core.stats()["state_age_ms"]
    assert ages["max"] == 0.0
    core.close()


def test_a_publish_first_core_says_a_hold_in_the_tick_that_decides_it() -> None:
    """With the stage in its own process the tick publishes before it drains (the sample
    carries the previous tick's flag): a watchdog hold is published again in the tick that
    decides it, so the first holding sample is stamped with the decision, not a period
    later (the fault bench read 101.4 ms for a 100 ms watchdog)."""
    net, core = make(0.0, watchdog_timeout_ms=50.0)
    keys = Keys(SESSION)
    node = net.node("op")  # type: ignore[attr-defined]
    rx = RingInbox(maxlen=4096)
    node.subscribe(keys.remote_kinematics, rx)
    pub = node.publisher(keys.operator_kinematics, DataClass.KINEMATIC)
    tag = announce(node, SESSION)
    core._inline = False  # publish first in the tick, as with a stage process
    for k in range(200):
        t = k * MS
        if k < 100:
            pub.put(_operator_sample(k, t, (0.40, 0.0, 0.25), tag))
        net.deliver_due(t)  # type: ignore[attr-defined]
        core.tick(t)
    net.deliver_due(200 * MS)  # type: ignore[attr-defined]
    decided = core.watchdog_hold_ns
    assert decided is not None and core.holding
    got = [decode_remote(r.payload) for r in rx.drain()]
    first = next(s for s in got if s.holding and s.send_ns >= 50 * MS)
    assert first.send_ns == decided
    # one extra sample (the hold's), the rest one per tick; sequence numbers stay unique
    assert len({s.seq for s in got}) == len(got) == 200 + 1
    core.close()


def test_a_stage_that_has_not_stepped_gives_no_state_age() -> None:
    """A stage process's first output (before its first step) has no time (0): the state
    age the stats report is the age of stepped states only (a demo read a 1 382 s maximum,
    the machine's uptime)."""
    net, core = make(0.0)
    lag = _LaggingStage(core.stage, 0, (0.0, 0.0, 0.0))
    core.stage = lag  # type: ignore[assignment]
    core._inline = False  # publish first: tick 0 reads the state before any step (time 0)
    t0 = 1_382_000 * MS
    for k in range(10):
        net.deliver_due(t0 + k * MS)  # type: ignore[attr-defined]
        core.tick(t0 + k * MS)
    ages = core.stats()["state_age_ms"]
    assert ages["max"] == pytest.approx(1.0)  # the previous tick's step, 1 ms before
    core.close()
