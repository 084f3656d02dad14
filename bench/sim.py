"""Both daemons' real cores in one process, over the in-memory network, on a simulated clock.

:class:`SimSession` wires an :class:`~operator_daemon.core.OperatorCore` and a
:class:`~remote_daemon.core.RemoteCore` to two nodes of a :class:`~shared.transport.MemoryNetwork`
whose directions are the emulator's seeded impairment model (:class:`netem.model.Link`:
``a_to_b`` = operator → remote), and steps them 1 ms at a time::

    for t in 0, 1 ms, 2 ms, …:
        network.deliver_due(t); remote.tick(t + offset); operator.tick(t)

The remote's clock runs ``remote_offset_ns`` ahead of the operator's, so nothing may depend
on the two clocks agreeing. Nothing here reads a wall clock: a run is deterministic for a seed.
"""

from __future__ import annotations

import hashlib
import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from netem.model import Link
from operator_daemon.config import OperatorConfig
from operator_daemon.core import OperatorCore
from operator_daemon.devices import DeviceConfig
from operator_daemon.patterns import Pattern, PatternConfig
from operator_daemon.updater import UpdaterConfig
from remote_daemon.board_walk import RandomWalkConfig, write_motion_file
from remote_daemon.config import RemoteConfig
from remote_daemon.core import RemoteCore
from remote_daemon.observer import ObserverConfig
from remote_daemon.scene import (
    DEFAULT_SCENE,
    LateralConfig,
    MotionConfig,
    SceneConfig,
    TiltConfig,
    load_scene,
)
from shared.errors import ConfigError
from shared.transport import MemoryNetwork
from shared.viz import VizSink

if TYPE_CHECKING:
    from bench.conditions import Condition
    from netem.config import Profile

STEP_NS = 1_000_000


def scene_with_board_motion(scene: SceneConfig, cond: Condition) -> SceneConfig:
    """The scene with the board's motion law replaced by the condition's."""
    b = cond.board
    if b.motion_file is not None:
        motion = MotionConfig(file=b.motion_file)  # type: ignore[arg-type]
    elif b.profile == "random-walk":
        motion = MotionConfig(file=_random_walk_file(scene, cond))
    else:
        lateral = (
            LateralConfig(amplitude_m=b.amplitude_m, speed_m_s=b.speed_m_s, profile=b.profile)  # type: ignore[arg-type]
            if b.amplitude_m > 0 and b.speed_m_s > 0
            else None
        )
        tilt = (
            TiltConfig(amplitude_deg=b.tilt_deg, period_s=b.tilt_period_s) if b.tilt_deg else None
        )
        motion = MotionConfig(lateral=lateral, tilt=tilt)
    objects = tuple(
        o.model_copy(
            update={"motion": motion if (motion.lateral or motion.tilt or motion.file) else None}
        )
        if o.board
        else o
        for o in scene.objects
    )
    return scene.model_copy(update={"objects": objects})


def _random_walk_file(scene: SceneConfig, cond: Condition) -> Path:
    """The condition's random-walk board motion as a motion file (cached by its parameters:
    the same seed, the same file)."""
    board = next((o for o in scene.objects if o.board), None)
    if board is None:
        raise ConfigError("random-walk board motion: the scene has no board")
    b = cond.board
    cfg = RandomWalkConfig(
        amplitude_m=b.amplitude_m,
        speed_m_s=b.speed_m_s,
        tilt_amplitude_deg=b.tilt_deg,
        seed=cond.seed,
    )
    key = hashlib.sha256(
        json.dumps([cfg.model_dump(), board.position_m, board.orientation_xyzw]).encode()
    ).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f"teleop-board-walk-{key}.csv"
    if not path.exists():
        write_motion_file(path, cfg, board.position_m, board.orientation_xyzw)
    return path


@dataclass
class SimSession:
    operator_config: OperatorConfig
    remote_config: RemoteConfig
    scene: SceneConfig
    profile: Profile
    seed: int
    duration_s: float
    remote_offset_ns: int = 7_000_000_000
    operator_viz: VizSink | None = None
    remote_viz: VizSink | None = None

    def __post_init__(self) -> None:
        self.network = MemoryNetwork()
        link = Link(self.profile, self.seed)
        self.network.set_link("operator", "remote", link.a_to_b)
        self.network.set_link("remote", "operator", link.b_to_a)
        self.link = link
        self.remote = RemoteCore(
            self.remote_config, self.network.node("remote"), scene=self.scene, viz=self.remote_viz
        )
        self.operator = OperatorCore(
            self.operator_config, self.network.node("operator"), viz=self.operator_viz
        )
        self.now_ns = 0
        # every command the remote sends its robot (E4: path smoothness), recorded at the
        # robot driver's door so the core is unchanged
        self.command_ns: list[int] = []
        self.command_m: list[tuple[float, float, float]] = []
        robot = self.remote.robot
        assert robot is not None  # simulated-clock sessions run the stage inline
        send = robot.command

        def command(position_m: Any, orientation_xyzw: Any, now_ns: int) -> None:
            self.command_ns.append(int(now_ns))
            self.command_m.append(
                (float(position_m[0]), float(position_m[1]), float(position_m[2]))
            )
            send(position_m, orientation_xyzw, now_ns)

        setattr(robot, "command", command)  # noqa: B010 (an instance attribute, on purpose)

    @classmethod
    def for_drawing(
        cls,
        cond: Condition,
        profile: Profile,
        *,
        operator_viz: VizSink | None = None,
        remote_viz: VizSink | None = None,
    ) -> SimSession:
        """The drawing experiment's set-up for one condition."""
        pattern_cfg = PatternConfig(side_m=cond.side_m, drawing_speed_m_s=cond.drawing_speed_m_s)
        if cond.path_csv is not None:
            device = DeviceConfig(kind="csv", csv_path=cond.path_csv, csv_frame="board")  # type: ignore[arg-type]
            from operator_daemon.patterns import CsvPath

            script_s = CsvPath.load(Path(cond.path_csv)).duration_s
        else:
            device = DeviceConfig(kind="scripted", pattern=pattern_cfg)
            script_s = Pattern.from_config(pattern_cfg).duration_s
        op_cfg = OperatorConfig(
            session="sim",
            device=device,
            updater=UpdaterConfig(prediction=cond.prediction),  # type: ignore[arg-type]
        )
        remote_cfg = RemoteConfig(
            session="sim",
            epoch=cond.seed,
            mismatch=RemoteConfig().mismatch.model_copy(update={"enabled": cond.algorithm}),
            observer=ObserverConfig(
                measurement_delay_ms=cond.measurement_delay_ms,
                position_noise_m=cond.observer_position_noise_m,
                orientation_noise_rad=math.radians(cond.observer_orientation_noise_deg),
                seed=cond.seed,
            ),
        )
        scene = scene_with_board_motion(load_scene(DEFAULT_SCENE), cond)
        # start-up (snapshot over the link), the script, then one network delay and a margin
        duration = cond.duration_s or (script_s + 1.0 + 3 * cond.network_delay_ms / 1e3 + 0.5)
        return cls(
            op_cfg,
            remote_cfg,
            scene,
            profile,
            cond.seed,
            duration,
            operator_viz=operator_viz,
            remote_viz=remote_viz,
        )

    def step(self) -> None:
        t = self.now_ns
        self.network.deliver_due(t)
        self.remote.tick(t + self.remote_offset_ns)
        self.operator.tick(t)
        self.now_ns = t + STEP_NS

    def run(self, duration_s: float | None = None) -> None:
        end = self.now_ns + int((duration_s or self.duration_s) * 1e9)
        while self.now_ns < end:
            self.step()

    def real_ink(self) -> dict[str, np.ndarray]:
        ink = self.remote.ink
        return {
            "xy": ink.xy(),
            "force_n": np.asarray(ink.force_n, dtype=float),
            "seq": ink.seq,
        }

    def virtual_ink(self) -> dict[str, np.ndarray]:
        arr = self.operator.ink.arrays()
        xy = np.column_stack([arr["x_m"], arr["y_m"]]) if len(arr["x_m"]) else np.zeros((0, 2))
        return {
            "xy": np.asarray(xy, dtype=float),
            "force_n": np.asarray(arr["force_n"], dtype=float),
            "seq": np.asarray(arr["seq"], dtype=np.int64),
        }

    def commands(self) -> tuple[np.ndarray, np.ndarray]:
        """``(t_ns, position_m)`` of every robot command so far."""
        return np.asarray(self.command_ns, dtype=np.int64), np.asarray(
            self.command_m, dtype=float
        ).reshape(-1, 3)

    def summary(self) -> dict[str, Any]:
        """A few figures of the run beside the score (counts, not timings)."""
        op = self.operator.stats()
        rs = self.remote.stats()
        counters = op.get("counters", {})
        return {
            "operator_alarms": counters.get("alarms"),
            "remote_samples": counters.get("remote_samples"),
            "watchdog_trips": (rs.get("watchdog") or {}).get("trips"),
            "link_a_to_b_dropped": self.link.a_to_b.stats.dropped_loss,
            "link_b_to_a_dropped": self.link.b_to_a.stats.dropped_loss,
        }

    def close(self) -> None:
        self.operator.close()
        self.remote.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
