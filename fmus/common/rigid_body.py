"""Rigid-body algebra of section 2.3 shared by the aircraft model and the fault detector."""

from __future__ import annotations


def inertia_constants(Jxx: float, Jyy: float, Jzz: float, Jxz: float) -> tuple[float, ...]:
    """c1..c9 of section 2.3 (Stevens & Lewis, Aircraft Control and Simulation, eq. 1.4-5).

    Raises ValueError unless the inertia matrix is positive definite (Jxx, Jyy, Jzz > 0 and
    Jxx Jzz > Jxz^2): otherwise J^-1 does not exist or the body gains energy from nothing.
    """
    gamma = Jxx * Jzz - Jxz**2
    if not (Jxx > 0 and Jyy > 0 and Jzz > 0 and gamma > 0):
        raise ValueError(f"inertia Jxx {Jxx:g}, Jyy {Jyy:g}, Jzz {Jzz:g}, Jxz {Jxz:g} kg.m2 is "
                         "not positive definite (needs Jxx Jzz > Jxz^2)")
    return (
        ((Jyy - Jzz) * Jzz - Jxz**2) / gamma,
        (Jxx - Jyy + Jzz) * Jxz / gamma,
        Jzz / gamma,
        Jxz / gamma,
        (Jzz - Jxx) / Jyy,
        Jxz / Jyy,
        1.0 / Jyy,
        (Jxx * (Jxx - Jyy) + Jxz**2) / gamma,
        Jxx / gamma,
    )


def angular_acceleration(c: tuple[float, ...], p: float, q: float, r: float, L: float,
                         M: float, N: float,
                         literal_yaw: bool = False) -> tuple[float, float, float]:
    """Rotational equations of section 2.3, J^-1 (M - w x J w).

    The yaw row is r_dot = (c8 p - c2 r) q + c4 L + c9 N (erratum 3 of findings.md, as in
    Stevens & Lewis); ``literal_yaw=True`` uses the printed + c2 r.
    """
    c1, c2, c3, c4, c5, c6, c7, c8, c9 = c
    p_dot = (c1 * r + c2 * p) * q + c3 * L + c4 * N
    q_dot = c5 * p * r - c6 * (p * p - r * r) + c7 * M
    r_dot = (c8 * p + (c2 if literal_yaw else -c2) * r) * q + c4 * L + c9 * N
    return p_dot, q_dot, r_dot


def gravity_body(q: tuple[float, float, float, float], g: float) -> tuple[float, float, float]:
    """Gravity in body axes, R(q)^T (0, 0, g): section 2.3 with g_y = 2 g (q2 q3 + q0 q1)
    (erratum 2; the printed minus sign does not match the quaternion kinematics)."""
    q0, q1, q2, q3 = q
    return (2.0 * g * (q1 * q3 - q0 * q2), 2.0 * g * (q2 * q3 + q0 * q1),
            g * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3))
