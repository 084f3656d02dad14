"""Every Zenoh key expression of the system, in one place, namespaced by session.

All keys live under ``teleop/<session>/``, so several sessions can share one Zenoh network or
router without crosstalk. A session name is a single key chunk: letters, digits, ``-`` and ``_``.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass

from shared.errors import ConfigError

ROOT = "teleop"
_SESSION_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_session(session: str) -> str:
    """Return ``session`` if it is a valid single key chunk, else raise ConfigError."""
    if not _SESSION_RE.match(session):
        raise ConfigError(
            f"session = {session!r}: must be 1-64 characters of letters, digits, '-' or '_'"
        )
    return session


def session_tag(session: str) -> int:
    """16-bit tag carried in every kinematic sample, so a sample that reached the wrong
    session's key (misconfigured bridge, replay) is recognised and dropped."""
    return zlib.crc32(session.encode()) & 0xFFFF


def instance_tag(session: str, epoch: int) -> int:
    """16-bit tag of one daemon instance's kinematic samples: of its session and the epoch it
    announces in its ``SessionStart``, so a receiver tells the peer it is bound to from a
    second one or a stale one (:mod:`shared.binding`)."""
    return zlib.crc32(f"{session}\x00{epoch}".encode()) & 0xFFFF


@dataclass(frozen=True, slots=True)
class Keys:
    """The key expressions of one session."""

    session: str

    def __post_init__(self) -> None:
        check_session(self.session)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.session}"

    # kinematic class: 1 kHz, best-effort, REAL_TIME, DROP, express
    @property
    def operator_kinematics(self) -> str:
        return f"{self.prefix}/kin/operator"

    @property
    def remote_kinematics(self) -> str:
        return f"{self.prefix}/kin/remote"

    # model class: reliable, DATA, BLOCK
    @property
    def model_updates(self) -> str:
        return f"{self.prefix}/model/update"

    @property
    def model_snapshot(self) -> str:
        """Queryable on the remote side: the current version of every object."""
        return f"{self.prefix}/model/snapshot"

    # control class: reliable, INTERACTIVE_HIGH, BLOCK
    @property
    def operator_control(self) -> str:
        return f"{self.prefix}/ctl/operator"

    @property
    def remote_control(self) -> str:
        return f"{self.prefix}/ctl/remote"

    # status (monitor interventions, alarms), reliable, low rate
    @property
    def remote_status(self) -> str:
        return f"{self.prefix}/status/remote"

    @property
    def operator_status(self) -> str:
        return f"{self.prefix}/status/operator"

    # device bridge (an external haptic-device driver process)
    @property
    def device_state(self) -> str:
        return f"{self.prefix}/device/state"

    @property
    def device_force(self) -> str:
        return f"{self.prefix}/device/force"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"
