"""Winch in closed loop with its speed controller, section 2.1: v_t = v_t_ref / (tau_w s + 1).

With v_t_ref held over a step of length h (the FMI communication step), the pair (v_t, reeled-out
length) has the exact discretisation

    v(t+h)  = v_ref + (v - v_ref) e^(-h/tau)
    dl(t+h) = dl + v_ref h + (v - v_ref) tau (1 - e^(-h/tau))

so the result does not depend on the step size for piecewise-constant references.
"""

from __future__ import annotations

import math


def step(speed: float, reeled: float, speed_ref: float, tau: float,
         h: float) -> tuple[float, float]:
    """Exact step of the first-order winch: returns (v_t, reeled-out length) after h."""
    decay = math.exp(-h / tau)
    gap = speed - speed_ref
    return speed_ref + gap * decay, reeled + speed_ref * h + gap * tau * (1.0 - decay)
