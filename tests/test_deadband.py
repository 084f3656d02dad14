"""Which objects a kinematic sample carries (shared.deadband), and that the receivers hold
the poses a sample leaves out."""

from __future__ import annotations

from shared.deadband import FORGET_NS, ObjectDeadband

MS = 1_000_000
Q = (0.0, 0.0, 0.0, 1.0)


def _run(db: ObjectDeadband, oid: int, poses: list[tuple[float, float, float]]) -> list[bool]:
    return [db.keep(oid, 1, p, Q, k * MS) for k, p in enumerate(poses)]


def test_a_static_object_is_sent_first_then_once_per_refresh() -> None:
    db = ObjectDeadband(refresh_ms=100.0, linger=8)
    kept = _run(db, 0, [(0.1, 0.2, 0.3)] * 1000)  # 1 s at 1 kHz; object 0: no offset
    assert kept[0]
    assert [k for k, v in enumerate(kept) if v] == [0, *range(100, 1000, 100)]
    assert db.kept == 10 and db.skipped == 990


def test_motion_above_the_wire_step_is_sent_and_lingers_after_it_stops() -> None:
    db = ObjectDeadband(refresh_ms=100.0, linger=8)
    still = [(0.1, 0.0, 0.0)] * 20
    moving = [(0.1 + 1e-5 * k, 0.0, 0.0) for k in range(1, 11)]  # 10 µm per sample
    kept = _run(db, 0, still + moving + [moving[-1]] * 30)
    assert not any(kept[1:20])  # unchanged
    assert all(kept[20:30])  # every moving sample
    assert all(kept[30:38]) and not any(kept[38:60])  # 8 more, then quiet


def test_changes_below_half_the_wire_resolution_are_not_sent_but_do_not_drift() -> None:
    db = ObjectDeadband(refresh_ms=1e6, linger=0)
    # 1 µm per sample: held until the pose is 2.5 µm (half a 5 µm step) from the last sent
    kept = _run(db, 0, [(1e-6 * k, 0.0, 0.0) for k in range(10)])
    assert [k for k, v in enumerate(kept) if v] == [0, 3, 6, 9]


def test_orientation_and_version_changes_are_sent() -> None:
    db = ObjectDeadband(refresh_ms=1e6, linger=0)
    p = (0.0, 0.0, 0.0)
    assert db.keep(5, 1, p, Q, 0)
    assert not db.keep(5, 1, p, Q, MS)
    c, s = 0.9999995, 0.001  # a 0.11° turn about z
    assert db.keep(5, 1, p, (0.0, 0.0, s, c), 2 * MS)
    assert db.keep(5, 2, p, (0.0, 0.0, s, c), 3 * MS)  # a new model version
    db.forget(5)
    assert db.keep(5, 2, p, (0.0, 0.0, s, c), 4 * MS)  # forgotten: new again


def test_refreshes_of_objects_first_seen_together_are_spread() -> None:
    db = ObjectDeadband(refresh_ms=100.0, linger=0)
    first: dict[int, int] = {}
    for t in range(1, 200):
        for oid in range(10):
            if db.keep(oid, 1, (0.0, 0.0, 0.0), Q, t * MS) and t > 1 and oid not in first:
                first[oid] = t
    assert len(first) == 10 and len(set(first.values())) >= 8


def test_the_remote_stage_holds_twin_poses_a_sample_leaves_out() -> None:
    from remote_daemon.config import RemoteConfig
    from remote_daemon.scene import DEFAULT_SCENE, Scene, load_scene
    from remote_daemon.stage import ControlStage
    from shared.wire.kinematic import ObjectState, OperatorSample

    stage = ControlStage(RemoteConfig(session="db"), Scene(load_scene(DEFAULT_SCENE)))
    try:

        def sample(seq: int, objs: tuple[ObjectState, ...]) -> OperatorSample:
            return OperatorSample(
                0, seq, seq * MS, (0.4, 0.0, 0.3), Q, (0, 0, 0), (0, 0, 0), objects=objs
            )

        a = ObjectState(1, 1, (0.3, 0.0, 0.05), Q)
        b = ObjectState(2, 1, (0.5, 0.1, 0.05), Q)
        got = stage._twin_poses(sample(1, (a, b)), 1 * MS)
        assert set(got) == {1, 2}
        got = stage._twin_poses(sample(2, (a,)), 2 * MS)  # b unchanged: held
        assert got[2].position_m == (0.5, 0.1, 0.05)
        late = 2 * MS + FORGET_NS + MS
        got = stage._twin_poses(sample(3, (a,)), late)  # b not heard of for FORGET_NS
        assert set(got) == {1}
    finally:
        stage.close()
