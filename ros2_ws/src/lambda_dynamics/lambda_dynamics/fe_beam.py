"""Planar Euler-Bernoulli beam finite elements (axial + bending, consistent mass).

Conventions: the beam lies along its local x axis from x = 0 to x = L. Each node carries three
degrees of freedom [u, w, theta]: axial displacement (m), transverse displacement (m) and
cross-section rotation theta = dw/dx (rad). Global DOF index of node j, component c is 3 j + c.
Units SI throughout.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

U, W, THETA = 0, 1, 2
DOFS_PER_NODE = 3
# Four Gauss points integrate polynomials up to degree 7 exactly: enough for N^T N (degree 6).
_GAUSS_XI, _GAUSS_WEIGHT = np.polynomial.legendre.leggauss(4)


@dataclass(frozen=True)
class BeamProperties:
    """Section and material of a uniform beam: EA (N), EI (N m^2), mass per length rho A (kg/m)."""

    length: float
    axial_stiffness: float
    bending_stiffness: float
    mass_per_length: float


@dataclass(frozen=True)
class BeamModes:
    """Result of :meth:`BeamFE.modes`.

    frequencies_hz: (n,) ascending natural frequencies; shapes: (n_dof, n) full DOF vectors,
    each scaled to a largest |w| of 1 with that largest value positive.
    """

    frequencies_hz: np.ndarray
    shapes: np.ndarray

    @property
    def omegas(self) -> np.ndarray:
        return 2.0 * np.pi * self.frequencies_hz


def element_stiffness(length: float, ea: float, ei: float) -> np.ndarray:
    """6x6 stiffness of one element, DOF order [u1, w1, t1, u2, w2, t2]."""
    k = np.zeros((6, 6))
    a = ea / length
    k[np.ix_([0, 3], [0, 3])] = a * np.array([[1.0, -1.0], [-1.0, 1.0]])
    b = ei / length**3
    l = length  # noqa: E741 - the element length of the textbook matrix
    k[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])] = b * np.array([
        [12.0, 6 * l, -12.0, 6 * l],
        [6 * l, 4 * l * l, -6 * l, 2 * l * l],
        [-12.0, -6 * l, 12.0, -6 * l],
        [6 * l, 2 * l * l, -6 * l, 4 * l * l]])
    return k


def shape_functions(xi: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Axial and transverse interpolation rows at local coordinates xi in [0, 1].

    Returns (N_u, N_w), each (len(xi), 6): u(x) = N_u d, w(x) = N_w d for element DOFs d.
    """
    xi = np.atleast_1d(np.asarray(xi, dtype=float))
    n_u = np.zeros((xi.size, 6))
    n_w = np.zeros((xi.size, 6))
    n_u[:, 0] = 1.0 - xi
    n_u[:, 3] = xi
    n_w[:, 1] = 1 - 3 * xi**2 + 2 * xi**3
    n_w[:, 2] = length * (xi - 2 * xi**2 + xi**3)
    n_w[:, 4] = 3 * xi**2 - 2 * xi**3
    n_w[:, 5] = length * (-xi**2 + xi**3)
    return n_u, n_w


def element_mass(length: float, rho_a: float) -> np.ndarray:
    """6x6 consistent mass of one element (= integral of rho A (N_u^T N_u + N_w^T N_w) dx)."""
    n_u, n_w = shape_functions((_GAUSS_XI + 1.0) / 2.0, length)
    weights = rho_a * length * _GAUSS_WEIGHT / 2.0
    return (n_u.T * weights) @ n_u + (n_w.T * weights) @ n_w


class BeamFE:
    """Assembled FE model of a straight uniform beam with optional point masses.

    Parameters
    ----------
    beam : BeamProperties
    n_elements : int, >= 1
    required_nodes : positions in m (0 < x < L) where the mesh must have a node, e.g. a joint.
    point_masses : {x position in m: mass in kg}; each x must be a node position.
    """

    def __init__(self, beam: BeamProperties, n_elements: int, required_nodes=(),
                 point_masses=None):
        if int(n_elements) != n_elements or n_elements < 1:
            raise ValueError(f'n_elements must be a positive integer, got {n_elements!r}')
        self.beam = beam
        self.node_x = _mesh(beam.length, int(n_elements), sorted(required_nodes))
        self.n_nodes = self.node_x.size
        self.n_dof = DOFS_PER_NODE * self.n_nodes
        self.stiffness = np.zeros((self.n_dof, self.n_dof))
        self.mass = np.zeros((self.n_dof, self.n_dof))
        for e in range(self.n_nodes - 1):
            le = self.node_x[e + 1] - self.node_x[e]
            idx = np.arange(3 * e, 3 * e + 6)
            self.stiffness[np.ix_(idx, idx)] += element_stiffness(
                le, beam.axial_stiffness, beam.bending_stiffness)
            self.mass[np.ix_(idx, idx)] += element_mass(le, beam.mass_per_length)
        self.point_masses = dict(point_masses or {})
        for x, m in self.point_masses.items():
            j = self.node_at(x)
            self.mass[3 * j + U, 3 * j + U] += m
            self.mass[3 * j + W, 3 * j + W] += m

    def node_at(self, x: float) -> int:
        """Index of the node at position x (m); ValueError if there is none."""
        j = int(np.argmin(np.abs(self.node_x - x)))
        if abs(self.node_x[j] - x) > 1e-9 * self.beam.length:
            raise ValueError(f'no FE node at x = {x} m')
        return j

    def dof(self, x: float, component: int) -> int:
        return DOFS_PER_NODE * self.node_at(x) + component

    def _free(self, fixed_dofs) -> np.ndarray:
        fixed = set(int(d) for d in fixed_dofs)
        return np.array([d for d in range(self.n_dof) if d not in fixed])

    def modes(self, fixed_dofs, n_modes: int, bending_only: bool = True) -> BeamModes:
        """Lowest natural modes with the given DOFs fixed.

        bending_only keeps modes whose kinetic energy is (almost) all transverse; for a straight
        beam the linear axial and bending problems decouple, so the others are axial modes.
        """
        free = self._free(fixed_dofs)
        kff = self.stiffness[np.ix_(free, free)]
        mff = self.mass[np.ix_(free, free)]
        omega2, vecs = scipy.linalg.eigh(kff, mff)
        shapes = np.zeros((self.n_dof, vecs.shape[1]))
        shapes[free] = vecs
        keep = []
        for k in range(shapes.shape[1]):
            phi = shapes[:, k]
            axial = phi[U::3] @ self.mass[U::3, U::3] @ phi[U::3]
            if not bending_only or axial < 1e-9 * (phi @ self.mass @ phi):
                keep.append(k)
            if len(keep) == n_modes:
                break
        if len(keep) < n_modes:
            raise ValueError(f'the FE mesh has only {len(keep)} modes of the requested kind, '
                             f'{n_modes} asked for')
        shapes = shapes[:, keep]
        for k in range(shapes.shape[1]):
            w = shapes[W::3, k]
            shapes[:, k] /= w[np.argmax(np.abs(w))]
        freqs = np.sqrt(np.maximum(omega2[keep], 0.0)) / (2.0 * np.pi)
        return BeamModes(frequencies_hz=freqs, shapes=shapes)

    def static_deflection(self, fixed_dofs, load: np.ndarray) -> np.ndarray:
        """Solve K d = load with the given DOFs fixed; returns the full DOF vector d."""
        free = self._free(fixed_dofs)
        d = np.zeros(self.n_dof)
        d[free] = np.linalg.solve(self.stiffness[np.ix_(free, free)], np.asarray(load)[free])
        return d

    def interpolation(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Rows (N_u, N_w), each (len(x), n_dof), interpolating u and w at positions x (m)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        n_u = np.zeros((x.size, self.n_dof))
        n_w = np.zeros((x.size, self.n_dof))
        element = np.clip(np.searchsorted(self.node_x, x, side='right') - 1, 0, self.n_nodes - 2)
        for i, (xp, e) in enumerate(zip(x, element)):
            le = self.node_x[e + 1] - self.node_x[e]
            nu, nw = shape_functions([(xp - self.node_x[e]) / le], le)
            n_u[i, 3 * e:3 * e + 6] = nu[0]
            n_w[i, 3 * e:3 * e + 6] = nw[0]
        return n_u, n_w

    def curvature_interpolation(self, x) -> np.ndarray:
        """Rows (len(x), n_dof) giving the second derivative w''(x) (1/m per unit DOF) at
        positions x (m): the small-deflection curvature of the FE field."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        rows = np.zeros((x.size, self.n_dof))
        element = np.clip(np.searchsorted(self.node_x, x, side='right') - 1, 0, self.n_nodes - 2)
        for i, (xp, e) in enumerate(zip(x, element)):
            le = self.node_x[e + 1] - self.node_x[e]
            xi = (xp - self.node_x[e]) / le
            rows[i, 3 * e + 1] = (-6 + 12 * xi) / le**2
            rows[i, 3 * e + 2] = (-4 + 6 * xi) / le
            rows[i, 3 * e + 4] = (6 - 12 * xi) / le**2
            rows[i, 3 * e + 5] = (-2 + 6 * xi) / le
        return rows

    def mass_quadrature(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Points and mass weights that integrate rho A f(x) dx exactly for the FE fields.

        Returns (x, weight, N_u, N_w): x (P,), weight (P,) in kg (sum = beam mass without point
        masses), N_u and N_w (P, n_dof) interpolation rows at those points.
        """
        xs, ws = [], []
        for e in range(self.n_nodes - 1):
            le = self.node_x[e + 1] - self.node_x[e]
            xs.append(self.node_x[e] + le * (_GAUSS_XI + 1.0) / 2.0)
            ws.append(self.beam.mass_per_length * le * _GAUSS_WEIGHT / 2.0)
        x = np.concatenate(xs)
        n_u, n_w = self.interpolation(x)
        return x, np.concatenate(ws), n_u, n_w


def _mesh(length: float, n_elements: int, required_nodes) -> np.ndarray:
    """Node positions: n_elements elements, split over the segments between required nodes
    in proportion to their lengths (at least one element each)."""
    breaks = [0.0] + [float(x) for x in required_nodes] + [length]
    if any(b <= a for a, b in zip(breaks, breaks[1:])):
        raise ValueError(f'required nodes must lie strictly inside (0, {length}): {required_nodes}')
    segments = np.diff(breaks)
    if n_elements < segments.size:
        raise ValueError(f'n_elements = {n_elements} is fewer than the {segments.size} segments '
                         'between joints')
    counts = np.maximum(1, np.round(n_elements * segments / length).astype(int))
    counts[np.argmax(counts)] += n_elements - counts.sum()
    nodes = [np.linspace(a, b, c + 1)[:-1] for a, b, c in zip(breaks, breaks[1:], counts)]
    return np.concatenate(nodes + [np.array([length])])
