"""Observer: measurement delay from a ring of past states, seeded noise, velocities."""

from __future__ import annotations

import numpy as np
import pytest

from remote_daemon.observer import Observer, ObserverConfig

MS = 1_000_000
Q = (0.0, 0.0, 0.0, 1.0)


def test_delay_noise_and_velocity() -> None:
    obs = Observer(ObserverConfig(measurement_delay_ms=20.0))
    assert obs.observe(0) == {}
    for k in range(100):
        obs.record(k * MS, {1: ((0.0, 0.05 * k / 1000, 0.0), Q)})
    o = obs.observe(99 * MS)[1]
    assert o.true_ns == 79 * MS
    assert o.position_m[1] == pytest.approx(0.05 * 79 / 1000)
    assert o.velocity_m_s[1] == pytest.approx(0.05)
    a = Observer(ObserverConfig(position_noise_m=1e-3, seed=3))
    b = Observer(ObserverConfig(position_noise_m=1e-3, seed=3))
    for ob in (a, b):
        for k in range(500):
            ob.record(k * MS, {1: ((0.0, 0.0, 0.0), Q)})
    xa = np.array([a.observe(k * MS)[1].position_m for k in range(500)])
    xb = np.array([b.observe(k * MS)[1].position_m for k in range(500)])
    assert np.array_equal(xa, xb)  # seeded
    assert 0.7e-3 < xa.std() < 1.3e-3
