# shellcheck shell=bash
# Source me (bash): `. scripts/env.sh` -> the venv, the ament underlay and the workspace overlay.
#
# Safe under `set -u`. Never builds: run scripts/setup.sh first. Exports
# ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless it is already set, so nodes do not multicast
# onto the network, and FASTRTPS_DEFAULT_PROFILES_FILE=config/dds/fastdds_timing.xml unless it
# is already set (Fast DDS discovery and heartbeat timing: start-up and stop in well under a
# second instead of up to 3 s each; docs/performance.md). With a system ROS 2 Jazzy, source
# its setup.bash before this file.
# Puts quad-analyze and quad-tune (install/quad_control/lib/quad_control) on PATH. On the
# wheel install, puts the venv's ROS library folders on LD_LIBRARY_PATH and sets the wheels'
# bootstrapper guard, so Python processes do not re-execute themselves to do it.

_quad_env() {
    local root venv mode had_u=0 lib
    root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
    venv="$root/.venv"
    if [[ ! -x "$venv/bin/python" || ! -f "$venv/.quad-setup-stamp" ]]; then
        echo "env.sh: no usable .venv in $root; run scripts/setup.sh first" >&2
        return 1
    fi
    mode="$(sed -n '1s/^mode=\([a-z]*\).*/\1/p' "$venv/.quad-setup-stamp")"
    if [[ "$mode" == system && "${ROS_DISTRO:-}" != jazzy ]]; then
        echo "env.sh: this workspace was set up on a system ROS 2 Jazzy; source its" \
            "setup.bash first" >&2
        return 1
    fi

    export VIRTUAL_ENV="$venv"
    case ":$PATH:" in
        *":$venv/bin:"*) ;;
        *) export PATH="$venv/bin:$PATH" ;;
    esac
    if [[ "$mode" == wheels ]]; then
        case ":${AMENT_PREFIX_PATH:-}:" in
            *":$venv:"*) ;;
            *) export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
        esac
    fi

    if [[ -f "$root/install/setup.bash" ]]; then
        # colcon's setup scripts read unset variables (COLCON_TRACE, ...): relax -u around them.
        [[ $- == *u* ]] && had_u=1
        set +u
        # shellcheck disable=SC1091
        . "$root/install/setup.bash"
        ((had_u)) && set -u
        # colcon leaves an empty entry (= the current directory) at the end: drop it.
        LD_LIBRARY_PATH="${LD_LIBRARY_PATH%:}"
        export LD_LIBRARY_PATH="${LD_LIBRARY_PATH#:}"
        # The command-line tools (quad-analyze, quad-tune) install next to the nodes in
        # lib/quad_control (where `ros2 run` looks): put that folder on PATH as well.
        case ":$PATH:" in
            *":$root/install/quad_control/lib/quad_control:"*) ;;
            *) export PATH="$root/install/quad_control/lib/quad_control:$PATH" ;;
        esac
    else
        echo "env.sh: no install/ overlay yet; run scripts/setup.sh to build src/" >&2
    fi
    if [[ "$mode" == wheels ]]; then
        # The ROS wheels' bootstrapper (a .pth file) re-executes every Python process once,
        # with the venv's lib/ and site-packages/ros_*.libs/ on LD_LIBRARY_PATH, unless its
        # guard variable is set. Put those folders there and set the guard: each process then
        # starts once (docs/performance.md, The main job). scripts/setup.sh clears the guard
        # for its own processes: a pip install may add a folder.
        for lib in "$venv"/lib/python3*/site-packages/ros_*.libs "$venv/lib"; do
            [[ -d "$lib" ]] || continue
            case ":${LD_LIBRARY_PATH:-}:" in
                *":$lib:"*) ;;
                *) LD_LIBRARY_PATH="$lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}" ;;
            esac
        done
        export LD_LIBRARY_PATH _ROS_WHEELS_BOOTSTRAP_COMPLETE=1
    fi
    export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
    export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$root/config/dds/fastdds_timing.xml}"
    return 0
}
_quad_env
_quad_env_rc=$?
unset -f _quad_env
# shellcheck disable=SC2317
return "$_quad_env_rc" 2>/dev/null || exit "$_quad_env_rc"
