"""Wind field of section 4.2: mean wind along X plus a uniformly distributed perturbation.

The perturbation on each axis is a random sequence of knots, uniform in [-a V, a V] (a the
turbulence fraction, 0.1 in the paper), one every ``gust_interval`` seconds, joined linearly. The
wind is uniform in space, so the aircraft and every tether node see the same wind, and it is a pure
function of time: the k-th knot is the k-th draw of a seeded PCG64 generator, whatever the step
size or the order in which times are asked for. Linear interpolation keeps every value inside the
bounds and the mean of each axis' perturbation at zero.
"""

from __future__ import annotations

import numpy as np

_BLOCK = 4096  # knots generated per block


class WindField:
    """W_s(t) in frame A (m/s)."""

    def __init__(self, mean_speed: float, turbulence: float, seed: int,
                 gust_interval: float = 1.0) -> None:
        if gust_interval <= 0.0:
            raise ValueError("gust_interval must be positive")
        self.mean_speed = float(mean_speed)
        self.turbulence = float(turbulence)
        self.gust_interval = float(gust_interval)
        self._rng = np.random.Generator(np.random.PCG64(int(seed)))
        self._knots = np.empty((0, 3))

    def _ensure(self, index: int) -> None:
        while len(self._knots) <= index:
            block = self._rng.uniform(-1.0, 1.0, size=(_BLOCK, 3))
            self._knots = np.vstack([self._knots, block])

    def perturbation(self, t: float) -> np.ndarray:
        """Perturbation (3,) at time t >= 0, in m/s."""
        x = max(t, 0.0) / self.gust_interval
        i = int(x)
        self._ensure(i + 1)
        f = x - i
        unit = (1.0 - f) * self._knots[i] + f * self._knots[i + 1]
        return self.turbulence * self.mean_speed * unit

    def at(self, t: float) -> tuple[float, float, float]:
        """Wind vector (W_x, W_y, W_z) at time t, frame A."""
        d = self.perturbation(t)
        return (self.mean_speed + float(d[0]), float(d[1]), float(d[2]))
