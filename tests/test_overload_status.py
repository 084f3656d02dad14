"""Both cores report their overload figures to the other side in Status messages."""

from __future__ import annotations

from bench.drawing import Condition
from bench.sim import SimSession
from netem.profiles import get


def test_each_side_receives_the_others_overload_figures() -> None:
    with SimSession.for_drawing(Condition(duration_s=1.0), get("ideal")) as s:
        s.run(1.0)
        op_status = s.remote.operator_status
        assert op_status is not None and op_status.role == "operator"
        for name in ("loop_missed", "loop_period_max_ms", "kin_skipped", "kin_late", "kin_lost"):
            assert name in op_status.values
        assert op_status.text == s.operator.state.value
        remote_status = s.operator.remote_status
        assert remote_status is not None
        assert 0.0 <= remote_status.values["kin_skipped"] <= s.remote.jitter.stats().skipped
        assert s.operator.counters["status_sent"] >= 5
        assert s.remote.stats()["operator_status"]["values"]["loop_missed"] == 0.0
