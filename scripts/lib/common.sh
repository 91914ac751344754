# shellcheck shell=bash
# Shared prelude of run_case.sh, run_composed.sh and netns_lockstep.sh. Source it (after
# `set -euo pipefail`) with `root` set to the repository; it defines functions only.

# usage_lines FIRST LAST: print lines FIRST..LAST of the calling script's header comment
# (without the '# ') to stderr and exit 2.
usage_lines() {
    sed -n "$1,$2p" "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
}

# check_domain_id SCRIPT ID: exit 2 with one line unless ID is a ROS domain id 0..232.
check_domain_id() {
    [[ "$2" =~ ^[0-9]+$ ]] && (($2 <= 232)) || {
        echo "$1: --domain-id: '$2' is out of range; allowed 0..232" >&2
        exit 2
    }
}

# ensure_ros_env: source scripts/env.sh unless a ROS 2 environment is active already.
ensure_ros_env() {
    if [[ -z "${AMENT_PREFIX_PATH:-}" || -z "${VIRTUAL_ENV:-}${ROS_DISTRO:-}" ]]; then
        # shellcheck source=../env.sh
        . "$root/scripts/env.sh"
    fi
}

# export_ros_run_env ID: the environment every node of a run inherits (domain ID,
# localhost-only discovery unless set, unbuffered Python output).
export_ros_run_env() {
    export ROS_DOMAIN_ID="$1"
    export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
    export PYTHONUNBUFFERED=1
}
