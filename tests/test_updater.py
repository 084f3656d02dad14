"""The model updater (pure), and the model-jump effect it exists to avoid (with the renderer)."""

from __future__ import annotations

import pytest

from operator_daemon.devices import DeviceState
from operator_daemon.frames import quat_angle, quat_from_axis_angle
from operator_daemon.rendering import RenderingConfig, TwinRenderer
from operator_daemon.twin import Twin
from operator_daemon.updater import ModelUpdater, UpdaterConfig
from shared.motion import parse_motion
from tests.twin_fakes import board

MS = 1_000_000
Q0 = (0.0, 0.0, 0.0, 1.0)


def _run(up: ModelUpdater, obs, ticks: int, start: int = 0, contact=None):
    out = []
    for k in range(start, start + ticks):
        x = obs(k)
        up.observe(1, x, Q0, None, k * MS)
        up.step(k * MS, 0, contact)
        out.append(up.pose(1)[0])
    return out


def test_immediate_follows_the_observation() -> None:
    up = ModelUpdater(UpdaterConfig(strategy="immediate"))
    up.add_object(1, (0.0, 0.0, 0.0), Q0)
    xs = _run(up, lambda k: (0.0, 0.001 * k, 0.0), 50)
    assert xs[-1] == (0.0, 0.049, 0.0)
    assert up.errors()[1].position_error_m == 0.0


def test_smoothed_turns_a_jump_into_a_rate_limited_critically_damped_move() -> None:
    cfg = UpdaterConfig(strategy="smoothed", natural_frequency_hz=6.0, max_speed_m_s=0.3)
    up = ModelUpdater(cfg)
    up.add_object(1, (0.0, 0.0, 0.0), Q0)
    xs = _run(up, lambda k: (0.0, 0.0, 0.005 if k >= 10 else 0.0), 1000)
    steps = [abs(b[2] - a[2]) for a, b in zip(xs, xs[1:], strict=False)]
    assert max(steps) <= 0.3 * 1e-3 + 1e-12  # rate limit: 0.3 mm per ms
    assert max(x[2] for x in xs) <= 0.005 + 1e-6  # critically damped: no overshoot
    assert xs[-1][2] == pytest.approx(0.005, abs=1e-5)
    assert up.jumps == 1


def test_smoothed_tracks_a_moving_board_without_lag() -> None:
    up = ModelUpdater(UpdaterConfig(strategy="smoothed"))
    up.add_object(1, (0.0, 0.0, 0.0), Q0)
    xs = _run(up, lambda k: (0.0, 0.05 * k / 1000, 0.0), 1500)
    assert abs(xs[-1][1] - 0.05 * 1.499) < 0.2e-3


def test_orientation_follows_rate_limited() -> None:
    up = ModelUpdater(UpdaterConfig(strategy="smoothed", max_angular_speed_rad_s=1.0))
    up.add_object(1, (0.0, 0.0, 0.0), Q0)
    target = quat_from_axis_angle((1.0, 0.0, 0.0), 0.1)
    for k in range(1, 400):
        up.observe(1, (0.0, 0.0, 0.0), target, (0.0, 0.0, 0.0), k * MS)
        up.step(k * MS)
        if k == 10:
            assert quat_angle(up.pose(1)[1], Q0) <= 1.0 * 0.010 + 1e-9
    assert up.errors()[1].angle_error_rad < 1e-3


def test_defer_while_contact_holds_the_touched_object_for_a_bounded_time() -> None:
    up = ModelUpdater(UpdaterConfig(strategy="defer-while-contact", max_deferral_ms=100.0))
    up.add_object(1, (0.0, 0.0, 0.0), Q0)
    xs = _run(up, lambda k: (0.0, 0.0, 0.004), 50, contact=1)
    assert xs[-1] == (0.0, 0.0, 0.0) and up.errors()[1].deferred
    xs = _run(up, lambda k: (0.0, 0.0, 0.004), 400, start=50, contact=1)
    assert xs[-1][2] == pytest.approx(0.004, abs=1e-4)  # deferral expired: caught up smoothly
    up2 = ModelUpdater(UpdaterConfig(strategy="defer-while-contact"))
    up2.add_object(1, (0.0, 0.0, 0.0), Q0)
    xs = _run(up2, lambda k: (0.0, 0.0, 0.004), 20, contact=1)
    xs = _run(up2, lambda k: (0.0, 0.0, 0.004), 500, start=20, contact=None)  # released
    assert xs[-1][2] == pytest.approx(0.004, abs=1e-4) and up2.deferrals == 1


def test_constant_velocity_prediction_by_the_one_way_delay() -> None:
    up = ModelUpdater(UpdaterConfig(strategy="immediate", prediction="constant-velocity"))
    up.add_object(1, (0.0, 0.0, 0.0), Q0)
    up.observe(1, (0.0, 0.01, 0.0), Q0, (0.0, 0.05, 0.0), 100 * MS)
    up.step(102 * MS, one_way_delay_ns=20 * MS)
    assert up.pose(1)[0] == pytest.approx((0.0, 0.01 + 0.05 * 0.022, 0.0))
    assert up.errors()[1].position_error_m == pytest.approx(0.05 * 0.022)
    assert not up.observe(7, (0.0, 0.0, 0.0), Q0, None, 0)  # unknown object


@pytest.mark.parametrize(("strategy", "expect_step"), [("immediate", True), ("smoothed", False)])
def test_model_jump_under_the_finger(strategy: str, expect_step: bool) -> None:
    """The board's observation jumps 3 mm up under a finger pressing 2 mm deep.

    ``immediate`` produces a force step of k·3 mm = 3 N within one tick (shown here, not
    hidden); ``smoothed`` keeps every per-tick force change at or below
    k·max_speed·dt = 1000 N/m · 0.3 m/s · 1 ms = 0.3 N (bound checked: 0.35 N).
    """
    twin = Twin()
    try:
        twin.apply(board())
        up = ModelUpdater(UpdaterConfig(strategy=strategy, max_speed_m_s=0.3))  # type: ignore[arg-type]
        up.add_object(1, (0.35, 0.0, 0.05), Q0)
        r = TwinRenderer(twin, RenderingConfig(stiffness_n_m=1000.0, damping_n_s_m=0.0), 20.0)
        device = DeviceState((0.35, 0.0, 0.055 - 0.002), Q0, (0.0, 0.0, 0.0), 0, True, 0)
        r.render(DeviceState((0.35, 0.0, 0.056), Q0, (0.0, 0.0, 0.0), 0, True, 0), 0)
        forces = []
        for k in range(1, 600):
            z = 0.053 if k >= 100 else 0.05
            up.observe(1, (0.35, 0.0, z), Q0, None, k * MS)
            for oid, (pos, q) in up.step(k * MS).items():
                twin.set_pose(oid, pos, q)
            forces.append(r.render(device, k * MS).force_n[2])
        steps = [abs(b - a) for a, b in zip(forces, forces[1:], strict=False)]
        assert forces[50] == pytest.approx(2.0, abs=0.01) and forces[-1] == pytest.approx(
            5.0, abs=0.01
        )
        if expect_step:
            assert max(steps) == pytest.approx(3.0, abs=0.01)
        else:
            assert max(steps) <= 0.35
    finally:
        twin.close()


def test_motion_law_prediction_follows_the_declared_law_where_constant_velocity_overshoots() -> (
    None
):
    """A triangle slide observed 40 ms late, just before it turns: the law predicts the turn,
    constant velocity runs on past it. Observations are local-clock times; the remote clock
    is 5 s ahead (clock_offset_ns)."""
    law = parse_motion(
        {"lateral": {"axis": [0, 1, 0], "amplitude_m": 0.05, "speed_m_s": 0.05}, "epoch_ns": 0}
    )
    offset = 5_000_000_000
    delay_ns = 40 * MS

    def truth(remote_ns: int) -> float:
        return law.pose_at(law.law_time_s(remote_ns))[0][1]

    results = {}
    for prediction in ("motion-law", "constant-velocity"):
        up = ModelUpdater(UpdaterConfig(strategy="immediate", prediction=prediction))
        up.add_object(1, (0.35, 0.0, 0.05), Q0)
        up.set_motion(1, law)
        # the slide turns at law time 1 s (remote 1 s → local −4 s); observe up to 0.99 s
        for k in range(0, 990):
            obs_local = k * MS - offset
            pos = (0.35, truth(k * MS), 0.05)
            up.observe(1, pos, Q0, None, obs_local)
            up.step(obs_local + delay_ns, 0, None, offset)
        results[prediction] = up.pose(1)[0][1]
    now_remote = 989 * MS + delay_ns
    assert results["motion-law"] == pytest.approx(truth(now_remote), abs=1e-6)
    assert abs(results["constant-velocity"] - truth(now_remote)) > 1e-3
    # without a law, motion-law falls back to constant velocity
    up = ModelUpdater(UpdaterConfig(strategy="immediate", prediction="motion-law"))
    up.add_object(1, (0.0, 0.0, 0.0), Q0)
    up.observe(1, (0.0, 0.0, 0.0), Q0, (0.0, 0.1, 0.0), 0)
    up.step(10 * MS)
    assert up.pose(1)[0][1] == pytest.approx(0.001)
    up.set_motion(1, law)
    assert up.motion(1) is law
    up.remove_object(1)
    assert up.motion(1) is None
