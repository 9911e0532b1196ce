"""The controller of one robot, assembled in one place (ROS-free): reduced model -> gains -> law
-> estimator -> ``Controller``, and the ``ControlLoop`` that runs it on a driver.

Every node, study, bench and test builds its controller with ``build`` (or ``from_files``), so
the assembly, the estimator's choice and the feedforward lead are written once. Everything here
comes from the *controller's* robot parameters (its nominal model): a drawn or a real robot
that differs is controlled with them, as the hardware would be.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from lambda_dynamics.model import LambdaModel
from lambda_dynamics.parameters import (
    ROBOT_PARAMETERS,
    Param,
    ParameterError,
    RobotParameters,
    default_parameters,
)

from .control_laws import LAWS, ControlLaw, Gains
from .control_loop import ControlLoop
from .controller import Controller
from .estimation import ESTIMATORS, ObserverSettings, StateEstimator, make_estimator
from .gain_design import design_gains
from .settings import friction_feedforward, load_controller_config, load_controller_inputs

#: the controller's parameters as every node that runs one declares them (the controller node
#: and the control loop node; ``from_parameters`` builds from their values)
CONTROLLER_PARAMS = (
    ROBOT_PARAMETERS,
    Param('control_law', 'r-nlc', 'control law: ' + ', '.join(LAWS), choices=LAWS),
    Param('estimator', 'ekf', 'state estimator: ekf (the observer on the sensors) or oracle '
          '(the true state: a research option, impossible on hardware)', choices=ESTIMATORS),
    Param('controller_settings', '', 'controllers.yaml with gains or LQR weights; empty: '
          'the package default'),
    Param('status_decimation', 10, 'publish the controller status every this many samples',
          1, 1000),
    Param('estimate_decimation', 10, 'publish /lambda/estimate every this many samples (100 Hz '
          'by default: for monitoring and recording; each 1 kHz topic costs the loop and the '
          'network)', 1, 1000),
    Param('max_reference_ahead', 30.0, 's: references stamped further ahead are rejected',
          0.1, 3600.0),
    Param('stop_time', 0.5, 's of the smooth stop of the sleds when the controller is '
          'deactivated mid-motion (or stopped by a signal, or the in-process loop stops for '
          "being late, or a goal's reference leaves the rail)", 0.05, 10.0,
          runtime=True),
    Param('kp', [math.nan], "the law's proportional feedback gains, set at runtime from the "
          'next sample on: [s1, s2, e1] (1/s^2) of the linearizing laws, [s1, s2] (N/m) of pd; '
          '[nan]: the designed ones (controllers.yaml), shown here once configured',
          runtime=True),
    Param('kd', [math.nan], "the law's derivative feedback gains, as kp: (1/s) of the "
          'linearizing laws, (N s/m) of pd', runtime=True),
)
FEEDBACK_GAINS = ('kp', 'kd')      # CONTROLLER_PARAMS that set the law's feedback gains


@dataclass
class ControlStack:
    """One controller, assembled (``build``).

    params: the controller's robot parameters (period, lead, force limit, sensors);
    settings: controllers.yaml; reduced: the reduced model; gains: every law's gains;
    law: the control law; estimator: its state estimator; controller: the decisions.
    """

    params: RobotParameters
    settings: dict
    reduced: LambdaModel
    gains: Gains
    law: ControlLaw
    estimator: StateEstimator
    controller: Controller

    def description(self) -> dict:
        """What this controller runs with, for a recording (JSON-ready): the law and the
        estimator, the feedback gains in use, every law's designed gains, the feedforward
        lead (s), the robot parameter set's hash and the resolved controllers.yaml."""
        return {'control_law': self.law.name, 'estimator': self.estimator.name,
                'feedback_gains': feedback_gain_values(self.law),
                'designed_gains': self.gains.as_dict(),
                'feedforward_lead_s': self.params.feedforward_lead,
                'robot_parameters_hash': self.params.hash, 'settings': self.settings}

    def control_loop(self, driver, supervisor, **options) -> ControlLoop:
        """The loop that runs this controller on ``driver`` with ``supervisor`` (the robot's
        command supervision) at the controller's period and with its late stop (robot.yaml,
        control.late_stop); ``options``: ControlLoop's."""
        options.setdefault('late_stop', self.params.late_stop)
        return ControlLoop(driver, self.controller, self.estimator, supervisor,
                           self.params.control_period, reset_estimator=self.estimator.reset,
                           **options)


def build(params: RobotParameters | None = None, law: str = 'r-nlc', estimator: str = 'ekf',
          settings: dict | None = None, observer_settings: ObserverSettings | None = None, *,
          reduced: LambdaModel | None = None, gains: Gains | None = None,
          shadow_observer: bool = False, active: bool = True,
          max_reference_ahead: float = 30.0, stop_time: float = 0.5) -> ControlStack:
    """The controller running ``law`` with ``estimator`` for the robot ``params`` (default: the
    package's robot.yaml), with ``settings`` (default: controllers.yaml) and the observer's
    ``observer_settings`` (default: from ``settings``; its ``disturbance_compensation`` switches
    the law's compensation of the estimated sled disturbance). ``reduced`` and ``gains``:
    already made for these params and settings (a study reuses them for many runs).
    ``shadow_observer``: with the oracle, run the observer beside it (its errors are reported).
    ``active``: commands from the start (a managed controller starts inactive). ``stop_time``:
    s of the sleds' smooth stop when a goal's reference is refused (``Controller``). ValueError
    for an unknown law or estimator, naming the known ones."""
    params = params or default_parameters()
    settings = settings if settings is not None else load_controller_config()
    if observer_settings is None:
        observer_settings = ObserverSettings.from_config(settings)
    reduced = reduced or LambdaModel(params, 'reduced')
    gains = gains or design_gains(reduced, settings)
    control_law = ControlLaw(law, reduced, gains, params.force_limit,
                             observer_settings.disturbance_compensation,
                             friction_feedforward(settings))
    state_estimator = make_estimator(estimator, reduced, observer_settings,
                                     shadow=shadow_observer)
    controller = Controller(control_law, reduced, params.feedforward_lead, max_reference_ahead,
                            active=active, stop_time=stop_time)
    return ControlStack(params, settings, reduced, gains, control_law, state_estimator,
                        controller)


def from_parameters(values: Mapping, **options) -> ControlStack:
    """``from_files`` with a node's declared values of ``CONTROLLER_PARAMS`` (a managed
    controller: inactive until activated), the feedback gains among them; ParameterError
    naming the file and the key."""
    try:
        stack = from_files(values['robot_parameters'], values['controller_settings'],
                           values['control_law'], values['estimator'], active=False,
                           max_reference_ahead=values['max_reference_ahead'],
                           stop_time=values['stop_time'], **options)
    except ValueError as error:
        raise ParameterError(str(error)) from None
    for name in FEEDBACK_GAINS:
        if not _designed(values[name]):
            refused = set_feedback_gain(stack.law, name, values[name])
            if refused:
                raise ParameterError(f"parameter '{name}': {refused}")
    return stack


def _designed(value) -> bool:
    """Whether a gain parameter's value is the default [nan]: the designed gains."""
    return len(value) == 1 and math.isnan(value[0])


def feedback_gain_values(law: ControlLaw) -> dict:
    """{'kp': [...], 'kd': [...]}: the law's feedback gains as the node shows them."""
    return dict(zip(FEEDBACK_GAINS, law.feedback_gains()))


def check_feedback_gain(law: ControlLaw, name: str, value) -> str:
    """Why the runtime parameter ``name`` (FEEDBACK_GAINS) cannot be ``value`` ('' if it
    can)."""
    gains = feedback_gain_values(law)
    gains[name] = list(value)
    return law.check_feedback_gains(gains['kp'], gains['kd'])


def set_feedback_gain(law: ControlLaw, name: str, value) -> str:
    """Set one of FEEDBACK_GAINS of ``law`` (from its next command on); '' if set, else
    why not (nothing changed)."""
    refused = check_feedback_gain(law, name, value)
    if not refused:
        gains = feedback_gain_values(law)
        gains[name] = list(value)
        law.set_feedback_gains(gains['kp'], gains['kd'])
    return refused


def from_files(robot_file: str = '', settings_file: str = '', law: str = 'r-nlc',
               estimator: str = 'ekf', **options) -> ControlStack:
    """``build`` from a robot parameter file and a controllers.yaml ('' each: the packages'
    defaults), as the nodes take them; ValueError naming the file and the key."""
    params, settings, observer_settings = load_controller_inputs(robot_file, settings_file)
    return build(params, law, estimator, settings, observer_settings, **options)
