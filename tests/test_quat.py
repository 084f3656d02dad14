"""shared.quat against scipy's Rotation (the reference off the real-time path)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from shared import quat

finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = st.tuples(finite, finite, finite, finite).filter(
    lambda q: math.sqrt(sum(c * c for c in q)) > 1e-3
)
vecs = st.tuples(
    st.floats(-10, 10, allow_nan=False),
    st.floats(-10, 10, allow_nan=False),
    st.floats(-10, 10, allow_nan=False),
)


def _unit(q: tuple[float, ...]) -> tuple[float, float, float, float]:
    return quat.normalize(q)


def _same_rotation(a: tuple[float, ...], b: np.ndarray) -> bool:
    return bool(abs(abs(float(np.dot(a, b))) - 1.0) < 1e-9)


@settings(max_examples=300, deadline=None)
@given(quats, quats)
def test_mul_matches_scipy(a: tuple[float, ...], b: tuple[float, ...]) -> None:
    a, b = _unit(a), _unit(b)
    ref = (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()
    assert _same_rotation(quat.mul(a, b), ref)


@settings(max_examples=300, deadline=None)
@given(quats, vecs)
def test_rotate_and_inverse_match_scipy(q: tuple[float, ...], v: tuple[float, ...]) -> None:
    q = _unit(q)
    r = Rotation.from_quat(q)
    np.testing.assert_allclose(quat.rotate(q, v), r.apply(v), atol=1e-9)
    np.testing.assert_allclose(quat.inv_rotate(q, v), r.inv().apply(v), atol=1e-9)
    np.testing.assert_allclose(quat.matrix(q), r.as_matrix(), atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(quats)
def test_rotvec_round_trip_matches_scipy(q: tuple[float, ...]) -> None:
    q = _unit(q)
    rv = quat.to_rotvec(q)
    ref = Rotation.from_quat(q).as_rotvec()
    if np.linalg.norm(ref) < math.pi - 1e-6:  # at π, ±axis are the same rotation
        np.testing.assert_allclose(rv, ref, atol=1e-9)
    assert float(np.linalg.norm(rv)) == pytest.approx(float(np.linalg.norm(ref)), abs=1e-9)
    assert _same_rotation(quat.from_rotvec(rv), np.asarray(q))


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-7, 1e-3, math.pi - 1e-9, math.pi])
def test_rotvec_near_zero_and_pi(angle: float) -> None:
    rv = (angle, 0.0, 0.0)
    q = quat.from_rotvec(rv)
    np.testing.assert_allclose(q, Rotation.from_rotvec(rv).as_quat(), atol=1e-12)
    np.testing.assert_allclose(np.abs(quat.to_rotvec(q)), np.abs(rv), atol=1e-9)


def test_relative_rotvec_and_angle() -> None:
    a = Rotation.from_euler("xyz", [10, -20, 30], degrees=True).as_quat()
    b = Rotation.from_euler("xyz", [12, -25, 28], degrees=True).as_quat()
    ref = (Rotation.from_quat(a) * Rotation.from_quat(b).inv()).as_rotvec()
    np.testing.assert_allclose(quat.relative_rotvec(a, b), ref, atol=1e-12)
    assert quat.angle_between(a, b) == pytest.approx(float(np.linalg.norm(ref)), abs=1e-9)


def test_normalize_rejects_zero_and_nan() -> None:
    with pytest.raises(ValueError, match="cannot normalise"):
        quat.normalize((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="cannot normalise"):
        quat.normalize((math.nan, 0.0, 0.0, 1.0))
