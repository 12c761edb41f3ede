"""The spatial-math module against Drake's own rotations and quaternions."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.math import RollPitchYaw, RotationMatrix

from canopies_drake.spatial import (
    cross3_nb,
    mm3_nb,
    mv3_nb,
    orientation_error,
    quaternion_multiply,
    quaternion_to_rotation_nb,
    rotation_to_quaternion,
    rotation_vector_nb,
    skew,
    skew_batch,
)


def rotations(n, seed):
    rng = np.random.default_rng(seed)
    out = [RotationMatrix(RollPitchYaw(rng.uniform(-np.pi, np.pi, 3))) for _ in range(n)]
    # Each branch of Shepperd's method: the trace at its largest, then each diagonal entry.
    out += [RotationMatrix.MakeXRotation(3.0), RotationMatrix.MakeYRotation(3.0)]
    out += [RotationMatrix.MakeZRotation(3.0), RotationMatrix()]
    return out


def test_rotation_to_quaternion_matches_drake_with_w_nonnegative():
    for R in rotations(300, 1):
        expected = R.ToQuaternion().wxyz()
        expected = expected if expected[0] >= 0 else -expected
        q = rotation_to_quaternion(R.matrix())
        assert q[0] >= 0
        np.testing.assert_allclose(q, expected, atol=1e-12)
        np.testing.assert_allclose(quaternion_to_rotation_nb(q), R.matrix(), atol=1e-12)


def test_quaternion_product_matches_drake():
    rng = np.random.default_rng(2)
    for _ in range(100):
        a, b = rng.normal(size=4), rng.normal(size=4)
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        expected = (Quaternion(a).multiply(Quaternion(b))).wxyz()
        np.testing.assert_allclose(quaternion_multiply(a, b), expected, atol=1e-12)


def test_orientation_error_is_half_the_angle_about_the_axis_the_short_way():
    rng = np.random.default_rng(3)
    for R in rotations(100, 4):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, np.pi - 1e-3)
        R_d = RotationMatrix(AngleAxis(angle, axis)) @ R  # desired = actual turned by angle
        q_d = R_d.ToQuaternion().wxyz()
        e = orientation_error(q_d, R.matrix())
        np.testing.assert_allclose(e, np.sin(angle / 2) * axis, atol=1e-9)
        np.testing.assert_allclose(orientation_error(-q_d, R.matrix()), e, atol=1e-12)


def test_rotation_vector_matches_drakes_angle_axis():
    for R in rotations(300, 5):
        aa = R.ToAngleAxis()
        if aa.angle() > np.pi - 1e-6:
            continue
        np.testing.assert_allclose(
            rotation_vector_nb(R.matrix()), aa.angle() * aa.axis(), atol=1e-9
        )
    assert not rotation_vector_nb(np.eye(3)).any()


def test_small_linear_algebra_and_skew():
    rng = np.random.default_rng(6)
    A, B = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(mv3_nb(A, a), A @ a)
    np.testing.assert_allclose(mm3_nb(A, B), A @ B)
    np.testing.assert_allclose(cross3_nb(a, b), np.cross(a, b))
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b))
    r = rng.normal(size=(5, 3))
    np.testing.assert_allclose(skew_batch(r), np.array([skew(x) for x in r]))
    with pytest.raises(IndexError):
        skew(np.zeros(2))
