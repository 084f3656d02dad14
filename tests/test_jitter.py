"""Tests of shared.jitter in simulated time: a 1 kHz sender, seeded delay variation, a receiver
ticking once per period (pushing what has arrived, then popping until None)."""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.config import validate
from shared.errors import ConfigError
from shared.jitter import SEQ_MODULUS, JitterBuffer, JitterConfig, PushResult, Release

P = 1_000_000  # 1 kHz
T0 = 5_000_000_000  # sender clock at seq 0
OFFSET = 123_456_789_000  # receiver clock − sender clock: the buffer must not care

Arrival = tuple[int, int, int]  # (arrival_ns, seq, send_ns)


def arrivals(
    n: int,
    delay_ns: Callable[[int], int],
    *,
    first_seq: int = 0,
    drop: Callable[[int], bool] = lambda i: False,
    offset_ns: int = OFFSET,
) -> list[Arrival]:
    """Sample i has sequence number first_seq + i (mod 2**32), sent at T0 + i·P."""
    out = []
    for i in range(n):
        if drop(i):
            continue
        send = T0 + i * P
        out.append((send + offset_ns + delay_ns(i), (first_seq + i) % SEQ_MODULUS, send))
    out.sort()
    return out


def run(
    jb: JitterBuffer[int],
    items: Sequence[Arrival],
    *,
    end_ns: int | None = None,
    tick_phase_ns: int = 300_000,
    on_tick: Callable[[int, JitterBuffer[int]], None] | None = None,
) -> tuple[list[Release[int]], dict[int, PushResult]]:
    """Tick every period from the first arrival to ``end_ns`` (default: the last arrival)."""
    releases: list[Release[int]] = []
    results: dict[int, PushResult] = {}
    i = 0
    t = items[0][0] - items[0][0] % P + tick_phase_ns
    stop = items[-1][0] if end_ns is None else end_ns
    while t <= stop or i < len(items):
        while i < len(items) and items[i][0] <= t:
            arrival, seq, send = items[i]
            results[seq] = jb.push(seq, send, arrival, seq)
            i += 1
        while (r := jb.pop(t)) is not None:
            releases.append(r)
        if on_tick is not None:
            on_tick(t, jb)
        t += P
    return releases, results


def real(releases: Sequence[Release[int]]) -> list[Release[int]]:
    return [r for r in releases if not r.concealed]


def assert_grid_exact(releases: Sequence[Release[int]]) -> None:
    """Slots are exactly one period apart, real samples come in strictly increasing order, and
    the delay (playout − send) of real samples changes only by the reported steps."""
    assert releases
    slots = [r.playout_ns for r in releases]
    assert {b - a for a, b in zip(slots, slots[1:], strict=False)} <= {P}
    seqs = [r.seq for r in real(releases)]
    assert all(0 < (b - a) % SEQ_MODULUS < 2**31 for a, b in zip(seqs, seqs[1:], strict=False))
    first = next(r for r in releases if not r.concealed)
    assert first.send_ns is not None
    delay = first.playout_ns - first.send_ns
    started = False
    for r in releases:
        if r is first:
            started = True
            continue
        if not started:
            continue
        delay += r.delay_change_ns
        if not r.concealed:
            assert r.send_ns is not None
            assert r.playout_ns - r.send_ns == delay


# ---------------------------------------------------------------- the must-show


def test_uniform_20ms_jitter_grid_exact_target_covers_then_shrinks() -> None:
    rng = random.Random(20240601)
    n_jitter, n_calm = 10_000, 6_000
    delays = [
        50_000_000 + (int(rng.uniform(-20e6, 20e6)) if i < n_jitter else 0)
        for i in range(n_jitter + n_calm)
    ]
    items = arrivals(len(delays), delays.__getitem__)
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig())
    target_at: dict[int, tuple[int, int]] = {}
    jitter_end_ns = T0 + OFFSET + n_jitter * P

    def watch(t: int, b: JitterBuffer[int]) -> None:
        target_at[(t - jitter_end_ns) // 100_000_000] = (b.target_delay_ns, b.effective_delay_ns)

    releases, results = run(jb, items, on_tick=watch)
    assert_grid_exact(releases)
    stats = jb.stats()
    # on time (played) during the jitter, after the first second of adaptation
    played = {r.seq for r in real(releases)}
    on_time = sum(1 for s in range(1000, n_jitter) if s in played) / (n_jitter - 1000)
    assert on_time >= 0.95, f"on-time {on_time:.3f}, stats {stats}"
    # the target covers the spread of ±20 ms (≈ its 95th percentile, 38 ms)
    target, effective = target_at[-5]  # 0.5 s before the jitter stops
    assert 34_000_000 <= target <= 40_000_000
    assert target <= effective < target + 2 * P
    # ... and falls back within a few seconds of the jitter stopping
    target, effective = target_at[30]
    assert target <= 1_000_000 and effective <= 2 * P, (target, effective)
    assert all(results[s] is PushResult.ACCEPTED for s in range(n_jitter + 100, len(delays)))
    assert stats.late > 0 and stats.reordered > 1000 and stats.stretched > 30
    assert stats.skipped > 0 and stats.lost == 0 and stats.duplicate == 0
    assert stats.released + stats.skipped + stats.late + stats.depth == len(delays)


def test_playout_is_independent_of_clock_offset() -> None:
    rng = random.Random(3)
    delays = [10_000_000 + rng.randrange(-5_000_000, 5_000_000) for _ in range(3000)]
    outs = []
    for offset in (0, -(10**15), 987_654_321):
        jb: JitterBuffer[int] = JitterBuffer(JitterConfig())
        releases, _ = run(jb, arrivals(3000, delays.__getitem__, offset_ns=offset))
        outs.append([(r.seq, r.reason, r.playout_ns - offset) for r in releases])
    assert outs[0] == outs[1] == outs[2]


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    spread_ms=st.integers(0, 30),
    loss=st.floats(0.0, 0.3),
    mode=st.sampled_from(["adaptive", "fixed"]),
    first_seq=st.integers(0, SEQ_MODULUS - 1),
)
def test_property_grid_exact_under_any_reordering_and_loss(
    seed: int, spread_ms: int, loss: float, mode: str, first_seq: int
) -> None:
    rng = random.Random(seed)
    n = 600
    delays = [5_000_000 + rng.randrange(0, spread_ms * 1_000_000 + 1) for _ in range(n)]
    lost = {i for i in range(n) if rng.random() < loss}
    lost.discard(0)
    items = arrivals(n, delays.__getitem__, first_seq=first_seq, drop=lost.__contains__)
    jb: JitterBuffer[int] = JitterBuffer(
        validate(JitterConfig, {"mode": mode, "fixed_delay_ms": 8.0})
    )
    releases, _ = run(jb, items)
    assert_grid_exact(releases)
    s = jb.stats()
    assert s.released + s.skipped + s.late + s.depth == len(items)
    assert s.duplicate == s.too_old == s.too_new == s.resyncs == 0
    assert len({r.seq for r in real(releases)}) == s.released


# ---------------------------------------------------------------- modes and targets


def test_fixed_mode_holds_the_configured_delay_above_the_fastest_path() -> None:
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=10.0))
    items = arrivals(2000, lambda i: 3_000_000 + (i % 7) * 1_000_000)  # 3..9 ms
    releases, results = run(jb, items)
    assert_grid_exact(releases)
    assert jb.target_delay_ns == 10_000_000
    assert 10_000_000 <= jb.effective_delay_ns < 10_000_000 + 2 * P
    assert set(results.values()) == {PushResult.ACCEPTED}
    assert jb.stats().late == 0


def test_adaptive_target_clamped_to_min_and_max() -> None:
    capped: JitterBuffer[int] = JitterBuffer(JitterConfig(max_delay_ms=5.0))
    rng = random.Random(5)
    run(capped, arrivals(3000, lambda i: 30_000_000 + rng.randrange(0, 20_000_000)))
    assert capped.target_delay_ns == 5_000_000
    floored: JitterBuffer[int] = JitterBuffer(JitterConfig(min_delay_ms=7.0))
    releases, _ = run(floored, arrivals(2000, lambda i: 4_000_000))
    assert floored.target_delay_ns == 7_000_000
    last = real(releases)[-1]
    assert last.arrival_ns is not None and last.playout_ns - last.arrival_ns >= 7_000_000


def test_delay_step_changes_rebase_the_histogram_both_ways() -> None:
    """The path delay steps up by 400 ms (more than the histogram spans), later back down:
    after each step the target settles near zero again within a few seconds."""
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig())

    def delay(i: int) -> int:
        return 400_000_000 if 3000 <= i < 9000 else 10_000_000

    seen: dict[int, int] = {}

    def watch(t: int, b: JitterBuffer[int]) -> None:
        seen[(t - T0 - OFFSET) // 1_000_000_000] = b.target_delay_ns

    releases, _ = run(jb, arrivals(14_000, delay), on_tick=watch)
    assert_grid_exact(releases)
    assert seen[2] <= 1_000_000
    assert seen[8] <= 1_000_000  # up-step: the base window caught up, histogram rebased
    assert seen[13] <= 1_000_000  # down-step: the folded top bin was forgotten
    assert max(seen.values()) == 100_000_000  # ... while it lasted the target hit the clamp


# ---------------------------------------------------------------- loss, late, dup, reorder


def test_loss_concealment_extrapolates_then_holds() -> None:
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", max_conceal_periods=3))
    items = arrivals(300, lambda i: 2_000_000, drop=lambda i: 100 <= i < 106)
    releases, _ = run(jb, items)
    assert_grid_exact(releases)
    gap = [r for r in releases if r.reason == "lost"]
    assert [r.seq for r in gap] == list(range(100, 106))
    assert [r.periods_missing for r in gap] == [1, 2, 3, 4, 5, 6]
    assert [r.extrapolate for r in gap] == [True, True, True, False, False, False]
    assert all(r.item is None and r.concealed and r.last == 99 for r in gap)
    after = releases[releases.index(gap[-1]) + 1]
    assert (after.seq, after.item, after.periods_missing) == (106, 106, 0)
    assert after.playout_ns == gap[-1].playout_ns + P
    s = jb.stats()
    assert (s.lost, s.concealed, s.late) == (6, 6, 0)


def test_late_sample_is_dropped_and_no_longer_counted_lost() -> None:
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=5.0))
    items = arrivals(200, lambda i: 60_000_000 if i == 50 else 2_000_000)
    releases, results = run(jb, items)
    assert results[50] is PushResult.LATE
    assert 50 not in {r.seq for r in real(releases)}
    assert [r.seq for r in releases if r.reason == "lost"] == [50]
    s = jb.stats()
    assert (s.late, s.lost, s.concealed) == (1, 0, 1)


def test_duplicates_dropped_whether_buffered_or_already_played() -> None:
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=5.0))
    base = arrivals(100, lambda i: 1_000_000)
    dup_early = [(a + 1000, s, send) for a, s, send in base if s == 30]
    dup_after_play = [(a + 20_000_000, s, send) for a, s, send in base if s == 40]
    releases, _ = run(jb, sorted(base + dup_early + dup_after_play))
    assert [r.seq for r in real(releases)].count(30) == 1
    assert jb.stats().duplicate == 2
    assert jb.stats().late == 0
    assert jb.push(99, T0 + 99 * P, 0, 99) is PushResult.DUPLICATE


def test_reordered_pairs_are_played_in_order() -> None:
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=4.0))
    # every odd sample overtakes the even one before it
    items = arrivals(400, lambda i: 1_000_000 if i % 2 else 2_500_000)
    releases, results = run(jb, items)
    assert_grid_exact(releases)
    seqs = [r.seq for r in real(releases)]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert jb.stats().reordered >= 190
    assert set(results.values()) <= {PushResult.ACCEPTED, PushResult.LATE}


# ---------------------------------------------------------------- passthrough


def test_passthrough_releases_each_new_sample_at_once() -> None:
    jb: JitterBuffer[str] = JitterBuffer(JitterConfig(mode="passthrough"))
    assert jb.pop(0) is None and jb.next_pop_ns() is None
    assert jb.push(0, 100, 1_000, "a") is PushResult.ACCEPTED
    assert jb.next_pop_ns() == 0
    r = jb.pop(1_001)
    assert r is not None and (r.item, r.playout_ns, r.periods_missing) == ("a", 1_001, 0)
    assert jb.pop(1_002) is None and jb.next_pop_ns() is None
    jb.push(2, 300, 3_000, "c")  # 1 is overtaken
    jb.push(3, 400, 3_100, "d")
    first, second = jb.pop(3_200), jb.pop(3_200)
    assert first is not None and second is not None
    assert (first.item, first.periods_missing, second.item) == ("c", 1, "d")
    assert jb.push(1, 200, 3_300, "b") is PushResult.LATE
    assert jb.push(3, 400, 3_400, "d") is PushResult.DUPLICATE
    s = jb.stats()
    assert (s.released, s.late, s.duplicate, s.lost) == (3, 1, 1, 0)
    assert s.target_delay_ns == 0 and s.effective_delay_ns == 0


# ---------------------------------------------------------------- wrap, resync, reset


def test_sequence_wrap_around() -> None:
    start = SEQ_MODULUS - 300
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=3.0))
    rng = random.Random(9)
    items = arrivals(1000, lambda i: 1_000_000 + rng.randrange(0, 2_000_000), first_seq=start)
    releases, results = run(jb, items)
    assert_grid_exact(releases)
    seqs = [r.seq for r in real(releases)]
    expected = [(start + i) % SEQ_MODULUS for i in range(1000)]
    assert seqs == expected[expected.index(seqs[0]) :][: len(seqs)]
    assert 0 in seqs and SEQ_MODULUS - 1 in seqs
    assert set(results.values()) <= {PushResult.ACCEPTED, PushResult.LATE}
    slots = [r.playout_ns for r in releases]
    assert {b - a for a, b in zip(slots, slots[1:], strict=False)} == {P}


def test_sender_restart_resyncs_instead_of_dropping_everything() -> None:
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=3.0))
    first = arrivals(5000, lambda i: 2_000_000, first_seq=100_000)
    releases, _ = run(jb, first)
    t = first[-1][0] + 10 * P
    # restarted sender: sequence numbers from 0 again, a new clock
    results = [jb.push(i, 7 * 10**9 + i * P, t + i * P, i) for i in range(5)]
    assert results[:2] == [PushResult.TOO_OLD, PushResult.TOO_OLD]
    assert results[2] is PushResult.RESYNC
    assert results[3:] == [PushResult.ACCEPTED, PushResult.ACCEPTED]
    out = [jb.pop(t + k * P) for k in range(20)]
    assert [r.seq for r in out if r is not None and not r.concealed] == [2, 3, 4]
    s = jb.stats()
    assert (s.resyncs, s.too_old) == (1, 2)
    assert s.released == len(real(releases)) + 3


def test_isolated_strays_do_not_resync() -> None:
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=3.0))
    jb.push(10_000, T0, 0, 1)
    assert jb.push(90_000, T0, 1, 2) is PushResult.TOO_NEW
    assert jb.push(90_005, T0, 2, 3) is PushResult.TOO_NEW  # not consecutive: no resync
    assert jb.push(5, T0, 3, 4) is PushResult.TOO_OLD
    assert jb.push(10_001, T0 + P, 4, 5) is PushResult.ACCEPTED
    s = jb.stats()
    assert (s.too_new, s.too_old, s.resyncs, s.depth) == (2, 1, 0, 2)


def test_reset_forgets_the_stream_but_keeps_counters() -> None:
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=3.0))
    releases, _ = run(jb, arrivals(50, lambda i: 1_000_000))
    assert jb.next_pop_ns() is not None
    jb.reset()
    assert jb.next_pop_ns() is None and jb.pop(10**18) is None and jb.depth == 0
    assert jb.stats().released == len(real(releases))
    # the new stream may go backwards in both sequence and time: accepted
    assert jb.push(3, 0, 10, 3) is PushResult.ACCEPTED
    assert jb.next_pop_ns() == 10 + 3_000_000


# ---------------------------------------------------------------- config


def test_config_rejects_bad_values_quoting_them() -> None:
    with pytest.raises(ConfigError, match=r"min_delay_ms must be <= max_delay_ms, got 50.0 > 20.0"):
        validate(JitterConfig, {"min_delay_ms": 50.0, "max_delay_ms": 20.0})
    with pytest.raises(ConfigError, match=r"got 30.0 > 20.0"):
        validate(JitterConfig, {"mode": "fixed", "fixed_delay_ms": 30.0, "max_delay_ms": 20.0})
    with pytest.raises(ConfigError, match=r"capacity=64"):
        validate(JitterConfig, {"capacity": 64})
    with pytest.raises(ConfigError, match=r"mode = 'slow'"):
        validate(JitterConfig, {"mode": "slow"})
    with pytest.raises(ConfigError, match=r"quantile = 1.5"):
        validate(JitterConfig, {"quantile": 1.5})
    with pytest.raises(ConfigError, match=r"period_ms"):
        validate(JitterConfig, {"period_ms": 1})
    cfg = JitterConfig()
    assert (cfg.period_ns, cfg.quantile, cfg.mode) == (1_000_000, 0.95, "adaptive")


def test_stats_before_any_sample() -> None:
    jb: JitterBuffer[int] = JitterBuffer()
    s = jb.stats()
    assert (s.depth, s.released, s.base_offset_ns, s.effective_delay_ns) == (0, 0, 0, 0)
    assert s.target_delay_ns == 0  # adaptive, empty histogram: min_delay_ms
    assert jb.pop(0) is None and jb.next_pop_ns() is None


def test_short_forgetting_renormalises_and_still_tracks_the_jitter() -> None:
    """With a 10 ms half-life the lazy weights overflow their bound many times; the target
    must still follow the jitter up and come back down within ~0.1 s after it stops."""
    rng = random.Random(11)
    cfg = JitterConfig(forget_half_life_ms=10.0, base_window_ms=50.0)
    jb: JitterBuffer[int] = JitterBuffer(cfg)
    delays = [20_000_000 + (rng.randrange(0, 10_000_000) if i < 3000 else 0) for i in range(3400)]
    seen: dict[int, int] = {}

    def watch(t: int, b: JitterBuffer[int]) -> None:
        seen[(t - T0 - OFFSET) // 100_000_000] = b.target_delay_ns

    releases, _ = run(jb, arrivals(len(delays), delays.__getitem__), on_tick=watch)
    assert_grid_exact(releases)
    assert seen[29] >= 7_000_000
    assert seen[33] <= 1_000_000


# ---------------------------------------------------------------- off-nominal senders


def deadline_loop_sends(n: int, step_ns: Callable[[int], int], max_catchup: int = 5) -> list[int]:
    """Send times of a shared.loop.DeadlineLoop-like sender (1 kHz deadlines) whose step i
    takes ``step_ns(i)``: a late step delays the next send (no seq is skipped), a short
    backlog is caught up back to back, a long one re-anchors the schedule at now."""
    out = []
    now = deadline = T0
    for i in range(n):
        now = max(now, deadline)
        out.append(now)
        now += step_ns(i)
        deadline += P
        behind = now - deadline
        if behind > max_catchup * P:
            deadline += behind // P * P
    return out


def sends_arrivals(sends: Sequence[int], delay_ns: Callable[[int], int]) -> list[Arrival]:
    return sorted((s + OFFSET + delay_ns(i), i, s) for i, s in enumerate(sends))


def assert_follows_send_times(releases: Sequence[Release[int]], jb: JitterBuffer[int]) -> None:
    """Slots one period apart; samples in order, each played within [−P/2, 1.5 P) of its send
    time plus the grid delay (which changes only by the reported steps)."""
    slots = [r.playout_ns for r in releases]
    assert {b - a for a, b in zip(slots, slots[1:], strict=False)} == {P}
    seqs = [r.seq for r in real(releases)]
    assert seqs == sorted(set(seqs))
    first = real(releases)[0]
    assert first.send_ns is not None
    delay = first.playout_ns - first.send_ns
    for r in releases[releases.index(first) + 1 :]:
        delay += r.delay_change_ns
        if not r.concealed:
            assert r.send_ns is not None
            assert -P // 2 <= r.playout_ns - r.send_ns - delay < P + P // 2


def test_850hz_sender_with_missed_and_reanchored_deadlines_is_not_late_or_lost() -> None:
    """A loaded sender: most steps fit, one in six overruns by 0.4-1.2 ms, one in 50 stalls
    6-11 ms (beyond the catch-up: re-anchored) — ~850 Hz on average, every seq sent once."""
    rng = random.Random(850)

    def step(i: int) -> int:
        if i % 50 == 49:
            return rng.randrange(6_000_000, 11_000_000)
        if rng.random() < 1 / 6:
            return P + rng.randrange(400_000, 1_200_000)
        return rng.randrange(200_000, 900_000)

    n = 12_000
    sends = deadline_loop_sends(n, step)
    rate_hz = (n - 1) / ((sends[-1] - sends[0]) / 1e9)
    assert 800 <= rate_hz <= 900, rate_hz
    rng_net = random.Random(1)
    items = sends_arrivals(sends, lambda i: 2_000_000 + rng_net.randrange(0, 300_000))
    for mode in ("adaptive", "fixed"):
        jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode=mode, fixed_delay_ms=2.0))
        releases, _ = run(jb, items)
        assert_follows_send_times(releases, jb)
        s = jb.stats()
        assert s.lost == 0 and s.late <= 5, s
        assert s.released + s.skipped + s.late + s.depth == n
        # back-to-back catch-up sends landing in one slot collapse to the newest (skipped)
        assert s.released >= 0.85 * n, s
        # the empty slots are the sender's: no missing seq accounts for them
        assert s.idle >= 0.9 * (s.concealed - s.stretched), s


def test_sender_send_time_jitter_of_0_3ms() -> None:
    rng = random.Random(3)
    n = 5000
    sends = [T0 + i * P + rng.randrange(-300_000, 300_001) for i in range(n)]
    rng_net = random.Random(4)
    items = sends_arrivals(sends, lambda i: 1_000_000 + rng_net.randrange(0, 2_000_000))
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig())
    releases, results = run(jb, items)
    assert_follows_send_times(releases, jb)
    s = jb.stats()
    assert s.lost == 0 and s.late <= 0.01 * n and s.skipped <= 5, s
    assert s.released + s.skipped + s.late + s.depth == n
    tail = [r for r in releases[-1000:]]
    assert sum(r.concealed for r in tail) <= 20  # steady state: a sample in nearly every slot
    assert all(results[i] is PushResult.ACCEPTED for i in range(n - 500, n))


def test_sender_stall_of_50ms_then_resume() -> None:
    """The sender stops for 50 ms (no seq is skipped: seq 1000 is just sent 50 ms late): the
    buffer conceals those slots, then plays 1000.. at their own send times — nothing is lost
    or late; a real loss afterwards is still counted exactly."""
    n = 3000
    sends = [T0 + i * P + (50_000_000 if i >= 1000 else 0) for i in range(n)]
    items = [a for a in sends_arrivals(sends, lambda i: 2_000_000) if a[1] != 2000]
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=3.0))
    releases, results = run(jb, items)
    assert_grid_exact(releases)
    s = jb.stats()
    assert (s.lost, s.late, s.skipped) == (1, 0, 0), s
    assert s.idle == 50 and s.concealed == 51
    assert all(results[i] is PushResult.ACCEPTED for i in results)
    gap = [r for r in releases if r.concealed]
    assert [r.periods_missing for r in gap[:4]] == [1, 2, 3, 4]
    assert [r.extrapolate for r in gap[:5]] == [True, True, True, False, False]
    after = real(releases)[999:1001]
    assert [r.seq for r in after] == [999, 1000]
    assert after[1].playout_ns - after[0].playout_ns == 51 * P


# ---------------------------------------------------------------- implausible send times


def _released_seqs_after_injection(
    send_offset_ns: int, seq_ahead: int = 2, mode: str = "adaptive"
) -> tuple[list[int], JitterBuffer[int]]:
    """A regular 1 kHz stream with one injected sample (seq = current + ``seq_ahead``, send
    time shifted by ``send_offset_ns``) at sample 1000; the real seqs played out afterwards."""
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode=mode))  # type: ignore[arg-type]
    items = arrivals(2500, lambda i: 2_000_000)
    k = 1000
    arrival, seq, send = items[k]
    items.insert(k + 1, (arrival, seq + seq_ahead, send + send_offset_ns))
    releases, _ = run(jb, items, end_ns=items[-1][0] + 200 * P)
    return [r.seq for r in real(releases) if r.item is not None and r.seq > seq + 2], jb


def test_one_sample_from_the_far_future_does_not_freeze_the_stream() -> None:
    """Issue finding: one sample with seq current + 2 and a send time 10^15 ns ahead blocked
    the playout for good (the robot ignored the operator while reporting 'following') and the
    buffer grew without bound."""
    played, jb = _released_seqs_after_injection(10**15)
    assert played[:5] == [1003, 1004, 1005, 1006, 1007]  # playout goes on at once
    assert played[-1] == 2499
    s = jb.stats()
    assert s.too_new == 1 and s.depth < 10 and s.resyncs == 0


@settings(max_examples=25, deadline=None)
@given(
    st.integers(-(2**62), 2**62),
    st.integers(-5, 5000),
    st.sampled_from(["adaptive", "fixed", "passthrough"]),
)
def test_no_single_injected_sample_stalls_playout_for_long(
    offset_ns: int, ahead: int, mode: str
) -> None:
    """Whatever one injected sample says (sequence number, send time), the real stream keeps
    being played: no gap between consecutive real releases after it exceeds the
    implausibility window (1 s) plus a few periods, and the buffer stays small."""
    played, jb = _released_seqs_after_injection(offset_ns, ahead, mode)
    assert played and played[-1] == 2499
    gaps = np.diff(np.asarray(played))
    assert int(gaps.max()) <= 1000 + 10
    assert jb.depth < 1100


def test_the_median_target_over_the_run_is_reported_beside_the_current_one() -> None:
    """Loop B's physical parts use the buffer's typical target: an adaptive target that
    shrank at the end of a run would otherwise understate them."""
    from shared.jitter import JitterBuffer, JitterConfig

    jb: JitterBuffer[int] = JitterBuffer(JitterConfig(mode="fixed", fixed_delay_ms=4.0))
    for k in range(1000):
        t = k * 1_000_000
        jb.push(k, t, t + 1_000_000, k)
        while jb.pop(t) is not None:
            pass
    st = jb.stats()
    assert st.target_delay_p50_ns == st.target_delay_ns == 4_000_000


def test_target_median_over_the_sampled_history_matches_sorting() -> None:
    """The run's median target (JitterStats.target_delay_p50_ns) from value counts equals
    the sorted history's middle, also once the history is full and drops its oldest."""
    import random

    from shared import jitter as jm

    buf: jm.JitterBuffer[int] = jm.JitterBuffer(jm.JitterConfig())
    rng = random.Random(3)
    seen: list[int] = []
    for i in range(jm.TARGET_HISTORY + 500):
        v = rng.choice((2, 3, 3, 5, 8)) * 1_000_000 + (i // 9000) * 100_000
        buf._sample_target(v)
        seen.append(v)
        if i % 4999 == 0 or i == jm.TARGET_HISTORY + 499:
            window = sorted(seen[-jm.TARGET_HISTORY :])
            assert buf.stats().target_delay_p50_ns == window[len(window) // 2]
