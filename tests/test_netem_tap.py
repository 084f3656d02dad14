"""The emulator's kinematic tap and the wire helper it uses (find_sample_tail)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from netem.proxy import KinematicTap
from shared.wire.kinematic import (
    KIND_OPERATOR,
    KIND_REMOTE,
    ObjectState,
    OperatorSample,
    RemoteSample,
    encode_operator,
    encode_remote,
    find_sample_tail,
)


def _op(seq: int, n: int) -> bytes:
    objs = tuple(ObjectState(i, 1, (0.1 * i, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)) for i in range(n))
    return encode_operator(
        OperatorSample(
            0xBEEF,
            seq,
            7,
            (0.4, 0.0, 0.2),
            (0.0, 0.0, 0.0, 1.0),
            (0, 0, 0),
            (0, 0, 0),
            objects=objs,
        )
    )


def _remote(seq: int, n: int, vel: bool, torque: bool) -> bytes:
    v = (0.0, 0.0, 0.0) if vel else None
    objs = tuple(ObjectState(i, 1, (0.0, 0.1 * i, 0.0), (0.0, 0.0, 0.0, 1.0), v) for i in range(n))
    return encode_remote(
        RemoteSample(
            0xBEEF,
            seq,
            9,
            3,
            0,
            (0.4, 0.0, 0.2),
            (0.0, 0.0, 0.0, 1.0),
            (0.0, 0.0, 1.0),
            (0.0, 0.0, 0.0) if torque else None,
            v,
            objs,
        )
    )


@settings(max_examples=100, deadline=None)
@given(
    st.binary(max_size=40),
    st.integers(0, 2**32 - 2),
    st.integers(0, 6),
    st.booleans(),
    st.booleans(),
)
def test_a_sample_at_the_end_of_a_datagram_is_found(
    prefix: bytes, seq: int, n: int, vel: bool, torque: bool
) -> None:
    assert find_sample_tail(prefix + _op(seq, n)) == (KIND_OPERATOR, 0xBEEF, seq)
    assert find_sample_tail(prefix + _remote(seq, n, vel, torque)) == (KIND_REMOTE, 0xBEEF, seq)


def test_datagrams_without_a_sample_give_none() -> None:
    assert find_sample_tail(b"") is None
    assert find_sample_tail(b"\x00" * 200) is None
    assert find_sample_tail(_op(1, 2) + b"trailer") is None


def test_tap_records_only_kinematic_datagrams_per_direction() -> None:
    tap = KinematicTap(capacity=2)
    tap.record("a_to_b", b"hdr" + _op(5, 1), 100, 90)
    tap.record("a_to_b", b"not a sample", 110, 100)
    tap.record("b_to_a", b"hdr" + _remote(6, 2, True, False), 120, 101)
    tap.record("a_to_b", b"hdr" + _op(7, 1), 130, 125)
    tap.record("a_to_b", b"hdr" + _op(8, 1), 140, 131)  # capacity 2: the oldest goes
    j = tap.to_json()
    assert j["a_to_b"] == {
        "kind": [1, 1],
        "seq": [7, 8],
        "sent_ns": [130, 140],
        "received_ns": [125, 131],
    }
    assert j["b_to_a"] == {"kind": [2], "seq": [6], "sent_ns": [120], "received_ns": [101]}
