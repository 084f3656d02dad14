"""``teleop-bench monitor`` (E6): the state monitor on a simulated xArm6 against a
direction-blind baseline, in the same run.

The arm is :class:`remote_daemon.arm.ArmKinematics` (pybullet_data xArm6, 0.1 m tool, 1 cm
radius) integrated kinematically at 250 Hz: q += J⁺·twist·dt (damped least squares, joint
limits clipped). Scenarios:

- ``table``: tool driven straight down at a table top, at 0.05 … 0.25 m/s;
- ``wall``: tool driven straight out (+x) at a wall, same speeds;
- ``singularity``: ``elbow`` — driven straight out with no obstacle until the arm stretches;
  ``wrist`` — twisted toward the wrist-singular pose (q5 ≈ −0.28 rad);
- ``slide``: 0.2 m along a wall at 1 cm distance at 0.1 m/s.

Baseline (MoveIt Servo's): the whole command is scaled by exp(k·(d − thr)) when the smallest
distance d of any body is below thr (k = −ln(0.001)/thr, so 1 at thr and 0.001 at contact;
halt at d ≤ 0), regardless of direction; thr = th_dist(‖v‖), the monitor's own threshold, so
only direction-blindness differs. At singularities the baseline is Servo's condition-number
scaling (linear from 1 at κ = 17 to 0 at κ = 30, only when κ grows).

Rows (spec 08): ``{"target", "pose", "method", "speed_m_s", "min_distance_m", "contact",
"min_abs_det"}``; metrics ``slide_time_s``, ``slide_time_baseline_s`` and more.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fcl
import numpy as np
import typer
from numpy.typing import NDArray

from bench.results import make_result, percentiles, print_metrics, write_json
from remote_daemon.arm import ArmKinematics
from remote_daemon.monitor import MonitorConfig, Obstacle, StateMonitor, th_dist

Vec = NDArray[np.float64]

SPEEDS_M_S = (0.05, 0.10, 0.15, 0.20, 0.25)
DT_S = 0.004
Q0 = np.array([0.0, -0.5, -0.8, 0.0, 1.3, 0.0])
Q_WRIST = np.array([0.0, -0.5, -0.8, 0.0, -0.28, 0.0])
TH_DET = 0.008  # the xArm6's |det J| is ~0.03 in mid-workspace; spec's 0.05 is another arm's
DET_STOP = 0.001
SLIDE_SPEED_M_S = 0.1
DLS_DAMPING = 0.01
KAPPA_LOW, KAPPA_HIGH = 17.0, 30.0  # MoveIt Servo defaults; κ(Q0) ≈ 9 on the xArm6
SLIDE_LENGTH_M = 0.2


@dataclass
class Run:
    min_distance_m: float
    contact: bool
    min_abs_det: float
    travelled_m: float
    sim_time_s: float


def _dls(jac: NDArray[np.float64], twist: Vec, damping: float = 0.01) -> Vec:
    """The simulated robot's twist-to-joint-rate map (the monitor predicts with the same)."""
    return jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(6), twist)


def min_distance(arm: ArmKinematics, obstacles: Sequence[Obstacle], q: Vec) -> float:
    """Smallest FCL distance between any robot body and any obstacle (no culling)."""
    best = math.inf
    request = fcl.DistanceRequest(enable_signed_distance=True)
    for body in arm.link_collision_objects(q):
        for obstacle in obstacles:
            d = float(fcl.distance(body.obj, obstacle.obj, request, fcl.DistanceResult()))
            best = min(best, d)
    return best


class Baseline:
    """MoveIt Servo-style direction-blind scaling (see the module docstring)."""

    def __init__(
        self, arm: ArmKinematics, obstacles: Sequence[Obstacle], max_speed_m_s: float = 0.25
    ):
        self.arm, self.obstacles, self.max_speed = arm, list(obstacles), max_speed_m_s

    def update(self, q: Vec, twist: Vec, dt_s: float) -> Vec:
        out = twist.copy()
        lin = float(np.linalg.norm(out[:3]))
        if lin > self.max_speed:
            out[:3] *= self.max_speed / lin
            lin = self.max_speed
        if self.obstacles:
            d = min_distance(self.arm, self.obstacles, q)
            thr = th_dist(lin)
            if d <= 0.0:
                return np.zeros(6)
            if d < thr:
                k = -math.log(0.001) / thr
                out *= math.exp(k * (d - thr))
        jac = self.arm.jacobian(q)
        kappa = float(np.linalg.cond(jac))
        if kappa > KAPPA_LOW:
            q_next = q + _dls(jac, out) * dt_s
            if float(np.linalg.cond(self.arm.jacobian(q_next))) > kappa:
                out *= max(0.0, 1.0 - (kappa - KAPPA_LOW) / (KAPPA_HIGH - KAPPA_LOW))
        return out


Controller = Callable[[Vec, Vec, float], Vec]


def simulate(
    arm: ArmKinematics,
    obstacles: Sequence[Obstacle],
    controller: Controller,
    command: Callable[[Vec], Vec],
    duration_s: float,
    *,
    stop_after_m: float | None = None,
    timings_us: list[float] | None = None,
) -> Run:
    return simulate_from(
        arm,
        Q0,
        obstacles,
        controller,
        command,
        duration_s,
        stop_after_m=stop_after_m,
        timings_us=timings_us,
    )


def simulate_from(
    arm: ArmKinematics,
    q0: Vec,
    obstacles: Sequence[Obstacle],
    controller: Controller,
    command: Callable[[Vec], Vec],
    duration_s: float,
    *,
    stop_after_m: float | None = None,
    timings_us: list[float] | None = None,
) -> Run:
    """Integrate the arm under ``controller(q, command(q), dt)`` and record the extremes.

    With ``stop_after_m`` the run ends once the tool has travelled that far (slide)."""
    q = q0.copy()
    start, _ = arm.fk(q)
    dmin = min_distance(arm, obstacles, q) if obstacles else math.inf
    det_min = arm.abs_det(q)
    t = 0.0
    travelled = 0.0
    steps = round(duration_s / DT_S)
    for _ in range(steps):
        cmd = command(q)
        t0 = time.perf_counter()
        twist = controller(q, cmd, DT_S)
        if timings_us is not None:
            timings_us.append((time.perf_counter() - t0) * 1e6)
        q = arm.clip(q + _dls(arm.jacobian(q), twist, DLS_DAMPING) * DT_S)
        t += DT_S
        if obstacles:
            dmin = min(dmin, min_distance(arm, obstacles, q))
        det_min = min(det_min, arm.abs_det(q))
        pos, _ = arm.fk(q)
        travelled = float(np.linalg.norm(pos - start))
        if stop_after_m is not None and travelled >= stop_after_m:
            break
    return Run(dmin, dmin <= 0.0, det_min, travelled, t)


def _monitor(arm: ArmKinematics, obstacles: Sequence[Obstacle]) -> Controller:
    m = StateMonitor(arm, MonitorConfig(th_det=TH_DET, det_stop=DET_STOP, dls_damping=DLS_DAMPING))
    m.set_obstacles(obstacles)

    def control(q: Vec, twist: Vec, dt_s: float) -> Vec:
        return m.update(q, twist, dt_s).twist

    return control


def _row(target: str, pose: str, method: str, speed: float, run: Run) -> dict[str, Any]:
    return {
        "target": target,
        "pose": pose,
        "method": method,
        "speed_m_s": speed,
        "min_distance_m": None if math.isinf(run.min_distance_m) else round(run.min_distance_m, 6),
        "contact": bool(run.contact),
        "min_abs_det": round(run.min_abs_det, 7),
        "travelled_m": round(run.travelled_m, 4),
    }


def run_suite(quick: bool) -> dict[str, Any]:
    started = _dt.datetime.now(_dt.UTC)
    arm = ArmKinematics(tool_offset_m=0.1, tool_radius_m=0.01)
    tip0, _ = arm.fk(Q0)
    # the table stands in front of the base (x from 0.2 m), its top 0.15 m below the tool tip
    table = Obstacle.box("table", (1.0, 2.0, 0.1), (0.7, 0.0, tip0[2] - 0.15 - 0.05))
    wall_x = tip0[0] + 0.15
    wall = Obstacle.box("wall", (0.1, 2.0, 2.0), (wall_x + 0.05, 0.0, 0.5))
    dwell_s = 1.0 if quick else 3.0
    rows: list[dict[str, Any]] = []
    timings: list[float] = []

    def down(v: float) -> Callable[[Vec], Vec]:
        return lambda q: np.array([0.0, 0.0, -v, 0.0, 0.0, 0.0])

    def out(v: float) -> Callable[[Vec], Vec]:
        return lambda q: np.array([v, 0.0, 0.0, 0.0, 0.0, 0.0])

    for target, obstacle, cmd, gap in (("table", table, down, 0.15), ("wall", wall, out, 0.15)):
        for v in SPEEDS_M_S:
            duration = gap / v + dwell_s
            mon = _monitor(arm, [obstacle])
            r_mon = simulate(arm, [obstacle], mon, cmd(v), duration, timings_us=timings)
            base = Baseline(arm, [obstacle])
            r_base = simulate(arm, [obstacle], base.update, cmd(v), duration)
            rows += [_row(target, "", "monitor", v, r_mon), _row(target, "", "baseline", v, r_base)]

    def wrist(v: float) -> Callable[[Vec], Vec]:
        def command(q: Vec) -> Vec:
            tw = arm.jacobian(q) @ (Q_WRIST - q)
            s = math.hypot(float(np.linalg.norm(tw[:3])), 0.1 * float(np.linalg.norm(tw[3:])))
            return tw * (v / s) if s > 1e-9 else np.zeros(6)

        return command

    sing_speeds = (0.05, 0.25) if quick else SPEEDS_M_S
    for pose, cmd, travel in (("elbow", out, 0.6), ("wrist", wrist, 0.15)):
        for v in sing_speeds:
            duration = travel / v + dwell_s
            mon = _monitor(arm, [])
            r_mon = simulate(arm, [], mon, cmd(v), duration, timings_us=timings)
            base = Baseline(arm, [])
            r_base = simulate(arm, [], base.update, cmd(v), duration)
            rows += [
                _row("singularity", pose, "monitor", v, r_mon),
                _row("singularity", pose, "baseline", v, r_base),
            ]

    # slide 0.2 m along a wall (normal −y) at 1 cm from the nearest body
    slide_wall = Obstacle.box("slide_wall", (2.0, 0.1, 2.0), (0.0, 0.2, 0.5))
    d0 = min_distance(arm, [slide_wall], Q0)
    slide_wall.move((0.0, 0.2 - (d0 - 0.01), 0.5), (0, 0, 0, 1))
    along = lambda q: np.array([SLIDE_SPEED_M_S, 0.0, 0.0, 0.0, 0.0, 0.0])  # noqa: E731
    ideal = SLIDE_LENGTH_M / SLIDE_SPEED_M_S
    mon = _monitor(arm, [slide_wall])
    s_mon = simulate(arm, [slide_wall], mon, along, ideal * 3, stop_after_m=SLIDE_LENGTH_M)
    cap_s = 15.0 if quick else 120.0
    base = Baseline(arm, [slide_wall])
    s_base = simulate(arm, [slide_wall], base.update, along, cap_s, stop_after_m=SLIDE_LENGTH_M)
    base_done = s_base.travelled_m >= SLIDE_LENGTH_M - 1e-9
    base_time = (
        s_base.sim_time_s
        if base_done
        else (
            s_base.sim_time_s * SLIDE_LENGTH_M / s_base.travelled_m
            if s_base.travelled_m > 0
            else math.inf
        )
    )
    arm.close()

    mon_rows = [r for r in rows if r["method"] == "monitor"]
    obst_rows = [r for r in mon_rows if r["target"] in ("table", "wall")]
    sing_rows = [r for r in mon_rows if r["target"] == "singularity"]
    tim = percentiles(timings)
    metrics: dict[str, float] = {
        "slide_time_s": s_mon.sim_time_s
        if s_mon.travelled_m >= SLIDE_LENGTH_M - 1e-9
        else math.inf,
        "slide_time_baseline_s": base_time,
        "slide_baseline_completed": float(base_done),
        "slide_min_distance_m": s_mon.min_distance_m,
        "slide_ideal_time_s": ideal,
        "monitor_contacts": float(sum(r["contact"] for r in mon_rows)),
        "baseline_contacts": float(sum(r["contact"] for r in rows if r["method"] == "baseline")),
        "monitor_min_distance_m": min(r["min_distance_m"] for r in obst_rows),
        "monitor_min_abs_det": min(r["min_abs_det"] for r in sing_rows),
        "det_floor": DET_STOP,
        "d_stop_m": MonitorConfig().d_stop_m,
        "monitor_update_p50_us": tim["p50"],
        "monitor_update_p99_us": tim["p99"],
    }
    params = {
        "arm": "xarm/xarm6_robot.urdf",
        "tool_offset_m": 0.1,
        "rate_hz": 1.0 / DT_S,
        "speeds_m_s": list(SPEEDS_M_S),
        "th_det": TH_DET,
        "det_stop": DET_STOP,
        "approach_gap_m": 0.15,
        "dwell_s": dwell_s,
        "slide_speed_m_s": SLIDE_SPEED_M_S,
        "slide_length_m": SLIDE_LENGTH_M,
        "slide_baseline_cap_s": cap_s,
        "baseline": "exp(k(d-thr)), thr=th_dist(|v|), k=-ln(0.001)/thr; condition number 17..30",
    }
    return make_result(
        "monitor", quick=quick, params=params, metrics=metrics, rows=rows, started_at=started
    )


def print_rows(rows: Sequence[dict[str, Any]]) -> None:
    print(
        f"{'target':<12}{'pose':<7}{'method':<10}{'v m/s':>6}{'min d mm':>10}{'contact':>9}{'min|det|':>11}"
    )
    for r in rows:
        d = "-" if r["min_distance_m"] is None else f"{r['min_distance_m'] * 1000:.2f}"
        print(
            f"{r['target']:<12}{r['pose']:<7}{r['method']:<10}{r['speed_m_s']:>6.2f}{d:>10}"
            f"{r['contact']!s:>9}{r['min_abs_det']:>11.5f}"
        )


def register(app: typer.Typer) -> None:
    @app.command("monitor")
    def monitor(
        quick: bool = typer.Option(False, "--quick", help="shorter dwell, fewer singular runs"),
        json_path: Path | None = typer.Option(None, "--json", help="write spec-08 JSON here"),
    ) -> None:
        """E6: the state monitor vs a direction-blind baseline on a simulated xArm6 (table,
        wall, singular poses, sliding along a wall)."""
        result = run_suite(quick)
        print_rows(result["rows"])
        print_metrics(result)
        write_json(result, json_path)
