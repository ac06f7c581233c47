"""Lumped-mass tether of section 2.1.

N_t nodes between the ground station (origin of frame A, fixed) and the aircraft (its position
and velocity are inputs) make N_t + 1 segments. Each segment is a linear damper in parallel with a
spring that only pulls when taut, with K_t = F_bar / (eps_bar l_t) and K_t,e = (N_t + 1) K_t; the
damping c_t is treated the same way, c_t,e = (N_t + 1) c_t, so the chain's total stiffness and
damping do not depend on N_t. Each segment carries the aerodynamic drag of the wind component
normal to it and its weight, lumped half into each end; the aircraft's and the winch's halves go
into F_t and F_tGS.

Integration: the segment stiffness (~8 kN/m) against node masses of ~50 g puts the axial modes near
500 rad/s and the damping at c_e / m ~ 6000 1/s, far beyond explicit schemes at a 10 ms step. The
model uses ROS2, the two-stage L-stable Rosenbrock (W-)method of Verwer et al. (SIAM J. Sci.
Comput. 20, 1999), with the spring-damper Jacobian (axial plus geometric stiffness): second order
for any Jacobian approximation, stiff modes damped rather than amplified, two linear solves per
sub-step and no Newton iterations. Within a communication step the aircraft end moves along
p_k + v_k (t - t_n) and the rest length along l_t + v_t (t - t_n).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GAMMA = 1.0 + 1.0 / math.sqrt(2.0)  # ROS2 parameter (L-stable)


@dataclass
class TetherParams:
    """Tether properties (SI). Defaults: 2 mm Dyneema SK75 braid, see tether.md."""

    n_nodes: int = 10
    breaking_load: float = 4000.0  # F_bar, N
    breaking_strain: float = 0.03  # eps_bar
    diameter: float = 0.002  # m
    mass_per_length: float = 0.0031  # kg/m
    drag_coefficient: float = 1.0  # normal-flow cylinder, Re ~ 4e3
    damping: float = 30.0  # c_t, N s/m, whole tether
    g: float = 9.80665
    drag_enabled: bool = True
    extrapolate_end: bool = True  # move the aircraft end with its velocity within a step

    @property
    def axial_stiffness(self) -> float:
        """EA = F_bar / eps_bar (N)."""
        return self.breaking_load / self.breaking_strain


def rest_length_for_tension(chord: float, tension: float, p: TetherParams) -> float:
    """Unstretched length that a straight tether of the given chord needs to pull with tension."""
    return chord / (1.0 + tension / p.axial_stiffness)


class TetherModel:
    """Node positions and velocities (N_t, 3) and one ROS2 step of their dynamics."""

    def __init__(self, params: TetherParams) -> None:
        self.p = params
        n = params.n_nodes
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self._eye3 = np.eye(3)
        # flat positions of the 3x3 blocks (i, i), (i, i+1), (i+1, i) in a 3N x 3N matrix
        block = np.arange(3)[:, None] * 3 * n + np.arange(3)[None, :]
        nodes = np.arange(n)
        self._blocks_diag = (nodes[:, None, None] * (9 * n + 3) + block).ravel()
        self._blocks_up = (nodes[:-1, None, None] * (9 * n + 3) + 3 + block).ravel()
        self._blocks_low = (nodes[:-1, None, None] * (9 * n + 3) + 9 * n + block).ravel()

    # ----------------------------------------------------------------- state set-up
    def straight(self, end: np.ndarray, end_velocity: np.ndarray) -> None:
        """Nodes evenly on the chord from the origin to ``end``, velocities linear along it."""
        n = self.p.n_nodes
        s = (np.arange(1, n + 1) / (n + 1))[:, None]
        self.pos = s * np.asarray(end, float)[None, :]
        self.vel = s * np.asarray(end_velocity, float)[None, :]

    # ----------------------------------------------------------------- physics
    def segment_forces(self, pos: np.ndarray, vel: np.ndarray, end: np.ndarray,
                       end_vel: np.ndarray, length: float, length_rate: float,
                       wind: np.ndarray, rho: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                  np.ndarray]:
        """Net force on each node and the end forces.

        Returns (F_nodes (N,3), F_aircraft (3,), F_winch (3,), tension (N+1,), unit vectors
        (N+1,3), segment lengths (N+1,)). F_aircraft acts on the aircraft, F_winch on the winch.
        """
        p = self.p
        seg = p.n_nodes + 1
        P = np.empty((seg + 1, 3))
        Vv = np.empty((seg + 1, 3))
        P[0] = 0.0
        Vv[0] = 0.0
        P[1:-1] = pos
        Vv[1:-1] = vel
        P[-1] = end
        Vv[-1] = end_vel
        d = P[1:] - P[:-1]
        dv = Vv[1:] - Vv[:-1]
        L = np.sqrt((d * d).sum(axis=1))
        e = d / np.maximum(L, 1e-12)[:, None]
        rest = length / seg
        k = seg * p.axial_stiffness / length  # K_t,e = (N+1) F_bar / (eps_bar l_t)
        c = seg * p.damping
        stretch_rate = (e * dv).sum(axis=1) - length_rate / seg
        tension = np.where(L > rest, k * (L - rest) + c * stretch_rate, 0.0)
        tension = np.maximum(tension, 0.0)
        f_seg = tension[:, None] * e  # pulls node j towards j+1 and j+1 towards j

        mass_seg = p.mass_per_length * rest
        half = np.zeros((seg, 3))
        half[:, 2] = 0.5 * mass_seg * p.g
        if p.drag_enabled:
            v_app = 0.5 * (Vv[1:] + Vv[:-1]) - wind[None, :]
            v_n = v_app - (v_app * e).sum(axis=1)[:, None] * e
            speed = np.sqrt((v_n * v_n).sum(axis=1))
            half -= (0.25 * rho * p.drag_coefficient * p.diameter * L * speed)[:, None] * v_n
        nodes = f_seg[1:] - f_seg[:-1] + half[1:] + half[:-1]
        f_aircraft = -f_seg[-1] + half[-1]
        f_winch = f_seg[0] + half[0]
        return nodes, f_aircraft, f_winch, tension, e, L

    def _jacobians(self, tension: np.ndarray, e: np.ndarray, L: np.ndarray,
                   length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Block-tridiagonal dF/dx and dF/dv (3N x 3N) and dF_N/dp_end (3 x 3).

        Every segment contributes its axial stiffness k e e^T and damping c e e^T, slack or not,
        plus the geometric stiffness (T/L)(I - e e^T) where it pulls. Counting slack segments
        as taut is a deliberate W-method choice (ROS2 keeps second order with any matrix): the
        matrix is formed once per communication step, and a segment that snaps taut during the
        step must already be treated implicitly, or its 10^4 N/m spring blows the step up.
        """
        p = self.p
        n = p.n_nodes
        k = (n + 1) * p.axial_stiffness / length
        c = (n + 1) * p.damping
        eet = e[:, :, None] * e[:, None, :]
        kb = k * eet + (tension / np.maximum(L, 1e-12))[:, None, None] * (self._eye3 - eet)
        cb = c * eet
        K = np.zeros(9 * n * n)
        C = np.zeros(9 * n * n)
        K[self._blocks_diag] = -(kb[:-1] + kb[1:]).ravel()
        C[self._blocks_diag] = -(cb[:-1] + cb[1:]).ravel()
        if n > 1:
            off_k, off_c = kb[1:-1].ravel(), cb[1:-1].ravel()
            K[self._blocks_up] = off_k
            K[self._blocks_low] = off_k
            C[self._blocks_up] = off_c
            C[self._blocks_low] = off_c
        return K.reshape(3 * n, 3 * n), C.reshape(3 * n, 3 * n), kb[-1]

    def node_mass(self, length: float) -> float:
        """Mass of each node: one segment's worth of tether (kg)."""
        return self.p.mass_per_length * length / (self.p.n_nodes + 1)

    def forcing_rate(self, tension: np.ndarray, e: np.ndarray, L: np.ndarray, length: float,
                     length_rate: float, K_end: np.ndarray,
                     end_vel: np.ndarray) -> np.ndarray:
        """dF/dt (3N,) at fixed node states: the changing rest length (dT/dl_t l_t_dot along
        each taut segment) and the moving aircraft end (K_end v_end on the last node).
        Rosenbrock methods need it on stiff problems with time-dependent forcing, or they lose
        an order (a stiff tether lags a moving end by O(h v) instead of O(h^2)). The weight's
        and the damper's dependence on them is left out (a W-method approximation)."""
        taut = (L > length / (self.p.n_nodes + 1)) & (tension > 0.0)
        dT = np.where(taut, -self.p.axial_stiffness * (self.p.n_nodes + 1) * L / length**2, 0.0)
        df_seg = (dT * length_rate)[:, None] * e
        F_t = df_seg[1:] - df_seg[:-1]
        if taut[-1]:  # a slack end segment transmits nothing, whatever the end does
            F_t[-1] += K_end @ end_vel
        return F_t.reshape(-1)

    def step(self, h: float, end: np.ndarray, end_vel: np.ndarray, length: float,
             length_rate: float, wind: np.ndarray, rho: float, substeps: int,
             mean_force: bool = False) -> np.ndarray | None:
        """Advance the nodes over a communication step h (aircraft end and length move linearly).

        With ``mean_force``, returns the mean force on the aircraft over the step (N, frame A):
        the impulse the aircraft end gave the nodes, from their momentum balance (the nodes'
        momentum gain under m(l) dv/dt = F, less the impulse of the other forces on them,
        trapezoid over the sub-steps: ground segment, weight, drag). The force at the end of the
        step is not that mean: every communication point's jump of the end velocity (a h) sets
        off a transient in the stiff, heavily damped end segments that is over before the step
        ends, so the end value misses part of the impulse (docs/results.md, convergence).

        The Jacobian and the ROS2 iteration matrix are formed once per call and reused by every
        sub-step: ROS2 keeps its order with any Jacobian approximation (a W-method), and over
        10 ms the tether's geometry changes by a fraction of a percent.
        """
        dt = h / substeps
        end = np.asarray(end, float)
        end_vel = np.asarray(end_vel, float)
        move = 1.0 if self.p.extrapolate_end else 0.0
        gh = GAMMA * dt
        m = self.node_mass(length)
        F, fa, _, tension, e, L = self.segment_forces(self.pos, self.vel, end, end_vel, length,
                                                      length_rate, wind, rho)
        others: list[np.ndarray] = []  # mean_force: the other forces at the sub-step points
        gain = np.zeros(3) if mean_force else None  # and the nodes' momentum gain
        K, C, K_end = self._jacobians(tension, e, L, length)
        A_inv = np.linalg.inv(m * np.eye(3 * self.p.n_nodes) - gh * C - gh * gh * K)
        F_t = self.forcing_rate(tension, e, L, length, length_rate, K_end, move * end_vel)
        for s in range(substeps):
            t0 = s * dt
            l0 = length + t0 * length_rate
            l1 = l0 + dt * length_rate
            x, v = self.pos, self.vel
            if s:
                F, fa, *_ = self.segment_forces(x, v, end + move * t0 * end_vel, end_vel, l0,
                                                length_rate, wind, rho)
            if mean_force:
                others.append(F.sum(axis=0) + fa)  # on the nodes, but the aircraft end's
            vflat = v.reshape(-1)
            k1v = A_inv @ (F.reshape(-1) + gh * (K @ vflat) + gh * F_t)
            k1x = vflat + gh * k1v
            x2 = x + dt * k1x.reshape(-1, 3)
            v2 = v + dt * k1v.reshape(-1, 3)
            F2, *_ = self.segment_forces(x2, v2, end + move * (t0 + dt) * end_vel, end_vel, l1,
                                         length_rate, wind, rho)
            rx = v2.reshape(-1) - 2.0 * k1x
            rv = F2.reshape(-1) / self.node_mass(l1) - 2.0 * k1v
            k2v = A_inv @ (m * rv + gh * (K @ rx) - gh * F_t)
            k2x = rx + gh * k2v
            self.pos = x + dt * (1.5 * k1x + 0.5 * k2x).reshape(-1, 3)
            self.vel = v + dt * (1.5 * k1v + 0.5 * k2v).reshape(-1, 3)
            if mean_force:
                gain += 0.5 * (self.node_mass(l0) + self.node_mass(l1)) * (self.vel - v).sum(0)
        if not mean_force:
            return None
        F, fa, *_ = self.segment_forces(self.pos, self.vel, end + move * h * end_vel, end_vel,
                                        length + h * length_rate, length_rate, wind, rho)
        others.append(F.sum(axis=0) + fa)
        impulse = dt * (np.sum(others, axis=0) - 0.5 * (others[0] + others[-1]))
        return (impulse - gain) / h

    def end_forces(self, end: np.ndarray, end_vel: np.ndarray, length: float,
                   length_rate: float, wind: np.ndarray,
                   rho: float) -> tuple[np.ndarray, np.ndarray]:
        """(F_aircraft, F_winch) at the current node state: the end segments only."""
        p = self.p
        seg = p.n_nodes + 1
        rest = length / seg
        k = seg * p.axial_stiffness / length
        c = seg * p.damping
        half_weight = 0.5 * p.mass_per_length * rest * p.g
        out = []
        for a, b, va, vb, sign in ((self.pos[-1], end, self.vel[-1], end_vel, -1.0),
                                   (np.zeros(3), self.pos[0], np.zeros(3), self.vel[0], 1.0)):
            d = np.asarray(b, float) - a
            L = float(np.sqrt(d @ d))
            e = d / max(L, 1e-12)
            tension = 0.0
            if L > rest:
                tension = max(0.0, k * (L - rest) + c * (float(e @ (vb - va)) - length_rate / seg))
            f = sign * tension * e
            f[2] += half_weight
            if p.drag_enabled:
                v_app = 0.5 * (np.asarray(va) + vb) - wind
                v_n = v_app - float(v_app @ e) * e
                f -= 0.25 * rho * p.drag_coefficient * p.diameter * L * float(
                    np.sqrt(v_n @ v_n)) * v_n
            out.append(f)
        return out[0], out[1]

    def energy(self, end: np.ndarray, length: float,
               lengths: np.ndarray | None = None) -> float:
        """Kinetic + gravitational + elastic energy (J, ground datum): the nodes, the springs, and
        the weight of the half segment lumped into the aircraft end (its kinetic energy moves
        with the aircraft and is not counted here)."""
        p = self.p
        m = self.node_mass(length)
        if lengths is None:
            P = np.vstack([np.zeros(3), self.pos, np.asarray(end, float)])
            lengths = np.linalg.norm(P[1:] - P[:-1], axis=1)
        L = lengths
        seg = p.n_nodes + 1
        rest = length / seg
        k = seg * p.axial_stiffness / length
        elastic = 0.5 * k * np.sum(np.maximum(L - rest, 0.0) ** 2)
        kinetic = 0.5 * m * float(np.sum(self.vel**2))
        potential = -m * p.g * (float(np.sum(self.pos[:, 2])) + 0.5 * float(end[2]))  # z down
        return kinetic + potential + elastic
