"""The robot's sensors as the hardware stand-in produces them from the plant's true motion.

What is measured (layout and noise: robot.yaml, ``sensors:``; message: lambda_msgs/SensorSample):

- sled encoders: positions s1, s2 (m) quantized to ``encoder_resolution``; no velocities;
- strain gauges: surface bending strain eps = (h/2) kappa at points along the arms (h: strip
  thickness, kappa: curvature of the deformed centre line, positive for counter-clockwise
  bending), from the plant's actual deformation (every mode it has shows up: spillover), through
  a first-order anti-alias filter, plus white noise and a constant offset per gauge;
- optionally a 2-axis accelerometer at arm 1's tip, axes along and across the arm's tangent at
  the tip (specific force: acceleration minus in-plane gravity, m/s^2), white noise;
- the drives' force over the period that ended at the sample (N): what a drive reports from its
  current measurement (the command it actually executed: after saturation, watchdog ramp and
  its own lag). The observer takes it as the model's input, so a late command cannot mislead
  it.

The anti-alias filter is discretized at the control period (the model sees the plant once per
period). Offsets and noise come from ``seed`` and restart with every reset (a run);
``ideal: true`` gives the exact values. ROS-free.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lambda_dynamics.parameters import RobotParameters


@dataclass(frozen=True)
class SensorLayout:
    """Where the sensors are and how good they are (SI units; see the module docstring).

    gauge_arm (G,) arm 1 or 2 of each strain gauge; gauge_x (G,) its distance from the arm's
    base joint in m; half_thickness h/2 in m (strain = half_thickness * curvature).
    """

    gauge_arm: tuple
    gauge_x: tuple
    half_thickness: float
    encoder_resolution: float
    gauge_noise: float
    gauge_offset: float
    filter_corner_hz: float
    accelerometer: bool
    accelerometer_noise: float
    ideal: bool
    seed: int

    @classmethod
    def from_parameters(cls, params: RobotParameters) -> SensorLayout:
        s = params.sensors
        g = s['strain_gauges']
        lengths = {1: params.arm1_length, 2: params.arm2_length}
        return cls(gauge_arm=tuple(int(a) for a in g['arm']),
                   gauge_x=tuple(float(f) * lengths[int(a)] for a, f in zip(g['arm'],
                                                                          g['position'])),
                   half_thickness=0.5 * params.thickness,
                   encoder_resolution=float(s['encoder_resolution']),
                   gauge_noise=float(g['noise']), gauge_offset=float(g['offset']),
                   filter_corner_hz=float(g['filter_corner']),
                   accelerometer=bool(s['accelerometer']['enabled']),
                   accelerometer_noise=float(s['accelerometer']['noise']),
                   ideal=bool(s['ideal']), seed=int(s['seed']))

    @property
    def n_gauges(self) -> int:
        return len(self.gauge_arm)

    def gauges_on(self, arm: int) -> np.ndarray:
        """Indices of the gauges on ``arm`` (1 or 2)."""
        return np.array([k for k, a in enumerate(self.gauge_arm) if a == arm], dtype=int)

    def filter_gain(self, period: float) -> float:
        """alpha of the gauges' anti-alias filter at ``period`` (s): filtered += alpha (strain -
        filtered) once per sample; 1 (no filter) for ideal sensors."""
        if self.ideal:
            return 1.0
        return 1.0 - math.exp(-2.0 * math.pi * self.filter_corner_hz * period)

    def strain_matrix(self, model) -> np.ndarray:
        """(G, n_e) surface strain per elastic coordinate of a floating-frame model
        (lambda_dynamics.model.LambdaModel; its coordinates q[4:]) at each gauge: strain =
        strain_matrix @ q[4:]. A gauge on an arm without shape functions gets a zero row."""
        rows = np.zeros((self.n_gauges, model.n - 4))
        for arm, sl in ((model.arm1, model.eta1), (model.arm2, model.eta2)):
            on = self.gauges_on(int(arm.name[-1]))
            if on.size and arm.n_modes:
                rows[on, sl.start - 4:sl.stop - 4] = \
                    self.half_thickness * arm.curvature_matrix(np.array(self.gauge_x)[on])
        return rows


@dataclass(frozen=True)
class SensorReading:
    """One sample of every sensor, taken at ``time`` (s).

    sled_position (2,) m; strain (G,) (dimensionless, the layout's gauges in order);
    acceleration (2,) m/s^2 in the tip frame, or (0,) without the accelerometer; drive_force
    (2,) N over the period that ended at ``time``.
    """

    time: float
    sled_position: np.ndarray
    strain: np.ndarray
    acceleration: np.ndarray
    drive_force: np.ndarray


class SensorModel:
    """Turns true values into sensor readings, sample by sample (one instance per run).

    period: s between samples (the control period: the filter's discretization and the
    accelerometer's differencing interval).
    """

    def __init__(self, layout: SensorLayout, period: float, gravity=(0.0, 0.0)):
        self.layout = layout
        self.period = float(period)
        self.gravity = np.asarray(gravity, dtype=float)
        self._alpha = layout.filter_gain(self.period)
        self.reset(np.zeros(layout.n_gauges))

    def reset(self, strain) -> None:
        """A new run: the filter settled at ``strain`` (G,), the accelerometer's history
        forgotten, the noise restarted from the seed (so a run after a plant reset repeats
        sample for sample); the offsets are the seed's first draw, the same in every run."""
        lay = self.layout
        self._rng = np.random.default_rng(lay.seed)
        self.offsets = np.zeros(lay.n_gauges) if lay.ideal \
            else lay.gauge_offset * self._rng.standard_normal(lay.n_gauges)
        self._filtered = np.array(strain, dtype=float)
        self._tip_velocity = None

    def sample(self, time: float, sled_position, strain, drive_force=(0.0, 0.0),
               tip_velocity=None, tip_angle: float = 0.0) -> SensorReading:
        """Readings from true sled positions (2,) m, surface strains (G,), the drives' force
        (2,) N and, with the accelerometer, the tip velocity (2,) m/s in the rail frame and the
        tip tangent's angle (rad): the acceleration is the velocity's change over the last
        period."""
        lay = self.layout
        strain = np.asarray(strain, dtype=float)
        self._filtered += self._alpha * (strain - self._filtered)
        s = np.asarray(sled_position, dtype=float)
        if lay.ideal:
            encoders, strains = s.copy(), self._filtered.copy()
        else:
            res = lay.encoder_resolution
            encoders = np.round(s / res) * res if res > 0 else s.copy()
            strains = self._filtered + self.offsets \
                + lay.gauge_noise * self._rng.standard_normal(lay.n_gauges)
        acceleration = np.zeros(0)
        if lay.accelerometer:
            v = np.asarray(tip_velocity, dtype=float)
            a = np.zeros(2) if self._tip_velocity is None \
                else (v - self._tip_velocity) / self.period
            self._tip_velocity = v.copy()
            f = a - self.gravity
            c, n = math.cos(tip_angle), math.sin(tip_angle)
            acceleration = np.array([c * f[0] + n * f[1], -n * f[0] + c * f[1]])
            if not lay.ideal:
                acceleration += lay.accelerometer_noise * self._rng.standard_normal(2)
        return SensorReading(time=float(time), sled_position=encoders, strain=strains,
                             acceleration=acceleration,
                             drive_force=np.array(drive_force, dtype=float))


__all__ = ['SensorLayout', 'SensorModel', 'SensorReading']
