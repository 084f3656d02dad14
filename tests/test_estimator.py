"""The object-state estimator on synthetic tracks with known answers (remote_daemon.estimator)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from pydantic import ValidationError

from remote_daemon.estimator import EstimatorConfig, ObjectEstimator, steady_state_bandwidth_rad_s
from remote_daemon.observer import Observation, ObserverConfig
from shared import quat as qt

MS = 1_000_000
SIGMA_M = 0.0003  # the bench's motion-capture-like observer
SIGMA_RAD = math.radians(0.1)
NOISY = ObserverConfig(position_noise_m=SIGMA_M, orientation_noise_rad=SIGMA_RAD)
V = (0.05, -0.02, 0.01)  # m/s
W = (0.0, 0.05, 0.02)  # rad/s
P0 = (0.4, 0.1, 0.2)


def true_pose(t_s: float) -> tuple[tuple[float, float, float], qt.Quat]:
    pos = (P0[0] + V[0] * t_s, P0[1] + V[1] * t_s, P0[2] + V[2] * t_s)
    return pos, qt.from_rotvec((W[0] * t_s, W[1] * t_s, W[2] * t_s))


def run_track(
    est: ObjectEstimator,
    n: int,
    *,
    seed: int = 0,
    noise: bool = True,
    delay_ms: int = 0,
    pose=true_pose,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(estimate error m, raw error m, estimate error rad, raw error rad) per tick, against
    the true pose at ``now`` (the estimator predicts over the measurement delay)."""
    rng = np.random.default_rng(seed)
    ep, rp, eo, ro = [], [], [], []
    for k in range(n + delay_ms):
        now_ns = k * MS
        shown_ns = max(0, now_ns - delay_ms * MS)
        pos, q = pose(shown_ns / 1e9)
        dp = rng.normal(0.0, SIGMA_M, 3) if noise else np.zeros(3)
        do = rng.normal(0.0, SIGMA_RAD, 3) if noise else np.zeros(3)
        meas = Observation(
            (pos[0] + dp[0], pos[1] + dp[1], pos[2] + dp[2]),
            qt.mul(qt.from_rotvec(do), q),
            (0.0, 0.0, 0.0),
            shown_ns,
        )
        out = est.update(now_ns, {7: meas})[7]
        if k < delay_ms:
            continue
        tp, tq = pose(now_ns / 1e9)
        ep.append(np.subtract(out.position_m, tp))
        rp.append(np.subtract(meas.position_m, pose(shown_ns / 1e9)[0]))
        eo.append(qt.relative_rotvec(out.orientation_xyzw, tq))
        ro.append(do)
    return np.array(ep), np.array(rp), np.array(eo), np.array(ro)


def test_noise_variance_is_divided_on_a_constant_velocity_track() -> None:
    """σ = 0.3 mm / 0.1° at 1 kHz: the position error variance is divided by at least 15 (the
    steady-state theory says ≈ 22 for the defaults) and the orientation's by at least 40
    (theory ≈ 52), with no bias."""
    est = ObjectEstimator(EstimatorConfig(), NOISY)
    ep, rp, eo, ro = run_track(est, 6000)
    ep, rp, eo, ro = ep[1000:], rp[1000:], eo[1000:], ro[1000:]  # after convergence
    assert rp.var() / ep.var() >= 15.0
    assert ro.var() / eo.var() >= 40.0
    assert np.all(np.abs(ep.mean(axis=0)) < 2e-5)  # no lag: the mean error is ~0 (20 µm)
    assert np.all(np.abs(eo.mean(axis=0)) < 1e-4)
    # the filter's own variance agrees with what it achieves (within 30 %)
    var = est.variances(7)
    assert var is not None
    assert var[0] == pytest.approx(ep.var(), rel=0.3)


def test_no_lag_in_steady_state_on_a_constant_velocity_track() -> None:
    """Noise-free measurements of a constant-velocity track, filtered as if σ were 0.3 mm:
    after 0.5 s the estimate is on the track (< 1 µm, < 1 µrad)."""
    est = ObjectEstimator(EstimatorConfig(), NOISY)
    ep, _, eo, _ = run_track(est, 2000, noise=False)
    assert np.abs(ep[500:]).max() < 1e-6
    assert np.abs(eo[500:]).max() < 1e-6


def test_measurement_delay_is_predicted_away() -> None:
    """Observations 20 ms old: the output is the pose *now* (< 1 µm once converged), and the
    observed instant is kept (loop C); with ``predict_to_now`` off it lags by v·20 ms."""
    est = ObjectEstimator(EstimatorConfig(), NOISY)
    ep, _, eo, _ = run_track(est, 2000, noise=False, delay_ms=20)
    assert np.abs(ep[500:]).max() < 1e-6
    assert np.abs(eo[500:]).max() < 1e-6
    obs = Observation(P0, qt.IDENTITY, (0.0, 0.0, 0.0), 100 * MS)
    assert est.update(120 * MS, {1: obs})[1].true_ns == 100 * MS

    off = ObjectEstimator(EstimatorConfig(predict_to_now=False), NOISY)
    ep, _, _, _ = run_track(off, 2000, noise=False, delay_ms=20)
    lag = math.sqrt(sum(v * v for v in V)) * 0.020
    assert np.linalg.norm(ep[-1]) == pytest.approx(lag, rel=1e-3)


def _step_pose(step_m: float, step_rad: float):
    def pose(t_s: float) -> tuple[tuple[float, float, float], qt.Quat]:
        s = t_s >= 0.5
        return (P0[0] + (step_m if s else 0.0), P0[1], P0[2]), qt.from_rotvec(
            (step_rad if s else 0.0, 0.0, 0.0)
        )

    return pose


def test_a_small_step_settles_within_stated_time() -> None:
    """A 2 mm / 0.03 rad step (below the reset thresholds) at 0.5 s: within 5 % of the step
    after 0.2 s (position) and 0.5 s (orientation), and stays there; the theory: ω ≈ 32 and
    13.5 rad/s, damping 1/√2."""
    est = ObjectEstimator(EstimatorConfig(), NOISY)
    ep, _, eo, _ = run_track(est, 2000, noise=False, pose=_step_pose(0.002, 0.03))
    assert np.abs(ep[500]).max() > 0.0015  # the step is filtered, not passed through
    assert np.abs(ep[700:]).max() < 0.05 * 0.002
    assert np.abs(eo[1000:]).max() < 0.05 * 0.03
    assert est.resets == 0


def test_a_jump_restarts_the_track() -> None:
    """A 20 mm / 0.3 rad jump (above the thresholds): the estimate is there in the same tick."""
    est = ObjectEstimator(EstimatorConfig(), NOISY)
    ep, _, eo, _ = run_track(est, 1000, noise=False, pose=_step_pose(0.02, 0.3))
    assert np.abs(ep[500:]).max() < 1e-9
    assert np.abs(eo[500:]).max() < 1e-9
    assert est.resets == 2


def test_a_noise_free_observer_passes_measurements_through() -> None:
    """σ = 0 (the observer's default): no filtering lag, even while the track converges."""
    est = ObjectEstimator(EstimatorConfig(), ObserverConfig())
    ep, _, eo, _ = run_track(est, 500, noise=False)
    assert np.abs(ep[20:]).max() < 1e-6
    assert np.abs(eo[20:]).max() < 1e-6


def test_config_overrides_the_observer_sigma() -> None:
    """σ from the estimator's config beats the observer's: a tiny σ follows a 2 mm step in a
    few tens of ms, the observer's 0.3 mm does not."""
    fast = ObjectEstimator(EstimatorConfig(position_noise_m=1e-6), NOISY)
    slow = ObjectEstimator(EstimatorConfig(), NOISY)
    ep_fast, _, _, _ = run_track(fast, 600, noise=False, pose=_step_pose(0.002, 0.0))
    ep_slow, _, _, _ = run_track(slow, 600, noise=False, pose=_step_pose(0.002, 0.0))
    assert np.abs(ep_fast[520:]).max() < 1e-4  # within 5 % after 20 ms
    assert np.abs(ep_slow[520]).max() > 2e-4


def test_disabled_objects_missing_and_reappearing() -> None:
    obs = Observation((1.0, 2.0, 3.0), qt.IDENTITY, (0.1, 0.0, 0.0), 5 * MS)
    off = ObjectEstimator(EstimatorConfig(enabled=False), NOISY)
    assert off.update(5 * MS, {3: obs}) == {3: obs}
    est = ObjectEstimator(EstimatorConfig(), NOISY)
    assert est.update(5 * MS, {3: obs})[3].position_m == (1.0, 2.0, 3.0)  # first: as measured
    assert est.variances(3) is not None
    assert est.update(6 * MS, {}) == {}
    assert est.variances(3) is None  # gone: the track is dropped
    later = Observation((1.5, 2.0, 3.0), qt.IDENTITY, (0.0, 0.0, 0.0), 9 * MS)
    assert est.update(9 * MS, {3: later})[3].position_m == (1.5, 2.0, 3.0)  # a new track
    # an older frame than the last one folded in changes nothing
    before = est.update(9 * MS, {3: later})[3]
    assert est.update(9 * MS, {3: obs})[3].position_m == before.position_m


def test_bandwidth_formula() -> None:
    w = steady_state_bandwidth_rad_s(1e-4, SIGMA_M, 1e-3)
    assert w == pytest.approx(32.5, rel=0.01)


@pytest.mark.parametrize(
    "field, value",
    [
        ("position_noise_m", -1.0),
        ("acceleration_psd_m2_s3", 0.0),
        ("reset_position_m", 0.0),
        ("max_prediction_ms", -1.0),
    ],
)
def test_config_rejects_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValidationError, match=field):
        EstimatorConfig.model_validate({field: value})


def test_per_object_update_cost() -> None:
    """The 1 kHz budget is 15 µs per object per tick; measured ≈ 6–10 µs on the development
    machine. The bound here is loose (shared CI cores), the figure is printed."""
    est = ObjectEstimator(EstimatorConfig(), NOISY)
    rng = np.random.default_rng(1)
    n = 3000
    frames = []
    for k in range(n):
        pos, q = true_pose(k / 1000)
        d = rng.normal(0.0, SIGMA_M, 3)
        frames.append(
            {
                1: Observation(
                    (pos[0] + d[0], pos[1] + d[1], pos[2] + d[2]), q, (0.0, 0.0, 0.0), k * MS
                ),
            }
        )
    best = math.inf
    for _ in range(3):
        est.reset()
        t0 = time.perf_counter_ns()
        for k, f in enumerate(frames):
            est.update((k + 5) * MS, f)
        best = min(best, (time.perf_counter_ns() - t0) / n / 1e3)
    print(f"estimator update: {best:.2f} µs per object per tick")
    assert best < 60.0
