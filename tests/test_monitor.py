"""State monitor (spec 03): formulas, mechanisms on a point robot with exact kinematics, and
the real xArm6 driven at a table."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import fcl
import numpy as np
import pytest
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from remote_daemon.arm import ArmKinematics
from remote_daemon.monitor import (
    MonitorConfig,
    MonitorResult,
    Obstacle,
    StateMonitor,
    StatusCode,
    ZoneConfig,
    _PointKinematics,
    _Tick,
    sigmoid_speed,
    th_dist,
)
from shared.config import validate
from shared.errors import ConfigError, SceneError
from shared.geometry import Box, Capsule, Cylinder, Mesh, Plane, Sphere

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
    # the one speed limit is the remote's max_speed_m_s: the monitor's own field is gone
    with pytest.raises(ConfigError, match=r"monitor\.max_speed_m_s = 0\.2 was removed"):
        validate(MonitorConfig, {"max_speed_m_s": 0.2})
    with pytest.raises(ConfigError, match=r"max_speed_m_s must be in"):
        StateMonitor(PointRobot(), MonitorConfig(), max_speed_m_s=0.3)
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


def test_angular_speed_cap_and_the_linear_speed_left_to_the_rate_limit() -> None:
    m = monitor()
    r = m.update(at_distance(0.5), [0.1, 0, 0, 0, 0, 3.0], 0.004)
    np.testing.assert_allclose(r.twist, [0.1, 0, 0, 0, 0, 1.0])
    assert StatusCode.SPEED_LIMITED in r.codes
    # the Cartesian speed is limited once, before the monitor (remote_daemon.stage.rate_limit)
    r = m.update(at_distance(0.5), [0.15, 0.2, 0, 0, 0, 0], 0.004)
    np.testing.assert_allclose(r.twist, [0.15, 0.2, 0, 0, 0, 0])
    assert m.counts[StatusCode.SPEED_LIMITED] == 1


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
    sphere = Obstacle("s", Sphere(0.1), (0, 0, 0))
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


# ----------------------------------------------------------------- fast path vs the exact one

Vec = NDArray[np.float64]


def _axis_min_ref(reference: Vec, candidates: list[Vec]) -> Vec:
    stack = np.vstack(candidates)
    sign = np.sign(reference)
    mags = np.where(np.sign(stack) == sign, np.abs(stack), 0.0)
    return sign * mags.min(axis=0)


def _project_ref(twist: Vec, constraints: list[tuple[Vec, float]]) -> tuple[Vec, bool]:
    out = twist.copy()
    for _ in range(20):
        worst = 0.0
        for g, allowed in constraints:
            excess = float(g @ out) - allowed
            if excess > 1e-12:
                out = out - (excess / float(g @ g)) * g
                worst = max(worst, excess)
        if worst <= 1e-9:
            return out, True
    return out, all(float(g @ out) - allowed <= 1e-7 for g, allowed in constraints)


@dataclass
class _RefResult:
    twist: Vec
    codes: tuple[StatusCode, ...]
    min_distance_m: float
    nearest: tuple[str, str] | None
    abs_det: float
    proximities: list[tuple[str, str, float, Vec, Vec, float]]
    qdot_l1: float  # ‖J⁺·twist‖₁ of the capped command


def reference_update(
    arm: ArmKinematics,
    cfg: MonitorConfig,
    obstacles: list[Obstacle],
    zones: list[tuple[ZoneConfig, Obstacle]],
    q: Vec,
    twist: Vec,
    dt_s: float,
) -> _RefResult:
    """The monitor's update as it was before its fast proximity path, kept as the exact
    reference: FCL and ``point_jacobian`` for every body/obstacle pair (no broad phase), numpy
    3-vectors, J⁺ always. One rule is the documented one rather than the old code's accident:
    a pair whose exact distance is beyond th_dist(max speed) + cull margin is skipped (the old
    code skipped it only when its loose AABB test said so)."""
    jac = arm.jacobian(q)
    det = arm.abs_det(q)
    codes: set[StatusCode] = set()
    capped = twist.copy()
    ang = float(np.linalg.norm(capped[3:]))
    if ang > cfg.max_angular_rad_s:
        capped[3:] *= cfg.max_angular_rad_s / ang
        codes.add(StatusCode.SPEED_LIMITED)
    jpinv = jac.T @ np.linalg.inv(jac @ jac.T + cfg.dls_damping**2 * np.eye(6))

    def det_after(tw: Vec) -> float:
        return arm.abs_det(q + jpinv @ tw * dt_s)

    candidates = [capped]
    # singularity
    qdot = jpinv @ capped
    norm = float(np.linalg.norm(qdot))
    if det < cfg.th_det and np.any(capped != 0.0) and norm > 0.0:
        probe = arm.abs_det(q + qdot * (min(norm * dt_s, 1e-4) / norm))
        if not (probe >= det and det_after(capped) >= det):
            speed = math.hypot(
                float(np.linalg.norm(capped[:3])),
                float(np.linalg.norm(capped[3:])) * cfg.angular_length_m,
            )
            allowed = sigmoid_speed(speed, det, cfg.th_det, cfg.v_min_m_s)
            scaled = capped * (allowed / speed)
            if det_after(scaled) < cfg.det_stop:
                codes.add(StatusCode.HALT_FOR_SINGULARITY)
                candidates.append(np.zeros(6))
            else:
                if allowed < speed:
                    codes.add(StatusCode.DECELERATE_FOR_SINGULARITY)
                candidates.append(scaled)
    # collision and zones
    cull = th_dist(0.25, cfg.th_dist_coeffs) + cfg.cull_margin_m
    targets = [(o, None) for o in obstacles] + [(o, z) for z, o in zones]
    constraints: list[tuple[Vec, float]] = []
    caps: list[float] = []
    proximities: list[tuple[str, str, float, Vec, Vec, float]] = []
    request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
    for body in arm.link_collision_objects(q):
        for obstacle, zone in targets:
            result = fcl.DistanceResult()
            dist = float(fcl.distance(body.obj, obstacle.obj, request, result))
            if dist > cull:
                continue
            p_body = np.asarray(result.nearest_points[0], dtype=float)
            gap = p_body - np.asarray(result.nearest_points[1], dtype=float)
            if dist > 1e-6 and np.linalg.norm(gap) > 1e-9:
                normal = gap / np.linalg.norm(gap)
            else:
                normal = obstacle.normal_at(p_body)
            jp = arm.point_jacobian(q, body.link, p_body)[:3] @ jpinv
            g = -(jp.T @ normal)
            approach = float(g @ capped)
            speed_pt = float(np.linalg.norm(jp @ capped))
            proximities.append((body.name, obstacle.name, dist, normal, p_body, approach))
            threshold = th_dist(speed_pt, cfg.th_dist_coeffs)
            if zone is not None and body.name in zone.allowed:
                if dist <= 0.0 or obstacle.contains(body.center):
                    caps.append(zone.v_restricted_m_s)
                    codes.add(StatusCode.RESTRICTED_ZONE)
                elif approach > zone.v_restricted_m_s and g @ g >= 1e-12 and dist < threshold:
                    allowed = max(
                        sigmoid_speed(approach, dist, threshold, cfg.v_min_m_s),
                        zone.v_restricted_m_s,
                    )
                    if allowed < approach:
                        constraints.append((g, allowed))
                        codes.add(StatusCode.RESTRICTED_ZONE)
                continue
            if approach <= 0.0 or float(g @ g) < 1e-12:
                continue
            allowed = approach
            if dist < threshold:
                allowed = min(approach, sigmoid_speed(approach, dist, threshold, cfg.v_min_m_s))
            if dist - allowed * dt_s < cfg.d_stop_m:
                allowed = 0.0
                codes.add(StatusCode.HALT_FOR_COLLISION)
            elif allowed < approach:
                codes.add(StatusCode.DECELERATE_FOR_COLLISION)
            if allowed < approach:
                constraints.append((g, allowed))
    if constraints:
        projected, ok = _project_ref(capped, constraints)
        candidates.append(projected if ok else np.zeros(6))
        if not ok:
            codes.add(StatusCode.HALT_FOR_COLLISION)
    if caps and float(np.linalg.norm(capped[:3])) > min(caps):
        zone_twist = capped.copy()
        zone_twist[:3] *= min(caps) / float(np.linalg.norm(capped[:3]))
        candidates.append(zone_twist)
    out = _axis_min_ref(capped, candidates)
    if constraints:
        out, ok = _project_ref(out, constraints)
        if not ok:
            out = np.zeros(6)
            codes.add(StatusCode.HALT_FOR_COLLISION)
    if det < cfg.th_det and np.any(out != 0.0):
        after = det_after(out)
        if after < det and after < cfg.det_stop:
            out = np.zeros(6)
            codes.add(StatusCode.HALT_FOR_SINGULARITY)
    dmin, nearest = math.inf, None
    for name, obs_name, dist, *_ in proximities:
        if dist < dmin:
            dmin, nearest = dist, (name, obs_name)
    ordered = tuple(sorted(codes)) or (StatusCode.NO_WARNING,)
    qdot_l1 = float(np.abs(jpinv @ capped).sum())
    return _RefResult(out, ordered, dmin, nearest, det, proximities, qdot_l1)


def _mixed_scene() -> list[Obstacle]:
    """Every obstacle kind around the xArm's workspace, some rotated."""
    ico = trimesh.creation.icosphere(subdivisions=1, radius=0.08)
    return [
        Obstacle.box("table", (0.6, 0.8, 0.04), (0.45, 0.0, 0.08)),
        Obstacle.box("wall", (0.05, 1.0, 1.0), (-0.35, 0.0, 0.4), (0, 0, 0.2588, 0.9659)),
        Obstacle("ball", Sphere(0.1), (0.3, 0.3, 0.45)),
        Obstacle("pipe", Capsule(0.05, 0.3), (0.0, -0.4, 0.3), (0.3827, 0, 0, 0.9239)),
        Obstacle("post", Cylinder(0.08, 0.4), (-0.3, 0.3, 0.2), (0, 0.2588, 0, 0.9659)),
        Obstacle("rock", Mesh(ico.vertices, ico.faces), (0.2, -0.2, 0.6)),
    ]


def _assert_same(r: MonitorResult, ref: _RefResult, where: str) -> None:
    assert r.codes == ref.codes, where
    # The fast path takes a link's point Jacobian from the tool Jacobian (rigid-body kinematics);
    # PyBullet's own point Jacobians agree with it to ~1e-8 per unit joint rate (its link frames
    # carry ~1e-9 of rounding): velocities agree to ~1e-8·(1 + ‖q̇‖₁) m/s.
    tol = 1e-7 * (1.0 + ref.qdot_l1)
    np.testing.assert_allclose(r.twist, ref.twist, rtol=0, atol=tol, err_msg=where)
    assert r.abs_det == pytest.approx(ref.abs_det, rel=1e-12), where
    assert r.nearest == ref.nearest, where
    if ref.nearest is not None:
        assert r.min_distance_m == pytest.approx(ref.min_distance_m, abs=1e-9), where
    got = [(p.body, p.obstacle) for p in r.proximities]
    assert got == [(p[0], p[1]) for p in ref.proximities], where
    for p, (_, _, dist, normal, point, approach) in zip(
        r.proximities, ref.proximities, strict=True
    ):
        assert p.distance_m == pytest.approx(dist, abs=1e-9), where
        np.testing.assert_allclose(p.normal, normal, atol=1e-9, err_msg=where)
        np.testing.assert_allclose(p.point_body, point, atol=1e-12, err_msg=where)
        assert p.approach_m_s == pytest.approx(approach, abs=tol), where


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_path_equals_the_exact_reference_on_random_walks(
    xarm: ArmKinematics, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    zone = ZoneConfig(name="tray", size_m=(0.2, 0.2, 0.2), pos_m=(0.45, 0.0, 0.3))
    cfg = MonitorConfig(th_det=0.03, det_stop=0.001, zones=(zone,))
    m = StateMonitor(xarm, cfg)
    obstacles = _mixed_scene()
    m.set_obstacles(obstacles)
    zones = [(z, Obstacle.from_zone(z)) for z in cfg.zones]
    q = rng.uniform(xarm.lower, xarm.upper)
    for step in range(150):
        if rng.random() < 0.1:  # a jump: the far-pair memory must not carry over wrongly
            q = rng.uniform(xarm.lower, xarm.upper)
        else:
            q = xarm.clip(q + rng.normal(0.0, 0.02, 6))
        if rng.random() < 0.05:  # a moved obstacle invalidates what was known about it
            o = obstacles[int(rng.integers(len(obstacles)))]
            o.move(o.pos + rng.normal(0.0, 0.03, 3), (0, 0, 0, 1))
        twist = np.concatenate([rng.normal(0.0, 0.15, 3), rng.normal(0.0, 0.6, 3)])
        r = m.update(q, twist, 0.004)
        ref = reference_update(xarm, cfg, obstacles, zones, q, twist, 0.004)
        _assert_same(r, ref, f"seed {seed} step {step} q={q.tolist()} twist={twist.tolist()}")


def test_fast_path_equals_the_reference_along_a_drawing_motion(xarm: ArmKinematics) -> None:
    """The default scene's case: the tool over a table, down to touching distance."""
    cfg = MonitorConfig(th_det=0.008, det_stop=0.001)
    m = StateMonitor(xarm, cfg)
    table = [Obstacle.box("table", (0.6, 0.8, 0.04), (0.45, 0.0, 0.08))]
    m.set_obstacles(table)
    down = np.array([0.0, 1.0, 0.0, 0.0])  # tool pointing down
    q = xarm.ik((0.4, 0.0, 0.2), down)
    acted = 0
    for k in range(200):
        t = k * 0.004
        target = (0.4 + 0.08 * math.cos(3 * t), 0.08 * math.sin(3 * t), 0.16 - 0.1 * t)
        q_next = xarm.ik(target, down, q)
        twist = np.concatenate([(xarm.fk(q_next)[0] - xarm.fk(q)[0]) / 0.004, [0, 0, 0.3]])
        r = m.update(q, twist, 0.004)
        _assert_same(r, reference_update(xarm, cfg, table, [], q, twist, 0.004), f"step {k}")
        acted += r.codes != (StatusCode.NO_WARNING,)
        q = q_next
    assert acted > 0  # it came close enough for the collision rules to act


def test_point_jacobians_from_the_tool_jacobian_equal_the_arms(xarm: ArmKinematics) -> None:
    rng = np.random.default_rng(3)
    kin = _PointKinematics(xarm)
    for _ in range(20):
        q = rng.uniform(xarm.lower, xarm.upper)
        jac = xarm.jacobian(q)
        for body in xarm.link_collision_objects(q):
            point = body.center + rng.normal(0.0, 0.1, 3)
            direct = xarm.point_jacobian(q, body.link, point)[:3]
            for i in range(6):  # J⁺ = I so that q̇ is the twist: one joint at a time
                kin.begin(_Tick(q, jac, np.eye(6)[i], np.zeros((6, 6))))
                kin._tick._jpinv = np.eye(6)  # type: ignore[union-attr]
                *_, vx, vy, vz = kin.at(body.link, point)
                # PyBullet itself agrees with itself to ~1e-8 (fk point vs tool Jacobian)
                np.testing.assert_allclose([vx, vy, vz], direct[:, i], atol=1e-7)


def test_moving_an_obstacle_bumps_its_version_and_matches_scipy() -> None:
    box = Obstacle.box("b", (0.2, 0.4, 0.6))
    v = box.version
    quat = np.array([0.1, -0.3, 0.2, 0.9])  # not normalised: normalised as scipy does
    box.move((1.0, 2.0, 3.0), quat)
    assert box.version == v + 1
    np.testing.assert_allclose(box.rot, Rotation.from_quat(quat).as_matrix(), atol=1e-12)


def test_mesh_obstacle_normals_and_containment() -> None:
    cube = trimesh.creation.box((0.2, 0.2, 0.2))
    mesh = Obstacle("cube", Mesh(cube.vertices, cube.faces), (1.0, 0.0, 0.0))
    assert mesh.contains([1.05, 0.05, -0.05]) and not mesh.contains([1.15, 0.0, 0.0])
    np.testing.assert_allclose(mesh.normal_at([1.09, 0.0, 0.0]), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(mesh.normal_at([1.0, 0.0, -0.2]), [0, 0, -1], atol=1e-12)


class LooseRobot(PointRobot):
    """The point robot's 1 cm sphere behind a 0.5 m bounding radius: the broad phase cannot
    rule the wall out, so only the exact distance (and what the monitor remembers of it) can."""

    def link_collision_objects(self, q: ArrayLike) -> list[_Body]:
        return [
            _Body(b.name, b.link, b.obj, b.center, 0.5) for b in super().link_collision_objects(q)
        ]


def test_far_pairs_are_measured_again_once_the_body_could_have_come_close(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls = 0
    distance = fcl.distance

    def counting(*args: object) -> float:
        nonlocal calls
        calls += 1
        return float(distance(*args))  # type: ignore[arg-type]

    monkeypatch.setattr(fcl, "distance", counting)
    m = monitor(LooseRobot())
    cull = th_dist(0.25) + MonitorConfig().cull_margin_m
    for d in np.arange(0.40, 0.05, -0.001):  # 1 mm per tick towards the wall
        r = m.update(at_distance(float(d)), [-0.25, 0, 0, 0, 0, 0], 0.004)
        assert bool(r.proximities) == (d <= cull + 1e-9), d  # in range exactly when it is
    assert calls < 0.7 * len(np.arange(0.40, 0.05, -0.001))  # far ticks were skipped
    # the wall moving towards a still robot is seen at once
    far = at_distance(0.4)
    assert m.update(far, [0, 0, 0, 0, 0, 0], 0.004).proximities == ()
    wall = m.obstacles[0]
    wall.move(wall.pos + np.array([0.35, 0.0, 0.0]), (0, 0, 0, 1))
    r = m.update(far, [0, 0, 0, 0, 0, 0], 0.004)
    assert r.min_distance_m == pytest.approx(0.05, abs=1e-6)


def test_a_robot_holding_still_is_not_measured_again_until_the_scene_moves() -> None:
    class CountingRobot(PointRobot):
        queries = 0

        def link_collision_objects(self, q: ArrayLike) -> list[_Body]:
            self.queries += 1
            return super().link_collision_objects(q)

    robot = CountingRobot()
    m = monitor(robot)
    q = at_distance(0.03)
    first = m.update(q, [-0.1, 0, 0, 0, 0, 0], 0.004)
    twist = [-0.15, 0.02, 0, 0, 0, 0.3]
    again = m.update(q.copy(), twist, 0.004)  # same q, another twist: the same as measured anew
    assert robot.queries == 1
    fresh = monitor().update(q, twist, 0.004)
    np.testing.assert_array_equal(again.twist, fresh.twist)
    assert again.codes == fresh.codes == (StatusCode.DECELERATE_FOR_COLLISION,)
    assert again.min_distance_m == first.min_distance_m == fresh.min_distance_m
    m.obstacles[0].move((-0.11, 0.0, 0.0), (0, 0, 0, 1))  # the wall backs off 1 cm
    moved = m.update(q, [-0.1, 0, 0, 0, 0, 0], 0.004)
    assert robot.queries == 2 and moved.min_distance_m == pytest.approx(0.04, abs=1e-6)
    m.update(at_distance(0.031), [-0.1, 0, 0, 0, 0, 0], 0.004)
    assert robot.queries == 3


def test_obstacles_from_shapes_and_the_wire() -> None:
    """An obstacle is any bounded shared.geometry shape placed in the world; the stage's
    conversion from wire geometry is the same shapes (planes are not obstacles)."""
    from remote_daemon.stage import collision_shape, monitor_obstacle
    from shared.wire.messages import Primitive

    tilted = (0.0, 0.0, math.sin(0.3), math.cos(0.3))
    box = Obstacle("b", Box((0.1, 0.2, 0.3)), (1.0, 0.0, 0.0), tilted)
    same = Obstacle.box("b", (0.2, 0.4, 0.6), (1.0, 0.0, 0.0), tilted)
    for p in ([1.05, 0.1, 0.2], [1.3, 0.0, 0.0], [0.9, -0.15, 0.31]):
        assert box.contains(p) == same.contains(p)
        np.testing.assert_allclose(box.normal_at(p), same.normal_at(p), atol=1e-15)
    wire = monitor_obstacle("w", Primitive.box(0.1, 0.2, 0.3))
    assert wire is not None and isinstance(wire.shape, Box)
    assert wire.shape.half_extents == (0.1, 0.2, 0.3) and wire.kind == "box"
    assert isinstance(collision_shape(Primitive.capsule(0.05, 0.2)), Capsule)
    assert collision_shape(Primitive.plane()) is None
    assert monitor_obstacle("floor", Primitive.plane()) is None
    with pytest.raises(SceneError, match="bounded"):
        Obstacle("floor", Plane())
    # moving bumps the version the monitor's caches key on, and renormalises the quaternion
    v = box.version
    box.move((0.0, 0.0, 0.0), (0.0, 0.0, 2.0, 0.0))
    assert box.version == v + 1 and box.quat == (0.0, 0.0, 1.0, 0.0)
    np.testing.assert_allclose(box.normal_at([0.0, 0.15, 0.0]), [0, 1, 0], atol=1e-12)


def test_one_speed_rule_for_the_monitor_and_the_remote_config() -> None:
    """v_min below the Cartesian speed limit, the limit at most MAX_SPEED_M_S: the remote's
    configuration refuses at start what the monitor would refuse, naming both values."""
    import pydantic

    from remote_daemon.config import RemoteConfig
    from remote_daemon.monitor import speed_range_error
    from shared.errors import ConfigError

    assert speed_range_error(0.001, 0.25) is None
    for v_min, limit in ((0.01, 0.01), (0.01, 0.005)):
        why = speed_range_error(v_min, limit)
        assert why is not None and f"v_min_m_s={v_min}" in why and f"got {limit}" in why
        with pytest.raises(pydantic.ValidationError, match="must be in"):
            RemoteConfig(max_speed_m_s=limit, monitor={"v_min_m_s": v_min})
        with pytest.raises(ConfigError, match="must be in"):
            StateMonitor(PointRobot(), MonitorConfig(v_min_m_s=v_min), max_speed_m_s=limit)
