#!/usr/bin/env bash
# Run a command inside the project environment (env.sh: venv + install overlay + loopback
# ROS discovery).  Usage: tools/run_in_env.sh CMD [ARGS...]
# No `set -u`/`set -e` before sourcing: the venv's and colcon's setup scripts are not
# written for them.
if [ "$#" -eq 0 ]; then
    echo "usage: $0 CMD [ARGS...]" >&2
    exit 2
fi
# shellcheck disable=SC1091
. "$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/env.sh" || exit 1
exec "$@"
