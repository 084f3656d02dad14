"""Environment-induced force (spec 03): the law, the summing component, and the ramp the
operator feels against a PyBullet twin."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest

from operator_daemon.envforce import (
    EnvForceConfig,
    EnvironmentForce,
    clamp_force,
    closest_from_pybullet,
    env_force_magnitude,
    lambda_f,
)
from shared.config import validate
from shared.errors import ConfigError


def test_lambda_matches_spec_example() -> None:
    assert lambda_f(3.3, 0.1) == pytest.approx(-25.8, abs=0.05)


def test_force_is_fmax_at_contact_and_quarter_newton_at_df() -> None:
    assert env_force_magnitude(0.0, 3.3, 0.1) == pytest.approx(3.3)
    assert env_force_magnitude(0.1, 3.3, 0.1) == pytest.approx(0.25)
    assert env_force_magnitude(-0.01, 3.3, 0.1) == pytest.approx(3.3)  # penetration
    assert env_force_magnitude(0.1 + 1e-9, 3.3, 0.1) == 0.0  # beyond d_f


def test_force_is_monotone_decreasing_in_distance() -> None:
    ds = np.linspace(0.0, 0.1, 101)
    fs = [env_force_magnitude(float(d)) for d in ds]
    assert all(a > b for a, b in zip(fs, fs[1:], strict=False))


def test_separately_configurable_threshold() -> None:
    assert env_force_magnitude(0.05, 3.3, 0.05) == pytest.approx(0.25)
    assert env_force_magnitude(0.05, 2.0, 0.2) == pytest.approx(2.0 * math.exp(math.log(0.125) / 4))


def test_component_sums_along_normals_and_clamps() -> None:
    env = EnvironmentForce(EnvForceConfig())
    f = env.force([(0.1, (0, 0, 2.0))])  # normal normalised
    np.testing.assert_allclose(f, [0, 0, 0.25])
    # two walls at contact pushing along x and y: 3.3·√2 exceeds the device's 3.3 N
    f = env.force([(0.0, (1, 0, 0)), (0.0, (0, 1, 0))])
    assert np.linalg.norm(f) == pytest.approx(3.3)
    np.testing.assert_allclose(f / np.linalg.norm(f), [2**-0.5, 2**-0.5, 0])
    # opposite walls cancel
    np.testing.assert_allclose(env.force([(0.05, (1, 0, 0)), (0.05, (-1, 0, 0))]), 0, atol=1e-12)
    assert np.all(EnvironmentForce(EnvForceConfig(enabled=False)).force([(0.0, (1, 0, 0))]) == 0)


def test_clamp_keeps_direction() -> None:
    np.testing.assert_allclose(clamp_force([3, 4, 0], 1.0), [0.6, 0.8, 0])
    np.testing.assert_allclose(clamp_force([0.3, 0.4, 0], 1.0), [0.3, 0.4, 0])


def test_config_rejects_fmax_below_noticeable_force() -> None:
    with pytest.raises(ConfigError, match="F_max_n"):
        validate(EnvForceConfig, {"F_max_n": 0.2})
    with pytest.raises(ConfigError, match="d_f_m"):
        validate(EnvForceConfig, {"d_f_m": 0.0})


@pytest.fixture
def twin() -> Iterator[tuple[int, int, int]]:
    """A PyBullet twin in DIRECT mode: a 0.2 m box on the floor and a device-point proxy."""
    cid = p.connect(p.DIRECT)
    box_shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1, 0.1, 0.1], physicsClientId=cid)
    box = p.createMultiBody(0, box_shape, basePosition=[0, 0, 0.1], physicsClientId=cid)
    probe_shape = p.createCollisionShape(p.GEOM_SPHERE, radius=1e-4, physicsClientId=cid)
    probe = p.createMultiBody(0, probe_shape, basePosition=[0, 0, 1.0], physicsClientId=cid)
    yield cid, box, probe
    p.disconnect(cid)


def test_operator_feels_the_ramp_against_the_twin(twin: tuple[int, int, int]) -> None:
    cid, box, probe = twin
    env = EnvironmentForce(EnvForceConfig(F_max_n=3.3, d_f_m=0.1, device_max_force_n=3.3))
    previous = -1.0
    for gap in (0.15, 0.0995, 0.075, 0.05, 0.025, 0.01, 0.0):
        # device point above the box top (z = 0.2), probe radius subtracted by PyBullet
        p.resetBasePositionAndOrientation(
            probe, [0.02, -0.03, 0.2 + gap + 1e-4], [0, 0, 0, 1], physicsClientId=cid
        )
        prox = closest_from_pybullet(probe, [box], 0.1 + 1e-3, cid)
        force = env.force(prox)
        if gap > 0.1 + 1e-3:
            assert prox == [] and np.all(force == 0)
            continue
        (dist, normal) = prox[0]
        assert dist == pytest.approx(gap, abs=1e-4)
        np.testing.assert_allclose(normal, [0, 0, 1], atol=1e-6)  # from the box to the device
        assert force[2] == pytest.approx(3.3 * math.exp(lambda_f(3.3, 0.1) * gap), rel=1e-2)
        assert abs(force[0]) < 1e-9 and abs(force[1]) < 1e-9
        assert force[2] > previous
        previous = float(force[2])
    assert previous == pytest.approx(3.3, rel=1e-2)  # F_max at contact
    # at d_f the operator feels the 0.25 N noticeable force
    p.resetBasePositionAndOrientation(
        probe, [0, 0, 0.2995 + 1e-4], [0, 0, 0, 1], physicsClientId=cid
    )
    f = env.force(closest_from_pybullet(probe, [box], 0.1 + 1e-3, cid))
    assert f[2] == pytest.approx(0.25, abs=0.005)
    # beside the box the force points sideways (normal of the side face)
    p.resetBasePositionAndOrientation(
        probe, [0.13 + 1e-4, 0, 0.1], [0, 0, 0, 1], physicsClientId=cid
    )
    f = env.force(closest_from_pybullet(probe, [box], 0.1 + 1e-3, cid))
    assert f[0] == pytest.approx(3.3 * math.exp(lambda_f(3.3, 0.1) * 0.03), rel=1e-2)
    assert abs(f[2]) < 1e-6
