#!/usr/bin/env bash
# Run one scenario with one controller as a ROS 2 node graph and record it to a rosbag2.
#
#   scripts/run_case.sh CASE CONTROLLER [--out DIR] [--mode lockstep|realtime]
#                       [--duration S] [--domain-id N] [--namespace NS]
#                       [--storage mcap|sqlite3] [--profile paper|physical]
#                       [--overlay NAME]... [--no-record] [--topics LIST]
#
# CASE: a config/scenarios/<CASE>.yaml (case1_climb, case2_gust); CONTROLLER: bstc|bsmc|pid.
# --profile: the plant profile config/profiles/<NAME>.yaml (default paper: the paper's own
# model; physical: air drag, drag-borne gust, rotor limits). --overlay NAME|FILE.yaml: applied
# after the profile (repeatable).
# Every node gets the params files quad_control.core.scenario lists for it (the same files
# the in-process runner reads). Start order: recorder, reference, disturbance, controller,
# plant last; the script waits for the plant to finish, then SIGINTs the others (recorder
# last, so it drains what is still in flight) and waits for each, bounded. A trap on
# EXIT/INT/TERM stops whatever is still running: no process is ever left behind.
# Prints the bag path and the recorded counts. Exit code: the plant's (0 ok, 1 runtime
# failure such as a lockstep timeout, 2 bad configuration), or 1 if a node failed.
# Runs are isolated by --domain-id (default: $ROS_DOMAIN_ID or 0) and/or --namespace, so
# three runs can go at once. --topics: the recorder's comma-separated topics (default: the
# recorder_node default: the five loop topics and plant_status; e.g. add odom).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=lib/common.sh
. "$root/scripts/lib/common.sh"
usage() { usage_lines 3 8; }
(($# >= 2)) || usage
case_name="$1"
law="$2"
shift 2
out=""
mode="lockstep"
duration=""
domain_id="${ROS_DOMAIN_ID:-0}"
namespace=""
storage="mcap"
record=1
topics=""
overlays=()
profile=paper
while (($#)); do
    case "$1" in
        --out) out="${2:?--out needs a directory}"; shift 2 ;;
        --mode) mode="${2:?--mode needs lockstep|realtime}"; shift 2 ;;
        --duration) duration="${2:?--duration needs seconds}"; shift 2 ;;
        --domain-id) domain_id="${2:?--domain-id needs a number}"; shift 2 ;;
        --namespace) namespace="${2:?--namespace needs a name}"; shift 2 ;;
        --storage) storage="${2:?--storage needs mcap|sqlite3}"; shift 2 ;;
        --overlay) overlays+=("${2:?--overlay needs a name}"); shift 2 ;;
        --profile) profile="${2:?--profile needs paper|physical}"; shift 2 ;;
        --no-record) record=0; shift ;;
        --topics) topics="${2:?--topics needs a comma-separated list}"; shift 2 ;;
        -h | --help) usage ;;
        *) echo "run_case.sh: unknown option '$1'" >&2; exit 2 ;;
    esac
done
case "$mode" in lockstep | realtime) ;; *)
    echo "run_case.sh: --mode: '$mode' is not allowed; allowed lockstep|realtime" >&2; exit 2 ;;
esac
check_domain_id run_case.sh "$domain_id"
if [[ -n "$duration" ]]; then
    [[ "$duration" =~ ^[0-9]*\.?[0-9]+$ ]] || {
        echo "run_case.sh: --duration: '$duration' is not a number of seconds" >&2; exit 2
    }
    [[ "$duration" == *.* ]] || duration="$duration.0"  # ROS needs a float literal
fi

ensure_ros_env
export_ros_run_env "$domain_id"

stamp="$(date +%Y%m%d-%H%M%S)"
out="${out:-$root/runs/${case_name}_${law}_${mode}_${stamp}}"
out="$(realpath -m "$out")"
log_dir="${out}.logs"
mkdir -p "$(dirname "$out")" "$log_dir"
export ROS_LOG_DIR="$log_dir/ros"
subscribers=$((3 + record))

# Params files per node, from quad_control.core.scenario (the in-process runner's list), plus
# one generated run.yaml with this run's node-specific settings, last. A '-p' override would
# not do: ROS applies it like '/**', and a node's own section (e.g. the scenario's plant_node
# duration) wins over '/**'. With a namespace, node sections are renamed '/NS/node' (a plain
# 'node:' section matches only the un-namespaced node) into copies under the log directory.
node_files="$(python - "$case_name" "$law" "$log_dir" "$namespace" "$mode" "$out" "$storage" \
    "$subscribers" "$duration" "$topics" "$profile" ${overlays[@]+"${overlays[@]}"} <<'PY'
import sys
from pathlib import Path

import yaml

from quad_control.core.controllers import controller_class
from quad_control.core.controllers.base import load_params
from quad_control.core.scenario import node_param_files
from quad_sim.core.schema import ConfigError

case, law, log_dir, ns, mode, out, storage, subscribers, duration, topics, profile, *overlays = (
    sys.argv[1:])
log_dir, ns = Path(log_dir), ns.strip("/")
ctrl = f"{law}_node"
try:
    files = {n: node_param_files(case, law, n, overlays=overlays, profile=profile)
             for n in ("plant_node", "reference_node", "disturbance_node", ctrl)}
    period = load_params(controller_class(law), files[ctrl]).control_period
except ConfigError as exc:
    sys.exit(f"run_case.sh: {exc}")
run = {
    "plant_node": {"mode": mode, "control_period": period,
                   "lockstep": {"state_subscribers": int(subscribers)}},
    "reference_node": {"control_period": period},
    "disturbance_node": {"control_period": period},
    "recorder_node": {"output": out, "storage": storage},
    "/**": {"graph": {"run_id": __import__("uuid").uuid4().hex}},  # this run's messages only
}
if duration:
    run["plant_node"]["duration"] = float(duration)
if topics:
    run["recorder_node"]["topics"] = topics
if mode == "realtime":
    # Real time: the controller's wall-clock watchdog (docs/reliability.md); lockstep waits
    # for its inputs by design and stays bit-identical to the in-process runner.
    run[ctrl] = {"safety": {"watchdog": True}}


def section(name):
    return f"/{ns}/{name}" if ns and not name.startswith("/") else name


(log_dir / "params").mkdir(exist_ok=True)
run_file = log_dir / "params" / "run.yaml"
run_file.write_text(yaml.safe_dump({section(n): {"ros__parameters": p} for n, p in run.items()}))
files["recorder_node"] = []
for node, paths in files.items():
    if ns:
        copies = []
        for i, path in enumerate(paths):
            doc = yaml.safe_load(Path(path).read_text()) or {}
            copy = log_dir / "params" / f"{node}_{i}_{Path(path).name}"
            copy.write_text(yaml.safe_dump({section(k): v for k, v in doc.items()}))
            copies.append(copy)
        paths = copies
    print("\t".join([node.removesuffix("_node") if node != ctrl else "controller",
                     *map(str, paths), str(run_file)]))
PY
)" || exit 2
# ros_args NAME -> the --params-file words of that node, one per line.
ros_args() {
    local line f
    line="$(grep -P "^$1\t" <<<"$node_files")"
    IFS=$'\t' read -r -a parts <<<"$line"
    for f in "${parts[@]:1}"; do printf -- '--params-file\n%s\n' "$f"; done
}

ns_args=()
[[ -n "$namespace" ]] && ns_args=(-r "__ns:=/${namespace#/}")

pids=()
names=()
cleanup() {
    local i pid
    for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
        pid="${pids[$i]}"
        kill -0 "$pid" 2>/dev/null && kill -INT "$pid" 2>/dev/null || true
    done
    for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
        stop_pid "${pids[$i]}" "${names[$i]}" || true
    done
}
# stop_pid PID NAME: SIGINT (repeated each second: a node still importing has not installed
# its handler yet), up to 10 s, then SIGKILL; returns the exit code.
stop_pid() {
    local pid="$1" t=0
    while kill -0 "$pid" 2>/dev/null && ((t < 100)); do
        ((t % 10 == 0)) && kill -INT "$pid" 2>/dev/null
        sleep 0.1
        t=$((t + 1))
    done
    if kill -0 "$pid" 2>/dev/null; then
        echo "run_case.sh: $2 did not stop after SIGINT; killing it" >&2
        kill -KILL "$pid" 2>/dev/null || true
    fi
    local rc=0
    wait "$pid" 2>/dev/null || rc=$?
    return "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# start NAME NICENESS PKG EXE ARGS...: background process, output to the log dir. Nodes off
# the critical path (recorder; reference and disturbance, which publish ahead) run at a
# lower CPU priority so that on 2 cores the plant <-> controller round trip goes first.
start() {
    local name="$1" niceness="$2"
    shift 2
    nice -n "$niceness" "$root/scripts/ros2run" "$@" >"$log_dir/$name.log" 2>&1 &
    pids+=($!)
    names+=("$name")
}

mapfile -t plant_files < <(ros_args plant)
mapfile -t ctrl_files < <(ros_args controller)
mapfile -t ref_files < <(ros_args reference)
mapfile -t dist_files < <(ros_args disturbance)
mapfile -t rec_files < <(ros_args recorder)

if ((record)); then
    start recorder 10 quad_control recorder_node --ros-args ${ns_args[@]+"${ns_args[@]}"} \
        "${rec_files[@]}"
fi
start reference 5 quad_control reference_node --ros-args ${ns_args[@]+"${ns_args[@]}"} \
    "${ref_files[@]}"
start disturbance 5 quad_sim disturbance_node --ros-args ${ns_args[@]+"${ns_args[@]}"} \
    "${dist_files[@]}"
start controller 0 quad_control "${law}_node" --ros-args ${ns_args[@]+"${ns_args[@]}"} \
    "${ctrl_files[@]}"
"$root/scripts/ros2run" quad_sim plant_node --ros-args ${ns_args[@]+"${ns_args[@]}"} \
    "${plant_files[@]}" > >(tee "$log_dir/plant.log") 2>&1 &
plant_pid=$!
pids+=("$plant_pid")
names+=(plant)
plant_rc=0
wait "$plant_pid" || plant_rc=$?
unset 'pids[-1]' 'names[-1]'

# Stop the publishers first (each waits for its last messages to be acknowledged), the
# recorder last (it drains, closes the bag and prints its counts).
rc=$plant_rc
for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
    [[ "${names[$i]}" == recorder ]] && continue
    node_rc=0
    stop_pid "${pids[$i]}" "${names[$i]}" || node_rc=$?
    if ((node_rc != 0 && rc == 0)); then
        echo "run_case.sh: ${names[$i]} exited with $node_rc (log: $log_dir/${names[$i]}.log)" >&2
        rc=1
    fi
done
if ((record)); then
    rec_rc=0
    stop_pid "${pids[0]}" recorder || rec_rc=$?
    cat "$log_dir/recorder.log" | grep -E '^\[recorder_node\] (bag|error)' || true
    if ((rec_rc != 0)); then
        echo "run_case.sh: recorder exited with $rec_rc (log: $log_dir/recorder.log)" >&2
        ((rc == 0)) && rc=1
    fi
    echo "bag: $out"
fi
pids=()
names=()
exit "$rc"
