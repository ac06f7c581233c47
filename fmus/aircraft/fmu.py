"""Aircraft FMU: 6-DoF rigid wing with four VTOL rotors and surface actuators (see model.py)."""

from __future__ import annotations

import math

from pythonfmu.enums import Fmi2Status

from ..common import quaternion as quat
from ..common.aero import AeroData
from ..common.fmu_base import AwesSlave
from ..common.parameters import declare_airframe_parameters, declare_rotor_parameters, rotor_params
from ..common.rotor import RotorLayout, RotorSet, load_or_build
from .model import AircraftModel, AircraftParams, Detail, Inputs, initial_state


class Aircraft(AwesSlave):
    """Section 2.2-2.3 aircraft; the rudder can stick at a given angle (actuator fault)."""

    description = ("Aircraft: 6-DoF rigid wing, aerodynamics eqs (8)-(9), four rotors eqs (1)-(7), "
                   "(10)")

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        d = AircraftParams()
        par = self.declare
        declare_airframe_parameters(self)
        par("mass", "parameter", d.mass, "kg", "Aircraft mass m_a (Table 1)", positive=True)
        par("g", "parameter", d.g, "m/s2", "Gravitational acceleration", minimum=0.0)
        par("aero_enabled", "parameter", True, description="Aerodynamic forces and moments on")
        par("rotors_enabled", "parameter", True, description="Rotor forces and moments on")
        par("rotor_edgewise_loads", "parameter", False,
            description="Rotor in-plane drag and hub rolling moment in edgewise flow (not in "
                        "the paper; rotor.edgewise_loads)")
        declare_rotor_parameters(self)
        par("motor_tau", "parameter", d.motor_tau, "s", "Rotor speed first-order lag",
            positive=True)
        par("motor_max", "parameter", d.motor_max, "rad/s", "Highest rotor speed the motors reach",
            positive=True)
        par("servo_tau", "parameter", d.servo_tau, "s", "Surface servo time constant",
            positive=True)
        par("servo_rate", "parameter", d.servo_rate, "rad/s", "Surface servo rate limit",
            positive=True)
        par("aileron_limit", "parameter", d.aileron_limit, "rad", "Aileron deflection limit",
            positive=True)
        par("elevator_limit", "parameter", d.elevator_limit, "rad", "Elevator deflection limit",
            positive=True)
        par("rudder_limit", "parameter", d.rudder_limit, "rad", "Rudder deflection limit",
            positive=True)
        par("substeps", "parameter", 1, description="RK4 sub-steps per communication step",
            minimum=1)
        for axis, value in zip("xyz", (185.0, 0.0, -130.0), strict=True):
            par(f"initial_{axis}", "parameter", value, "m",
                f"Initial position {axis.upper()}, frame A")
        for name, value, desc in (("initial_u", 35.0, "Initial body velocity u"),
                                  ("initial_v", 0.0, "Initial body velocity v"),
                                  ("initial_w", 4.3, "Initial body velocity w")):
            par(name, "parameter", value, "m/s", desc + " (relative to the ground)")
        for name, desc in (("initial_roll", "Initial roll angle (3-2-1 Euler)"),
                           ("initial_pitch", "Initial pitch angle (3-2-1 Euler)"),
                           ("initial_yaw", "Initial yaw angle (3-2-1 Euler)")):
            par(name, "parameter", 0.0, "rad", desc)
        for axis in "pqr":
            par(f"initial_{axis}", "parameter", 0.0, "rad/s", f"Initial body rate {axis}")

        for axis in "xyz":
            par(f"tether_force_{axis}", "input", 0.0, "N",
                f"Tether force F_t on the aircraft, {axis.upper()} in frame A")
        for axis in "xyz":
            par(f"wind_{axis}", "input", 0.0, "m/s",
                f"Wind {axis.upper()} at the aircraft, frame A")
        for surface in ("aileron", "elevator", "rudder"):
            par(f"{surface}_cmd", "input", 0.0, "rad", f"Commanded {surface} deflection")
        for i in range(1, 5):
            par(f"rotor_{i}_cmd", "input", 0.0, "rad/s", f"Commanded speed of rotor {i}")
        par("rudder_stuck", "input", False, description="Actuator fault: the rudder is stuck")
        par("rudder_stuck_angle", "input", 0.0, "rad", "Angle at which the rudder is stuck")

        out = self.declare
        for axis in "xyz":
            out(axis, "output", 0.0, "m", f"Position {axis.upper()} in frame A (Z down)")
        for axis in "xyz":
            out(f"v{axis}", "output", 0.0, "m/s", f"Velocity {axis.upper()} in frame A")
        out("altitude", "output", 0.0, "m", "Height above ground h = -Z")
        for i in range(4):
            out(f"q{i}", "output", 1.0 if i == 0 else 0.0, "1", f"Attitude quaternion q{i}")
        for name in ("roll", "pitch", "yaw"):
            out(name, "output", 0.0, "rad", f"{name.capitalize()} angle (3-2-1 Euler)")
        for axis in "pqr":
            out(axis, "output", 0.0, "rad/s", f"Body rate {axis} (gyro)")
        out("airspeed", "output", 0.0, "m/s", "Airspeed v_a")
        out("alpha", "output", 0.0, "rad", "Angle of attack")
        out("beta", "output", 0.0, "rad", "Sideslip angle")
        for surface in ("aileron", "elevator", "rudder"):
            out(surface, "output", 0.0, "rad", f"Applied {surface} deflection")
        for i in range(1, 5):
            out(f"rotor_{i}_speed", "output", 0.0, "rad/s", f"Rotor {i} speed Omega_{i}")
        for i in range(1, 5):
            out(f"rotor_{i}_thrust", "output", 0.0, "N", f"Rotor {i} thrust T_{i}")
        for i in range(1, 5):
            out(f"rotor_{i}_torque", "output", 0.0, "N.m", f"Rotor {i} aerodynamic torque Q_{i}")
        for group, desc in (("aero_moment", "Aerodynamic moment M_A"),
                            ("surface_moment", "Moment of the control surfaces alone"),
                            ("rotor_moment", "Rotor moment M_R of eq (10) plus eq (7)")):
            for axis in "xyz":
                out(f"{group}_{axis}", "output", 0.0, "N.m", f"{desc}, body {axis}")
        self.model: AircraftModel | None = None
        self.state: list[float] = []

    def setup(self) -> None:
        params = AircraftParams(
            mass=self.mass, g=self.g, Jxx=self.Jxx, Jyy=self.Jyy, Jzz=self.Jzz, Jxz=self.Jxz,
            S=self.S, b=self.b, c=self.c, aero_enabled=bool(self.aero_enabled),
            rotors_enabled=bool(self.rotors_enabled), servo_tau=self.servo_tau,
            servo_rate=self.servo_rate, aileron_limit=self.aileron_limit,
            elevator_limit=self.elevator_limit, rudder_limit=self.rudder_limit,
            motor_tau=self.motor_tau, motor_max=self.motor_max)
        data = self.data_dir()
        aero = self.cached(("aero", self.aero_data), lambda: AeroData.load(self.aero_data, data))
        rp = rotor_params(self)
        tables = self.cached(("rotor", rp),
                             lambda: load_or_build(data / "rotor_tables.npz", rp))
        rotors = RotorSet(tables, RotorLayout(self.x_p, self.y_p),
                          edgewise=bool(self.rotor_edgewise_loads))
        self.model = AircraftModel(params, aero, rotors)
        attitude = quat.from_euler(self.initial_roll, self.initial_pitch, self.initial_yaw)
        self.state = initial_state(
            (self.initial_x, self.initial_y, self.initial_z),
            (self.initial_u, self.initial_v, self.initial_w), attitude,
            (self.initial_p, self.initial_q, self.initial_r),
            (self.aileron_cmd, self.elevator_cmd, self.rudder_cmd))

    def _inputs(self) -> Inputs:
        return Inputs(
            (self.tether_force_x, self.tether_force_y, self.tether_force_z),
            (self.wind_x, self.wind_y, self.wind_z), self.aileron_cmd, self.elevator_cmd,
            self.rudder_cmd, (self.rotor_1_cmd, self.rotor_2_cmd, self.rotor_3_cmd,
                              self.rotor_4_cmd), bool(self.rudder_stuck), self.rudder_stuck_angle)

    def initial_outputs(self) -> None:
        self.setup()
        self._publish()

    def start(self) -> None:
        self._publish()

    def _publish(self) -> None:
        x = self.state
        _, det = self.model.evaluate(x, self._inputs(), detail=True)
        det: Detail
        self.x, self.y, self.z = x[0], x[1], x[2]
        self.vx, self.vy, self.vz = det.velocity_a
        self.altitude = -x[2]
        self.q0, self.q1, self.q2, self.q3 = x[6], x[7], x[8], x[9]
        self.roll, self.pitch, self.yaw = quat.to_euler((x[6], x[7], x[8], x[9]))
        self.p, self.q, self.r = x[10], x[11], x[12]
        self.airspeed, self.alpha, self.beta = det.airspeed, det.alpha, det.beta
        self.aileron, self.elevator, self.rudder = x[13], x[14], x[15]
        self.rotor_1_speed, self.rotor_2_speed, self.rotor_3_speed, self.rotor_4_speed = x[16:20]
        (self.rotor_1_thrust, self.rotor_2_thrust, self.rotor_3_thrust,
         self.rotor_4_thrust) = det.thrust
        (self.rotor_1_torque, self.rotor_2_torque, self.rotor_3_torque,
         self.rotor_4_torque) = det.torque
        self.aero_moment_x, self.aero_moment_y, self.aero_moment_z = det.aero_moment
        self.surface_moment_x, self.surface_moment_y, self.surface_moment_z = det.surface_moment
        self.rotor_moment_x, self.rotor_moment_y, self.rotor_moment_z = det.rotor_moment

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.state = self.model.step(self.state, self._inputs(), step_size,
                                     max(1, int(self.substeps)))
        x = self.state
        speed = math.sqrt(x[3] ** 2 + x[4] ** 2 + x[5] ** 2)
        rate = math.sqrt(x[10] ** 2 + x[11] ** 2 + x[12] ** 2)
        if not (math.isfinite(speed) and math.isfinite(rate)) or speed > 1e3 or rate > 1e3:
            self.log(f"aircraft state diverged at t = {current_time + step_size:.3f} s "
                     f"(speed {speed:.3g} m/s, body rate {rate:.3g} rad/s)",
                     status=Fmi2Status.error)
            return False
        self._publish()
        return True

