"""Which objects a 1 kHz kinematic sample carries (spec 02: the operator sample "must carry,
or reference, the twin object poses it was rendered against"; spec 01: a few bytes per object).

A static object's pose is the same at every tick, yet sending it costs both daemons at 1 kHz:
building, quantising and packing it, then decoding, checking and folding it in on the other
side (a few µs each, per object and per sample, on a 2-core machine where the whole tick's
budget is ~100 µs). So a sample carries an object when

- its pose moved by more than the wire's resolution since it was last sent (a new object, a new
  model version, or motion), and for ``linger`` samples after that (a lost sample must not
  leave the receiver on a stale pose: at 50 % loss all of 8 are lost 0.4 % of the time), or
- it has not been sent for ``refresh_ms`` (every object at least this often, so a receiver
  that joins late, or lost the last change, learns every pose; the refreshes of different
  objects are spread over the period rather than all in one sample).

A receiver holds the last pose of an object a sample leaves out (the operator's twin, the
remote's mismatch input). Objects removed from the scene stop appearing; the receiver forgets
an object it has not heard of for :data:`FORGET_NS`.
"""

from __future__ import annotations

from shared.wire.kinematic import POSITION_RESOLUTION_M, Quat, Vec3

MS = 1_000_000
#: every object is sent at least this often (ms)
REFRESH_MS = 100.0
#: samples an object is still sent for after it last moved
LINGER_SAMPLES = 8
#: a receiver forgets an object it has not heard of for this long (10 refresh periods)
FORGET_NS = 10 * round(REFRESH_MS * MS)
# half the wire's position step, and about half its orientation step (smallest-three code,
# 15 bits over ±1/√2: ~4.3e-5 per component; 1 − |q·q'| ≈ θ²/8)
_POS_TOL2 = (0.5 * POSITION_RESOLUTION_M) ** 2
_DOT_TOL = 1e-10
_GOLDEN = 0.6180339887498949  # consecutive ids' refresh phases land far apart


class ObjectDeadband:
    """Per sender: :meth:`keep` says whether this sample carries an object (module
    docstring). Pure: the time is an argument."""

    def __init__(self, refresh_ms: float = REFRESH_MS, linger: int = LINGER_SAMPLES) -> None:
        if refresh_ms <= 0 or linger < 0:
            raise ValueError(f"refresh_ms = {refresh_ms} must be > 0 and linger = {linger} >= 0")
        self._refresh_ns = round(refresh_ms * MS)
        self._linger = linger
        # object id -> [x, y, z, qx, qy, qz, qw, version, sent_ns, samples still to send]
        self._last: dict[int, list[float]] = {}
        self.kept = 0
        self.skipped = 0

    def keep(self, object_id: int, version: int, position_m: Vec3, quat: Quat, now_ns: int) -> bool:
        last = self._last.get(object_id)
        x, y, z = position_m
        qx, qy, qz, qw = quat
        if last is None:
            # spread the refreshes of objects seen at once over the period
            offset = int((object_id * _GOLDEN) % 1.0 * self._refresh_ns)
            self._last[object_id] = [x, y, z, qx, qy, qz, qw, version, now_ns - offset, 0]
            self.kept += 1
            return True
        dx, dy, dz = x - last[0], y - last[1], z - last[2]
        dot = qx * last[3] + qy * last[4] + qz * last[5] + qw * last[6]
        if (
            dx * dx + dy * dy + dz * dz > _POS_TOL2
            or 1.0 - abs(dot) > _DOT_TOL
            or version != last[7]
        ):
            last[:9] = (x, y, z, qx, qy, qz, qw, version, now_ns)
            last[9] = self._linger
            self.kept += 1
            return True
        if last[9] > 0:
            last[9] -= 1
            self.kept += 1
            return True
        if now_ns - last[8] >= self._refresh_ns:
            last[8] = now_ns
            self.kept += 1
            return True
        self.skipped += 1
        return False

    def forget(self, object_id: int) -> None:
        """An object left the scene (or the receiver restarted): the next one is new."""
        self._last.pop(object_id, None)

    def reset(self) -> None:
        self._last.clear()
