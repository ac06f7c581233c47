"""Tether FMU: lumped masses between the ground station and the aircraft (see model.py)."""

from __future__ import annotations

import numpy as np
from pythonfmu.enums import Fmi2Status

from ..common.atmosphere import density
from ..common.fmu_base import AwesSlave
from .model import TetherModel, TetherParams, rest_length_for_tension

MIN_LENGTH = 1.0  # m: shorter, the segments' stiffness (N_t+1) EA / l_t has no meaning
SHAPE_POINTS = 10  # tether positions published for plots, whatever n_nodes is
_SHAPE_NAMES = [f"node_{i}_{axis}" for i in range(1, SHAPE_POINTS + 1) for axis in "xyz"]


class Tether(AwesSlave):
    """Section 2.1 tether; the aircraft end follows the aircraft's position and velocity."""

    description = "Tether: lumped-mass, N_t nodes, spring-damper segments taut-only, drag"

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        d = TetherParams()
        par = self.declare
        par("n_nodes", "parameter", d.n_nodes, description="Number of lumped-mass nodes N_t",
            minimum=1)
        par("breaking_load", "parameter", d.breaking_load, "N", "Breaking load F_bar",
            positive=True)
        par("breaking_strain", "parameter", d.breaking_strain, "1",
            "Elongation eps_bar at the breaking load", positive=True)
        par("diameter", "parameter", d.diameter, "m", "Tether diameter", minimum=0.0)
        par("mass_per_length", "parameter", d.mass_per_length, "kg/m", "Mass per unit length",
            positive=True)
        par("drag_coefficient", "parameter", d.drag_coefficient, "1",
            "Drag coefficient of the tether in normal flow", minimum=0.0)
        par("damping", "parameter", d.damping, "N.s/m",
            "Total damping c_t (each segment (N_t + 1) c_t)", minimum=0.0)
        par("g", "parameter", d.g, "m/s2", "Gravitational acceleration", minimum=0.0)
        par("drag_enabled", "parameter", True, description="Aerodynamic drag on the segments")
        par("extrapolate_end", "parameter", True,
            description="Move the aircraft end with its velocity within a step "
                        "(false: hold it, zero-order hold)")
        par("substeps", "parameter", 1, description="ROS2 sub-steps per communication step",
            minimum=1)
        par("average_force", "parameter", False,
            description="Publish the mean force on the aircraft over the step (the impulse the "
                        "tether gave it) instead of its value at the end of the step; wants "
                        "sub-steps of 2.5 ms or less")
        par("initial_tension", "parameter", 700.0, "N",
            "Tension of the straight initial tether; sets the initial length", positive=True)
        for axis, value in zip("xyz", (180.0, 0.0, -100.0), strict=True):
            par(f"aircraft_{axis}", "input", value, "m",
                f"Aircraft position {axis.upper()}, frame A")
        for axis in "xyz":
            par(f"aircraft_v{axis}", "input", 0.0, "m/s",
                f"Aircraft velocity {axis.upper()}, frame A")
        for axis in "xyz":
            par(f"wind_{axis}", "input", 0.0, "m/s", f"Wind {axis.upper()}, frame A")
        par("reel_speed", "input", 0.0, "m/s", "Reel-out speed v_t from the winch")
        par("reeled_out", "input", 0.0, "m", "Length paid out by the winch since the start")
        for axis in "xyz":
            par(f"force_{axis}", "output", 0.0, "N",
                f"Force F_t on the aircraft, {axis.upper()} in frame A")
        for axis in "xyz":
            par(f"ground_force_{axis}", "output", 0.0, "N",
                f"Force F_tGS on the winch, {axis.upper()} in frame A")
        par("ground_force", "output", 0.0, "N", "|F_tGS|, measured at the ground station")
        par("aircraft_force", "output", 0.0, "N", "|F_t|")
        par("length", "output", 0.0, "m", "Unstretched tether length l_t")
        par("initial_length", "output", 0.0, "m", "Unstretched length at the start")
        par("energy", "output", 0.0, "J", "Kinetic + gravitational (ground datum) + elastic "
            "energy of the tether")
        for i in range(1, SHAPE_POINTS + 1):
            for axis in "xyz":
                par(f"node_{i}_{axis}", "output", 0.0, "m",
                    f"Tether point {i} of {SHAPE_POINTS}, {axis.upper()} (node {i} when n_nodes "
                    f"is {SHAPE_POINTS}, else interpolated along the chain)")
        self.model: TetherModel | None = None
        self.length0 = 0.0

    def _params(self) -> TetherParams:
        return TetherParams(
            n_nodes=int(self.n_nodes), breaking_load=self.breaking_load,
            breaking_strain=self.breaking_strain, diameter=self.diameter,
            mass_per_length=self.mass_per_length, drag_coefficient=self.drag_coefficient,
            damping=self.damping, g=self.g, drag_enabled=bool(self.drag_enabled),
            extrapolate_end=bool(self.extrapolate_end))

    def _end(self) -> tuple[np.ndarray, np.ndarray]:
        end = np.array([self.aircraft_x, self.aircraft_y, self.aircraft_z])
        vel = np.array([self.aircraft_vx, self.aircraft_vy, self.aircraft_vz])
        return end, vel

    def setup(self) -> None:
        params = self._params()
        self.model = TetherModel(params)

    def _place(self) -> None:
        end, vel = self._end()
        if np.linalg.norm(end) < 1.0:
            raise ValueError(f"tether: the aircraft end {end.tolist()} m is at the ground "
                             "station; set the aircraft_x/y/z inputs")
        self.model.straight(end, vel)
        self.length0 = rest_length_for_tension(float(np.linalg.norm(end)), self.initial_tension,
                                               self.model.p)

    def initial_outputs(self) -> None:
        self._place()
        self._publish(0.0)

    def start(self) -> None:
        self._place()
        self._publish(0.0)

    def _publish(self, lead: float) -> None:
        """Outputs for the current nodes, the aircraft end advanced by ``lead`` seconds."""
        end, vel = self._end()
        if self.model.p.extrapolate_end:
            end = end + lead * vel
        wind = np.array([self.wind_x, self.wind_y, self.wind_z])
        self.length = self.length0 + self.reeled_out + lead * self.reel_speed
        model = self.model
        _, fa, fw, _, _, lengths = model.segment_forces(model.pos, model.vel, end, vel,
                                                        self.length, self.reel_speed, wind,
                                                        density(-end[2]))
        self.force_x, self.force_y, self.force_z = (float(v) for v in fa)
        self.ground_force_x, self.ground_force_y, self.ground_force_z = (float(v) for v in fw)
        self.ground_force = float(np.linalg.norm(fw))
        self.aircraft_force = float(np.linalg.norm(fa))
        self.initial_length = self.length0
        self.energy = model.energy(end, self.length, lengths)
        self._publish_shape(end)

    def _publish_shape(self, end: np.ndarray) -> None:
        n = self.model.p.n_nodes + 1  # segments
        if n == SHAPE_POINTS + 1:  # the points are the nodes
            self.__dict__.update(zip(_SHAPE_NAMES, self.model.pos.ravel().tolist(), strict=True))
            return
        if getattr(self, "_shape_n", None) != n:
            s = np.arange(1, SHAPE_POINTS + 1) * n / (SHAPE_POINTS + 1)
            self._shape_j = np.minimum(s.astype(int), n - 1)
            self._shape_f = (s - self._shape_j)[:, None]
            self._shape_n = n
        chain = np.empty((n + 1, 3))
        chain[0] = 0.0
        chain[1:-1] = self.model.pos
        chain[-1] = end
        j = self._shape_j
        points = chain[j] + self._shape_f * (chain[j + 1] - chain[j])
        self.__dict__.update(zip(_SHAPE_NAMES, points.ravel().tolist(), strict=True))

    def do_step(self, current_time: float, step_size: float) -> bool:
        end, vel = self._end()
        wind = np.array([self.wind_x, self.wind_y, self.wind_z])
        length = self.length0 + self.reeled_out
        shortest = min(length, length + self.reel_speed * step_size)  # over the step
        if not shortest >= MIN_LENGTH:  # NaN too
            self.log(f"tether length {shortest:.3g} m at t = "
                     f"{current_time + step_size:.3f} s: reeled in below {MIN_LENGTH:g} m, "
                     "where the lumped-mass tether has no meaning", status=Fmi2Status.error)
            return False
        mean = self.model.step(step_size, end, vel, length, self.reel_speed, wind,
                               density(-end[2]), max(1, int(self.substeps)),
                               mean_force=bool(self.average_force))
        self._publish(step_size)
        if mean is not None:  # what the aircraft holds over its step (the tether steps first)
            self.force_x, self.force_y, self.force_z = (float(v) for v in mean)
            self.aircraft_force = float(np.linalg.norm(mean))
        return True
