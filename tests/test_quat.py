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


@settings(max_examples=300, deadline=None)
@given(vecs, st.floats(-2 * math.pi, 2 * math.pi, allow_nan=False))
def test_from_axis_angle_matches_scipy(axis: tuple[float, ...], angle: float) -> None:
    n = math.hypot(*axis)
    q = quat.from_axis_angle(axis, angle)
    if n == 0.0:
        assert q == quat.IDENTITY
        return
    if n < 1e-150:  # denormal axes: no direction to speak of
        return
    ref = Rotation.from_rotvec(np.asarray(axis) / n * angle).as_quat()
    assert _same_rotation(q, ref)
    assert math.isclose(sum(c * c for c in q), 1.0, abs_tol=1e-12)


@settings(max_examples=300, deadline=None)
@given(quats, vecs, st.floats(0.0, 1.0), st.sampled_from([1e-4, 0.02, 0.06, 1.0, 3.0]))
def test_slerp_matches_scipy_on_both_branches(
    a: tuple[float, ...], axis: tuple[float, ...], t: float, angle: float
) -> None:
    """Far apart: the true slerp; within ~3.6° (a·b > 0.9995): the normalised linear blend,
    within 1e-6 rad of it. Either way along the short arc, as scipy's Slerp."""
    from scipy.spatial.transform import Slerp

    a = _unit(a)
    n = math.sqrt(sum(c * c for c in axis))
    if n < 1e-6:
        return
    ra = Rotation.from_quat(a)
    rb = Rotation.from_rotvec(np.asarray(axis) / n * angle) * ra
    b = rb.as_quat()
    for bq in (b, -b):  # the same rotation either sign: the short arc
        got = Rotation.from_quat(quat.slerp(a, bq, t))
        ref = Slerp([0.0, 1.0], Rotation.concatenate([ra, rb]))(t)
        tol = 1e-9 if angle > 0.1 else 1.1e-6
        assert (ref.inv() * got).magnitude() < tol
    assert _same_rotation(quat.slerp(a, b, 0.0), np.asarray(a))
    assert _same_rotation(quat.slerp(a, b, 1.0), b)


@settings(max_examples=300, deadline=None)
@given(quats, quats)
def test_angle_between_and_relative_rotvec_match_scipy(
    a: tuple[float, ...], b: tuple[float, ...]
) -> None:
    a, b = _unit(a), _unit(b)
    rel = Rotation.from_quat(a) * Rotation.from_quat(b).inv()
    assert quat.angle_between(a, b) == pytest.approx(rel.magnitude(), abs=1e-6)
    assert type(quat.angle_between(np.asarray(a), np.asarray(b))) is float
    rv = quat.relative_rotvec(a, b)
    if rel.magnitude() < math.pi - 1e-6:
        np.testing.assert_allclose(rv, rel.as_rotvec(), atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(quats, vecs, vecs)
def test_transforms_are_rotate_and_add_to_the_bit(
    q: tuple[float, ...], t: tuple[float, ...], v: tuple[float, ...]
) -> None:
    q = _unit(q)
    r = quat.rotate(q, v)
    assert quat.transform(t, q, v) == (r[0] + t[0], r[1] + t[1], r[2] + t[2])
    d = (v[0] - t[0], v[1] - t[1], v[2] - t[2])
    assert quat.inv_transform(t, q, v) == quat.inv_rotate(q, d)
    np.testing.assert_allclose(quat.inv_transform(t, q, quat.transform(t, q, v)), v, atol=1e-9)
    ref = Rotation.from_quat(q).apply(v) + np.asarray(t)
    np.testing.assert_allclose(quat.transform(t, q, v), ref, atol=1e-9)
    # numpy rotations and points give plain floats
    out = quat.inv_transform(t, np.asarray(q), np.asarray(v))
    assert all(type(c) is float for c in out)
