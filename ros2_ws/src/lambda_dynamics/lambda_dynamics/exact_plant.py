"""The geometrically exact plant: both arms as large-deformation planar beams (Exudyn).

An independent, higher-fidelity model of the robot, from the same parameter set as the
floating-frame models (`robot.yaml`) but built differently: each arm is a chain of ANCF cable
elements (Exudyn's ``ObjectANCFCable2D``: large rotations and displacements, axial strain
eps = |r'| - 1, material curvature kappa = (r' x r'') / |r'|^2), no modal truncation. The sleds
are point masses on the rail (y = 0), the arms hang on them in revolute joints (equal positions,
free slopes), the loop closes at arm 1's node at ``joint_position`` and the end-effector is a
point mass at arm 1's tip. Structural damping is stiffness proportional, beta = 2 zeta / omega_1
with omega_1 this model's own first natural frequency at home (sleds locked) and zeta the
modal damping ratio of robot.yaml: the first mode gets exactly that damping, higher modes more.
Sled friction (``lambda_dynamics.friction``) and the drives (``lambda_dynamics.drive``) act on
the sleds, evaluated at the start of every integration step. Integration: Exudyn's implicit
generalized-alpha at the fixed step ``exact_plant.step`` (one step per control period by
default), one solver run per control period, each starting from the previous run's Newton
Jacobian (modified Newton updates it when it converges too slowly) unless ``keep_jacobian`` is
off. The sample (chord angles, modal projection, curvatures) is compiled
(``lambda_dynamics.exact_sample``).

Outputs are those of the floating-frame plant, so every consumer works unchanged: sled states,
chord angles beta_k (base joint to the arm's other joint) and their rates, the tip, and elastic
coordinates as the mass-weighted projection of each arm's deflection (relative to its chord)
onto the shape functions of the ffrf plant configuration (its modal filter).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .drive import SledDrives
from .exact_sample import curvature, sample
from .friction import Friction
from .loop_closure import branch_angles
from .model import LambdaModel
from .parameters import RobotParameters, default_parameters
from .simulation import PlantFault


def _exudyn():
    import exudyn
    from exudyn import itemInterface
    return exudyn, itemInterface


@dataclass(frozen=True)
class ExactState:
    """One sample: q = [s1, s2, beta1, beta2, eta...] and qd (SI units, eta onto the ffrf plant's
    shape functions), tip and tip_velocity (2,) in m and m/s, applied_force (2,) in N, and the
    curvature (P,) in 1/m at the plant's ``curvature_points``."""

    time: float
    q: np.ndarray
    qd: np.ndarray
    tip: np.ndarray
    tip_velocity: np.ndarray
    applied_force: tuple
    curvature: np.ndarray


class _HermiteArm:
    """Linear maps from an ANCF arm's nodal coordinates to positions and slopes at fixed points
    along it (cubic Hermite interpolation, the element's own shape functions)."""

    def __init__(self, length: float, n_elements: int, x):
        x = np.clip(np.asarray(x, dtype=float), 0.0, length)
        le = length / n_elements
        e = np.minimum((x / le).astype(int), n_elements - 1)
        xi = x / le - e
        n = 2 * (n_elements + 1)               # [r_0, r'_0, r_1, r'_1, ...] per component
        self.pos = np.zeros((x.size, n))
        self.slope = np.zeros((x.size, n))
        self.curve = np.zeros((x.size, n))     # second derivative r''
        ddshape = ((-6 + 12 * xi) / le**2, (-4 + 6 * xi) / le, (6 - 12 * xi) / le**2,
                   (-2 + 6 * xi) / le)
        rows = np.arange(x.size)
        shape = (1 - 3 * xi**2 + 2 * xi**3, le * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3,
                 le * (-xi**2 + xi**3))
        dshape = ((-6 * xi + 6 * xi**2) / le, 1 - 4 * xi + 3 * xi**2, (6 * xi - 6 * xi**2) / le,
                  -2 * xi + 3 * xi**2)
        for k in range(4):
            self.pos[rows, 2 * e + k] = shape[k]
            self.slope[rows, 2 * e + k] = dshape[k]
            self.curve[rows, 2 * e + k] = ddshape[k]


def add_cable(mbs, params: RobotParameters, base, angle: float, length: float, n_elements: int,
              stiffness_damping: float = 0.0) -> tuple[list[int], list[int]]:
    """A straight arm of ``n_elements`` ANCF cable elements from ``base`` (m) at ``angle``
    (rad) with the section of robot.yaml; stiffness_damping beta (s) gives bending and axial
    damping beta EI and beta EA. Returns (node numbers, element numbers)."""
    _, ii = _exudyn()
    c, s = math.cos(angle), math.sin(angle)
    nodes = [mbs.AddNode(ii.NodePoint2DSlope1(referenceCoordinates=[
        base[0] + c * x, base[1] + s * x, c, s])) for x in np.linspace(0.0, length, n_elements + 1)]
    elements = [mbs.AddObject(ii.Cable2D(
        length=length / n_elements, massPerLength=params.mass_per_length,
        bendingStiffness=params.bending_stiffness,
        axialStiffness=params.axial_stiffness,
        bendingDamping=stiffness_damping * params.bending_stiffness,
        axialDamping=stiffness_damping * params.axial_stiffness, nodeNumbers=[a, b],
        useReducedOrderIntegration=True))     # Gauss orders 5 / 3: 6 % cheaper, the same to 1e-8 m
        for a, b in zip(nodes, nodes[1:])]
    return nodes, elements


@dataclass(frozen=True)
class _Projection:
    """maps (2(N+1), 2P): nodal [r, r'] per component -> positions then slopes at the P FE nodes
    x; u, w, theta (n_modes, P): the modal filter's columns of those DOFs."""

    maps: np.ndarray
    x: np.ndarray
    n: int
    u: np.ndarray
    w: np.ndarray
    theta: np.ndarray


class ExactPlant:
    """The exact plant, stepped period by period like ``FixedStepIntegrator``.

    params: the parameter set (default robot.yaml); friction, drives: override exact_plant's
    switches; damping: structural damping on; spectral_radius: override; sleds_locked: the sleds
    held on the rail (for modal analysis); keep_jacobian: each period's solver run starts with
    the previous run's Newton Jacobian (False: recomputes it every period, the same motion to
    the Newton tolerance, dearer on average but evenly per period: for a deadline);
    curvature_points: (arm 1 or 2, distance from its base in m) pairs whose curvature every
    ``state`` reports (the strain gauges').
    """

    def __init__(self, params: RobotParameters | None = None, *, friction: bool | None = None,
                 drives: bool | None = None, damping: bool = True,
                 spectral_radius: float | None = None, sleds_locked: bool = False,
                 keep_jacobian: bool = True, curvature_points=()):
        self.params = p = params if params is not None else default_parameters()
        self.curvature_points = tuple((int(arm), float(x)) for arm, x in curvature_points)
        self.keep_jacobian = keep_jacobian
        ex = p.exact
        self.friction = Friction.from_parameters(p.friction) \
            if (ex['friction'] if friction is None else friction) else None
        self.drives = SledDrives.from_parameters(p.drive) \
            if (ex['drives'] if drives is None else drives) else None
        self.spectral_radius = ex['spectral_radius'] if spectral_radius is None \
            else spectral_radius
        self.sleds_locked = sleds_locked
        self.step = float(ex['step'])
        self.n1 = int(ex['arm1_elements'])
        self.n2 = int(ex['arm2_elements'])
        self.n1_joint = round(self.n1 * p.joint_position / p.arm1_length)
        if abs(self.n1_joint * p.arm1_length / self.n1 - p.joint_position) > 1e-12:
            raise ValueError(f'exact_plant.arm1_elements: {self.n1} elements put no node at '
                             f'arm1.joint_position = {p.joint_position} m')
        self.reference = LambdaModel(p, 'plant')      # its shape functions define eta
        self.elastic_arm = self.reference.elastic_arm()
        self._projection = [self._projector(self.reference.arm1, p.arm1_length, self.n1),
                            self._projector(self.reference.arm2, p.arm2_length, self.n2)]
        self.stiffness_damping = 0.0
        if damping:
            undamped = ExactPlant(p, friction=False, drives=False, damping=False,
                                  sleds_locked=True)
            omega1 = 2.0 * math.pi * undamped.natural_frequencies(1)[0]
            self.stiffness_damping = 2.0 * p.damping_ratio / omega1
        self.reset()

    # --- construction ----------------------------------------------------------------------

    def _projector(self, arm, length: float, n_elements: int) -> _Projection:
        """The modal filter of one arm at the FE nodes of the ffrf model (see _Projection)."""
        from .fe_beam import THETA, U, W
        fe = arm.fe
        x = np.asarray(fe.node_x, dtype=float)
        herm = _HermiteArm(length, n_elements, x)
        M = fe.mass
        filt = np.linalg.solve(arm.shapes.T @ M @ arm.shapes, arm.shapes.T @ M) \
            if arm.n_modes else np.zeros((0, fe.n_dof))
        columns = [filt[:, [fe.dof(xj, c) for xj in x]] for c in (U, W, THETA)]
        contiguous = np.ascontiguousarray           # (the compiled sample's layout)
        return _Projection(maps=contiguous(np.vstack([herm.pos, herm.slope]).T), x=x, n=x.size,
                           u=contiguous(columns[0]), w=contiguous(columns[1]),
                           theta=contiguous(columns[2]))

    def _build(self, s1: float, s2: float) -> None:
        exu, ii = _exudyn()
        p = self.params
        self.system_container = exu.SystemContainer()
        mbs = self.mbs = self.system_container.AddSystem()
        self._elements = []
        b1, b2 = branch_angles(s1, s2, p.joint_position, p.arm2_length)
        ground = mbs.AddNode(ii.NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        self._ground_marker = [mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=ground,
                                                                     coordinate=c))
                               for c in (0, 1)]
        self.sled_nodes, self._sled_x_markers = [], []
        for s in (s1, s2):
            node = mbs.AddNode(ii.NodePoint2D(referenceCoordinates=[s, 0.0]))
            mbs.AddObject(ii.MassPoint2D(mass=p.sled_mass, nodeNumber=node))
            mx = self._coordinate(node, 0)
            self._constrain(self._coordinate(node, 1), self._ground_marker[1], 0.0)
            if self.sleds_locked:          # (marker coordinates are displacements)
                self._constrain(mx, self._ground_marker[0], 0.0)
            self.sled_nodes.append(node)
            self._sled_x_markers.append(mx)
        self.arm_nodes = [self._beam((s1, 0.0), b1, p.arm1_length, self.n1),
                          self._beam((s2, 0.0), b2, p.arm2_length, self.n2)]
        self._tie(self.sled_nodes[0], self.arm_nodes[0][0])
        self._tie(self.sled_nodes[1], self.arm_nodes[1][0])
        self._tie(self.arm_nodes[0][self.n1_joint], self.arm_nodes[1][-1])
        tip = self.arm_nodes[0][-1]
        tip_xy = [s1 + p.arm1_length * math.cos(b1), p.arm1_length * math.sin(b1)]
        self.tip_node = mbs.AddNode(ii.NodePoint2D(referenceCoordinates=tip_xy))
        mbs.AddObject(ii.MassPoint2D(mass=p.tip_mass, nodeNumber=self.tip_node))
        self._tie(self.tip_node, tip)
        self._loads = [mbs.AddLoad(ii.LoadCoordinate(markerNumber=m, load=0.0))
                       for m in self._sled_x_markers]
        gx, gy = p.gravity
        if gx or gy:
            self._gravity(gx, gy)
        mbs.SetPreStepUserFunction(self._pre_step)
        mbs.Assemble()
        self._index()

    def _coordinate(self, node: int, c: int) -> int:
        _, ii = _exudyn()
        return self.mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=node, coordinate=c))

    def _constrain(self, m0: int, m1: int, offset: float) -> None:
        _, ii = _exudyn()
        self.mbs.AddObject(ii.CoordinateConstraint(markerNumbers=[m0, m1], offset=offset))

    def _tie(self, node_a: int, node_b: int) -> None:
        """A revolute joint of two nodes: equal positions, slopes free."""
        for c in (0, 1):
            self._constrain(self._coordinate(node_a, c), self._coordinate(node_b, c), 0.0)

    def _beam(self, base, angle: float, length: float, n_elements: int) -> list[int]:
        nodes, elements = add_cable(self.mbs, self.params, base, angle, length, n_elements,
                                    self.stiffness_damping)
        self._elements += elements
        return nodes

    def _gravity(self, gx: float, gy: float) -> None:
        _, ii = _exudyn()
        mbs, p = self.mbs, self.params
        for element in self._elements:
            marker = mbs.AddMarker(ii.MarkerBodyMass(bodyNumber=element))
            mbs.AddLoad(ii.LoadMassProportional(markerNumber=marker, loadVector=[gx, gy, 0.0]))
        for node, mass in ((self.sled_nodes[0], p.sled_mass), (self.sled_nodes[1], p.sled_mass),
                           (self.tip_node, p.tip_mass)):
            marker = mbs.AddMarker(ii.MarkerNodePosition(nodeNumber=node))
            mbs.AddLoad(ii.Force(markerNumber=marker, loadVector=[mass * gx, mass * gy, 0.0]))

    def _index(self) -> None:
        """Index arrays into the ODE2 vector: sleds' x, each arm's [r_x, r_y, r'_x, r'_y]."""
        mbs = self.mbs
        self._ref = np.asarray(mbs.systemData.GetODE2Coordinates(
            configuration=_exudyn()[0].ConfigurationType.Reference))
        self._sled_index = np.array([mbs.GetNodeODE2Index(n) for n in self.sled_nodes])
        self._tip_index = mbs.GetNodeODE2Index(self.tip_node) + np.arange(2)
        self._lines = []
        self._curvature_maps = {}
        # per arm and component: the ODE2 indices of [r_0, r'_0, r_1, r'_1, ...]
        self._arm_gather = []
        for nodes in self.arm_nodes:
            first = np.array([mbs.GetNodeODE2Index(n) for n in nodes])
            self._arm_gather.append(np.stack([
                np.column_stack([first, first + 2]).reshape(-1),         # x, x'
                np.column_stack([first + 1, first + 3]).reshape(-1)]))   # y, y'
        self._probe = self._curvature_probe(self.curvature_points)
        self._arm_samples = tuple(
            (self._arm_gather[k], joint, pr.maps, pr.x, pr.u, pr.w, pr.theta)
            for k, (joint, pr) in enumerate(((self.n1_joint, self._projection[0]),
                                             (self.n2, self._projection[1]))))

    def _curvature_probe(self, points) -> tuple:
        """``exact_sample.curvature``'s arguments for the (arm, x) points: each point's arm's
        nodal indices (P, 2, W) and its Hermite weights for r' and r'' (P, W), padded to the
        longer arm's W = 2(N+1) with index 0 and weight 0."""
        p = self.params
        width = max(g.shape[1] for g in self._arm_gather)
        gather = np.zeros((len(points), 2, width), dtype=np.int64)
        slope, curve = np.zeros((len(points), width)), np.zeros((len(points), width))
        for k, (arm, x) in enumerate(points):
            if arm not in (1, 2):
                raise ValueError(f'curvature point on arm {arm}: the arms are 1 and 2')
            length, n = (p.arm1_length, self.n1) if arm == 1 else (p.arm2_length, self.n2)
            herm = _HermiteArm(length, n, [x])
            w = 2 * (n + 1)
            gather[k, :, :w] = self._arm_gather[arm - 1]
            slope[k, :w], curve[k, :w] = herm.slope[0], herm.curve[0]
        return gather, slope, curve

    def _settings(self):
        exu, _ = _exudyn()
        ss = exu.SimulationSettings()
        ti = ss.timeIntegration
        # the solver's step is endTime / numberOfSteps, and numberOfSteps is a 32-bit int
        # (1e6 s at 0.25 ms overflowed it: Newton failed at t = 0)
        ti.numberOfSteps = 2 ** 30
        ti.endTime = self.step * ti.numberOfSteps
        ti.adaptiveStep = False
        ti.verboseMode = 0
        ti.newton.relativeTolerance = self.params.exact['newton_relative_tolerance']
        ti.newton.absoluteTolerance = self.params.exact['newton_absolute_tolerance']
        ti.newton.useModifiedNewton = True
        ti.generalizedAlpha.spectralRadius = self.spectral_radius
        ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse   # banded: 2x faster
        ss.solution.file.write = False
        ss.solution.file.writeInitialValues = False
        return ss

    # --- stepping ----------------------------------------------------------------------------

    def reset(self, sled_position=None) -> None:
        """Undeformed at rest with the sleds at ``sled_position`` (default: home), t = 0.
        Raises LoopClosureError where the loop cannot close."""
        exu, _ = _exudyn()
        s1, s2 = self.params.home if sled_position is None else sled_position
        self._keep_jacobian = False
        self._build(float(s1), float(s2))
        self._failed = ''
        self._qv = None
        self._loads_per_step = False
        self._mass_matrix = None
        self.settings = self._settings()
        self.solver = exu.MainSolverImplicitSecondOrder()
        self.solver.InitializeSolver(self.mbs, self.settings)
        self.time = 0.0
        self._command = (0.0, 0.0)
        self.applied_force = (0.0, 0.0)
        if self.drives is not None:
            self.drives.reset()

    def _pre_step(self, mbs, t) -> bool:
        """Exudyn's hook before each step: at the first step of a solver run, the Newton
        Jacobian of the previous run is kept (see ``advance``); in a run of several steps, the
        drive forces and the friction at each step's start."""
        if self._keep_jacobian:
            self._keep_jacobian = False
            conv = self.solver.conv
            conv.jacobianUpdateRequested = False
            self.solver.conv = conv
        if self._loads_per_step:
            self._apply_loads()
        return True

    def _apply_loads(self) -> None:
        """The sled loads of the next step: the drives' output advanced over it and the
        friction at its start."""
        force = self.drives.advance(self._command, self.step) if self.drives is not None \
            else self._command
        self.applied_force = force
        mbs = self.mbs
        v = mbs.systemData.GetODE2Coordinates_t()
        for k in range(2):
            total = force[k]
            if self.friction is not None:
                total += self.friction.force(v[self._sled_index[k]])
            mbs.SetLoadParameter(self._loads[k], 'load', total)

    def advance(self, command, duration: float) -> None:
        """Integrate ``duration`` s (a whole number of steps) with the force command (F1, F2 in
        N) held at the drives' inputs. ValueError for a non-finite command; PlantFault when
        the solver fails (the plant then stays stopped until ``reset``)."""
        u0, u1 = float(command[0]), float(command[1])
        if not (math.isfinite(u0) and math.isfinite(u1)):
            raise ValueError(f'input must be finite, got [{u0}, {u1}] N')
        if self._failed:
            raise PlantFault(self._failed)
        self._command = (u0, u1)
        self._qv = None
        n_steps = max(1, int(round(duration / self.step)))
        it = self.solver.it
        it.startTime, it.endTime = self.time, self.time + n_steps * self.step
        # Each solver run starts by recomputing and factorizing the Newton Jacobian (most of a
        # one-period run); the hook keeps the previous run's instead, as one long run would:
        # modified Newton still updates it whenever it converges too slowly, so the solution
        # is the same to the Newton tolerance. (A run spanning all periods in a thread of its
        # own makes every step's hook wait for the GIL behind the caller's other threads: 25
        # periods/s with a ROS executor beside it.)
        # (a new solver has no Jacobian to keep before its first run)
        self._keep_jacobian = self.keep_jacobian and self.jacobian_updates > 0
        # one step per run (the default): its loads are set here, not in a Python callback
        self._loads_per_step = n_steps > 1
        if not self._loads_per_step:
            self._apply_loads()
        try:
            ok = self.solver.SolveSteps(self.mbs, self.settings)
        finally:
            self._keep_jacobian = False
        if not ok:
            self._failed = (f'exact plant: the solver failed near t = {self.time:.6f} s '
                            '(Newton did not converge)')
            raise PlantFault(self._failed)
        self.time = it.endTime

    @property
    def jacobian_updates(self) -> int:
        """Newton Jacobians computed and factorized since the last reset."""
        return int(self.solver.it.newtonJacobiCount)

    def close(self) -> None:
        """Release the solver (a plant is usable again after ``reset``)."""
        self.solver = None

    # --- outputs -----------------------------------------------------------------------------

    def _nodal(self, k: int, q: np.ndarray) -> np.ndarray:
        """Nodal [r_0, r'_0, r_1, r'_1, ...] of arm k per component (2, 2(N+1)) from the ODE2
        coordinates q (displacements from the reference)."""
        g = self._arm_gather[k]
        return self._ref[g] + q[g]

    def _coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """The ODE2 displacements and velocities of the current state (read once per state)."""
        if self._qv is None:
            sd = self.mbs.systemData
            self._qv = (np.asarray(sd.GetODE2Coordinates()),
                        np.asarray(sd.GetODE2Coordinates_t()))
        return self._qv

    def state(self) -> ExactState:
        """The current sample (see ExactState)."""
        q, v = self._coordinates()
        q_out, qd_out, tip, tip_velocity, kappa = sample(
            q, v, self._ref, self._sled_index, self._tip_index, *self._arm_samples, *self._probe)
        return ExactState(time=self.time, q=q_out, qd=qd_out, tip=tip, tip_velocity=tip_velocity,
                          applied_force=tuple(self.applied_force), curvature=kappa)

    def curvature(self, arm: int, x) -> np.ndarray:
        """Curvature (1/m, counter-clockwise positive) of arm ``arm`` (1 or 2) at distances x
        (m) from its base: (r' x r'') / |r'|^3 of the deformed centre line."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        key = (arm, x.tobytes())
        probe = self._curvature_maps.get(key)
        if probe is None:
            probe = self._curvature_maps[key] = self._curvature_probe([(arm, v) for v in x])
        return curvature(self._coordinates()[0], self._ref, *probe)

    def tip_angle(self) -> float:
        """Angle (rad, from +x) of arm 1's tangent at its tip."""
        slope = self._nodal(0, self._coordinates()[0])[:, -1]   # r' at x = L
        return math.atan2(float(slope[1]), float(slope[0]))

    def centerlines(self, points: int = 12) -> list[np.ndarray]:
        """Both arms' deformed centre lines, each (points, 2) in m (for visualization)."""
        q = self.mbs.systemData.GetODE2Coordinates()
        if len(self._lines) != 2 or self._lines[0].pos.shape[0] != points:
            self._lines = [_HermiteArm(length, n, np.linspace(0.0, length, points))
                           for length, n in ((self.params.arm1_length, self.n1),
                                             (self.params.arm2_length, self.n2))]
        return [line.pos @ self._nodal(k, q).T for k, line in enumerate(self._lines)]

    def energy(self) -> float:
        """Kinetic plus elastic energy (J): 1/2 v^T M v and 1/2 int (EA eps^2 + EI kappa^2) dx
        with the elements' own strain measures (Gauss quadrature, 7 points per element).
        Horizontal plane only (in-plane gravity is not included: ValueError)."""
        if any(self.params.gravity):
            raise ValueError('energy() does not include the potential of in-plane gravity')
        if self._mass_matrix is None:
            self._mass_matrix = self._system_mass_matrix()
            xg, wg = np.polynomial.legendre.leggauss(7)
            self._quadrature = []
            for length, n in ((self.params.arm1_length, self.n1),
                              (self.params.arm2_length, self.n2)):
                le = length / n
                x = ((np.arange(n)[:, None] + 0.5 + 0.5 * xg[None, :]) * le).reshape(-1)
                self._quadrature.append((_HermiteArm(length, n, x), np.tile(0.5 * le * wg, n)))
        q = self.mbs.systemData.GetODE2Coordinates()
        v = self.mbs.systemData.GetODE2Coordinates_t()
        energy = 0.5 * v @ self._mass_matrix @ v
        ea, ei = self.params.axial_stiffness, self.params.bending_stiffness
        for k, (herm, weight) in enumerate(self._quadrature):
            z = self._nodal(k, q)
            d1, d2 = z @ herm.slope.T, z @ herm.curve.T
            norm2 = d1[0] ** 2 + d1[1] ** 2
            eps = np.sqrt(norm2) - 1.0
            kappa = (d1[0] * d2[1] - d1[1] * d2[0]) / norm2
            energy += 0.5 * weight @ (ea * eps ** 2 + ei * kappa ** 2)
        return float(energy)

    def _system_mass_matrix(self) -> np.ndarray:
        """M of the ODE2 coordinates (constant for these elements), from a second plant of the
        same geometry so that the running solver is not touched."""
        exu, _ = _exudyn()
        twin = ExactPlant(self.params, friction=False, drives=False, damping=False,
                          sleds_locked=self.sleds_locked)
        settings = exu.SimulationSettings()
        settings.solution.file.write = False
        settings.staticSolver.verboseMode = 0
        solver = exu.MainSolverStatic()
        solver.InitializeSolver(twin.mbs, settings)
        solver.ComputeMassMatrix(twin.mbs)
        n = solver.GetODE2size()
        return np.asarray(solver.GetSystemMassMatrix())[:n, :n].copy()

    # --- analysis ----------------------------------------------------------------------------

    def natural_frequencies(self, count: int = 4) -> np.ndarray:
        """The lowest ``count`` natural frequencies (Hz) of the undamped system linearized at
        its current state (Exudyn's constrained eigenvalue problem)."""
        exu, _ = _exudyn()
        from exudyn.solver import ComputeODE2Eigenvalues
        q = self.mbs.systemData.GetODE2Coordinates()
        self.mbs.systemData.SetODE2Coordinates(q, configuration=exu.ConfigurationType.Initial)
        values, _ = ComputeODE2Eigenvalues(self.mbs, exu.SimulationSettings(),
                                           convert2Frequencies=True)
        values = np.sort(np.asarray(values))
        return values[values > 1e-3][:count]


# --- single-arm checks (validation against closed-form mechanics) ---------------------------

def _single_arm(params: RobotParameters, n_elements: int):
    """Arm 1 alone along +x from the origin, no end-effector: (mbs, nodes, settings helper)."""
    exu, ii = _exudyn()
    sc = exu.SystemContainer()
    mbs = sc.AddSystem()
    nodes, _ = add_cable(mbs, params, (0.0, 0.0), 0.0, params.arm1_length, n_elements)
    ground = mbs.AddNode(ii.NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
    grounded = mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))

    def fix(node: int, coordinate: int) -> None:
        m = mbs.AddMarker(ii.MarkerNodeCoordinate(nodeNumber=node, coordinate=coordinate))
        mbs.AddObject(ii.CoordinateConstraint(markerNumbers=[m, grounded]))
    return sc, mbs, nodes, fix


def _static_settings(params: RobotParameters, load_steps: int):
    exu, _ = _exudyn()
    ss = exu.SimulationSettings()
    ss.staticSolver.numberOfLoadSteps = load_steps
    ss.staticSolver.newton.relativeTolerance = params.exact['newton_relative_tolerance']
    ss.staticSolver.newton.absoluteTolerance = params.exact['newton_absolute_tolerance']
    ss.staticSolver.verboseMode = 0
    ss.solution.file.write = False
    return ss


def cantilever_tip_displacement(params: RobotParameters, tip_load: float,
                                n_elements: int | None = None) -> np.ndarray:
    """Tip displacement [dx, dy] (m) of arm 1 alone, clamped at its base, without the
    end-effector, under a transverse dead load ``tip_load`` (N) at its tip: dx along the
    undeformed arm, dy across it (in the load's direction). Static, large deflection."""
    exu, ii = _exudyn()
    n = n_elements or int(params.exact['arm1_elements'])
    sc, mbs, nodes, fix = _single_arm(params, n)
    fix(nodes[0], 0)
    fix(nodes[0], 1)
    fix(nodes[0], 3)                      # slope r'_y = 0: clamped
    tip = mbs.AddMarker(ii.MarkerNodePosition(nodeNumber=nodes[-1]))
    mbs.AddLoad(ii.Force(markerNumber=tip, loadVector=[0.0, tip_load, 0.0]))
    mbs.Assemble()
    if not exu.SolveStatic(mbs, _static_settings(params, 20)):
        raise PlantFault(f'static solve of the cantilever failed (tip load {tip_load} N)')
    position = mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Position)
    return np.array([position[0] - params.arm1_length, position[1]])


def axially_loaded_frequency(params: RobotParameters, axial_force: float,
                             n_elements: int | None = None) -> float:
    """First bending frequency (Hz) of arm 1 alone, pinned at both ends, without the
    end-effector, under the axial end load ``axial_force`` (N, tension positive)."""
    exu, ii = _exudyn()
    n = n_elements or int(params.exact['arm1_elements'])
    sc, mbs, nodes, fix = _single_arm(params, n)
    fix(nodes[0], 0)
    fix(nodes[0], 1)
    fix(nodes[-1], 1)
    end = mbs.AddMarker(ii.MarkerNodePosition(nodeNumber=nodes[-1]))
    mbs.AddLoad(ii.Force(markerNumber=end, loadVector=[axial_force, 0.0, 0.0]))
    mbs.Assemble()
    if not exu.SolveStatic(mbs, _static_settings(params, 4)):
        raise PlantFault(f'static solve under {axial_force} N failed')
    from exudyn.solver import ComputeODE2Eigenvalues
    mbs.systemData.SetODE2Coordinates(mbs.systemData.GetODE2Coordinates(),
                                      configuration=exu.ConfigurationType.Initial)
    values, _ = ComputeODE2Eigenvalues(mbs, exu.SimulationSettings(), convert2Frequencies=True)
    values = np.sort(np.asarray(values))
    return float(values[values > 1e-3][0])


def exact_report(params: RobotParameters | None = None, tip_loads=(0.1, 0.3, 1.0)) -> dict:
    """The exact plant's part of the model report: natural frequencies at home (sleds locked
    and free, Hz) and arm 1's large deflection as a cantilever under transverse tip loads."""
    params = params or default_parameters()
    frequencies = {}
    for key, locked in (('frequencies_hz', True), ('frequencies_free_sleds_hz', False)):
        plant = ExactPlant(params, friction=False, drives=False, damping=False,
                           sleds_locked=locked)
        frequencies[key] = plant.natural_frequencies(4).tolist()
        plant.close()
    return {
        **frequencies,
        'elements': [int(params.exact['arm1_elements']), int(params.exact['arm2_elements'])],
        'large_deflection': [{'tip_load_n': float(f),
                              'tip_displacement_m': cantilever_tip_displacement(params, f)
                              .tolist()} for f in tip_loads],
    }
