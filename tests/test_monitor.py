"""State monitor (spec 03): formulas, mechanisms on a point robot with exact kinematics, and
the real xArm6 driven at a table."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import fcl
import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from remote_daemon.arm import ArmKinematics
from remote_daemon.monitor import (
    MonitorConfig,
    Obstacle,
    StateMonitor,
    StatusCode,
    ZoneConfig,
    sigmoid_speed,
    th_dist,
)
from shared.config import validate
from shared.errors import ConfigError

V_MIN = 0.001


# ----------------------------------------------------------------- formulas


@pytest.mark.parametrize("speed", [0.01, 0.05, 0.25])
def test_sigmoid_unchanged_at_threshold_and_vmin_at_zero(speed: float) -> None:
    assert sigmoid_speed(speed, 0.05, 0.05, V_MIN) == pytest.approx(speed)
    assert sigmoid_speed(speed, 0.0, 0.05, V_MIN) == pytest.approx(V_MIN)
    assert sigmoid_speed(speed, 0.2, 0.05, V_MIN) == speed  # above the threshold: untouched


def test_sigmoid_matches_spec_formula_and_is_monotone() -> None:
    v, th = 0.2, 0.05
    a = math.log(2 * v / (2 * v - V_MIN) - 1)
    xs = np.linspace(0, th, 51)
    for x in xs:
        pushback = 2 * v / (1 + math.exp(-a * x / th + a)) - v
        assert sigmoid_speed(v, float(x), th, V_MIN) == pytest.approx(v - pushback)
    got = [sigmoid_speed(v, float(x), th, V_MIN) for x in xs]
    assert all(b > c for b, c in zip(got[1:], got, strict=False))
    assert sigmoid_speed(0.0005, 0.0, th, V_MIN) == 0.0005  # at or below v_min: unchanged


def test_th_dist_published_fit_grows_with_speed() -> None:
    assert th_dist(0.0) == pytest.approx(0.015976)
    assert th_dist(0.25) == pytest.approx(1.0563 * 0.0625 + 0.079784 * 0.25 + 0.015976)
    vals = [th_dist(v) for v in (0.05, 0.1, 0.15, 0.2, 0.25)]
    assert all(b > a for a, b in zip(vals, vals[1:], strict=False))


def test_config_validation_names_field_and_value() -> None:
    with pytest.raises(ConfigError, match=r"max_speed_m_s = 0\.3"):
        validate(MonitorConfig, {"max_speed_m_s": 0.3})
    with pytest.raises(ConfigError, match="det_stop"):
        validate(MonitorConfig, {"th_det": 0.01, "det_stop": 0.02})
    with pytest.raises(ConfigError, match="size_m"):
        validate(MonitorConfig, {"zones": [{"name": "z", "shape": "box", "size_m": [1, 1]}]})
    with pytest.raises(ConfigError, match="typo"):
        validate(MonitorConfig, {"typo": 1})


# ----------------------------------------------------------------- point robot


@dataclass
class _Body:
    name: str
    link: int
    obj: fcl.CollisionObject
    center: NDArray[np.float64]
    radius_m: float


class PointRobot:
    """A sphere of radius 1 cm at q[:3] with J = I (q[3:] is orientation, unused):
    the commanded linear velocity *is* the body's velocity, so spec 03 holds exactly."""

    n_dof = 6

    def __init__(self, det: Callable[[NDArray[np.float64]], float] = lambda q: 1.0) -> None:
        self._det = det
        self._obj = fcl.CollisionObject(fcl.Sphere(0.01))

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        return np.eye(6)

    def abs_det(self, q: ArrayLike) -> float:
        return self._det(np.asarray(q, dtype=float))

    def point_jacobian(
        self, q: ArrayLike, link: int, point_world: ArrayLike
    ) -> NDArray[np.float64]:
        return np.eye(6)

    def link_collision_objects(self, q: ArrayLike) -> list[_Body]:
        pos = np.asarray(q, dtype=float)[:3]
        self._obj.setTranslation(pos)
        return [_Body("tool", 1, self._obj, pos.copy(), 0.01)]


def wall_at_x0() -> Obstacle:
    """A wall occupying x < 0."""
    return Obstacle.box("wall", (0.2, 2.0, 2.0), (-0.1, 0.0, 0.0))


def at_distance(d: float) -> np.ndarray:
    """Point-robot state whose sphere surface is ``d`` from the wall."""
    return np.array([d + 0.01, 0.0, 0.0, 0.0, 0.0, 0.0])


def monitor(robot: PointRobot | None = None, **cfg: object) -> StateMonitor:
    m = StateMonitor(robot or PointRobot(), validate(MonitorConfig, cfg))
    m.set_obstacles([wall_at_x0()])
    return m


def test_free_motion_is_untouched() -> None:
    m = monitor()
    r = m.update(at_distance(0.12), [0.1, 0.05, 0, 0, 0, 0.2], 0.004)
    np.testing.assert_allclose(r.twist, [0.1, 0.05, 0, 0, 0, 0.2])
    assert r.codes == (StatusCode.NO_WARNING,)
    assert r.min_distance_m == pytest.approx(0.12, abs=1e-6)
    assert r.nearest == ("tool", "wall")
    # pairs beyond th_dist(max speed) + cull margin are not computed
    far = m.update(at_distance(0.5), [0.1, 0, 0, 0, 0, 0], 0.004)
    assert far.min_distance_m == math.inf and far.proximities == ()


def test_speed_cap_and_runtime_lowering() -> None:
    m = monitor()
    r = m.update(at_distance(0.5), [0.3, 0.4, 0, 0, 0, 0], 0.004)
    assert np.linalg.norm(r.twist[:3]) == pytest.approx(0.25)
    np.testing.assert_allclose(r.twist[:2] / np.linalg.norm(r.twist[:2]), [0.6, 0.8])
    assert StatusCode.SPEED_LIMITED in r.codes
    m.set_speed_limit(0.1)
    r = m.update(at_distance(0.5), [0.3, 0.4, 0, 0, 0, 0], 0.004)
    assert np.linalg.norm(r.twist[:3]) == pytest.approx(0.1)
    with pytest.raises(ConfigError):
        m.set_speed_limit(0.3)
    assert m.counts[StatusCode.SPEED_LIMITED] == 2


def test_only_the_approaching_component_is_scaled() -> None:
    m = monitor()
    d, v = 0.03, np.array([-0.1, 0.08, 0.05, 0, 0, 0])
    r = m.update(at_distance(d), v, 0.004)
    threshold = th_dist(float(np.linalg.norm(v[:3])))
    assert d < threshold
    expected_x = -sigmoid_speed(0.1, d, threshold, V_MIN)
    np.testing.assert_allclose(r.twist, [expected_x, 0.08, 0.05, 0, 0, 0], rtol=1e-4, atol=1e-9)
    assert StatusCode.DECELERATE_FOR_COLLISION in r.codes
    prox = r.proximities[0]
    np.testing.assert_allclose(prox.normal, [1, 0, 0], atol=1e-6)
    assert prox.approach_m_s == pytest.approx(0.1)


def test_slanted_approach_keeps_the_tangential_part() -> None:
    m = monitor()
    v = np.array([-0.06, 0.06, 0.0, 0, 0, 0])
    r = m.update(at_distance(0.02), v, 0.004)
    assert r.twist[1] == pytest.approx(0.06)  # tangential part r untouched
    expected = sigmoid_speed(0.06, 0.02, th_dist(np.hypot(0.06, 0.06)), V_MIN)
    assert -r.twist[0] == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize("d", [0.0005, 0.004, 0.01, 0.03, 0.08])
def test_moving_away_is_never_slowed(d: float) -> None:
    m = monitor()
    v = [0.2, -0.1, 0.05, 0, 0, 0]
    r = m.update(at_distance(d), v, 0.004)
    np.testing.assert_allclose(r.twist, v)
    assert r.codes == (StatusCode.NO_WARNING,)


def test_speed_unchanged_at_the_threshold_distance() -> None:
    m = monitor()
    v = np.array([-0.1, 0, 0, 0, 0, 0])
    r = m.update(at_distance(th_dist(0.1) + 1e-6), v, 0.004)
    np.testing.assert_allclose(r.twist, v)


def test_hard_stop_drops_the_normal_component() -> None:
    m = monitor(d_stop_m=0.005)
    v = np.array([-0.05, 0.03, 0, 0, 0, 0])
    r = m.update(at_distance(0.00501), v, 0.02)  # even the sigmoid speed·dt crosses d_stop
    assert r.twist[0] == pytest.approx(0.0, abs=1e-12)
    assert r.twist[1] == pytest.approx(0.03)
    assert StatusCode.HALT_FOR_COLLISION in r.codes and r.halted
    # already inside d_stop: still no approach, but leaving is free
    r = m.update(at_distance(0.003), v, 0.004)
    assert r.twist[0] == pytest.approx(0.0, abs=1e-12)
    r = m.update(at_distance(0.003), [0.05, 0, 0, 0, 0, 0], 0.004)
    assert r.twist[0] == pytest.approx(0.05)


def test_point_robot_never_crosses_the_hard_stop() -> None:
    m = monitor()
    for speed in (0.05, 0.15, 0.25):
        q = at_distance(0.3)
        for _ in range(3000):
            r = m.update(q, [-speed, 0.01, 0, 0, 0, 0], 0.004)
            q = q + r.twist * 0.004
            assert r.min_distance_m >= 0.005 - 1e-9
        assert r.min_distance_m < 0.02  # it did get close


def test_threshold_grows_with_speed_so_faster_commands_slow_earlier() -> None:
    m = monitor()
    d = 0.05
    slow = m.update(at_distance(d), [-0.05, 0, 0, 0, 0, 0], 0.004)
    fast = m.update(at_distance(d), [-0.25, 0, 0, 0, 0, 0], 0.004)
    assert slow.twist[0] == pytest.approx(-0.05)  # 5 cm is beyond th_dist(0.05) ≈ 3.3 cm
    assert -fast.twist[0] < 0.25  # but inside th_dist(0.25) ≈ 10 cm


def test_axis_wise_minimum_with_two_walls() -> None:
    m = monitor()
    floor = Obstacle.box("floor", (2.0, 2.0, 0.2), (0.0, 0.0, -0.1))
    m.set_obstacles([wall_at_x0(), floor])
    q = np.array([0.04, 0.0, 0.02, 0, 0, 0])  # 3 cm from the wall, 1 cm above the floor
    v = np.array([-0.1, 0.1, -0.1, 0, 0, 0])
    r = m.update(q, v, 0.004)
    th = th_dist(float(np.linalg.norm(v[:3])))
    assert -r.twist[0] == pytest.approx(sigmoid_speed(0.1, 0.03, th, V_MIN), rel=1e-4)
    assert -r.twist[2] == pytest.approx(sigmoid_speed(0.1, 0.01, th, V_MIN), rel=1e-4)
    assert r.twist[1] == pytest.approx(0.1)  # along both walls: untouched
    assert r.min_distance_m == pytest.approx(0.01, abs=1e-6) and r.nearest == ("tool", "floor")


def test_axis_wise_minimum_combines_singularity_and_collision() -> None:
    # det falls towards +x; the wall is at x = 0: moving -x approaches the wall, +y the singularity
    robot = PointRobot(det=lambda q: 0.03 - 0.1 * q[1])
    m = monitor(robot, th_det=0.05, det_stop=0.001)
    v = np.array([-0.1, 0.1, 0, 0, 0, 0])
    r = m.update(at_distance(0.03), v, 0.004)
    s = float(np.linalg.norm(v[:3]))
    k = sigmoid_speed(s, 0.03, 0.05, V_MIN) / s  # singularity scales the whole twist
    coll_x = -sigmoid_speed(0.1, 0.03, th_dist(s), V_MIN)
    assert r.twist[0] == pytest.approx(-min(abs(coll_x), 0.1 * k), rel=1e-4)
    assert r.twist[1] == pytest.approx(0.1 * k)
    assert {StatusCode.DECELERATE_FOR_COLLISION, StatusCode.DECELERATE_FOR_SINGULARITY} <= set(
        r.codes
    )


def test_singularity_scales_only_when_approaching() -> None:
    robot = PointRobot(det=lambda q: max(0.0, 0.04 - 0.1 * q[1]))  # det falls with +y
    m = monitor(robot, th_det=0.05, det_stop=0.001)
    m.set_obstacles([])
    q = np.zeros(6)
    toward = m.update(q, [0, 0.1, 0, 0, 0, 0], 0.004)
    assert toward.twist[1] == pytest.approx(sigmoid_speed(0.1, 0.04, 0.05, V_MIN))
    assert toward.codes == (StatusCode.DECELERATE_FOR_SINGULARITY,)
    away = m.update(q, [0, -0.1, 0, 0, 0, 0], 0.004)
    np.testing.assert_allclose(away.twist, [0, -0.1, 0, 0, 0, 0])
    assert away.abs_det == pytest.approx(0.04)
    # at the threshold: unchanged
    at_th = m.update(np.array([0, -0.1, 0, 0, 0, 0]), [0, 0.1, 0, 0, 0, 0], 0.004)
    assert at_th.twist[1] == pytest.approx(0.1)


def test_singularity_floor_halts_and_det_never_drops_below_it() -> None:
    robot = PointRobot(det=lambda q: max(0.0, 0.04 - 0.1 * q[1]))
    m = monitor(robot, th_det=0.05, det_stop=0.005)
    m.set_obstacles([])
    q = np.zeros(6)
    for _ in range(3000):
        r = m.update(q, [0, 0.25, 0, 0, 0, 0], 0.004)
        q = q + r.twist * 0.004
        assert robot.abs_det(q) >= 0.005
    assert robot.abs_det(q) < 0.02  # it did approach
    # a step that would cross the floor is dropped
    near = np.array([0, (0.04 - 0.005005) / 0.1, 0, 0, 0, 0])
    r = m.update(near, [0, 0.25, 0, 0, 0, 0], 0.1)
    np.testing.assert_allclose(r.twist, 0)
    assert StatusCode.HALT_FOR_SINGULARITY in r.codes and r.halted
    # and leaving is still allowed
    r = m.update(near, [0, -0.25, 0, 0, 0, 0], 0.1)
    assert r.twist[1] == pytest.approx(-0.25)


def test_invalid_command_halts() -> None:
    m = monitor()
    r = m.update(at_distance(0.5), [math.nan, 0, 0, 0, 0, 0], 0.004)
    np.testing.assert_allclose(r.twist, 0)
    assert r.status == StatusCode.INVALID_COMMAND


def test_disabled_monitor_passes_through() -> None:
    m = monitor(enabled=False)
    r = m.update(at_distance(0.001), [-0.5, 0, 0, 0, 0, 0], 0.004)
    np.testing.assert_allclose(r.twist, [-0.5, 0, 0, 0, 0, 0])


def test_restricted_zone_is_slow_for_allowed_bodies_and_an_obstacle_for_others() -> None:
    zone = ZoneConfig(
        name="bin", shape="box", size_m=(0.2, 0.2, 0.2), pos_m=(0.5, 0, 0), v_restricted_m_s=0.02
    )
    m = monitor(zones=[zone.model_dump()])
    m.set_obstacles([])
    inside = np.array([0.5, 0.0, 0.0, 0, 0, 0])
    r = m.update(inside, [0.1, 0.1, 0, 0, 0, 0], 0.004)
    assert np.linalg.norm(r.twist[:3]) == pytest.approx(0.02)
    assert StatusCode.RESTRICTED_ZONE in r.codes
    # approaching the zone from outside: slowed down to (not below) v_restricted
    outside = np.array([0.38, 0.0, 0.0, 0, 0, 0])  # 1 cm from the face at x = 0.4 (radius 1 cm)
    r = m.update(outside, [0.2, 0, 0, 0, 0, 0], 0.004)
    assert 0.02 - 1e-9 <= r.twist[0] < 0.2
    # a body not on the list treats the zone as an obstacle
    m2 = monitor(zones=[zone.model_copy(update={"allowed": ("link6",)}).model_dump()])
    m2.set_obstacles([])
    r = m2.update(np.array([0.385, 0.0, 0.0, 0, 0, 0]), [0.2, 0, 0, 0, 0, 0], 0.004)
    assert r.twist[0] == pytest.approx(0.0)
    assert StatusCode.HALT_FOR_COLLISION in r.codes


def test_counts_accumulate_per_code() -> None:
    m = monitor()
    for _ in range(3):
        m.update(at_distance(0.5), [0, 0, 0.1, 0, 0, 0], 0.004)
    m.update(at_distance(0.02), [-0.1, 0, 0, 0, 0, 0], 0.004)
    assert m.counts[StatusCode.NO_WARNING] == 3
    assert m.counts[StatusCode.DECELERATE_FOR_COLLISION] == 1


def test_obstacle_normals_from_geometry() -> None:
    box = Obstacle.box("b", (0.2, 0.4, 0.6), (1, 0, 0))
    np.testing.assert_allclose(box.normal_at([1.0, 0.0, 0.29]), [0, 0, 1])
    np.testing.assert_allclose(box.normal_at([0.91, 0.0, 0.0]), [-1, 0, 0])
    sphere = Obstacle.sphere("s", 0.1, (0, 0, 0))
    np.testing.assert_allclose(sphere.normal_at([0, 0.05, 0]), [0, 1, 0])
    assert box.contains([1.0, 0.1, 0.2]) and not box.contains([1.2, 0, 0])


# ----------------------------------------------------------------- real arm


@pytest.fixture(scope="module")
def xarm() -> Iterator[ArmKinematics]:
    with ArmKinematics(tool_offset_m=0.1) as a:
        yield a


def test_xarm_driven_down_at_a_table_stops_without_contact(xarm: ArmKinematics) -> None:
    m = StateMonitor(xarm, MonitorConfig(th_det=0.005, det_stop=0.0005))
    m.set_obstacles([Obstacle.box("table", (2, 2, 0.1), (0, 0, 0.05))])  # top at z = 0.1
    q = np.array([0.0, -0.5, -0.8, 0.0, 1.3, 0.0])
    dt = 0.004
    dmin = math.inf
    for _ in range(1200):
        r = m.update(q, [0, 0, -0.25, 0, 0, 0], dt)
        q = q + np.linalg.lstsq(xarm.jacobian(q), r.twist, rcond=None)[0] * dt
        dmin = min(dmin, r.min_distance_m)
    assert dmin >= 0.005 - 1e-4
    assert dmin < 0.05  # it came close
    assert m.counts[StatusCode.DECELERATE_FOR_COLLISION] > 0
