"""The numbers of one model configuration that the equations of motion need, as plain floats.

Built by :class:`lambda_dynamics.model.LambdaModel` from the reduced arms; read by the generated
dynamics (``codegen``), from which every form of the equations (the model's full-coordinate and
loop-free API, the compiled kernels) comes.
"""
from __future__ import annotations

from dataclasses import dataclass

from .friction import Friction


@dataclass(frozen=True)
class ArmInvariants:
    """Floating-frame invariants of one arm in its chord frame (SI units).

    mass: m (kg); first_moment_x: S0x = int x dm (kg m); inertia: J0 = int x^2 dm about the base
    joint (kg m^2); sled_arm_mass: the arm's sled plus the arm (kg).
    """

    mass: float
    first_moment_x: float
    inertia: float
    sled_arm_mass: float


@dataclass(frozen=True)
class ElasticCoordinate:
    """One modal coordinate: its arm (0 or 1), sigma = int phi dm (kg), modal mass mu (kg),
    stiffness kappa (N/m), damping delta (N s/m) and s_omega = int x phi dm (kg m)."""

    arm: int
    sigma: float
    modal_mass: float
    modal_stiffness: float
    modal_damping: float
    s_omega: float


@dataclass(frozen=True)
class ModelInvariants:
    """Everything the loop-free equations of one configuration depend on.

    name: the configuration's name; joint_position a1 and arm2_length l2 (m) close the loop;
    gravity (g_x, g_y) in m/s^2; arms: both arms; elastic: the modal coordinates in q order;
    friction: None unless the configuration has sled friction.
    """

    name: str
    joint_position: float
    arm2_length: float
    gravity: tuple[float, float]
    arms: tuple[ArmInvariants, ArmInvariants]
    elastic: tuple[ElasticCoordinate, ...]
    friction: Friction | None
