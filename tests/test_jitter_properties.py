"""Property tests of shared.jitter under arbitrary input (issue 12, finding 2 / Build 3):
whatever sequence numbers (u32, wrapping), send times (up to ±2^62 ns) and duplicates arrive,
interleaved with pops at an advancing clock,

- memory stays bounded: the buffer, its heap, its seen/missing sets and its base-offset
  window each hold at most a small multiple of ``capacity`` entries;
- ``pop`` stays prompt: one call never releases more than one slot, and a caller that pops
  every period never gets more than one slot per period (plus what a clock jump owes);
- after the garbage stops, a well-formed stream (any first seq, any sender clock) is played
  out again, every sample in order, within ``RECOVERY_BOUND_NS`` (see its comment)."""

from __future__ import annotations

from dataclasses import dataclass

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from shared.jitter import _WIDEN_MAX, SEQ_MODULUS, JitterBuffer, JitterConfig

P = 1_000_000
CAP = 256
CFG = {"capacity": CAP, "max_delay_ms": 50.0, "fixed_delay_ms": 5.0}
MEMORY_FACTOR = _WIDEN_MAX + 2  # each internal collection: at most this × capacity entries
# A well-formed stream after garbage: its first ``resync_after_samples`` samples may be
# strays (the garbage set the buffer's window and base offset) before the buffer
# re-anchors on it, or it is accepted at once; either way the delay the garbage left is at
# most ``max_delay_ms`` off, and a larger deficit is closed in one step: played within
# max_delay + a few adjust intervals + the resync samples.
RECOVERY_BOUND_NS = 300 * P  # the worst example hypothesis found: 246 ms


@dataclass(frozen=True)
class Push:
    seq: int
    send_ns: int
    dt_ns: int


@dataclass(frozen=True)
class Pop:
    dt_ns: int


U32 = st.integers(0, SEQ_MODULUS - 1)
NEAR_WRAP = st.integers(SEQ_MODULUS - 2000, SEQ_MODULUS - 1) | st.integers(0, 2000)
HUGE_TIME = st.integers(-(2**62), 2**62)
SMALL_DT = st.integers(0, 3 * P)
OPS = st.lists(
    st.one_of(
        st.builds(Push, U32 | NEAR_WRAP, HUGE_TIME | st.integers(-(10**10), 10**10), SMALL_DT),
        st.builds(Pop, SMALL_DT | st.integers(0, 2_000 * P)),
    ),
    max_size=120,
)


def sizes_ok(jb: JitterBuffer[int]) -> None:
    bound = MEMORY_FACTOR * CAP
    assert jb.depth <= CAP
    assert len(jb._heap) <= bound, ("heap", len(jb._heap))
    assert len(jb._seen) <= bound, ("seen", len(jb._seen), jb._missing_run)
    assert len(jb._missing) <= bound, ("missing", len(jb._missing))
    assert len(jb._base) <= bound, ("base", len(jb._base))


def pop_all(jb: JitterBuffer[int], now_ns: int, owed: int) -> list[int]:
    """Pop until None; at most ``owed`` slots may come out (one per elapsed period + 1)."""
    out = []
    for _ in range(owed + 2):
        r = jb.pop(now_ns)
        if r is None:
            return out
        if not r.concealed:
            assert r.item is not None
            out.append(r.item)
    raise AssertionError(f"pop released more than {owed + 1} slots at once")


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    database=None,
    derandomize=True,
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
)
@given(
    ops=OPS,
    mode=st.sampled_from(["adaptive", "fixed"]),  # passthrough has no slot grid to recover
    first_seq=U32 | NEAR_WRAP,
    sender_clock=HUGE_TIME,
    burst=st.lists(st.builds(Push, U32, HUGE_TIME, st.just(0)), max_size=3 * CAP),
)
def test_garbage_then_a_good_stream(
    ops: list[Push | Pop], mode: str, first_seq: int, sender_clock: int, burst: list[Push]
) -> None:
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig.model_validate({**CFG, "mode": mode}))
    now = 10**12
    last_pop = now

    def owed(t: int, last: int) -> int:
        # a slotted buffer owes one slot per elapsed period; passthrough hands out every
        # buffered in-order sample at once (bounded by its capacity)
        return CAP if mode == "passthrough" else (t - last) // P + 1

    # a flood of garbage all at one instant, then arbitrary pushes and pops
    for item in (*burst, *ops):
        now += item.dt_ns
        if isinstance(item, Push):
            jb.push(item.seq, item.send_ns, now, -1)
        else:
            pop_all(jb, now, owed(now, last_pop))
            last_pop = now
        sizes_ok(jb)
    # a well-formed 1 kHz stream, each sample arriving within the period before the tick
    played: list[int] = []
    n = 1500
    for i in range(n):
        now += P
        jb.push((first_seq + i) % SEQ_MODULUS, sender_clock + i * P, now - P // 3, i)
        played += [x for x in pop_all(jb, now, owed(now, last_pop)) if x >= 0]
        last_pop = now
        sizes_ok(jb)
    assert played, "the good stream was never played"
    first = played[0]
    assert first * P <= RECOVERY_BOUND_NS, f"first good sample played: {first}"
    # from then on in order; only the delay shrink (one sample per adjust interval, down
    # from at most max_delay_ms the garbage drove the target to) skips any
    assert all(a < b for a, b in zip(played, played[1:], strict=False))
    assert len(played) >= played[-1] - first + 1 - 60
    assert played[-1] >= n - 1 - 60  # at most max_delay_ms (+ slack) still buffered


@settings(max_examples=30, deadline=None, database=None, derandomize=True)
@given(silence_ms=st.integers(1_000, 120_000), mode=st.sampled_from(["adaptive", "fixed"]))
def test_a_long_silence_with_the_sender_counting_on_is_bounded(silence_ms: int, mode: str) -> None:
    """A link cut of ``silence_ms`` (the receiver keeps ticking, conceals every slot) while
    the sender kept counting: afterwards the next sample must not make ``pop`` walk or keep
    every missed seq (the buffer once kept a 'missing' entry per seq: unbounded memory)."""
    jb: JitterBuffer[int] = JitterBuffer(JitterConfig.model_validate({**CFG, "mode": mode}))
    now = 10**12
    seq = 0
    for _ in range(100):
        now += P
        jb.push(seq, now - 2 * P, now, seq)
        pop_all(jb, now, 1)
        seq += 1
    # the cut: the receiver pops once per 10 ms (to keep the test fast: ten slots owed)
    for _ in range(silence_ms // 10):
        now += 10 * P
        pop_all(jb, now, 10)
    seq += silence_ms
    played: list[int] = []
    for i in range(300):
        now += P
        jb.push(seq + i, now - 2 * P, now, seq + i)
        played += pop_all(jb, now, 1)
        sizes_ok(jb)
    assert played and played[0] <= seq + RECOVERY_BOUND_NS // P
    assert played == list(range(played[0], played[0] + len(played)))
