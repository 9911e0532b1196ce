"""The simulated sensors: ideal readings are the plant's true values, the realistic ones carry
the documented quantization, noise, offsets and filter, both plants' strains come from their own
deformation, and a run repeats sample for sample after a reset."""
import math

import numpy as np
import pytest

from lambda_dynamics.parameters import ParameterError, default_parameters
from lambda_hardware.driver import simulated_robot
from lambda_hardware.sensors import SensorLayout, SensorModel

PARAMS = default_parameters()
IDEAL = PARAMS.with_overrides({'sensors.ideal': True})


def push(robot, steps=150, force=(4.0, 4.0), truth=None):
    """Drive the robot with a force pulse, then let it ring; returns the readings (and appends
    the true samples to ``truth``)."""
    out = []
    for k in range(steps):
        sample = robot.step(force if k < 60 else (0.0, 0.0), PARAMS.control_period)
        out.append(robot.measure())
        if truth is not None:
            truth.append(sample)
    return out


def test_layout_from_the_parameters():
    lay = SensorLayout.from_parameters(PARAMS)
    assert lay.gauge_arm == (1, 1, 1, 2)
    np.testing.assert_allclose(lay.gauge_x, [0.105, 0.28, 0.49, 0.14])
    assert lay.half_thickness == pytest.approx(0.75e-3)
    assert lay.encoder_resolution == 1e-6 and not lay.accelerometer


@pytest.mark.parametrize('plant', ['ffrf', 'exact'])
def test_ideal_readings_are_the_true_values(plant):
    robot = simulated_robot(IDEAL, plant)
    truth = []
    for reading, sample in zip(push(robot, 80, truth=truth), truth):
        np.testing.assert_array_equal(reading.sled_position, sample.q[:2])
        assert reading.time == sample.time
    assert np.abs(reading.strain[:3]).max() > 1e-6          # the pulse bent arm 1
    lay = robot.sensor_layout
    # strain = h/2 * curvature of the plant's own deflection; for the ffrf plant through its
    # four + two shape functions
    if plant == 'ffrf':
        m = robot.model
        q = robot.sample().q
        for arm, sl, gauges in ((m.arm1, m.eta1, [0, 1, 2]), (m.arm2, m.eta2, [3])):
            kappa = arm.curvature_matrix(np.array(lay.gauge_x)[gauges]) @ q[sl]
            np.testing.assert_allclose(reading.strain[gauges], lay.half_thickness * kappa,
                                       rtol=1e-12)


def test_the_exact_plants_strain_is_its_own_curvature():
    """The ANCF centre line's curvature against the ffrf shape functions fitted to the same
    deflection: arm 1 equal to 1 % (four shapes), arm 2 to 10 % (its small deflection
    projected onto two shapes)."""
    robot = simulated_robot(IDEAL, 'exact')
    reading = push(robot, 100)[-1]
    ref, q = robot.shape_model, robot.sample().q
    x = np.array(robot.sensor_layout.gauge_x)
    kappa = np.concatenate([ref.arm1.curvature_matrix(x[:3]) @ q[ref.eta1],
                            ref.arm2.curvature_matrix(x[3:]) @ q[ref.eta2]])
    measured = reading.strain / robot.sensor_layout.half_thickness
    np.testing.assert_allclose(measured[:3], kappa[:3], rtol=0.01)
    np.testing.assert_allclose(measured[3], kappa[3], rtol=0.1)
    assert abs(kappa[3]) > 0.01 * np.abs(kappa[:3]).max()      # arm 2 is bent too


def test_realistic_readings_carry_quantization_noise_offsets_and_filter():
    robot = simulated_robot(PARAMS, 'ffrf')
    lay = robot.sensor_layout
    rest = []
    for _ in range(3000):
        robot.step((0.0, 0.0), PARAMS.control_period)
        rest.append(robot.measure())
    enc = np.array([r.sled_position for r in rest])
    steps = enc / lay.encoder_resolution
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)        # whole steps
    strain = np.array([r.strain for r in rest])
    # at rest the true strain is zero: what is left is each gauge's offset plus white noise
    np.testing.assert_allclose(strain.mean(axis=0), robot.sensors.offsets, atol=2e-7)
    assert strain.std(axis=0) == pytest.approx([lay.gauge_noise] * 4, rel=0.1)
    assert np.abs(robot.sensors.offsets).max() > lay.gauge_noise          # drawn, sigma 10 ue
    # the filter: a unit step of the true strain appears as 1 - exp(-2 pi fc T) after one sample
    quiet = SensorModel(IDEAL_FILTERED, PARAMS.control_period)
    first = quiet.sample(0.0, [0.0, 0.35], np.ones(4)).strain
    np.testing.assert_allclose(first, 1 - math.exp(-2 * math.pi * 300.0 * 1e-3))
    np.testing.assert_allclose(quiet.sample(0.0, [0.0, 0.35], np.ones(4)).strain,
                               1 - math.exp(-2 * 2 * math.pi * 300.0 * 1e-3))


IDEAL_FILTERED = SensorLayout(gauge_arm=(1, 1, 1, 2), gauge_x=(0.1, 0.3, 0.5, 0.1),
                              half_thickness=7.5e-4, encoder_resolution=0.0, gauge_noise=0.0,
                              gauge_offset=0.0, filter_corner_hz=300.0, accelerometer=False,
                              accelerometer_noise=0.0, ideal=False, seed=0)


def test_a_run_repeats_after_a_reset_and_the_seed_matters():
    robot = simulated_robot(PARAMS, 'ffrf')
    a = [r.strain for r in push(robot, 50)]
    robot.reset()
    b = [r.strain for r in push(robot, 50)]
    np.testing.assert_array_equal(a, b)
    other = simulated_robot(PARAMS.with_overrides({'sensors.seed': 2}), 'ffrf')
    assert not np.array_equal(a, [r.strain for r in push(other, 50)])


def test_the_accelerometer_reads_the_tips_specific_force():
    accel = PARAMS.with_overrides({'sensors.accelerometer.enabled': True, 'sensors.ideal': True})
    robot = simulated_robot(accel, 'ffrf')
    readings = push(robot, 30)
    assert all(r.acceleration.shape == (2,) for r in readings)
    # the tip's velocity change over the period, in the tip frame: its magnitude is frame-free
    v0 = robot.sample().tip_velocity
    robot.step((4.0, 4.0), PARAMS.control_period)
    a = (robot.sample().tip_velocity - v0) / PARAMS.control_period
    assert np.linalg.norm(robot.measure().acceleration) == pytest.approx(np.linalg.norm(a))
    assert simulated_robot(PARAMS, 'ffrf').measure().acceleration.shape == (0,)   # off


@pytest.mark.parametrize('override, key', [
    ({'sensors.strain_gauges.arm': [1, 3, 1, 2]}, 'sensors.strain_gauges.arm'),
    ({'sensors.strain_gauges.position': [0.1, 1.2, 0.5, 0.4]}, 'sensors.strain_gauges.position'),
    ({'sensors.strain_gauges.position': [0.1, 0.5]}, 'sensors.strain_gauges'),
    ({'sensors.encoder_resolution': -1e-6}, 'sensors.encoder_resolution'),
    ({'sensors.strain_gauges.filter_corner': 0.0}, 'sensors.strain_gauges.filter_corner'),
    ({'sensors.ideal': 'yes'}, 'sensors.ideal'),
])
def test_bad_sensor_parameters_are_refused_naming_the_key(override, key):
    with pytest.raises(ParameterError, match=key):
        PARAMS.with_overrides(override)


def test_a_layout_of_another_size_is_accepted():
    p = PARAMS.with_overrides({'sensors.strain_gauges.arm': [1, 1],
                               'sensors.strain_gauges.position': [0.3, 0.6]})
    robot = simulated_robot(p, 'ffrf')
    assert robot.measure().strain.shape == (2,)
