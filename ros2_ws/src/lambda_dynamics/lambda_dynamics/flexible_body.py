"""Model order reduction of an FE arm into a floating-frame flexible body.

Each arm's body frame sits at its base joint, with its x axis along the *chord* from the base to the
arm's other joint (arm 1: the joint with arm 2 at ``joint_position``; arm 2: its far end). The
shape functions therefore satisfy u(0) = w(0) = 0 and w(x_joint) = 0: they are the lowest bending
modes of the arm pinned at its base and supported at that joint, with the end-effector mass on
arm 1. This is the support the arm actually has in the mechanism (revolute joints carry no
moment), so one shape function already gives the mechanism's first frequency (see README, "Model":
arm 1's clamped-free first mode would give a frequency 57 % too high). The reference condition is a
choice of frame, not a physical restriction: any deflection with w(0) = 0 is a rigid rotation plus a
field with w(x_joint) = 0. Axial deformation is left out (the lowest axial mode is above 1 kHz);
the FE problem of a straight beam decouples axial and bending motion, so the bending modes are
purely transverse.

With the displacement field d(x) = S(x) eta (2 x n, body frame) the body's inertia is described by
the invariants below (integrals over the arm's mass, point masses included):

    mass m, first moment S0 = int x0 dm, inertia J0 = int x0.x0 dm,
    S_bar = int S dm (2 x n), s_x = int S^T x0 dm (n), s_omega = int S^T Omega x0 dm (n),
    S_tilde = int S^T Omega S dm (n x n, skew), modal mass M_ee = int S^T S dm (n x n),
with Omega = [[0, -1], [1, 0]] and x0 = [x, 0] the undeformed position.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fe_beam import BeamFE, BeamProperties, U, W

OMEGA = np.array([[0.0, -1.0], [1.0, 0.0]])


@dataclass(frozen=True)
class FlexibleBody:
    """Reduced floating-frame body. Shapes: n = number of shape functions (may be 0)."""

    name: str
    length: float
    joint_x: float                 # chord end: position of the second joint on the arm, m
    mass: float
    first_moment: np.ndarray       # (2,) kg m
    inertia: float                 # kg m^2 about the base joint
    s_bar: np.ndarray              # (2, n)
    s_x: np.ndarray                # (n,)
    s_omega: np.ndarray            # (n,)
    s_tilde: np.ndarray            # (n, n)
    modal_mass: np.ndarray         # (n, n)
    modal_stiffness: np.ndarray    # (n, n)
    modal_damping: np.ndarray      # (n, n)
    frequencies_hz: np.ndarray     # (n,) of the arm pinned at base and supported at joint_x
    shapes: np.ndarray             # (n_dof, n) FE DOF vectors of the shape functions
    fe: BeamFE

    @property
    def n_modes(self) -> int:
        return self.s_x.size

    def shape_matrix(self, x: float) -> np.ndarray:
        """S(x): (2, n) body-frame displacement [u, w] per unit elastic coordinate at x (m)."""
        n_u, n_w = self.fe.interpolation([x])
        return np.vstack([n_u @ self.shapes, n_w @ self.shapes])

    def curvature_matrix(self, x) -> np.ndarray:
        """(len(x), n): curvature w''(x) (1/m) per unit elastic coordinate at positions x (m)
        (the chord frame's rigid motion adds no curvature)."""
        return self.fe.curvature_interpolation(x) @ self.shapes


def reduce_arm(name: str, beam: BeamProperties, n_elements: int, joint_x: float, n_modes: int,
               damping_ratio: float, tip_mass: float = 0.0) -> FlexibleBody:
    """Build the FE model of one arm and reduce it to ``n_modes`` shape functions.

    joint_x: position of the arm's second joint (chord end), 0 < joint_x <= length.
    tip_mass: point mass at x = length (kg), part of the body and of the modal problem.
    """
    interior = [joint_x] if joint_x < beam.length else []
    point_masses = {beam.length: tip_mass} if tip_mass > 0 else {}
    fe = BeamFE(beam, n_elements, required_nodes=interior, point_masses=point_masses)
    fixed = [fe.dof(0.0, U), fe.dof(0.0, W), fe.dof(joint_x, W)]
    if n_modes > 0:
        modes = fe.modes(fixed, n_modes)
        shapes, freqs = modes.shapes, modes.frequencies_hz
    else:
        shapes, freqs = np.zeros((fe.n_dof, 0)), np.zeros(0)

    x, weight, n_u, n_w = fe.mass_quadrature()
    if point_masses:
        pu, pw = fe.interpolation(list(point_masses))
        x = np.concatenate([x, list(point_masses)])
        weight = np.concatenate([weight, list(point_masses.values())])
        n_u, n_w = np.vstack([n_u, pu]), np.vstack([n_w, pw])
    su, sw = n_u @ shapes, n_w @ shapes                     # (P, n) field values
    modal_mass = (su.T * weight) @ su + (sw.T * weight) @ sw
    modal_stiffness = shapes.T @ fe.stiffness @ shapes
    omegas = 2.0 * np.pi * freqs
    modal_damping = np.diag(2.0 * damping_ratio * omegas * np.diag(modal_mass))
    return FlexibleBody(
        name=name, length=beam.length, joint_x=joint_x,
        mass=float(weight.sum()),
        first_moment=np.array([weight @ x, 0.0]),
        inertia=float(weight @ x**2),
        s_bar=np.vstack([weight @ su, weight @ sw]),
        s_x=(weight * x) @ su,
        s_omega=(weight * x) @ sw,
        s_tilde=(sw.T * weight) @ su - (su.T * weight) @ sw,
        modal_mass=modal_mass, modal_stiffness=modal_stiffness, modal_damping=modal_damping,
        frequencies_hz=freqs, shapes=shapes, fe=fe)
