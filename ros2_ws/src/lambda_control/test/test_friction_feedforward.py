"""Friction feedforward (controllers.yaml friction_feedforward): its value at known velocities,
which laws add it, its settings, and the feedforward alone on the exact plant with it and
without it."""
import math

import numpy as np
import pytest
import yaml

from lambda_control import assembly
from lambda_control.closed_loop import run_closed_loop
from lambda_control.control_laws import LAWS, REGISTRY, ControlLaw, Reference
from lambda_control.settings import (
    CONTROLLERS_FILE,
    friction_feedforward,
    load_controller_config,
)
from lambda_dynamics.config import ConfigError
from lambda_dynamics.friction import Friction
from lambda_dynamics.parameters import default_parameters
from lambda_hardware.driver import simulated_robot

CONFIG = load_controller_config()
PARAMS = default_parameters()
LAW = Friction(viscous=4.0, coulomb=1.2, static=1.8, stribeck_velocity=0.02,
               smoothing_velocity=0.003)


def with_friction_feedforward(enabled: bool, compensation: bool = True) -> dict:
    """controllers.yaml with friction_feedforward.enabled and
    observer.disturbance_compensation as given."""
    return {**CONFIG,
            'friction_feedforward': {**CONFIG['friction_feedforward'], 'enabled': enabled},
            'observer': {**CONFIG['observer'], 'disturbance_compensation': compensation}}


def expected_friction(v: float) -> float:
    """LAW's force at v written out (N): viscous + Coulomb-Stribeck, smooth sign tanh."""
    level = 1.2 + (1.8 - 1.2) * math.exp(-(v / 0.02) ** 2)
    return 4.0 * v + level * math.tanh(v / 0.003)


@pytest.mark.parametrize('velocities', [(0.0, 0.0), (0.001, -0.003), (0.02, -0.05),
                                        (-0.2, 0.3)])
def test_the_feedforward_alone_adds_the_friction_at_the_desired_sled_velocities(
        velocities, reduced, gains):
    """ff's command is u_ff plus the friction law at each sled's desired velocity: zero at
    rest, odd in v, the smooth sign below the smoothing velocity (tanh(1/3) of the level at
    1 mm/s), the Stribeck peak near it, Coulomb + viscous far above; the measured state does
    not enter."""
    q = reduced.home()[0][reduced.independent]
    qd = np.array([velocities[0], velocities[1], 0.01])
    ref = Reference(q=q, qd=qd, qdd=np.array([0.4, -0.1, 0.0]), force_ff=np.array([0.7, -1.1]))
    law = ControlLaw('ff', reduced, gains, force_limit=1e9, friction_feedforward=LAW)
    out = law.compute(q + [0.003, -0.002, 0.001], np.array([0.05, 0.0, -0.02]), ref)
    expected = [0.7 + expected_friction(velocities[0]), -1.1 + expected_friction(velocities[1])]
    np.testing.assert_allclose(out.force, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize('law', LAWS)
def test_a_law_adds_the_friction_feedforward_only_where_it_subtracts_no_d_hat(
        law, reduced, gains):
    """Off the compensation, every law's command moves by the friction at the desired sled
    velocities; a compensating law's does not (d_hat holds the friction: both would count it
    twice), so it commands exactly what it did without the feedforward."""
    q_d = reduced.home()[0][reduced.independent]
    ref = Reference(q=q_d, qd=np.array([0.03, -0.01, 0.02]), qdd=np.array([0.3, -0.2, 0.5]),
                    force_ff=np.array([1.0, -2.0]))
    q, qd = q_d + [0.002, -0.001, 0.0005], np.array([0.01, 0.02, -0.03])
    d_hat = np.array([0.7, -0.4])
    friction = np.array([expected_friction(0.03), expected_friction(-0.01)])
    for compensation in (True, False):
        plain = ControlLaw(law, reduced, gains, 1e9, compensation)
        fed = ControlLaw(law, reduced, gains, 1e9, compensation, friction_feedforward=LAW)
        added = np.array(fed.compute(q, qd, ref, d_hat).force) \
            - np.array(plain.compute(q, qd, ref, d_hat).force)
        compensating = compensation and REGISTRY[law].feedback
        np.testing.assert_allclose(added, 0.0 if compensating else friction, atol=1e-12)


def test_the_hold_takes_no_friction_feedforward_and_the_fallback_none(reduced, gains):
    """At rest (the hold's reference) the smooth sign gives zero; the model-free fallback (the
    sleds' PD) takes none either."""
    q = reduced.home()[0][reduced.independent]
    zero = np.zeros(3)
    law = ControlLaw('pd', reduced, gains, 1e9, False, friction_feedforward=LAW)
    rest = Reference(q=q, qd=zero, qdd=zero, force_ff=np.zeros(2))
    assert law.compute(q, zero, rest).force == (0.0, 0.0)
    plain = ControlLaw('pd', reduced, gains, 1e9, False)
    assert law.safe_command(list(q), [0.01, 0.0, 0.0], list(q), [0.02, 0.0, 0.0]) == \
        plain.safe_command(list(q), [0.01, 0.0, 0.0], list(q), [0.02, 0.0, 0.0])


def test_the_assembly_passes_the_settings_and_the_switch_removes_it(reduced, gains):
    """controllers.yaml's friction_feedforward (off by default: the stack's commands as
    without it) reaches the law built by assembly.build when enabled, as the plant's friction
    law with the file's values; a compensating law takes none."""
    section = CONFIG['friction_feedforward']
    assert section['enabled'] is False and friction_feedforward(CONFIG) is None
    assert assembly.build(PARAMS, 'ff', 'ekf', CONFIG, reduced=reduced,
                          gains=gains).law.friction is None
    on = assembly.build(PARAMS, 'ff', 'ekf', with_friction_feedforward(True), reduced=reduced,
                        gains=gains)
    assert friction_feedforward(with_friction_feedforward(True)) == \
        Friction.from_parameters(section)
    assert on.law.friction == Friction.from_parameters(section)
    off = assembly.build(PARAMS, 'ff', 'ekf', with_friction_feedforward(False),
                         reduced=reduced, gains=gains)
    assert off.law.friction is None
    compensating = assembly.build(PARAMS, 'r-nlc', 'ekf', with_friction_feedforward(True),
                                  reduced=reduced, gains=gains)
    assert compensating.law.friction is None
    off_compensation = assembly.build(PARAMS, 'r-nlc', 'ekf',
                                      with_friction_feedforward(True, compensation=False),
                                      reduced=reduced, gains=gains)
    assert off_compensation.law.friction == Friction.from_parameters(section)


@pytest.mark.parametrize('change, message', [
    (lambda d: d['friction_feedforward'].update(static=1.0),
     r'friction_feedforward\.static: must be at least friction_feedforward\.coulomb'),
    (lambda d: d['friction_feedforward'].update(viscous=-1.0),
     r'friction_feedforward\.viscous: Input should be greater than or equal to 0'),
    (lambda d: d['friction_feedforward'].update(smoothing_velocity=0.0),
     r'friction_feedforward\.smoothing_velocity: Input should be greater than 0'),
    (lambda d: d['friction_feedforward'].update(enabled='yes'),
     r'friction_feedforward\.enabled: Input should be a valid boolean'),
    (lambda d: d['friction_feedforward'].pop('coulomb'), r'friction_feedforward\.coulomb: missing'),
    (lambda d: d.pop('friction_feedforward'), r'friction_feedforward: missing'),
])
def test_a_refused_friction_feedforward_names_the_key(tmp_path, change, message):
    data = yaml.safe_load(CONTROLLERS_FILE.read_text())
    change(data)
    path = tmp_path / 'controllers.yaml'
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=rf'controllers\.yaml: {message}'):
        load_controller_config(path)


def run_on_the_exact_plant(law, settings, path, trajectories, reduced, gains,
                           friction=True):
    """``law`` with ``settings`` along ``path`` on the exact plant (its friction on or off),
    the observer in the loop: the run."""
    params = PARAMS if friction else PARAMS.with_overrides({'exact_plant.friction': False})
    stack = assembly.build(PARAMS, law, 'ekf', settings, reduced=reduced, gains=gains)
    return run_closed_loop(simulated_robot(params, 'exact'), stack, trajectories[path],
                           path_name=path)


@pytest.mark.slow
def test_the_feedforward_alone_starts_the_sleds_on_the_exact_plant(reduced, gains,
                                                                   trajectories):
    """ff on the line, exact plant with friction, observer in the loop. Without the friction
    feedforward its force (1.2 N peak) stays below the breakaway (1.89 N): the sleds creep
    (the tip moves 0.04 mm), the tip error is the whole path (96.3 mm RMS measured). With it
    the sleds follow: 0.341 mm RMS measured (deterministic; 0.219 mm for ff on the plant
    without friction), 0.742 mm on the plant with drive force noise and Rayleigh damping
    (1.195 mm there without friction). The bound, 1 % of the RMS without it (0.96 mm), is what
    "starts the sleds" means here: the error of a law (ff without friction, 0.2-1.2 mm on
    those plants), not the path's; the tip within 2 % of the line's 150 mm (measured 0.2 and
    0.9 mm short)."""
    line = trajectories['line']
    on, off = (run_on_the_exact_plant('ff', with_friction_feedforward(enabled), 'line',
                                      trajectories, reduced, gains) for enabled in (True, False))
    planned = np.linalg.norm(line.tip[-1] - line.tip[0])            # m, the line's 0.15 m

    def moved(run) -> float:
        return float(np.linalg.norm(run.tip[-1] - run.tip[0]))

    print(f"\nff on the line: RMS {on.metrics['rms_error_mm']:.3f} mm with the friction "
          f"feedforward, {off.metrics['rms_error_mm']:.1f} mm without; the tip moved "
          f'{1e3 * moved(on):.2f} and {1e3 * moved(off):.3f} mm of {1e3 * planned:.0f} mm')
    assert on.metrics['rms_error_mm'] < 0.01 * off.metrics['rms_error_mm']
    assert abs(moved(on) - planned) < 0.02 * planned
    assert off.metrics['rms_error_mm'] > 90.0 and moved(off) < 1e-3


@pytest.mark.slow
def test_the_friction_feedforward_against_the_compensation(reduced, gains, trajectories):
    """Both paths, exact plant, observer in the loop (the table in docs/controllers.md). ff
    with the friction feedforward tracks the eight at a tenth of its RMS without it, and below
    ff on the plant without friction (measured 5.25 against 51.2 and 5.41 mm RMS; with drive
    force noise and Rayleigh damping 5.28, 51.2 and 5.96 mm): what is left is the model's error,
    not friction's. r-nlc with the friction
    feedforward instead of the compensation (d_hat not used) tracks as well as with the
    compensation: within 10 % of its RMS on the line (measured 0.112 against 0.121 mm, the
    frictionless floor 0.113) and 3 % on the eight (5.060 against 5.094 mm), and beats the
    law with neither on both (1.007 and 5.040 mm RMS, 1.35 and 14.2 mm max)."""
    cases = {
        ('ff', 'friction feedforward'): (with_friction_feedforward(True), True),
        ('ff', 'none'): (with_friction_feedforward(False), True),
        ('ff', 'none, plant without friction'): (with_friction_feedforward(False), False),
        ('r-nlc', 'compensation (d_hat)'): (with_friction_feedforward(True), True),
        ('r-nlc', 'friction feedforward'): (with_friction_feedforward(True, False), True),
        ('r-nlc', 'none'): (with_friction_feedforward(False, False), True),
    }
    rows = {}
    print('\n| path | law | friction handled by | RMS (mm) | max (mm) | oscillation (mm) | '
          'residual (mm) | peak F (N) |')
    for path in ('line', 'eight'):
        for (law, label), (settings, friction) in cases.items():
            m = rows[path, law, label] = run_on_the_exact_plant(
                law, settings, path, trajectories, reduced, gains, friction).metrics
            print(f"| {path} | {law} | {label} | {m['rms_error_mm']:.3f} | "
                  f"{m['max_error_mm']:.3f} | {m['max_oscillation_mm']:.3f} | "
                  f"{m['residual_vibration_mm']:.3f} | {m['peak_force_n']:.2f} |")

    def rms(path, law, label):
        return rows[path, law, label]['rms_error_mm']

    fed = rms('eight', 'ff', 'friction feedforward')
    assert fed < 0.15 * rms('eight', 'ff', 'none')
    assert fed < rms('eight', 'ff', 'none, plant without friction')
    for path, within in (('line', 0.10), ('eight', 0.03)):
        fed = rows[path, 'r-nlc', 'friction feedforward']
        assert fed['rms_error_mm'] == pytest.approx(rms(path, 'r-nlc', 'compensation (d_hat)'),
                                                    rel=within)
        neither = rows[path, 'r-nlc', 'none']
        assert fed['max_error_mm'] < neither['max_error_mm']
    assert rms('line', 'r-nlc', 'friction feedforward') < 0.5 * rms('line', 'r-nlc', 'none')
