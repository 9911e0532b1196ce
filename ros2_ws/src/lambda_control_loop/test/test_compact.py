"""What the loop's forwarding thread pickles for the publisher process: plain Python values
only. A numpy scalar pickles far slower than a float (docs/realtime.md), in the thread that
shares the interpreter with the real-time loop."""
import numpy as np
import pytest

from lambda_control import assembly
from lambda_control.controller import Mode
from lambda_control_loop.publisher_process import PublisherSettings, compact
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot
from lambda_hardware.supervisor import CommandSupervisor

PARAMS = default_parameters()
PLAIN = (bool, int, float, str, type(None))


def plain_values_only(value, path=()) -> list:
    """The paths in ``value`` to anything but a plain scalar, list, tuple or dict."""
    if isinstance(value, (list, tuple)):
        return [p for i, v in enumerate(value) for p in plain_values_only(v, path + (i,))]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in plain_values_only(v, path + (k,))]
    return [] if type(value) in PLAIN else [(path, type(value).__name__)]


@pytest.mark.slow
def test_every_field_of_a_compact_record_is_a_plain_value():
    robot = simulated_robot(PARAMS, 'ffrf')
    loop = assembly.build(PARAMS, 'r-nlc').control_loop(
        robot, CommandSupervisor.for_robot(PARAMS, 0.005, 0.02, max_age=5),
        clock_mode='lockstep', outbox_size=1000, statistics_every=100, arms_every=50)
    layout = robot.sensor_layout
    settings = PublisherSettings(       # status and estimate in every record: all fields
        clock_mode='lockstep', control_law='r-nlc', estimator='ekf',
        publish_ground_truth=True, every={'joint_states': 10, 'monitor': 10, 'markers': 50,
                                          'diagnostics': 100, 'clock': 10},
        status_every=1, estimate_every=1, elastic_arm=robot.elastic_arm.tolist(),
        gauge_arm=list(layout.gauge_arm), gauge_x=list(layout.gauge_x), trail_points=300)
    records = [loop.step() for _ in range(300)]
    assert {r.decision.mode for r in records} >= {Mode.CALIBRATE, Mode.HOLD}
    items = [compact(r, loop.controller, settings, {'commands_rejected_in_window': 0})
             for r in records]
    assert all(item[7] is not None and item[8] is not None for item in items)
    assert sum(item[9] is not None for item in items) >= 2          # statistics windows
    assert sum(item[10] is not None for item in items) >= 5         # the arms' shapes
    assert [p for item in items for p in plain_values_only(item)] == []
    # the numbers are the record's
    last, r = items[-1], records[-1]
    assert last[4][1] == r.reading.sled_position.tolist()
    assert np.array_equal(last[5][1], r.sample.q)
