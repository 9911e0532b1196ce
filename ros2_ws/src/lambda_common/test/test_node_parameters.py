"""Parameters that behave at runtime: a runtime parameter set while the node runs applies (its
range and choices checked), every other one is read-only and its set is refused with the reason;
what the node reads is what was set."""
import os

import pytest
import rclpy
from rclpy.parameter import Parameter

from lambda_common.node import LambdaNode, Param

PARAMS = (
    Param('gain', 2.0, 'a runtime number', 0.0, 10.0, runtime=True),
    Param('mode', 'a', 'a runtime choice', choices=('a', 'b'), runtime=True),
    Param('model', 'x', 'read once, at start-up'),
)


class Node(LambdaNode):
    def __init__(self, **kwargs):
        super().__init__('parameters_test', PARAMS, **kwargs)
        self.changes = []

    def parameter_changed(self, name, value):
        self.changes.append((name, value))


@pytest.fixture
def node():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
    n = Node(context=ctx)
    try:
        yield n
    finally:
        n.destroy_node()
        rclpy.shutdown(context=ctx)


def test_a_runtime_parameter_applies_and_the_node_is_told(node):
    [result] = node.set_parameters([Parameter('gain', value=3.5)])
    assert result.successful
    assert node.parameters['gain'] == 3.5 and node.changes == [('gain', 3.5)]
    [result] = node.set_parameters([Parameter('mode', value='b')])
    assert result.successful and node.parameters['mode'] == 'b'


@pytest.mark.parametrize('name, value, words', [
    ('gain', 11.0, 'out of range'),                   # rclpy's range check
    ('mode', 'c', "must be one of a, b, got 'c'"),
    ('model', 'y', 'read-only'),
])
def test_a_refused_set_says_why_and_changes_nothing(node, name, value, words):
    before = dict(node.parameters)
    [result] = node.set_parameters([Parameter(name, value=value)])
    assert not result.successful and words in result.reason
    assert node.parameters == before and node.changes == []
    assert node.get_parameter(name).value == before[name]


def test_only_runtime_parameters_are_writable(node):
    described = {d.name: d.read_only for d in node.describe_parameters(
        ['gain', 'mode', 'model', 'executor'])}
    assert described == {'gain': False, 'mode': False, 'model': True, 'executor': True}
