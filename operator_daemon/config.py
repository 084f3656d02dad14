"""The operator daemon's configuration: one frozen model, loaded with shared.config.load."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, field_validator

from operator_daemon.devices import DeviceConfig
from operator_daemon.envforce import NOTICEABLE_FORCE_N
from operator_daemon.modes import ModesConfig
from operator_daemon.rendering import RenderingConfig
from operator_daemon.updater import UpdaterConfig
from shared.config import Frozen, ZenohConfig
from shared.errors import ConfigError
from shared.jitter import JitterConfig
from shared.keys import check_session
from shared.plausibility import PlausibilityConfig
from shared.realtime import RealtimeConfig
from shared.viz import VizConfig


class OutputsConfig(Frozen):
    """Files written at shutdown (None: not written)."""

    virtual_ink_csv: Path | None = None
    stats_json: Path | None = None
    device_record_csv: Path | None = None


class EnvForceSettings(Frozen):
    """Environment-induced force (spec 03): F = F_max·exp(λ_F·d) from the device point to
    each twin *obstacle*, along the obstacle normal, added to the rendered force within the
    device's limit. Obstacles are the twin objects named in ``obstacle_names`` or whose name
    starts with ``obstacle_prefix`` — never the board being drawn on. PyBullet is queried for
    the nearest point and normal every ``query_interval_ms``; between queries the distance is
    taken to that cached tangent plane (a few arithmetic operations per tick)."""

    enabled: bool = True
    F_max_n: float = Field(default=3.3, gt=NOTICEABLE_FORCE_N, description="force at contact")
    d_f_m: float = Field(default=0.1, gt=0.0, le=1.0, description="0.25 N at this distance")
    obstacle_names: tuple[str, ...] = ()
    obstacle_prefix: str | None = Field(
        default="obstacle", description="objects whose name starts with this are obstacles"
    )
    query_interval_ms: float = Field(default=10.0, gt=0.0, le=1000.0)


class OperatorConfig(Frozen):
    """Everything ``teleop-operator run`` needs."""

    session: str = "default"
    zenoh: ZenohConfig = ZenohConfig()
    device: DeviceConfig = DeviceConfig()
    rendering: RenderingConfig = RenderingConfig()
    updater: UpdaterConfig = UpdaterConfig()
    modes: ModesConfig = ModesConfig()
    env_force: EnvForceSettings = EnvForceSettings()
    viz: VizConfig = VizConfig()
    viz_interval_ms: float = Field(
        default=20.0, gt=0.0, le=1000.0, description="how often the core hands poses to viz"
    )
    realtime: RealtimeConfig = RealtimeConfig()
    # 99th percentile of the delay variation: late + lost ≤ 1 % is a live target, and at the
    # 0.95 default 2-3 % of the samples arrived after their slot through 5g-single
    jitter: JitterConfig = JitterConfig(mode="adaptive", max_delay_ms=50.0, quantile=0.99)
    alarm_timeout_ms: float = Field(
        default=250.0, gt=0.0, description="remote silent this long → ALARM"
    )
    # the remote's samples (tool, force, observed object poses) bounded by physics
    plausibility: PlausibilityConfig = PlausibilityConfig()
    remote_takeover_ms: float = Field(
        default=1500.0,
        gt=0.0,
        le=600_000.0,
        description="a bound remote silent this long may be replaced by another epoch (a "
        "restart, shared.binding); until then another remote's samples and SessionStart are "
        "rejected",
    )
    clock_probe_interval_ms: float = Field(default=200.0, gt=0.0)
    heartbeat_interval_ms: float = Field(default=100.0, gt=0.0)
    snapshot_retry_ms: float = Field(default=500.0, gt=0.0)
    snapshot_timeout_s: float = Field(default=2.0, gt=0.0)
    board_name: str = Field(
        default="whiteboard", description="twin object the scripted pattern is drawn on"
    )
    sample_objects_max: int = Field(
        default=4, ge=0, le=255, description="objects per operator sample"
    )
    duration_s: float | None = Field(default=None, gt=0.0)
    outputs: OutputsConfig = OutputsConfig()

    @field_validator("session")
    @classmethod
    def _session(cls, value: str) -> str:
        try:
            return check_session(value)
        except ConfigError as err:  # → a pydantic validation message naming the field
            raise ValueError(str(err)) from None
