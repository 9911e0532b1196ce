"""The simulated robot's limit switches: a sled that leaves the rail travel stops the robot
with the reason (both plants), and a robot inside the travel is not stopped; the exact plant's
Newton Jacobian in real time and offline."""
import numpy as np
import pytest

from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import PlantFault, check_limit_switches, simulated_robot

PARAMS = default_parameters()


def test_the_switches_trip_only_outside_the_travel():
    lo, hi = PARAMS.travel
    check_limit_switches(PARAMS, [lo, hi], 0.0)                 # at both ends: still inside
    with pytest.raises(PlantFault, match=r'sled 2 at 0\.7001 m left the rail travel'):
        check_limit_switches(PARAMS, [0.0, hi + 1e-4], 1.5)
    with pytest.raises(PlantFault, match='sled 1 .* at t = 2.000 s'):
        check_limit_switches(PARAMS, [lo - 1e-4, 0.35], 2.0)


@pytest.mark.parametrize('plant', ['ffrf', 'exact'])
def test_a_sled_driven_off_the_travel_stops_the_robot(plant):
    lo, hi = PARAMS.travel
    home = np.array(PARAMS.home)
    robot = simulated_robot(PARAMS, plant)
    # both sleds 5 mm from the upper end (the arms keep their shape), then pushed there together
    start = home + (hi - 0.005 - home[1])
    robot.reset(start)
    period = PARAMS.control_period
    with pytest.raises(PlantFault, match='limit switch: sled 2') as tripped:
        for _ in range(2000):
            robot.step((10.0, 10.0), period)
    s = robot.sample()
    # stopped in the period it crossed the end, not later
    assert hi < s.q[1] < hi + abs(s.qd[1]) * period + 1e-9
    assert 'sled 1' not in str(tripped.value) and s.q[0] < hi
    robot.close()

