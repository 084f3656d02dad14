"""Path smoothness of the robot command (spec 07, E4): how hard the commanded tool position
jerks, from the command stream itself. Pure.

Input: the command instants (ns) and positions (m), in order. Velocity, acceleration and jerk
are successive finite differences, each divided by its own interval, so a skipped controller
tick (a hold) is a longer interval, not a spike. Reported: the largest step between two
commands (mm), the largest and 99th-percentile jerk magnitude (m/s³), the largest acceleration
(m/s²).
"""

from __future__ import annotations

import numpy as np


def path_smoothness(t_ns: np.ndarray, position_m: np.ndarray) -> dict[str, float]:
    """``cmd_step_max_mm``, ``cmd_jerk_max_m_s3``, ``cmd_jerk_p99_m_s3``, ``cmd_accel_max_m_s2``
    (NaN where the path is too short)."""
    t = np.asarray(t_ns, dtype=np.int64).ravel()
    p = np.asarray(position_m, dtype=float).reshape(-1, 3)
    if len(t) != len(p):
        raise ValueError(f"one instant per command: {len(t)} instants, {len(p)} positions")
    nan = float("nan")
    out = {
        "cmd_step_max_mm": nan,
        "cmd_jerk_max_m_s3": nan,
        "cmd_jerk_p99_m_s3": nan,
        "cmd_accel_max_m_s2": nan,
    }
    if len(t) >= 2:
        dt = np.diff(t) / 1e9
        if np.any(dt <= 0):
            raise ValueError("command instants must increase")
        dp = np.diff(p, axis=0)
        out["cmd_step_max_mm"] = float(np.linalg.norm(dp, axis=1).max() * 1e3)
        v = dp / dt[:, None]
        if len(v) >= 2:
            ta = 0.5 * (dt[1:] + dt[:-1])
            a = np.diff(v, axis=0) / ta[:, None]
            out["cmd_accel_max_m_s2"] = float(np.linalg.norm(a, axis=1).max())
            if len(a) >= 2:
                j = np.diff(a, axis=0) / dt[1:-1, None]
                mag = np.linalg.norm(j, axis=1)
                out["cmd_jerk_max_m_s3"] = float(mag.max())
                out["cmd_jerk_p99_m_s3"] = float(np.percentile(mag, 99))
    return out
