"""The sled friction law of the plants (one law for the ffrf and the exact plant).

F(v) = -(viscous v + (coulomb + (static - coulomb) exp(-(v / stribeck_velocity)^2))
         tanh(v / smoothing_velocity))

viscous + Coulomb with a Stribeck curve, smooth: the sign is regularized by tanh, so at rest the
law acts as a stiff damper (a sled creeps at a few um/s under a force below the breakaway) and a
force above the curve's peak breaks it away. Units: N, m/s, N s/m.

The law is written once, as the source text of :meth:`Friction.expression`: the exact plant's
force (``force``, on floats), the curve behind ``breakaway_force`` (on arrays) and the ffrf
plant's generated dynamics and kernels (``codegen``) are all compiled from it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class Friction:
    """Parameters of the law (sleds.friction in robot.yaml)."""

    viscous: float
    coulomb: float
    static: float
    stribeck_velocity: float
    smoothing_velocity: float

    def __post_init__(self):
        # compiled once: the exact plant asks for the force before every integration step
        object.__setattr__(self, '_force', _compiled(self.expression('v'), vector=False))

    def __reduce__(self):
        """Pickled as its parameters (the compiled law is made again)."""
        return type(self), tuple(getattr(self, f.name) for f in fields(self))

    @classmethod
    def from_parameters(cls, friction: dict) -> Friction:
        return cls(float(friction['viscous']), float(friction['coulomb']),
                   float(friction['static']), float(friction['stribeck_velocity']),
                   float(friction['smoothing_velocity']))

    def expression(self, v: str) -> str:
        """The law as a Python expression in the variable named ``v`` (m/s), this set's numbers
        inlined; it calls ``exp`` and ``tanh`` (math's on floats, numpy's on arrays)."""
        lit = {name: repr(float(value)) for name, value in (
            ('viscous', self.viscous), ('coulomb', self.coulomb),
            ('excess', self.static - self.coulomb), ('stribeck', self.stribeck_velocity),
            ('smoothing', self.smoothing_velocity))}
        # the square as a product: Python's ** 2 (pow) is not always x * x to the last bit
        x = f'({v} / {lit["stribeck"]})'
        return (f'-({lit["viscous"]} * {v} + ({lit["coulomb"]} + {lit["excess"]} * '
                f'exp(-{x} * {x})) * tanh({v} / {lit["smoothing"]}))')

    def force(self, v: float) -> float:
        """Friction force (N) on a sled moving at v (m/s); opposes the motion."""
        return self._force(v)

    def breakaway_force(self) -> float:
        """The force (N) above which a steady push breaks a resting sled away: the first peak
        of the friction curve (with static > coulomb), else the Coulomb level. Below it the
        sled only creeps. Evaluated on a fine grid of velocities."""
        v = np.linspace(0.0, 20.0 * max(self.stribeck_velocity, self.smoothing_velocity), 200001)
        resisting = -_compiled(self.expression('v'), vector=True)(v)
        falling = np.nonzero(np.diff(resisting) < 0)[0]
        return float(resisting[falling[0]]) if falling.size else self.coulomb


def _compiled(expression: str, vector: bool):
    """An expression in v (Friction.expression) as a function of v: on floats (math) or
    element-wise on numpy arrays."""
    namespace = {'exp': np.exp, 'tanh': np.tanh} if vector else {'exp': math.exp,
                                                                  'tanh': math.tanh}
    return eval(f'lambda v: {expression}', namespace)  # noqa: S307 - made from numbers only
