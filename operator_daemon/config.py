"""The operator daemon's configuration: one frozen model, loaded with shared.config.load."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, field_validator

from operator_daemon.devices import DeviceConfig
from operator_daemon.rendering import RenderingConfig
from operator_daemon.updater import UpdaterConfig
from shared.config import Frozen, ZenohConfig
from shared.errors import ConfigError
from shared.jitter import JitterConfig
from shared.keys import check_session


class OutputsConfig(Frozen):
    """Files written at shutdown (None: not written)."""

    virtual_ink_csv: Path | None = None
    stats_json: Path | None = None
    device_record_csv: Path | None = None


class OperatorConfig(Frozen):
    """Everything ``teleop-operator run`` needs."""

    session: str = "default"
    zenoh: ZenohConfig = ZenohConfig()
    device: DeviceConfig = DeviceConfig()
    rendering: RenderingConfig = RenderingConfig()
    updater: UpdaterConfig = UpdaterConfig()
    jitter: JitterConfig = JitterConfig(mode="adaptive", max_delay_ms=50.0)
    alarm_timeout_ms: float = Field(
        default=250.0, gt=0.0, description="remote silent this long → ALARM"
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
