"""The object-state estimator: noisy, delayed observations in, smooth current poses out. Pure.

Between the observer (:mod:`remote_daemon.observer`: a tracker with measurement delay and
Gaussian noise) and its users (the mismatch mapper, the state monitor's moving obstacles, the
published object states), one constant-velocity Kalman filter per object:

- **position**: state (x, v) per axis, white-noise-acceleration model with spectral density
  ``acceleration_psd_m2_s3`` (q); measurement noise σ = the observer's configured
  ``position_noise_m`` (``position_noise_m`` here overrides it). The three axes share one
  2×2 covariance (the same q, σ and time steps), so the covariance work is done once per object.
- **orientation**: the same filter on a small-angle error state: the estimate is a unit
  quaternion q̂ and a world-frame angular velocity ω̂; a measurement's innovation is the
  rotation vector of q_meas · q̂⁻¹, and a correction δ rotates q̂ by exp(δ) on the left (the
  multiplicative / error-state form, so there is no quaternion normalisation drift and no
  singularity). Process noise ``angular_acceleration_psd_rad2_s3``, measurement noise the
  observer's ``orientation_noise_rad``.

Each observation is stamped with the instant it shows (``Observation.true_ns``: a tracker's
frame time stamp), so the filter's time steps are those of the measurements, whatever the
tick jitter. The estimate at that instant is then **predicted forward to now** with the
estimated velocities (``predict_to_now``), which removes the measurement delay from a
constant-velocity motion (spec 02: measurement delay "must be kept small, or predicted away";
the prediction is capped at ``max_prediction_ms``). The output keeps the observation's
``true_ns``, so loop C still measures from the physical instant observed.

How the parameters set the behaviour (the continuous-time steady state, R = σ²·dt the
measurement noise density): the filter is a second-order loop with natural frequency
ω = (q / R)^¼ and damping 1/√2; its steady-state position variance is √2·ω·R = √2·ω·dt·σ², so it
divides the measurement variance by about 1 / (√2·ω·dt); it follows a constant velocity with no
lag in steady state, and a velocity change Δv (a board reversing) costs a transient of peak
≈ 0.46·Δv/ω that decays in ≈ 4.5/ω. With the defaults (q = 1e-4 m²/s³) and the bench's
motion-capture-like observer (σ = 0.3 mm, 1 kHz): ω ≈ 32 rad/s (5 Hz), variance ÷ ≈ 20, a
0.1 m/s reversal costs ≈ 1.4 mm for ≈ 0.1 s. A noise-free observer (σ = 0) gives R ≈ 0 and a
filter that passes the measurements through (σ is floored at ``min_noise_m`` /
``min_noise_rad`` only to keep the arithmetic finite).

A jump larger than ``reset_position_m`` / ``reset_orientation_rad`` (a model correction, an
object moved by hand, a tracker re-acquiring) is not filtered: the track restarts at the
measurement, so it does not glide there over the filter's settling time. An object missing
from the observations loses its track; a new one starts at its first measurement with zero
velocity and a velocity variance of ``initial_speed_m_s``² (converging in a few tens of ms).

Cost: plain float arithmetic (:mod:`shared.quat`, no numpy or scipy per tick); about 10 µs
per object per update on the development machine (``tests/test_estimator.py`` bounds it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from pydantic import Field

from remote_daemon.observer import Observation, ObserverConfig
from shared import quat as qt
from shared.config import Frozen


class EstimatorConfig(Frozen):
    """The object-state estimator (module docstring); units in the names."""

    enabled: bool = Field(
        default=True, description="off: the observations reach the mapper and monitor unfiltered"
    )
    position_noise_m: float | None = Field(
        default=None, ge=0.0, description="measurement σ per axis (None: the observer's)"
    )
    orientation_noise_rad: float | None = Field(
        default=None, ge=0.0, description="measurement σ per axis (None: the observer's)"
    )
    acceleration_psd_m2_s3: float = Field(
        default=1e-4,
        gt=0.0,
        description="spectral density of the objects' acceleration (white-noise model): larger "
        "follows velocity changes faster and filters less",
    )
    angular_acceleration_psd_rad2_s3: float = Field(default=1e-4, gt=0.0)
    predict_to_now: bool = Field(
        default=True, description="predict each estimate forward over the measurement delay"
    )
    max_prediction_ms: float = Field(default=200.0, ge=0.0)
    reset_position_m: float = Field(
        default=0.01, gt=0.0, description="a position innovation above this restarts the track"
    )
    reset_orientation_rad: float = Field(default=0.1, gt=0.0)
    initial_speed_m_s: float = Field(default=0.5, gt=0.0)
    initial_angular_speed_rad_s: float = Field(default=1.0, gt=0.0)
    min_noise_m: float = Field(default=1e-6, gt=0.0)
    min_noise_rad: float = Field(default=1e-6, gt=0.0)


class _Track:
    """One object's filter state: position (x, v, 2×2 P shared by the axes) and orientation
    (q̂, ω̂, 2×2 P shared by the axes), at the instant ``t_ns``."""

    __slots__ = (
        "p11",
        "p12",
        "p22",
        "q",
        "r11",
        "r12",
        "r22",
        "t_ns",
        "vx",
        "vy",
        "vz",
        "wx",
        "wy",
        "wz",
        "x",
        "y",
        "z",
    )

    def __init__(self, obs: Observation, var_m2: float, var_rad2: float, cfg: EstimatorConfig):
        self.t_ns = obs.true_ns
        self.x, self.y, self.z = obs.position_m
        self.vx = self.vy = self.vz = 0.0
        self.p11, self.p12, self.p22 = var_m2, 0.0, cfg.initial_speed_m_s**2
        self.q = qt.normalize(obs.orientation_xyzw)
        self.wx = self.wy = self.wz = 0.0
        self.r11, self.r12, self.r22 = var_rad2, 0.0, cfg.initial_angular_speed_rad_s**2


class ObjectEstimator:
    """Per-object constant-velocity Kalman filters (module docstring).

    ``observer``: the observer's configuration, whose σ are the measurement noise unless the
    estimator's own config overrides them.
    """

    def __init__(
        self, config: EstimatorConfig | None = None, observer: ObserverConfig | None = None
    ) -> None:
        self.config = cfg = config or EstimatorConfig()
        obs_cfg = observer or ObserverConfig()
        sp = cfg.position_noise_m if cfg.position_noise_m is not None else obs_cfg.position_noise_m
        so = (
            cfg.orientation_noise_rad
            if cfg.orientation_noise_rad is not None
            else obs_cfg.orientation_noise_rad
        )
        self._var_m2 = max(sp, cfg.min_noise_m) ** 2
        self._var_rad2 = max(so, cfg.min_noise_rad) ** 2
        self._qp = cfg.acceleration_psd_m2_s3
        self._qo = cfg.angular_acceleration_psd_rad2_s3
        self._reset_m2 = cfg.reset_position_m**2
        self._reset_rad = cfg.reset_orientation_rad
        self._max_pred_ns = round(cfg.max_prediction_ms * 1e6)
        self._tracks: dict[int, _Track] = {}
        self.resets = 0  # tracks restarted by a jump (not counting new tracks)

    def reset(self) -> None:
        """Forget every track."""
        self._tracks.clear()

    def update(
        self, now_ns: int, observations: Mapping[int, Observation]
    ) -> dict[int, Observation]:
        """Fold in this tick's observations; returns the estimates at ``now_ns`` (or at the
        observations' instants with ``predict_to_now`` off), one per observed object. Disabled:
        the observations themselves."""
        if not self.config.enabled:
            return dict(observations)
        tracks = self._tracks
        if len(tracks) != len(observations) or any(k not in observations for k in tracks):
            for k in [k for k in tracks if k not in observations]:
                del tracks[k]
        out: dict[int, Observation] = {}
        for oid, obs in observations.items():
            tr = tracks.get(oid)
            if tr is None:
                tracks[oid] = tr = _Track(obs, self._var_m2, self._var_rad2, self.config)
            else:
                self._step(tr, obs)
            out[oid] = self._output(tr, now_ns)
        return out

    def _step(self, tr: _Track, obs: Observation) -> None:
        dt = (obs.true_ns - tr.t_ns) * 1e-9
        if dt < 0.0:  # an older frame than the one already folded in: ignore it
            return
        tr.t_ns = obs.true_ns
        mx, my, mz = obs.position_m
        # -- position: predict ---------------------------------------------------------
        if dt > 0.0:
            tr.x += tr.vx * dt
            tr.y += tr.vy * dt
            tr.z += tr.vz * dt
            tr.p11, tr.p12, tr.p22 = _cv_predict(tr.p11, tr.p12, tr.p22, self._qp, dt)
        ex, ey, ez = mx - tr.x, my - tr.y, mz - tr.z
        if ex * ex + ey * ey + ez * ez > self._reset_m2:
            self.resets += 1
            tr.x, tr.y, tr.z = mx, my, mz
            tr.vx = tr.vy = tr.vz = 0.0
            tr.p11, tr.p12, tr.p22 = self._var_m2, 0.0, self.config.initial_speed_m_s**2
        else:  # update
            k1, k2, tr.p11, tr.p12, tr.p22 = _cv_update(tr.p11, tr.p12, tr.p22, self._var_m2)
            tr.x += k1 * ex
            tr.y += k1 * ey
            tr.z += k1 * ez
            tr.vx += k2 * ex
            tr.vy += k2 * ey
            tr.vz += k2 * ez
        # -- orientation (error state, world frame): predict ---------------------------
        if dt > 0.0:
            if tr.wx != 0.0 or tr.wy != 0.0 or tr.wz != 0.0:
                tr.q = _exp_mul(tr.wx * dt, tr.wy * dt, tr.wz * dt, tr.q)
            tr.r11, tr.r12, tr.r22 = _cv_predict(tr.r11, tr.r12, tr.r22, self._qo, dt)
        rx, ry, rz = _innovation(obs.orientation_xyzw, tr.q)
        if rx * rx + ry * ry + rz * rz > self._reset_rad * self._reset_rad:
            self.resets += 1
            tr.q = qt.normalize(obs.orientation_xyzw)
            tr.wx = tr.wy = tr.wz = 0.0
            tr.r11, tr.r12 = self._var_rad2, 0.0
            tr.r22 = self.config.initial_angular_speed_rad_s**2
        else:
            k1, k2, tr.r11, tr.r12, tr.r22 = _cv_update(tr.r11, tr.r12, tr.r22, self._var_rad2)
            tr.q = _exp_mul(k1 * rx, k1 * ry, k1 * rz, tr.q)
            tr.wx += k2 * rx
            tr.wy += k2 * ry
            tr.wz += k2 * rz

    def _output(self, tr: _Track, now_ns: int) -> Observation:
        vel = (tr.vx, tr.vy, tr.vz)
        h_ns = min(now_ns - tr.t_ns, self._max_pred_ns) if self.config.predict_to_now else 0
        if h_ns <= 0:
            return Observation((tr.x, tr.y, tr.z), tr.q, vel, tr.t_ns)
        h = h_ns * 1e-9
        pos = (tr.x + tr.vx * h, tr.y + tr.vy * h, tr.z + tr.vz * h)
        quat = tr.q
        if tr.wx != 0.0 or tr.wy != 0.0 or tr.wz != 0.0:
            quat = _exp_mul(tr.wx * h, tr.wy * h, tr.wz * h, quat)
        return Observation(pos, quat, vel, tr.t_ns)

    def variances(self, object_id: int) -> tuple[float, float] | None:
        """The filter's own (position m², orientation rad²) variance per axis of an object's
        estimate at its last measurement instant (None: no track)."""
        tr = self._tracks.get(object_id)
        return None if tr is None else (tr.p11, tr.r11)


def _exp_mul(rx: float, ry: float, rz: float, q: qt.Quat) -> qt.Quat:
    """exp(r)·q, normalised: ``q`` turned by the world-frame rotation vector ``r`` (the
    products of :func:`shared.quat.from_rotvec` and :func:`shared.quat.mul`, written out)."""
    a2 = rx * rx + ry * ry + rz * rz
    if a2 > 1e-8:
        a = math.sqrt(a2)
        k = math.sin(0.5 * a) / a
        aw = math.cos(0.5 * a)
    else:  # the series: sin(a/2)/a = 1/2 − a²/48, cos(a/2) = 1 − a²/8 (error < 1e-17)
        k = 0.5 - a2 / 48.0
        aw = 1.0 - a2 / 8.0
    ax, ay, az = rx * k, ry * k, rz * k
    bx, by, bz, bw = q
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    n = 1.0 / math.sqrt(x * x + y * y + z * z + w * w)
    return (x * n, y * n, z * n, w * n)


def _innovation(m: qt.Quat, q: qt.Quat) -> qt.Vec3:
    """The world-frame rotation vector from ``q`` to ``m``: to_rotvec(m·q⁻¹), written out."""
    mx, my, mz, mw = m
    bx, by, bz, bw = -q[0], -q[1], -q[2], q[3]
    x = mw * bx + mx * bw + my * bz - mz * by
    y = mw * by - mx * bz + my * bw + mz * bx
    z = mw * bz + mx * by - my * bx + mz * bw
    w = mw * bw - mx * bx - my * by - mz * bz
    if w < 0.0:  # the same rotation, the shorter way round
        x, y, z, w = -x, -y, -z, -w
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0 / w
    return (x * k, y * k, z * k)


def steady_state_bandwidth_rad_s(psd: float, noise: float, dt_s: float) -> float:
    """The continuous-time natural frequency ω = (q / (σ²·dt))^¼ of the filter for a process
    spectral density ``psd``, a measurement σ ``noise`` and a measurement period ``dt_s``."""
    return math.sqrt(math.sqrt(psd / (noise * noise * dt_s)))


def _cv_predict(
    p11: float, p12: float, p22: float, q: float, dt: float
) -> tuple[float, float, float]:
    """The constant-velocity model's covariance (value, rate; shared by every axis of a
    quantity) predicted over ``dt`` with white-acceleration intensity ``q``."""
    return (
        p11 + (dt * (2.0 * p12 + dt * p22) + q * dt * dt * dt / 3.0),
        p12 + dt * p22 + 0.5 * q * dt * dt,
        p22 + q * dt,
    )


def _cv_update(
    p11: float, p12: float, p22: float, var: float
) -> tuple[float, float, float, float, float]:
    """A value measurement of variance ``var``: the gains (value, rate) and the updated
    covariance ``(k1, k2, p11, p12, p22)``. Position and orientation use it alike."""
    s = p11 + var
    k1, k2 = p11 / s, p12 / s
    return k1, k2, (1.0 - k1) * p11, (1.0 - k1) * p12, p22 - k2 * p12
