"""Small rotation helpers: skew matrices, the SO(3) exponential, Euler angles, quaternions.

Conventions: direction cosine matrices ``C_b^n`` map body vectors to the navigation frame
(``v_n = C_b^n v_b``); Euler angles are ZYX (yaw about z, then pitch about y, then roll about
x), so ``C_b^n = Rz(yaw) Ry(pitch) Rx(roll)``; quaternions are ``(x, y, z, w)`` as in ROS.
"""
from __future__ import annotations

import math

import numpy as np

from .jit import kernel


def skew(v) -> np.ndarray:
    """The cross-product matrix ``[v x]``: ``skew(a) @ b == np.cross(a, b)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def cross3(a, b) -> np.ndarray:
    """``np.cross`` of two 3-vectors: the same products and differences without its generic
    machinery, so bit-identical (hot path of the NHC, odometer and lever-arm rows: 2.5 us
    instead of 91 us a call, measured on the loaded 2-core machine)."""
    a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else a
    b0, b1, b2 = b.tolist() if isinstance(b, np.ndarray) else b
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def exp_so3(theta) -> np.ndarray:
    """Rotation matrix of the rotation vector ``theta`` [rad] (Rodrigues' formula).

    Examples
    --------
    >>> R = exp_so3([0.0, 0.0, math.pi / 2])
    >>> np.allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    True
    """
    # IMU-rate hot path: floats via tolist() (indexing an ndarray makes numpy scalars), one
    # flat tuple into one array (issue 9: 4.0 -> 3.3 us a call on the 2-core machine)
    t0, t1, t2 = theta.ravel().tolist() if isinstance(theta, np.ndarray) else (float(theta[0]), float(theta[1]),
                                                                        float(theta[2]))
    return np.array(exp_so3_floats(t0, t1, t2)).reshape(3, 3)


@kernel()  # compiled inside the mechanisation step (jit.py)
def exp_so3_floats(t0: float, t1: float, t2: float) -> tuple:
    """:func:`exp_so3` of the rotation vector (t0, t1, t2) on plain Python floats: the 9 entries,
    row-major (the IMU-rate mechanisation, ``ins.mechanize_floats``, multiplies them out without
    a numpy call)."""
    a2 = t0 * t0 + t1 * t1 + t2 * t2
    if a2 < 1e-16:
        # second-order series I + K + K^2 / 2; exact to double precision for |theta| < 1e-8 rad
        s, c = 1.0, 0.5
    else:
        a = math.sqrt(a2)
        s = math.sin(a) / a
        c = (1.0 - math.cos(a)) / a2
    # I + s K + c K^2 written out (K^2 = theta theta^T - a^2 I)
    c01, c02, c12 = c * t0 * t1, c * t0 * t2, c * t1 * t2
    s0, s1, s2 = s * t0, s * t1, s * t2
    return (1.0 - c * (t1 * t1 + t2 * t2), c01 - s2, c02 + s1,
            c01 + s2, 1.0 - c * (t0 * t0 + t2 * t2), c12 - s0,
            c02 - s1, c12 + s0, 1.0 - c * (t0 * t0 + t1 * t1))


def log_so3(R) -> np.ndarray:
    """Rotation vector [rad] of a rotation matrix (inverse of :func:`exp_so3`, |angle| < pi)."""
    R = np.asarray(R, dtype=float)
    c = max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0)))
    a = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if a < 1e-7:
        return 0.5 * w
    return w * (a / (2.0 * math.sin(a)))


def rpy_to_dcm(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (ZYX Euler angles) [rad]."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def dcm_to_rpy(C) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of ``C = Rz Ry Rx``."""
    pitch = math.asin(max(-1.0, min(1.0, -C[2, 0])))
    return math.atan2(C[2, 1], C[2, 2]), pitch, math.atan2(C[1, 0], C[0, 0])


def dcm_to_quat(C) -> tuple[float, float, float, float]:
    """Unit quaternion ``(x, y, z, w)`` (w >= 0) of a rotation matrix (Shepperd's method)."""
    # on Python floats (the 20 Hz output path; numpy scalars cost ~10x per operation and give
    # the same IEEE results)
    return quat_from_rows(np.asarray(C, dtype=float).tolist())


@kernel()  # compiled inside the output kernel (outputs.output_arrays)
def quat_from_rows(rows) -> tuple[float, float, float, float]:
    """:func:`dcm_to_quat` of a rotation matrix given as 3 rows of 3 Python floats."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = rows
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x = 0.25 * s, (m21 - m12) / s
        y, z = (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x = (m21 - m12) / s, 0.25 * s
        y, z = (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x = (m02 - m20) / s, (m01 + m10) / s
        y, z = 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x = (m10 - m01) / s, (m02 + m20) / s
        y, z = (m12 + m21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return x / n, y / n, z / n, w / n


def quat_to_dcm(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix of the quaternion ``(x, y, z, w)`` (normalised first)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not n > 0.0:
        raise ValueError("quaternion has zero (or NaN) norm")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def orthonormalize(C) -> np.ndarray:
    """Nearest rotation matrix (polar decomposition via SVD)."""
    U, _, Vt = np.linalg.svd(C)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1.0
        R = U @ Vt
    return R
