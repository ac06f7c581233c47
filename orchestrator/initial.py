"""Initial state of the traction phase: the aircraft on the helix, tether taut.

The default parameter set starts the aircraft at the top of the circle (L = R_t, M = 0 in frame B),
flying along the circle (+M, the direction the guidance turns) at ``speed`` relative to the ground,
with ``radial`` speed away from the ground station, at angle of attack ``alpha`` and no sideslip
relative to the wind at the start, its lift pointing away from the ground station (along the
tether). The tether's initial length then follows from its initial tension (tether FMU).
"""

from __future__ import annotations

import math

import numpy as np

from fmus.common import quaternion as quat
from fmus.controller.traction import TractionFrame


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def state_on_circle(frame: TractionFrame, wind: tuple[float, float, float], speed: float = 35.0,
                    radial: float = 2.0, alpha: float = math.radians(7.0)) -> dict[str, float]:
    """Aircraft FMU parameters (initial_x ... initial_yaw) for a start at the top of the circle."""
    e_l = np.array(quat.rotate(frame.rotation, (1.0, 0.0, 0.0)))
    e_m = np.array(quat.rotate(frame.rotation, (0.0, 1.0, 0.0)))
    p = np.array(frame.origin) + frame.radius * e_l
    v = speed * e_m + radial * _unit(p)
    x_w = _unit(v - np.asarray(wind, float))
    up = _unit(p)
    z_w = -_unit(up - (up @ x_w) * x_w)  # lift (-z_w) away from the ground station
    ca, sa = math.cos(alpha), math.sin(alpha)
    x_b = ca * x_w - sa * z_w
    z_b = sa * x_w + ca * z_w
    y_b = np.cross(z_b, x_b)
    q = quat.from_matrix_columns(tuple(x_b), tuple(y_b), tuple(z_b))
    u_b = quat.rotate_inverse(q, tuple(v))
    roll, pitch, yaw = quat.to_euler(q)
    names = ("initial_x", "initial_y", "initial_z", "initial_u", "initial_v", "initial_w",
             "initial_roll", "initial_pitch", "initial_yaw")
    return dict(zip(names, (*p, *u_b, roll, pitch, yaw), strict=True))
