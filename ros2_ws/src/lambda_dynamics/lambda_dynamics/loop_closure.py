"""Tolerances and errors of the position solve c(q) = 0 of the kinematic loop (shared by the
model and its generated hot path)."""

# |sin(beta1 - beta2)| below this: the arms are aligned and C_d is singular.
SINGULAR_SIN = 1e-6
NEWTON_TOLERANCE = 1e-13   # m, loop-closure residual accepted by the position solve


class LoopClosureError(ValueError):
    """The loop cannot close for the given sled positions."""


class SingularConfigurationError(ValueError):
    """C_d is singular (the two arms are aligned): dependent coordinates are not defined."""
