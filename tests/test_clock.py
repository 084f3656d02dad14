"""Tests of shared.clock: NTP offset/delay, the 8-probe filter, RFC 6298 RTT, echo RTT."""

from __future__ import annotations

import random

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared.clock import SEQ_MODULUS, ClockFilter, EchoRtt, RttEstimator, ntp_sample

ns = st.integers(min_value=0, max_value=10**15)
delays = st.integers(min_value=0, max_value=10**9)


def probe(local_t1: int, offset: int, up: int, down: int, hold: int) -> tuple[int, int, int, int]:
    """Timestamps of a probe on a path with ``up``/``down`` one-way delays."""
    t1 = local_t1
    t2 = t1 + up + offset
    t3 = t2 + hold
    t4 = t3 - offset + down
    return t1, t2, t3, t4


def test_ntp_sample_textbook_numbers() -> None:
    # remote ahead by 1000, 10 up, 30 down, held 5: θ = ½[(1010) + (1005-1045+...)]
    t1, t2, t3, t4 = probe(100, 1000, 10, 30, 5)
    offset, delay = ntp_sample(t1, t2, t3, t4)
    assert delay == 40
    assert offset == 1000 + (10 - 30) // 2  # asymmetry shows up as half the difference


@given(t1=ns, offset=st.integers(-(10**12), 10**12), d=delays, hold=delays)
def test_ntp_sample_symmetric_path_recovers_offset_exactly(
    t1: int, offset: int, d: int, hold: int
) -> None:
    got_offset, got_delay = ntp_sample(*probe(t1, offset, d, d, hold))
    assert got_offset == offset
    assert got_delay == 2 * d


@given(t1=ns, offset=st.integers(-(10**12), 10**12), up=delays, down=delays, hold=delays)
def test_ntp_offset_error_is_bounded_by_half_the_delay(
    t1: int, offset: int, up: int, down: int, hold: int
) -> None:
    got_offset, got_delay = ntp_sample(*probe(t1, offset, up, down, hold))
    assert got_delay == up + down
    assert abs(got_offset - offset) <= got_delay // 2 + 1


def test_filter_trusts_smallest_delay_of_last_eight() -> None:
    f = ClockFilter()
    assert not f.has_estimate
    assert f.best is None
    assert (f.offset_ns, f.delay_ns) == (0, 0)
    offset = 5_000_000
    # one clean probe (1 ms each way) then congested ones with asymmetric queueing
    assert f.add(*probe(0, offset, 1_000_000, 1_000_000, 10_000))
    for i in range(1, 8):
        assert f.add(*probe(i * 10**8, offset, 1_000_000 + i * 3_000_000, 1_000_000, 10_000))
    assert f.has_estimate
    assert f.offset_ns == offset
    assert f.delay_ns == 2_000_000
    assert f.error_bound_ns == 1_000_000
    # a ninth probe pushes the clean one out of the window: best is now the next-smallest
    assert f.add(*probe(9 * 10**8, offset, 20_000_000, 1_000_000, 0))
    assert f.delay_ns == 2_000_000 + 3_000_000
    assert f.offset_ns == offset + 3_000_000 // 2


def test_filter_rejects_corrupt_probes() -> None:
    f = ClockFilter()
    assert not f.add(100, 50, 60, 90)  # t4 < t1
    assert not f.add(0, 100, 50, 200)  # t3 < t2
    assert not f.add(0, 0, 1000, 10)  # held longer than the round trip: δ < 0
    assert not f.has_estimate
    with pytest.raises(ValueError, match="got 0"):
        ClockFilter(size=0)


def test_filter_ties_prefer_newest_probe() -> None:
    f = ClockFilter()
    f.add(*probe(0, 100, 10, 10, 0))
    f.add(*probe(1000, 200, 10, 10, 0))
    assert f.offset_ns == 200


def test_conversions_and_one_way_delays_asymmetric_path() -> None:
    offset = -123_456_789
    up, down = 7_000_000, 3_000_000
    f = ClockFilter()
    # a probe with equal delays gives the true offset; data then flows asymmetrically
    f.add(*probe(10**9, offset, 2_000_000, 2_000_000, 0))
    assert f.to_remote(f.to_local(42)) == 42
    assert f.to_local(1_000 + offset) == 1_000
    local_send = 2 * 10**9
    remote_arrival = local_send + offset + up
    assert f.outgoing_delay_ns(local_send, remote_arrival) == up
    remote_send = 3 * 10**9 + offset
    local_arrival = 3 * 10**9 + down
    assert f.incoming_delay_ns(remote_send, local_arrival) == down


def test_rtt_estimator_follows_rfc6298() -> None:
    r = RttEstimator()
    assert not r.has_estimate
    assert r.srtt_ns == 0.0
    assert r.percentile_ns(50) is None
    assert r.min_ns is None and r.last_ns is None
    r.update(100)
    assert (r.srtt_ns, r.rttvar_ns) == (100.0, 50.0)
    r.update(200)
    # RTTVAR uses the old SRTT: 0.75*50 + 0.25*|100-200| = 62.5; SRTT = 0.875*100 + 25 = 112.5
    assert r.rttvar_ns == pytest.approx(62.5)
    assert r.srtt_ns == pytest.approx(112.5)
    r.update(40)
    assert r.min_ns == 40 and r.last_ns == 40 and r.count == 3
    assert r.rto_ns(granularity_ns=1) == pytest.approx(r.srtt_ns + 4 * r.rttvar_ns)
    assert r.rto_ns(granularity_ns=10**6) == pytest.approx(r.srtt_ns + 10**6)
    assert r.rto_ns(min_rto_ns=10**9) == 10**9
    with pytest.raises(ValueError, match="got -1"):
        r.update(-1)
    with pytest.raises(ValueError, match="got 0"):
        RttEstimator(window=0)


def test_rtt_estimator_converges_and_percentiles() -> None:
    rng = random.Random(1)
    r = RttEstimator(window=100)
    for _ in range(2000):
        r.update(10_000_000 + rng.randrange(0, 1_000_001))
    assert r.srtt_ns == pytest.approx(10_500_000, rel=0.03)
    p0, p50, p100 = (r.percentile_ns(q) for q in (0, 50, 100))
    assert p0 is not None and p50 is not None and p100 is not None
    assert 10_000_000 <= p0 <= p50 <= p100 <= 11_000_000
    r2 = RttEstimator()
    for v in (1, 2, 3, 4):
        r2.update(v)
    assert r2.percentile_ns(50) == pytest.approx(2.5)
    with pytest.raises(ValueError, match="got 101"):
        r2.percentile_ns(101)


def test_echo_rtt_measures_and_feeds_estimator() -> None:
    est = RttEstimator()
    echo = EchoRtt(capacity=16, estimator=est)
    for seq in range(10):
        echo.on_sent(seq, 1_000_000 * seq)
    # sample 3 sent at 3 ms, held 250 µs by the peer, echo back at 13.25 ms: RTT 10 ms
    assert echo.on_echo(3, 250, 13_250_000) == 10_000_000
    assert est.last_ns == 10_000_000
    # the same seq echoed again (no newer sample reached the peer) is not a new measurement
    assert echo.on_echo(3, 1250, 14_250_000) is None
    assert est.count == 1
    assert echo.on_echo(42, 0, 50_000_000) is None  # never sent
    assert echo.on_echo(5, 10_000, 6_000_000) is None  # hold longer than the round trip
    assert echo.on_echo(5, -1, 9_000_000) is None  # nonsense hold time
    assert EchoRtt().on_echo(1, 0, 5) is None
    with pytest.raises(ValueError, match="got 0"):
        EchoRtt(capacity=0)


def test_echo_rtt_forgets_too_old_and_handles_wrap() -> None:
    echo = EchoRtt(capacity=8)
    for seq in range(20):
        echo.on_sent(seq, seq * 1000)
    assert echo.on_echo(2, 0, 100_000) is None  # overwritten by seq 10 and 18
    assert echo.on_echo(19, 0, 20_000) == 1000
    top = SEQ_MODULUS - 2
    for i in range(4):
        echo.on_sent(top + i, 10**9 + i * 1000)  # ... 2**32-2, 2**32-1, 0, 1 on the wire
    assert echo.on_echo(1, 0, 10**9 + 3000 + 500) == 500
    assert echo.on_echo(SEQ_MODULUS - 1, 0, 10**9 + 1000 + 700) == 700
