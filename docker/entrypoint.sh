#!/bin/bash
# The stack's image: the venv and the workspace (tools/env.sh; it keeps a discovery range that
# is set, e.g. SUBNET by docker/compose.yaml), then the given command (normally `ros2 run ...`).
set -e
source /lambda/tools/env.sh
exec "$@"
