"""International Standard Atmosphere (ISO 2533): the rho(h) of section 2.

Troposphere (constant lapse rate) to 11 km, isothermal stratosphere above; below sea level the
troposphere formula is continued, so a crashing trajectory still gets a finite density.
"""

import math

RHO0 = 1.225  # kg/m3, sea-level density
T0 = 288.15  # K, sea-level temperature
LAPSE = 0.0065  # K/m, temperature lapse rate
G0 = 9.80665  # m/s2, standard gravity
R_AIR = 287.05287  # J/(kg K), specific gas constant of dry air
H_TROPOPAUSE = 11000.0  # m
_EXPONENT = G0 / (R_AIR * LAPSE) - 1.0  # 4.2559
_T11 = T0 - LAPSE * H_TROPOPAUSE
_RHO11 = RHO0 * (_T11 / T0) ** _EXPONENT


def density(h: float) -> float:
    """Air density rho(h) in kg/m3 at geopotential altitude h in m.

    rho = rho0 (1 - L h / T0)^(g0 / (R L) - 1) up to 11 km, then
    rho = rho11 exp(-g0 (h - 11 km) / (R T11)).
    """
    if h <= H_TROPOPAUSE:
        return RHO0 * (1.0 - LAPSE * max(h, -5000.0) / T0) ** _EXPONENT
    return _RHO11 * math.exp(-G0 * (h - H_TROPOPAUSE) / (R_AIR * _T11))
