#!/usr/bin/env bash
# Run one scenario with one controller as the ROS 2 node graph composed in ONE process
# (plant, reference, disturbance, controller and recorder on one EventsExecutor) and record
# it to a rosbag2 -- the same node classes, parameters and lockstep protocol as
# scripts/run_case.sh, which runs each node as its own process.
#
#   scripts/run_composed.sh CASE CONTROLLER [--out DIR] [--mode lockstep|realtime]
#                           [--duration S] [--domain-id N] [--storage mcap|sqlite3]
#                           [--profile paper|physical] [--overlay NAME]... [--no-record]
#                           [--nodes LIST] [--timing FILE]
#                           [--recorder-thread] [--recorder-subscribe]
#
# --nodes runs a subset in this process (e.g. plant,recorder here and
# reference,disturbance,controller on another host; docs/deployment.md). A process without
# the plant runs until SIGINT/SIGTERM. Exit code: 0 ok, 1 runtime failure, 2 bad
# configuration. Prints "bag: DIR" when it recorded. Domain: as run_case.sh, a free one
# locked for the run's lifetime unless --domain-id N (refused if another live run holds N).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=lib/common.sh
. "$root/scripts/lib/common.sh"
usage() { usage_lines 7 11; }
(($# >= 2)) || usage
case_name="$1"
law="$2"
shift 2
domain_id=""
out=""
mode="lockstep"
pass=()
while (($#)); do
    case "$1" in
        --domain-id) domain_id="${2:?--domain-id needs a number}"; shift 2 ;;
        --out) out="${2:?--out needs a directory}"; shift 2 ;;
        --mode) mode="${2:?--mode needs lockstep|realtime}"; pass+=("$1" "$2"); shift 2 ;;
        --duration | --storage | --profile | --overlay | --nodes | --timing)
            pass+=("$1" "${2:?$1 needs a value}"); shift 2 ;;
        --no-record | --recorder-thread | --recorder-subscribe) pass+=("$1"); shift ;;
        -h | --help) usage ;;
        *) echo "run_composed.sh: unknown option '$1'" >&2; exit 2 ;;
    esac
done
[[ -z "$domain_id" ]] || check_domain_id run_composed.sh "$domain_id"
ensure_ros_env
# A free locked domain unless --domain-id (refused when another live run holds it; a
# domain this run's parent locked, netns_lockstep.sh or a test, is accepted).
lock_run_domain run_composed.sh "$domain_id"
domain_id="$LOCKED_DOMAIN"
export_ros_run_env "$domain_id"
out="${out:-$root/runs/${case_name}_${law}_${mode}_composed_$(date +%Y%m%d-%H%M%S)}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-$(realpath -m "$out").logs/ros}"
exec "$root/scripts/ros2run" quad_control composed_run "$case_name" "$law" --out "$out" \
    ${pass[@]+"${pass[@]}"}
