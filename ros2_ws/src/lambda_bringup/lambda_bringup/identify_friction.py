"""`ros2 run lambda_bringup identify_friction [--plant exact|ffrf] [--params FILE] [--json PATH]`

Identifies the sleds' friction: slow constant-velocity sweeps of each sled (both directions,
the other sled held, a PD on the encoders), the steady drive force at each velocity, and a
least-squares fit of Coulomb + Stribeck + viscous friction (lambda_control.friction_identification).
It runs the simulated robot in-process, not over ROS (on hardware the same core runs on the
robot's driver); it prints one line per fit (sled 1, sled 2, both) and writes nothing but the
JSON of --json (parameters, RMS residual, every point). The values go to controllers.yaml,
friction_feedforward.
"""
import argparse
import json
import pathlib
import sys
from dataclasses import asdict

from lambda_control.friction_identification import (
    DEFAULT_SPEEDS,
    Sweep,
    first_mode_frequency,
    identify,
    sweep_leaves_workspace,
)
from lambda_control.settings import CONTROLLERS_FILE, load_controller_config
from lambda_dynamics.config import ConfigError
from lambda_dynamics.parameters import load_parameters
from lambda_dynamics.simulation import PlantFault
from lambda_hardware.driver import PLANT_MODELS, simulated_robot


def speeds(text: str) -> tuple:
    """--speeds: comma-separated positive speeds in m/s."""
    try:
        values = tuple(float(v) for v in text.split(','))
    except ValueError:
        raise argparse.ArgumentTypeError(f'comma-separated numbers (m/s), got {text!r}') from None
    if not all(0.0 < v < float('inf') for v in values):
        raise argparse.ArgumentTypeError(f'positive finite speeds (m/s), got {text!r}')
    return values


def summary(label: str, fit) -> str:
    """One line: the fitted parameters and the RMS residual."""
    f = fit.friction
    return (f'{label}: viscous {f.viscous:.3f} N s/m, coulomb {f.coulomb:.3f} N, static '
            f'{f.static:.3f} N, stribeck_velocity {1e3 * f.stribeck_velocity:.2f} mm/s; RMS '
            f'residual {1e3 * fit.rms_residual:.1f} mN over {len(fit.points)} points')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='identify_friction', description=__doc__.split('\n\n', 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--plant', choices=PLANT_MODELS, default='exact',
                        help='the simulated robot (default: exact)')
    parser.add_argument('--params', type=pathlib.Path,
                        help="the robot's parameter file (default: the package's robot.yaml)")
    parser.add_argument('--settings', type=pathlib.Path,
                        help='controllers.yaml whose friction_feedforward.smoothing_velocity the '
                             'fit takes (default: the package file)')
    parser.add_argument('--speeds', type=speeds, default=DEFAULT_SPEEDS,
                        help='m/s, comma-separated, each swept both ways (default: '
                             + ','.join(map(str, DEFAULT_SPEEDS)) + ')')
    parser.add_argument('--json', type=pathlib.Path, help='write the fits and points here')
    args = parser.parse_args(argv)
    if args.json is not None and not args.json.parent.is_dir():
        parser.error(f'--json: no directory {args.json.parent}')
    try:
        params = load_parameters(args.params)
        settings = load_controller_config(args.settings)
        smoothing = settings['friction_feedforward']['smoothing_velocity']
        sweep = Sweep.for_first_mode(first_mode_frequency(params), speeds=args.speeds)
        outside = sweep_leaves_workspace(params, params.home, sweep)
        if outside:
            raise ValueError(f'--speeds: the sweep from home ({sweep.displacement():.3f} m '
                             f'each way at {max(sweep.speeds)} m/s) would leave the robot: '
                             f'{outside}')
    except (ConfigError, ValueError) as error:
        print(f'identify_friction: {error}', file=sys.stderr)
        return 2
    robot = simulated_robot(params, args.plant)
    try:
        robot.reset(params.home)
        fits = identify(robot, params.control_period, smoothing, sweep)
    except (PlantFault, ValueError) as error:
        print(f'identify_friction: the sweep failed: {error}', file=sys.stderr)
        return 1
    finally:
        robot.close()
    print(summary('sled 1', fits['sleds'][0]))
    print(summary('sled 2', fits['sleds'][1]))
    print(summary('both sleds', fits['both']))
    if args.json is not None:
        report = {'plant': args.plant, 'robot_parameters': params.source,
                  'parameter_hash': params.hash,
                  'settings': str(args.settings or CONTROLLERS_FILE),
                  'smoothing_velocity': smoothing, 'sweep': asdict(sweep),
                  'sleds': [fit.as_dict() for fit in fits['sleds']],
                  'both': fits['both'].as_dict()}
        args.json.write_text(json.dumps(report, indent=2) + '\n')
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
