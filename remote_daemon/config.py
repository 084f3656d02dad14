"""The remote daemon's configuration (one frozen model, loaded from TOML + CLI overrides)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from remote_daemon.estimator import EstimatorConfig
from remote_daemon.mismatch import MismatchConfig
from remote_daemon.monitor import MAX_SPEED_M_S, MonitorConfig, speed_range_error
from remote_daemon.observer import ObserverConfig
from remote_daemon.robot import TOOL_DOWN_XYZW, SimRobotConfig
from shared.config import Frozen, ZenohConfig
from shared.jitter import JitterConfig
from shared.plausibility import PlausibilityConfig
from shared.ratelimit import TokenBucketConfig
from shared.realtime import RealtimeConfig
from shared.viz import VizConfig


class RemoteOutputs(Frozen):
    ink_csv: Path | None = None
    stats_json: Path | None = None


class RemoteConfig(Frozen):
    """Everything ``teleop-remote run`` needs (units in the field names)."""

    session: str = "default"
    zenoh: ZenohConfig = ZenohConfig()
    scene_file: Path | None = Field(
        default=None, description="scene TOML (None: the shipped scenes/whiteboard.toml)"
    )
    robot: SimRobotConfig = SimRobotConfig()
    stage_sched_fifo_priority: int = Field(
        default=0,
        ge=0,
        le=99,
        description="SCHED_FIFO priority of the stage process (controller = process); 0: "
        "the normal class, so the real-time processes stay below the kernel's RT throttling",
    )
    stage_nice: int = Field(
        default=-10,
        ge=-20,
        le=19,
        description="nice value of the stage process in the normal class (controller = "
        "process): negative so ordinary load on the machine cannot starve the robot's 250 Hz "
        "controller (root or CAP_SYS_NICE; else a warning and nice 0)",
    )
    controller: Literal["inline", "process"] = Field(
        default="inline",
        description="where the command pipeline and the simulated robot run: in the core's "
        "tick (simulated-clock sessions, tests) or in a process of their own beside the "
        "daemon, so the 1 kHz receive/publish path never waits for IK, monitor or mismatch "
        "(teleop-remote's default: remote_daemon.stage_proc)",
    )
    mismatch: MismatchConfig = MismatchConfig()
    # xArm 6 values found by the monitor's author (the published 0.05 is for another arm)
    monitor: MonitorConfig = MonitorConfig(th_det=0.008, det_stop=0.001)
    observer: ObserverConfig = ObserverConfig()
    # the observations pass through it before the mapper, the monitor and the published
    # object states (remote_daemon.estimator: noise filtered, measurement delay predicted away)
    estimator: EstimatorConfig = EstimatorConfig()
    # 99th percentile of the delay variation (see operator_daemon/config.py)
    jitter: JitterConfig = JitterConfig(max_delay_ms=50.0, quantile=0.99)
    watchdog_timeout_ms: float = Field(default=100.0, gt=0.0, le=10_000.0)
    # the operator's samples (its tool and its twin's object poses) bounded by physics
    plausibility: PlausibilityConfig = PlausibilityConfig()
    operator_takeover_ms: float = Field(
        default=3000.0,
        gt=0.0,
        le=600_000.0,
        description="a bound operator silent this long may be replaced by another one "
        "(shared.binding); until then a second operator is rejected",
    )
    max_speed_m_s: float = Field(
        default=MAX_SPEED_M_S,
        gt=0.0,
        le=MAX_SPEED_M_S,
        description="the one Cartesian speed limit (spec 03, at most the published 0.25 m/s): "
        "the command's rate limit, the state monitor's culling range and the robot's tool "
        "speed cap all use it (monitor.max_speed_m_s was removed)",
    )
    follow_orientation: bool = Field(
        default=False, description="apply the operator's orientation on top of the tool's"
    )
    tool_orientation_xyzw: tuple[float, float, float, float] = TOOL_DOWN_XYZW
    status_interval_ms: float = Field(default=100.0, gt=0.0)
    heartbeat_interval_ms: float = Field(default=100.0, gt=0.0)
    publish_velocities: bool = True
    epoch: int | None = Field(default=None, ge=0, description="session epoch (None: random)")
    loop_c_capacity: int = Field(default=100_000, ge=1)
    viz_interval_ms: float = Field(default=20.0, gt=0.0)
    # the model_snapshot queryable: queries beyond this rate, and any that is not a
    # SnapshotRequest of at most snapshot_request_max_bytes, are counted and not answered
    snapshot_rate: TokenBucketConfig = TokenBucketConfig(rate_per_s=5.0, burst=5)
    snapshot_request_max_bytes: int = Field(default=4096, ge=4, le=1 << 20)
    duration_s: float | None = Field(default=None, gt=0.0)
    outputs: RemoteOutputs = RemoteOutputs()
    viz: VizConfig = VizConfig()
    realtime: RealtimeConfig = RealtimeConfig()

    @model_validator(mode="after")
    def _speeds(self) -> RemoteConfig:
        why = speed_range_error(self.monitor.v_min_m_s, self.max_speed_m_s)
        if why is not None:
            raise ValueError(why)
        return self
