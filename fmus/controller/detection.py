"""Fault detection of section 3.2: desired moment, residuals, filtering, threshold lock.

* Desired moment, eq (13): M_d = B_S (delta_a, delta_e, delta_r) with B_S built online from the
  measured dynamic pressure. The printed label B_S^-1 is a misprint: the matrix maps deflections to
  moments (erratum 8). By default the elevator enters as delta_e - delta_e,T: the fixed trim is
  balanced by the airframe's static stability, a moment the residual does not model, so including
  it leaves R_y at tens of rad/s^2 in fault-free flight (erratum 6). ``include_trim=True`` keeps the
  printed form.
* Residuals: R_x = (c1 r + c2 p) q + c3 M_x,d + c4 M_z,d - p_hat_dot,
  R_y = c5 p r - c6 (p^2 - r^2) + c7 M_y,d - q_hat_dot, and
  R_z = (c8 p - c2 r) q + c4 M_x,d + c9 M_z,d - r_hat_dot (the rotational equations with
  the yaw erratum; ``literal_yaw=True`` uses the printed + c2 r).
* Angular accelerations: backward difference of the measured rates through a first-order low-pass
  (cut-off ``derivative_cutoff``), both discretised at the control period.
* R_2-norm filtered by the first-order low-pass of 3.4 rad/s, threshold 10 rad/s^2, and a lock that
  keeps the flag once raised. The flag can only rise once the detector is armed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..common.rigid_body import angular_acceleration


class FirstOrderLowPass:
    """H(s) = w / (s + w), step-invariant (zero-order-hold) discretisation at period T.

    y[k+1] = a y[k] + (1 - a) x[k] with a = exp(-w T): the sampled step response equals
    1 - exp(-w t) exactly at every sample instant.
    """

    def __init__(self, bandwidth: float, period: float, initial: float = 0.0) -> None:
        self.a = math.exp(-bandwidth * period)
        self.y = initial

    def update(self, x: float) -> float:
        """Feed one sample; returns the output after it (the next sample's value)."""
        self.y = self.a * self.y + (1.0 - self.a) * x
        return self.y


class RateDifferentiator:
    """Angular acceleration estimate: backward difference, then a first-order low-pass."""

    def __init__(self, cutoff: float, period: float) -> None:
        self.period = period
        self.filters = [FirstOrderLowPass(cutoff, period) for _ in range(3)]
        self.last: tuple[float, float, float] | None = None

    def update(self, rates: tuple[float, float, float]) -> tuple[float, float, float]:
        """Estimated (p_dot, q_dot, r_dot) after a new rate sample."""
        if self.last is None:
            self.last = rates
        raw = [(r - r0) / self.period for r, r0 in zip(rates, self.last, strict=True)]
        self.last = rates
        return tuple(f.update(x) for f, x in zip(self.filters, raw, strict=True))


def desired_moment(qbar: float, S: float, b: float, c: float, d: dict[str, float],
                   d_a: float, d_e: float, d_r: float) -> tuple[float, float, float]:
    """Eq (13): (M_x,d, M_y,d, M_z,d) = B_S (d_a, d_e, d_r); d holds Cl_da, Cl_dr, Cm_de, Cn_da,
    Cn_dr at the current angle of attack."""
    qs = qbar * S
    return (qs * b * (d["Cl_da"] * d_a + d["Cl_dr"] * d_r),
            qs * c * d["Cm_de"] * d_e,
            qs * b * (d["Cn_da"] * d_a + d["Cn_dr"] * d_r))


def residuals(c: tuple[float, ...], rates: tuple[float, float, float],
              moment: tuple[float, float, float], accel: tuple[float, float, float],
              literal_yaw: bool = False) -> tuple[float, float, float]:
    """(R_x, R_y, R_z) of section 3.2: the rotational equations driven by M_d alone, minus the
    estimated angular accelerations (p r in R_y, erratum 8)."""
    expected = angular_acceleration(c, *rates, *moment, literal_yaw=literal_yaw)
    return tuple(e - a for e, a in zip(expected, accel, strict=True))


@dataclass
class DetectorParams:
    """Section 3.2 settings (SI)."""

    period: float = 0.01
    bandwidth: float = 3.4  # rad/s, residual low-pass
    threshold: float = 10.0  # rad/s^2
    derivative_cutoff: float = 30.0  # rad/s, low-pass of the differentiated rates
    arm_time: float = 15.0  # s, detector armed after the start-up transient


class FaultDetector:
    """Residual filter and threshold lock; call :meth:`update` once per control period."""

    def __init__(self, params: DetectorParams) -> None:
        self.p = params
        self.differentiator = RateDifferentiator(params.derivative_cutoff, params.period)
        self.filter = FirstOrderLowPass(params.bandwidth, params.period)
        self.flag = False
        self.flag_time = -1.0
        self.raw = 0.0
        self.filtered = 0.0
        self.residual = (0.0, 0.0, 0.0)

    def update(self, t: float, c: tuple[float, ...], rates: tuple[float, float, float],
               moment: tuple[float, float, float], literal_yaw: bool = False) -> bool:
        """Process one sample at time t; returns the (locked) fault flag."""
        accel = self.differentiator.update(rates)
        self.residual = residuals(c, rates, moment, accel, literal_yaw)
        self.raw = math.sqrt(sum(x * x for x in self.residual))
        self.filtered = abs(self.filter.update(self.raw))
        if not self.flag and t >= self.p.arm_time and self.filtered > self.p.threshold:
            self.flag = True
            self.flag_time = t
        return self.flag
