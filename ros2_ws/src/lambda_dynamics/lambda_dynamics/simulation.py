"""Time integration of the lambda robot's constrained equations of motion.

The plant is integrated in the independent coordinates q_i = [s, eta] of the loop-free form
Mbar q_i'' = fbar + Bbar u (coordinate partitioning). After every step the dependent coordinates
are re-solved from c(q) = 0 by Newton (position-level projection) and their rates from
C_i q_i' + C_d q_d' = 0, so the loop constraint holds to the Newton tolerance at every step and
drift cannot accumulate.

``FixedStepIntegrator``: classic 4th-order Runge-Kutta at a fixed step (the simulator's integrator;
the input is held constant over each call of :meth:`advance`, i.e. zero-order hold), run by the
model's compiled kernel (lambda_dynamics.codegen.compile_kernels).
``simulate_reference``: variable-step integration with scipy's ``solve_ivp``, for checks.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .codegen import KERNEL_DIVERGED, KERNEL_OK, loop_solve_error
from .model import LambdaModel


class PlantFault(RuntimeError):
    """The plant stopped: the model failed numerically (singular loop, non-finite or diverging
    state), or a robot driver's limit switch tripped."""


# A state beyond these bounds is a diverging integration, not a robot (m, m/s).
_DIVERGENCE_POSITION = 10.0
_DIVERGENCE_VELOCITY = 1e3


class FixedStepIntegrator:
    """Fixed-step RK4 integrator of one model, holding its state.

    Parameters
    ----------
    model : LambdaModel
    step : integration step in s (default: the parameter set's simulation.step)
    q_i, qd_i : initial independent coordinates and velocities (default: at rest at home)
    """

    def __init__(self, model: LambdaModel, step: float | None = None, q_i=None, qd_i=None):
        self.model = model
        self.step = float(step if step is not None else model.params.step)
        if not self.step > 0:
            raise ValueError(f'step must be positive, got {step!r}')
        self.time = 0.0
        self._kernel = model.kernels.advance
        self.reset(q_i, qd_i)

    def reset(self, q_i=None, qd_i=None, time: float = 0.0) -> None:
        """Set the state (default: rest at home); raises LoopClosureError if q_i is infeasible."""
        m = self.model
        home_q, _ = m.home()
        q_i = home_q[m.independent] if q_i is None else np.array(q_i, dtype=float)
        qd_i = np.zeros(m.n_independent) if qd_i is None else np.array(qd_i, dtype=float)
        if q_i.shape != (m.n_independent,) or qd_i.shape != (m.n_independent,):
            raise ValueError(f'expected q_i and qd_i of length {m.n_independent}')
        self.q, self.qd = m.complete(q_i, qd_i)
        self.time = float(time)

    @property
    def q_i(self) -> np.ndarray:
        return self.q[self.model.independent]

    @property
    def qd_i(self) -> np.ndarray:
        return self.qd[self.model.independent]

    def advance(self, u, duration: float | None = None) -> None:
        """Integrate over ``duration`` (default: one step) with the input u = [F1, F2] held.

        duration is rounded to a whole number of steps. A non-finite input raises ValueError. On a
        numerical failure the state stays where it was before the call and PlantFault says why.
        """
        n_steps = 1 if duration is None else max(1, int(round(duration / self.step)))
        u0, u1 = float(u[0]), float(u[1])
        if not (math.isfinite(u0) and math.isfinite(u1)):
            raise ValueError(f'input must be finite, got [{u0}, {u1}] N')
        try:
            status, q, qd, time, s1, s2, b1, b2 = self._kernel(
                self.q, self.qd, u0, u1, self.step, n_steps, self.time, _DIVERGENCE_POSITION,
                _DIVERGENCE_VELOCITY)
        except ZeroDivisionError as error:
            raise PlantFault(f'in the steps from t = {self.time:.6f} s: {error}') from error
        if status == KERNEL_DIVERGED:
            raise PlantFault(f'integration diverged at t = {time:.6f} s')
        if status != KERNEL_OK:
            error = loop_solve_error(status, s1, s2, b1, b2)
            raise PlantFault(f'at t = {time:.6f} s: {error}') from error
        self.q, self.qd, self.time = q, qd, time


@dataclass(frozen=True)
class ReferenceSolution:
    """Result of :func:`simulate_reference`: t (N,), q_i and qd_i (N, n_i), full q (N, n)."""

    t: np.ndarray
    q_i: np.ndarray
    qd_i: np.ndarray
    q: np.ndarray
    success: bool
    message: str


def simulate_reference(model: LambdaModel, q_i0, qd_i0, t_end: float,
                       force: Callable[[float], np.ndarray] | None = None,
                       t_eval=None, rtol: float = 1e-10, atol: float = 1e-12,
                       method: str = 'DOP853') -> ReferenceSolution:
    """Variable-step integration of the loop-free form with ``scipy.integrate.solve_ivp``.

    force(t) -> [F1, F2] in N (default zero). Dependent coordinates are solved along the way.
    """
    n = model.n_independent
    beta = list(model.complete(np.asarray(q_i0, float), np.asarray(qd_i0, float))[0][2:4])
    zero = np.zeros(2)

    def rhs(t, x):
        u = zero if force is None else force(t)
        qdd, beta[:] = model.accelerations(x[:n], x[n:], u, beta)
        return np.concatenate((x[n:], qdd))

    sol = solve_ivp(rhs, (0.0, t_end), np.concatenate((q_i0, qd_i0)), method=method,
                    t_eval=t_eval, rtol=rtol, atol=atol)
    q_i, qd_i = sol.y[:n].T, sol.y[n:].T
    q = np.array([model.complete(a, b)[0] for a, b in zip(q_i, qd_i)])
    return ReferenceSolution(t=sol.t, q_i=q_i, qd_i=qd_i, q=q, success=sol.success,
                             message=sol.message)
