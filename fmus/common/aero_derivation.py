"""Derivation of the default aerodynamic data set (``data/aero_default.json``).

The paper takes its aircraft's coefficients from a reference it does not reproduce. This module
derives a complete, consistent set for an aircraft of Table 1's geometry by textbook methods; every
assumption is an argument of :class:`Airframe` and every formula cites its source. Running
``python -m fmus.common.aero_derivation`` rewrites the data file; a test checks that the committed
file is what this derivation gives. ``data/aero_default.md`` explains the choices.

Sources: Etkin & Reid, *Dynamics of Flight* (3rd ed., 1996), ch. 5-6 (E&R); Beard & McLain,
*Small Unmanned Aircraft* (2012), sec. 4.2 (B&M); Raymer, *Aircraft Design* (6th ed.), ch. 12 and
16 (R); Hoerner, *Fluid-Dynamic Drag* (1965) (H).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import parameters

DATA_FILE = Path(__file__).with_name("data") / "aero_default.json"
BODY_AXES_FILE = DATA_FILE.with_name("aero_body_axes.json")  # derive(body_axes=True)
TABLE1 = parameters.Airframe()


@dataclass(frozen=True)
class Airframe:
    """Geometry (Table 1) and the assumptions the paper does not give. Lengths in m, angles rad."""

    S: float = TABLE1.S  # wing area (Table 1)
    b: float = TABLE1.b  # span (Table 1)
    c: float = TABLE1.c  # mean chord (Table 1)
    taper: float = 0.5  # tip/root chord ratio
    a0: float = 2.0 * math.pi  # section lift slope (thin airfoil)
    e_span: float = 0.95  # span efficiency in the lift slope
    e_oswald: float = 0.80  # Oswald factor in the induced drag
    alpha_zero_lift: float = math.radians(-2.5)  # cambered sailplane section
    alpha_stall: float = math.radians(14.0)  # centre of the stall blend (CL_max 1.31 at 11.5 deg)
    stall_blend: float = 50.0  # B&M sigmoid sharpness M (1/rad)
    dihedral: float = math.radians(3.5)
    static_margin: float = 0.12  # of the mean chord
    cd0: float = 0.035  # see aero_default.md for the breakdown
    # horizontal tail
    S_h: float = 0.10
    l_h: float = 1.0  # CG to tail aerodynamic centre
    a_h: float = 4.0  # tail lift slope (aspect ratio about 4)
    eta_h: float = 0.9  # tail dynamic-pressure ratio
    tau_e: float = 0.5  # elevator effectiveness (about 30 % chord flap)
    # vertical fin
    S_v: float = 0.06
    l_v: float = 1.0
    z_v: float = 0.15  # fin aerodynamic centre above the CG
    a_v: float = 3.0
    eta_v: float = 0.9
    tau_r: float = 0.5
    sidewash: float = 0.1  # d sigma / d beta
    cy_beta_body: float = -0.06  # fuselage and VTOL booms (Datcom slender body, two booms)
    cn_beta_body: float = -0.013  # fuselage and booms, destabilising
    # ailerons (unused in the traction phase, needed for a complete set)
    aileron_inner: float = 0.6  # fraction of the semi-span
    aileron_outer: float = 1.0
    tau_a: float = 0.45
    adverse_yaw: float = -0.2  # Cn_da / (CL Cl_da), R eq. 16.40


def lift_slope_wing(a: Airframe) -> float:
    """Lifting-line lift slope a_w = a0 / (1 + a0 / (pi e AR)) (E&R eq. 2.3,5)."""
    ar = a.b**2 / a.S
    return a.a0 / (1.0 + a.a0 / (math.pi * a.e_span * ar))


def derive(a: Airframe | None = None, body_axes: bool = False) -> dict:
    """The full data set as a JSON-ready dict (coefficients per rad, rates as p b / 2V etc.).

    The wing's lateral terms are stability-axis forms; with ``body_axes`` they are turned into
    the body axes eqs (8)-(9) use (``aero_body_axes.json``). Without, they are taken as body-axis
    coefficients (``aero_default.json``, the project's default so far): a known error that
    overstates C_lr by 60 % and understates |C_np| by 45 % at trim (aero_default.md).
    """
    a = a or Airframe()
    ar = a.b**2 / a.S
    a_w = lift_slope_wing(a)
    downwash = 2.0 * a_w / (math.pi * ar)  # d eps / d alpha, elliptic wing (E&R 2.4)
    V_H = a.S_h * a.l_h / (a.S * a.c)  # tail volume
    cl_alpha = a_w + a.a_h * a.eta_h * a.S_h / a.S * (1.0 - downwash)  # E&R eq. 2.3,21
    cl0 = -a_w * a.alpha_zero_lift
    alpha_stall = a.alpha_stall
    cm_alpha = -cl_alpha * a.static_margin  # E&R eq. 2.3,27
    k_induced = 1.0 / (math.pi * a.e_oswald * ar)

    alpha = np.radians(np.arange(-180.0, 180.0 + 0.25, 0.5))
    m = a.stall_blend
    with np.errstate(over="ignore"):
        e1 = np.exp(-m * (alpha - alpha_stall))
        e2 = np.exp(m * (alpha + alpha_stall))
        sigma = (1.0 + e1 + e2) / ((1.0 + e1) * (1.0 + e2))  # B&M eq. 4.10
    sigma = np.nan_to_num(sigma, nan=1.0)
    cl_attached = cl0 + cl_alpha * alpha
    cl_plate = 2.0 * np.sign(alpha) * np.sin(alpha) ** 2 * np.cos(alpha)  # B&M eq. 4.9
    cl = (1.0 - sigma) * cl_attached + sigma * cl_plate
    cd = (1.0 - sigma) * (a.cd0 + k_induced * cl_attached**2) + sigma * (
        a.cd0 + 2.0 * np.sin(alpha) ** 2)  # flat plate beyond stall (H ch. 3)
    cm = cm_alpha * np.sin(alpha)  # Cm0 = 0 by tail incidence; bounded beyond stall

    # longitudinal control and damping (E&R 2.4, 5.6)
    cl_de = a.a_h * a.tau_e * a.eta_h * a.S_h / a.S
    cm_de = -a.a_h * a.tau_e * a.eta_h * V_H
    cl_q = 2.0 * a.eta_h * a.a_h * V_H
    cm_q = -2.0 * a.eta_h * a.a_h * V_H * a.l_h / a.c

    # lateral-directional (E&R 5.5-5.6, R 16)
    sv = a.S_v / a.S
    cy_beta_fin = -a.a_v * a.eta_v * sv * (1.0 + a.sidewash)
    cy_beta = cy_beta_fin + a.cy_beta_body
    cy_dr = a.a_v * a.tau_r * a.eta_v * sv
    cy_p = 2.0 * cy_beta_fin * a.z_v / a.b
    cy_r = -2.0 * cy_beta_fin * a.l_v / a.b
    # The wing's terms are stability-axis forms (E&R 5.5-5.6, R 16): roll and yaw about axes
    # along and across the free stream, rates p_s, r_s. Eq (9) takes body-axis coefficients of
    # body rates: with body_axes they are turned by alpha (rates_to_body, moments_to_body),
    # without they are taken as they are (the default's known error). The fin's and the
    # fuselage's terms are body-axis already (from the fin's position in the body frame).
    cl_beta_wing = -(a_w * a.dihedral / 6.0) * (1.0 + 2.0 * a.taper) / (1.0 + a.taper)
    cl_dr = cy_dr * a.z_v / a.b
    cl_p_wing = -(a_w / 12.0) * (1.0 + 3.0 * a.taper) / (1.0 + a.taper)  # strip theory
    cn_dr = -cy_dr * a.l_v / a.b
    cl_da_wing = _aileron_roll_power(a, a_w)
    cl_r_wing, cn_p_wing = cl / 4.0, -cl / 8.0  # E&R 5.6
    cn_r_wing = -0.02 * cl**2 - 0.3 * a.cd0  # R fig. 16.19 wing terms
    cn_da_wing = a.adverse_yaw * cl * cl_da_wing
    turn = alpha if body_axes else np.zeros_like(alpha)
    cl_p, cl_r, cn_p, cn_r = rates_to_body(turn, cl_p_wing, cl_r_wing, cn_p_wing, cn_r_wing)
    fin_pr = -2.0 * cy_beta_fin * (a.z_v / a.b) * (a.l_v / a.b)  # fin's C_lr and C_np
    cl_r, cn_p = cl_r + fin_pr, cn_p + fin_pr
    cn_r = cn_r + 2.0 * cy_beta_fin * (a.l_v / a.b) ** 2
    cl_beta, cn_beta = moments_to_body(turn, cl_beta_wing, 0.0)
    cl_beta = cl_beta + cy_beta_fin * a.z_v / a.b
    cn_beta = cn_beta - cy_beta_fin * a.l_v / a.b + a.cn_beta_body
    cl_da, cn_da = moments_to_body(turn, cl_da_wing, cn_da_wing)

    peak = int(np.argmax(np.where(np.abs(alpha) < 0.5, cl, -np.inf)))

    def arr(x: np.ndarray) -> list[float]:
        return [round(float(v), 6) for v in x]

    def num(x: float) -> float:
        return round(float(x), 6)

    def tab(x: np.ndarray) -> list[float] | float:  # a number where it does not vary with alpha
        return num(x[0]) if np.ptp(x) == 0.0 else arr(x)

    return {
        "format": "awes-cosim aerodynamic data 1",
        "description": "Derived for Table 1's geometry by fmus/common/aero_derivation.py"
                       + (" (wing terms turned into body axes)" if body_axes else ""),
        "provenance": "aero_default.md",
        "reference": {"S": a.S, "b": a.b, "c": a.c},
        "assumptions": {k: num(v) for k, v in asdict(a).items()},
        "summary": {
            "aspect_ratio": num(ar), "wing_lift_slope": num(a_w),
            "downwash_gradient": num(downwash),
            "tail_volume": num(V_H), "CL0": num(cl0), "CL_alpha": num(cl_alpha),
            "alpha_stall_deg": num(math.degrees(alpha_stall)), "Cm_alpha": num(cm_alpha),
            "CL_max": num(cl[peak]), "alpha_CL_max_deg": num(math.degrees(alpha[peak])),
            "k_induced": num(k_induced), "Cl_da": num(cl_da_wing),
        },
        "alpha_deg": arr(np.degrees(alpha)),
        "static": {"CL": arr(cl), "CD": arr(cd), "Cm": arr(cm)},
        "derivatives": {
            "CL_de": num(cl_de), "CL_q": num(cl_q), "Cm_de": num(cm_de), "Cm_q": num(cm_q),
            "CY_beta": num(cy_beta), "CY_dr": num(cy_dr), "CY_p": num(cy_p), "CY_r": num(cy_r),
            "Cl_beta": tab(cl_beta), "Cl_da": tab(cl_da), "Cl_dr": num(cl_dr),
            "Cl_p": tab(cl_p), "Cl_r": arr(cl_r), "Cn_beta": tab(cn_beta), "Cn_da": arr(cn_da),
            "Cn_dr": num(cn_dr), "Cn_p": arr(cn_p), "Cn_r": arr(cn_r),
        },
    }


def moments_to_body(alpha: np.ndarray, cl_s: np.ndarray | float,
                    cn_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """A roll and yaw moment coefficient pair from stability to body axes at angle of attack
    ``alpha`` (rad). Stability axes are the body axes turned by alpha about y, so body (x, z)
    components go to stability ones by R = [[cos a, sin a], [-sin a, cos a]] and back by R^T
    (E&R 4.9)."""
    c, s = np.cos(alpha), np.sin(alpha)
    return c * cl_s - s * cn_s, s * cl_s + c * cn_s


def rates_to_body(alpha: np.ndarray, lp: np.ndarray | float, lr: np.ndarray | float,
                  np_: np.ndarray | float, nr: np.ndarray | float) -> tuple[np.ndarray, ...]:
    """Rate derivatives [[C_lp, C_lr], [C_np, C_nr]] of stability rates and moments as those
    of body rates and moments: R^T D R (see :func:`moments_to_body`). Returns the body C_lp,
    C_lr, C_np, C_nr."""
    c, s = np.cos(alpha), np.sin(alpha)
    return (c * c * lp - c * s * (lr + np_) + s * s * nr,
            c * s * lp + c * c * lr - s * s * np_ - c * s * nr,
            c * s * lp - s * s * lr + c * c * np_ - c * s * nr,
            s * s * lp + c * s * (lr + np_) + c * c * nr)


def _aileron_roll_power(a: Airframe, a_w: float) -> float:
    """Strip theory Cl_da = 2 a_w tau_a / (S b) int c(y) y dy over the aileron span (R 16.4)."""
    c_root = 2.0 * a.S / (a.b * (1.0 + a.taper))
    y = np.linspace(a.aileron_inner, a.aileron_outer, 201) * a.b / 2.0
    chord = c_root * (1.0 - (1.0 - a.taper) * 2.0 * y / a.b)
    return 2.0 * a_w * a.tau_a / (a.S * a.b) * float(np.trapezoid(chord * y, y))


def write() -> None:
    """Write both derived data sets as JSON."""
    for path, body_axes in ((DATA_FILE, False), (BODY_AXES_FILE, True)):
        path.write_text(json.dumps(derive(body_axes=body_axes), indent=1) + "\n")
        print(f"wrote {path}")


if __name__ == "__main__":
    write()
