"""The robot says which robot it is: the simulator and the in-process control loop publish
their resolved robot parameters on /lambda/robot_parameters, latched, so that a recorder that
matches later (and so every recording) holds them; a drive trip is acknowledged on their
/lambda/acknowledge service."""
import pytest
import rclpy
import yaml
from std_msgs.msg import String
from std_srvs.srv import Trigger

from lambda_common.topics import ACKNOWLEDGE_SERVICE, ROBOT_PARAMETERS_TOPIC, latched_qos
from lambda_control_loop.control_loop_node import ControlLoopNode
from lambda_dynamics.parameters import DEFAULT_PATH, RobotParameters, load_parameters
from lambda_robot_sim.simulator_node import SimulatorNode
from ros_helpers import make_node, ros_context, spinning, wait_for


@pytest.mark.parametrize('node_class', [SimulatorNode, ControlLoopNode])
def test_the_robot_publishes_its_parameters_for_a_late_reader(tmp_path, node_class):
    robot = yaml.safe_load(DEFAULT_PATH.read_text())
    robot['arm1']['tip_mass'] = 0.12                       # not the default robot
    robot_file = tmp_path / 'robot.yaml'
    robot_file.write_text(yaml.safe_dump(robot))
    expected = load_parameters(robot_file)
    with ros_context() as ctx:
        node = make_node(node_class, ctx, plant_model='ffrf', gc_mode='default',
                         robot_parameters=str(robot_file))
        reader = rclpy.create_node('late_reader', context=ctx)
        received = []
        reader.create_subscription(String, ROBOT_PARAMETERS_TOPIC, received.append,
                                   latched_qos())
        acknowledge = reader.create_client(Trigger, ACKNOWLEDGE_SERVICE)
        try:
            with spinning(ctx, node, reader):
                assert wait_for(lambda: received, 30), 'the latched parameters never came'
                assert acknowledge.wait_for_service(timeout_sec=30)
                answer = acknowledge.call(Trigger.Request(), timeout_sec=30)
        finally:
            reader.destroy_node()
            node.destroy_node()
    robot_sent = RobotParameters.from_json(received[-1].data, 'received')
    assert robot_sent.hash == expected.hash and robot_sent.data['arm1']['tip_mass'] == 0.12
    assert answer is not None and answer.success and answer.message == 'no drive trip latched'
