"""State estimation for the control laws (ROS-free): what the laws take instead of the true state.

Two estimators, chosen by name (``ESTIMATORS``) and made by one factory (``make_estimator``):

* ``ekf`` (the default): the extended Kalman filter on the robot's sensors (``ekf``);
* ``oracle``: the plant's true state projected onto the reduced model (``oracle``), a labelled
  research option, impossible on hardware.

``settings`` holds the filter's tuning, ``estimate`` what every estimator returns; the filter's
parts are ``tare`` (the gauge offsets at rest), ``health`` (gates, gauges taken out, NIS, the
unhealthy latch) and ``linear`` (the filter in steady state as a linear system, for the loop
analysis).
"""
from __future__ import annotations

from dataclasses import dataclass

from lambda_dynamics.model import LambdaModel
from lambda_hardware.sensors import SensorLayout, SensorReading

from .ekf import KalmanObserver
from .estimate import Estimate
from .health import FilterHealth
from .linear import LinearObserver, linearize_observer
from .oracle import OracleEstimator
from .settings import ObserverSettings
from .tare import GaugeTare

ESTIMATORS = ('ekf', 'oracle')


def make_observer(reduced: LambdaModel,
                  settings: ObserverSettings | None = None) -> KalmanObserver:
    """The observer a controller builds: the sensors as the controller's parameter set
    (``reduced.params``) specifies them, at its control period (settings default:
    controllers.yaml, observer:). A plant whose sensors differ (noisier, other offsets) is
    observed with this nominal specification, as a real one would be."""
    if settings is None:
        from ..settings import load_controller_config
        settings = ObserverSettings.from_config(load_controller_config())
    return KalmanObserver(reduced, SensorLayout.from_parameters(reduced.params), settings,
                          reduced.params.control_period)


@dataclass
class StateEstimator:
    """The estimator of a controller, by name: ``observer`` on the sensor reading (estimator
    'ekf') or ``oracle`` on the true state ('oracle'). With the oracle, ``observer`` may run
    beside it without acting (``shadow``: the offline studies report the observer's errors).

    Called with a sample as a driver gives it (reading, true sample, elastic_arm); the
    controller node, which gets the two as separate topics, calls ``observer`` or ``oracle``
    itself."""

    name: str
    observer: KalmanObserver | None
    oracle: OracleEstimator | None
    last_observed: Estimate | None = None     # the observer's newest estimate (shadowed too)

    def __call__(self, reading: SensorReading, sample, elastic_arm) -> Estimate:
        seen = self.observer.step(reading) if self.observer is not None else None
        self.last_observed = seen
        if self.oracle is None:
            return seen
        return self.oracle.step(sample.time, sample.q[:2], sample.qd[:2], sample.q[4:],
                                sample.qd[4:], elastic_arm)

    @property
    def ready(self) -> bool:
        """Whether the estimate carries the elastic state (the observer's tare done)."""
        return self.observer.ready if self.observer is not None else True

    def reset(self, sled_position=None) -> None:
        """The robot was reset: the observer starts again at ``sled_position`` (default: the
        next reading's sleds)."""
        if self.observer is not None:
            self.observer.reset(sled_position)
        if self.oracle is not None:
            self.oracle.reset()


def make_estimator(name: str, reduced: LambdaModel, settings: ObserverSettings | None = None,
                   shadow: bool = False) -> StateEstimator:
    """The estimator ``name`` (one of ``ESTIMATORS``) on the reduced model; ``shadow``: with the
    oracle, run the observer beside it. ValueError naming the known estimators."""
    if name not in ESTIMATORS:
        raise ValueError(f"unknown estimator '{name}' (known: {', '.join(ESTIMATORS)})")
    observer = make_observer(reduced, settings) if name == 'ekf' or shadow else None
    oracle = OracleEstimator(reduced) if name == 'oracle' else None
    return StateEstimator(name, observer, oracle)


__all__ = ['ESTIMATORS', 'Estimate', 'FilterHealth', 'GaugeTare', 'KalmanObserver',
           'LinearObserver', 'ObserverSettings', 'OracleEstimator', 'StateEstimator',
           'linearize_observer', 'make_estimator', 'make_observer']
