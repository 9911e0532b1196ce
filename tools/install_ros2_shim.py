#!/usr/bin/env python3
"""Install the `ros2` shim (tools/ros2_shim.py) as <venv>/bin/ros2 unless real ros2cli exists."""
import pathlib
import subprocess
import sys


def main() -> int:
    venv = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else '.venv').resolve()
    python = venv / 'bin' / 'python'
    has_ros2cli = subprocess.run(
        [str(python), '-c', 'import importlib.util, sys; '
         'sys.exit(0 if importlib.util.find_spec("ros2cli") else 1)']).returncode == 0
    if has_ros2cli:
        print('install_ros2_shim: ros2cli is importable, keeping the real ros2 command')
        return 0
    target = venv / 'bin' / 'ros2'
    body = pathlib.Path(__file__).with_name('ros2_shim.py').read_text().split('\n', 1)[1]
    target.write_text(f'#!{python}\n{body}')  # the venv's interpreter instead of the shebang
    target.chmod(0o755)
    print(f'install_ros2_shim: installed {target}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
