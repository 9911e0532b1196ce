"""The node base class of the stack and its declared parameters: every parameter has a
descriptor (description, range or choices), and a parameter file with an unknown key, a wrong
type or a value out of range is refused at start-up with a message naming the key."""
from __future__ import annotations

from collections.abc import Sequence

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter as RclParameter
from rclpy.publisher import Publisher
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from lambda_dynamics.parameters import Param, ParameterError

__all__ = ['COMMON_PARAMS', 'LambdaNode', 'ManagedNode', 'Param', 'ParameterError',
           'declare_all', 'merge_params']


COMMON_PARAMS = (
    Param('executor', 'events', 'executor: events (rclpy.experimental.EventsExecutor, lowest '
          'overhead), single or multi', choices=('events', 'single', 'multi')),
    Param('cpu_affinity', [-1], 'CPU cores to pin this process to ([-1]: no pinning)'),
    Param('nice', 0, 'process niceness (negative needs privileges)', low=-20, high=19),
    Param('realtime_priority', 0, 'SCHED_FIFO priority of every thread of the process (1-99; '
          '0: the normal scheduler). Needs CAP_SYS_NICE; the kernel keeps 5 % of each second '
          'for other tasks (RT throttling)', low=0, high=99),
    Param('gc_mode', 'freeze', "garbage collector: 'freeze' (freeze start-up objects, disable "
          "automatic collections, collect young generations off the hot path) or 'default'",
          choices=('freeze', 'default')),
)


def merge_params(*lists: Sequence[Param]) -> tuple[Param, ...]:
    """The parameters of several lists (a node that composes what several libraries build), in
    order, each once; ValueError if two lists define one name differently."""
    merged: dict[str, Param] = {}
    for p in (p for params in lists for p in params):
        if merged.setdefault(p.name, p) != p:
            raise ValueError(f"parameter '{p.name}' is defined twice, differently")
    return tuple(merged.values())


def declare_all(node, params: Sequence[Param]) -> dict:
    """Declare every parameter with a descriptor; refuse unknown keys, wrong types, values out
    of range or not among the choices, naming the key. Returns {name: value}."""
    known = {p.name for p in params} | {'use_sim_time'}
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    for key in overrides:
        if key not in known:
            raise ParameterError(f"{node.get_name()}: unknown parameter '{key}'")
    values = {}
    for p in params:
        desc = ParameterDescriptor(description=p.description, read_only=not p.runtime)
        if p.low is not None:
            if isinstance(p.default, int) and not isinstance(p.default, bool):
                desc.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high),
                                                   step=0)]
            else:
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(p.low), to_value=float(p.high), step=0.0)]
        if p.choices:
            desc.additional_constraints = 'one of: ' + ', '.join(p.choices)
        try:
            value = node.declare_parameter(p.name, p.default, desc).value
        except (InvalidParameterTypeException, InvalidParameterValueException,
                ParameterException, TypeError) as error:
            raise ParameterError(f"{node.get_name()}: parameter '{p.name}': {error}") from None
        refused = not_a_choice(p, value)
        if refused:
            raise ParameterError(f'{node.get_name()}: {refused}')
        values[p.name] = value
    return values


def not_a_choice(p: Param, value) -> str:
    """Why ``value`` is not among the parameter's choices ('' if it is, or it has none)."""
    if not p.choices or value in p.choices:
        return ''
    return f"parameter '{p.name}' must be one of {', '.join(p.choices)}, got {value!r}"


class LambdaNode(Node):
    """Base of every node of the stack.

    Declares ``params`` and the process options (COMMON_PARAMS) with descriptors and refuses a
    bad parameter file (ParameterError, exit code 2 in ``process.run_node``). ``parameters``
    holds the declared values, ``process_options`` the ones ``run_node`` applies to the process.
    ``exit_code`` is the code the process ends with (a node that fails for good sets it and
    stops the process); ``shutdown_hook`` runs before the node is destroyed. A node that must
    take what the middleware still holds for it when asked to stop (the recorder) sets
    ``drain_time`` (s) and answers ``draining``.
    """

    def __init__(self, name: str, params: Sequence[Param], **kwargs):
        super().__init__(name, **kwargs)
        declared = tuple(COMMON_PARAMS) + tuple(params)
        self.parameters = declare_all(self, declared)
        self.process_options = self.parameters
        self.exit_code = 0
        self.drain_time = 0.0
        self._runtime = {p.name: p for p in declared if p.runtime}
        # after the declarations: rclpy calls these callbacks for each declaration too
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """A runtime parameter set while the node runs (rclpy has checked its type, range and
        that it is not read-only): its choices checked, then applied to ``parameters`` and
        passed to ``parameter_changed``; all or none of a request."""
        changed = [p for p in parameters if p.name in self._runtime]
        for p in changed:
            refused = not_a_choice(self._runtime[p.name], p.value) \
                or self.refuse_parameter(p.name, p.value)
            if refused:
                return SetParametersResult(successful=False, reason=refused)
        for p in changed:
            self.parameters[p.name] = p.value
            self.parameter_changed(p.name, p.value)
        return SetParametersResult(successful=True)

    def show_gains(self, gains: dict) -> None:
        """Set the float-array parameters ``gains`` ({name: values}; empty: left as they
        are) to what the node took, so that ``param get`` shows the gains in use."""
        self.set_parameters([RclParameter(name, RclParameter.Type.DOUBLE_ARRAY,
                                          [float(v) for v in values])
                             for name, values in gains.items() if len(values)])

    def refuse_parameter(self, name: str, value) -> str:
        """Why the runtime parameter ``name`` cannot be set to ``value`` ('' if it can): the
        node's own check beyond the descriptor's type, range and choices."""
        return ''

    def parameter_changed(self, name: str, value) -> None:
        """A runtime parameter (``Param.runtime``) was set to ``value``; ``parameters`` already
        holds it. Nodes that copied it elsewhere update that copy here."""

    def draining(self) -> bool:
        """Asked by ``run_node`` after each slice of spinning once a stop was requested:
        whether the node still took messages since it last answered (up to ``drain_time``)."""
        return False

    def shutdown_hook(self) -> None:
        """Called once by ``run_node`` when the process stops, before ``destroy_node``."""

    def begin_stop(self) -> float:
        """Called once by ``run_node`` when SIGINT or SIGTERM asks the process to stop, while
        the executor still spins: a node that moves the robot starts bringing it to rest and
        returns the seconds that takes (the process spins that long before it ends); 0 for
        the others."""
        return 0.0


STOP_HOLD_S = 0.5      # s a stopping node holds the robot (its arms' vibration decaying) before
                       # its process ends

MANAGED_PARAMS = (
    Param('autostart', True, 'configure and activate at start-up (false: wait for the '
          'lifecycle services, e.g. the experiment runner, to drive the transitions)'),
)


class ManagedNode(LambdaNode, LifecycleNode):
    """A managed (lifecycle) node of the stack, as ros2_control's hardware components and
    controllers are: ``configure`` loads and builds (files, models, publishers), ``activate``
    lets it act on the robot, ``deactivate`` takes that back safely, ``cleanup`` releases what
    configure built; the transitions are the lifecycle services (/<node>/change_state ...).

    Subclasses implement ``configure`` (raise ParameterError with the reason to fail: the node
    stays unconfigured and ``transition_error`` keeps the reason), ``activate``, ``deactivate``
    and ``release``; what configure creates and cleanup must destroy (publishers, subscriptions,
    services, timers) it registers with ``own``. Parameters are declared (and refused) at
    construction, as for every node. With ``autostart`` (default) ``process.run_node``
    configures and activates the node before it spins: ``ros2 run`` alone gives a working node.
    """

    #: whether deactivating the node brings the robot to rest (within its ``stop_time``
    #: parameter): then SIGINT or SIGTERM deactivates it and its process lives on until the
    #: robot is at rest (``begin_stop``) instead of leaving it to the drives' watchdog
    stops_robot = False

    def __init__(self, name: str, params: Sequence[Param], **kwargs):
        super().__init__(name, tuple(params) + MANAGED_PARAMS, **kwargs)
        self.transition_error = ''
        self.configured = False
        self.is_active = False
        self._owned = []

    def begin_stop(self) -> float:
        """An active node that ``stops_robot`` is deactivated (a controlled stop); the seconds
        the stop takes and STOP_HOLD_S of holding after it. 0 for the others."""
        if not (self.stops_robot and self.is_active):
            return 0.0
        self.get_logger().info('stop requested: bringing the robot to rest first')
        self.trigger_deactivate()
        return float(self.parameters['stop_time']) + STOP_HOLD_S

    def own(self, entity):
        """Register a publisher, subscription, service or timer for destruction at cleanup;
        returns it."""
        if entity is not None:
            self._owned.append(entity)
        return entity

    # --- what a managed node does (subclasses) ------------------------------------------

    def configure(self) -> None:
        """Load and build; raise ParameterError with the reason to fail."""

    def activate(self) -> None:
        """Start acting on the robot."""

    def deactivate(self) -> None:
        """Stop acting on the robot, safely."""

    def release(self) -> None:
        """Release what ``configure`` built besides the owned entities (cleanup, shutdown,
        destroy; also after a failed configure: partial state is possible)."""

    # --- rclpy.lifecycle callbacks ----------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.configure()
        except Exception as error:  # noqa: BLE001 - any failure leaves it unconfigured, said why
            reason = str(error) if isinstance(error, ParameterError) else repr(error)
            self.transition_error = reason
            self.get_logger().error(f'configure failed: {reason}')
            self._destroy_owned()
            self.release()
            return TransitionCallbackReturn.FAILURE
        self.transition_error = ''
        self.configured = True
        self.get_logger().info('configured')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.activate()
        self.is_active = True
        self.get_logger().info('active')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.deactivate()
        self.is_active = False
        self.get_logger().info('inactive')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self.get_logger().info('cleaned up: unconfigured')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if state.label == 'active':
            self.deactivate()
            self.is_active = False
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        # a transition's callback raised: release whatever exists, back to unconfigured
        self.get_logger().error(f'error in a transition from {state.label}: released')
        self.configured = False
        self._destroy_owned()
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        if self.configured:
            self.configured = False
            self._destroy_owned()        # first: no callback runs on what release frees
            self.release()

    def _destroy_owned(self) -> None:
        for entity in reversed(self._owned):
            if isinstance(entity, Timer):
                self.destroy_timer(entity)
            elif isinstance(entity, Subscription):
                self.destroy_subscription(entity)
            elif isinstance(entity, Service):
                self.destroy_service(entity)
            elif isinstance(entity, Publisher):
                self.destroy_publisher(entity)
        self._owned = []

    def autostart(self) -> str:
        """Configure and activate now (``autostart``); '' or why the node did not start."""
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            return self.transition_error or 'configure failed'
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            return 'activate failed'
        return ''

    def destroy_node(self) -> None:
        self._release()
        super().destroy_node()
        # rclpy's LifecycleNode leaves its state machine (and with it the rcl node and the DDS
        # participant) to the garbage collector, which gc_mode 'freeze' disables; see end_ros
        self._state_machine.destroy_when_not_in_use()
