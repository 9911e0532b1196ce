"""The observer's tuning (controllers.yaml, ``observer:``), validated."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from pydantic import Field

from lambda_dynamics.config import ConfigError, Model, Positive, validate

Count = Annotated[int, Field(strict=True, ge=1)]


class ObserverConfig(Model):
    """The ``observer`` mapping of controllers.yaml."""

    tare_samples: Count
    rest_tolerance: Positive
    sled_acceleration_noise: Positive
    elastic_acceleration_noise: Positive
    disturbance_noise: Positive
    disturbance_initial_sigma: Positive
    disturbance_compensation: bool
    gauge_model_noise: Positive
    initial_sigma: Annotated[list[Positive], Field(min_length=4, max_length=4)]
    gate: Positive
    fault_gate: Positive
    encoder_gate: Positive
    fail_samples: Count
    stuck_samples: Count
    nis_window: Count
    nis_limit: Positive


@dataclass(frozen=True)
class ObserverSettings:
    """The filter's tuning (controllers.yaml, ``observer:``; SI units, strain dimensionless)."""

    tare_samples: int
    rest_tolerance: float
    sled_acceleration_noise: float
    elastic_acceleration_noise: float
    disturbance_noise: float       # N/sqrt(s): the sled disturbance forces' random walk
    disturbance_initial_sigma: float   # N at start-up
    disturbance_compensation: bool     # the laws feed back -d_hat
    gauge_model_noise: float
    initial_sigma: tuple           # (sled position, elastic, sled velocity, elastic velocity)
    gate: float
    fault_gate: float
    encoder_gate: float
    fail_samples: int
    stuck_samples: int
    nis_window: int
    nis_limit: float

    @classmethod
    def from_config(cls, config: dict, source: str = 'controller settings') -> ObserverSettings:
        """From the ``observer`` mapping of controllers.yaml; ConfigError naming the key path."""
        if not isinstance(config, dict) or 'observer' not in config:
            raise ConfigError(f'{source}: observer: missing')
        values = validate(ObserverConfig, config['observer'], source, at='observer').model_dump()
        values['initial_sigma'] = tuple(values['initial_sigma'])
        return cls(**values)
