"""An irregular board motion no motion law predicts: a bounded random walk of the lead screw
and the tilt (a board pushed by hand), written as a scene motion file. Pure but for the write.

The lead-screw offset along ``axis`` and the tilt about ``tilt_axis`` each have a velocity that
is an Ornstein-Uhlenbeck process (RMS ``speed_m_s`` / ``tilt_rate_deg_s``, correlation time
``correlation_s``), reflected at ±``amplitude_m`` / ±``tilt_amplitude_deg``. The walk is played
for ``duration_s`` forward then backward, so the scene's looped table
(:class:`remote_daemon.scene.MotionFile`) has no jump. Seeded: the same seed, the same motion.
A motion file travels with ``ObjectAdded.motion = None``: the operator's motion-law predictor
has no law for it and falls back to constant velocity.

``remote_daemon/scenes/whiteboard_random_walk.toml`` is the shipped scene with such a board
(its table, ``board_random_walk.csv``, is :func:`write_motion_file` at the defaults, seed 0).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pydantic import Field

from shared.config import Frozen

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class RandomWalkConfig(Frozen):
    """See the module docstring."""

    axis: Vec3 = (0.0, 1.0, 0.0)
    amplitude_m: float = Field(default=0.05, gt=0.0, le=1.0)
    speed_m_s: float = Field(default=0.05, gt=0.0, le=1.0, description="RMS lateral speed")
    tilt_axis: Vec3 = (1.0, 0.0, 0.0)
    tilt_amplitude_deg: float = Field(default=5.0, ge=0.0, le=45.0)
    tilt_rate_deg_s: float = Field(default=3.0, ge=0.0, le=90.0, description="RMS tilt rate")
    correlation_s: float = Field(default=0.3, gt=0.0, le=60.0)
    duration_s: float = Field(default=30.0, gt=0.0, le=3600.0)
    step_ms: float = Field(default=20.0, gt=0.0, le=1000.0)
    seed: int = 0


def _walk(
    rng: np.random.Generator, n: int, dt: float, tau: float, rms: float, bound: float
) -> np.ndarray:
    decay = math.exp(-dt / tau)
    kick = math.sqrt(1.0 - decay * decay) * rms
    out = np.zeros(n)
    if rms <= 0.0 or bound <= 0.0:
        return out
    noise = rng.standard_normal(n)
    x = v = 0.0
    for k in range(1, n):
        v = decay * v + kick * float(noise[k])
        x += v * dt
        if abs(x) > bound:  # reflect at the end stops
            x = math.copysign(2.0 * bound - abs(x), x)
            v = -v
        out[k] = x
    return out


def random_walk_poses(
    cfg: RandomWalkConfig, base_position_m: Vec3, base_orientation_xyzw: Quat
) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, poses)``: poses are ``x, y, z, qx, qy, qz, qw`` rows, forward then back."""
    rng = np.random.default_rng(cfg.seed)
    dt = cfg.step_ms / 1e3
    n = max(2, round(cfg.duration_s / dt) + 1)
    lateral = _walk(rng, n, dt, cfg.correlation_s, cfg.speed_m_s, cfg.amplitude_m)
    tilt = _walk(
        rng,
        n,
        dt,
        cfg.correlation_s,
        math.radians(cfg.tilt_rate_deg_s),
        math.radians(cfg.tilt_amplitude_deg),
    )
    lateral = np.concatenate([lateral, lateral[-2::-1]])
    tilt = np.concatenate([tilt, tilt[-2::-1]])
    ax = np.asarray(cfg.axis, dtype=float) / np.linalg.norm(cfg.axis)
    tax = np.asarray(cfg.tilt_axis, dtype=float) / np.linalg.norm(cfg.tilt_axis)
    pos = np.asarray(base_position_m, dtype=float)[None, :] + lateral[:, None] * ax[None, :]
    half = 0.5 * tilt
    rx, ry, rz = (tax[None, :] * np.sin(half)[:, None]).T
    rw = np.cos(half)
    bx, by, bz, bw = base_orientation_xyzw  # R(tilt) · base, Hamilton product in xyzw
    quat = np.column_stack(
        [
            rw * bx + rx * bw + ry * bz - rz * by,
            rw * by - rx * bz + ry * bw + rz * bx,
            rw * bz + rx * by - ry * bx + rz * bw,
            rw * bw - rx * bx - ry * by - rz * bz,
        ]
    )
    return dt * np.arange(len(lateral)), np.column_stack([pos, quat])


def write_motion_file(
    path: Path, cfg: RandomWalkConfig, base_position_m: Vec3, base_orientation_xyzw: Quat
) -> Path:
    """Write the walk as a scene motion file (``t_s,x_m,y_m,z_m,qx,qy,qz,qw``)."""
    t_s, poses = random_walk_poses(cfg, base_position_m, base_orientation_xyzw)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w") as fh:
        fh.write("t_s,x_m,y_m,z_m,qx,qy,qz,qw\n")
        for t, p in zip(t_s, poses, strict=True):
            fh.write(f"{t:.3f}," + ",".join(f"{v:.6f}" for v in p) + "\n")
    tmp.replace(path)  # atomic: parallel workers may write the same file
    return path
