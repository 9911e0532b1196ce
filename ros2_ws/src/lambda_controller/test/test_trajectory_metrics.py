"""The trajectory node's goal metrics (ROS-free parts): how many monitor samples a goal lost."""
from lambda_controller.trajectory_node import monitor_coverage


def test_the_goal_metrics_say_how_many_monitor_samples_were_lost():
    assert monitor_coverage([10, 20, 30, 40]) == (4, 4)
    assert monitor_coverage([10, 20, 50, 60, 70]) == (5, 7)         # 30 and 40 lost
    assert monitor_coverage([0, 10, 40, 50, 80, 90]) == (6, 10)     # most steps are 10
    assert monitor_coverage([5]) == (1, 1) and monitor_coverage([]) == (0, 0)
    # a reset of the robot during the goal restarts the counter
    assert monitor_coverage([10, 20, 30, 0, 10, 30]) == (6, 7)      # 20 of the second run lost
