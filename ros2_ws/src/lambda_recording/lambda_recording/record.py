"""`ros2 run lambda_recording record`: records topics to an MCAP file rosbag2 can read.

Raw subscriptions (the CDR bytes as received); topics are picked up as soon as they appear in the
graph, with the reliability and durability their publishers offer (as rosbag2 does: the
references' transient local history reaches a recorder that matched after they were sent),
keeping all it has not taken yet: a writer that waits for its readers (lockstep,
lambda_common.pacing) is then held back by a recorder that fell behind, instead of overwriting.
A chunk is flushed at least every flush_period, so a killed recorder loses at most that;
SIGINT/SIGTERM close the file properly (summary, indexes, statistics) and rename it from
<output>.tmp to <output>, once the recorder has taken what the middleware still held for it
(up to drain_time; a starved recorder's backlog). The messages received per topic go into
the file's rosbag2 metadata (custom_data "messages_received") and are printed at the end. The
default topics include /lambda/loop_statistics, so every recording carries the timing of its
own run.

With count_lost_messages, the messages the middleware reports lost (a publisher's history
overwrote a sample before the recorder had it, or a best-effort gap) are counted per topic, as
rosbag2 does with the same QoS event (custom_data "messages_lost"). It is off by default:
rmw_fastrtps 8.4.3 (Jazzy) takes that event and reports a lost sample under two mutexes in
opposite orders (fixed upstream in ros2/rmw_fastrtps#890), so when samples were lost (over a
lossy link) the recorder deadlocked and its file was lost (caught
twice in 16 runs of the two-hosts tests). Loss is then seen, exactly, in the gaps of the state
counter (lambda_recording.run_analysis).
"""
from __future__ import annotations

import importlib
import json
import pathlib
import shlex
import sys

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from lambda_common.build_info import package_versions, source_commit
from lambda_common.node import LambdaNode, Param, ParameterError
from lambda_common.process import DRAIN_IDLE_TIME, run_node
from lambda_common.topics import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    CONTROLLER_PARAMETERS_TOPIC,
    CONTROLLER_STATUS_TOPIC,
    DIAGNOSTICS_TOPIC,
    ESTIMATE_TOPIC,
    GROUND_TRUTH_TOPIC,
    JOINT_STATES_TOPIC,
    LOOP_STATISTICS_TOPIC,
    MARKERS_TOPIC,
    PATH_PARAMETERS_TOPIC,
    REFERENCE_TOPIC,
    ROBOT_PARAMETERS_TOPIC,
    SENSOR_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
)

from .mcap_writer import RUN_METADATA, McapRecordingWriter, qos_yaml

RECORDER_METADATA = 'lambda_recorder'   # MCAP metadata: the recorder's command line, commit

DEFAULT_TOPICS = [SENSOR_TOPIC, GROUND_TRUTH_TOPIC, COMMAND_TOPIC, ESTIMATE_TOPIC,
                  REFERENCE_TOPIC, CONTROLLER_STATUS_TOPIC, LOOP_STATISTICS_TOPIC,
                  JOINT_STATES_TOPIC, MARKERS_TOPIC, DIAGNOSTICS_TOPIC, CLOCK_TOPIC,
                  ROBOT_PARAMETERS_TOPIC, CONTROLLER_PARAMETERS_TOPIC, PATH_PARAMETERS_TOPIC,
                  TF_TOPIC, TF_STATIC_TOPIC]

PARAMS = (
    Param('output', 'recording.mcap', 'MCAP file to write (written as <output>.tmp until done)'),
    Param('topics', DEFAULT_TOPICS, 'topics to record (each as soon as it appears)'),
    Param('flush_period', 0.2, 's: a chunk is closed and written at least this often',
          0.01, 10.0),
    Param('chunk_size', 65536, 'bytes: chunk size (small chunks keep writes short)',
          1024, 16777216),
    Param('compression', 'zstd', 'chunk compression', choices=('zstd', 'lz4', 'none')),
    Param('drain_time', 2.0, 's the recorder goes on taking what the middleware still holds for '
          'it after SIGINT/SIGTERM, until it is idle (no message for '
          f'{DRAIN_IDLE_TIME} s; a backlog on a loaded machine; publishers that still run keep '
          'it busy for all of it)', 0.0, 60.0),
    Param('run_description', '', 'JSON file with string pairs that say how the run was made '
          '(the experiment runner writes it: command line, commit, parameter files), stored as '
          f'the MCAP metadata record "{RUN_METADATA}"; empty: none'),
    Param('count_lost_messages', False, "count the middleware's message-lost events per topic "
          '(can deadlock the recorder with rmw_fastrtps 8.4.3, see the module docstring)'),
)


class RecorderNode(LambdaNode):
    def __init__(self, **kwargs):
        super().__init__('recorder', PARAMS, **kwargs)
        v = self.parameters
        try:
            self.out = McapRecordingWriter(v['output'], v['chunk_size'], v['compression'])
        except OSError as error:
            raise ParameterError(f"recorder: cannot write '{v['output']}': {error}") from None
        if v['run_description']:
            self.out.add_metadata(RUN_METADATA, read_run_description(v['run_description']))
        # what recorded it, in every recording (a plain `record` has no run description)
        self.out.add_metadata(RECORDER_METADATA, {
            'command_line': shlex.join(sys.argv), 'commit': source_commit(),
            'versions': json.dumps(package_versions())})
        self.wanted = list(v['topics'])
        self.subs = {}
        self.lost: dict[str, int] | None = {} if v['count_lost_messages'] else None
        self.closed = False
        self.error = ''
        self.drain_time = v['drain_time']
        self._taken_at_last_ask = -1
        self.create_timer(0.2, self.discover)
        self.create_timer(v['flush_period'], self.flush)
        self.discover()
        self.get_logger().info(f"recording {', '.join(self.wanted)} to {v['output']}")

    def discover(self) -> None:
        types = dict(self.get_topic_names_and_types())
        for topic in self.wanted:
            if topic in self.subs or topic not in types:
                continue
            type_name = types[topic][0]
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            # as rosbag2: reliable and transient local where every publisher offers it (a
            # transient local writer's history then reaches a recorder that matched late).
            # Keep all: a sample is acknowledged once it is in this history, so a full one
            # (a recorder that fell behind) is not overwritten but holds back a writer that
            # waits for its readers (the control loop in lockstep) and costs only the
            # samples a writer's own history dropped.
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                           for i in infos)
            kept = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                       for i in infos)
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                             reliability=ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if kept
                             else DurabilityPolicy.VOLATILE)
            try:
                self.out.add_topic(topic, type_name, qos_yaml([i.qos_profile for i in infos]))
            except (OSError, ValueError, LookupError) as error:
                self.get_logger().warning(f'not recording {topic} ({type_name}): {error}')
                self.wanted.remove(topic)
                continue
            events = None
            if self.lost is not None:
                self.lost[topic] = 0
                events = SubscriptionEventCallbacks(message_lost=self._loss_counter_for(topic))
            self.subs[topic] = self.create_subscription(
                message_class(type_name), topic, self._writer_for(topic), qos, raw=True,
                event_callbacks=events)

    def _loss_counter_for(self, topic):
        def callback(event) -> None:
            self.lost[topic] = event.total_count
        return callback

    def _writer_for(self, topic):
        clock = self.get_clock()

        def callback(data: bytes) -> None:
            if self.closed:
                return
            try:
                self.out.write(topic, data, clock.now().nanoseconds)
            except OSError as error:          # disk full: stop cleanly, keep what is written
                self.fail(f'write failed: {error}')
        return callback

    def draining(self) -> bool:
        if self._taken_at_last_ask < 0:
            self.get_logger().info(f'stopping: taking what the middleware still holds (up to '
                                   f'{self.drain_time} s, until idle)')
        taken = sum(self.out.counts.values())
        busy, self._taken_at_last_ask = taken != self._taken_at_last_ask, taken
        return busy and not self.closed

    def flush(self) -> None:
        if self.closed:
            return
        try:
            self.out.flush()
        except OSError as error:
            self.fail(f'flush failed: {error}')

    def fail(self, reason: str) -> None:
        """A write failed (disk full, file gone): close what can be closed and end the
        process with exit code 1 instead of recording nothing silently."""
        self.error = reason
        self.exit_code = 1
        self.get_logger().error(f'recorder stopping: {reason}')
        self.shutdown_hook()
        self.context.try_shutdown()

    def shutdown_hook(self) -> None:
        if self.closed:
            return
        self.closed = True
        custom = {'messages_received': json.dumps(self.out.counts)}
        if self.lost is not None:
            custom['messages_lost'] = json.dumps(self.lost)
        try:
            path = self.out.close(custom_data=custom)
            where = f'wrote {path}'
        except OSError as error:
            where = f'could not finish the file ({error}); partial data in {self.out.tmp}'
        counts = ', '.join(f'{t}: {n}' for t, n in self.out.counts.items()) or 'nothing'
        lost = (f'; lost (middleware events): {sum(self.lost.values())}'
                if self.lost is not None else '')
        print(f'recorder: {where}; messages received per topic: {counts}{lost}', flush=True)


def read_run_description(path) -> dict[str, str]:
    """The string pairs of a run description file (JSON object); ParameterError naming the
    file when it is unreadable or no such object."""
    try:
        data = json.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError) as error:
        raise ParameterError(f'recorder: run_description {path}: {error}') from None
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, str)
                                             for k, v in data.items()):
        raise ParameterError(f'recorder: run_description {path}: not an object of strings')
    return data


def message_class(type_name: str):
    """The Python class of 'pkg/msg/Type'."""
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def main(argv=None) -> int:
    return run_node(RecorderNode, argv)


if __name__ == '__main__':
    raise SystemExit(main())
