#!/usr/bin/env bash
# Run one scenario with one controller as a ROS 2 node graph and record it to a rosbag2.
#
#   scripts/run_case.sh CASE CONTROLLER [--out DIR] [--mode lockstep|realtime]
#                       [--duration S] [--domain-id N] [--namespace NS]
#                       [--storage mcap|sqlite3] [--profile paper|physical]
#                       [--overlay NAME]... [--no-record] [--topics LIST]
#                       [--run-id ID] [--recorder-lag N] [--clock publish|system|follow]
#                       [--match-timeout S] [--step-timeout S] [--rt-priority N]
#                       [--status-every K] [--cpu-latency US]
#                       [--schedule-output block|sample]
#
# CASE: a config/scenarios/<CASE>.yaml (case1_climb, case2_gust); CONTROLLER: a registered
# law (python -m quad_control.experiments.laws list: pid, bsmc, bstc, ...).
# --profile: the plant profile config/profiles/<NAME>.yaml (default paper: the paper's own
# model; physical: air drag, drag-borne gust, rotor limits). --overlay NAME|FILE.yaml: applied
# after the profile (repeatable).
# Every node gets the params files quad_control.core.scenario lists for it (the same files
# the in-process runner reads). Start order: recorder, reference, disturbance, controller,
# plant last; the script waits for the plant to finish, then SIGINTs the others (recorder
# last: the publishers exit once their last messages are acknowledged, so the recorder then
# has them all and drains for 0.05 s only) and waits for each, bounded. A trap on
# EXIT/INT/TERM stops whatever is still running: no process is ever left behind.
# Prints the bag path and the recorded counts. Exit code: the plant's (0 ok, 1 runtime
# failure such as a lockstep timeout, 2 bad configuration), or 1 if a node failed.
# Isolation: every run takes a free ROS_DOMAIN_ID, locked (scripts/lib/common.sh, the lock
# files of test/ros_testing.py) for as long as its processes live; --domain-id N uses N and
# refuses (exit 2, one line) when another live run holds it (a domain its parent locked,
# run_comparison.sh or a test, is accepted). Prints "domain: N". Every node is watched: one
# that exits before the plant is done stops the run (exit 1, one line naming the node and its
# exit status); the bag is closed (after a recorder death: its file repaired in place up to
# the last complete chunk, python -m quad_control.bagio recover). In lockstep a bag with lost, duplicated or foreign messages fails the run
# (python -m quad_control.bagcheck). An --out that cannot be written is refused (exit 2)
# before any node starts. --topics: the recorder's comma-separated topics (default: the
# recorder_node default: the five loop topics and plant_status; e.g. add odom). --run-id:
# the run's graph.run_id (default: a fresh one), for observers that must take its messages.
# --recorder-lag N: lockstep back-pressure, the most states the plant publishes ahead of what
# the recorder reported stored (default 1000; 0 = off). --clock: the plant's clock.mode
# (default publish: its stamps on /clock; system: no /clock, e.g. every vehicle of a fleet
# but one; follow: realtime only, stamps and steps follow an external /clock).
# --match-timeout S: every node's graph.match_timeout (start-up wait for its peers, default
# 120 s: a niced recorder took over 30 s to start at load 15; more for many graphs at once
# on a loaded machine, e.g. a fleet). --step-timeout S:
# the plant's lockstep.step_timeout (default 5 s: the wall time one step may wait for its
# inputs; the recorder's back-pressure waits 6x this for progress), more on a starved machine.
# --rt-priority N (realtime only, 1..98): every node under the SCHED_RR real-time policy (chrt
# -r) instead of nice: plant and controller at N + 1, reference and disturbance at N, recorder
# at N (so ordinary load cannot deschedule the loop; the kernel's RT throttling still caps
# their CPU). Refused (exit 2) where this process may not set it (needs root or
# CAP_SYS_NICE). docs/performance.md, Real-time mode.
# --status-every K (1..1000000, default 1): the controller's output.status_every, a
# controller_status for every K-th step only (the bag check and the reader take the stride
# from its sequence numbers). docs/interfaces.md, Cost per step.
# --schedule-output block|sample (default block): reference_node's and disturbance_node's
# output: one reference_block / disturbance_block message per lookahead steps, or
# (sample, interface version 1) one reference / disturbance message per step; with sample
# the recorder's default topics name reference,disturbance. docs/interfaces.md, Interface
# versions.
# --cpu-latency US (0..2000000000): hold a CPU latency request of US microseconds
# (/dev/cpu_dma_latency, the kernel's PM QoS) for as long as the run lasts: with 0 an idle
# CPU polls instead of halting, so a timer tick or a message wakes it without the halt's exit
# latency (large in a VM), at the cost of idle CPU time. Refused (exit 2) where the device
# cannot be written (needs root). docs/performance.md, Real-time mode.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=lib/common.sh
. "$root/scripts/lib/common.sh"
usage() { usage_lines 3 10; }
(($# >= 2)) || usage
case_name="$1"
law="$2"
shift 2
out=""
mode="lockstep"
duration=""
domain_id=""
run_id=""
recorder_lag=1000
namespace=""
storage="mcap"
record=1
topics=""
overlays=()
profile=paper
clock=publish
match_timeout=""
step_timeout=""
rt_priority=""
status_every=1
cpu_latency=""
schedule_output=block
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
        --run-id) run_id="${2:?--run-id needs an id}"; shift 2 ;;
        --recorder-lag) recorder_lag="${2:?--recorder-lag needs a number of states}"; shift 2 ;;
        --clock) clock="${2:?--clock needs publish|system|follow}"; shift 2 ;;
        --match-timeout) match_timeout="${2:?--match-timeout needs seconds}"; shift 2 ;;
        --step-timeout) step_timeout="${2:?--step-timeout needs seconds}"; shift 2 ;;
        --rt-priority) rt_priority="${2:?--rt-priority needs a priority 1..98}"; shift 2 ;;
        --status-every) status_every="${2:?--status-every needs a number of steps}"; shift 2 ;;
        --cpu-latency) cpu_latency="${2:?--cpu-latency needs microseconds}"; shift 2 ;;
        --schedule-output) schedule_output="${2:?--schedule-output needs block|sample}"; shift 2 ;;
        -h | --help) usage ;;
        *) echo "run_case.sh: unknown option '$1'" >&2; exit 2 ;;
    esac
done
case "$mode" in lockstep | realtime) ;; *)
    echo "run_case.sh: --mode: '$mode' is not allowed; allowed lockstep|realtime" >&2; exit 2 ;;
esac
case "$schedule_output" in block | sample) ;; *)
    echo "run_case.sh: --schedule-output: '$schedule_output' is not allowed; allowed block|sample" >&2
    exit 2 ;;
esac
case "$clock" in publish | system | follow) ;; *)
    echo "run_case.sh: --clock: '$clock' is not allowed; allowed publish|system|follow" >&2; exit 2 ;;
esac
[[ "$clock" != follow || "$mode" == realtime ]] || {
    echo "run_case.sh: --clock: 'follow' is not allowed with --mode $mode; allowed publish|system" >&2
    exit 2
}
[[ -z "$domain_id" ]] || check_domain_id run_case.sh "$domain_id"
[[ "$recorder_lag" =~ ^[0-9]+$ ]] && ((recorder_lag == 0 || recorder_lag >= 200)) || {
    echo "run_case.sh: --recorder-lag: '$recorder_lag' is not allowed; allowed 0 or >= 200" >&2
    exit 2
}
[[ "$status_every" =~ ^[0-9]+$ ]] && ((10#$status_every >= 1 && 10#$status_every <= 1000000)) || {
    echo "run_case.sh: --status-every: '$status_every' is not allowed; allowed 1..1000000" >&2
    exit 2
}
status_every=$((10#$status_every))
for opt in match_timeout step_timeout; do
    value="${!opt}"
    [[ -z "$value" ]] || { [[ "$value" =~ ^[0-9]*\.?[0-9]+$ ]] &&
        awk -v v="$value" 'BEGIN {exit !(v > 0 && v <= 3600)}'; } || {
        echo "run_case.sh: --${opt//_/-}: '$value' is not allowed; allowed (0, 3600] s" >&2
        exit 2
    }
done
if [[ -n "$rt_priority" ]]; then
    [[ "$rt_priority" =~ ^[0-9]+$ ]] && ((10#$rt_priority >= 1 && 10#$rt_priority <= 98)) || {
        echo "run_case.sh: --rt-priority: '$rt_priority' is not allowed; allowed 1..98" >&2; exit 2
    }
    rt_priority=$((10#$rt_priority))
    [[ "$mode" == realtime ]] || {
        echo "run_case.sh: --rt-priority: not allowed with --mode $mode; allowed with --mode realtime" >&2
        exit 2
    }
    chrt -r "$((rt_priority + 1))" true 2>/dev/null || {
        echo "run_case.sh: --rt-priority: SCHED_RR not permitted for this process (needs root or CAP_SYS_NICE); allowed: omit --rt-priority" >&2
        exit 2
    }
fi
[[ -z "$cpu_latency" ]] || check_cpu_latency run_case.sh "$cpu_latency"
if [[ -n "$duration" ]]; then
    [[ "$duration" =~ ^[0-9]*\.?[0-9]+$ ]] || {
        echo "run_case.sh: --duration: '$duration' is not a number of seconds" >&2; exit 2
    }
    [[ "$duration" == *.* ]] || duration="$duration.0"  # ROS needs a float literal
fi

stamp="$(date +%Y%m%d-%H%M%S)"
out="${out:-$root/runs/${case_name}_${law}_${mode}_${stamp}}"
out="$(realpath -m "$out")"
log_dir="${out}.logs"
check_out_dir run_case.sh "$out" "$record"

ensure_ros_env
lock_run_domain run_case.sh "$domain_id"
domain_id="$LOCKED_DOMAIN"
echo "domain: $domain_id"
export_ros_run_env "$domain_id"
export ROS_LOG_DIR="$log_dir/ros"
subscribers=$((3 + record))
[[ -n "$run_id" ]] || run_id="$(od -An -N16 -tx1 /dev/urandom | tr -d ' \n')"  # 128 random bits

# Params files per node, from quad_control.core.scenario (the in-process runner's list), plus
# one generated run.yaml with this run's node-specific settings, last. A '-p' override would
# not do: ROS applies it like '/**', and a node's own section (e.g. the scenario's plant_node
# duration) wins over '/**'. With a namespace, node sections are renamed '/NS/node' (a plain
# 'node:' section matches only the un-namespaced node) into copies under the log directory.
node_files="$(python - "$case_name" "$law" "$log_dir" "$namespace" "$mode" "$out" "$storage" \
    "$subscribers" "$duration" "$topics" "$profile" "$run_id" "$record" "$recorder_lag" "$clock" "$match_timeout" "$step_timeout" \
    "$status_every" "$schedule_output" ${overlays[@]+"${overlays[@]}"} <<'PY'
import sys
from pathlib import Path

import yaml

from quad_control.core.controllers import controller_class
from quad_control.core.controllers.base import load_params
from quad_control.core.scenario import node_param_files
from quad_common.schema import ConfigError

(case, law, log_dir, ns, mode, out, storage, subscribers, duration, topics, profile, run_id,
 record, recorder_lag, clock, match_timeout, step_timeout, status_every, schedule_output,
 *overlays) = sys.argv[1:]
log_dir, ns = Path(log_dir), ns.strip("/")
ctrl = f"{law}_node"
try:
    files = {n: node_param_files(case, law, n, overlays=overlays, profile=profile)
             for n in ("plant_node", "reference_node", "disturbance_node", ctrl)}
    period = load_params(controller_class(law), files[ctrl]).control_period
except ConfigError as exc:
    sys.exit(f"run_case.sh: {exc}")
# The plant starts once these nodes (names relative to its namespace) hold matched state
# subscriptions: named, so that an observer on the domain (echo_state, a second recorder)
# can neither stand in for one of them nor hold the start back. The schedule publishers
# follow state through their <node>_state_probe helper node.
peers = [ctrl, "reference_node_state_probe", "disturbance_node_state_probe"]
recorded = record == "1" and "state" in (topics or "state").split(",")
if recorded:
    peers.insert(0, "recorder_node")
lockstep = {"state_subscribers": int(subscribers), "state_peers": ",".join(peers)}
if recorded and mode == "lockstep" and int(recorder_lag):
    # Back-pressure: state(t_k) waits until the recorder has stored all but recorder_lag
    # of the states before it (it reports every progress_every states), so an overloaded
    # recorder holds the loop back instead of falling behind (docs/reliability.md).
    lockstep["recorder_lag"] = int(recorder_lag)
run = {
    "plant_node": {
        "mode": mode, "control_period": period, "lockstep": lockstep, "clock": {"mode": clock}
    },
    "reference_node": {"control_period": period, "output": schedule_output},
    "disturbance_node": {"control_period": period, "output": schedule_output},
    # drain_time: this script stops the recorder only after every publisher has exited, and
    # each waits for its last messages to be acknowledged first, so nothing is in flight then:
    # the recorder takes what is queued and closes (its default, 0.5 s of silence, is for a
    # recorder stopped beside running publishers).
    "recorder_node": {
        "output": out, "storage": storage, "progress": recorded, "drain_time": 0.05
    },
    "/**": {"graph": {"run_id": run_id}},  # this run's messages only
}
if duration:
    run["plant_node"]["duration"] = float(duration)
if match_timeout:
    run["/**"]["graph"]["match_timeout"] = float(match_timeout)
if step_timeout:
    lockstep["step_timeout"] = float(step_timeout)
if schedule_output == "sample" and not topics:
    # recorder_node's default topics with the per-step reference and disturbance (version 1)
    topics = "state,reference,disturbance,control_input,controller_status,plant_status,/diagnostics"
if topics:
    run["recorder_node"]["topics"] = topics
if mode == "realtime":
    # Real time: the controller's wall-clock watchdog (docs/reliability.md); lockstep waits
    # for its inputs by design and stays bit-identical to the in-process runner.
    run[ctrl] = {"safety": {"watchdog": True}}
if int(status_every) != 1:
    run.setdefault(ctrl, {})["output"] = {"status_every": int(status_every)}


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

pids=()   # started nodes, in start order ("" once reaped)
names=()
quiet=0   # failure path: only the one stderr line naming the failure; the rest to the log
note() {
    if ((quiet)); then echo "run_case.sh: $*" >>"$log_dir/run_case.log"; else echo "run_case.sh: $*" >&2; fi
}
cleanup() {
    local i
    for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
        [[ -n "${pids[$i]}" ]] && kill -0 "${pids[$i]}" 2>/dev/null &&
            kill -INT "${pids[$i]}" 2>/dev/null || true
    done
    for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
        [[ -n "${pids[$i]}" ]] && { stop_pid "${pids[$i]}" "${names[$i]}" 20 || true; }
    done
    wait 2>/dev/null || true  # the plant log's tee (a process substitution) too
    return 0
}
# stop_pid PID NAME [TERM_AFTER [KILL_AFTER]]: SIGINT (repeated each second: a node still
# importing has not installed its handler yet), after TERM_AFTER tenths of a second SIGTERM (a
# stopping node then gives up waiting for acknowledgements: a dead peer never sends them), up
# to KILL_AFTER tenths (default 100: 10 s) in all, then SIGKILL; returns the exit code.
stop_pid() {
    local pid="$1" t=0 term_after="${3:-0}" kill_after="${4:-100}"
    while kill -0 "$pid" 2>/dev/null && ((t < kill_after)); do
        ((t % 10 == 0)) && kill -INT "$pid" 2>/dev/null
        ((term_after && t == term_after)) && kill -TERM "$pid" 2>/dev/null
        sleep 0.1
        t=$((t + 1))
    done
    if kill -0 "$pid" 2>/dev/null; then
        note "$2 did not stop after SIGINT; killing it"
        kill -KILL "$pid" 2>/dev/null || true
    fi
    local rc=0
    { wait "$pid" || rc=$?; } 2>/dev/null
    return "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# sched_prefix NICENESS: the scheduling prefix of a node. Nodes off the critical path
# (recorder; reference and disturbance, which publish ahead) run at a lower CPU priority so
# that on 2 cores the plant <-> controller round trip goes first: niced, or with
# --rt-priority N at SCHED_RR N (the critical ones, niceness 0, at N + 1).
sched_prefix() {
    if [[ -z "$rt_priority" ]]; then
        echo nice -n "$1"
    elif (($1 == 0)); then
        echo chrt -r "$((rt_priority + 1))"
    else
        echo chrt -r "$rt_priority"
    fi
}

# start NAME NICENESS PKG EXE ARGS...: background process, output to the log dir, under
# sched_prefix NICENESS.
start() {
    local name="$1" niceness="$2"
    shift 2
    # shellcheck disable=SC2046  # the prefix's words
    $(sched_prefix "$niceness") "$root/scripts/ros2run" "$@" >"$log_dir/$name.log" 2>&1 &
    pids+=($!)
    names+=("$name")
}

# status_text RC: "status 1", or "status 137 (SIGKILL)" for a death by signal.
status_text() {
    if (($1 > 128)) && sig="$(kill -l "$(($1 - 128))" 2>/dev/null)"; then
        echo "status $1 (SIG$sig)"
    else
        echo "status $1"
    fi
}
# last_error NAME: the last error line of that node's log (the text after the logger prefix).
last_error() {
    local f="$log_dir/$1.log"
    [[ "$1" == plant ]] && f="$log_dir/plant.log"
    grep -E '^\[ERROR\]|^error: ' "$f" 2>/dev/null | tail -n 1 | sed -E 's/^\[ERROR\] \[[^]]*\] \[[^]]*\]: //; s/^error: //' |
        cut -c1-300 || true
}
# stop_nodes TERM_AFTER [KILL_AFTER]: stop every node still running: the publishers all at
# once (plant, controller, disturbance, reference: each waits for its last messages to be
# acknowledged; SIGINT repeated each second, SIGTERM after TERM_AFTER tenths of a second if
# not 0, SIGKILL after KILL_AFTER tenths, default 100: 10 s), then the recorder (it drains, closes the bag and prints its counts), the same
# way. Sets rec_rc; returns 1 if a publisher failed.
stop_nodes() {
    local i t node_rc failed=0 alive kill_at="${2:-100}"
    for ((t = 0; t <= kill_at; t++)); do
        alive=0
        for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
            [[ -z "${pids[$i]}" || "${names[$i]}" == recorder ]] && continue
            kill -0 "${pids[$i]}" 2>/dev/null || continue
            alive=1
            if ((t == kill_at)); then
                note "${names[$i]} did not stop after SIGINT; killing it"
                kill -KILL "${pids[$i]}" 2>/dev/null || true
            elif (($1 && t == $1)); then
                kill -TERM "${pids[$i]}" 2>/dev/null || true
            elif ((t % 10 == 0)); then
                kill -INT "${pids[$i]}" 2>/dev/null || true
            fi
        done
        ((alive)) || break
        sleep 0.1
    done
    for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
        [[ -z "${pids[$i]}" || "${names[$i]}" == recorder ]] && continue
        node_rc=0
        { wait "${pids[$i]}" || node_rc=$?; } 2>/dev/null
        pids[i]=""
        if ((node_rc != 0)); then
            note "${names[$i]} exited with $(status_text "$node_rc") (log: $log_dir/${names[$i]}.log)"
            failed=1
        fi
    done
    rec_rc=0
    if ((record)) && [[ -n "${pids[0]}" ]]; then
        stop_pid "${pids[0]}" recorder "$1" "$kill_at" || rec_rc=$?
        pids[0]=""
    fi
    return "$failed"
}

mapfile -t plant_files < <(ros_args plant)
mapfile -t ctrl_files < <(ros_args controller)
mapfile -t ref_files < <(ros_args reference)
mapfile -t dist_files < <(ros_args disturbance)
mapfile -t rec_files < <(ros_args recorder)

if [[ -n "$cpu_latency" ]]; then
    hold_cpu_latency "$cpu_latency"
    note "cpu latency request: $((10#$cpu_latency)) us held for the run (/dev/cpu_dma_latency)"
fi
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
# shellcheck disable=SC2046  # the prefix's words
$(sched_prefix 0) "$root/scripts/ros2run" quad_sim plant_node --ros-args ${ns_args[@]+"${ns_args[@]}"} \
    "${plant_files[@]}" > >(tee "$log_dir/plant.log") 2>&1 &
pids+=($!)
names+=(plant)
t_run=$EPOCHREALTIME

# Watch every node: the first one to exit ends the wait at once (wait -n, no polling).
dead=""
dead_rc=0
while [[ -z "$dead" ]]; do
    live=()
    for pid in "${pids[@]}"; do [[ -n "$pid" ]] && live+=("$pid"); done
    dead_rc=0
    # (stderr: bash's own "Killed" job notice would be a second line)
    { wait -n -p dead "${live[@]}" || dead_rc=$?; } 2>/dev/null
done
for i in "${!pids[@]}"; do [[ "${pids[$i]}" == "$dead" ]] && dead_i=$i; done
dead_name="${names[$dead_i]}"
pids[dead_i]=""
t_dead="$(awk -v a="$t_run" -v b="$EPOCHREALTIME" 'BEGIN {printf "%.1f", b - a}')"

if [[ "$dead_name" != plant || "$dead_rc" != 0 ]]; then
    # A node died (or the plant failed): stop the rest at once, close the bag, one line.
    echo "run_case.sh: $dead_name exited with $(status_text "$dead_rc") after ${t_dead} s" \
        "wall; stopping the run"
    quiet=1
    why="$(last_error "$dead_name")"
    stop_nodes 10 || true
    if [[ "$dead_name" == recorder ]] && ((dead_rc > 128)) && [[ -d "$out" ]]; then
        # Killed: the open segment is lost; rebuild the metadata from the closed ones.
        python -m quad_control.bagio recover "$out" >>"$log_dir/run_case.log" 2>&1 || true
    fi
    if [[ "$dead_name" == plant ]]; then
        what="plant exited with $(status_text "$dead_rc") after ${t_dead} s wall"
    else
        what="$dead_name exited with $(status_text "$dead_rc") ${t_dead} s into the run, before the plant finished; run stopped"
    fi
    ((record)) && what+=", bag closed up to the failure: $out"
    echo "run_case.sh: $what${why:+ ($why)} (log: $log_dir/$dead_name.log)" >&2
    # The plant's own code (1 runtime failure, 2 bad configuration); any other death: 1.
    [[ "$dead_name" == plant ]] && ((dead_rc <= 2)) && exit "$dead_rc"
    exit 1
fi

# The plant is done: stop the publishers first (each waits for its last messages to be
# acknowledged), the recorder last (it drains, closes the bag and prints its counts).
rc=0
# SIGKILL only after graph.ack_timeout (30 s) + 10 s: a node that waits for its last
# acknowledgements gives up by itself after ack_timeout (on a machine at load 50 a starved
# reference_node took 10 s to stop, and a kill at 10 s failed a complete run).
stop_nodes 0 400 || rc=1
if ((record)); then
    grep -E '^\[recorder_node\] (bag|error)' "$log_dir/recorder.log" || true
    if ((rec_rc != 0)); then
        why="$(last_error recorder)"
        note "recorder exited with $(status_text "$rec_rc")${why:+ ($why)} (log: $log_dir/recorder.log)"
        rc=1
    fi
    echo "bag: $out"
    if ((rc == 0)) && [[ "$mode" == lockstep ]]; then
        # Lockstep records every message: a lost, duplicated or foreign one fails the run.
        states="$(sed -nE 's/.*\] done: ([0-9]+) steps.*/\1/p' "$log_dir/plant.log" | tail -n 1)"
        check_rc=0
        check="$(python -m quad_control.bagcheck "$out" ${states:+--states "$states"} 2>&1)" ||
            check_rc=$?
        if ((check_rc != 0)); then
            echo "run_case.sh: ${check#bagcheck: }" >&2
            rc=1
        fi
    fi
fi
pids=()
names=()
exit "$rc"
