"""`ros2 run lambda_bringup model_report [--json PATH] [--params robot.yaml]`

Linearized natural frequencies, static tip deflection and sizes of the plant and the reduced
model at the home pose (sleds locked), and arm 1's clamped frequencies. ROS-free inside.
"""
import argparse
import json
import pathlib
import sys

from lambda_dynamics.linear_analysis import model_report
from lambda_dynamics.parameters import ParameterError, load_parameters


def format_table(report: dict) -> str:
    lines = [f'parameter set {report["parameter_hash"]}',
             f'{"configuration":<14}{"coords":>7}  {"frequencies (Hz), sleds locked":<40}'
             f'{"tip deflection under 1 N +x (mm)":>34}']
    for name in ('plant', 'reduced'):
        r = report[name]
        freqs = ', '.join(f'{f:.3f}' for f in r['frequencies_hz'])
        dx, dy = (1e3 * v for v in r['tip_static_deflection_m'])
        lines.append(f'{name:<14}{r["n_coordinates"]:>7}  {freqs:<40}{dx:>17.3f}, {dy:.3f}')
    clamped = ', '.join(f'{f:.3f}' for f in report['arm1_clamped_frequencies_hz'])
    lines.append(f'arm 1 alone, clamped at its base, no end-effector: {clamped} Hz')
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='model_report', description=__doc__.splitlines()[2])
    parser.add_argument('--json', type=pathlib.Path, help='write the report as JSON to this path')
    parser.add_argument('--params', type=pathlib.Path, help='robot parameter file (YAML)')
    args = parser.parse_args(argv)
    try:
        report = model_report(load_parameters(args.params))
    except ParameterError as error:
        print(f'model_report: {error}', file=sys.stderr)
        return 2
    print(format_table(report))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + '\n')
        print(f'wrote {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
