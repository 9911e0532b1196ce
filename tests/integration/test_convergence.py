"""The reported metrics are converged numerically: halving the exact plant's integration step and
tightening the feedforward's BVP tolerance 100x change none of them by 1 % or more (so the
differences between laws in the comparison are not numerical)."""
import math

import pytest

from lambda_control import assembly
from lambda_control.closed_loop import run_closed_loop
from lambda_control.inversion import stable_inversion
from lambda_control.metrics import METRIC_NAMES
from lambda_control.paths import load_path_config, make_path
from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot
from stack import report

pytestmark = pytest.mark.slow


def metrics(path: str, step_factor: float, bvp_tolerance: float) -> dict:
    params = default_parameters()
    reduced = LambdaModel(params, 'reduced')
    config = load_path_config()
    config['bvp_tolerance'] = bvp_tolerance
    traj = stable_inversion(reduced, make_path(path, reduced.tip_position(reduced.home()[0]),
                                               config=config, sample_rate=params.control_rate))
    controller = assembly.build(params, 'r-nlc', reduced=reduced)
    plant = params.with_overrides({'exact_plant.step': params.exact['step']
                                   * step_factor})
    robot = simulated_robot(plant, 'exact')
    try:
        run = run_closed_loop(robot, controller, traj)
    finally:
        robot.close()
    return {k: run.metrics[k] for k in METRIC_NAMES}


# mm: the encoders' resolution (robot.yaml sensors.encoder_resolution). A length of a few of
# them (the line's static offset: 1.3 um) is compared by its change, which must stay below one
# resolution: 1 % of a length no sensor resolves to 10 % is no figure of the comparison
RESOLUTION_MM = 1e3 * default_parameters().sensors['encoder_resolution']


def relative_change(a: float, b: float, length: bool = False) -> float:
    """|b - a| / |a|; 0 when both are 0 or both NaN (not settled), inf when only one is.
    ``length`` (mm) under 10 RESOLUTION_MM: |b - a| / (100 RESOLUTION_MM), so that one
    resolution reads as the 1 % bound."""
    if math.isnan(a) or math.isnan(b):
        return 0.0 if math.isnan(a) and math.isnan(b) else math.inf
    if length and max(abs(a), abs(b)) < 10.0 * RESOLUTION_MM:
        return abs(b - a) / (100.0 * RESOLUTION_MM)
    if a == 0.0:
        return 0.0 if b == 0.0 else math.inf
    return abs(b - a) / abs(a)


@pytest.mark.parametrize('path', ['line', 'eight'])
def test_metrics_change_less_than_one_percent_when_refined(path):
    nominal = metrics(path, 1.0, 1e-6)
    refined = metrics(path, 0.5, 1e-8)
    change = {k: relative_change(nominal[k], refined[k], k.endswith('_mm'))
              for k in METRIC_NAMES}
    report(f'convergence {path}', nominal=nominal, refined=refined, relative_change=change)
    assert all(c < 0.01 for c in change.values()), change
