#!/usr/bin/env bash
# Creates the project's virtual environment with every pinned dependency, fixes the ROS wheels'
# CMake exports and installs the `ros2 run` shim. Called by `make`; safe to run again.
set -euo pipefail
python_bin=${1:-python3.11}
venv=${2:-.venv}
here=$(cd "$(dirname "$0")" && pwd)

if ! "$python_bin" -c 'import sys; assert sys.version_info[:2] == (3, 11)' 2>/dev/null; then
  echo "error: $python_bin is not Python 3.11 (the ROS 2 Jazzy wheels are built for 3.11)." >&2
  exit 1
fi
[ -x "$venv/bin/python" ] || "$python_bin" -m venv "$venv"
# The machine-wide pip config may name local indexes that do not exist; pip then warns once per
# package, which buries real errors, so those lines are filtered (pip's own exit code still counts).
set +e
"$venv/bin/python" -m pip install --disable-pip-version-check -q -r "$here/../requirements.txt" 2>&1 \
  | grep -v "is ignored: it is neither a file nor a directory"
pip_status=${PIPESTATUS[0]}
set -e
if [ "$pip_status" -ne 0 ]; then
  echo "error: pip install -r requirements.txt failed (exit $pip_status)" >&2
  exit "$pip_status"
fi
"$venv/bin/python" "$here/fix_cmake_exports.py" "$venv"
"$venv/bin/python" "$here/install_ros2_shim.py" "$venv"
