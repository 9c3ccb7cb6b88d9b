# shellcheck shell=bash
# Source this from bash, from any directory:   . /path/to/repo/env.sh
# - activates <repo>/.venv (made by `make venv`),
# - puts the venv on CMAKE_PREFIX_PATH / AMENT_PREFIX_PATH so `colcon build` works by hand,
# - sources <repo>/install/setup.bash when the workspace has been built, and puts the
#   installed node executables (install/<pkg>/lib/<pkg>) on PATH,
# - keeps ROS 2 discovery on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless set.
# It changes no shell options of the calling shell.

if [ -z "${BASH_VERSION:-}" ]; then
    echo "env.sh: source this file from bash" >&2
    return 1 2>/dev/null || exit 1
fi

CCTM_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
export CCTM_ROOT

if [ ! -f "$CCTM_ROOT/.venv/bin/activate" ]; then
    echo "env.sh: no virtual environment at $CCTM_ROOT/.venv: run 'make -C $CCTM_ROOT venv'" >&2
    return 1 2>/dev/null || exit 1
fi

# The venv's activate and colcon's setup.bash are not written for `set -u`: lift it while
# they run and put it back afterwards (all other shell options are left alone).
case "$-" in *u*) _cctm_nounset=1; set +u ;; *) _cctm_nounset=0 ;; esac

# shellcheck disable=SC1091
. "$CCTM_ROOT/.venv/bin/activate"

# Prepend a directory to a colon-separated variable unless it is already in it.
_cctm_path_prepend() {
    local var="$1" dir="$2" cur
    cur="${!var:-}"
    case ":$cur:" in
        *":$dir:"*) ;;
        *) export "$var=$dir${cur:+:$cur}" ;;
    esac
}
_cctm_path_prepend CMAKE_PREFIX_PATH "$VIRTUAL_ENV"
_cctm_path_prepend AMENT_PREFIX_PATH "$VIRTUAL_ENV"
unset -f _cctm_path_prepend

export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"

if [ -f "$CCTM_ROOT/install/setup.bash" ]; then
    # shellcheck disable=SC1091
    . "$CCTM_ROOT/install/setup.bash"
    # No ros2cli here: put the installed executables (lib/<pkg>/, where `ros2 run` looks on
    # a full ROS install) on PATH, so `model_node`, `bringup`, `cctm-bag` ... are commands.
    for _cctm_pkg in cctm_model cctm_sim_driver; do
        case ":$PATH:" in
            *":$CCTM_ROOT/install/$_cctm_pkg/lib/$_cctm_pkg:"*) ;;
            *) PATH="$CCTM_ROOT/install/$_cctm_pkg/lib/$_cctm_pkg:$PATH" ;;
        esac
    done
    export PATH
    unset _cctm_pkg
fi

if [ "$_cctm_nounset" = 1 ]; then set -u; fi
unset _cctm_nounset
