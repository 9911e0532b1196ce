"""ROS-free flexible multibody model of the lambda robot.

Typical use::

    from lambda_dynamics import LambdaModel, FixedStepIntegrator, load_parameters
    plant = LambdaModel(load_parameters(), 'plant')     # 4 + 2 shape functions, damping
    reduced = LambdaModel(load_parameters(), 'reduced')  # q_i = [s1, s2, e1], for control
    sim = FixedStepIntegrator(plant)
    sim.advance([F1, F2], 0.001)
"""
from .model import LambdaModel, LoopClosureError, LoopFreeDynamics, SingularConfigurationError  # noqa: F401
from .parameters import (  # noqa: F401
                    ModelConfig,
                    ParameterError,
                    RobotParameters,
                    default_parameters,
                    load_parameters,
)
from .simulation import FixedStepIntegrator, PlantFault, simulate_reference  # noqa: F401
