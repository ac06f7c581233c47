"""Aircraft with four VTOL rotors: the 6-DoF rigid body of section 2.3.

State vector (20 floats, SI):
    0-2   position p_k in wind frame A (X downwind, Z down)
    3-5   body velocity (U, V, W) relative to the ground
    6-9   attitude quaternion (q0..q3), body to A
    10-12 body rates (p, q, r)
    13-15 applied aileron, elevator, rudder deflections (actuator states)
    16-19 rotor speeds Omega_1..4 (motor states, >= 0)

Inputs, held over a communication step: tether force F_t in frame A, wind W_s in frame A, the three
surface commands, four rotor speed commands, and the rudder fault (stuck flag and angle).

Errata of the printed equations handled here (findings.md, verified in tests/test_aircraft.py):
g_y = 2 g (q2 q3 + q0 q1); r_dot = (c8 p - c2 r) q + ...; the apparent wind is the aircraft's
velocity relative to the air, (U, V, W) - W_s, which gives the usual alpha and beta.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..common import quaternion as quat
from ..common.aero import AeroData
from ..common.atmosphere import density
from ..common.parameters import Airframe
from ..common.rigid_body import angular_acceleration, gravity_body, inertia_constants
from ..common.rotor import RotorSet

N_STATE = 20
_TABLE1 = Airframe()


@dataclass
class AircraftParams:
    """Table 1 values and the project's documented additions (SI units)."""

    mass: float = _TABLE1.mass
    Jxx: float = _TABLE1.Jxx
    Jyy: float = _TABLE1.Jyy
    Jzz: float = _TABLE1.Jzz
    Jxz: float = _TABLE1.Jxz
    S: float = _TABLE1.S
    b: float = _TABLE1.b
    c: float = _TABLE1.c
    g: float = 9.80665
    aero_enabled: bool = True
    rotors_enabled: bool = True
    servo_tau: float = 0.02  # s, surface servo first-order time constant
    servo_rate: float = math.radians(400.0)  # rad/s, surface rate limit
    aileron_limit: float = math.radians(25.0)
    elevator_limit: float = math.radians(25.0)
    rudder_limit: float = math.radians(25.0)
    motor_tau: float = 0.05  # s, rotor speed lag (motor and speed controller)
    motor_max: float = 5000.0 * 2.0 * math.pi / 60.0  # rad/s, Omega_M,max
    constants: tuple[float, ...] = field(init=False)

    def __post_init__(self) -> None:
        self.constants = inertia_constants(self.Jxx, self.Jyy, self.Jzz, self.Jxz)


def air_data(v_rel: tuple[float, float, float]) -> tuple[float, float, float]:
    """Airspeed, alpha = atan2(w, u), beta = asin(v / V) of the velocity relative to the air."""
    u, v, w = v_rel
    va = math.sqrt(u * u + v * v + w * w)
    if va < 1e-9:
        return 0.0, 0.0, 0.0
    return va, math.atan2(w, u), math.asin(max(-1.0, min(1.0, v / va)))


def wind_to_body(alpha: float, beta: float, drag: float, side: float,
                 lift: float) -> tuple[float, float, float]:
    """Aerodynamic force in body axes: the rotation of section 2.3 applied to (-F_D, F_Y, -F_L)."""
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    x, y, z = -drag, side, -lift
    return (ca * cb * x - ca * sb * y - sa * z, sb * x + cb * y,
            sa * cb * x - sa * sb * y + ca * z)


@dataclass
class Inputs:
    """Inputs held constant over one step (SI units, frame A for vectors)."""

    tether_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    aileron_cmd: float = 0.0
    elevator_cmd: float = 0.0
    rudder_cmd: float = 0.0
    rotor_cmd: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    rudder_stuck: bool = False
    rudder_stuck_angle: float = 0.0


@dataclass
class Detail:
    """Quantities derived from a state, for the FMU's outputs."""

    airspeed: float = 0.0
    alpha: float = 0.0
    beta: float = 0.0
    rho: float = 0.0
    aero_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    aero_moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    surface_moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotor_moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    thrust: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    torque: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    velocity_a: tuple[float, float, float] = (0.0, 0.0, 0.0)


class AircraftModel:
    """Equations of motion; :meth:`step` advances a state by RK4 sub-steps."""

    def __init__(self, params: AircraftParams, aero: AeroData,
                 rotors: RotorSet | None) -> None:
        self.p = params
        self.aero = aero
        self.rotors = rotors
        if params.aero_enabled:
            aero.check_reference(params.S, params.b, params.c)

    def _servo(self, applied: float, cmd: float, limit: float) -> float:
        target = min(max(cmd, -limit), limit)
        rate = (target - applied) / self.p.servo_tau
        return min(max(rate, -self.p.servo_rate), self.p.servo_rate)

    def evaluate(self, x: list[float], u: Inputs,
                 detail: bool = False) -> tuple[list[float], Detail | None]:
        """State derivative dx/dt (list) and, if asked, a :class:`Detail` of the state."""
        P = self.p
        U, V, W = x[3], x[4], x[5]
        q = (x[6], x[7], x[8], x[9])
        pr, qr, rr = x[10], x[11], x[12]
        d_a, d_e, d_r = x[13], x[14], x[15]
        h = -x[2]
        rho = density(h)

        wind_b = quat.rotate_inverse(q, u.wind)
        v_rel = (U - wind_b[0], V - wind_b[1], W - wind_b[2])
        va, alpha, beta = air_data(v_rel)
        fx = fy = fz = 0.0
        mx = my = mz = 0.0
        surf = (0.0, 0.0, 0.0)
        if P.aero_enabled and va > 1e-6:
            qbar = 0.5 * rho * va * va
            k = 0.5 / va
            cd, cy, cl, croll, cm, cn = self.aero.coefficients(
                alpha, beta, pr * P.b * k, qr * P.c * k, rr * P.b * k, d_a, d_e, d_r)
            fx, fy, fz = wind_to_body(alpha, beta, qbar * P.S * cd, qbar * P.S * cy,
                                      qbar * P.S * cl)
            mx, my, mz = qbar * P.S * P.b * croll, qbar * P.S * P.c * cm, qbar * P.S * P.b * cn
            if detail:
                surf = self.surface_moment(qbar, alpha, d_a, d_e, d_r)
        aero_f, aero_m = (fx, fy, fz), (mx, my, mz)

        omegas = (x[16], x[17], x[18], x[19])
        rotor_m = (0.0, 0.0, 0.0)
        thrust = torque = (0.0, 0.0, 0.0, 0.0)
        if P.rotors_enabled and self.rotors is not None and max(omegas) > 0.0:
            thrust, torque, rotor_m, inplane = self.rotors.forces(v_rel, (pr, qr, rr), omegas,
                                                                  h, rho)
            fz -= sum(thrust)  # F_Pz = -(T1 + T2 + T3 + T4)
            fx += inplane[0]  # zero unless the rotors' edgewise loads are on
            fy += inplane[1]
            mx += rotor_m[0]
            my += rotor_m[1]
            mz += rotor_m[2]

        ft = quat.rotate_inverse(q, u.tether_force)
        gx, gy, gz = gravity_body(q, P.g)
        m = P.mass
        dU = (fx + ft[0]) / m + gx - W * qr + V * rr
        dV = (fy + ft[1]) / m + gy - U * rr + W * pr
        dW = (fz + ft[2]) / m + gz - V * pr + U * qr

        # quaternion kinematics of section 2.3; RK4 keeps |q| = 1 to ~1e-9 over 600 s of
        # tumbling (tests/test_aircraft.py), so no renormalisation is applied
        q0, q1, q2, q3 = q
        dq0 = 0.5 * (-q1 * pr - q2 * qr - q3 * rr)
        dq1 = 0.5 * (q0 * pr - q3 * qr + q2 * rr)
        dq2 = 0.5 * (q3 * pr + q0 * qr - q1 * rr)
        dq3 = 0.5 * (-q2 * pr + q1 * qr + q0 * rr)

        dp, dq, dr = angular_acceleration(P.constants, pr, qr, rr, mx, my, mz)
        vel_A = quat.rotate(q, (U, V, W))

        dda = self._servo(d_a, u.aileron_cmd, P.aileron_limit)
        dde = self._servo(d_e, u.elevator_cmd, P.elevator_limit)
        ddr = 0.0 if u.rudder_stuck else self._servo(d_r, u.rudder_cmd, P.rudder_limit)
        dom = [(min(max(c, 0.0), P.motor_max) - o) / P.motor_tau
               for c, o in zip(u.rotor_cmd, omegas, strict=True)]

        dx = [vel_A[0], vel_A[1], vel_A[2], dU, dV, dW, dq0, dq1, dq2, dq3, dp, dq, dr,
              dda, dde, ddr, *dom]
        if not detail:
            return dx, None
        return dx, Detail(va, alpha, beta, rho, aero_f, aero_m, surf, rotor_m, thrust, torque,
                          vel_A)

    def surface_moment(self, qbar: float, alpha: float, d_a: float, d_e: float,
                       d_r: float) -> tuple[float, float, float]:
        """Moment of the control surfaces alone (N m): the deflection terms of eq (9)."""
        a, P = self.aero, self.p
        qs = qbar * P.S
        d = a.derivative
        return (qs * P.b * (d("Cl_da", alpha) * d_a + d("Cl_dr", alpha) * d_r),
                qs * P.c * d("Cm_de", alpha) * d_e,
                qs * P.b * (d("Cn_da", alpha) * d_a + d("Cn_dr", alpha) * d_r))

    def step(self, x: list[float], u: Inputs, h: float, substeps: int = 1) -> list[float]:
        """Advance the state by h with classic RK4 in ``substeps`` equal sub-steps."""
        if u.rudder_stuck:
            x = list(x)
            x[15] = u.rudder_stuck_angle
        dt = h / substeps
        for _ in range(substeps):
            k1, _ = self.evaluate(x, u)
            x2 = [xi + 0.5 * dt * ki for xi, ki in zip(x, k1, strict=True)]
            k2, _ = self.evaluate(x2, u)
            x3 = [xi + 0.5 * dt * ki for xi, ki in zip(x, k2, strict=True)]
            k3, _ = self.evaluate(x3, u)
            x4 = [xi + dt * ki for xi, ki in zip(x, k3, strict=True)]
            k4, _ = self.evaluate(x4, u)
            x = [xi + dt / 6.0 * (a + 2.0 * b + 2.0 * c + d)
                 for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)]
            for i in range(16, 20):  # rotors cannot reverse
                if x[i] < 0.0:
                    x[i] = 0.0
        return x


def initial_state(position: tuple[float, float, float], velocity_body: tuple[float, float, float],
                  attitude: quat.Quat, rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
                  deflections: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> list[float]:
    """A state vector from its parts (rotors stopped)."""
    return [*position, *velocity_body, *attitude, *rates, *deflections, 0.0, 0.0, 0.0, 0.0]
