"""The sleds' drives: a current loop seen from the force side (ROS-free).

Each drive follows its force command with a first-order lag of ``time_constant`` (the closed
current loop of a servo amplifier), tau f' + f = F_cmd, and produces the force in steps of
``force_resolution``: F = round(f / resolution) * resolution (so a drive commanded to zero
comes to exactly zero). ``advance`` integrates the lag exactly for a command held over the
interval.
"""
from __future__ import annotations

import math


class SledDrives:
    """Both sleds' drives. time_constant in s (0: no lag), force_resolution in N (0: none)."""

    def __init__(self, time_constant: float, force_resolution: float):
        if time_constant < 0 or force_resolution < 0:
            raise ValueError('drive time constant and force resolution must not be negative')
        self.time_constant = float(time_constant)
        self.force_resolution = float(force_resolution)
        self._lag = (0.0, 0.0)
        self.force = (0.0, 0.0)

    @classmethod
    def from_parameters(cls, drive: dict) -> SledDrives:
        return cls(drive['time_constant'], drive['force_resolution'])

    def quantize(self, command: float) -> float:
        r = self.force_resolution
        return round(command / r) * r if r > 0 else float(command)

    def advance(self, command, dt: float) -> tuple[float, float]:
        """The forces (N) after ``dt`` s with ``command`` (F1, F2 in N) held."""
        a = 1.0 - math.exp(-dt / self.time_constant) if self.time_constant > 0 else 1.0
        self._lag = tuple(f + (float(c) - f) * a for f, c in zip(self._lag, command))
        self.force = tuple(self.quantize(f) for f in self._lag)
        return self.force

    def reset(self) -> None:
        self._lag = (0.0, 0.0)
        self.force = (0.0, 0.0)
