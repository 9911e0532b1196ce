"""Names and QoS of the lambda robot's ROS 2 interface, shared by every node and tool.

The robot (simulated or real) publishes its sensor samples and takes commands on these topics;
the simulator also publishes the true state (ground truth, for evaluation). The controller,
trajectory, recorder and player use the same definitions, so they cannot drift apart.
"""
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

SENSOR_TOPIC = '/lambda/sensors'             # SensorSample: the controllers' input
GROUND_TRUTH_TOPIC = '/lambda/ground_truth'  # RobotState: the true state, evaluation only
ESTIMATE_TOPIC = '/lambda/estimate'          # StateEstimate: the controller's estimate
COMMAND_TOPIC = '/lambda/command'
# every Nth sample of a 1 kHz topic (default 100 Hz), the same message type, for monitoring:
# trajectory feedback, dashboards, the live view (which then never takes the 1 kHz stream)
GROUND_TRUTH_MONITOR_TOPIC = '/lambda/ground_truth_monitor'
SENSOR_MONITOR_TOPIC = '/lambda/sensors_monitor'
COMMAND_MONITOR_TOPIC = '/lambda/command_monitor'
MONITOR_TWINS = {GROUND_TRUTH_TOPIC: GROUND_TRUTH_MONITOR_TOPIC,
                 SENSOR_TOPIC: SENSOR_MONITOR_TOPIC,
                 COMMAND_TOPIC: COMMAND_MONITOR_TOPIC}
REFERENCE_TOPIC = '/lambda/reference'
CONTROLLER_STATUS_TOPIC = '/lambda/controller_status'
LOOP_STATISTICS_TOPIC = '/lambda/loop_statistics'
JOINT_STATES_TOPIC = '/joint_states'
MARKERS_TOPIC = '/lambda/markers'
DIAGNOSTICS_TOPIC = '/diagnostics'
CLOCK_TOPIC = '/clock'
# std_msgs/String, latched: the robot's resolved parameter set as JSON
# (RobotParameters.to_json), so that a recording says which robot it holds
ROBOT_PARAMETERS_TOPIC = '/lambda/robot_parameters'
# std_msgs/String, latched, JSON: the controller as it runs (law, estimator, gains, the resolved
# controllers.yaml; again when a gain is set) and the trajectory node's paths file with the
# newest goal's path (lambda_common.messages.provenance.advertise_json)
CONTROLLER_PARAMETERS_TOPIC = '/lambda/controller_parameters'
PATH_PARAMETERS_TOPIC = '/lambda/path_parameters'
# tf2_msgs/TFMessage: the robot's frames (lambda_common.messages.frames) beside the ground-truth
# monitor, and the static ones once, latched (latched_qos, as tf2's static broadcaster)
TF_TOPIC = '/tf'
TF_STATIC_TOPIC = '/tf_static'
RESET_SERVICE = '/lambda/reset'
ACKNOWLEDGE_SERVICE = '/lambda/acknowledge'   # std_srvs/Trigger: clears a drive trip
FOLLOW_PATH_ACTION = '/lambda/follow_path'

JOINT_NAMES = ['sled1', 'sled2', 'arm1_base', 'arm2_base']


LOOP_RELIABILITY = ('auto', 'reliable', 'best_effort')


def loop_qos(deadline_s: float | None = None, reliability: str = 'reliable',
             simulated_time: bool = False) -> QoSProfile:
    """1 kHz loop topics (sensors, ground truth, command, estimate, status): depth 10 (depth 1
    loses a few % of samples across processes), volatile; optional deadline for stale-stream
    detection.

    reliability: 'reliable' (publishers always are, so that the recorder gets every sample),
    'best_effort', or 'auto' for the loop's own subscriptions: best effort in real time (over a
    lossy network a repaired sample comes too late to be used and holds back the newer ones
    behind it; the robot holds the last command instead), reliable on simulated time (lockstep
    waits for every sample: determinism).
    """
    if reliability not in LOOP_RELIABILITY:
        raise ValueError(f'reliability must be one of {LOOP_RELIABILITY}, got {reliability!r}')
    best_effort = reliability == 'best_effort' or (reliability == 'auto' and not simulated_time)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                     reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                     else ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    if deadline_s:
        qos.deadline = Duration(seconds=deadline_s)
    return qos


def reference_qos(writer: bool = False) -> QoSProfile:
    """Reference samples arrive in bursts ahead of time: reliable and deep enough for a burst
    (1000 chunks: 20 s of references). The writer (``writer``) keeps them TRANSIENT_LOCAL, so
    a recorder whose match came late (discovery over a lossy link takes seconds) still gets
    the whole goal: the recorder mirrors the writer's durability, as rosbag2 does. The readers
    that steer the robot stay VOLATILE: after a restart they must not take past references."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if writer
                      else DurabilityPolicy.VOLATILE)


def latched_qos() -> QoSProfile:
    """A description published once (the robot's parameters): reliable, depth 1, transient
    local, so that a reader (the recorder) that matches later still gets it."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def slow_qos() -> QoSProfile:
    """Joint states, markers, diagnostics, statistics: reliable, depth 10."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def monitor_qos(simulated_time: bool = False) -> QoSProfile:
    """Subscriptions to the 100 Hz ground-truth monitor (the goal's metrics, liveness):
    reliable. On simulated time depth 1000 (10 s of samples): lockstep outpaces real time and a
    reader whose executor stalls must lose none (determinism). In real time depth 10, as
    slow_qos: over a lossy link a deep reliable reader holds every newer sample back behind a
    lost one until it is repaired (seconds), and the stream looks dead.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000 if simulated_time else 10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def clock_qos() -> QoSProfile:
    """/clock as rclpy's TimeSource subscribes to it (best effort would also match)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
