"""Wind FMU: W_s(t) in frame A for the aircraft and the tether (see model.py)."""

from __future__ import annotations

from ..common.fmu_base import AwesSlave
from .model import WindField


class Wind(AwesSlave):
    """Mean wind along X plus the seeded uniform perturbation of section 4.2."""

    description = "Wind: mean along X plus a seeded, bounded perturbation on three axes"

    def __init__(self, **kwargs: object) -> None:
        super().__init__(**kwargs)
        self.declare("mean_speed", "parameter", 12.0, "m/s", "Mean wind speed along X",
                     minimum=0.0)
        self.declare("turbulence", "parameter", 0.1, "1",
                     "Perturbation amplitude as a fraction of the mean (uniform in +/- this)",
                     minimum=0.0, maximum=1.0)
        self.declare("seed", "parameter", 1, description="Seed of the perturbation",
                     minimum=0)
        self.declare("gust_interval", "parameter", 1.0, "s",
                     "Time between independent perturbation knots (linear in between)",
                     positive=True)
        for axis in "xyz":
            self.declare(f"wind_{axis}", "output", 0.0, "m/s", f"Wind velocity, {axis.upper()} "
                         "component in frame A")
        self.field = None

    def setup(self) -> None:
        self.field = WindField(self.mean_speed, self.turbulence, self.seed, self.gust_interval)

    def _publish(self, t: float) -> None:
        self.wind_x, self.wind_y, self.wind_z = self.field.at(t)

    def initial_outputs(self) -> None:
        self.setup()
        self._publish(self.start_time)

    def start(self) -> None:
        self._publish(self.start_time)

    def do_step(self, current_time: float, step_size: float) -> bool:
        self._publish(current_time + step_size)
        return True
