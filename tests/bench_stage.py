"""CPU time of the remote's command stage per 1 ms step (not a test; run it by hand).

    nice -n 19 .venv/bin/python -m tests.bench_stage [--seconds 10] [--profile out.prof]

Drives a simulated drawing session (the default scene, the scripted operator drawing the
square-circle on the moving board, no network delay, the mismatch algorithm on) for
``--seconds`` of simulated 1 ms ticks and measures ``ControlStage.step`` and its parts in
thread CPU time (``time.thread_time_ns``: a loaded machine preempting the run does not inflate
it). Prints p50/p99/mean in microseconds per step, on control ticks (the 250 Hz command stage
ran in the step) and on the others, and per call of the named parts.
"""

from __future__ import annotations

import argparse
import cProfile
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bench.conditions import Condition, link_profile
from bench.sim import SimSession

STEP_NS = 1_000_000


def _wrap(obj: Any, name: str, sink: list[int]) -> None:
    inner: Callable[..., Any] = getattr(obj, name)

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = time.thread_time_ns()
        out = inner(*args, **kwargs)
        sink.append(time.thread_time_ns() - t0)
        return out

    setattr(obj, name, timed)


def _stats(values: list[int]) -> str:
    if not values:
        return "-"
    a = np.asarray(values, dtype=float) / 1e3
    return (
        f"n={len(a):6d}  p50 {np.percentile(a, 50):7.1f}  p99 {np.percentile(a, 99):7.1f}  "
        f"mean {a.mean():7.1f} us"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--warmup-s", type=float, default=1.5, help="ticks run before measuring")
    ap.add_argument("--profile", help="write a cProfile of the measured steps here")
    args = ap.parse_args()
    cond = Condition(network_delay_ms=0.0, algorithm=True)
    with SimSession.for_drawing(cond, link_profile(cond)) as sim:
        stage = sim.remote.stage.inline
        assert stage is not None
        sim.run(args.warmup_s)
        parts: dict[str, list[int]] = {}
        for owner, names in (
            (stage, ("_control", "_observe")),
            (stage.robot, ("update", "_measure", "_control")),
            (stage.monitor, ("update",)),
            (stage.mapper, ("target",)),
        ):
            for name in names:
                if hasattr(owner, name):
                    key = f"{type(owner).__name__}.{name}"
                    parts[key] = []
                    _wrap(owner, name, parts[key])
        steps: list[int] = []
        control: list[bool] = []
        inner_step = stage.step
        ticks = stage.counters

        prof = cProfile.Profile() if args.profile else None

        def step(now_ns: int) -> None:
            before = ticks["control_ticks"]
            if prof is not None:  # the stage's steps only (the timings are then inflated)
                prof.enable()
            t0 = time.thread_time_ns()
            inner_step(now_ns)
            steps.append(time.thread_time_ns() - t0)
            if prof is not None:
                prof.disable()
            control.append(ticks["control_ticks"] != before)

        stage.step = step  # type: ignore[method-assign]
        end = sim.now_ns + int(args.seconds * 1e9)
        while sim.now_ns < end:
            sim.step()
        if prof is not None:
            prof.dump_stats(args.profile)
        ctl = [s for s, c in zip(steps, control, strict=True) if c]
        other = [s for s, c in zip(steps, control, strict=True) if not c]
        print(f"ControlStage.step, every step : {_stats(steps)}")
        print(f"  steps with a control tick    : {_stats(ctl)}")
        print(f"  steps without                : {_stats(other)}")
        for key, values in parts.items():
            print(f"{key:30s}: {_stats(values)}")
        print(
            f"commands {stage.counters['commands']}, robot ticks {getattr(stage.robot, 'ticks', '?')}"
        )


if __name__ == "__main__":
    main()
