"""The model of robot.yaml (lambda_dynamics.config's validator): types, keys, ranges, and the
physical cross-checks of a parameter set that can describe a lambda robot."""
from __future__ import annotations

from typing import Annotated

from pydantic import Field, field_validator, model_validator

from .config import Finite, Model, NonNegative, Positive, StrictInt, invalid

Pair = Annotated[list[Finite], Field(min_length=2, max_length=2)]
Count = Annotated[int, Field(strict=True, ge=0)]


class Rail(Model):
    travel: Pair

    @model_validator(mode='after')
    def _ordered(self):
        lo, hi = self.travel
        if not lo < hi:
            raise invalid('travel', f'lower end {lo} must be below upper end {hi}')
        return self


class Friction(Model):
    enabled: bool
    viscous: NonNegative
    coulomb: NonNegative
    static: Finite
    stribeck_velocity: Positive
    smoothing_velocity: Positive

    @model_validator(mode='after')
    def _breakaway(self):
        if self.static < self.coulomb:
            raise invalid('static', 'must be at least sleds.friction.coulomb')
        return self


class Drive(Model):
    time_constant: NonNegative
    force_resolution: NonNegative
    max_slew_rate: Positive


class Sleds(Model):
    mass: Positive
    force_limit: Positive
    home: Pair
    friction: Friction
    drive: Drive


class Arm1(Model):
    length: Positive
    joint_position: Positive
    tip_mass: NonNegative

    @model_validator(mode='after')
    def _joint_inside(self):
        if self.joint_position >= self.length:
            raise invalid('joint_position', 'must lie inside arm 1 (below arm1.length)')
        return self


class Arm2(Model):
    length: Positive


class Section(Model):
    youngs_modulus: Positive
    density: Positive
    width: Positive
    thickness: Positive
    damping_ratio: NonNegative


class FE(Model):
    n_elements: Annotated[int, Field(strict=True, gt=0)]


class ModelConfiguration(Model):
    arm1_modes: Count
    arm2_modes: Count
    damping: bool
    friction: bool


class ExactPlant(Model):
    arm1_elements: Annotated[int, Field(strict=True, ge=2)]    # a node at the joint
    arm2_elements: Annotated[int, Field(strict=True, gt=0)]
    friction: bool
    drives: bool
    spectral_radius: Annotated[float, Field(strict=True, ge=0.0, le=1.0)]
    newton_relative_tolerance: Positive
    newton_absolute_tolerance: Positive
    step: Positive


class StrainGauges(Model):
    arm: list[StrictInt]                      # one entry per gauge, any number of gauges
    position: list[Finite]
    noise: NonNegative
    offset: NonNegative
    filter_corner: Positive

    @field_validator('arm')
    @classmethod
    def _arm(cls, value):
        for arm in value:
            if arm not in (1, 2):
                raise invalid('', f'1 or 2, got {arm!r}')
        return value

    @field_validator('position')
    @classmethod
    def _position(cls, value):
        for x in value:
            if not 0.0 <= x <= 1.0:
                raise invalid('', f'a fraction in [0, 1], got {x!r}')
        return value

    @model_validator(mode='after')
    def _one_entry_per_gauge(self):
        if len(self.arm) != len(self.position):
            raise invalid('', 'arm and position need one entry per gauge '
                              f'({len(self.arm)} and {len(self.position)} given)')
        return self


class Accelerometer(Model):
    enabled: bool
    noise: NonNegative


class Sensors(Model):
    ideal: bool
    seed: StrictInt
    encoder_resolution: NonNegative
    strain_gauges: StrainGauges
    accelerometer: Accelerometer


class LateStop(Model):
    miss_share: Annotated[float, Field(strict=True, gt=0.0, le=1.0)]
    window: Finite


class Control(Model):
    period: Positive
    # the command answering sample k is computed after t_k: it cannot act before t_(k+1)
    command_delay_samples: Annotated[int, Field(strict=True, ge=1)]
    late_stop: LateStop

    @model_validator(mode='after')
    def _window(self):
        if not self.late_stop.window >= self.period:
            raise invalid('late_stop.window', 'at least one control period')
        return self


class Simulation(Model):
    step: Positive


class RobotFile(Model):
    """robot.yaml."""

    rail: Rail
    sleds: Sleds
    arm1: Arm1
    arm2: Arm2
    section: Section
    fe: FE
    gravity: Pair
    models: dict[str, ModelConfiguration]
    exact_plant: ExactPlant
    sensors: Sensors
    control: Control
    simulation: Simulation

    @model_validator(mode='after')
    def _robot(self):
        period = self.control.period
        for key, step in (('simulation.step', self.simulation.step),
                          ('exact_plant.step', self.exact_plant.step)):
            steps = period / step
            if abs(steps - round(steps)) > 1e-9 * steps:
                raise invalid(key, f'{step} s does not divide control.period {period} s')
        lo, hi = self.rail.travel
        for i, s in enumerate(self.sleds.home):
            if not lo <= s <= hi:
                raise invalid('sleds.home', f'sled {i + 1} at {s} m is outside rail.travel')
        gap = abs(self.sleds.home[1] - self.sleds.home[0])
        a, b = self.arm1.joint_position, self.arm2.length
        if not abs(a - b) < gap < a + b:
            raise invalid('sleds.home', f'the loop cannot close at the home pose: sled distance '
                                        f'{gap} m is not between |arm1.joint_position - '
                                        f'arm2.length| = {abs(a - b)} m and their sum {a + b} m')
        for name, cfg in self.models.items():
            if cfg.arm1_modes + cfg.arm2_modes > 3 * self.fe.n_elements:
                raise invalid(f'models.{name}', 'more shape functions than FE degrees of freedom')
        for required in ('plant', 'reduced'):
            if required not in self.models:
                raise invalid(f'models.{required}', 'missing')
        # The stack is about the flexible end-effector arm: the reduced model's elastic
        # coordinate (q_i in R^3 for the controllers) is arm 1's first mode, and a plant coarser
        # than the model of the controllers would make the comparison meaningless.
        plant, reduced = self.models['plant'], self.models['reduced']
        if reduced.arm1_modes < 1:
            raise invalid('models.reduced.arm1_modes', 'must be at least 1 (the controllers '
                                                       'need the elastic coordinate of arm 1)')
        for arm in ('arm1_modes', 'arm2_modes'):
            if getattr(plant, arm) < getattr(reduced, arm):
                raise invalid(f'models.plant.{arm}', f'must be at least models.reduced.{arm} '
                                                     f'({getattr(reduced, arm)}), got '
                                                     f'{getattr(plant, arm)}')
        return self
