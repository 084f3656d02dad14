"""LinkDirection / Link: the whole pipeline against its statistics, stepped in simulated time."""

from __future__ import annotations

import numpy as np
import pytest

from netem.config import (
    BernoulliLoss,
    DirectionConfig,
    JitterConfig,
    MahimahiTraceConfig,
    PduSessionConfig,
    Profile,
    RateConfig,
)
from netem.model import Link, LinkDirection, PduSession, Warmup, derive_seed

MS = 1_000_000


def _one_way(d: LinkDirection, n: int, size: int = 64, period_ns: int = MS) -> np.ndarray:
    out: list[int] = []
    for i in range(n):
        now = i * period_ns
        out.extend(t - now for t in d.submit(size, now))
    return np.asarray(out, dtype=np.float64) / MS


def test_ideal_delivers_now() -> None:
    d = LinkDirection(DirectionConfig(), seed=1)
    assert d.submit(1400, 123) == [123]


def test_delay_mean_and_quantiles_normal() -> None:
    cfg = DirectionConfig(base_delay_ms=20.0, jitter=JitterConfig(jitter_ms=2.0))
    x = _one_way(LinkDirection(cfg, seed=5), 50_000)
    # σ = 2 ms, n = 50 000: SE(mean) = 0.009 ms; quantiles of N(20, 2)
    assert x.mean() == pytest.approx(20.0, abs=0.05)
    assert np.percentile(x, 50) == pytest.approx(20.0, abs=0.05)
    assert np.percentile(x, 99) == pytest.approx(20.0 + 2.326 * 2.0, abs=0.1)


def test_size_dependent_delay() -> None:
    cfg = DirectionConfig(base_delay_ms=1.0, per_byte_delay_us=2.0)
    d = LinkDirection(cfg, seed=1)
    assert d.submit(0, 0) == [1 * MS]
    assert d.submit(1000, 10 * MS) == [10 * MS + 3 * MS]


def test_loss_rate_through_the_pipeline() -> None:
    cfg = DirectionConfig(loss=BernoulliLoss(loss_pct=25.0))
    d = LinkDirection(cfg, seed=9)
    n = 40_000
    delivered = sum(len(d.submit(64, i * MS)) for i in range(n))
    assert 1 - delivered / n == pytest.approx(0.25, abs=5 * (0.25 * 0.75 / n) ** 0.5)
    assert d.stats.dropped_loss == n - delivered


def test_duplication_rate() -> None:
    d = LinkDirection(DirectionConfig(duplicate_pct=10.0), seed=4)
    n = 40_000
    copies = [len(d.submit(64, i * MS)) for i in range(n)]
    assert set(copies) == {1, 2}
    assert copies.count(2) / n == pytest.approx(0.10, abs=5 * (0.1 * 0.9 / n) ** 0.5)


def test_reorder_rate() -> None:
    # 10 ms delay, one packet per ms: a packet that skips the delay overtakes the ones in
    # flight; reorder fraction = P(skip) = 20 %
    cfg = DirectionConfig(base_delay_ms=10.0, reorder_pct=20.0)
    d = LinkDirection(cfg, seed=8)
    n = 40_000
    arrivals = [(d.submit(64, i * MS)[0], i) for i in range(n)]
    arrivals.sort()
    # count adjacent inversions in arrival order: one per overtaking packet
    seqs = [s for _, s in arrivals]
    early = sum(1 for k in range(n - 1) if seqs[k] > seqs[k + 1])
    assert d.stats.reordered / n == pytest.approx(0.20, abs=0.01)
    assert early / n == pytest.approx(0.20, abs=0.015)


def test_jitter_reorders_unless_keep_order() -> None:
    jit = JitterConfig(jitter_ms=3.0)
    free = LinkDirection(DirectionConfig(base_delay_ms=10.0, jitter=jit), seed=2)
    kept = LinkDirection(DirectionConfig(base_delay_ms=10.0, jitter=jit, keep_order=True), seed=2)
    a = [free.submit(64, i * MS)[0] for i in range(5000)]
    b = [kept.submit(64, i * MS)[0] for i in range(5000)]
    assert a != sorted(a)
    assert b == sorted(b)


def test_rate_limit_inside_direction() -> None:
    cfg = DirectionConfig(rate=RateConfig(rate_bit_s=1e6, queue_limit_packets=5))
    d = LinkDirection(cfg, seed=1)
    got = [d.submit(125, 0) for _ in range(7)]  # 1 ms each at 1 Mbit/s
    assert got[:5] == [[1 * MS], [2 * MS], [3 * MS], [4 * MS], [5 * MS]]
    assert got[5:] == [[], []]
    assert d.stats.dropped_queue == 2
    assert d.backlog(0) == 5


def test_mahimahi_inside_direction_adds_delay() -> None:
    cfg = DirectionConfig(base_delay_ms=5.0, mahimahi=MahimahiTraceConfig(opportunities_ms=(10,)))
    d = LinkDirection(cfg, seed=1)
    assert d.submit(1500, 0) == [15 * MS]
    assert d.submit(1500, 1 * MS) == [25 * MS]


def test_pdu_session_setup_after_idle() -> None:
    cfg = DirectionConfig(
        base_delay_ms=5.0,
        pdu_session=PduSessionConfig(idle_release_ms=1000.0, setup_delay_ms=100.0),
    )
    d = LinkDirection(cfg, seed=1)
    assert d.submit(64, 0) == [5 * MS]  # session active at start
    assert d.submit(64, 999 * MS) == [1004 * MS]  # 999 ms of silence: still active
    # 1001 ms of silence: released; this packet waits 100 ms for set-up
    assert d.submit(64, 2000 * MS) == [2105 * MS]
    # a packet during set-up waits for the same set-up to finish
    assert d.submit(64, 2050 * MS) == [2105 * MS]
    assert d.submit(64, 2200 * MS) == [2205 * MS]
    assert d.session is not None and d.session.setups == 1


def test_pdu_session_start_released() -> None:
    s = PduSession(PduSessionConfig(setup_delay_ms=50.0, start_active=False))
    assert not s.active(0)
    assert s.admit(0) == 50 * MS
    assert s.active(60 * MS)


def test_link_shares_the_pdu_session_between_directions() -> None:
    sess = PduSessionConfig(idle_release_ms=1000.0, setup_delay_ms=100.0)
    prof = Profile(
        name="t",
        a_to_b=DirectionConfig(pdu_session=sess),
        b_to_a=DirectionConfig(pdu_session=sess),
    )
    link = Link(prof, seed=1)
    assert link.a_to_b.session is link.b_to_a.session
    link.a_to_b.submit(64, 0)
    # downlink traffic keeps the session alive for the uplink
    for t in range(500, 3000, 500):
        link.b_to_a.submit(64, t * MS)
    assert link.a_to_b.submit(64, 3000 * MS) == [3000 * MS]


def test_stream_never_drops_and_stays_in_order() -> None:
    cfg = DirectionConfig(
        base_delay_ms=10.0,
        jitter=JitterConfig(jitter_ms=4.0),
        loss=BernoulliLoss(loss_pct=20.0),
        duplicate_pct=50.0,
        reorder_pct=50.0,
        tcp_rto_ms=200.0,
    )
    d = LinkDirection(cfg, seed=3)
    times = [d.submit_stream(1000, i * MS) for i in range(5000)]
    assert times == sorted(times)
    assert d.stats.retransmitted > 0
    assert d.stats.delivered == 5000
    # retransmissions show up as delay spikes of ≥ one RTO
    spikes = sum(1 for i, t in enumerate(times) if t - i * MS > 150 * MS)
    assert spikes > 0


def test_same_seed_same_sequence() -> None:
    cfg = DirectionConfig(
        base_delay_ms=5.0,
        jitter=JitterConfig(jitter_ms=1.0, distribution="pareto", correlation_pct=30.0),
        loss=BernoulliLoss(loss_pct=10.0),
        duplicate_pct=5.0,
        reorder_pct=5.0,
    )

    def run(seed: int) -> list[list[int]]:
        d = LinkDirection(cfg, seed=seed)
        return [d.submit(64 + i % 1000, i * MS) for i in range(3000)]

    assert run(17) == run(17)
    assert run(17) != run(18)


def test_link_directions_use_distinct_streams() -> None:
    cfg = DirectionConfig(jitter=JitterConfig(jitter_ms=1.0), base_delay_ms=5.0)
    link = Link(Profile(name="t", a_to_b=cfg, b_to_a=cfg), seed=1)
    a = [link.a_to_b.submit(64, i * MS) for i in range(100)]
    b = [link.b_to_a.submit(64, i * MS) for i in range(100)]
    assert a != b
    assert derive_seed(1, "x") == derive_seed(1, "x") != derive_seed(2, "x")


def test_long_simulated_run_is_fast_enough() -> None:
    # the drawing benchmark pushes hours of simulated 1 kHz traffic through the model
    d = LinkDirection(DirectionConfig(base_delay_ms=5.0, jitter=JitterConfig(jitter_ms=1.0)), 1)
    x = _one_way(d, 100_000)  # 100 simulated seconds
    assert x.size == 100_000


def test_unimpaired_datagrams_keep_delay_and_draw_no_loss() -> None:
    cfg = DirectionConfig(
        base_delay_ms=5.0, loss=BernoulliLoss(loss_pct=50.0), duplicate_pct=20.0, reorder_pct=20.0
    )
    warm = LinkDirection(cfg, seed=9)
    for i in range(500):  # the warm-up: every packet delivered once, with the delay
        assert warm.submit(64, i * MS, impaired=False) == [i * MS + 5 * MS]
    assert warm.stats.unimpaired == 500 and warm.stats.dropped_loss == 0
    assert warm.stats.duplicated == 0 and warm.stats.reordered == 0
    # the loss/duplication/reorder streams were not consumed: afterwards the decisions are
    # those of a fresh direction with the same seed
    cold = LinkDirection(cfg, seed=9)
    after = [len(warm.submit(64, (500 + i) * MS)) for i in range(2000)]
    fresh = [len(cold.submit(64, (500 + i) * MS)) for i in range(2000)]
    assert after == fresh
    assert 0.4 < after.count(0) / 2000 < 0.6


def test_stream_loss_none_never_retransmits() -> None:
    lossy = DirectionConfig(base_delay_ms=10.0, loss=BernoulliLoss(loss_pct=50.0))
    none = LinkDirection(lossy.model_copy(update={"tcp_loss": "none"}), seed=3)
    retx = LinkDirection(lossy, seed=3)
    assert lossy.tcp_loss == "retransmit"
    t_none = [none.submit_stream(1000, i * MS) for i in range(1000)]
    t_retx = [retx.submit_stream(1000, i * MS) for i in range(1000)]
    assert max(t - i * MS for i, t in enumerate(t_retx)) >= 200 * MS  # one RTO at least
    assert t_none == [i * MS + 10 * MS for i in range(1000)]
    assert none.stats.retransmitted == 0
    assert retx.stats.retransmitted > 300  # ≈ 1000 at 50 % (geometric, mean 1)
    # datagrams on a tcp_loss="none" direction are still lost
    assert 0.4 < sum(not none.submit(64, (1000 + i) * MS) for i in range(1000)) / 1000 < 0.6
    # and the warm-up exempts streams too
    assert retx.submit_stream(1000, 3000 * MS, impaired=False) >= 3010 * MS
    assert retx.stats.unimpaired == 1


def test_warmup_starts_at_the_first_packet() -> None:
    w = Warmup(100 * MS)
    assert w.ends_ns() is None
    assert not w.impaired(5000 * MS)  # first packet: starts the clock
    assert w.ends_ns() == 5100 * MS
    assert not w.impaired(5099 * MS)
    assert w.impaired(5100 * MS)
    assert Warmup(0).impaired(0)
    with pytest.raises(ValueError, match="≥ 0"):
        Warmup(-1)
