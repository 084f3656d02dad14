"""The remote's command pipeline and robot in a process of their own (``controller =
"process"``, teleop-remote's default).

Why: every Python thread of a process shares one GIL, so a 1 kHz tick that also runs the
mismatch query, the state monitor and the robot's IK (about 0.5 ms every fourth tick on the
2-core VM) delays the daemon's own receive callbacks and its publish. Here the daemon keeps the
network side (receive, plausibility, jitter buffer, watchdog, publish) and this
process runs :class:`remote_daemon.stage.ControlStage` — the very code the simulated-clock
sessions run inline — on its own 1 kHz loop and its own GIL, like a robot's controller box
beside the teleoperation host.

Hand-off: two latest-value slots in a shared file mapping (``/dev/shm``), one per direction,
each a sequence lock around one record of plain tuples (``marshal``: about 4 µs a side per
tick, where pickled dataclasses cost 27 µs): the daemon writes its :class:`StageInput`
every tick, the stage process its :class:`StageOutput` every tick; neither side ever waits for
or queues behind the other (an unchanged sequence number means "nothing new"; a torn read is
retried at the next tick). A third slot carries the stage's results (loop rows, counts) when
the daemon asks for them at the end.

Safety: the stage holds the robot when the daemon's input stops advancing for
``INPUT_STALE_MS`` (the daemon is stuck or gone) and exits when its parent process is gone;
the daemon raises :class:`shared.errors.DeviceError` (its loop stops, outputs are written) when
the stage process has died.
"""

from __future__ import annotations

import dataclasses
import gc
import json
import logging
import marshal
import mmap
import os
import pickle
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from remote_daemon.config import RemoteConfig
from remote_daemon.observer import Observation
from remote_daemon.robot import MarkerContact, RobotState
from remote_daemon.scene import DEFAULT_SCENE, Scene, SceneConfig, load_scene
from remote_daemon.stage import ControlStage, StageInput, StageOutput
from shared.errors import DeviceError
from shared.loop import PeriodStats
from shared.wire.kinematic import ObjectState, OperatorSample

log = logging.getLogger(__name__)

_HEADER = struct.Struct("<QQ")  # sequence number (odd while writing), payload length
_SEQ = struct.Struct("<Q")  # each field alone: an aligned 8-byte store is atomic on x86-64
_LEN_AT = 8
IN_BYTES = 1 << 16
OUT_BYTES = 1 << 16
RESULTS_BYTES = 1 << 24  # loop C rows: 100 000 × 2 int64 ≈ 1.6 MB pickled
INPUT_STALE_MS = 100  # no new input this long (the watchdog's timeout): the robot holds
READY_TIMEOUT_S = 60.0
RESULTS_TIMEOUT_S = 10.0


def _pickle_dumps(obj: Any) -> bytes:
    return pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)


def pack_input(
    gen: int, now_ns: int, connect_ns: int | None, stats_req: int, inp: StageInput | None
) -> tuple[Any, ...]:
    """A :class:`StageInput` (and the hand-off's own fields) as plain tuples."""
    if inp is None:
        return (gen, now_ns, connect_ns, stats_req, None)
    op = inp.op
    opt = None
    if op is not None:
        opt = (
            op.seq,
            op.send_ns,
            tuple(op.ee_position_m),
            tuple(op.ee_orientation_xyzw),
            op.engaged,
            tuple(
                (o.object_id, tuple(o.position_m), tuple(o.orientation_xyzw)) for o in op.objects
            ),
        )
    return (
        gen,
        now_ns,
        connect_ns,
        stats_req,
        (opt, inp.op_arrival_ns, inp.op_release_ns, inp.holding),
    )


def unpack_input(t: tuple[Any, ...]) -> StageInput | None:
    if t is None:
        return None
    opt, arrival, release, holding = t
    op = None
    if opt is not None:
        seq, send, pos, quat, engaged, objs = opt
        op = OperatorSample(
            0,
            seq,
            send,
            pos,
            quat,
            (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0),
            engaged=engaged,
            objects=tuple(ObjectState(i, 0, p, q) for i, p, q in objs),
        )
    return StageInput(op, arrival, release, holding)


def pack_output(out: StageOutput) -> tuple[Any, ...]:
    st, c = out.state, out.contact
    state = (
        st.now_ns,
        tuple(float(x) for x in st.q),
        tuple(st.tool_position_m),
        tuple(st.tool_orientation_xyzw),
        tuple(st.tool_velocity_m_s),
        tuple(st.force_n),
        tuple(st.torque_nm),
        st.holding,
        st.in_contact,
    )
    contact = None
    if c is not None:
        contact = (
            c.in_contact,
            c.compression_m,
            tuple(c.force_n),
            tuple(c.tip_world_m),
            tuple(c.tip_board_m),
            c.bottomed_out,
        )
    return (
        out.now_ns,
        state,
        contact,
        out.intervening,
        out.cmd_seq,
        dict(out.monitor_values),
        tuple(out.mismatch_shift_m),
        dict(out.monitor_counts),
        tuple(
            (
                oid,
                tuple(o.position_m),
                tuple(o.orientation_xyzw),
                tuple(o.velocity_m_s),
                o.true_ns,
            )
            for oid, o in out.observed.items()
        ),
        tuple(out.measured_force_n),
    )


def unpack_output(t: tuple[Any, ...]) -> StageOutput:
    now, st, c, intervening, cmd_seq, values, shift, counts, obs, force = t
    state = RobotState(st[0], np.asarray(st[1]), *st[2:])
    contact = None if c is None else MarkerContact(*c)
    observed = {i: Observation(p, q, v, tn) for i, p, q, v, tn in obs}
    return StageOutput(
        now, state, contact, intervening, cmd_seq, values, shift, counts, observed, force
    )


class Slot:
    """One latest-value record in a shared mapping, behind a sequence lock (one writer).
    ``plain``: the record is plain data (tuples, numbers, strings, dicts) sent with
    ``marshal``; otherwise ``pickle`` (numpy arrays)."""

    def __init__(self, path: Path, size: int, *, create: bool, plain: bool = False) -> None:
        self.path = path
        self._dumps: Any = marshal.dumps if plain else _pickle_dumps
        self._loads: Any = marshal.loads if plain else pickle.loads
        flags = os.O_RDWR | (os.O_CREAT | os.O_TRUNC if create else 0)
        fd = os.open(path, flags, 0o600)
        try:
            if create:
                os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self._cap = size - _HEADER.size
        self._seq = 0  # writer: the last sequence written; reader: the last one read

    def write(self, obj: Any) -> None:
        data = self._dumps(obj)
        if len(data) > self._cap:
            raise ValueError(f"{self.path.name}: record of {len(data)} B > slot {self._cap} B")
        m = self._map
        seq = self._seq + 1  # odd: a write is in progress
        _SEQ.pack_into(m, 0, seq)
        m[_HEADER.size : _HEADER.size + len(data)] = data
        _SEQ.pack_into(m, _LEN_AT, len(data))
        self._seq = seq + 1
        _SEQ.pack_into(m, 0, self._seq)  # even again: the record is whole

    def read(self) -> Any | None:
        """The record written since the last read, or None (nothing new, or torn: retry)."""
        m = self._map
        (seq,) = _SEQ.unpack_from(m, 0)
        if seq == self._seq or seq & 1:
            return None
        (n,) = _SEQ.unpack_from(m, _LEN_AT)
        if not 0 < n <= self._cap:
            return None
        data = m[_HEADER.size : _HEADER.size + n]
        if _SEQ.unpack_from(m, 0)[0] != seq:
            return None  # overwritten while copying: the next tick reads the newer one
        self._seq = seq
        return self._loads(data)

    def close(self) -> None:
        self._map.close()


# -- the daemon's side ---------------------------------------------------------------------


class ProcessStage:
    """:class:`ControlStage`'s interface for the remote core, the stage running in a child
    process (module docstring)."""

    inline = None

    def __init__(self, cfg: RemoteConfig, scene_config: SceneConfig | None) -> None:
        self._dir = Path(tempfile.mkdtemp(prefix="teleop-stage-", dir=_shm_dir()))
        self._in = Slot(self._dir / "in", IN_BYTES, create=True, plain=True)
        self._out = Slot(self._dir / "out", OUT_BYTES, create=True, plain=True)
        self._ready = Slot(self._dir / "ready", OUT_BYTES, create=True)
        self._res = Slot(self._dir / "results", RESULTS_BYTES, create=True)
        spec = {
            "config": json.loads(cfg.model_dump_json()),
            "scene": None if scene_config is None else json.loads(scene_config.model_dump_json()),
            "dir": str(self._dir),
        }
        (self._dir / "spec.json").write_text(json.dumps(spec))
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "remote_daemon.stage_proc", str(self._dir / "spec.json")],
            stdin=subprocess.DEVNULL,
        )
        self._gen = 0
        self._stats_req = 0
        self._connect_ns: int | None = None
        self._input = StageInput()
        self._last: StageOutput | None = None
        self._results: dict[str, Any] | None = None
        self._closed = False
        self.stale_ticks = 0  # ticks with no new output from the stage process
        deadline = time.monotonic() + READY_TIMEOUT_S
        ready = None
        while ready is None:
            ready = self._ready.read()
            if ready is not None:
                break
            if self._proc.poll() is not None:
                self.close()
                raise DeviceError(
                    f"the robot controller process exited at start (code {self._proc.returncode})"
                )
            if time.monotonic() > deadline:
                self.close()
                raise DeviceError("the robot controller process did not start in time")
            time.sleep(0.01)
        self.control_period_ns: int = ready["control_period_ns"]
        self._last = ready["output"]

    # the interface the core reads -----------------------------------------------------------

    @property
    def intervening(self) -> bool:
        return self._last.intervening if self._last is not None else False

    @property
    def cmd_seq(self) -> int:
        return self._last.cmd_seq if self._last is not None else -1

    @property
    def monitor_counts(self) -> Counter[str]:
        return Counter(self._last.monitor_counts if self._last is not None else {})

    def connect(self, now_ns: int) -> None:
        self._connect_ns = now_ns

    def set_input(self, inp: StageInput) -> None:
        self._input = inp

    def step(self, now_ns: int) -> None:
        self._gen += 1
        self._in.write(
            pack_input(self._gen, now_ns, self._connect_ns, self._stats_req, self._input)
        )
        out = self._out.read()
        if out is not None:
            self._last = unpack_output(out)
        else:
            self.stale_ticks += 1
            if self._proc.poll() is not None:
                raise DeviceError(
                    f"the robot controller process died (exit code {self._proc.returncode})"
                )

    def state(self) -> RobotState:
        assert self._last is not None
        return self._last.state

    def contact(self) -> MarkerContact | None:
        return self._last.contact if self._last is not None else None

    def observed_objects(self) -> dict[int, Observation]:
        return self._last.observed if self._last is not None else {}

    def measured_force(self) -> tuple[float, float, float]:
        return self._last.measured_force_n if self._last is not None else (0.0, 0.0, 0.0)

    def monitor_values(self) -> dict[str, float]:
        return dict(self._last.monitor_values) if self._last is not None else {}

    def mismatch_shift_m(self) -> tuple[float, float, float]:
        return self._last.mismatch_shift_m if self._last is not None else (0.0, 0.0, 0.0)

    def reset_max_command_step(self, value: float = 0.0) -> None:
        raise NotImplementedError("the stage runs in its own process")

    def results(self) -> dict[str, Any]:
        """The stage's counts and loop rows, asked of the stage process (blocks up to
        :data:`RESULTS_TIMEOUT_S`; called once, at the end). A dead stage: the last ones."""
        if self._proc.poll() is None:
            self._stats_req += 1
            self._gen += 1
            self._in.write(pack_input(self._gen, 0, self._connect_ns, self._stats_req, self._input))
            deadline = time.monotonic() + RESULTS_TIMEOUT_S
            while time.monotonic() < deadline and self._proc.poll() is None:
                got = self._res.read()
                if got is not None and got["req"] == self._stats_req:
                    self._results = got["results"]
                    break
                time.sleep(0.005)
        if self._results is None:
            return _empty_results(self.control_period_ns)
        return self._results

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._proc.poll() is None:
            self._gen += 1
            with _suppress():
                self._in.write(pack_input(self._gen, -1, self._connect_ns, self._stats_req, None))
            try:
                self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._proc.terminate()
                try:
                    self._proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
        for slot in (self._in, self._out, self._ready, self._res):
            slot.close()
        for name in ("in", "out", "ready", "results", "spec.json"):
            (self._dir / name).unlink(missing_ok=True)
        with _suppress():
            self._dir.rmdir()


def _empty_results(control_period_ns: int) -> dict[str, Any]:
    return {
        "counters": {"control_ticks": 0, "commands": 0, "monitor_interventions": 0},
        "monitor_counts": {},
        "intervening": False,
        "max_command_step_m": 0.0,
        "loop_b_commands": np.zeros((0, 2), dtype=np.int64),
        "loop_b_executed": np.zeros((0, 2), dtype=np.int64),
        "loop_c_uses": np.zeros((0, 2), dtype=np.int64),
        "loop_c_world": np.zeros((0, 3), dtype=np.int64),
        "estimator_resets": 0,
        "controller_hz": 1e9 / control_period_ns,
    }


class _suppress:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> bool:
        return True


def _shm_dir() -> str | None:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


# -- the stage process ---------------------------------------------------------------------


class _Runner:
    """The stage process's 1 kHz step: the latest input in, one stage step, the output out."""

    def __init__(self, spec: dict[str, Any]) -> None:
        cfg = RemoteConfig.model_validate(spec["config"]).model_copy(
            update={"controller": "inline"}
        )
        self.config = cfg
        scene_cfg = (
            SceneConfig.model_validate(spec["scene"])
            if spec["scene"] is not None
            else load_scene(cfg.scene_file or DEFAULT_SCENE)
        )
        self.scene = Scene(scene_cfg)
        self.stage = ControlStage(cfg, self.scene)
        d = Path(spec["dir"])
        self._in = Slot(d / "in", IN_BYTES, create=False, plain=True)
        self._out = Slot(d / "out", OUT_BYTES, create=False, plain=True)
        self._ready = Slot(d / "ready", OUT_BYTES, create=False)
        self._res = Slot(d / "results", RESULTS_BYTES, create=False)
        self._ppid = os.getppid()
        self._connected = False
        self._connected_ns: int | None = None
        self._stats_done = 0
        self._last_input_ns: int | None = None
        self._input = StageInput()
        self._stale = False
        self._ticks = 0
        self.stop = False
        self.period_stats: PeriodStats | None = None  # the stage's own 1 kHz loop (main sets it)

    def ready(self) -> None:
        now = time.monotonic_ns()
        self._ready.write(
            {
                "control_period_ns": self.stage.control_period_ns,
                "output": self.stage.output(now),
            }
        )

    def tick(self, now_ns: int) -> None:
        self._ticks += 1
        msg = self._in.read()
        if msg is not None:
            _gen, parent_now, connect_ns, stats_req, packed = msg
            inp = unpack_input(packed)
            if parent_now == -1:
                self.stop = True
                return
            if inp is not None:
                self._input = inp
                self.stage.set_input(inp)
            self._last_input_ns = now_ns
            if connect_ns is not None and not self._connected:
                self._connected = True
                self._connected_ns = now_ns
                self.scene.start(connect_ns)
                self.stage.connect(now_ns)
            if stats_req > self._stats_done:
                self._stats_done = stats_req
                res = self.stage.results()
                # how long the controller has been running here: its measured rate is its
                # control ticks over this, not over the daemon's (longer) run
                res["connected_s"] = (
                    (now_ns - self._connected_ns) / 1e9 if self._connected_ns else None
                )
                # the stage's own loop: a gap of a controller period or more between two of
                # its steps is a controller tick without a fresh command
                if self.period_stats is not None:
                    res["stage_period"] = dataclasses.asdict(self.period_stats.summary())
                self._res.write({"req": stats_req, "results": res})
        if not self._connected:
            return
        # the daemon stopped handing inputs over (stuck, or gone): hold the robot
        stale = self._last_input_ns is None or now_ns - self._last_input_ns > INPUT_STALE_MS * 1e6
        if stale != self._stale:
            self._stale = stale
            held = StageInput(
                self._input.op, self._input.op_arrival_ns, self._input.op_release_ns, holding=True
            )
            self.stage.set_input(held if stale else self._input)
            if stale:
                log.warning("no input from the daemon for %d ms: robot holding", INPUT_STALE_MS)
        self.stage.step(now_ns)
        self._out.write(pack_output(self.stage.output(now_ns)))
        if self._ticks % 100 == 0 and os.getppid() != self._ppid:
            log.warning("the daemon is gone: robot holding, controller exiting")
            self.stop = True


AUTOGROUP = Path("/proc/self/autogroup")


def autogroup_in_effect() -> bool:
    """Whether this process is scheduled in an autogroup. The kernel prints the file empty
    when the process's task group is a cgroup's (a systemd service or a container with the
    cpu controller): there the cgroup, not the session, shares the CPU, and a group nice value
    has no effect."""
    try:
        return AUTOGROUP.read_text().startswith("/autogroup-")
    except OSError:
        return False


def _own_autogroup(value: int) -> bool:
    """With the kernel's autogroup scheduling on (the default of desktop distributions),
    CFS shares the CPU between *sessions* first and applies nice values only within one: a
    nice −10 stage beside three nice-19 processes of another session ran its controller at
    99 Hz of 250 (measured; the drawing strayed 27 mm). So the stage opens a session of its
    own (it ignores SIGINT anyway: its daemon stops it) and gives that session's group the
    nice value. Returns whether it did; without autogroup (or refused) nothing changes."""
    if not autogroup_in_effect():
        return False
    try:
        if os.getsid(0) != os.getpid():
            os.setsid()
        AUTOGROUP.write_text(f"{value}\n")
    except OSError as err:
        log.warning("stage: no autogroup of its own (%s): other sessions' load shares its CPU", err)
        return False
    return True


def _set_nice(value: int) -> None:
    """This thread's (and every thread it starts') nice value, and its session's scheduling
    group's (:func:`_own_autogroup`); refused: a warning."""
    if value == 0:
        return
    _own_autogroup(value)
    try:
        os.setpriority(os.PRIO_PROCESS, 0, value)
    except OSError as err:
        log.warning(
            "stage_nice = %d refused (%s): the robot controller runs at nice 0 and other load "
            "on the machine can slow it down; run as root or grant CAP_SYS_NICE",
            value,
            err,
        )


def main(argv: list[str] | None = None) -> int:
    from shared.loop import DeadlineLoop
    from shared.realtime import interpreter_tuning, loop_thread_setup

    args = sys.argv[1:] if argv is None else argv
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the daemon stops us (Ctrl-C reaches both)
    spec = json.loads(Path(args[0]).read_text())
    runner = _Runner(spec)
    gc.collect()
    # the stage process runs in the normal class unless configured otherwise: with it in
    # SCHED_FIFO too, the real-time processes' total CPU (two daemons, the stage, the
    # emulator: ~1.7 of 2 cores) reached the kernel's real-time throttling limit
    # (sched_rt_runtime_us, 95 %), which then stalls every real-time thread for the rest of
    # its period (watchdog holds, ~100 ms receive backlogs)
    rt = runner.config.realtime.model_copy(
        update={"sched_fifo_priority": runner.config.stage_sched_fifo_priority}
    )
    # in the normal class, a raised priority: measured in the demo with three niced
    # processes busy on the 2 cores, the stage at nice 0 ran its 250 Hz controller at
    # 104-160 Hz (3 084 control ticks in 29.5 s) and the drawing strayed (coverage 81 %)
    _set_nice(runner.config.stage_nice)

    def step(now_ns: int) -> None:
        runner.tick(now_ns)
        if runner.stop:
            loop.stop()

    def on_start() -> None:
        loop_thread_setup(rt)

    # one sleep per period, no short sleeps before the deadline: the stage needs to run every
    # millisecond, not at its microsecond (the 250 Hz controller ticks on the robot's own
    # schedule), and the short sleeps cost 6-8 % of a core in the normal class
    loop = DeadlineLoop(1_000_000, step, on_start=on_start, coarse_margin_ns=0)
    runner.period_stats = loop.stats
    runner.ready()
    with interpreter_tuning(rt):
        try:
            loop.run()
        finally:
            runner.stage.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
