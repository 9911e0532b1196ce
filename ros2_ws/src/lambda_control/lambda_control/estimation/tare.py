"""The strain gauges' tare at rest (ROS-free), as strain-gauge amplifiers are zeroed.

The first ``tare_samples`` readings are averaged, with the sleds checked to stay within
``rest_tolerance`` and every gauge to scatter by its white noise alone (the arm at rest too;
else the tare starts again); the strain of the reduced model's static deflection there is
subtracted (zero in the horizontal plane; the sag under in-plane gravity). Estimating the
offsets as states would add four weakly observable states (an offset and the static deflection
look alike) for a constant that a tare measures.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np


def arm_at_rest(samples: np.ndarray) -> bool:
    """Whether gauge readings (N, G) over the tare window scatter by their white noise alone.

    The noise is measured from the readings themselves (differences of consecutive samples: a
    vibration of the arm, at 2 Hz, hardly changes from one millisecond to the next), so the
    check holds for any noise level; a vibration adds A^2/2 to the variance and shows once its
    amplitude exceeds about 1.4 noise standard deviations.
    """
    if samples.size == 0:
        return True
    total = samples.var(axis=0)
    white = np.diff(samples, axis=0).var(axis=0) / 2.0
    return bool(np.all(total <= 2.0 * white + (0.5e-6) ** 2))


class GaugeTare:
    """The gauges' offsets from readings at rest.

    gauge_rows (G, n_e): strain per elastic coordinate of every gauge of the layout;
    rest_deflection(sled_position) -> (n_e,): the reduced model's elastic coordinates at rest
    there (m); samples: readings averaged; rest_tolerance: m the encoders may move meanwhile.
    """

    def __init__(self, gauge_rows: np.ndarray, rest_deflection: Callable, samples: int,
                 rest_tolerance: float):
        self.gauge_rows = gauge_rows
        self.rest_deflection = rest_deflection
        self.samples = samples
        self.rest_tolerance = rest_tolerance
        self.offsets = [0.0] * gauge_rows.shape[0]     # strain, subtracted from the readings
        self.done = False
        self.rest = None            # (n_e,) the elastic coordinates at the tare pose, when done
        self.invalid = ()           # gauges mostly non-finite during the tare, when done
        self._readings, self._start = [], None

    def add(self, sled_position: list, strain: list) -> bool:
        """One reading (encoders (2,) m, gauges (G,) strain); True when it completed the tare
        (``offsets``, ``rest`` and ``invalid`` set)."""
        if self._start is None or max(abs(a - b) for a, b in zip(sled_position, self._start)) \
                > self.rest_tolerance:
            self._start = list(sled_position)       # (re)start: the robot must be at rest
            self._readings = []
        self._readings.append(strain)
        if len(self._readings) < self.samples:
            return False
        samples = np.array(self._readings)
        finite = np.isfinite(samples)
        self._readings = []
        if not arm_at_rest(samples[:, finite.all(axis=0)]):
            return False                            # the arm still vibrates: start again
        self.invalid = tuple(int(g) for g in np.flatnonzero(finite.mean(axis=0) < 0.5))
        sums = np.where(finite, samples, 0.0).sum(axis=0)
        counts = np.maximum(finite.sum(axis=0), 1)
        self.rest = self.rest_deflection(sled_position)
        self.offsets = (sums / counts - self.gauge_rows @ self.rest).tolist()
        self.done = True
        return True
