"""Identification of the sleds' friction on the robot, through its driver (ROS-free): slow
constant-velocity sweeps of each sled and a least-squares fit of the friction law.

Each sled in turn follows ramps s_d = s_0 + v t at a set of speeds, each speed forwards and then
backwards (so the sled returns), under a PD on its encoder while the other sled is held by the
same PD. After the velocity has settled, the drives' mean force over a window is the friction
at the window's mean velocity (the encoder's displacement over the window by its duration): at
a constant sled velocity nothing else takes force in steady state (the arms move as a
mechanism; their inertial forces at these speeds are some mN).

The fit is the plant's law itself (``lambda_dynamics.friction``: viscous + Coulomb with a
Stribeck peak, smooth sign) by ``scipy.optimize.least_squares`` in viscous, coulomb, static and
stribeck_velocity; the sign's smoothing_velocity is given, not fitted (the sweeps run above it,
where tanh is 1 to 1e-2 or better: they carry no information on it).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
from scipy.optimize import least_squares

from lambda_dynamics.friction import Friction
from lambda_dynamics.linear_analysis import natural_frequencies
from lambda_dynamics.model import LambdaModel

#: m/s: the sweep's speeds, each in both directions: from twice the smoothing velocity of the
#: plant's sign (2 mm/s) through the Stribeck drop (10 mm/s) to where viscous friction shows
DEFAULT_SPEEDS = (0.004, 0.006, 0.01, 0.015, 0.02, 0.03, 0.05, 0.08, 0.12)
FITTED = ('viscous', 'coulomb', 'static', 'stribeck_velocity')   # Friction's fields fitted


@dataclass(frozen=True)
class Sweep:
    """How the sleds are swept.

    ramp_time (s): the velocity's linear change from one speed to the next; window (s): the
    force and velocity averaged over it (both one period of the arms' first mode:
    ``for_first_mode``); speeds (m/s, > 0): each driven forwards then backwards; settle_time
    (s): after the ramp, before the window (the PD's own transient); position_gain (N/m),
    velocity_gain (N s/m): the sleds' PD on the encoders (its velocity the encoders'
    difference over one period).
    """

    ramp_time: float
    window: float
    speeds: tuple = DEFAULT_SPEEDS
    settle_time: float = 0.2
    position_gain: float = 2000.0
    velocity_gain: float = 150.0

    @classmethod
    def for_first_mode(cls, frequency: float, **options) -> Sweep:
        """Ramps and windows of one period of the arms' first mode (``frequency`` Hz, sleds
        held): a constant acceleration for one period leaves that mode at rest, and a window
        of one period averages out what vibration is left (with 0.1 s ramps and 0.3 s windows
        the vibration biased sled 2's viscous friction by a third)."""
        return cls(ramp_time=1.0 / frequency, window=1.0 / frequency, **options)

    def __post_init__(self):
        if not self.speeds or not all(np.isfinite(v) and v > 0 for v in self.speeds):
            raise ValueError(f'speeds: positive finite m/s, got {list(self.speeds)}')
        if len(set(self.speeds)) < len(FITTED):
            raise ValueError(f'speeds: at least {len(FITTED)} different ones for the fit, '
                             f'got {list(self.speeds)}')
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name != 'speeds' and not (np.isfinite(value) and value > 0):
                raise ValueError(f'{f.name}: must be positive and finite, got {value}')

    def displacement(self) -> float:
        """m a sled travels one way at the highest speed (it comes back on the way back)."""
        return max(self.speeds) * (self.ramp_time / 2 + self.settle_time + self.window)


@dataclass(frozen=True)
class SweepPoint:
    """The steady state of one sled at one commanded velocity: sled (1 or 2), commanded and
    measured mean velocity (m/s), the drives' mean force on the sled and its standard deviation
    over the window (N)."""

    sled: int
    commanded_velocity: float
    velocity: float
    force: float
    force_std: float


@dataclass(frozen=True)
class FrictionFit:
    """The fitted law and how well it explains the points: residuals (N, measured minus fitted
    force, one per point), their RMS (N)."""

    friction: Friction
    rms_residual: float
    residuals: tuple
    points: tuple

    def as_dict(self) -> dict:
        """JSON-ready: the parameters (Friction's fields), the RMS residual, the points each
        with its fitted force and residual."""
        law = self.friction
        return {'parameters': {f.name: getattr(law, f.name) for f in fields(Friction)},
                'rms_residual_n': self.rms_residual,
                'points': [{**asdict(p), 'fitted_force': p.force - r, 'residual': r}
                           for p, r in zip(self.points, self.residuals)]}


def sweep_leaves_workspace(params, start, sweep: Sweep) -> str:
    """Why ``sweep`` from the sled positions ``start`` (m, (2,)) would leave the rail or the
    workspace of the robot ``params`` (``RobotParameters.outside_workspace``: each sled goes
    forwards by ``sweep.displacement()`` first, then back); '' when it stays inside."""
    poses = np.array([start, start], dtype=float)
    poses += np.eye(2) * sweep.displacement()          # row k: sled k at its furthest
    return params.outside_workspace(poses)


def sweep_sleds(driver, period: float, sweep: Sweep) -> list[SweepPoint]:
    """Sweep sled 1, then sled 2 on ``driver`` (a ``RobotDriver``, at rest: it is stepped by
    ``period`` s with force commands); the points in the order driven."""
    points = []
    for sled in (0, 1):
        points += _sweep_one(driver, sled, period, sweep)
    return points


def _sweep_one(driver, sled: int, period: float, sweep: Sweep) -> list[SweepPoint]:
    """One sled's ramps at every speed, both directions, the other held; then back to rest."""
    reading = driver.measure()
    desired = np.array(reading.sled_position, dtype=float)    # the held positions, and the ramp
    previous = desired.copy()
    velocity = 0.0                                            # the ramp's velocity (m/s)
    kp, kd = sweep.position_gain, sweep.velocity_gain
    n_ramp, n_settle, n_window = (max(1, round(t / period)) for t in (
        sweep.ramp_time, sweep.settle_time, sweep.window))

    def run(target: float, samples: int, ramp: int = 0) -> tuple[list, list]:
        """``samples`` periods towards the velocity ``target`` (linearly over the first
        ``ramp``); the encoder positions and times read and the drives' forces reported."""
        nonlocal velocity, previous
        start, positions, times, forces = velocity, [], [], []
        for k in range(samples):
            velocity = target if k >= ramp else start + (target - start) * (k + 1) / ramp
            desired[sled] += velocity * period
            reading = driver.measure()
            position = np.asarray(reading.sled_position, dtype=float)
            rates = (position - previous) / period
            previous = position
            wanted = np.zeros(2)
            wanted[sled] = velocity
            driver.step(kp * (desired - position) + kd * (wanted - rates), period)
            after = driver.measure()
            positions.append(float(after.sled_position[sled]))
            times.append(float(after.time))
            forces.append(float(after.drive_force[sled]))
        return positions, times, forces

    points = []
    for speed in sweep.speeds:
        for v in (speed, -speed):
            run(v, n_ramp + n_settle, ramp=n_ramp)
            positions, times, forces = run(v, n_window)
            # the window's first reading is one period in: the displacement from the one before
            measured = (positions[-1] - positions[0]) / (times[-1] - times[0])
            points.append(SweepPoint(sled + 1, v, measured, float(np.mean(forces)),
                                     float(np.std(forces))))
    run(0.0, n_ramp + n_settle, ramp=n_ramp)       # to rest, held
    return points


def resisting_force(law: Friction, velocities) -> np.ndarray:
    """The force (N) the drives need against ``law`` at each velocity (m/s): -law.force."""
    return np.array([-law.force(float(v)) for v in velocities])


def fit_friction(points, smoothing_velocity: float) -> FrictionFit:
    """The friction law through ``points`` (``SweepPoint``s) by least squares, with the sign's
    ``smoothing_velocity`` (m/s) given; ValueError with fewer points than parameters."""
    points = tuple(points)
    if len({abs(p.commanded_velocity) for p in points}) < len(FITTED):
        raise ValueError(f'a friction fit needs points at {len(FITTED)} or more speeds')
    v = np.array([p.velocity for p in points])
    force = np.array([p.force for p in points])

    def law(x) -> Friction:      # x: viscous, coulomb, static - coulomb, stribeck_velocity
        x = [float(v) for v in x]
        return Friction(x[0], x[1], x[1] + x[2], x[3], float(smoothing_velocity))

    def residuals(x):
        return force - resisting_force(law(x), v)

    fast = np.abs(v) >= np.percentile(np.abs(v), 50)     # the upper half: Coulomb + viscous
    viscous, coulomb = np.polyfit(np.abs(v[fast]), np.abs(force[fast]), 1)
    start = [max(viscous, 0.0), max(coulomb, 0.0),
             max(np.abs(force).max() - coulomb, 0.0), 2.0 * np.abs(v).min()]
    # the Stribeck velocity between a tenth of the smoothing and the fastest sweep
    lower = [0.0, 0.0, 0.0, 0.1 * smoothing_velocity]
    upper = [np.inf, np.inf, np.inf, np.abs(v).max()]
    start = np.clip(start, lower, np.minimum(upper, 1e6))
    solution = least_squares(residuals, start, bounds=(lower, upper),
                             x_scale=[1.0, 1.0, 1.0, smoothing_velocity])
    r = residuals(solution.x)
    return FrictionFit(law(solution.x), float(np.sqrt(np.mean(r ** 2))),
                       tuple(float(e) for e in r), points)


def first_mode_frequency(params) -> float:
    """Hz: the first natural frequency of the controller's reduced model at home with the
    sleds held (``RobotParameters`` ``params``), what ``Sweep.for_first_mode`` takes."""
    return float(natural_frequencies(LambdaModel(params, 'reduced'))[0])


def identify(driver, period: float, smoothing_velocity: float, sweep: Sweep) -> dict:
    """Sweep both sleds of ``driver`` (``period`` s) and fit with the sign's
    ``smoothing_velocity`` (m/s): {'sleds': [fit of sled 1, of sled 2], 'both': one fit
    through every point} (``FrictionFit``s)."""
    points = sweep_sleds(driver, period, sweep)
    return {'sleds': [fit_friction([p for p in points if p.sled == n], smoothing_velocity)
                      for n in (1, 2)],
            'both': fit_friction(points, smoothing_velocity)}
