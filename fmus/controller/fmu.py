"""Controller FMU: traction guidance, fault detection and rotor recovery (section 3).

A flight computer sampled every ``period`` (10 ms): a doStep that starts at or after the next
sample instant takes a sample of the inputs and updates the outputs, which then hold until the
next sample. A communication step longer than ``period`` is refused (fmi2Discard, with the
message "communication step ... exceeds the control period ..."): a master must step it at
``period`` or less (DefaultExperiment stepSize).
"""

from __future__ import annotations

import math

from pythonfmu.enums import Fmi2Status

from ..common.aero import AeroData
from ..common.fmu_base import AwesSlave
from ..common.parameters import declare_airframe_parameters, declare_rotor_parameters, rotor_params
from ..common.rotor import RotorLayout, load_or_build
from .allocation import MODES
from .detection import DetectorParams
from .flight_controller import ControllerParams, FlightController, Measurements
from .traction import TractionFrame


class Controller(AwesSlave):
    """Discrete-time flight computer; samples its inputs every ``period`` seconds."""

    description = "Flight controller: orbit guidance, rudder law, winch force loop, AFTC"

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        d, f, det = ControllerParams(), TractionFrame(), DetectorParams()
        par = self.declare
        par("period", "parameter", det.period, "s", "Control sampling period", positive=True)
        par("force_ref", "parameter", d.force_ref, "N", "Tether force set point F_ref (Table 3)",
            tunable=True, minimum=0.0)
        par("k_winch", "parameter", d.k_winch, "m/(s.N)", "Winch force gain K_winch",
            tunable=True)
        par("k_c", "parameter", d.k_c, "1", "Circular path gain K_c", tunable=True)
        par("k_v", "parameter", d.k_v, "1/s", "Reference yaw rate gain K_v", tunable=True)
        par("k_r", "parameter", d.k_r, "s", "Rudder gain K_r, rad per rad/s", tunable=True)
        par("elevator_trim", "parameter", d.elevator_trim, "rad",
            "Elevator deflection in traction delta_e,T (Table 3)", tunable=True)
        par("rudder_limit", "parameter", d.rudder_limit, "rad", "Rudder command limit",
            positive=True)
        par("thrust_desired", "parameter", d.thrust_desired, "N",
            "Desired total rotor thrust F_Tz,d (Table 3)", minimum=0.0)
        par("omega_min", "parameter", d.omega_min, "rad/s", "Omega_M,min (Table 2)", minimum=0.0)
        par("omega_max", "parameter", d.omega_max, "rad/s", "Omega_M,max (Table 2)", positive=True)
        par("aftc_enabled", "parameter", d.aftc_enabled,
            description="Recovery on; fault detection runs either way")
        par("saturation_mode", "parameter", d.saturation_mode, choices=MODES,
            description=f"Rotor saturation rule: one of {', '.join(MODES)} (allocation.py)")
        par("literal_allocation", "parameter", False,
            description="Eq (15) as printed (swapped lever arms, unsigned c_i)")
        par("include_trim_in_moment", "parameter", False,
            description="Eq (13) with the full elevator deflection, trim included, as printed")
        par("literal_yaw_residual", "parameter", False,
            description="R_z with the printed + c2 r term")
        par("zero_elevator_on_recovery", "parameter", True,
            description="All surface commands to zero after detection (false: keep the trim)")
        par("l_min", "parameter", f.l_min, "m", "Minimum tether length l_t,min (frame B)",
            positive=True)
        par("h_min", "parameter", f.h_min, "m", "Minimum flight altitude h_min (frame B)")
        par("radius", "parameter", f.radius, "m", "Helix radius R_t (frame B)", positive=True)
        par("elevation", "parameter", f.elevation, "rad", "Helix axis elevation theta_h",
            minimum=0.0, maximum=1.5707963267948966)
        par("literal_rotation", "parameter", False,
            description="q_Y by theta_h + pi as printed (default theta_h + pi/2)")
        par("residual_bandwidth", "parameter", det.bandwidth, "rad/s",
            "Bandwidth of the R_2-norm low-pass filter", positive=True)
        par("residual_threshold", "parameter", det.threshold, "rad/s2", "Fault threshold",
            positive=True)
        par("derivative_cutoff", "parameter", det.derivative_cutoff, "rad/s",
            "Low-pass cut-off of the differentiated body rates", positive=True)
        par("arm_time", "parameter", det.arm_time, "s", "Detector armed from this time")
        declare_airframe_parameters(self)
        declare_rotor_parameters(self)

        for axis in "xyz":
            par(axis, "input", 0.0, "m", f"Measured position {axis.upper()}, frame A")
        for axis in "xyz":
            par(f"v{axis}", "input", 0.0, "m/s", f"Measured velocity {axis.upper()}, frame A")
        for axis in "pqr":
            par(axis, "input", 0.0, "rad/s", f"Measured body rate {axis}")
        par("airspeed", "input", 0.0, "m/s", "Measured airspeed")
        par("alpha", "input", 0.0, "rad", "Measured angle of attack")
        par("beta", "input", 0.0, "rad", "Measured sideslip")
        par("ground_force", "input", 0.0, "N", "Measured tether force at the ground |F_tGS|")

        out = self.declare
        for surface in ("aileron", "elevator", "rudder"):
            out(f"{surface}_cmd", "output", 0.0, "rad", f"{surface.capitalize()} command")
        for i in range(1, 5):
            out(f"rotor_{i}_cmd", "output", 0.0, "rad/s", f"Rotor {i} speed command")
        out("reel_speed_ref", "output", 0.0, "m/s", "Winch reference speed v_t_ref")
        out("fault_detected", "output", 0.0, "1", "Fault flag (0 or 1), locked once raised")
        out("fault_time", "output", -1.0, "s", "Time the flag rose (negative before)")
        for axis in "xyz":
            out(f"residual_{axis}", "output", 0.0, "rad/s2", f"Residual R_{axis}")
        out("residual_norm", "output", 0.0, "rad/s2", "R_2-norm")
        out("residual_filtered", "output", 0.0, "rad/s2", "Low-pass filtered R_2-norm")
        for axis in "xyz":
            out(f"desired_moment_{axis}", "output", 0.0, "N.m", f"M_d {axis}, eq (13)")
        for axis in "xyz":
            out(f"rotor_moment_cmd_{axis}", "output", 0.0, "N.m",
                f"Moment the rotor commands deliver by eq (15), body {axis}")
        out("saturation_case", "output", 0.0, "1", "Saturation case of Fig. 7 (0 none, 1-3)")
        for name, unit, desc in (("pos_L", "m", "Position L in frame B"),
                                 ("pos_M", "m", "Position M in frame B"),
                                 ("pos_N", "m", "Position N in frame B"),
                                 ("distance", "m", "Distance d from the helix axis in (L, M)"),
                                 ("course_cmd", "rad", "Desired course chi_c"),
                                 ("course", "rad", "Velocity angle nu in (L, M)"),
                                 ("yaw_rate_ref", "rad/s", "Reference yaw rate r_ref, eq (12)")):
            out(name, "output", 0.0, unit, desc)
        self.fc: FlightController | None = None
        self._next_sample = 0.0

    def setup(self) -> None:
        if not self.omega_min < self.omega_max:
            raise ValueError(f"omega_min = {self.omega_min:g} rad/s: must be below omega_max = "
                             f"{self.omega_max:g} rad/s")
        params = ControllerParams(
            force_ref=self.force_ref, k_winch=self.k_winch, k_c=self.k_c, k_v=self.k_v,
            k_r=self.k_r, elevator_trim=self.elevator_trim, rudder_limit=self.rudder_limit,
            thrust_desired=self.thrust_desired, omega_min=self.omega_min,
            omega_max=self.omega_max, aftc_enabled=bool(self.aftc_enabled),
            saturation_mode=self.saturation_mode,
            literal_allocation=bool(self.literal_allocation),
            include_trim_in_moment=bool(self.include_trim_in_moment),
            literal_yaw_residual=bool(self.literal_yaw_residual),
            zero_elevator_on_recovery=bool(self.zero_elevator_on_recovery),
            frame=TractionFrame(self.l_min, self.h_min, self.radius, self.elevation,
                                bool(self.literal_rotation)),
            detector=DetectorParams(self.period, self.residual_bandwidth,
                                    self.residual_threshold, self.derivative_cutoff,
                                    self.arm_time),
            S=self.S, b=self.b, c=self.c, Jxx=self.Jxx, Jyy=self.Jyy, Jzz=self.Jzz,
            Jxz=self.Jxz, layout=RotorLayout(self.x_p, self.y_p))
        data = self.data_dir()
        aero = self.cached(("aero", self.aero_data), lambda: AeroData.load(self.aero_data, data))
        aero.check_reference(self.S, self.b, self.c)
        rp = rotor_params(self)
        tables = self.cached(("rotor", rp),
                             lambda: load_or_build(data / "rotor_tables.npz", rp))
        self.fc = FlightController(params, aero, tables)

    def _measurements(self) -> Measurements:
        return Measurements((self.x, self.y, self.z), (self.vx, self.vy, self.vz),
                            (self.p, self.q, self.r), self.airspeed, self.alpha, self.beta,
                            self.ground_force)

    def _sample(self, t: float) -> None:
        fc = self.fc
        for name in self.tunable_parameters:  # as set now (fmi2SetReal between steps)
            setattr(fc.p, name, getattr(self, name))
        cmd = fc.update(t, self._measurements())
        self.aileron_cmd, self.elevator_cmd, self.rudder_cmd = (cmd.aileron, cmd.elevator,
                                                                cmd.rudder)
        self.rotor_1_cmd, self.rotor_2_cmd, self.rotor_3_cmd, self.rotor_4_cmd = cmd.rotors
        self.reel_speed_ref = cmd.reel_speed_ref
        det = fc.detector
        self.fault_detected = 1.0 if det.flag else 0.0
        self.fault_time = det.flag_time
        self.residual_x, self.residual_y, self.residual_z = det.residual
        self.residual_norm, self.residual_filtered = det.raw, det.filtered
        self.desired_moment_x, self.desired_moment_y, self.desired_moment_z = cmd.desired_moment
        (self.rotor_moment_cmd_x, self.rotor_moment_cmd_y,
         self.rotor_moment_cmd_z) = cmd.rotor_moment
        self.saturation_case = float(cmd.saturation_case)
        g = fc.guidance
        self.pos_L, self.pos_M, self.pos_N, self.distance = g.L, g.M, g.N, g.d
        self.course_cmd, self.course, self.yaw_rate_ref = g.chi_c, g.nu, g.r_ref

    def initial_outputs(self) -> None:
        self.setup()
        self._sample(self.start_time)

    def start(self) -> None:
        self.initial_outputs()  # what initialization mode shows for the final inputs, read
        # there or not (the outputs kept their start values for a master that did not read)
        self.setup()  # fresh filters: the first doStep takes the first sample
        self._next_sample = self.start_time

    def do_step(self, current_time: float, step_size: float) -> bool:
        if step_size > self.period * (1.0 + 1e-9):
            self.log(f"communication step {step_size} s exceeds the control period "
                     f"{self.period} s", status=Fmi2Status.error)
            return False
        tol = 1e-9 * max(1.0, abs(current_time))
        if current_time + tol >= self._next_sample:
            self._sample(current_time)
            k = math.floor((current_time + tol - self.start_time) / self.period) + 1
            self._next_sample = self.start_time + k * self.period
        return True
