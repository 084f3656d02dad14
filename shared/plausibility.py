"""Physical plausibility of received kinematic samples (spec 06: "every received value is also
bounded by physics (workspace, speed, time and sequence plausibility) before it can affect the
robot or the twin").

The wire layer checks format (finite floats, unit quaternions, bounded counts); the jitter
buffer checks time and sequence (``max_time_jump_ms``, wrap-around, duplicates). This gate
checks what is left: every position a sample carries lies inside the workspace box, its force
is bounded, and neither its main position nor any object it carries moves faster than
``max_speed_m_s`` since the last *accepted* sample. The elapsed time is the larger of the send-time and the arrival-time
differences: a burst of samples arriving together still has its send times, and a forged send
time far in the future cannot freeze the stream for longer than the distance it claims to
have moved takes at ``max_speed_m_s`` on the receiver's own clock. A sample that fails is dropped
before it reaches the jitter buffer, so it can neither steer the robot nor move the twin; the
receiver counts it and says why.

A sender that really is somewhere new (a far jump) is accepted again once the elapsed time
makes the move plausible (``distance / max_speed_m_s``), and the remote's command rate limit
then takes it there at the robot's speed: nothing jumps.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from pydantic import Field, model_validator

from shared.config import Frozen


class PlausibilityConfig(Frozen):
    """Bounds a received kinematic sample must respect (world frame, the robot base at the
    origin). The defaults are generous for a 7-axis arm of about 0.85 m reach on a table."""

    enabled: bool = True
    workspace_min_m: tuple[float, float, float] = (-1.5, -1.5, -0.5)
    workspace_max_m: tuple[float, float, float] = (1.5, 1.5, 2.0)
    max_speed_m_s: float = Field(
        default=3.0,
        gt=0.0,
        le=100.0,
        description="fastest plausible motion of the sample's main position (a human hand "
        "on a desktop haptic device stays well below 3 m/s)",
    )
    max_force_n: float = Field(default=200.0, gt=0.0, le=1e4)

    @model_validator(mode="after")
    def _box(self) -> PlausibilityConfig:
        for axis, (lo, hi) in enumerate(
            zip(self.workspace_min_m, self.workspace_max_m, strict=True)
        ):
            if not lo < hi:
                raise ValueError(
                    f"workspace_min_m[{axis}] = {lo} must be below workspace_max_m[{axis}] = {hi}"
                )
        return self


REASON_WORKSPACE = "outside the workspace"
REASON_SPEED = "faster than max_speed_m_s"
REASON_FORCE = "force above max_force_n"


def _dist(a: Sequence[float], b: Sequence[float]) -> float:
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


class PlausibilityGate:
    """Accepts or rejects samples of one stream (pure: positions and send times in)."""

    def __init__(self, config: PlausibilityConfig) -> None:
        self.config = config
        self._lo = config.workspace_min_m
        self._hi = config.workspace_max_m
        self._last: tuple[float, float, float] | None = None
        # per object: its last accepted position and that sample's send and arrival times
        # (a sample may leave an unchanged object out: shared.deadband; its speed is judged
        # over the time since it was last seen, not since the last sample)
        self._objects: dict[int, tuple[float, float, float, int, int]] = {}
        self._last_send_ns = 0
        self._last_arrival_ns = 0
        self.rejected: dict[str, int] = {REASON_WORKSPACE: 0, REASON_SPEED: 0, REASON_FORCE: 0}

    def reset(self) -> None:
        """Forget the last accepted sample (a new sender instance, a resumed stream)."""
        self._last = None
        self._objects.clear()

    def _inside(self, p: Sequence[float]) -> bool:
        lo, hi = self._lo, self._hi
        return lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1] and lo[2] <= p[2] <= hi[2]

    def check(
        self,
        position_m: Sequence[float],
        send_ns: int,
        arrival_ns: int,
        *,
        objects: Sequence[tuple[int, Sequence[float]]] = (),
        force_n: Sequence[float] | None = None,
    ) -> str | None:
        """None if the sample is plausible (it becomes the reference for the speed checks),
        else the reason it is not (counted in :attr:`rejected`). ``objects``: (object id,
        position) of every object the sample carries."""
        if not self.config.enabled:
            return None
        reason = None
        if not self._inside(position_m) or not all(self._inside(o) for _, o in objects):
            reason = REASON_WORKSPACE
        elif force_n is not None and (
            math.sqrt(force_n[0] ** 2 + force_n[1] ** 2 + force_n[2] ** 2) > self.config.max_force_n
        ):
            reason = REASON_FORCE
        elif self._last is not None:
            vmax = self.config.max_speed_m_s
            dt_s = max(send_ns - self._last_send_ns, arrival_ns - self._last_arrival_ns) / 1e9
            if _dist(position_m, self._last) > vmax * max(dt_s, 0.0) + 1e-6:
                reason = REASON_SPEED
            else:
                known = self._objects
                for oid, p in objects:
                    last = known.get(oid)
                    if last is None:
                        continue
                    dt_o = max(send_ns - last[3], arrival_ns - last[4]) / 1e9
                    if _dist(p, last) > vmax * max(dt_o, 0.0) + 1e-6:
                        reason = REASON_SPEED
                        break
        if reason is not None:
            self.rejected[reason] += 1
            return reason
        self._last = (float(position_m[0]), float(position_m[1]), float(position_m[2]))
        for oid, p in objects:
            self._objects[oid] = (float(p[0]), float(p[1]), float(p[2]), send_ns, arrival_ns)
        self._last_send_ns = send_ns
        self._last_arrival_ns = arrival_ns
        return None

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())
