"""Linear analysis of the model: natural frequencies, static deflection, the model report."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .fe_beam import THETA, BeamFE, BeamProperties, U, W
from .model import LambdaModel
from .parameters import RobotParameters, default_parameters


@dataclass(frozen=True)
class Linearization:
    """Linearized loop-free dynamics at rest: mass, stiffness, damping (n_i x n_i), input (n_i x 2).

    Mbar dq'' + D dq' + K dq = Bbar du around (q_i0, 0, u = 0).
    """

    q_i: np.ndarray
    mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    input_matrix: np.ndarray


def linearize(model: LambdaModel, q_i=None, step: float = 1e-7) -> Linearization:
    """Central-difference linearization of fbar at rest (q_i' = 0, u = 0); default q_i: home."""
    if q_i is None:
        q, _ = model.home()
        q_i = q[model.independent]
    q_i = np.asarray(q_i, dtype=float)
    n = model.n_independent
    zero = np.zeros(n)
    beta = model.loop_free(q_i, zero).q[2:4]
    K = np.zeros((n, n))
    D = np.zeros((n, n))
    for j in range(n):
        dx = np.zeros(n)
        dx[j] = step
        K[:, j] = -(model.loop_free(q_i + dx, zero, beta).force
                    - model.loop_free(q_i - dx, zero, beta).force) / (2 * step)
        D[:, j] = -(model.loop_free(q_i, dx, beta).force
                    - model.loop_free(q_i, -dx, beta).force) / (2 * step)
    d = model.loop_free(q_i, zero, beta)
    return Linearization(q_i=q_i, mass=d.mass, stiffness=K, damping=D,
                         input_matrix=d.input_matrix)


def natural_frequencies(model: LambdaModel, q_i=None, sleds_locked: bool = True) -> np.ndarray:
    """Undamped natural frequencies in Hz, ascending, of the mechanism linearized at q_i.

    sleds_locked keeps s1, s2 fixed (only the elastic coordinates move); otherwise the two
    rigid-body modes of the free sleds appear as (near) zero frequencies.
    """
    lin = linearize(model, q_i)
    keep = slice(2, None) if sleds_locked else slice(None)
    M, K = lin.mass[keep, keep], lin.stiffness[keep, keep]
    if M.size == 0:
        return np.zeros(0)
    omega2 = scipy.linalg.eigh(0.5 * (K + K.T), M, eigvals_only=True)
    return np.sqrt(np.maximum(omega2, 0.0)) / (2 * np.pi)


def tip_static_deflection(model: LambdaModel, force=(1.0, 0.0), q_i=None) -> np.ndarray:
    """Linear tip displacement [dx, dy] (m) under a static tip force (N), sleds locked."""
    lin = linearize(model, q_i)
    if model.n_independent == 2:
        return np.zeros(2)
    q, _ = model.complete(lin.q_i, np.zeros(model.n_independent))
    J = model.tip_jacobian(q)[:, 2:]                 # tip w.r.t. elastic coordinates
    d_eta = np.linalg.solve(lin.stiffness[2:, 2:], J.T @ np.asarray(force, dtype=float))
    return J @ d_eta


def clamped_arm1_frequencies(params: RobotParameters, n_modes: int = 3) -> np.ndarray:
    """Bending frequencies (Hz) of arm 1 alone, clamped at its base, without the end-effector."""
    beam = BeamProperties(params.arm1_length, params.axial_stiffness, params.bending_stiffness,
                          params.mass_per_length)
    fe = BeamFE(beam, params.n_elements)
    return fe.modes([fe.dof(0.0, U), fe.dof(0.0, W), fe.dof(0.0, THETA)], n_modes).frequencies_hz


def model_report(params: RobotParameters | None = None) -> dict:
    """The model report (a stable interface: keys documented in the README)."""
    params = params or default_parameters()
    report = {'parameter_hash': params.hash}
    for name in ('plant', 'reduced'):
        model = LambdaModel(params, name)
        report[name] = {
            'frequencies_hz': natural_frequencies(model)[:4].tolist(),
            'tip_static_deflection_m': tip_static_deflection(model).tolist(),
            'n_coordinates': model.n,
            'parameter_hash': params.hash,
        }
    report['arm1_clamped_frequencies_hz'] = clamped_arm1_frequencies(params).tolist()
    return report


def modal_projection(source: LambdaModel, target: LambdaModel) -> np.ndarray:
    """Matrix P (n_e target x n_e source) mapping elastic coordinates of ``source`` to those of
    ``target`` by mass-weighted least squares of each arm's deflection field (a modal filter).

    Both models must come from the same parameter set (same FE mesh). With the modal bases used
    here the reduced model's coordinate is exactly the plant's first mode coordinate.
    """
    P = np.zeros((target.n_independent - 2, source.n_independent - 2))
    rows = cols = 0
    for arm_s, arm_t in ((source.arm1, target.arm1), (source.arm2, target.arm2)):
        if arm_t.n_modes:
            M = arm_t.fe.mass
            P[rows:rows + arm_t.n_modes, cols:cols + arm_s.n_modes] = np.linalg.solve(
                arm_t.shapes.T @ M @ arm_t.shapes, arm_t.shapes.T @ M @ arm_s.shapes)
        rows += arm_t.n_modes
        cols += arm_s.n_modes
    return P
