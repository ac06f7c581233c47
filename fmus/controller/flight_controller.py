"""The traction-phase flight controller with AFTC (section 3), one call per control period.

It sees only what a flight computer sees (position and velocity from GNSS, attitude, gyro rates,
air data, the ground station's tether-force measurement), never the fault itself.

Nominal law (3.1): v_t_ref = -K_winch (F_ref - |F_tGS|); orbit guidance r_ref of eq (12); rudder
delta_r = K_r (r_ref - r) within the rudder limit; aileron 0; elevator delta_e,T.
Detection (3.2): see ``detection.py``. Recovery (3.3), once the fault flag is up and the recovery
is enabled: every surface command goes to zero and the moment M_d that the nominal law asks of the
surfaces is allocated to the rotors with eqs (14)-(16), b_i and c_i from the rotors' thrust and
torque at Omega_max at the measured flight state (the same tables as the aircraft). Before detection
the rotors stay still.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..common.aero import AeroData
from ..common.atmosphere import density
from ..common.parameters import Airframe
from ..common.rigid_body import inertia_constants
from ..common.rotor import RotorLayout, RotorTables, hub_velocities, rotor_torque
from . import allocation
from .detection import DetectorParams, FaultDetector, desired_moment
from .traction import TractionFrame, orbit_guidance

RPM = 2.0 * math.pi / 60.0
_TABLE1 = Airframe()
CONTROL_DERIVATIVES = ("Cl_da", "Cl_dr", "Cm_de", "Cn_da", "Cn_dr")


@dataclass
class ControllerParams:
    """Gains and set points (Table 3 and the project's documented choices), SI units."""

    force_ref: float = 700.0
    k_winch: float = 0.03
    k_c: float = 0.6
    k_v: float = 1.5
    k_r: float = -0.6
    elevator_trim: float = math.radians(-5.0)
    rudder_limit: float = math.radians(25.0)
    thrust_desired: float = 0.0  # F_Tz,d
    omega_min: float = 1000.0 * RPM
    omega_max: float = 5000.0 * RPM
    aftc_enabled: bool = True
    saturation_mode: str = "scaled"
    literal_allocation: bool = False
    include_trim_in_moment: bool = False
    literal_yaw_residual: bool = False
    zero_elevator_on_recovery: bool = True
    frame: TractionFrame = field(default_factory=TractionFrame)
    detector: DetectorParams = field(default_factory=DetectorParams)
    # the controller's knowledge of the airframe (Table 1)
    S: float = _TABLE1.S
    b: float = _TABLE1.b
    c: float = _TABLE1.c
    Jxx: float = _TABLE1.Jxx
    Jyy: float = _TABLE1.Jyy
    Jzz: float = _TABLE1.Jzz
    Jxz: float = _TABLE1.Jxz
    layout: RotorLayout = field(default_factory=RotorLayout)


@dataclass
class Measurements:
    """Sensor values at one sample (SI, frame A for position and velocity)."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    rates: tuple[float, float, float]
    airspeed: float
    alpha: float
    beta: float
    ground_force: float


@dataclass
class Commands:
    """Controller outputs of one sample."""

    aileron: float = 0.0
    elevator: float = 0.0
    rudder: float = 0.0
    rotors: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    reel_speed_ref: float = 0.0
    desired_moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotor_moment: tuple[float, float, float] = (0.0, 0.0, 0.0)
    saturation_case: int = 0


def velocity_from_air_data(airspeed: float, alpha: float, beta: float
                           ) -> tuple[float, float, float]:
    """Body-axis velocity relative to the air of airspeed V, alpha and beta (the inverse of
    alpha = atan2(w, u), beta = asin(v / V)): (V cos a cos b, V sin b, V sin a cos b)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    return (airspeed * ca * cb, airspeed * sb, airspeed * sa * cb)


class FlightController:
    """State of the discrete controller; :meth:`update` runs one control period."""

    def __init__(self, params: ControllerParams, aero: AeroData, tables: RotorTables) -> None:
        if params.saturation_mode not in allocation.MODES:
            raise ValueError(f"saturation_mode must be one of {allocation.MODES}")
        self.p = params
        self.aero = aero
        self.tables = tables
        self.detector = FaultDetector(params.detector)
        self.inertia = inertia_constants(params.Jxx, params.Jyy, params.Jzz, params.Jxz)
        self.guidance = None
        self.commands = Commands(elevator=params.elevator_trim)

    def rotor_limits(self, m: Measurements, h: float, rho: float) -> tuple[np.ndarray, np.ndarray]:
        """T_i,max and Q_i,max at Omega_max for the measured flight state."""
        v_rel = velocity_from_air_data(m.airspeed, m.alpha, m.beta)
        v_p = hub_velocities(v_rel, m.rates, self.p.layout)
        om = np.full(4, self.p.omega_max)
        t_max, v_i = self.tables.lookup(v_p, om, h)
        q_max = rotor_torque(t_max, v_i, v_p[:, 0], v_p[:, 1], v_p[:, 2], om, rho,
                             self.tables.params)
        return t_max, q_max

    def update(self, t: float, m: Measurements) -> Commands:
        """One control period at time t."""
        P = self.p
        frame = P.frame
        g = orbit_guidance(frame.to_frame(m.position), frame.velocity_to_frame(m.velocity),
                           frame.radius, P.k_c, P.k_v)
        self.guidance = g
        rudder = min(max(P.k_r * (g.r_ref - m.rates[2]), -P.rudder_limit), P.rudder_limit)
        elevator = P.elevator_trim
        aileron = 0.0

        h = -m.position[2]
        rho = density(h)
        qbar = 0.5 * rho * m.airspeed**2
        derivs = {k: self.aero.derivative(k, m.alpha) for k in CONTROL_DERIVATIVES}
        d_e = elevator if P.include_trim_in_moment else elevator - P.elevator_trim
        m_d = desired_moment(qbar, P.S, P.b, P.c, derivs, aileron, d_e, rudder)
        flag = self.detector.update(t, self.inertia, m.rates, m_d,
                                    P.literal_yaw_residual)

        out = Commands(aileron=aileron, elevator=elevator, rudder=rudder, desired_moment=m_d,
                       reel_speed_ref=-P.k_winch * (P.force_ref - m.ground_force))
        if flag and P.aftc_enabled:
            out.aileron = 0.0
            out.rudder = 0.0
            out.elevator = 0.0 if P.zero_elevator_on_recovery else P.elevator_trim
            t_max, q_max = self.rotor_limits(m, h, rho)
            w_max = P.omega_max**2
            E = allocation.effectiveness_matrix(t_max / w_max, q_max / w_max, P.layout.x_p,
                                                P.layout.y_p, P.layout.spins,
                                                P.literal_allocation)
            if np.all(np.isfinite(E)) and np.all(np.isfinite(m_d)):
                B = allocation.allocation_matrix(E, P.literal_allocation)
                w, case = allocation.saturate(B, P.thrust_desired, np.array(m_d),
                                              P.omega_min**2, w_max, P.saturation_mode)
                out.rotors = tuple(float(v) for v in np.sqrt(w))
                out.rotor_moment = tuple(float(v) for v in allocation.delivered(E, w)[1:])
                out.saturation_case = case
            else:  # measurements outside any meaningful state: keep the last commands
                out.rotors = self.commands.rotors
                out.saturation_case = -1
        self.commands = out
        return out
