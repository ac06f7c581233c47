"""Parameters that the aircraft FMU and the controller FMU both declare.

The controller carries its own copy of the airframe and rotor data, as a flight computer does; the
system structure binds one parameter set (ssp/parameters/airframe.ssv) to both, so they agree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from .aero import DEFAULT_FILE
from .rotor import RotorLayout, RotorParams

if TYPE_CHECKING:
    from .fmu_base import AwesSlave


@dataclass(frozen=True)
class Airframe:
    """Table 1 airframe values (SI)."""

    mass: float = 4.778
    S: float = 0.76
    b: float = 3.7
    c: float = 0.22
    Jxx: float = 1.74
    Jyy: float = 0.28
    Jzz: float = 1.83
    Jxz: float = -0.02


def declare_airframe_parameters(slave: AwesSlave) -> None:
    """Wing geometry, inertia (Table 1) and the aerodynamic data file."""
    d = Airframe()
    par = slave.declare
    par("aero_data", "parameter", DEFAULT_FILE, description=(
        "Aerodynamic data file: a name in the FMU's data folder or an absolute path"))
    par("S", "parameter", d.S, "m2", "Wing area S (Table 1)", positive=True)
    par("b", "parameter", d.b, "m", "Wing span b (Table 1)", positive=True)
    par("c", "parameter", d.c, "m", "Mean aerodynamic chord c-bar (Table 1)", positive=True)
    par("Jxx", "parameter", d.Jxx, "kg.m2", "Moment of inertia about x (Table 1)", positive=True)
    par("Jyy", "parameter", d.Jyy, "kg.m2", "Moment of inertia about y (Table 1)", positive=True)
    par("Jzz", "parameter", d.Jzz, "kg.m2", "Moment of inertia about z (Table 1)", positive=True)
    par("Jxz", "parameter", d.Jxz, "kg.m2", "Product of inertia J_xz (Table 1)")


def declare_rotor_parameters(slave: AwesSlave) -> None:
    """Table 2 propeller parameters and the rotor layout."""
    d, lay = RotorParams(), RotorLayout()
    par = slave.declare
    par("rotor_radius", "parameter", d.radius, "m", "Propeller radius R_p (Table 2)", positive=True)
    par("rotor_blades", "parameter", d.blades, description="Blades per propeller b_p (Table 2)",
        minimum=1)
    par("rotor_chord", "parameter", d.chord, "m", "Blade effective chord c_p (Table 2)",
        positive=True)
    par("rotor_theta0", "parameter", d.theta0, "rad", "Blade root angle theta_0 (Table 2)")
    par("rotor_theta1", "parameter", d.theta1, "rad", "Blade linear twist theta_1 (Table 2)")
    par("rotor_lift_slope", "parameter", d.lift_slope, "1",
        "Blade airfoil lift slope a_p (Table 2)", positive=True)
    par("rotor_cd0", "parameter", d.cd0, "1", "Blade airfoil zero-lift drag C_d0 (Table 2)",
        minimum=0.0)
    par("rotor_inertia", "parameter", d.inertia, "kg.m2",
        "Rotor inertia about its axis J_P (Table 2)", minimum=0.0)
    par("x_p", "parameter", lay.x_p, "m", "Longitudinal distance of the rotors from the CG",
        positive=True)
    par("y_p", "parameter", lay.y_p, "m", "Lateral distance of the rotors from the CG",
        positive=True)


def rotor_params(slave: AwesSlave) -> RotorParams:
    """RotorParams from the parameters declared by :func:`declare_rotor_parameters`."""
    return RotorParams(slave.rotor_radius, int(slave.rotor_blades), slave.rotor_chord,
                       slave.rotor_theta0, slave.rotor_theta1, slave.rotor_lift_slope,
                       slave.rotor_cd0, slave.rotor_inertia)
