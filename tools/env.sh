# Source this file (bash) to use the project's venv and ROS 2 workspace in a shell:
#   source tools/env.sh
# It activates .venv, sources ros2_ws/install/setup.bash when built, keeps the venv's own ament
# index on AMENT_PREFIX_PATH (a colcon overlay can hide it), restricts DDS discovery to this
# host unless ROS_AUTOMATIC_DISCOVERY_RANGE is already set (data between processes then goes
# over Fast DDS's shared memory: docs/known-issues.md), and loads the stack's writer defaults
# unless FASTRTPS_DEFAULT_PROFILES_FILE is already set (a reliable writer's heartbeat every
# 100 ms instead of 3 s: ros2_ws/src/lambda_common/config/fastdds.xml).
_lambda_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
_lambda_venv="$_lambda_root/.venv"
if [ ! -x "$_lambda_venv/bin/python" ]; then
  echo "tools/env.sh: $_lambda_venv does not exist; run 'make setup' first." >&2
  return 1
fi
# shellcheck disable=SC1091
VIRTUAL_ENV_DISABLE_PROMPT=1 source "$_lambda_venv/bin/activate"
# The ROS wheels re-exec every interpreter start to set LD_LIBRARY_PATH (ros_wheels_bootstrapper);
# setting it once here spares every later process that re-exec.
if [ -z "${_ROS_WHEELS_BOOTSTRAP_COMPLETE:-}" ]; then
  LD_LIBRARY_PATH=$(python -c 'import os; print(os.environ.get("LD_LIBRARY_PATH", ""))')
  export LD_LIBRARY_PATH _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
fi
export AMENT_PREFIX_PATH="$_lambda_venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$_lambda_venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
if [ -f "$_lambda_root/ros2_ws/install/setup.bash" ]; then
  # shellcheck disable=SC1091
  source "$_lambda_root/ros2_ws/install/setup.bash"
  case ":$AMENT_PREFIX_PATH:" in
    *":$_lambda_venv:"*) ;;
    *) export AMENT_PREFIX_PATH="$AMENT_PREFIX_PATH:$_lambda_venv" ;;
  esac
fi
unset ROS_LOCALHOST_ONLY  # deprecated in Jazzy; when set it overrides the variable below
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$_lambda_root/ros2_ws/src/lambda_common/config/fastdds.xml}
export LAMBDA_ROOT="$_lambda_root"
unset _lambda_root _lambda_venv
