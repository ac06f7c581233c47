"""Quaternion algebra on plain floats, scalar first: q = (q0, q1, q2, q3).

Convention of section 2.3: q rotates body axes into the inertial wind frame A, so a vector given in
body axes has A components R(q) v, and R(q)^T maps A components into body axes. These scalar
functions are used in the hot loops of the aircraft and controller FMUs, where numpy's per-call
overhead on 3-vectors costs more than the arithmetic.
"""

import math

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


def multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b."""
    a0, a1, a2, a3 = a
    b0, b1, b2, b3 = b
    return (
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    )


def conjugate(q: Quat) -> Quat:
    """Conjugate, the inverse of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def axis_angle(axis: Vec3, angle: float) -> Quat:
    """Unit quaternion of a right-hand rotation by angle (rad) about a unit axis."""
    s = math.sin(0.5 * angle)
    return (math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s)


def rotate(q: Quat, v: Vec3) -> Vec3:
    """R(q) v: body components to A components (q * [0, v] * q^-1)."""
    q0, q1, q2, q3 = q
    x, y, z = v
    return (
        (q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3) * x
        + 2.0 * (q1 * q2 - q0 * q3) * y
        + 2.0 * (q1 * q3 + q0 * q2) * z,
        2.0 * (q1 * q2 + q0 * q3) * x
        + (q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3) * y
        + 2.0 * (q2 * q3 - q0 * q1) * z,
        2.0 * (q1 * q3 - q0 * q2) * x
        + 2.0 * (q2 * q3 + q0 * q1) * y
        + (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) * z,
    )


def rotate_inverse(q: Quat, v: Vec3) -> Vec3:
    """R(q)^T v: A components to body components (q^-1 * [0, v] * q)."""
    return rotate(conjugate(q), v)


def from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """Quaternion of the 3-2-1 (yaw, pitch, roll) Euler angles in rad."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def to_euler(q: Quat) -> Vec3:
    """3-2-1 Euler angles (roll, pitch, yaw) in rad of a unit quaternion."""
    q0, q1, q2, q3 = q
    roll = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (q0 * q2 - q3 * q1))))
    yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return (roll, pitch, yaw)


def from_matrix_columns(ex: Vec3, ey: Vec3, ez: Vec3) -> Quat:
    """Unit quaternion whose rotation matrix has the given orthonormal columns (Shepperd)."""
    m00, m10, m20 = ex
    m01, m11, m21 = ey
    m02, m12, m22 = ez
    trace = m00 + m11 + m22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])
