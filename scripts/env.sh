# Source me (bash, zsh or sh) after `make setup` / `bash scripts/setup_env.sh`:
#     source scripts/env.sh
# What it does, the same as a ROS install would, but without a ROS distro:
#   - puts .venv/bin first on PATH (python, colcon, pytest, ruff and the
#     `pneumatic-suspension` CLI) and sets VIRTUAL_ENV;
#   - sources colcon's install/setup.bash (install/setup.sh outside bash), which
#     sets AMENT_PREFIX_PATH, COLCON_PREFIX_PATH and PYTHONPATH for the install;
#   - defaults RMW_IMPLEMENTATION to rmw_fastrtps_cpp (the only RMW installed).
# The executables are then in install/pneumatic_suspension_ros/lib/pneumatic_suspension_ros/
# (what `ros2 run pneumatic_suspension_ros <exe>` would start; ros2cli is not on PyPI).
# shellcheck shell=bash

if [ -n "${BASH_VERSION:-}" ]; then
    PSR_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
elif [ -n "${ZSH_VERSION:-}" ]; then
    eval 'PSR_ROOT="$(cd "$(dirname "${(%):-%x}")/.." && pwd)"'
elif [ -z "${PSR_ROOT:-}" ]; then
    # POSIX sh cannot tell where a sourced file is: set PSR_ROOT or source
    # this from the repo root.
    PSR_ROOT="$(pwd)"
fi
export PSR_ROOT

if [ ! -x "$PSR_ROOT/.venv/bin/python" ]; then
    echo "scripts/env.sh: $PSR_ROOT/.venv missing; run: make setup" >&2
else
    export VIRTUAL_ENV="$PSR_ROOT/.venv"
    case ":$PATH:" in
        *":$VIRTUAL_ENV/bin:"*) ;;
        *) PATH="$VIRTUAL_ENV/bin:$PATH" ;;
    esac
    export PATH
    # Let the venv's ros_wheels_bootstrapper (a .pth that re-executes Python
    # once with LD_LIBRARY_PATH pointing at the wheels' shared libraries) run for
    # this venv even if the caller came from another one.
    unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
fi

if [ -f "$PSR_ROOT/install/setup.sh" ]; then
    # colcon's scripts are not `set -u` clean (ROS's never were): relax it.
    case $- in *u*) _psr_nounset=1; set +u ;; *) _psr_nounset= ;; esac
    if [ -n "${BASH_VERSION:-}" ] && [ -f "$PSR_ROOT/install/setup.bash" ]; then
        . "$PSR_ROOT/install/setup.bash"
    else
        COLCON_CURRENT_PREFIX="$PSR_ROOT/install"
        . "$PSR_ROOT/install/setup.sh"
    fi
    if [ -n "$_psr_nounset" ]; then set -u; fi
    unset _psr_nounset
else
    echo "scripts/env.sh: $PSR_ROOT/install missing; run: make setup" >&2
fi

export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
