"""Aerodynamic coefficients of eqs (8)-(9) from a data file.

A data file (JSON, format ``awes-cosim aerodynamic data 1``) holds the static coefficients
CL(alpha), CD(alpha), Cm(alpha) at zero deflection and rates, and the control, damping and lateral
derivatives (per rad; rates normalised as p b / 2V, q c / 2V, r b / 2V). Each derivative is a number
or a list over ``alpha_deg``, so measured alpha-dependent tables drop in without code changes. The
default set is derived in ``aero_derivation.py``; its provenance is ``data/aero_default.md``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

DATA_DIR = Path(__file__).with_name("data")
DEFAULT_FILE = "aero_default.json"
FORMAT = "awes-cosim aerodynamic data 1"
DERIVATIVES = ("CL_de", "CL_q", "Cm_de", "Cm_q", "CY_beta", "CY_dr", "CY_p", "CY_r", "Cl_beta",
               "Cl_da", "Cl_dr", "Cl_p", "Cl_r", "Cn_beta", "Cn_da", "Cn_dr", "Cn_p", "Cn_r")
_STEP_DEG = 0.25  # resampling step of the uniform alpha grid used at run time


class AeroDataError(ValueError):
    """An aerodynamic data file that cannot be used; the message names the file and entry."""


def resolve(name: str, base: Path | None = None) -> Path:
    """Path of a data file: absolute, or relative to ``base`` (default: the bundled data)."""
    path = Path(name)
    return path if path.is_absolute() else (base or DATA_DIR) / path


class AeroData:
    """Coefficient tables on a uniform alpha grid, evaluated with scalar arithmetic."""

    def __init__(self, data: dict, source: str = "<dict>") -> None:
        self.source = source
        if data.get("format") != FORMAT:
            raise AeroDataError(f"{source}: 'format' must be '{FORMAT}'")
        try:
            alpha = np.radians(np.asarray(data["alpha_deg"], float))
            self.reference = {k: float(data["reference"][k]) for k in ("S", "b", "c")}
            static = {k: np.asarray(data["static"][k], float) for k in ("CL", "CD", "Cm")}
            deriv = {k: data["derivatives"][k] for k in DERIVATIVES}
        except KeyError as err:
            raise AeroDataError(f"{source}: missing entry {err}") from None
        if alpha.ndim != 1 or len(alpha) < 2 or np.any(np.diff(alpha) <= 0):
            raise AeroDataError(f"{source}: 'alpha_deg' must be increasing")
        self._a0 = float(alpha[0])
        self._a1 = float(alpha[-1])
        n = round((self._a1 - self._a0) / math.radians(_STEP_DEG)) + 1
        grid = np.linspace(self._a0, self._a1, n)
        self._step = float(grid[1] - grid[0])
        self._last = n - 1

        def table(name: str, values: ArrayLike) -> list[float] | float:
            arr = np.asarray(values, float)
            if arr.ndim == 0:
                return float(arr)
            if arr.shape != alpha.shape:
                raise AeroDataError(f"{source}: '{name}' has {arr.size} values for "
                                    f"{alpha.size} angles of attack")
            return np.interp(grid, alpha, arr).tolist()

        self._static = {k: table(k, v) for k, v in static.items()}
        self._deriv = {k: table(k, v) for k, v in deriv.items()}

    @classmethod
    def load(cls, name: str = DEFAULT_FILE, base: Path | None = None) -> AeroData:
        """Read a data file (absolute path, or a name in ``base``, default the bundled data)."""
        path = resolve(name, base)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            bundled = ", ".join(sorted(p.name for p in (base or DATA_DIR).glob("*.json")))
            where = "" if Path(name).is_absolute() else \
                f" (an absolute path, or one of the FMU's data files: {bundled})"
            raise AeroDataError(f"aero_data = '{name}': no such file{where}") from None
        except json.JSONDecodeError as err:
            raise AeroDataError(f"{path}: not valid JSON ({err})") from None
        return cls(data, str(path))

    def check_reference(self, S: float, b: float, c: float) -> None:
        """Raise unless the data's reference geometry is the aircraft's."""
        for key, value in (("S", S), ("b", b), ("c", c)):
            if not math.isclose(self.reference[key], value, rel_tol=1e-6):
                raise AeroDataError(f"{self.source}: reference {key} = {self.reference[key]} "
                                    f"but the aircraft has {key} = {value}")

    def _at(self, alpha: float) -> tuple[int, float]:
        x = (min(max(alpha, self._a0), self._a1) - self._a0) / self._step
        i = min(int(x), self._last - 1)
        return i, x - i

    @staticmethod
    def _value(entry: list[float] | float, i: int, f: float) -> float:
        if isinstance(entry, float):
            return entry
        return entry[i] + f * (entry[i + 1] - entry[i])

    def derivative(self, name: str, alpha: float) -> float:
        """One derivative of DERIVATIVES at angle of attack alpha (rad)."""
        i, f = self._at(alpha)
        return self._value(self._deriv[name], i, f)

    def coefficients(self, alpha: float, beta: float, p_hat: float, q_hat: float, r_hat: float,
                     d_a: float, d_e: float, d_r: float) -> tuple[float, ...]:
        """(C_D, C_Y, C_L, C_l, C_m, C_n) of eqs (8)-(9); angles in rad, rates normalised."""
        i, f = self._at(alpha)
        s, d, v = self._static, self._deriv, self._value
        c_d = v(s["CD"], i, f)
        c_y = (v(d["CY_beta"], i, f) * beta + v(d["CY_dr"], i, f) * d_r
               + v(d["CY_p"], i, f) * p_hat + v(d["CY_r"], i, f) * r_hat)
        c_l = v(s["CL"], i, f) + v(d["CL_de"], i, f) * d_e + v(d["CL_q"], i, f) * q_hat
        c_roll = (v(d["Cl_da"], i, f) * d_a + v(d["Cl_beta"], i, f) * beta
                  + v(d["Cl_dr"], i, f) * d_r + v(d["Cl_p"], i, f) * p_hat
                  + v(d["Cl_r"], i, f) * r_hat)
        c_m = v(s["Cm"], i, f) + v(d["Cm_de"], i, f) * d_e + v(d["Cm_q"], i, f) * q_hat
        c_n = (v(d["Cn_da"], i, f) * d_a + v(d["Cn_beta"], i, f) * beta
               + v(d["Cn_dr"], i, f) * d_r + v(d["Cn_p"], i, f) * p_hat
               + v(d["Cn_r"], i, f) * r_hat)
        return c_d, c_y, c_l, c_roll, c_m, c_n
