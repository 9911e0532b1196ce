"""The observer's tuning (controllers.yaml, ``observer:``), validated."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ObserverSettings:
    """The filter's tuning (controllers.yaml, ``observer:``; SI units, strain dimensionless)."""

    tare_samples: int
    rest_tolerance: float
    sled_acceleration_noise: float
    elastic_acceleration_noise: float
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
    def from_config(cls, config: dict) -> ObserverSettings:
        """From the ``observer`` mapping of controllers.yaml; ValueError naming a bad key."""
        try:
            o = dict(config['observer'])
            values = {name: o.pop(name) for name in cls.__dataclass_fields__}
        except KeyError as error:
            raise ValueError(f'controller settings: observer.{error.args[0]} missing') from None
        if o:
            raise ValueError(f"controller settings: observer: unknown keys {', '.join(o)}")
        values['initial_sigma'] = tuple(float(v) for v in values['initial_sigma'])
        if len(values['initial_sigma']) != 4:
            raise ValueError('controller settings: observer.initial_sigma needs 4 values')
        for name in ('tare_samples', 'fail_samples', 'stuck_samples', 'nis_window'):
            if int(values[name]) != values[name] or values[name] < 1:
                raise ValueError(f'controller settings: observer.{name}: a positive integer')
        for name in ('rest_tolerance', 'sled_acceleration_noise', 'elastic_acceleration_noise',
                     'gauge_model_noise', 'gate', 'fault_gate', 'encoder_gate', 'nis_limit'):
            if not float(values[name]) > 0:
                raise ValueError(f'controller settings: observer.{name}: must be positive')
        if not all(v > 0 for v in values['initial_sigma']):
            raise ValueError('controller settings: observer.initial_sigma: must be positive')
        return cls(**values)
