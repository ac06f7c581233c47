"""Winch FMU: v_t = v_t_ref / (tau_w s + 1), exactly discretised (see model.py)."""

from __future__ import annotations

from ..common.fmu_base import AwesSlave
from . import model


class Winch(AwesSlave):
    """Ground-station winch in closed loop with its speed controller."""

    description = "Winch: first-order reel-out speed loop and reeled-out length"

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.declare("tau", "parameter", 0.16, "s", "Closed-loop time constant tau_w (Table 1)",
                     positive=True)
        self.declare("initial_speed", "parameter", 0.0, "m/s", "Reel-out speed at the start")
        self.declare("speed_ref", "input", 0.0, "m/s", "Reference reel-out speed v_t_ref")
        self.declare("speed", "output", 0.0, "m/s", "Reel-out speed v_t")
        self.declare("reeled_out", "output", 0.0, "m",
                     "Tether length paid out since the start (integral of v_t)")

    def initial_outputs(self) -> None:
        self.speed = self.initial_speed
        self.reeled_out = 0.0

    def start(self) -> None:
        self.initial_outputs()

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.speed, self.reeled_out = model.step(self.speed, self.reeled_out, self.speed_ref,
                                                 self.tau, step_size)
        return True
