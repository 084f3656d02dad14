"""Tests of shared.wire: kinematic samples (binary) and model/control messages (msgpack)."""

from __future__ import annotations

import contextlib
import math
import random
from dataclasses import dataclass, replace
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from shared import wire
from shared.errors import WireError
from shared.keys import session_tag
from shared.wire import (
    FORCE_RESOLUTION_N,
    KIND_OPERATOR,
    KIND_REMOTE,
    POSITION_LIMIT_M,
    POSITION_RESOLUTION_M,
    SEQ_MAX,
    TORQUE_RESOLUTION_NM,
    VELOCITY_RESOLUTION_M_S,
    ClockProbe,
    ClockReply,
    GeometryUpdate,
    Heartbeat,
    Impedance,
    ImpedanceUpdate,
    ModelChunk,
    ObjectAdded,
    ObjectRemoved,
    ObjectState,
    OperatorSample,
    Primitive,
    RemoteSample,
    SceneSnapshot,
    SessionStart,
    SessionStop,
    SnapshotRequest,
    Status,
    TriangleMesh,
    decode_kinematic,
    decode_message,
    decode_operator,
    decode_remote,
    encode,
    encode_message,
    encoded_size,
)

IDENTITY = (0.0, 0.0, 0.0, 1.0)

# ---------------------------------------------------------------------------- strategies

u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
u64 = st.integers(0, 2**64 - 1)
send_time = st.integers(0, 2**63 - 1)  # a decoder refuses send times beyond int64
seqs = st.integers(0, SEQ_MAX)
positions = st.tuples(*[st.floats(wire.POSITION_MIN_M, POSITION_LIMIT_M)] * 3)
velocities = st.tuples(*[st.floats(-3.2768, 3.2767)] * 3)
forces = st.tuples(*[st.floats(-32.768, 32.767)] * 3)
torques = st.tuples(*[st.floats(-3.2768, 3.2767)] * 3)


@st.composite
def quaternions(draw: st.DrawFn) -> tuple[float, float, float, float]:
    comps = draw(
        st.tuples(*[st.floats(-1.0, 1.0, allow_subnormal=False)] * 4).filter(
            lambda q: sum(c * c for c in q) > 1e-6
        )
    )
    n = math.sqrt(sum(c * c for c in comps))
    x, y, z, w = (c / n for c in comps)
    return (x, y, z, w)


def object_states(with_velocity: bool) -> st.SearchStrategy[ObjectState]:
    return st.builds(
        ObjectState,
        object_id=u16,
        version=u32,
        position_m=positions,
        orientation_xyzw=quaternions(),
        velocity_m_s=velocities if with_velocity else st.none(),
    )


def unique_objects(with_velocity: bool, max_size: int = 4) -> st.SearchStrategy[Any]:
    return st.lists(
        object_states(with_velocity), max_size=max_size, unique_by=lambda o: o.object_id
    ).map(tuple)


operator_samples = st.builds(
    OperatorSample,
    session_tag=u16,
    seq=seqs,
    send_ns=send_time,
    ee_position_m=positions,
    ee_orientation_xyzw=quaternions(),
    ee_velocity_m_s=velocities,
    predicted_force_n=forces,
    buttons=st.integers(0, 15),
    engaged=st.booleans(),
    objects=unique_objects(False),
)


@st.composite
def remote_samples(draw: st.DrawFn) -> RemoteSample:
    has_vel = draw(st.booleans())
    return RemoteSample(
        session_tag=draw(u16),
        seq=draw(seqs),
        send_ns=draw(send_time),
        echo_seq=draw(st.none() | seqs),
        echo_hold_us=draw(st.integers(0, 0xFFFF)),
        ee_position_m=draw(positions),
        ee_orientation_xyzw=draw(quaternions()),
        tool_force_n=draw(forces),
        tool_torque_nm=draw(st.none() | torques),
        ee_velocity_m_s=draw(velocities) if has_vel else None,
        objects=draw(unique_objects(has_vel)),
        holding=draw(st.booleans()),
        monitor_intervening=draw(st.booleans()),
        in_contact=draw(st.booleans()),
    )


kinematic_samples = operator_samples | remote_samples()

# ---------------------------------------------------------------------------- comparison helpers


def angle_deg(q1: tuple[float, ...], q2: tuple[float, ...]) -> float:
    r = Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)
    return float(np.degrees(r.magnitude()))


def close_vec(a: tuple[float, ...], b: tuple[float, ...], resolution: float) -> bool:
    return all(abs(x - y) <= resolution / 2 + 1e-12 for x, y in zip(a, b, strict=True))


def assert_pose_close(
    p1: tuple[float, ...], q1: tuple[float, ...], p2: tuple[float, ...], q2: tuple[float, ...]
) -> None:
    assert close_vec(p1, p2, POSITION_RESOLUTION_M)
    assert angle_deg(q1, q2) <= 0.01
    assert abs(sum(c * c for c in q2) - 1.0) < 1e-9
    # canonical sign: the largest component (the rebuilt one) is positive
    assert max(q2) >= max(abs(c) for c in q2) - 1e-3


def assert_objects_close(a: tuple[ObjectState, ...], b: tuple[ObjectState, ...]) -> None:
    assert len(a) == len(b)
    for o, d in zip(a, b, strict=True):
        assert d.object_id == o.object_id
        assert d.version == o.version & 0xFFFF
        assert wire.version_matches(d.version, o.version)
        assert_pose_close(o.position_m, o.orientation_xyzw, d.position_m, d.orientation_xyzw)
        if o.velocity_m_s is None:
            assert d.velocity_m_s is None
        else:
            assert d.velocity_m_s is not None
            assert close_vec(o.velocity_m_s, d.velocity_m_s, VELOCITY_RESOLUTION_M_S)


def assert_stable(d: Any) -> None:
    """Re-encoding a decoded sample gives the same values; a quaternion with two equal largest
    components may come back with another component dropped: the same rotation within 0.01°."""
    d2 = decode_kinematic(encode(d))
    assert angle_deg(d.ee_orientation_xyzw, d2.ee_orientation_xyzw) <= 0.01
    for o, o2 in zip(d.objects, d2.objects, strict=True):
        assert angle_deg(o.orientation_xyzw, o2.orientation_xyzw) <= 0.01
    same_q = replace(
        d2,
        ee_orientation_xyzw=d.ee_orientation_xyzw,
        objects=tuple(
            replace(o2, orientation_xyzw=o.orientation_xyzw)
            for o, o2 in zip(d.objects, d2.objects, strict=True)
        ),
    )
    assert same_q == d


def op_sample(n_objects: int = 1, **kw: Any) -> OperatorSample:
    objects = tuple(
        ObjectState(i, 7, (0.1 * i, 0.2, 0.3), (0.0, 0.0, math.sin(0.2), math.cos(0.2)))
        for i in range(n_objects)
    )
    base = OperatorSample(
        session_tag=session_tag("lab"),
        seq=42,
        send_ns=123_456_789_000,
        ee_position_m=(0.4, -0.1, 0.25),
        ee_orientation_xyzw=IDENTITY,
        ee_velocity_m_s=(0.01, 0.0, -0.02),
        predicted_force_n=(0.0, 0.0, 2.5),
        buttons=0b1010,
        engaged=True,
        objects=objects,
    )
    return replace(base, **kw)


def rm_sample(n_objects: int = 1, velocities: bool = False, **kw: Any) -> RemoteSample:
    objects = tuple(
        ObjectState(
            i,
            7,
            (0.1 * i, 0.2, 0.3),
            IDENTITY,
            (0.001, 0.0, 0.0) if velocities else None,
        )
        for i in range(n_objects)
    )
    base = RemoteSample(
        session_tag=session_tag("lab"),
        seq=9,
        send_ns=5_000_000,
        echo_seq=41,
        echo_hold_us=350,
        ee_position_m=(0.4, -0.1, 0.25),
        ee_orientation_xyzw=IDENTITY,
        tool_force_n=(0.0, 0.1, 2.4),
        ee_velocity_m_s=(0.0, 0.0, 0.01) if velocities else None,
        objects=objects,
    )
    return replace(base, **kw)


# ---------------------------------------------------------------------------- kinematic: round trips


@given(operator_samples)
def test_operator_round_trip_within_resolution(s: OperatorSample) -> None:
    data = encode(s)
    assert len(data) == encoded_size(KIND_OPERATOR, len(s.objects))
    d = decode_operator(data)
    assert decode_kinematic(data) == d
    assert (d.session_tag, d.seq, d.send_ns, d.buttons, d.engaged) == (
        s.session_tag,
        s.seq,
        s.send_ns,
        s.buttons,
        s.engaged,
    )
    assert_pose_close(
        s.ee_position_m, s.ee_orientation_xyzw, d.ee_position_m, d.ee_orientation_xyzw
    )
    assert close_vec(s.ee_velocity_m_s, d.ee_velocity_m_s, VELOCITY_RESOLUTION_M_S)
    assert close_vec(s.predicted_force_n, d.predicted_force_n, FORCE_RESOLUTION_N)
    assert_objects_close(s.objects, d.objects)
    assert_stable(d)


@given(remote_samples())
def test_remote_round_trip_within_resolution(s: RemoteSample) -> None:
    data = encode(s)
    d = decode_remote(data)
    assert decode_kinematic(data) == d
    assert (d.session_tag, d.seq, d.send_ns, d.echo_seq, d.echo_hold_us) == (
        s.session_tag,
        s.seq,
        s.send_ns,
        s.echo_seq,
        s.echo_hold_us,
    )
    assert (d.holding, d.monitor_intervening, d.in_contact) == (
        s.holding,
        s.monitor_intervening,
        s.in_contact,
    )
    assert_pose_close(
        s.ee_position_m, s.ee_orientation_xyzw, d.ee_position_m, d.ee_orientation_xyzw
    )
    assert close_vec(s.tool_force_n, d.tool_force_n, FORCE_RESOLUTION_N)
    if s.tool_torque_nm is None:
        assert d.tool_torque_nm is None
    else:
        assert d.tool_torque_nm is not None
        assert close_vec(s.tool_torque_nm, d.tool_torque_nm, TORQUE_RESOLUTION_NM)
    if s.ee_velocity_m_s is None:
        assert d.ee_velocity_m_s is None
    else:
        assert d.ee_velocity_m_s is not None
        assert close_vec(s.ee_velocity_m_s, d.ee_velocity_m_s, VELOCITY_RESOLUTION_M_S)
    assert_objects_close(s.objects, d.objects)
    assert_stable(d)


def test_quaternion_angle_error_below_a_hundredth_of_a_degree() -> None:
    rots = Rotation.random(20000, random_state=1)
    worst = 0.0
    for q in rots.as_quat():
        s = op_sample(0, ee_orientation_xyzw=tuple(float(c) for c in q))
        d = decode_operator(encode(s))
        worst = max(worst, angle_deg(tuple(q), d.ee_orientation_xyzw))
    assert worst <= 0.01


def test_quaternion_angle_error_near_ties() -> None:
    """The worst case of smallest-three is all four components equal in magnitude."""
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(5000):
        base = np.array([0.5, 0.5, 0.5, 0.5]) * rng.choice([-1.0, 1.0], 4)
        q = base + rng.normal(scale=3e-5, size=4)
        q /= np.linalg.norm(q)
        d = decode_operator(encode(op_sample(0, ee_orientation_xyzw=tuple(float(c) for c in q))))
        worst = max(worst, angle_deg(tuple(q), d.ee_orientation_xyzw))
    assert worst <= 0.01


def test_quaternion_sign_is_canonical_and_zero_is_exact() -> None:
    d = decode_operator(encode(op_sample(0, ee_orientation_xyzw=(0.0, 0.0, 0.0, -1.0))))
    assert d.ee_orientation_xyzw == (0.0, 0.0, 0.0, 1.0)
    for i in range(4):
        q = [0.0] * 4
        q[i] = -1.0
        d = decode_operator(encode(op_sample(0, ee_orientation_xyzw=tuple(q))))
        expected = [0.0] * 4
        expected[i] = 1.0
        assert d.ee_orientation_xyzw == tuple(expected)


def test_slightly_non_unit_quaternion_is_normalised() -> None:
    q = (0.0, 0.0, 0.0, 1.0005)
    d = decode_operator(encode(op_sample(0, ee_orientation_xyzw=q)))
    assert d.ee_orientation_xyzw == IDENTITY


# ---------------------------------------------------------------------------- kinematic: sizes


def test_one_object_samples_are_64_bytes() -> None:
    assert len(encode(op_sample(1))) == 64
    assert len(encode(rm_sample(1))) == 64
    assert encoded_size(KIND_OPERATOR, 1) == 64
    assert encoded_size(KIND_REMOTE, 1) == 64


def test_sizes_with_ten_objects_and_optional_parts() -> None:
    assert len(encode(op_sample(10))) == 45 + 19 * 10 == 235
    assert len(encode(rm_sample(10))) == 235
    full = rm_sample(10, velocities=True, tool_torque_nm=(0.1, 0.0, 0.0))
    assert len(encode(full)) == encoded_size(KIND_REMOTE, 10, 0b11) == 45 + 12 + 25 * 10
    assert len(encode(rm_sample(0))) == encoded_size(KIND_REMOTE, 0) == 45
    assert len(encode(rm_sample(1, tool_torque_nm=(0.0, 0.0, 0.0)))) == 70


def test_encoded_size_rejects_bad_arguments() -> None:
    with pytest.raises(WireError):
        encoded_size(3, 1)
    with pytest.raises(WireError):
        encoded_size(KIND_OPERATOR, 256)
    with pytest.raises(WireError):
        encoded_size(KIND_OPERATOR, -1)


# ---------------------------------------------------------------------------- kinematic: semantics


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_each_axis_saturates(axis: int, sign: float) -> None:
    v = [0.5, -0.5, 0.25]
    v[axis] = sign * 1e6
    d = decode_operator(encode(op_sample(0, predicted_force_n=tuple(v))))
    expected = [0.5, -0.5, 0.25]
    expected[axis] = 32.767 if sign > 0 else -32.768
    assert d.predicted_force_n == pytest.approx(tuple(expected))


def test_saturation_of_velocity_force_torque_and_hold() -> None:
    s = op_sample(0, ee_velocity_m_s=(10.0, -10.0, 0.0), predicted_force_n=(100.0, -100.0, 1.0))
    d = decode_operator(encode(s))
    assert d.ee_velocity_m_s == pytest.approx((3.2767, -3.2768, 0.0))
    assert d.predicted_force_n == pytest.approx((32.767, -32.768, 1.0))
    r = rm_sample(0, tool_torque_nm=(9.0, -9.0, 0.0), echo_hold_us=10**9)
    dr = decode_remote(encode(r))
    assert dr.tool_torque_nm == pytest.approx((3.2767, -3.2768, 0.0))
    assert dr.echo_hold_us == 0xFFFF


def test_position_limits_and_resolution() -> None:
    edge = (POSITION_LIMIT_M, wire.POSITION_MIN_M, -POSITION_LIMIT_M)
    d = decode_operator(encode(op_sample(0, ee_position_m=edge)))
    assert d.ee_position_m == pytest.approx(edge, abs=1e-9)
    tiny = (POSITION_RESOLUTION_M, -POSITION_RESOLUTION_M, 2 * POSITION_RESOLUTION_M)
    d = decode_operator(encode(op_sample(0, ee_position_m=tiny)))
    assert d.ee_position_m == pytest.approx(tiny, abs=1e-12)
    for bad in [
        (42.0, 0.0, 0.0),
        (0.0, -42.0, 0.0),
        (0.0, 0.0, POSITION_LIMIT_M + 3e-6),
        (0.0, 0.0, wire.POSITION_MIN_M - 3e-6),
    ]:
        with pytest.raises(WireError, match="outside"):
            encode(op_sample(0, ee_position_m=bad))


def test_versions_keep_low_16_bits() -> None:
    s = op_sample(1)
    s = replace(s, objects=(replace(s.objects[0], version=0x12345),))
    d = decode_operator(encode(s))
    assert d.objects[0].version == 0x2345
    assert wire.kin_version(0x12345) == 0x2345
    assert wire.version_matches(d.objects[0].version, 0x12345)
    assert not wire.version_matches(d.objects[0].version, 0x12346)


def test_next_seq_skips_the_no_echo_marker() -> None:
    assert wire.next_seq(0) == 1
    assert wire.next_seq(SEQ_MAX - 1) == SEQ_MAX
    assert wire.next_seq(SEQ_MAX) == 0


def test_echo_none_round_trips() -> None:
    assert decode_remote(encode(rm_sample(0, echo_seq=None))).echo_seq is None
    assert decode_remote(encode(rm_sample(0, echo_seq=SEQ_MAX))).echo_seq == SEQ_MAX


def test_remote_flags_round_trip() -> None:
    r = rm_sample(2, velocities=True, holding=True, monitor_intervening=True, in_contact=True)
    data = encode(r)
    assert data[2] == 0b11110
    d = decode_remote(data)
    assert d.holding and d.monitor_intervening and d.in_contact


# ---------------------------------------------------------------------------- kinematic: encode errors

NAN = float("nan")
INF = float("inf")


@pytest.mark.parametrize(
    "change",
    [
        {"ee_position_m": (NAN, 0.0, 0.0)},
        {"ee_position_m": (INF, 0.0, 0.0)},
        {"ee_position_m": (0.0, 0.0)},
        {"ee_position_m": ("a", 0.0, 0.0)},
        {"ee_orientation_xyzw": (NAN, 0.0, 0.0, 1.0)},
        {"ee_orientation_xyzw": (0.0, 0.0, 0.0, INF)},
        {"ee_orientation_xyzw": (0.0, 0.0, 0.0, 0.9)},
        {"ee_orientation_xyzw": (0.0, 0.0, 0.0, 0.0)},
        {"ee_orientation_xyzw": (0.0, 0.0, 1.0)},
        {"ee_velocity_m_s": (NAN, 0.0, 0.0)},
        {"ee_velocity_m_s": (0.0, -INF, 0.0)},
        {"predicted_force_n": (0.0, 0.0, NAN)},
        {"predicted_force_n": None},
        {"session_tag": 0x10000},
        {"session_tag": -1},
        {"seq": SEQ_MAX + 1},
        {"seq": True},
        {"seq": 1.0},
        {"send_ns": -1},
        {"send_ns": 2**64},
        {"buttons": 16},
        {"objects": (ObjectState(0x10000, 0, (0.0, 0.0, 0.0), IDENTITY),)},
        {"objects": (ObjectState(1, 2**32, (0.0, 0.0, 0.0), IDENTITY),)},
        {"objects": (ObjectState(1, 0, (0.0, NAN, 0.0), IDENTITY),)},
        {"objects": (ObjectState(1, 0, (0.0, 0.0, 0.0), (1.0, 1.0, 0.0, 0.0)),)},
        {"objects": (ObjectState(1, 0, (0.0, 0.0, 0.0), IDENTITY, (0.0, 0.0, 0.0)),)},
        {"objects": (ObjectState(1, 0, (0.0, 0.0, 0.0), IDENTITY),) * 2},
        {"objects": tuple(ObjectState(i, 0, (0.0, 0.0, 0.0), IDENTITY) for i in range(256))},
    ],
)
def test_operator_encode_rejects_invalid_values(change: dict[str, Any]) -> None:
    with pytest.raises(WireError):
        encode(op_sample(1, **change))


@pytest.mark.parametrize(
    "change",
    [
        {"echo_seq": 0xFFFFFFFF},
        {"echo_seq": -1},
        {"echo_hold_us": -1},
        {"echo_hold_us": 1.5},
        {"tool_force_n": (NAN, 0.0, 0.0)},
        {"tool_torque_nm": (0.0, INF, 0.0)},
        {"ee_velocity_m_s": (0.0, 0.0, NAN)},
        # velocities must be all present or all absent
        {"ee_velocity_m_s": (0.0, 0.0, 0.0)},
        {"objects": (ObjectState(1, 0, (0.0, 0.0, 0.0), IDENTITY, (0.0, 0.0, 0.0)),)},
        {"objects": (ObjectState(1, 0, (99.0, 0.0, 0.0), IDENTITY),)},
    ],
)
def test_remote_encode_rejects_invalid_values(change: dict[str, Any]) -> None:
    with pytest.raises(WireError):
        encode(rm_sample(1, **change))


def test_remote_encode_rejects_non_finite_object_velocity() -> None:
    r = rm_sample(1, velocities=True)
    bad = replace(r, objects=(replace(r.objects[0], velocity_m_s=(NAN, 0.0, 0.0)),))
    with pytest.raises(WireError):
        encode(bad)


def test_encode_rejects_non_samples() -> None:
    with pytest.raises(WireError):
        encode(ObjectRemoved(1, 2))  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- kinematic: decode errors


def test_version_and_kind_mismatch() -> None:
    data = bytearray(encode(op_sample(1)))
    with pytest.raises(WireError, match="kind"):
        decode_remote(bytes(data))
    with pytest.raises(WireError, match="kind"):
        decode_operator(encode(rm_sample(1)))
    data[0] = 2
    with pytest.raises(WireError, match="version"):
        decode_kinematic(bytes(data))
    data[0] = 1
    data[1] = 3
    with pytest.raises(WireError, match="unknown"):
        decode_kinematic(bytes(data))


def test_reserved_bits_are_rejected() -> None:
    op = bytearray(encode(op_sample(1)))
    op[2] |= 0x20
    with pytest.raises(WireError, match="reserved"):
        decode_operator(bytes(op))
    rm = bytearray(encode(rm_sample(1)))
    rm[2] |= 0x80
    with pytest.raises(WireError, match="reserved"):
        decode_remote(bytes(rm))
    # bit 45 of the orientation field (byte 5 of the 6, bit 5) of the end-effector pose
    op = bytearray(encode(op_sample(1)))
    op[18 + 9 + 5] |= 0x20
    with pytest.raises(WireError, match="reserved bit 45"):
        decode_operator(bytes(op))


def test_malformed_quaternions_are_rejected() -> None:
    good = bytearray(encode(op_sample(0)))
    off = 18 + 9
    bad = bytearray(good)
    bad[off : off + 6] = (0x7FFF | (0x7FFF << 15) | (0x7FFF << 30) | (3 << 46)).to_bytes(
        6, "little"
    )
    with pytest.raises(WireError, match="32767"):
        decode_operator(bytes(bad))
    bad = bytearray(good)
    top = 32766
    bad[off : off + 6] = (top | (top << 15) | (16383 << 30) | (3 << 46)).to_bytes(6, "little")
    with pytest.raises(WireError, match="largest"):
        decode_operator(bytes(bad))


def test_wrong_lengths_are_rejected() -> None:
    for data in [encode(op_sample(1)), encode(rm_sample(1, velocities=True))]:
        with pytest.raises(WireError):
            decode_kinematic(data + b"\x00")
        for n in range(len(data)):
            with pytest.raises(WireError):
                decode_kinematic(data[:n])


def test_duplicate_ids_and_reserved_seq_are_rejected() -> None:
    samples: list[OperatorSample | RemoteSample] = [op_sample(2), rm_sample(2)]
    for s in samples:
        data = bytearray(encode(s))
        data[45 + 19 : 45 + 19 + 2] = data[45 : 45 + 2]
        with pytest.raises(WireError, match="duplicate"):
            decode_kinematic(bytes(data))
        data = bytearray(encode(s))
        data[6:10] = b"\xff\xff\xff\xff"
        with pytest.raises(WireError, match="seq"):
            decode_kinematic(bytes(data))


def test_decode_accepts_bytes_like_and_rejects_other_types() -> None:
    data = encode(op_sample(1))
    assert decode_kinematic(bytearray(data)) == decode_kinematic(memoryview(data))
    assert decode_operator(bytearray(data)) == decode_kinematic(data)
    assert decode_remote(bytearray(encode(rm_sample(1)))) == decode_kinematic(encode(rm_sample(1)))
    with pytest.raises(WireError):
        decode_kinematic("text")  # type: ignore[arg-type]


@given(st.binary(max_size=400))
def test_kinematic_garbage_raises_only_wire_error(data: bytes) -> None:
    for decode_fn in (decode_kinematic, decode_operator, decode_remote):
        with contextlib.suppress(WireError):
            decode_fn(data)


@given(st.binary(min_size=4, max_size=300))
def test_kinematic_garbage_with_valid_header_raises_only_wire_error(data: bytes) -> None:
    # force version and a plausible kind/n so the body parsers are exercised
    body = bytearray(data)
    body[0] = 1
    body[1] = 1 + body[1] % 2
    body[2] &= 0x1F
    body[3] %= 4
    with contextlib.suppress(WireError):
        decode_kinematic(bytes(body))


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(kinematic_samples, st.data())
def test_bit_flips_and_truncations_raise_only_wire_error(s: Any, data: st.DataObject) -> None:
    raw = bytearray(encode(s))
    bit = data.draw(st.integers(0, len(raw) * 8 - 1))
    raw[bit // 8] ^= 1 << (bit % 8)
    try:
        d = decode_kinematic(bytes(raw))
    except WireError:
        pass
    else:
        # whatever still decodes is a valid sample that encodes again
        assert_stable(d)
    cut = data.draw(st.integers(0, len(raw) - 1))
    with pytest.raises(WireError):
        decode_kinematic(encode(s)[:cut])


# ---------------------------------------------------------------------------- messages: strategies

finite = st.floats(allow_nan=False, allow_infinity=False)
nonneg = st.floats(0.0, 1e12, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-6, 1e6)
vec3 = st.tuples(finite, finite, finite)
roles = st.from_regex(r"\A[a-z][a-z0-9_-]{0,31}\Z")
sessions = st.from_regex(r"\A[A-Za-z0-9_-]{1,64}\Z")
short_text = st.text(max_size=64)


@st.composite
def unit_quats(draw: st.DrawFn) -> tuple[float, float, float, float]:
    q = draw(quaternions())
    n = math.sqrt(sum(c * c for c in q))
    x, y, z, w = (c / n for c in q)
    return (x, y, z, w)


primitives = st.one_of(
    st.builds(Primitive.box, positive, positive, positive),
    st.builds(Primitive.sphere, positive),
    st.builds(Primitive.cylinder, positive, positive),
    st.builds(Primitive.capsule, positive, positive),
    st.just(Primitive.plane()),
)


@st.composite
def meshes(draw: st.DrawFn) -> TriangleMesh:
    n = draw(st.integers(3, 20))
    m = draw(st.integers(1, 20))
    v = draw(
        st.lists(st.floats(-10, 10, width=32), min_size=3 * n, max_size=3 * n).map(
            lambda xs: np.array(xs, dtype=np.float32).reshape(-1, 3)
        )
    )
    i = draw(
        st.lists(st.integers(0, n - 1), min_size=3 * m, max_size=3 * m).map(
            lambda xs: np.array(xs, dtype=np.int64).reshape(-1, 3)
        )
    )
    return TriangleMesh.from_arrays(v, i)


geometries = primitives | meshes()
impedances = st.builds(Impedance, nonneg, nonneg, nonneg, nonneg)
json_scalars = st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | finite | short_text
json_values = st.recursive(
    json_scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(short_text, inner, max_size=4),
    max_leaves=10,
)
motions = st.none() | st.dictionaries(short_text, json_values, max_size=4)

objects_added = st.builds(
    ObjectAdded,
    object_id=u16,
    version=u32,
    name=st.text(min_size=1, max_size=32),
    geometry=geometries,
    impedance=impedances,
    position_m=vec3,
    orientation_xyzw=unit_quats(),
    static=st.booleans(),
    motion=motions,
)


@st.composite
def model_chunks(draw: st.DrawFn) -> ModelChunk:
    count = draw(st.integers(1, 2**32 - 1))
    payload = draw(st.binary(max_size=64))
    return ModelChunk(
        object_id=draw(u16),
        version=draw(u32),
        index=draw(st.integers(0, count - 1)),
        count=count,
        total_bytes=draw(st.integers(len(payload), 2**64 - 1)),
        data=payload,
    )


messages = st.one_of(
    objects_added,
    st.builds(ObjectRemoved, u16, u32),
    st.builds(GeometryUpdate, u16, u32, geometries),
    st.builds(ImpedanceUpdate, u16, u32, impedances),
    st.builds(
        SceneSnapshot,
        u32,
        st.lists(objects_added, max_size=3, unique_by=lambda o: o.object_id).map(tuple),
    ),
    model_chunks(),
    st.builds(SnapshotRequest, st.none() | st.lists(u16, unique=True, max_size=8).map(tuple)),
    st.builds(ClockProbe, u32, u64),
    st.builds(ClockReply, u32, u64, u64, u64),
    st.builds(Heartbeat, roles, u32, u64, short_text),
    st.builds(SessionStart, sessions, roles, u64),
    st.builds(SessionStop, sessions, roles, st.text(max_size=200)),
    st.builds(
        Status,
        roles,
        u64,
        st.dictionaries(st.text(min_size=1, max_size=16), st.integers(-(2**63), 2**63 - 1)),
        st.dictionaries(st.text(min_size=1, max_size=16), finite),
        st.text(max_size=100),
    ),
)


def normalise_json(v: Any) -> Any:
    if isinstance(v, list | tuple):
        return [normalise_json(x) for x in v]
    if isinstance(v, dict):
        return {k: normalise_json(x) for k, x in v.items()}
    return v


# ---------------------------------------------------------------------------- messages: round trips


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(messages)
def test_message_round_trip_is_exact(msg: Any) -> None:
    data = encode_message(msg)
    decoded = decode_message(data)
    assert type(decoded) is type(msg)
    assert decoded == msg
    assert encode_message(decoded) == data


def test_mesh_numpy_accessors() -> None:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    i = np.array([[0, 1, 2], [0, 1, 3]])
    mesh = TriangleMesh.from_arrays(v, i)
    assert (mesh.n_vertices, mesh.n_triangles) == (4, 2)
    got = decode_message(encode_message(GeometryUpdate(3, 1, mesh)))
    assert isinstance(got, GeometryUpdate) and isinstance(got.geometry, TriangleMesh)
    np.testing.assert_array_equal(got.geometry.vertices_array(), v.astype(np.float32))
    np.testing.assert_array_equal(got.geometry.indices_array(), i)
    assert got.geometry.vertices_array().dtype == np.float32
    assert got.geometry.indices_array().dtype == np.uint32


@pytest.mark.parametrize(
    ("vertices", "indices"),
    [
        (np.zeros((3, 2)), np.zeros((1, 3), dtype=int)),
        (np.zeros((3, 3)), np.zeros((3,), dtype=int)),
        (np.zeros((3, 3)), -np.ones((1, 3), dtype=int)),
        (np.zeros((3, 3)), np.zeros((1, 3), dtype=float)),
    ],
)
def test_mesh_from_arrays_rejects_bad_shapes(vertices: Any, indices: Any) -> None:
    with pytest.raises(WireError):
        TriangleMesh.from_arrays(vertices, indices)


def test_model_chunk_from_any_chunk_like_object() -> None:
    @dataclass(frozen=True)
    class Chunk:
        object_id: int
        version: int
        index: int
        count: int
        total_bytes: int
        data: bytes

    c = Chunk(4, 9, 1, 3, 30, b"0123456789")
    expected = ModelChunk(4, 9, 1, 3, 30, b"0123456789")
    assert ModelChunk.from_chunk(c) == expected
    assert decode_message(encode_message(c)) == expected
    with pytest.raises(WireError):
        encode_message(Chunk(4, 9, 1, 3, 30, 5))  # type: ignore[arg-type]


def test_model_chunk_from_the_priority_queue_chunk() -> None:
    from shared.priority import Chunk

    c = Chunk(object_id=4, version=9, index=0, count=1, total_bytes=3, data=b"abc")
    assert decode_message(encode_message(c)) == ModelChunk(4, 9, 0, 1, 3, b"abc")


def test_chunks_reassemble_a_large_message() -> None:
    rng = np.random.default_rng(0)
    mesh = TriangleMesh.from_arrays(
        rng.normal(size=(5000, 3)), rng.integers(0, 5000, size=(8000, 3))
    )
    whole = encode_message(GeometryUpdate(2, 5, mesh))
    size = 1000
    pieces = [whole[i : i + size] for i in range(0, len(whole), size)]
    chunks = [
        decode_message(encode_message(ModelChunk(2, 5, k, len(pieces), len(whole), p)))
        for k, p in enumerate(pieces)
    ]
    joined = b"".join(c.data for c in chunks if isinstance(c, ModelChunk))
    assert decode_message(joined) == GeometryUpdate(2, 5, mesh)


# ---------------------------------------------------------------------------- messages: encode errors

BOX = Primitive.box(0.1, 0.1, 0.1)
IMP = Impedance(1000.0, 5.0, 0.5, 1.0)


def added(**kw: Any) -> ObjectAdded:
    base = ObjectAdded(1, 1, "board", BOX, IMP, (0.0, 0.0, 0.0), IDENTITY, False, None)
    return replace(base, **kw)


GOOD_MESH = TriangleMesh.from_arrays(np.eye(3), [[0, 1, 2]])


@pytest.mark.parametrize(
    "msg",
    [
        added(object_id=-1),
        added(object_id=0x10000),
        added(version=2**32),
        added(version=True),
        added(name=""),
        added(name="x" * 257),
        added(name=5),
        added(position_m=(NAN, 0.0, 0.0)),
        added(position_m=(INF, 0.0, 0.0)),
        added(position_m=(0.0, 0.0)),
        added(position_m="abc"),
        added(orientation_xyzw=(0.0, 0.0, 0.0, 0.5)),
        added(orientation_xyzw=(0.0, 0.0, 0.0, 1.002)),
        added(orientation_xyzw=(0.0, 0.0, 0.0, NAN)),
        added(static=1),
        added(motion={"law": NAN}),
        added(motion={"law": INF}),
        added(motion={1: "x"}),
        added(motion={"x": object()}),
        added(motion={"x": 2**64}),
        added(motion=[1, 2]),
        added(motion={"a": {"b": {"c": {"d": {"e": {"f": {"g": {"h": {"i": 1}}}}}}}}}),
        added(impedance=Impedance(-1.0, 0.0, 0.0, 0.0)),
        added(impedance=Impedance(1.0, NAN, 0.0, 0.0)),
        added(impedance=Impedance(1.0, 0.0, -0.1, 0.0)),
        added(impedance=Impedance(1.0, 0.0, 0.0, -1.0)),
        added(impedance=Impedance(1.0, 0.0, 0.0, True)),
        added(impedance=(1.0, 0.0, 0.0, 0.0)),
        added(geometry="box"),
        added(geometry=Primitive("cone")),  # type: ignore[arg-type]
        added(geometry=Primitive("box")),
        added(geometry=Primitive("box", (0.1, 0.0, 0.1))),
        added(geometry=Primitive("box", (0.1, 0.1, 0.1), radius_m=0.1)),
        added(geometry=Primitive("sphere", radius_m=0.0)),
        added(geometry=Primitive("sphere", radius_m=-1.0)),
        added(geometry=Primitive("cylinder", radius_m=0.1)),
        added(geometry=Primitive("capsule", radius_m=0.1, height_m=NAN)),
        added(geometry=Primitive("plane", height_m=1.0)),
        added(geometry=TriangleMesh(b"\x00" * 35, b"\x00" * 12)),
        added(geometry=TriangleMesh(b"\x00" * 36, b"\x00" * 13)),
        added(geometry=TriangleMesh(b"", b"")),
        added(geometry=TriangleMesh(GOOD_MESH.vertices, np.array([[0, 1, 3]], "<u4").tobytes())),
        added(geometry=TriangleMesh(np.full(9, np.nan, "<f4").tobytes(), GOOD_MESH.indices)),
        added(geometry=TriangleMesh("abc", GOOD_MESH.indices)),  # type: ignore[arg-type]
        ObjectRemoved(1, -1),
        ImpedanceUpdate(1, 1, Impedance(INF, 0.0, 0.0, 0.0)),
        SceneSnapshot(1, (added(), added())),
        SceneSnapshot(1, (ObjectRemoved(1, 1),)),  # type: ignore[arg-type]
        SceneSnapshot(1, None),  # type: ignore[arg-type]
        ModelChunk(1, 1, 3, 3, 10, b"x"),
        ModelChunk(1, 1, 0, 0, 10, b"x"),
        ModelChunk(1, 1, 0, 1, 1, b"xy"),
        ModelChunk(1, 1, 0, 1, 2**64, b"x"),
        ModelChunk(1, 1, 0, 1, 1, "x"),  # type: ignore[arg-type]
        SnapshotRequest((1, 1)),
        SnapshotRequest((70000,)),
        SnapshotRequest(5),  # type: ignore[arg-type]
        ClockProbe(2**32, 0),
        ClockProbe(0, -5),
        ClockReply(0, 0, 0, 1.5),  # type: ignore[arg-type]
        Heartbeat("Operator", 1, 1, "ok"),
        Heartbeat("", 1, 1, "ok"),
        Heartbeat("operator", 1, 1, "x" * 65),
        SessionStart("bad/session", "operator", 1),
        SessionStart(5, "operator", 1),  # type: ignore[arg-type]
        SessionStop("lab", "remote", "x" * 5000),
        Status("remote", 1, {"": 1}),
        Status("remote", 1, {"a": 1.5}),  # type: ignore[dict-item]
        Status("remote", 1, {"a": 2**63}),
        Status("remote", 1, values={"a": NAN}),
        Status("remote", 1, values=[1.0]),  # type: ignore[arg-type]
        Status("remote", 1, text=None),  # type: ignore[arg-type]
    ],
)
def test_encode_message_rejects_invalid_messages(msg: Any) -> None:
    with pytest.raises(WireError):
        encode_message(msg)
    with pytest.raises(WireError):
        wire.check_message(msg)


def test_every_wire_struct_mirrors_its_dataclass() -> None:
    from dataclasses import fields

    import msgspec

    from shared.wire import messages as m

    def names(cls: type) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    for cls, kind in m._KINDS.items():
        assert kind.wire.__struct_fields__ == ("message_version", "message_tag", *names(cls))
    assert len({cls.TAG for cls in m._KINDS}) == len(m._KINDS)  # type: ignore[attr-defined]
    for cls, struct in [
        (Primitive, m._PrimitiveWire),
        (TriangleMesh, m._MeshWire),
        (Impedance, m._ImpedanceWire),
    ]:
        assert struct.__struct_fields__ == names(cls)
    assert (m._PrimitiveWire.__struct_config__.tag, m._MeshWire.__struct_config__.tag) == (0, 1)
    assert issubclass(m._Wire, msgspec.Struct)


# The bytes the hand-written msgpack encoder wrote for these before msgspec replaced it.
IMP = Impedance(1000.0, 5.0, 0.5, 1.0)
BOARD = ObjectAdded(
    3,
    70000,
    "board",
    Primitive.box(0.3, 0.2, 0.01),
    Impedance(2000.0, 5.0, 0.4, 0),  # an int for a float: sent as the double 0.0
    (0.5, 1, -0.25),
    (0.0, 0.0, 0.7071, 0.7071),
    True,
    {"law": "sine", "axis": (1.0, 0.0, 0.0), "period_s": 4},
)
BALL = ObjectAdded(
    4, 1, "ball", Primitive.sphere(0.03), IMP, (0.0, 0.0, 0.0), IDENTITY, False, None
)
GOLDEN: list[tuple[Any, str]] = [
    (
        ClockReply(77, 1_700_000_000_123_456_789, 2**64 - 1, 0),
        "9601114dcf17979cfe3d85cd15cfffffffffffffffff00",
    ),
    (
        Heartbeat("operator", 1234, 1_700_000_000_123_456_789, "engaged"),
        "960112a86f70657261746f72cd04d2cf17979cfe3d85cd15a7656e6761676564",
    ),
    (
        Status("remote", 5, {"monitor_intervening": 1, "neg": -3}, {"x": 1.5, "int": 2}, "ok"),
        "970115a672656d6f74650582b36d6f6e69746f725f696e74657276656e696e6701a36e6567fd82a178cb3ff8000000000000a3696e74cb4000000000000000a26f6b",
    ),
    (SnapshotRequest(None), "930107c0"),
    (SnapshotRequest((1, 300)), "9301079201cd012c"),
    (
        SessionStop("lab-7", "operator", "shutdown", 42),
        "960114a56c61622d37a86f70657261746f72a873687574646f776e2a",
    ),
    (ModelChunk(2, 5, 0, 3, 3000, b"\x00\x01"), "98010602050003cd0bb8c4020001"),
    (
        GeometryUpdate(2, 5, TriangleMesh.from_arrays(np.eye(3), [[0, 1, 2]])),
        "95010302059301c4240000803f0000000000000000000000000000803f0000000000000000000000000000803fc40c000000000100000002000000",
    ),
    (BOARD, "sha256:ccb88b8626201eb118f835c0d7715fc9f6dbfed17c5615c34071b4df82979e34"),
    (
        SceneSnapshot(9, (BOARD, BALL)),
        "sha256:5cb6ed667681bf963cebc497a98c15ac9c506c7615d7b80aa8c019f0376e23d0",
    ),
]


@pytest.mark.parametrize(("msg", "expected"), GOLDEN)
def test_encoding_is_byte_for_byte_what_it_was(msg: Any, expected: str) -> None:
    import hashlib

    data = encode_message(msg)
    got = (
        "sha256:" + hashlib.sha256(data).hexdigest()
        if expected.startswith("sha256:")
        else data.hex()
    )
    assert got == expected
    assert encode_message(decode_message(data)) == data


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(messages)
def test_encoding_is_what_msgpack_python_packs(msg: Any) -> None:
    """The wire is plain msgpack as msgpack-python writes it (use_bin_type=True): shortest
    ints, float64 floats, str and bin, so that the bytes did not change with the encoder."""
    data = encode_message(msg)
    assert pack(msgpack.unpackb(data, raw=False, strict_map_key=True)) == data


def test_encode_message_rejects_non_messages() -> None:
    with pytest.raises(WireError):
        encode_message(op_sample(1))  # type: ignore[arg-type]
    with pytest.raises(WireError):
        encode_message({"tag": 1})  # type: ignore[arg-type]


def test_encode_message_accepts_numpy_scalars_and_int_floats() -> None:
    msg = added(
        object_id=np.uint16(3),
        position_m=(np.float32(0.5), 1, np.float64(2.0)),
        impedance=Impedance(1000, 0, 0, 0),
    )
    got = decode_message(encode_message(msg))
    assert isinstance(got, ObjectAdded)
    assert got.object_id == 3 and type(got.object_id) is int
    assert got.position_m == (0.5, 1.0, 2.0) and all(type(c) is float for c in got.position_m)


def test_hand_written_quaternion_is_accepted_as_given() -> None:
    msg = added(orientation_xyzw=(0.0, 0.0, 0.7071, 0.7071))
    assert decode_message(encode_message(msg)) == msg


def test_motion_tuples_come_back_as_lists() -> None:
    msg = added(motion={"law": "sine", "axis": (1.0, 0.0, 0.0), "period_s": 4})
    got = decode_message(encode_message(msg))
    assert isinstance(got, ObjectAdded)
    assert got.motion == {"law": "sine", "axis": [1.0, 0.0, 0.0], "period_s": 4}


# ---------------------------------------------------------------------------- messages: decode errors


def pack(obj: Any) -> bytes:
    out: bytes = msgpack.packb(obj, use_bin_type=True)
    return out


BOX_WIRE = [0, "box", [0.1, 0.1, 0.1], None, None]
ADDED_BODY = [
    1,
    1,
    "n",
    BOX_WIRE,
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
    False,
    None,
]


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\xc1",
        pack([1, 2, 1]) + b"\x00",
        pack({"a": 1}),
        pack([1]),
        pack([2, 2, 1, 1]),
        pack([True, 2, 1, 1]),
        pack([1, 99, 1, 1]),
        pack([1, "2", 1, 1]),
        pack([1, 2, 1]),
        pack([1, 2, 1, 1, 1]),
        pack([1, 2, 1.0, 1]),
        pack([1, 2, True, 1]),
        pack([1, 1, *ADDED_BODY[:4], [1.0, 0.0, 0.0], *ADDED_BODY[5:]]),
        pack([1, 1, *ADDED_BODY[:3], [0, "cone", None, None, None], *ADDED_BODY[4:]]),
        pack([1, 1, *ADDED_BODY[:3], [0, "box", None, None, None], *ADDED_BODY[4:]]),
        pack([1, 1, *ADDED_BODY[:3], [True, "box", [1, 1, 1], None, None], *ADDED_BODY[4:]]),
        pack([1, 1, *ADDED_BODY[:3], [2, b"", b""], *ADDED_BODY[4:]]),
        pack([1, 1, *ADDED_BODY[:3], [1, "v", b""], *ADDED_BODY[4:]]),
        pack([1, 1, *ADDED_BODY[:3], "box", *ADDED_BODY[4:]]),
        pack([1, 1, *ADDED_BODY[:6], [0.0, 0.0, 0.0, 2.0], *ADDED_BODY[7:]]),
        pack([1, 1, *ADDED_BODY[:8], [1, 2]]),
        pack([1, 1, *ADDED_BODY[:8], {"a": msgpack.ExtType(5, b"x")}]),
        pack([1, 5, 1, [ADDED_BODY, ADDED_BODY]]),
        pack([1, 5, 1, [[1, 2]]]),
        pack([1, 6, 1, 1, 2, 2, 10, b"x"]),
        pack([1, 6, 1, 1, 0, 1, 0, b"x"]),
        pack([1, 6, 1, 1, 0, 1, 10, "x"]),
        pack([1, 7, [1, 1]]),
        pack([1, 7, "x"]),
        pack([1, 18, "r", 1, 1, 5]),
        pack([1, 21, "remote", 1, {"a": 1}, {"b": "x"}, ""]),
        pack([1, 21, "remote", 1, {"a": 1}, {"b": 1.0}, b"bytes"]),
        pack([1, 19, "no/slash", "operator", 1]),
        b"\x93\x01\x10\xa1\xff",  # invalid UTF-8 in a str
        b"\x82\x01\x02\x01\x02",  # map with int keys (strict_map_key)
        b"\xdd\xff\xff\xff\xff",  # array claiming 4G elements
        b"\x91" * 5000,  # nesting beyond msgpack's stack
        b"\xd6\xff\x00\x00\x00\x00",  # a msgpack timestamp ext at top level
        # What msgspec < 0.23 let out as TypeError or UnicodeDecodeError (hence its bound):
        b"\x81\xd4\x00\x00\x00",  # a map keyed by an ext
        b"\x9b" + b"".join(pack(x) for x in [1, 1, *ADDED_BODY[:8]]) + b"\x81\xa1a\x81\x91\x80\x00",
        pack([1, 18, "r", 1, 1, "x"]).replace(b"\xa1x", b"\xa1\xff"),  # invalid UTF-8 in a str
        pack([1, 21, "remote", 1, {"x": 1}, {}, ""]).replace(b"\xa1x", b"\xa1\xff"),  # in a key
    ],
)
def test_decode_message_rejects_invalid_data(data: bytes) -> None:
    with pytest.raises(WireError):
        decode_message(data)


# One representative malformed field per message kind: the WireError names the field.
SPHERE_WIRE = [0, "sphere", None, 0.05, None]
MALFORMED_FIELD: list[tuple[list[Any], str]] = [
    (
        [1, 1, *ADDED_BODY[:3], [0, "sphere", None, -1.0, None], *ADDED_BODY[4:]],
        "ObjectAdded.geometry.radius_m = -1.0: Expected `float` > 0.0",
    ),
    ([1, 2, 70000, 1], "ObjectRemoved.object_id = 70000: Expected `int` <= 65535"),
    ([1, 3, 1, 1, [1, b"\x00" * 12, b"\x00" * 13]], "GeometryUpdate.geometry: 12 vertex bytes"),
    (
        [1, 4, 1, 1, [1.0, -1.0, 0.0, 0.0]],
        "ImpedanceUpdate.impedance.damping_n_s_m = -1.0: Expected `float` >= 0.0",
    ),
    (
        [1, 5, 1, [ADDED_BODY, [2, *ADDED_BODY[1:4], [1.0, 0.0, math.nan, 0.0], *ADDED_BODY[5:]]]],
        "SceneSnapshot.objects[1].impedance.friction = nan",
    ),
    ([1, 6, 1, 1, 0, 1, 10, "x"], "ModelChunk.data = 'x': Expected `bytes`, got `str`"),
    ([1, 7, [1, -1]], "SnapshotRequest.object_ids[1] = -1: Expected `int` >= 0"),
    ([1, 16, 1, -5], "ClockProbe.t1_ns = -5: Expected `int` >= 0"),
    ([1, 17, 1, 1, 1, 1.5], "ClockReply.t3_ns = 1.5: Expected `int`, got `float`"),
    ([1, 18, "Operator", 1, 1, "ok"], "Heartbeat.role = 'Operator': Expected `str` matching"),
    ([1, 19, "lab", "operator", True], "SessionStart.epoch = True: Expected `int`, got `bool`"),
    ([1, 20, "lab", "remote", "x" * 5000, 1], "SessionStop.reason = 'xxx"),
    (
        [1, 21, "remote", 1, {"a": 1}, {"b": math.inf}, ""],
        "Status.values['b'] = inf: Expected a finite `float`",
    ),
]


def test_every_message_kind_has_a_malformed_field_case() -> None:
    from shared.wire import messages as m

    assert {body[1] for body, _ in MALFORMED_FIELD} == set(m._BY_TAG)


@pytest.mark.parametrize(("body", "expected"), MALFORMED_FIELD)
def test_each_message_kind_names_its_malformed_field(body: list[Any], expected: str) -> None:
    with pytest.raises(WireError) as e:
        decode_message(pack(body))
    assert str(e.value).startswith(expected)


def test_encode_errors_name_the_field_of_a_nested_object() -> None:
    bad = replace(BALL, impedance=Impedance(1.0, 0.0, -0.5, 0.0))
    with pytest.raises(
        WireError, match=r"^SceneSnapshot\.objects\[1\]\.impedance\.friction = -0\.5"
    ):
        encode_message(SceneSnapshot(1, (BOARD, bad)))
    with pytest.raises(
        WireError, match=r"^SceneSnapshot\.objects\[0\]: orientation_xyzw = .* unit"
    ):
        encode_message(SceneSnapshot(1, (replace(BALL, orientation_xyzw=(0.0, 0.0, 0.0, 2.0)),)))


def test_motion_nested_beyond_the_decoders_stack_is_a_wire_error() -> None:
    fields = b"".join(pack(x) for x in [1, 1, *ADDED_BODY[:8]])
    for depth in (20, 5000, 100_000):
        data = b"\x9b" + fields + b"\x81\xa1a" + b"\x91" * depth + b"\xc0"
        with pytest.raises(WireError, match="nested"):
            decode_message(data)


def test_decode_message_rejects_non_bytes() -> None:
    with pytest.raises(WireError):
        decode_message("hello")  # type: ignore[arg-type]


def test_decode_message_accepts_bytes_like() -> None:
    data = encode_message(ClockProbe(1, 2))
    assert decode_message(bytearray(data)) == ClockProbe(1, 2)
    assert decode_message(memoryview(data)) == ClockProbe(1, 2)


@given(st.binary(max_size=300))
def test_message_garbage_raises_only_wire_error(data: bytes) -> None:
    with contextlib.suppress(WireError):
        decode_message(data)


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(messages, st.data())
def test_message_bit_flips_and_truncations_raise_only_wire_error(
    msg: Any, data: st.DataObject
) -> None:
    raw = bytearray(encode_message(msg))
    bit = data.draw(st.integers(0, len(raw) * 8 - 1))
    raw[bit // 8] ^= 1 << (bit % 8)
    with contextlib.suppress(WireError):
        decode_message(bytes(raw))
    cut = data.draw(st.integers(0, len(raw) - 1))
    with pytest.raises(WireError):
        decode_message(encode_message(msg)[:cut])


def test_deterministic_fuzz_of_structured_messages() -> None:
    """Random well-formed msgpack values in message position: never anything but WireError."""
    rng = random.Random(0)

    def value(depth: int) -> Any:
        choice = rng.randrange(9 if depth < 3 else 6)
        if choice == 0:
            return None
        if choice == 1:
            return rng.random() < 0.5
        if choice == 2:
            return rng.randrange(-(2**40), 2**40)
        if choice == 3:
            return rng.choice([0.0, 1.5, -2.0, float("nan"), float("inf")])
        if choice == 4:
            return rng.choice(["", "box", "operator", "lab", "x" * 70])
        if choice == 5:
            return bytes(rng.randrange(256) for _ in range(rng.choice([0, 12, 13, 36])))
        if choice == 6:
            return [value(depth + 1) for _ in range(rng.randrange(6))]
        if choice == 7:
            return {str(rng.randrange(5)): value(depth + 1) for _ in range(rng.randrange(3))}
        return [0, "box", [0.1, 0.1, 0.1], None, None]

    rejected = 0
    for _ in range(3000):
        tag = rng.choice([1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21])
        body = [value(0) for _ in range(rng.randrange(8))]
        try:
            decode_message(pack([1, tag, *body]))
        except WireError:
            rejected += 1
    assert rejected > 0


msgpack_scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.floats()
    | st.text(max_size=70)
    | st.binary(max_size=40)
    | st.builds(msgpack.ExtType, st.integers(0, 127), st.binary(max_size=8))
    | st.builds(msgpack.Timestamp, st.integers(0, 2**32 - 1))
)
map_keys = (
    st.none() | st.booleans() | st.integers(-5, 5) | st.text(max_size=8) | st.binary(max_size=4)
)
msgpack_values = st.recursive(
    msgpack_scalars,
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(map_keys, inner, max_size=4),
    max_leaves=30,
)
TAGS = sorted({1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21})


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(msgpack_values)
def test_random_msgpack_values_raise_only_wire_error(value: Any) -> None:
    with contextlib.suppress(WireError):
        decode_message(pack(value))


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(TAGS), st.lists(msgpack_values, max_size=10))
def test_random_msgpack_fields_raise_only_wire_error(tag: int, body: list[Any]) -> None:
    with contextlib.suppress(WireError):
        decode_message(pack([1, tag, *body]))


def _paths(tree: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path to a node of an unpacked msgpack value (list indices, map keys)."""
    items = (
        enumerate(tree)
        if isinstance(tree, list)
        else tree.items()
        if isinstance(tree, dict)
        else ()
    )
    return [path] + [p for k, x in items for p in _paths(x, (*path, k))]


def _replaced(tree: Any, path: tuple[Any, ...], value: Any) -> Any:
    if not path:
        return value
    tree[path[0]] = _replaced(tree[path[0]], path[1:], value)
    return tree


@settings(suppress_health_check=[HealthCheck.too_slow])
@given(messages, msgpack_values, st.data())
def test_a_valid_message_with_any_part_replaced_raises_only_wire_error(
    msg: Any, value: Any, data: st.DataObject
) -> None:
    """Random msgpack values where the schema expects something else, at every depth."""
    tree = msgpack.unpackb(encode_message(msg), raw=False, strict_map_key=False)
    path = data.draw(st.sampled_from(_paths(tree)))
    with contextlib.suppress(WireError):
        decode_message(pack(_replaced(tree, path, value)))


def test_decode_expected_counts_garbage_and_other_kinds_as_malformed() -> None:
    from shared.wire.messages import Heartbeat, Status, decode_expected, encode_message

    counters = {"malformed_dropped": 0}
    st = Status("remote", 5, {"a": 1}, {"x": 1.5}, "ok")
    assert decode_expected(encode_message(st), Status, counters) == st
    assert decode_expected(b"\xff\x00garbage", Status, counters) is None
    assert decode_expected(encode_message(Heartbeat("remote", 1, 2, "x")), Status, counters) is None
    assert counters["malformed_dropped"] == 2


def test_a_send_time_beyond_int64_is_refused_at_decode() -> None:
    """The wire's send time is u64, every consumer keeps times in int64: a sample claiming
    >= 2**63 ns is malformed (teleop-bench faults' mutated samples crashed the operator's
    loop-B ring with one)."""
    import struct

    from shared.errors import WireError as _WireError
    from shared.wire.kinematic import (
        OperatorSample,
        RemoteSample,
        decode_operator,
        decode_remote,
        encode_operator,
        encode_remote,
    )

    q = (0.0, 0.0, 0.0, 1.0)
    op = encode_operator(OperatorSample(1, 5, 7, (0.1, 0.0, 0.2), q, (0, 0, 0), (0, 0, 0)))
    rm = encode_remote(RemoteSample(1, 5, 7, None, 0, (0.1, 0.0, 0.2), q, (0, 0, 0)))
    for data, decode in ((op, decode_operator), (rm, decode_remote)):
        assert decode(data).send_ns == 7
        at = data.find(struct.pack("<Q", 7))
        assert at > 0
        bad = data[:at] + struct.pack("<Q", 2**63) + data[at + 8 :]
        with pytest.raises(_WireError, match="send_ns"):
            decode(bad)
