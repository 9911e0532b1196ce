"""`ros2 run lambda_bringup model_report [--json PATH] [--params robot.yaml]`

Linearized natural frequencies, static tip deflection and sizes of the ffrf plant and the
reduced model at the home pose (sleds locked), arm 1's clamped frequencies, and the exact
plant's frequencies (sleds locked and free) and large deflection of arm 1 as a cantilever.
ROS-free inside.
"""
import argparse
import json
import pathlib
import sys

from lambda_dynamics.exact_plant import exact_report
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
    exact = report['exact']
    for key, label in (('frequencies_hz', 'sleds locked'), ('frequencies_free_sleds_hz', 'free')):
        lines.append(f'exact plant ({label}): ' + ', '.join(f'{f:.3f}' for f in exact[key])
                     + ' Hz')
    for row in exact['large_deflection']:
        dx, dy = (1e3 * v for v in row['tip_displacement_m'])
        lines.append(f"exact arm 1 cantilever, tip load {row['tip_load_n']:.1f} N: "
                     f'dx {dx:.2f} mm, dy {dy:.2f} mm')
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='model_report', description=__doc__.splitlines()[2])
    parser.add_argument('--json', type=pathlib.Path, help='write the report as JSON to this path')
    parser.add_argument('--params', type=pathlib.Path, help='robot parameter file (YAML)')
    args = parser.parse_args(argv)
    try:
        params = load_parameters(args.params)
        report = model_report(params)
        report['exact'] = exact_report(params)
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
