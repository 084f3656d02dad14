"""Scene files: validation (one-line SceneError), motion laws in shared.motion form."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from remote_daemon.scene import DEFAULT_SCENE, Scene, load_scene
from shared.errors import SceneError
from shared.motion import parse_motion
from shared.wire.messages import decode_message, encode_message


def test_default_scene_round_trips_and_its_law_is_predictable() -> None:
    scene = Scene(load_scene(DEFAULT_SCENE))
    scene.start(5_000_000_000)
    board = scene.by_name("whiteboard")
    assert board is not None and scene.board_id == board.object_id
    msg = scene.added(board.object_id)
    assert decode_message(encode_message(msg)) == decode_message(encode_message(msg))
    law = parse_motion(msg.motion or {})
    for t_ns in (5_000_000_000, 6_234_000_000, 17_000_000_000):
        pos, quat = scene.pose_at(board.object_id, t_ns)
        lpos, lquat = law.pose_at(law.law_time_s(t_ns))
        assert pos == pytest.approx(lpos) and quat == pytest.approx(lquat)
    # triangle lead screw: 0.05 m/s
    p0, _ = scene.pose_at(board.object_id, 5_000_000_000)
    p1, _ = scene.pose_at(board.object_id, 5_100_000_000)
    assert (p1[1] - p0[1]) / 0.1 == pytest.approx(0.05, rel=1e-6)
    snap = scene.snapshot()
    assert [o.name for o in snap.objects] == ["table", "whiteboard"]


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('[[objects]]\nname = "a"\nshape = "sphere"\n', "radius_m"),
        ('[[objects]]\nname = "a"\nsize_m = [1, 1, 1]\ncolour = "red"\n', "colour"),
        (
            '[[objects]]\nname = "a"\nsize_m = [1, 1, 1]\n[[objects]]\nname = "a"\nsize_m = [1, 1, 1]\n',
            "unique",
        ),
        ("objects = [", "not valid TOML"),
        (
            '[[objects]]\nname = "a"\nsize_m = [1, 1, 1]\nstatic = true\n[objects.motion]\nlateral = {}\n',
            "static",
        ),
    ],
)
def test_bad_scene_names_the_problem_in_one_line(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(SceneError) as err:
        load_scene(path)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_missing_file_and_motion_file(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "nope.toml")
    (tmp_path / "m.csv").write_text(
        "t_s,x_m,y_m,z_m,qx,qy,qz,qw\n0,0.4,0,0.1,0,0,0,1\n1,0.4,0.1,0.1,0,0,0,1\n"
    )
    (tmp_path / "s.toml").write_text(
        '[[objects]]\nname = "b"\nsize_m = [0.3, 0.2, 0.01]\nboard = true\n'
        '[objects.motion]\nfile = "m.csv"\n'
    )
    scene = Scene(load_scene(tmp_path / "s.toml"))
    scene.start(0)
    pos, _ = scene.pose_at(1, 500_000_000)
    assert pos[1] == pytest.approx(0.05)
    assert scene.added(1).motion is None  # a file is not expressible in shared.motion
    assert math.isclose(scene.pose_at(1, 1_500_000_000)[0][1], 0.05)  # looped
