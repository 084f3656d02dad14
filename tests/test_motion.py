"""shared.motion: the wave shapes, the composite law's pose, prediction by displacement, the
wire dict round trip and field-naming errors."""

from __future__ import annotations

import math

import pytest

from shared.errors import SceneError
from shared.motion import Lateral, MotionLaw, Tilt, parse_motion, wave


def test_waves_start_at_zero_rising_with_unit_peaks() -> None:
    for profile in ("triangle", "sine"):
        assert wave(profile, 0.0, 4.0) == pytest.approx(0.0)
        assert wave(profile, 1.0, 4.0) == pytest.approx(1.0)
        assert wave(profile, 2.0, 4.0) == pytest.approx(0.0, abs=1e-12)
        assert wave(profile, 3.0, 4.0) == pytest.approx(-1.0)
        assert wave(profile, 4.5, 4.0) == pytest.approx(wave(profile, 0.5, 4.0))
    assert wave("triangle", 0.5, 4.0) == pytest.approx(0.5)  # linear


def test_triangle_slide_moves_at_the_declared_speed() -> None:
    lat = Lateral((0.0, 1.0, 0.0), 0.05, 0.05, "triangle")
    assert lat.period_s == pytest.approx(4.0)
    law = MotionLaw(lateral=lat, base_position_m=(0.35, 0.0, 0.05))
    (p0, q0), (p1, _) = law.pose_at(0.2), law.pose_at(0.3)
    assert (p1[1] - p0[1]) / 0.1 == pytest.approx(0.05)
    assert p0[0] == 0.35 and p0[2] == 0.05 and q0 == (0.0, 0.0, 0.0, 1.0)
    sine = Lateral((0.0, 1.0, 0.0), 0.05, 0.05, "sine")
    assert sine.period_s == pytest.approx(2 * math.pi)
    # peak speed of the sine = speed_m_s (at the zero crossing)
    assert (sine.offset_m(1e-4) - sine.offset_m(0.0)) / 1e-4 == pytest.approx(0.05, rel=1e-3)


def test_tilt_rotates_about_the_world_axis_and_predict_moves_by_the_displacement() -> None:
    law = MotionLaw(
        lateral=Lateral((0.0, 1.0, 0.0), 0.05, 0.05, "triangle"),
        tilt=Tilt((1.0, 0.0, 0.0), math.radians(5.0), 10.0, "sine"),
    )
    _, q = law.pose_at(2.5)  # a quarter period: the full 5°
    assert 2.0 * math.atan2(q[0], q[3]) == pytest.approx(math.radians(5.0))
    # an observation off the law's base pose is carried by the law's displacement
    pos, quat = law.predict((0.30, 0.01, 0.06), (0.0, 0.0, 0.0, 1.0), 0.2, 0.3)
    assert pos == pytest.approx((0.30, 0.01 + 0.005, 0.06))
    angle = 2.0 * math.atan2(quat[0], quat[3])
    want = math.radians(5.0) * (math.sin(2 * math.pi * 0.03) - math.sin(2 * math.pi * 0.02))
    assert angle == pytest.approx(want, rel=1e-6)


def test_wire_dict_round_trip_and_law_time() -> None:
    law = parse_motion(
        {
            "type": "composite",
            "epoch_ns": 1_000_000_000,
            "lateral": {"axis": [0, 2, 0], "amplitude_m": 0.05, "speed_m_s": 0.05},
            "tilt": {"axis": [1, 0, 0], "amplitude_rad": 0.087, "period_s": 10.0},
        }
    )
    assert law.lateral is not None and law.lateral.axis == (0.0, 1.0, 0.0)  # normalised
    assert law.lateral.profile == "triangle" and law.tilt is not None
    assert law.tilt.profile == "sine"
    assert law.law_time_s(3_000_000_000) == pytest.approx(2.0)
    assert parse_motion(law.to_dict()) == law


@pytest.mark.parametrize(
    ("motion", "field"),
    [
        ({"type": "orbit"}, "motion.type"),
        ({"lateral": {"amplitude_m": 0.05}}, "motion.lateral.speed_m_s"),
        ({"lateral": {"amplitude_m": 0.05, "speed_m_s": 0.0}}, "motion.lateral.speed_m_s"),
        ({"lateral": {"amplitude_m": 0.05, "speed_m_s": 1, "axis": [0, 0, 0]}}, "axis"),
        ({"lateral": {"amplitude_m": 0.05, "speed_m_s": 1, "profile": "saw"}}, "profile"),
        ({"tilt": {"amplitude_rad": 0.1, "period_s": -1}}, "motion.tilt.period_s"),
        ({"tilt": {"amplitude_rad": "x", "period_s": 1}}, "motion.tilt.amplitude_rad"),
        ({"epoch_ns": 1.5}, "motion.epoch_ns"),
        ({"spin": 1}, "motion.spin"),
        ({"base_orientation_xyzw": [0, 0, 0, 2]}, "base_orientation_xyzw"),
    ],
)
def test_bad_motion_names_the_field(motion: dict, field: str) -> None:
    with pytest.raises(SceneError, match=field.replace(".", r"\.")):
        parse_motion(motion)
