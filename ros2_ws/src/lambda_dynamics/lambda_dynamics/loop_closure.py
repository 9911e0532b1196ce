"""Tolerances, errors and the closed-form branch of the position solve c(q) = 0 of the kinematic
loop (shared by the model, its generated hot path and the exact plant)."""
import math

# |sin(beta1 - beta2)| below this: the arms are aligned and C_d is singular.
SINGULAR_SIN = 1e-6
NEWTON_TOLERANCE = 1e-13   # m, loop-closure residual accepted by the position solve


class LoopClosureError(ValueError):
    """The loop cannot close for the given sled positions."""


class SingularConfigurationError(ValueError):
    """C_d is singular (the two arms are aligned): dependent coordinates are not defined."""


def singular_error(s1: float, s2: float, b1: float, b2: float) -> SingularConfigurationError:
    """The error of a position solve that met aligned arms: sleds at s1, s2 (m), the iterate's
    chord angles b1, b2 (rad)."""
    return SingularConfigurationError(
        f'singular loop at s = [{s1:.6g}, {s2:.6g}] m: arms aligned '
        f'(beta1 = {b1:.6g}, beta2 = {b2:.6g} rad), C_d not invertible')


def not_closed_error(s1: float, s2: float) -> LoopClosureError:
    """The error of a position solve that did not converge with the sleds at s1, s2 (m)."""
    return LoopClosureError(f'Newton did not close the loop at s = [{s1:.6g}, {s2:.6g}] m')


def branch_angles(s1: float, s2: float, a1: float, l2: float) -> tuple[float, float]:
    """Chord angles (beta1, beta2) in rad of the loop closed above the rail: sleds at s1, s2 (m),
    arm 1's joint at a1 from its base, arm 2 of length l2 (circle intersection). Raises
    LoopClosureError when the sled distance leaves (|a1 - l2|, a1 + l2)."""
    d = s2 - s1
    if not abs(a1 - l2) < abs(d) < a1 + l2:
        raise LoopClosureError(
            f'loop cannot close: sled distance {abs(d):.6g} m outside '
            f'({abs(a1 - l2):.6g}, {a1 + l2:.6g}) m')
    along = (d * d + a1 * a1 - l2 * l2) / (2.0 * d)
    height = math.sqrt(max(a1 * a1 - along * along, 0.0))
    return math.atan2(height, along), math.atan2(height, along - d)
