"""The irregular board motion (bounded random walk) and the scene that ships it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from remote_daemon.board_walk import RandomWalkConfig, random_walk_poses, write_motion_file
from remote_daemon.scene import DEFAULT_SCENE, MotionFile, Scene, load_scene

SHIPPED = DEFAULT_SCENE.parent / "whiteboard_random_walk.toml"
BASE = ((0.40, 0.0, 0.15), (0.0, 0.0, 0.0, 1.0))


def test_walk_is_bounded_seeded_irregular_and_loops_without_a_jump() -> None:
    cfg = RandomWalkConfig(duration_s=20.0)
    t, poses = random_walk_poses(cfg, *BASE)
    y = poses[:, 1]
    assert np.abs(y).max() <= cfg.amplitude_m + 1e-12
    v = np.diff(y) / np.diff(t)
    assert np.sqrt(np.mean(v**2)) == pytest.approx(cfg.speed_m_s, rel=0.3)
    # irregular: the speed changes sign many times (a triangle wave would twice per period)
    assert np.sum(np.diff(np.sign(v)) != 0) > 20
    assert np.allclose(poses[0], poses[-1])  # forward then back: the loop closes
    assert np.allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0)
    again = random_walk_poses(cfg, *BASE)[1]
    other = random_walk_poses(cfg.model_copy(update={"seed": 1}), *BASE)[1]
    assert np.array_equal(poses, again) and not np.allclose(poses, other)


def test_written_file_plays_back_the_walk(tmp_path: Path) -> None:
    cfg = RandomWalkConfig(duration_s=2.0)
    t, poses = random_walk_poses(cfg, *BASE)
    mf = MotionFile(write_motion_file(tmp_path / "walk.csv", cfg, *BASE))
    pos, _ = mf.pose_at(float(t[37]))
    assert pos == pytest.approx(tuple(poses[37, :3]), abs=1e-6)


def test_shipped_scene_is_the_default_walk_and_the_operator_gets_no_law() -> None:
    scene = Scene(load_scene(SHIPPED))
    board = scene.board_id
    assert board is not None and scene.moving(board)
    assert scene.added(board).motion is None  # no motion law for the operator to predict
    t, poses = random_walk_poses(RandomWalkConfig(), *BASE)
    pos, _ = scene.pose_at(board, int(t[123] * 1e9))
    assert pos == pytest.approx(tuple(poses[123, :3]), abs=2e-6)
