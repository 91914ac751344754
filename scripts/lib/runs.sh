# shellcheck shell=bash
# Background runs of scripts/run_case.sh from a parent script (run_fleet.sh): start, watch,
# stop. Source it after scripts/lib/common.sh, in a script that ran `set -m` (every run in
# its own process group: a signal reaches it and its nodes, and a run started in the
# background keeps SIGINT). Defines functions only; the runs are in RUN_PIDS / RUN_NAMES.

RUN_PIDS=()
RUN_NAMES=()

# start_run NAME LOG CMD...: CMD in the background (stdin /dev/null), output to LOG, each line
# also on stdout prefixed with "[NAME] ". RUN_PIDS gets CMD's own pid (its exit status).
start_run() {
    local name="$1" log="$2"
    shift 2
    "$@" </dev/null > >(tee "$log" | sed -u "s/^/[$name] /") 2>&1 &
    RUN_PIDS+=($!)
    RUN_NAMES+=("$name")
}

# stop_runs: SIGTERM every run still going (run_case.sh stops its nodes, closes its bag),
# up to 30 s each, then SIGKILL of its process group; reaps them all (RUN_PIDS entries "").
stop_runs() {
    local pid t i
    for pid in "${RUN_PIDS[@]}"; do
        [[ -n "$pid" ]] && kill -0 "$pid" 2>/dev/null && kill -TERM "$pid" 2>/dev/null || true
    done
    for i in "${!RUN_PIDS[@]}"; do
        pid="${RUN_PIDS[$i]}"
        RUN_PIDS[i]=""
        [[ -n "$pid" ]] || continue
        for ((t = 0; t < 300; t++)); do
            kill -0 "$pid" 2>/dev/null || break
            sleep 0.1
        done
        kill -0 "$pid" 2>/dev/null && kill -KILL -- "-$pid" 2>/dev/null || true
        wait "$pid" 2>/dev/null || true
    done
}

# wait_runs SCRIPT: wait for every run; the first one that fails stops the others. Exit
# status: 0 all ok, else the first failure's (2 stays 2: bad configuration; any other 1),
# with one stderr line naming it.
wait_runs() {
    local script="$1" done_pid rc i failed="" first_rc=0 live
    while :; do
        live=()
        for i in "${!RUN_PIDS[@]}"; do [[ -n "${RUN_PIDS[$i]}" ]] && live+=("${RUN_PIDS[$i]}"); done
        ((${#live[@]})) || break
        rc=0
        { wait -n -p done_pid "${live[@]}" || rc=$?; } 2>/dev/null
        for i in "${!RUN_PIDS[@]}"; do
            [[ "${RUN_PIDS[$i]}" == "$done_pid" ]] || continue
            RUN_PIDS[i]=""
            if ((rc != 0)) && [[ -z "$failed" ]]; then
                failed="${RUN_NAMES[$i]}"
                first_rc=$rc
                echo "$script: ${RUN_NAMES[$i]} exited with status $rc; stopping the others" >&2
                stop_runs
            fi
        done
    done
    [[ -z "$failed" ]] && return 0
    ((first_rc == 2)) && return 2
    return 1
}
