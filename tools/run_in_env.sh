#!/usr/bin/env bash
# Run a command inside the project environment (env.sh: venv + install overlay + loopback
# ROS discovery).  Usage: tools/run_in_env.sh CMD [ARGS...]
# No `set -u`/`set -e` before sourcing: the venv's and colcon's setup scripts are not
# written for them.
if [ "$#" -eq 0 ]; then
    echo "usage: $0 CMD [ARGS...]" >&2
    exit 2
fi
# A PYTHONPATH the caller set stays in front of the overlay's (e.g. src/cctm_model, to run
# the tests on the working tree's sources without a rebuild).
caller_pythonpath="${PYTHONPATH:-}"
# shellcheck disable=SC1091
. "$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/env.sh" || exit 1
if [ -n "$caller_pythonpath" ]; then
    export PYTHONPATH="$caller_pythonpath:$PYTHONPATH"
fi
exec "$@"
