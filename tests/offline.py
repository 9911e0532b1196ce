"""The offline closed loop of a configuration, for comparing a deployment's run with it."""
from lambda_control import assembly
from lambda_control.closed_loop import run_closed_loop
from lambda_control.inversion import stable_inversion
from lambda_control.paths import make_path
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot


def offline_metrics(path_name: str, law: str, plant_model: str = 'exact', params=None) -> dict:
    """The metrics of the same run in the offline closed loop."""
    p = params or default_parameters()
    reduced = LambdaModel(p, 'reduced')
    traj = stable_inversion(reduced, make_path(path_name, reduced.tip_position(reduced.home()[0]),
                                                 sample_rate=p.control_rate))
    return run_closed_loop(simulated_robot(p, plant_model),
                           assembly.build(p, law, reduced=reduced), traj).metrics
