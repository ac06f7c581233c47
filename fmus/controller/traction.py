"""Traction frame B and vector-field orbit guidance, section 3.1.

Frame B = (L, M, N): origin O_B of eq (11), rotation q_B/A = q_Y * q_X. Taken literally, q_Y turns
by theta_h + pi about Y, which puts L along the helix axis and N perpendicular to it, so the
"circle in the (L, M) plane" would contain the axis (erratum 1 of findings.md, checked in
tests/test_traction.py). The consistent rotation turns by theta_h + pi/2: then L points up in the
circle's plane, M = -Y and N runs along the helix axis towards the ground, and a right-hand turn
about N (positive body yaw rate when body z is along N) flies the circle anticlockwise in (L, M).
``literal_rotation=True`` selects the printed angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..common import quaternion as quat


@dataclass(frozen=True)
class TractionFrame:
    """Frame B from l_t,min, h_min, R_t and theta_h (m, m, m, rad)."""

    l_min: float = 150.0
    h_min: float = 50.0
    radius: float = 60.0
    elevation: float = math.radians(30.0)
    literal_rotation: bool = False

    @property
    def origin(self) -> tuple[float, float, float]:
        """O_B in frame A, eq (11), as printed."""
        hc = self.h_min + self.radius * math.cos(self.elevation)
        return (math.sqrt(self.l_min**2 + hc**2), 0.0, -hc)

    @property
    def rotation(self) -> quat.Quat:
        """q_B/A = q_Y * q_X (q_Y by theta_h + pi/2, or theta_h + pi when literal)."""
        angle = self.elevation + (math.pi if self.literal_rotation else 0.5 * math.pi)
        q_y = (math.cos(0.5 * angle), 0.0, math.sin(0.5 * angle), 0.0)
        q_x = (math.cos(0.5 * math.pi), math.sin(0.5 * math.pi), 0.0, 0.0)
        return quat.multiply(q_y, q_x)

    def to_frame(self, p_A: quat.Vec3) -> quat.Vec3:
        """p^B_OB: [0, p^B] = q_B/A^-1 * [0, p_k - O_B] * q_B/A."""
        o = self.origin
        return quat.rotate_inverse(self.rotation, (p_A[0] - o[0], p_A[1] - o[1], p_A[2] - o[2]))

    def velocity_to_frame(self, v_A: quat.Vec3) -> quat.Vec3:
        """dp^B/dt: the same rotation without the translation (both frames are inertial)."""
        return quat.rotate_inverse(self.rotation, v_A)

    def axis_point(self, s: float) -> quat.Vec3:
        """Point on the helix axis, s metres from O_B along -N (towards the sky), frame A."""
        n_axis = quat.rotate(self.rotation, (0.0, 0.0, 1.0))
        o = self.origin
        return (o[0] - s * n_axis[0], o[1] - s * n_axis[1], o[2] - s * n_axis[2])


def wrap_angle(a: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


@dataclass(frozen=True)
class GuidanceOutput:
    """Intermediate values of the guidance law (SI)."""

    L: float
    M: float
    N: float
    d: float
    chi_c: float
    nu: float
    r_ref: float


def orbit_guidance(pos_B: quat.Vec3, vel_B: quat.Vec3, radius: float, k_c: float,
                   k_v: float) -> GuidanceOutput:
    """Vector-field orbit guidance, eq (12), with quadrant-correct angles (erratum 5).

    chi_c = atan2(M, L) + pi/2 + atan(K_c (d - R_t) / R_t); nu = atan2(M_dot, L_dot);
    r_ref = K_v wrap(chi_c - nu).
    """
    L, M, N = pos_B
    d = math.hypot(L, M)
    chi_c = math.atan2(M, L) + 0.5 * math.pi + math.atan(k_c * (d - radius) / radius)
    nu = math.atan2(vel_B[1], vel_B[0])
    return GuidanceOutput(L, M, N, d, chi_c, nu, k_v * wrap_angle(chi_c - nu))
