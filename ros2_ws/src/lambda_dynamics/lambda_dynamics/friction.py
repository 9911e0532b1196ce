"""The sled friction law of the plants (one law for the ffrf and the exact plant).

F(v) = -(viscous v + (coulomb + (static - coulomb) exp(-(v / stribeck_velocity)^2))
         tanh(v / smoothing_velocity))

viscous + Coulomb with a Stribeck curve, smooth: the sign is regularized by tanh, so at rest the
law acts as a stiff damper (a sled creeps at a few um/s under a force below the breakaway) and a
force above the curve's peak breaks it away. Units: N, m/s, N s/m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Friction:
    """Parameters of the law (sleds.friction in robot.yaml)."""

    viscous: float
    coulomb: float
    static: float
    stribeck_velocity: float
    smoothing_velocity: float

    @classmethod
    def from_parameters(cls, friction: dict) -> Friction:
        return cls(float(friction['viscous']), float(friction['coulomb']),
                   float(friction['static']), float(friction['stribeck_velocity']),
                   float(friction['smoothing_velocity']))

    def force(self, v: float) -> float:
        """Friction force (N) on a sled moving at v (m/s); opposes the motion."""
        x = v / self.stribeck_velocity
        level = self.coulomb + (self.static - self.coulomb) * math.exp(-x * x)
        return -(self.viscous * v + level * math.tanh(v / self.smoothing_velocity))

    def breakaway_force(self) -> float:
        """The force (N) above which a steady push breaks a resting sled away: the first peak
        of the friction curve (with static > coulomb), else the Coulomb level. Below it the
        sled only creeps. Evaluated on a fine grid of velocities."""
        v = np.linspace(0.0, 20.0 * max(self.stribeck_velocity, self.smoothing_velocity), 200001)
        x = v / self.stribeck_velocity
        level = self.coulomb + (self.static - self.coulomb) * np.exp(-x * x)
        resisting = self.viscous * v + level * np.tanh(v / self.smoothing_velocity)
        falling = np.nonzero(np.diff(resisting) < 0)[0]
        return float(resisting[falling[0]]) if falling.size else self.coulomb
