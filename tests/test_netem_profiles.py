"""Profile registry: built-ins, 5G calibration, TOML user profiles, overrides, bad input."""

from __future__ import annotations

import itertools
import random
from pathlib import Path

import numpy as np
import pytest

from netem import profiles
from netem.config import BernoulliLoss, GilbertElliottLoss, NoLoss, Profile
from netem.model import Link
from shared.errors import ProfileError

MS = 1_000_000
REQUIRED = [
    "ideal",
    "lan",
    "5g-single",
    "5g-dual",
    "5g-idle",
    "5g-single-reorder",
    "5g-dual-reorder",
    "lossy-25",
    "lossy-50",
    "bursty",
    "intercontinental",
]


def _rtts(profile: Profile, size: int, n: int = 40_000, seed: int = 1) -> np.ndarray:
    link = Link(profile, seed)
    out: list[int] = []
    for i in range(n):
        now = i * MS
        for t_b in link.a_to_b.submit(size, now):
            out.extend(t - now for t in link.b_to_a.submit(size, t_b))
            break
    return np.asarray(out, dtype=np.float64) / MS


def test_builtins_present_and_valid() -> None:
    assert set(REQUIRED) <= set(profiles.names())
    for name in REQUIRED:
        p = profiles.get(name)
        assert p.name == name and p.version >= 1
        profiles.check(p)


SIZES_RTTS = [(64, 10.6), (1400, 16.1)]
IN_ORDER = ["5g-single", "5g-dual", "5g-idle"]
REORDER = ["5g-single-reorder", "5g-dual-reorder"]


@pytest.mark.parametrize("name", ["5g-single", "5g-single-reorder"])
@pytest.mark.parametrize(("size", "rtt_ms"), SIZES_RTTS)
def test_5g_single_calibration(name: str, size: int, rtt_ms: float) -> None:
    r = _rtts(profiles.get(name), size)
    # the mean at 1 kHz is the target by construction (in order: base lowered by the
    # measured wait); 1 % covers the heavy-tailed sample mean of 40 s
    assert r.mean() == pytest.approx(rtt_ms, rel=0.01)
    # right-skewed: the tail above the median is longer than below
    p1, p50, p99 = np.percentile(r, [1, 50, 99])
    assert p99 - p50 > 2 * (p50 - p1)
    assert p50 < r.mean()


@pytest.mark.parametrize("name", ["5g-dual", "5g-dual-reorder"])
@pytest.mark.parametrize(("size", "rtt_ms"), SIZES_RTTS)
def test_5g_dual_is_twice_single(name: str, size: int, rtt_ms: float) -> None:
    assert _rtts(profiles.get(name), size).mean() == pytest.approx(2 * rtt_ms, rel=0.01)


def _send_times_ns(n: int, seed: int) -> list[int]:
    """Send times at 1 kHz on average, some back to back, with two silences of 2 s (which
    release 5g-idle's PDU session)."""
    rng = random.Random(seed)
    t, out = 0, []
    for i in range(n):
        t += 2000 * MS if i in (n // 3, 2 * n // 3) else round(rng.expovariate(1.0) * MS)
        out.append(t)
    return out


@pytest.mark.parametrize("name", IN_ORDER)
@pytest.mark.parametrize("seed", [1, 2])
def test_in_order_profiles_never_deliver_before_an_earlier_packet(name: str, seed: int) -> None:
    link = Link(profiles.get(name), seed)
    got: dict[str, list[int]] = {"a_to_b": [], "b_to_a": []}
    for now in _send_times_ns(20_000, seed):
        for side, times in got.items():
            times += link.direction(side).submit(64, now)
    for side, times in got.items():
        assert len(times) == 20_000, f"{name} {side} seed {seed}"  # loss-free
        late = sum(1 for a, b in itertools.pairwise(times) if b < a)
        assert late == 0, f"{name} {side} seed {seed}: {late} delivered before an earlier one"


@pytest.mark.parametrize("name", REORDER)
def test_reorder_variants_reorder(name: str) -> None:
    link = Link(profiles.get(name), 1)
    for side in ("a_to_b", "b_to_a"):
        direction = link.direction(side)
        got = [t for now in _send_times_ns(20_000, 1) for t in direction.submit(64, now)]
        late = sum(1 for a, b in itertools.pairwise(got) if b < a)
        assert late / len(got) > 0.02, f"{name} {side}: only {late} of {len(got)} overtaken"


def test_reorder_variants_are_the_v1_profiles() -> None:
    single, dual = profiles.get("5g-single-reorder"), profiles.get("5g-dual-reorder")
    assert (single.a_to_b.base_delay_ms, single.b_to_a.base_delay_ms) == (5.5072, 4.8294)
    assert (single.a_to_b.per_byte_delay_us, single.b_to_a.per_byte_delay_us) == (2.1934, 1.9234)
    assert dual.a_to_b == dual.b_to_a
    assert (dual.a_to_b.base_delay_ms, dual.a_to_b.per_byte_delay_us) == (10.3365, 4.1168)
    for d in (single.a_to_b, single.b_to_a, dual.a_to_b):
        assert not d.keep_order and d.jitter.max_ms is None
    for name in IN_ORDER:
        p = profiles.get(name)
        assert p.version == 2
        for d in (p.a_to_b, p.b_to_a):
            assert d.keep_order and d.jitter.max_ms == profiles.JITTER_MAX_MS
            assert d.reorder_pct == 0.0 and d.loss == NoLoss()


def test_in_order_excess_matches_the_calibration_constants() -> None:
    # the excess is what the in-order base delays were lowered by (measured over 4 × 10⁶
    # packets); 10⁵ packets agree within 0.05 ms, and the -reorder variants have none
    up, down = profiles.in_order_excess_ms("5g-single", packets=100_000, seed=9)
    assert up == pytest.approx(profiles.UPLINK_IN_ORDER_EXCESS_MS, abs=0.05)
    assert down == pytest.approx(profiles.DOWNLINK_IN_ORDER_EXCESS_MS, abs=0.05)
    both = sum(profiles.in_order_excess_ms("5g-dual", packets=100_000, seed=9)) / 2
    assert both == pytest.approx(profiles.DUAL_IN_ORDER_EXCESS_MS, abs=0.05)
    free = profiles.in_order_excess_ms("5g-single-reorder", packets=100_000, seed=9)
    assert max(abs(x) for x in free) < 0.05


def test_5g_uplink_slower_than_downlink() -> None:
    p = profiles.get("5g-single")
    up = Link(p, 1).a_to_b
    down = Link(p, 1).b_to_a
    up_ms = np.array([up.submit(100, i * MS)[0] - i * MS for i in range(40_000)]) / MS
    dn_ms = np.array([down.submit(100, i * MS)[0] - i * MS for i in range(40_000)]) / MS
    assert up_ms.mean() > dn_ms.mean()
    # DETERMINISTIC6G shape: downlink tail longer than uplink's
    assert np.percentile(dn_ms, 99) - dn_ms.mean() > np.percentile(up_ms, 99) - up_ms.mean()


def test_5g_idle_pays_setup_after_silence() -> None:
    link = Link(profiles.get("5g-idle"), 1)
    first = link.a_to_b.submit(64, 0)[0]
    later = link.a_to_b.submit(64, 5000 * MS)[0] - 5000 * MS
    assert later - first > 90 * MS


def test_bursty_is_gilbert_elliott_10pct() -> None:
    loss = profiles.get("bursty").a_to_b.loss
    assert isinstance(loss, GilbertElliottLoss)
    assert loss.p_pct / (loss.p_pct + loss.r_pct) == pytest.approx(0.10)
    assert 100 / loss.r_pct == pytest.approx(4.0)


def test_unknown_profile_names_it() -> None:
    with pytest.raises(ProfileError, match=r"unknown profile 'nope'.*5g-single"):
        profiles.get("nope")


def test_user_profile_from_toml(tmp_path: Path) -> None:
    (tmp_path / "cell.up").write_text("5\n10\n")
    f = tmp_path / "mine.toml"
    f.write_text(
        """
name = "mine"
version = 3
[both]
base_delay_ms = 7.5
[both.loss]
model = "bernoulli"
loss_pct = 2
[a_to_b.mahimahi]
path = "cell.up"
"""
    )
    p = profiles.get(str(f))
    assert p.name == "mine" and p.version == 3
    assert p.a_to_b.base_delay_ms == p.b_to_a.base_delay_ms == 7.5
    assert p.a_to_b.mahimahi is not None and p.a_to_b.mahimahi.path == tmp_path / "cell.up"
    assert p.b_to_a.mahimahi is None
    assert Link(p, 1).a_to_b.submit(1500, 0) in ([], [12_500_000])


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("name = 'x'\n[a_to_b]\nbase_delay_ms = -1\n", r"a_to_b\.base_delay_ms = -1"),
        ("name = 'x'\n[a_to_b]\nbogus_ms = 1\n", r"a_to_b\.bogus_ms"),
        ("name = 'x'\n[a_to_b\n", "not valid TOML"),
        ("name = 'x'\n[a_to_b.mahimahi]\npath = 'missing.up'\n", "missing.up"),
        ("name = 'x'\n[a_to_b.loss]\nmodel = 'weird'\n", r"a_to_b\.loss"),
    ],
)
def test_malformed_profile_file(tmp_path: Path, text: str, match: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ProfileError, match=match):
        profiles.get(str(f))


def test_unparsable_trace_in_profile(tmp_path: Path) -> None:
    (tmp_path / "t.up").write_text("1\nzwei\n")
    f = tmp_path / "p.toml"
    f.write_text("[a_to_b.mahimahi]\npath = 't.up'\n")
    with pytest.raises(ProfileError, match=r"t\.up.*line 2"):
        profiles.get(f)


def test_profile_with_delay_and_loss() -> None:
    p = profiles.profile_with("lan", delay_ms=50.0, loss_pct=20.0)
    assert p.a_to_b.base_delay_ms == pytest.approx(50.05)
    assert p.a_to_b.loss == BernoulliLoss(loss_pct=20.0)
    ge = profiles.profile_with(
        profiles.get("ideal"), loss_pct=30.0, loss_model="gilbert-elliott", mean_burst_packets=5
    )
    loss = ge.b_to_a.loss
    assert isinstance(loss, GilbertElliottLoss)
    assert loss.p_pct / (loss.p_pct + loss.r_pct) == pytest.approx(0.30)
    assert profiles.profile_with("lossy-25", loss_pct=0.0).a_to_b.loss == NoLoss()
    # the loss rate is what was asked for, through the model
    d = Link(ge, 1).a_to_b
    n = 60_000
    delivered = sum(len(d.submit(64, i * MS)) for i in range(n))
    assert 1 - delivered / n == pytest.approx(0.30, abs=0.02)


def test_profile_with_rejects_bad_values() -> None:
    with pytest.raises(ProfileError, match="delay_ms"):
        profiles.profile_with("ideal", delay_ms=-1.0)
    with pytest.raises(ProfileError, match="loss_pct"):
        profiles.profile_with("ideal", loss_pct=150.0)
    with pytest.raises(ProfileError, match="P\\(good→bad\\)"):
        profiles.profile_with("ideal", loss_pct=90.0, loss_model="gilbert-elliott")


def test_register_user_profile() -> None:
    p = Profile(name="test-registered", description="x")
    profiles.register(p)
    assert profiles.get("test-registered") is p
