"""International Standard Atmosphere (ISO 2533), troposphere: the rho(h) of section 2."""


RHO0 = 1.225  # kg/m3, sea-level density
T0 = 288.15  # K, sea-level temperature
LAPSE = 0.0065  # K/m, temperature lapse rate
G0 = 9.80665  # m/s2, standard gravity
R_AIR = 287.05287  # J/(kg K), specific gas constant of dry air
_EXPONENT = G0 / (R_AIR * LAPSE) - 1.0  # 4.2559


def density(h: float) -> float:
    """Air density rho(h) in kg/m3 at altitude h in m (ISA troposphere, valid to 11 km).

    rho = rho0 (1 - L h / T0)^(g0 / (R L) - 1). Below ground the formula is continued, so a
    crash trajectory still gets a finite density.
    """
    return RHO0 * (1.0 - LAPSE * h / T0) ** _EXPONENT
