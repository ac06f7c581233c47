"""Vertical-axis rotors of section 2.2: eqs (1)-(5) and (7), and their lookup tables.

Sign conventions (body axes x forward, y right, z down):

* ``v_P`` is the velocity of the rotor hub relative to the air, eq (1) with the aircraft's velocity
  relative to the air (erratum 4 of findings.md: the printed W_s - (U, V, W) is the air's velocity
  relative to the aircraft and makes eqs (2)-(4) meaningless).
* Thrust T acts along -z body (upwards for level flight); the induced velocity v_i is positive when
  the rotor pushes air towards +z.
* Omega >= 0 is the spin *speed*; each rotor's spin *direction* is ``spin = +1`` for a positive
  rotation about +z body (clockwise seen from above) and -1 for counter-clockwise. The reaction
  torque of the aerodynamic torque Q on the airframe is -spin * Q about z.

R_p = 0.3841 m is used as the radius, as Table 2 labels it and eqs (2)-(5) use it (the paper's
nomenclature and eq (3)'s text call it the blade's total length, a diameter; docs/results.md says
why the paper's result needs this reading). Not in the paper, and off by default: the rotor's
rolling moment and in-plane drag in edgewise flow (:func:`edgewise_loads`); not modelled: the
reaction torque of spinning up.

The thrust and induced velocity come from equating momentum theory, eqs (2)-(3), with blade-element
theory, eq (4). Both are proportional to rho, so v_i does not depend on rho and T scales with it;
the tables still carry h as the paper's fifth input.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Sequence
    from typing import TypeAlias

    from numpy.typing import ArrayLike

    _FloatOrArray: TypeAlias = float | np.ndarray  # plain arithmetic, elementwise on arrays

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm


@dataclass(frozen=True)
class RotorParams:
    """Propeller parameters of Table 2 (SI units)."""

    radius: float = 0.3841  # R_p, m (Table 2's radius; eq (3)'s text says diameter)
    blades: int = 2  # b_p
    chord: float = 0.0823  # c_p, m
    theta0: float = math.radians(12.3056)  # root blade angle, rad
    theta1: float = math.radians(-4.6146)  # linear twist, rad
    lift_slope: float = 4.0  # a_p, 1/rad
    cd0: float = 0.03  # C_d0 of the blade airfoil
    inertia: float = 1.2201e-4  # J_P, kg m2

    @property
    def disk_area(self) -> float:
        """A_p = pi R_p^2 (m2)."""
        return math.pi * self.radius**2


def blade_element_thrust(vx: _FloatOrArray, vy: _FloatOrArray, vz: _FloatOrArray,
                         v_i: _FloatOrArray, omega: _FloatOrArray, rho: _FloatOrArray,
                         prm: RotorParams) -> _FloatOrArray:
    """Eq (4): T = rho a b c R / 4 [(v_z - v_i) Omega R + 2/3 (Omega R)^2 (th0 + 3/4 th1)
    + (v_x^2 + v_y^2)(th0 + th1/2)]."""
    k = rho * prm.lift_slope * prm.blades * prm.chord * prm.radius / 4.0
    tip = omega * prm.radius
    return k * (
        (vz - v_i) * tip
        + (2.0 / 3.0) * tip**2 * (prm.theta0 + 0.75 * prm.theta1)
        + (vx**2 + vy**2) * (prm.theta0 + 0.5 * prm.theta1)
    )


def momentum_thrust(vx: _FloatOrArray, vy: _FloatOrArray, vz: _FloatOrArray,
                    v_i: _FloatOrArray, rho: _FloatOrArray, prm: RotorParams) -> _FloatOrArray:
    """Eqs (2)-(3): T = 2 rho A_p v' v_i with v' = sqrt(v_x^2 + v_y^2 + (v_z - v_i)^2)."""
    v_eff = np.sqrt(vx**2 + vy**2 + (vz - v_i) ** 2)
    return 2.0 * rho * prm.disk_area * v_eff * v_i


def solve_rotor(vx: ArrayLike, vy: ArrayLike, vz: ArrayLike, omega: ArrayLike, rho: ArrayLike,
                prm: RotorParams, iterations: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Solve eqs (2)-(4) for (T, v_i) by bisection, elementwise over numpy arrays.

    f(v_i) = momentum - blade-element thrust tends to -inf as v_i -> -inf and to +inf as
    v_i -> +inf, so a root always exists. f is increasing for v_i >= max(v_z, 0) (net flow down
    through the disk), so where f(max(v_z, 0)) <= 0 the root there is unique and it is the normal
    working state that continues from hover; it is taken. Otherwise (windmill brake state) the root
    lies below max(v_z, 0). Several roots exist only in steep vertical descent (vortex ring state,
    where momentum theory does not hold); the normal working state is preferred there too. A
    stopped rotor (Omega = 0) gives no thrust and no induced velocity.
    """
    vx, vy, vz, omega, rho = np.broadcast_arrays(*(np.asarray(a, float) for a in
                                                   (vx, vy, vz, omega, rho)))

    def f(v: np.ndarray) -> np.ndarray:
        return (momentum_thrust(vx, vy, vz, v, rho, prm)
                - blade_element_thrust(vx, vy, vz, v, omega, rho, prm))

    bound = 10.0 * (np.abs(omega) * prm.radius + np.sqrt(vx**2 + vy**2 + vz**2)) + 10.0
    split = np.maximum(vz, 0.0)
    upper_branch = f(split) <= 0.0
    lo = np.where(upper_branch, split, -bound)
    hi = np.where(upper_branch, bound, split)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        positive = f(mid) > 0.0
        hi = np.where(positive, mid, hi)
        lo = np.where(positive, lo, mid)
    v_i = 0.5 * (lo + hi)
    thrust = momentum_thrust(vx, vy, vz, v_i, rho, prm)
    stopped = omega <= 0.0
    return np.where(stopped, 0.0, thrust), np.where(stopped, 0.0, v_i)


def rotor_torque(thrust: _FloatOrArray, v_i: _FloatOrArray, vx: _FloatOrArray,
                 vy: _FloatOrArray, vz: _FloatOrArray, omega: _FloatOrArray, rho: _FloatOrArray,
                 prm: RotorParams) -> _FloatOrArray:
    """Eq (5) for a spinning rotor (omega > 0; a stopped one has no torque):
    Q = (P_induced + P_profile) / Omega, P_induced = T (v_i - v_z),
    P_profile = rho C_d0 b c Omega R^2 / 8 [(Omega R)^2 + v_x^2 + v_y^2].
    Plain arithmetic: floats or numpy arrays."""
    p_induced = thrust * (v_i - vz)
    p_profile = (rho * prm.cd0 * prm.blades * prm.chord * omega * prm.radius**2 / 8.0
                 * ((omega * prm.radius) ** 2 + vx * vx + vy * vy))
    return (p_induced + p_profile) / omega


def edgewise_loads(vx: float, vy: float, vz: float, v_i: float, omega: float, rho: float,
                   prm: RotorParams) -> tuple[float, float]:
    """In-plane drag H (N) and hub rolling moment M (N m) of a rotor in edgewise flow; not in
    the paper (``rotor_edgewise_loads`` switches them on).

    Blade-element theory for rigid, untilted blades with the paper's uniform inflow and linear
    twist, averaged over a revolution (e.g. Johnson, Helicopter Theory, ch. 5), with
    U_T = Omega r + V sin(psi) and U_P = v_i - v_z:

        H = b rho c C_d0 Omega V R^2 / 4 + b rho a c U_P V R (th0 + th1/2) / 4
        M = b rho a c V / 2 [Omega R^3 (th0/3 + th1/4) - U_P R^2 / 4]

    V = |(v_x, v_y)| is the hub's edgewise speed relative to the air. H acts against it; M rolls
    the rotor towards its retreating side (see :meth:`RotorSet.forces`). Reverse flow on the
    retreating blade is neglected, as in eq (4).
    """
    speed = math.hypot(vx, vy)
    if omega <= 0.0 or speed == 0.0:
        return 0.0, 0.0
    R, b, c, a = prm.radius, prm.blades, prm.chord, prm.lift_slope
    u_p = v_i - vz
    drag = b * rho * c * prm.cd0 * omega * speed * R**2 / 4.0 + \
        b * rho * a * c * u_p * speed * R * (prm.theta0 + 0.5 * prm.theta1) / 4.0
    roll = b * rho * a * c * speed / 2.0 * (omega * R**3 * (prm.theta0 / 3.0 + prm.theta1 / 4.0)
                                           - u_p * R**2 / 4.0)
    return drag, roll


def gyroscopic_moment(p: float, q: float, r: float, spin: float, omega: float,
                      prm: RotorParams) -> tuple[float, float, float]:
    """Eq (7): M_G = -omega_b x (0, 0, spin J_P Omega) for a rotor spinning about body z."""
    h = spin * prm.inertia * omega
    # -(p, q, r) x (0, 0, h) = -(q h, -p h, 0)
    return (-q * h, p * h, 0.0)


@dataclass(frozen=True)
class RotorLayout:
    """Rotor positions relative to the CG and spin directions, numbered as eq (10).

    1 front-right, 2 rear-left, 3 front-left, 4 rear-right (the signs of eq (10)); diagonal pairs
    spin the same way: 1 and 2 counter-clockwise seen from above (spin -1), 3 and 4 clockwise.
    """

    x_p: float = 0.55
    y_p: float = 0.70
    spins: tuple[float, float, float, float] = (-1.0, -1.0, 1.0, 1.0)

    def positions(self) -> tuple[tuple[float, float, float], ...]:
        """Hub positions p_Pi/CG in body axes (m)."""
        x, y = self.x_p, self.y_p
        return ((x, y, 0.0), (-x, -y, 0.0), (x, -y, 0.0), (-x, y, 0.0))


def hub_velocities(v_rel: tuple[float, float, float], rates: tuple[float, float, float],
                   layout: RotorLayout) -> np.ndarray:
    """Eq (1): v_Pi = v_rel + omega x p_Pi/CG for the four hubs, as a (4, 3) array."""
    p, q, r = rates
    u, v, w = v_rel
    return np.array([(u + q * z - r * y, v + r * x - p * z, w + p * y - q * x)
                     for x, y, z in layout.positions()])


# --------------------------------------------------------------------------- lookup tables

def _axis(*parts: Iterable[float]) -> tuple[float, ...]:
    return tuple(sorted({round(float(v), 9) for part in parts for v in part}))


@dataclass(frozen=True)
class TableGrid:
    """Grid vectors of the five table inputs (SI units).

    v_Px and v_Py enter eqs (2)-(5) only squared, so their grids start at 0 and the lookup uses
    their magnitudes. Near hover the induced velocity (2-12 m/s) is comparable to the flow, so
    the grids are finer below 10 m/s; measured against a direct solve (tests/test_aircraft.py)
    the tables are within 1 % of the thrust for |T| > 10 N between 1000 and 5000 rpm.
    """

    vx: tuple[float, ...] = _axis(np.arange(0.0, 3.01, 0.5), (4, 5, 6, 7, 8, 10),
                                  np.arange(12.5, 70.01, 2.5))
    vy: tuple[float, ...] = _axis((0, 0.5, 1, 1.5, 2, 3, 4, 5, 6, 8, 10, 12.5, 15, 17.5, 20),)
    vz: tuple[float, ...] = _axis(np.arange(-30.0, 30.01, 2.0), (-1, 1, 3, 5))
    omega: tuple[float, ...] = _axis(np.linspace(0.0, 5500.0 * RPM, 67))
    h: tuple[float, ...] = (0.0, 500.0, 1000.0)

    def axes(self) -> list[np.ndarray]:
        """The five grid vectors."""
        return [np.array(g) for g in (self.vx, self.vy, self.vz, self.omega, self.h)]


class RotorTables:
    """T = f_T(v_Px, v_Py, v_Pz, Omega, h) and v_i = f_v(...) of section 2.2, multilinear.

    Lookups are vectorised over rotors: one call serves all four.
    """

    def __init__(self, grid: TableGrid, thrust: np.ndarray, induced: np.ndarray,
                 params: RotorParams) -> None:
        self.grid = grid
        self.params = params
        axes = grid.axes()
        self._axes = axes
        # float32, as stored: the lookups touch 32 scattered corners each, and a table half the
        # size stays in the processor's caches (and leaves room for the other FMUs' data)
        self.thrust = np.ascontiguousarray(thrust, dtype=np.float32)
        self.induced = np.ascontiguousarray(induced, dtype=np.float32)
        if self.thrust.shape != tuple(len(a) for a in axes):
            raise ValueError("rotor table shape does not match its grid")
        strides = np.array(self.thrust.strides) // self.thrust.itemsize
        corners = np.array(list(itertools.product((0, 1), repeat=5)))
        self._strides = strides
        self._offsets = corners @ strides
        self._corner_mask = corners.astype(bool)[None, :, :]
        self._flat = np.stack([self.thrust.ravel(), self.induced.ravel()], axis=1)
        for table in (self.thrust, self.induced, self._flat):  # shared by instances: read-only
            table.flags.writeable = False
        # Interval search on the non-uniform axes without a search per axis: each axis gets a
        # uniform "cell -> interval" table with cells half as wide as its narrowest interval, so
        # a cell holds at most one grid node and one comparison corrects the guess.
        self._lo = np.array([a[0] for a in axes])
        self._hi = np.array([a[-1] for a in axes])
        cell = np.array([np.diff(a).min() / 2.0 for a in axes])
        self._inv_cell = 1.0 / cell
        guesses, knots, inv_dx, cell_offsets, knot_offsets = [], [], [], [], []
        n_cells = n_knots = 0
        for a, w in zip(axes, cell, strict=True):
            count = int(np.ceil((a[-1] - a[0]) / w)) + 2
            guesses.append(np.clip(np.searchsorted(a, a[0] + np.arange(count) * w,
                                                   side="right") - 1, 0, len(a) - 2))
            knots.append(np.append(a, a[-1] + 1.0))
            inv_dx.append(np.append(1.0 / np.diff(a), (0.0, 0.0)))
            cell_offsets.append(n_cells)
            knot_offsets.append(n_knots)
            n_cells += count
            n_knots += len(a) + 1
        self._guess = np.concatenate(guesses)
        self._knots = np.concatenate(knots)
        self._inv_dx = np.concatenate(inv_dx)
        self._cell_offset = np.array(cell_offsets)
        self._knot_offset = np.array(knot_offsets)
        self._last_cell = np.array([len(g) - 1 for g in guesses])
        self._last = np.array([len(a) - 2 for a in axes])

    def lookup(self, v_p: np.ndarray, omega: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(T, v_i) for hub velocities v_p (n, 3), speeds omega (n,), altitude h."""
        n = len(omega)
        q = np.empty((n, 5))
        q[:, 0] = np.abs(v_p[:, 0])
        q[:, 1] = np.abs(v_p[:, 1])
        q[:, 2] = v_p[:, 2]
        q[:, 3] = omega
        q[:, 4] = h
        q = np.minimum(np.maximum(q, self._lo), self._hi)
        cells = np.minimum(((q - self._lo) * self._inv_cell).astype(np.intp), self._last_cell)
        i = self._guess[cells + self._cell_offset]
        i = np.minimum(i + (q >= self._knots[i + self._knot_offset + 1]), self._last)
        j = i + self._knot_offset
        frac = (q - self._knots[j]) * self._inv_dx[j]
        weights = np.where(self._corner_mask, frac[:, None, :], 1.0 - frac[:, None, :]).prod(
            axis=2)
        values = self._flat[(i @ self._strides)[:, None] + self._offsets[None, :]]  # (n, 32, 2)
        out = (weights[:, None, :] @ values.astype(float))[:, 0, :]
        return out[:, 0], out[:, 1]

    def save(self, path: Path) -> None:
        """Write the tables and the parameters they were solved for to an .npz file."""
        np.savez_compressed(
            path, thrust=self.thrust.astype(np.float32), induced=self.induced.astype(np.float32),
            **{f"axis_{k}": np.array(getattr(self.grid, k)) for k in _AXES},
            params=np.array([asdict(self.params)[k] for k in _PARAM_KEYS]))

    @classmethod
    def load(cls, path: Path) -> RotorTables:
        """Read tables written by :meth:`save`."""
        with np.load(path) as data:
            grid = TableGrid(**{k: tuple(float(v) for v in data[f"axis_{k}"]) for k in _AXES})
            values = dict(zip(_PARAM_KEYS, (float(v) for v in data["params"]), strict=True))
            values["blades"] = int(values["blades"])
            return cls(grid, data["thrust"], data["induced"], RotorParams(**values))


_AXES = ("vx", "vy", "vz", "omega", "h")
_PARAM_KEYS = ("radius", "blades", "chord", "theta0", "theta1", "lift_slope", "cd0", "inertia")


def build_tables(params: RotorParams, grid: TableGrid | None = None) -> RotorTables:
    """Solve eqs (2)-(4) on every grid node (vectorised bisection, about a second)."""
    from .atmosphere import density

    grid = grid or TableGrid()
    vx, vy, vz, om, h = np.meshgrid(*grid.axes(), indexing="ij")
    rho = np.vectorize(density)(h)
    thrust, induced = solve_rotor(vx, vy, vz, om, rho, params)
    return RotorTables(grid, thrust, induced, params)


def same_params(a: RotorParams, b: RotorParams, rtol: float = 1e-6) -> bool:
    """True when two parameter sets give the same tables (float32 storage tolerance)."""
    da, db = asdict(a), asdict(b)
    return all(math.isclose(da[k], db[k], rel_tol=rtol, abs_tol=1e-12) for k in _PARAM_KEYS)


_LOADED: dict[tuple, RotorTables] = {}  # tables of this process, newest last (read-only)
_KEEP = 4


def _remember(key: tuple, make: Callable[[], RotorTables]) -> RotorTables:
    if key not in _LOADED:
        _LOADED[key] = make()
        while len(_LOADED) > _KEEP:
            del _LOADED[next(iter(_LOADED))]
    return _LOADED[key]


def load_or_build(path: Path, params: RotorParams) -> RotorTables:
    """Tables for ``params``: the bundled file when it was solved for them, else solved now.

    Kept per process (by file identity, or by parameters when solved), so the runs after the
    first in a worker process skip the 0.2 s of reading the file (or the seconds of solving);
    nothing writes to a table after it is made.
    """
    if path.exists():
        st = path.stat()
        tables = _remember(("file", str(path.resolve()), st.st_mtime_ns, st.st_size),
                           lambda: RotorTables.load(path))
        if same_params(tables.params, params):
            return tables
    key = ("solved", *(round(asdict(params)[k], 12) for k in _PARAM_KEYS))
    return _remember(key, lambda: build_tables(params))


class RotorSet:
    """The four rotors of one aircraft: tables, layout and eqs (1), (5), (7), (10)."""

    def __init__(self, tables: RotorTables, layout: RotorLayout, edgewise: bool = False) -> None:
        self.tables = tables
        self.params = tables.params
        self.layout = layout
        self.edgewise = edgewise  # add :func:`edgewise_loads` (not in the paper)

    def forces(self, v_rel: tuple[float, float, float], rates: tuple[float, float, float],
               omegas: Sequence[float], h: float, rho: float
               ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, float, float],
                          tuple[float, float]]:
        """Thrusts T_i (N), torques Q_i (N m), the total moment eq (10) + eq (7) (N m) and the
        in-plane force (N, body x and y; zero unless ``edgewise``).

        v_rel is the aircraft's velocity relative to the air in body axes, rates (p, q, r).
        Returns (T, Q, (Mx, My, Mz), (Fx, Fy)) with T and Q as tuples of floats. With
        ``edgewise`` each rotor adds -H along its hub's edgewise velocity e (at the hub: r x F
        about the CG) and the hub moment spin M e: the advancing blade, on the side where the
        blades move along e, lifts more. Scalar arithmetic after the table lookup: numpy's
        per-call cost outweighs four rotors' worth of work.
        """
        v_p = hub_velocities(v_rel, rates, self.layout)
        t_tab, vi_tab = self.tables.lookup(v_p, np.asarray(omegas, float), h)
        prm = self.params
        thrust, torque = [], []
        for om, t, v_i, (vx, vy, vz) in zip(omegas, t_tab.tolist(), vi_tab.tolist(),
                                           v_p.tolist(), strict=True):
            # a stopped rotor gives neither thrust nor torque (the paper's traction flight).
            # Below the tables' first speed (8.7 rad/s) T and v_i are interpolated towards the
            # stopped node's T = v_i = 0, so eq (5)'s P / Omega stays finite there (about
            # -14 N m at 40 m/s, alpha 8 deg). Eqs (2)-(4) themselves keep T finite as
            # Omega -> 0+ in edgewise flow (eq (4)'s edgewise term has no Omega), and P / Omega
            # grows as 1 / Omega. The rotors run at 0 or from Omega_min (105 rad/s) on, so only
            # the first RK4 stage of a spin-up can fall in that range
            spinning = om > 0.0
            thrust.append(t if spinning else 0.0)
            torque.append(rotor_torque(t, v_i, vx, vy, vz, om, rho, prm) if spinning else 0.0)
        t1, t2, t3, t4 = thrust
        y_p, x_p = self.layout.y_p, self.layout.x_p
        mx = y_p * (t3 + t2 - t1 - t4)
        my = x_p * (t1 + t3 - t2 - t4)
        mz = 0.0
        for s, qi in zip(self.layout.spins, torque, strict=True):
            mz -= s * qi
        for s, o in zip(self.layout.spins, omegas, strict=True):
            gx, gy, _ = gyroscopic_moment(*rates, s, float(o), prm)
            mx += gx
            my += gy
        fx = fy = 0.0
        if self.edgewise:
            for s, om, v_i, (vx, vy, vz), (x, y, _) in zip(
                    self.layout.spins, omegas, vi_tab.tolist(), v_p.tolist(),
                    self.layout.positions(), strict=True):
                drag, roll = edgewise_loads(vx, vy, vz, v_i, om, rho, prm)
                if drag == 0.0 and roll == 0.0:
                    continue
                speed = math.hypot(vx, vy)  # > 0: edgewise_loads is zero without it
                ex, ey = vx / speed, vy / speed
                fx -= drag * ex
                fy -= drag * ey
                mx += s * roll * ex
                my += s * roll * ey
                mz += x * (-drag * ey) - y * (-drag * ex)  # r x F, hubs in the CG's plane
        return tuple(thrust), tuple(torque), (mx, my, mz), (fx, fy)
