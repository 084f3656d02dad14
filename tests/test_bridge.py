"""The device-bridge binary format."""

from __future__ import annotations

import pytest

from operator_daemon import bridge as b
from shared.errors import WireError


def test_roundtrip_and_sizes() -> None:
    s = b.BridgeState(
        7, 123, (0.1, -0.2, 0.3), (0.0, 0.0, 0.0, 1.0), (0.01, 0.0, -0.5), buttons=5, engaged=True
    )
    data = b.encode_state(s)
    assert len(data) == 56
    got = b.decode_state(data)
    assert got.seq == 7 and got.buttons == 5 and got.engaged
    assert got.position_m == pytest.approx(s.position_m, abs=1e-7)
    f = b.BridgeForce(3, 7, 999, (1.0, 2.0, -3.0), saturated=True)
    data = b.encode_force(f)
    assert len(data) == 36
    assert b.decode_force(data) == f


def test_malformed_messages_raise_wire_error_only() -> None:
    good = b.encode_state(b.BridgeState(1, 0, (0, 0, 0), (0, 0, 0, 1), (0, 0, 0)))
    for bad in (good[:-1], b"\x02" + good[1:], good[:3] + b"\x02" + good[4:], b""):
        with pytest.raises(WireError):
            b.decode_state(bad)
    with pytest.raises(WireError, match="unit"):
        b.decode_state(b.encode_state(b.BridgeState(1, 0, (0, 0, 0), (0, 0, 0, 2.0), (0, 0, 0))))
    with pytest.raises(WireError, match="non-finite"):
        b.encode_force(b.BridgeForce(0, 0, 0, (float("nan"), 0.0, 0.0)))
    with pytest.raises(WireError):
        b.decode_force(b.encode_force(b.BridgeForce(0, 0, 0, (0.0, 0.0, 0.0)))[:-2])
