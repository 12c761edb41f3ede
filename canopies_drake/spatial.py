"""Spatial math, in one place: skew matrices, quaternions and rotations.

Conventions: a quaternion is [w, x, y, z] (Hamilton product, unit norm, as Drake's
``Quaternion.wxyz()``); a rotation matrix R_AB maps B's coordinates to A's; a rotation vector
is axis times angle [rad]. :func:`rotation_to_quaternion` returns the representative with
w >= 0.

Each function exists once. The ones numba kernels call (the admittance rows, the bunch
attachments) are compiled (``*_nb``; call them from Python too: a compiled call costs ~0.3 µs,
less than the same arithmetic in Python), and the Python-facing ones wrap them.
``tests/test_spatial.py`` checks every one against Drake's own (``RotationMatrix``,
``Quaternion``, ``AngleAxis``).
"""

from __future__ import annotations

import math

import numba
import numpy as np


def skew(p: np.ndarray) -> np.ndarray:
    """[p]× such that [p]× a = p × a."""
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


def skew_batch(r: np.ndarray) -> np.ndarray:
    """[r_i]× for each row of ``r`` (n x 3): (n, 3, 3)."""
    S = np.zeros((len(r), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
    return S


@numba.njit(cache=True)
def quaternion_multiply_nb(a, b):
    """Hamilton product a ∗ b of quaternions [w, x, y, z], as a tuple."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quaternion_multiply(a, b) -> np.ndarray:
    """Hamilton product a ∗ b of quaternions [w, x, y, z]."""
    return np.array(quaternion_multiply_nb(np.asarray(a, float), np.asarray(b, float)))


@numba.njit(cache=True)
def quaternion_from_rotation_nb(R):
    """[w, x, y, z] of rotation matrix R (Shepperd's method), either sign, as a tuple."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        return 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    if R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        return (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    if R[1, 1] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        return (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
    return (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s


def rotation_to_quaternion(R) -> np.ndarray:
    """[w, x, y, z] of rotation matrix R (3 x 3 array), with w >= 0."""
    q = np.array(quaternion_from_rotation_nb(np.ascontiguousarray(R, dtype=float)))
    return q if q[0] >= 0 else -q


@numba.njit(cache=True)
def orientation_error_nb(q_d, R):
    """vec(o_d ∗ o⁻¹) (Eq. 24 of the paper) for the desired quaternion ``q_d`` and the actual
    orientation ``R``, the short way round: ≈ (θ/2)·axis in W for small errors."""
    w, x, y, z = quaternion_from_rotation_nb(R)
    ew, ex, ey, ez = quaternion_multiply_nb(q_d, (w, -x, -y, -z))
    out = np.empty(3)
    sign = 1.0 if ew >= 0 else -1.0
    out[0], out[1], out[2] = sign * ex, sign * ey, sign * ez
    return out


def orientation_error(q_desired, R_actual) -> np.ndarray:
    """:func:`orientation_error_nb` from any array-likes."""
    q_d = np.asarray(q_desired, dtype=float)
    return orientation_error_nb(q_d, np.ascontiguousarray(R_actual, dtype=float))


@numba.njit(cache=True)
def quaternion_to_rotation_nb(q) -> np.ndarray:
    """R of the quaternion q = [w, x, y, z], normalised first (Drake's formula)."""
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    w, x, y, z = q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm
    s = 2.0 / (w * w + x * x + y * y + z * z)
    sx, sy, sz = s * x, s * y, s * z
    swx, swy, swz = sx * w, sy * w, sz * w
    sxx, sxy, sxz = sx * x, sy * x, sz * x
    syy, syz, szz = sy * y, sz * y, sz * z
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1.0 - syy - szz, sxy - swz, sxz + swy
    R[1, 0], R[1, 1], R[1, 2] = sxy + swz, 1.0 - sxx - szz, syz - swx
    R[2, 0], R[2, 1], R[2, 2] = sxz - swy, syz + swx, 1.0 - sxx - syy
    return R


@numba.njit(cache=True)
def rotation_vector_nb(R) -> np.ndarray:
    """Axis times angle [rad] of rotation matrix R; exact below π, well defined near 0."""
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if s < 1e-9:
        return w
    return w * (math.atan2(s, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)) / s)


@numba.njit(cache=True)
def mv3_nb(A, b) -> np.ndarray:
    """A b for a 3 x 3 A (numba's @ would need SciPy's BLAS)."""
    out = np.empty(3)
    for i in range(3):
        out[i] = A[i, 0] * b[0] + A[i, 1] * b[1] + A[i, 2] * b[2]
    return out


@numba.njit(cache=True)
def mm3_nb(A, B) -> np.ndarray:
    """A B for 3 x 3 matrices."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return out


@numba.njit(cache=True)
def cross3_nb(a, b) -> np.ndarray:
    """a × b."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )
