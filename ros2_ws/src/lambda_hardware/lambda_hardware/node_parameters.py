"""The simulated robot's (hardware stand-in's) parameters as every node that runs it declares
them: the simulator node and the control loop node (ROS-free lists; lambda_common.node declares
them). One definition: defaults, ranges and descriptions are the same in both deployments."""
from __future__ import annotations

from lambda_dynamics.parameters import ROBOT_PARAMETERS, Param

from .driver import PLANT_MODELS
from .supervisor import WATCHDOG_RAMP_TIME, WATCHDOG_TIMEOUT

ROBOT_PARAMS = (
    ROBOT_PARAMETERS,
    Param('plant_model', 'exact', 'exact (geometrically exact beams, drives, friction) or ffrf '
          '(the floating-frame plant: fast)', choices=PLANT_MODELS),
    Param('publish_ground_truth', True, 'publish the true state (/lambda/ground_truth and its '
          'decimated monitor); false: only what a real robot has, its sensors'),
    Param('watchdog_timeout', WATCHDOG_TIMEOUT, 's without a valid command before the ramp to '
          'zero (a controller stops commanding when its estimator is unhealthy)', 0.0005, 10.0),
    Param('watchdog_ramp_time', WATCHDOG_RAMP_TIME, 's of the linear force ramp to zero',
          0.0, 10.0),
    Param('joint_states_rate_hz', 100.0, 'rate of /joint_states', 1.0, 1000.0),
    Param('monitor_rate_hz', 100.0, 'rate of the decimated twins of the 1 kHz topics '
          '(/lambda/ground_truth_monitor, /lambda/sensors_monitor; the control loop also '
          '/lambda/command_monitor)', 1.0, 1000.0),
    Param('markers_rate_hz', 30.0, 'rate of /lambda/markers', 0.1, 100.0),
    Param('diagnostics_rate_hz', 1.0, 'rate of /diagnostics and /lambda/loop_statistics',
          0.1, 10.0),
    Param('clock_rate_hz', 100.0, 'lockstep: rate of /clock in simulated time (every node on '
          'sim time takes each /clock message in Python; the loop itself runs on the stamps '
          'of the state samples)', 1.0, 5000.0),
)
