"""The stack as separate processes (`ros2 run`, the experiment's parameter file) and an
in-process probe that records what the robot publishes: for the fault tests."""
from __future__ import annotations

import contextlib
import json
import math
import pathlib
import shutil
import subprocess
import threading
import time

import rclpy
import yaml
from rclpy.action import ActionClient
from rclpy.experimental import EventsExecutor
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_srvs.srv import Trigger

from lambda_bringup.deployments import EXECUTABLES
from lambda_bringup.processes import NodeProcesses
from lambda_common.cdr import decode_actuator_command, decode_robot_state
from lambda_common.lifecycle import LifecycleClient
from lambda_common.stamps import to_seconds
from lambda_common.topics import (
    ACKNOWLEDGE_SERVICE,
    COMMAND_TOPIC,
    CONTROLLER_STATUS_TOPIC,
    FOLLOW_PATH_ACTION,
    GROUND_TRUTH_TOPIC,
    REFERENCE_TOPIC,
    RESET_SERVICE,
    loop_qos,
    reference_qos,
)
from lambda_dynamics.parameters import DEFAULT_PATH, default_parameters
from lambda_msgs.action import FollowPath
from lambda_msgs.msg import ActuatorCommand, ControllerStatus, ReferenceChunk, RobotState
from lambda_msgs.srv import ResetSimulator
from ros_helpers import ros_context, wait_for

ROS2 = shutil.which('ros2')
PRE_ACTUATION = 1.0      # paths.yaml: the motion starts this long after tracking starts
MID_MOTION_PATH = ('eight', {'duration': 6.0})    # 3x slower than paths.yaml's eight
INTO_MOTION = 1.5        # s into its motion: the sleds at 180-200 mm/s
LATE_BY = 2.0            # s after INTO_MOTION at most (the sleds still fast)
PARAMS = (pathlib.Path(__file__).resolve().parent.parent / 'ros2_ws' / 'src' / 'lambda_bringup'
          / 'config' / 'lambda.yaml')
FORCE_LIMIT = default_parameters().force_limit     # N: the parameter file's robot


def robot_file_without_late_stop(folder: pathlib.Path) -> pathlib.Path:
    """robot.yaml with the in-process loop's late stop off (``miss_share`` 1: never), written
    to ``folder``. Whether a loaded machine keeps the 1 ms period is wall-clock timing, which
    no test may depend on: a late stop deactivates the controller in the middle of a claim that
    is not about it. The late stop itself is tested on a test clock and with a plant made slow
    on purpose (lambda_control/test/test_control_loop.py)."""
    robot = yaml.safe_load(DEFAULT_PATH.read_text())
    robot['control']['late_stop']['miss_share'] = 1.0
    path = pathlib.Path(folder) / 'robot_without_late_stop.yaml'
    path.write_text(yaml.safe_dump(robot))
    return path


class Stack(NodeProcesses):
    """The stack's node processes (the experiment runner's supervisor), started by node name
    with the experiment's parameter file; logs in ``log_dir``. The in-process loop runs
    without its late stop unless a test gives its own robot file
    (``robot_file_without_late_stop``)."""

    def start_node(self, name: str, *params: str, kind: str | None = None,
                   prefix: tuple = (), env: dict | None = None) -> subprocess.Popen:
        """Start executable ``kind`` (default: ``name``) as node ``name`` with the parameter
        file and ``params`` ('key:=value'), behind the command ``prefix``, with ``env`` added
        to its environment."""
        package, executable = EXECUTABLES[kind or name]
        args = ['--params-file', str(PARAMS)]
        if kind and kind != name:
            args += ['-r', f'__node:={name}']
        if (kind or name) == 'control_loop' and \
                not any(p.startswith('robot_parameters:=') for p in params):
            params = (*params,
                      f'robot_parameters:={robot_file_without_late_stop(self.log_dir)}')
        for p in params:
            args += ['-p', p]
        return self.start(name, package, executable, args, prefix, env)


class Received:
    """Messages of one topic taken raw: the executor thread only keeps the receive time and
    the bytes, so a loaded test process keeps up with 1 kHz topics (decoded messages cost it
    enough to fall seconds behind and overflow the reader's queue); decoded into rows, by
    ``row(receive time, decode(bytes))``, when read."""

    def __init__(self, decode, row):
        self.decode, self.row = decode, row
        self.raw: list[tuple[float, bytes]] = []
        self.decoded: list = []
        self.lock = threading.Lock()

    def __call__(self, data: bytes) -> None:
        self.raw.append((time.monotonic(), data))      # list.append is atomic under the GIL

    def __len__(self) -> int:
        """Messages received so far; nothing decoded."""
        return len(self.raw)

    def rows(self) -> list:
        with self.lock:
            for t, data in self.raw[len(self.decoded):]:
                self.decoded.append(self.row(t, self.decode(data)))
            return self.decoded


def _state_row(t: float, m) -> tuple:
    """A RobotState (``decode_robot_state``'s fields: as rclpy message objects the 1 kHz ground
    truth costs a test process beside a stack that fills the cores more than it gets) as
    (receive time, counter, applied force, status, sled velocity, all finite, stamp)."""
    force, velocity = m.applied_force.tolist(), m.sled_velocity.tolist()
    values = (m.sled_position.tolist() + velocity + m.joint_angle.tolist()
              + m.joint_rate.tolist() + m.elastic_position.tolist()
              + m.elastic_velocity.tolist() + m.tip_position.tolist()[:2] + force)
    return (t, m.counter, tuple(force), m.status, tuple(velocity),
            all(map(math.isfinite, values)), to_seconds(m))


class Probe:
    """Records states, commands and controller status (with the monotonic receive time); sends
    goals, resets and lifecycle requests.

    Two nodes, each with its own executor thread: the data node takes 2 kHz of samples and a
    loaded machine leaves it seconds behind; the request node's answers (actions, services)
    would otherwise wait behind that backlog (lifecycle requests timed out after 120 s)."""

    def __init__(self, ctx):
        self.node = rclpy.create_node('fault_probe', context=ctx)
        # deep queues: the middleware keeps receiving while this (test) process's Python
        # stalls, so a stall delays the probe's receive times but loses no sample
        qos = loop_qos()
        qos.depth = 10000
        self._states = Received(decode_robot_state, _state_row)
        self._commands = Received(decode_actuator_command, lambda t, m: (
            t, m.state_counter, tuple(m.force.tolist())))
        self._status = Received(lambda data: deserialize_message(data, ControllerStatus),
                                lambda t, m: (t, m.mode, to_seconds(m.header.stamp)))
        for msg_type, topic, received in ((RobotState, GROUND_TRUTH_TOPIC, self._states),
                                          (ActuatorCommand, COMMAND_TOPIC, self._commands),
                                          (ControllerStatus, CONTROLLER_STATUS_TOPIC,
                                           self._status)):
            self.node.create_subscription(msg_type, topic, received, qos, raw=True)
        self.reference_end = None      # robot time (s) of the last reference sample received
        self.stop_start = None         # robot time (s) of the first stop sample received
        self.node.create_subscription(ReferenceChunk, REFERENCE_TOPIC, self._reference,
                                      reference_qos())
        self.requests = rclpy.create_node('fault_probe_client', context=ctx)
        self.action = ActionClient(self.requests, FollowPath, FOLLOW_PATH_ACTION)
        self.reset_client = self.requests.create_client(ResetSimulator, RESET_SERVICE)
        self.acknowledge_client = self.requests.create_client(Trigger, ACKNOWLEDGE_SERVICE)
        self.lifecycle = LifecycleClient(self.requests)
        self.goal_times = []     # (monotonic receive time, s into the horizon): last goal's
        self.goal_handle = None  # the last goal accepted
        self._stop = threading.Event()
        # requests are sent only while their executor does not spin: rclpy's action client
        # registers a future after sending, so a fast response could be lost (ros2/rclpy#1123)
        self._spin_lock = threading.Lock()
        self._request_waiting = threading.Event()
        # one C++ thread keeps up with 2 kHz of callbacks (a Python executor would drop states)
        self._executors = []
        for node, lock in ((self.node, None), (self.requests, self._spin_lock)):
            executor = EventsExecutor(context=ctx)
            executor.add_node(node)
            thread = threading.Thread(target=self._spin, args=(executor, lock), daemon=True)
            self._executors.append((executor, thread))
            thread.start()

    def _spin(self, executor, lock):
        never = Future()
        while not self._stop.is_set():
            if lock is None:
                executor.spin_until_future_complete(never, timeout_sec=0.05)
                continue
            if self._request_waiting.is_set():
                time.sleep(0.001)
                continue
            with lock:
                executor.spin_until_future_complete(never, timeout_sec=0.05)

    @contextlib.contextmanager
    def _paused(self):
        """The request executor paused while a request is sent. Python's Lock is not fair: a
        spin loop that takes it again at once starved the sending thread for up to 200 s under
        load."""
        self._request_waiting.set()
        try:
            with self._spin_lock:
                yield
        finally:
            self._request_waiting.clear()

    def _reference(self, m: ReferenceChunk) -> None:
        if m.time_offset:
            self.reference_end = to_seconds(m.header.stamp) + m.time_offset[-1]
        if self.stop_start is None and ReferenceChunk.PHASE_STOP in m.phase:
            self.stop_start = to_seconds(m.header.stamp) + \
                m.time_offset[list(m.phase).index(ReferenceChunk.PHASE_STOP)]

    @property
    def states(self) -> list:
        """(receive time, counter, force, status, sled velocity, all finite, stamp in s) per
        ground-truth sample, in the order received."""
        return self._states.rows()

    @property
    def commands(self) -> list:
        """(receive time, state counter, force) per command."""
        return self._commands.rows()

    @property
    def state_count(self) -> int:
        """States received so far, the length ``states`` will have: nothing decoded, so it
        costs nothing right before a timed action (decoding seconds of states first delays
        the action, on a loaded machine once past the end of the motion it was timed in)."""
        return len(self._states)

    @property
    def command_count(self) -> int:
        """Commands received so far, like ``state_count``."""
        return len(self._commands)

    @property
    def status(self) -> list:
        """(receive time, mode, stamp in s) per controller status."""
        return self._status.rows()

    def first_status(self, mode: int, after: float, timeout: float,
                     stamped_after: float = -math.inf):
        """The first status (receive time, mode, stamp) in ``mode`` received after monotonic
        time ``after`` and stamped after ``stamped_after`` (robot time, s), waiting up to
        ``timeout`` s; None if none came."""
        def found():
            return next((s for s in self.status
                         if s[0] > after and s[1] == mode and s[2] > stamped_after), None)
        return found() if wait_for(lambda: found() is not None, timeout) else None

    def reference_readers(self) -> set:
        """Endpoint ids of the reference readers in the graph, as this probe sees it (its own
        reader among them)."""
        return {bytes(i.endpoint_gid)
                for i in self.node.get_subscriptions_info_by_topic(REFERENCE_TOPIC)}

    def connected(self, publishers=(GROUND_TRUTH_TOPIC,), subscribers=()) -> bool:
        return (all(self.node.count_publishers(t) >= 1 for t in publishers)
                and all(self.node.count_subscribers(t) >= 1 for t in subscribers))

    def send_goal(self, path: str, overrides: dict | None = None,
                  path_tolerance_mm: float = 0.0):
        """Sends a goal (``overrides``: {path parameter: value}; ``path_tolerance_mm`` as
        FollowPath's: 0 the default, negative none); returns the future of its result (None if
        not accepted in 30 s). Its feedback's ``time_s`` (s into the goal's horizon, by the
        newest robot state the trajectory node holds) is kept in ``goal_times``, with the
        monotonic time it arrived."""
        if not self.action.wait_for_server(timeout_sec=60):
            return None
        overrides = overrides or {}
        goal = FollowPath.Goal(path_name=path, parameter_names=list(overrides),
                               parameter_values=[float(v) for v in overrides.values()],
                               path_tolerance_mm=float(path_tolerance_mm))
        times = self.goal_times = []
        with self._paused():
            future = self.action.send_goal_async(
                goal, feedback_callback=lambda m: times.append((time.monotonic(),
                                                                m.feedback.time_s)))
        handle = wait_result(future, 30)
        if handle is None or not handle.accepted:
            return None
        self.goal_handle = handle
        with self._paused():
            return handle.get_result_async()

    def cancel(self) -> bool:
        """Cancel the last goal accepted; whether the server took the cancel (False: no answer
        in 30 s)."""
        with self._paused():
            future = self.goal_handle.cancel_goal_async()
        response = wait_result(future, 30)
        return response is not None and len(response.goals_canceling) == 1

    def reset(self) -> bool:
        if not self.reset_client.wait_for_service(timeout_sec=20):
            return False
        with self._paused():
            future = self.reset_client.call_async(ResetSimulator.Request(use_home=True))
        response = wait_result(future, 20)
        return response is not None and response.success

    def acknowledge(self) -> str:
        """The operator's acknowledge of a drive trip: the answer's message ('' if the service
        gave none in time)."""
        if not self.acknowledge_client.wait_for_service(timeout_sec=20):
            return ''
        with self._paused():
            future = self.acknowledge_client.call_async(Trigger.Request())
        response = wait_result(future, 20)
        return '' if response is None else response.message

    def close(self) -> None:
        self._stop.set()
        for executor, thread in self._executors:
            thread.join(5)
            executor.shutdown(timeout_sec=1.0)
        self.lifecycle.destroy()
        self.action.destroy()            # destroy_node leaves action clients alive
        self.requests.destroy_node()
        self.node.destroy_node()


def report(name: str, **figures) -> None:
    """Print a measured figure for the README's reliability table (shown with pytest -s)."""
    print(f'\nreliability {name}: ' + json.dumps(figures))


def wait_result(future, timeout: float):
    """The future's result, or None if it is not done within ``timeout`` s."""
    return future.result() if wait_for(future.done, timeout) else None


def start_motion(probe, attempts: int = 3):
    """Send the slow eight (MID_MOTION_PATH) and return in mid-motion, INTO_MOTION s after its
    motion started (up to LATE_BY later); returns the result future.

    Mid-motion is judged on the robot's side: by the goal's feedback, the time into the
    horizon of the newest state the trajectory node holds (it takes the robot's 100 Hz
    monitor beside the robot). This probe's own states and references cannot tell: under
    load it falls seconds behind the robot (more than 7 s, under two CPU hogs), and its
    request node, which receives the feedback, is not queued behind that backlog. The
    feedback reader is an endpoint of its own, matched on a loaded machine seconds after the
    others: a goal whose first feedback arrives after the moment runs its course, and the
    next one is sent (the eight ends where it starts); a goal that fails first fails the
    call, with its reason. The slow eight moves for 6 s; from INTO_MOTION to INTO_MOTION +
    LATE_BY into it the faster sled is above 125 mm/s in every 0.2 s (52 mm/s at the
    slowest instant, where the sleds turn). The goals it sent are reported."""
    # a retry of the set-up (a goal's feedback in its mid-motion), not of an assertion
    for attempt in range(1, attempts + 1):
        # without the path tolerance: a robot nobody controls any more leaves it within a
        # fraction of a second, and the goal would abort on that symptom before the stack
        # noticed the fault itself, which is what these tests check (the tolerance has its
        # own: tests/integration/test_closed_loop_ros.py)
        goal = probe.send_goal(*MID_MOTION_PATH, path_tolerance_mm=-1.0)
        assert goal is not None
        times = probe.goal_times
        def in_motion(times=times):
            return times and times[-1][1] >= PRE_ACTUATION + INTO_MOTION
        assert wait_for(lambda goal=goal: in_motion() or goal.done(), 60), \
            f'no feedback of the goal in mid-motion ({times[-1:]})'
        if not in_motion():
            result = goal.result().result
            if not result.success:       # whether the robot went on publishing, for triage
                now = time.monotonic()
                recent = sum(1 for t, *_ in probe.states if t > now - 3.0)
                raise AssertionError(f'the goal failed before its mid-motion (feedback '
                                     f'{times[-1:]}): {result.message}; this probe received '
                                     f'{recent} robot states in the last 3 s')
            continue              # its feedback came after its end: the next one
        if times[-1][1] <= PRE_ACTUATION + INTO_MOTION + LATE_BY:
            report('start_motion', goals_sent=attempt)
            return goal
        assert wait_result(goal, 60) is not None
    raise AssertionError(f'the feedback of {attempts} goals came after their mid-motion')


@contextlib.contextmanager
def running_stack(log_dir: pathlib.Path):
    """A Stack and a Probe on a private context; everything stopped afterwards."""
    stack = Stack(log_dir)
    with ros_context() as ctx:
        probe = Probe(ctx)
        try:
            yield stack, probe
        finally:
            stack.stop()
            probe.close()


__all__ = ['FORCE_LIMIT', 'INTO_MOTION', 'MID_MOTION_PATH', 'PRE_ACTUATION', 'Probe', 'ROS2',
           'Stack', 'report', 'running_stack', 'start_motion', 'wait_result']
