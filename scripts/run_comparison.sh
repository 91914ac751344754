#!/usr/bin/env bash
# The main job: BSTC vs BSMC vs PID (the paper's comparison) and every other registered law on
# the paper's scenarios, through the ROS 2 node graph, recorded to rosbag2 and analysed from
# the bags alone.
#
#   scripts/run_comparison.sh [--case case1_climb|case2_gust|all] [--out DIR]
#                             [--mode lockstep|realtime] [--duration S]
#                             [--profile paper|physical|all]
#                             [--actuators profile|ideal|rotor_limited|both]
#                             [--domain-ids A,B,C] [--jobs 1|2|3]
#                             [--graph processes|composed] [--cpu-latency US]
#
# Defaults: --case all, --out runs/<timestamp>/, --mode lockstep, the scenario's duration
# (20 s), --profile paper (the paper's own model: no drag, ideal U1..U4), --actuators profile
# (the profile's own: paper ideal, physical rotor_limited), --jobs from the machine: the
# cores (nproc), at most 3 (2 cores: 2; --mode realtime with five-process graphs: one less
# than the cores, at least 1). A profile with an
# actuator mode is a variant (paper, physical, physical_ideal, paper_rotor_limited).
# Bootstraps the workspace (scripts/setup.sh, a no-op
# when up to date), then per variant and case runs every law of the registry
# (python -m quad_control.experiments.laws list), --jobs at once (one queue over every
# variant and case), with
# scripts/run_case.sh, each on its own ROS_DOMAIN_ID (one of three ids locked like the test
# fixtures do, or the --domain-ids given, that no running run holds), one
# bag each in DIR/<case>/<controller>/ (with more than one variant:
# DIR/<variant>/<case>/<controller>/), the run's output in <controller>.log and its node
# logs in <controller>.logs/ beside it. --graph composed runs each graph's five nodes in one
# process (scripts/run_composed.sh: the same node classes, parameters and lockstep protocol;
# equal messages, test/ros/test_composed.py) instead of five (the default, processes); its
# output, node logs included, is all in <controller>.log. --cpu-latency US holds a CPU
# latency request for the whole job (scripts/run_case.sh --cpu-latency; needs root). Shows the simulated time recorded so far of every
# run. Then writes DIR/report.md (and report.json, per-case metrics and plots in
# <case>/analysis/) from the bags only: python -m quad_control.analysis.comparison report DIR.
# Exit code: 0 all runs ok, 1 a run failed (named on stderr; the report is still written
# from the bags there are; in lockstep a bag with lost messages or missing states counts as
# failed), 2 bad arguments, 130/143 interrupted. A trap stops every run still going
# (SIGTERM, then SIGKILL of its process group): no process is left behind.
set -euo pipefail
set -m  # every run in its own process group: signals reach it, its nodes can be stopped

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=lib/common.sh
. "$root/scripts/lib/common.sh"
controllers=()  # the registry's laws, read after the set-up
all_cases=(case1_climb case2_gust)

usage() {
    sed -n '5,11p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
}
die() {
    echo "run_comparison.sh: $*" >&2
    exit 2
}

command_line="scripts/run_comparison.sh$(printf ' %q' "$@")"
case_arg=all
out=""
mode=lockstep
duration=""
actuators=profile
profile=paper
domain_ids=""
jobs=""
graph=processes
cpu_latency=""
while (($#)); do
    case "$1" in
        --case) case_arg="${2:?--case needs case1_climb|case2_gust|all}"; shift 2 ;;
        --out) out="${2:?--out needs a directory}"; shift 2 ;;
        --mode) mode="${2:?--mode needs lockstep|realtime}"; shift 2 ;;
        --duration) duration="${2:?--duration needs seconds}"; shift 2 ;;
        --actuators) actuators="${2:?--actuators needs profile|ideal|rotor_limited|both}"
            shift 2 ;;
        --profile) profile="${2:?--profile needs paper|physical|all}"; shift 2 ;;
        --domain-ids) domain_ids="${2:?--domain-ids needs three ids A,B,C}"; shift 2 ;;
        --jobs) jobs="${2:?--jobs needs 1|2|3}"; shift 2 ;;
        --graph) graph="${2:?--graph needs processes|composed}"; shift 2 ;;
        --cpu-latency) cpu_latency="${2:?--cpu-latency needs microseconds}"; shift 2 ;;
        -h | --help) usage ;;
        *) die "unknown option '$1' (see --help)" ;;
    esac
done
case "$case_arg" in
    all) cases=("${all_cases[@]}") ;;
    case1_climb | case2_gust) cases=("$case_arg") ;;
    *) die "--case: '$case_arg' is not allowed; allowed case1_climb|case2_gust|all" ;;
esac
case "$graph" in processes | composed) ;; *)
    die "--graph: '$graph' is not allowed; allowed processes|composed" ;;
esac
case "$mode" in lockstep | realtime) ;; *)
    die "--mode: '$mode' is not allowed; allowed lockstep|realtime" ;;
esac
if [[ -n "$duration" ]]; then
    [[ "$duration" =~ ^[0-9]*\.?[0-9]+$ ]] && [[ ! "$duration" =~ ^0*\.?0*$ ]] ||
        die "--duration: '$duration' is not allowed; allowed a number of seconds > 0"
fi
if [[ -z "$jobs" ]]; then
    # One graph per core, at most 3. In lockstep on 2 cores two five-process graphs at once
    # keep both cores busy while one graph starts or stops (docs/performance.md, The main
    # job), and a starved recorder cannot fall behind: its plant waits for it
    # (lockstep.recorder_lag), so an overloaded machine only slows the runs
    # (docs/reliability.md). In real time a graph must keep the wall clock: five-process
    # graphs leave a core to the rest of the machine (cores - 1).
    cores="$(nproc 2>/dev/null || echo 1)"
    jobs=$cores
    [[ "$mode" == realtime && "$graph" == processes ]] && jobs=$((cores - 1))
    ((jobs < 1)) && jobs=1
    ((jobs > 3)) && jobs=3
fi
[[ "$jobs" =~ ^[123]$ ]] || die "--jobs: '$jobs' is not allowed; allowed 1|2|3"
[[ -z "$cpu_latency" ]] || check_cpu_latency run_comparison.sh "$cpu_latency"
# Profiles are the files config/profiles/*.yaml; checked here so that a typo fails before the
# set-up (quad_control.core.scenario checks both again when it resolves the variants).
profiles="$(cd "$root/config/profiles" && ls -- *.yaml | sed 's/\.yaml$//' | paste -sd'|')"
[[ "$profile" == all || "|$profiles|" == *"|$profile|"* ]] ||
    die "profile: '$profile' is not allowed; allowed one of $profiles"
case "$actuators" in profile | ideal | rotor_limited | both) ;; *)
    die "actuators: '$actuators' is not allowed; allowed one of profile|ideal|rotor_limited|both"
esac
ids=()
if [[ -n "$domain_ids" ]]; then
    IFS=, read -r -a ids <<<"$domain_ids"
    ((${#ids[@]} == 3)) || die "--domain-ids: '$domain_ids' is not allowed; allowed A,B,C"
    for id in "${ids[@]}"; do
        [[ "$id" =~ ^[0-9]+$ ]] && ((id >= 1 && id <= 232)) ||
            die "--domain-ids: '$id' is out of range; allowed 1..232"
    done
fi

# Three ROS_DOMAIN_IDs, each an exclusive flock on <temp dir>/quad-bstc-ros-domains/<id>.lock
# (scripts/lib/common.sh, the scheme of test/ros_testing.py), so concurrent comparisons and
# test runs never share one; --domain-ids given: each must be free (or this run's parent's).
# The runs inherit the locked descriptors: run_case.sh --domain-id accepts them as its own.
# Before the set-up: a refused id costs nothing and is the only line on stderr.
if ((${#ids[@]} == 0)); then
    for _ in 1 2 3; do
        lock_free_domain run_comparison.sh
        ids+=("$LOCKED_DOMAIN")
    done
else
    for id in "${ids[@]}"; do lock_domain run_comparison.sh "$id"; done
fi

# The output folder, also before the set-up: one line (exit 2) if it cannot be written.
out="${out:-$root/runs/$(date +%Y%m%d-%H%M%S)}"
err="$(mkdir -p -- "$out" 2>&1)" || die "--out $out: cannot create it: ${err##*: }"
err="$( (: >"$out/.write-test.$$") 2>&1)" || die "--out $out: cannot write in it: ${err##*: }"
rm -f -- "$out/.write-test.$$"

t_script=$EPOCHREALTIME
if [[ -n "$cpu_latency" ]]; then
    hold_cpu_latency "$cpu_latency"
    echo "run_comparison.sh: cpu latency request: $((10#$cpu_latency)) us held for the job" >&2
fi
"$root/scripts/setup.sh" >&2
# shellcheck source=env.sh
. "$root/scripts/env.sh"

# The variants (name, profile, actuator mode, overlays), one per line, checked by the core.
variant_lines="$(python -m quad_control.experiments.scenario_cli variants --profile "$profile" \
    --actuators "$actuators" 2>&1)" || die "${variant_lines#error: }"
modes=()
declare -A variant_profile=() variant_overlays=()
while IFS=$'\t' read -r name prof _ extra; do
    modes+=("$name")
    variant_profile[$name]="$prof"
    variant_overlays[$name]="$extra"
done <<<"$variant_lines"

mapfile -t controllers < <(python -m quad_control.experiments.laws list)
((${#controllers[@]})) || die "no control law registered (python -m quad_control.experiments.laws list)"

out="$(cd "$out" && pwd)"
for act in "${modes[@]}"; do
    for c in "${cases[@]}"; do
        for law in "${controllers[@]}"; do
            d="$out/$c/$law"
            ((${#modes[@]} > 1)) && d="$out/$act/$c/$law"
            [[ -e "$d" ]] && die "--out: $out already holds $d; choose a new folder"
        done
    done
done

run_pids=()
cleanup() {
    local pid t
    for pid in "${run_pids[@]}"; do
        kill -0 "$pid" 2>/dev/null && kill -TERM "$pid" 2>/dev/null || true
    done
    for pid in "${run_pids[@]}"; do
        # run_case.sh stops its nodes on SIGTERM (bounded); give it 30 s, then kill its group.
        for ((t = 0; t < 300; t++)); do
            kill -0 "$pid" 2>/dev/null || break
            sleep 0.1
        done
        if kill -0 "$pid" 2>/dev/null; then
            echo "run_comparison.sh: run $pid did not stop; killing its process group" >&2
            kill -KILL -- "-$pid" 2>/dev/null || true
        fi
        wait "$pid" 2>/dev/null || true
    done
    run_pids=()
}
trap cleanup EXIT
trap 'echo "run_comparison.sh: interrupted; stopping the runs" >&2; exit 130' INT
trap 'echo "run_comparison.sh: terminated; stopping the runs" >&2; exit 143' TERM

# The runs, one queue over every variant, case and law (in that order), --jobs at once: a run
# starts as soon as a slot is free, also across cases. Run R: r_act, r_case, r_law, r_base
# (its case folder), r_period (control period, s), r_total (simulated s). The runs of one
# variant and case are group G (labelled g_label): runs g_first .. g_first + g_count - 1.
r_act=() r_case=() r_law=() r_base=() r_period=() r_total=()
r_overlay=()  # the run_case.sh profile/overlay words of its variant, one string
g_label=() g_first=() g_count=()
sim_total=0  # simulated s of every run (for the wall time's ratio)
for act in "${modes[@]}"; do
    overlay=(--profile "${variant_profile[$act]}")
    [[ -n "${variant_overlays[$act]}" ]] && overlay+=(--overlay "${variant_overlays[$act]}")
    # One line per case: its duration and each law's control period (one process for all).
    plans="$(IFS=,; python -m quad_control.analysis.comparison plan "${cases[*]}" \
        "${controllers[@]}" "${overlay[@]}")" || { echo "run_comparison.sh: ${cases[*]}:" \
        "bad configuration (see above)" >&2; exit 2; }
    mapfile -t plan_lines <<<"$plans"
    for ci in "${!cases[@]}"; do
        c="${cases[$ci]}"
        base="$out/$c"
        ((${#modes[@]} > 1)) && base="$out/$act/$c"
        mkdir -p "$base"
        read -r total periods <<<"${plan_lines[$ci]}"
        read -r -a periods <<<"$periods"
        [[ -n "$duration" ]] && total="$duration"
        g=${#g_label[@]}
        g_label[g]="[$act $c]"
        g_first[g]=${#r_law[@]}
        g_count[g]=${#controllers[@]}
        for i in "${!controllers[@]}"; do
            r=${#r_law[@]}
            r_act[r]="$act"
            r_case[r]="$c"
            r_law[r]="${controllers[$i]}"
            r_base[r]="$base"
            r_period[r]="${periods[$i]}"
            r_total[r]="$total"
            r_overlay[r]="${overlay[*]}"
        done
        sim_total="$(awk -v a="$sim_total" -v t="$total" -v n="${#controllers[@]}" \
            'BEGIN {printf "%g", a + t * n}')"
    done
done

# run_cmd R: the run_case.sh command of run R on its domain id_of[R], in cmd=(...).
# The main job waits rather than fails when the machine is starved: a node that is slow to
# start (imports at load 40 took > 30 s) or a niced recorder that stores nothing for 30 s
# only delays the run, while a node that dies is still noticed by run_case.sh within ~2 s.
MATCH_TIMEOUT_S=600  # every node's start-up wait for its peers (default 120 s)
STEP_TIMEOUT_S=30    # lockstep wait per step; the recorder's back-pressure waits 6x this
run_cmd() {
    local -a variant
    read -r -a variant <<<"${r_overlay[$1]}"
    local dir="${r_base[$1]}/${r_law[$1]}"
    if [[ "$graph" == composed ]]; then  # one process: no peer processes to wait for
        cmd=(scripts/run_composed.sh "${r_case[$1]}" "${r_law[$1]}" --out "$dir"
            --mode "$mode" --domain-id "${id_of[$1]}" "${variant[@]}")
    else
        cmd=(scripts/run_case.sh "${r_case[$1]}" "${r_law[$1]}" --out "$dir"
            --mode "$mode" --domain-id "${id_of[$1]}" --match-timeout "$MATCH_TIMEOUT_S"
            --step-timeout "$STEP_TIMEOUT_S" "${variant[@]}")
    fi
    [[ -n "$duration" ]] && cmd+=(--duration "$duration")
    return 0
}

# free_id: a locked domain id that no running run holds (there is one: jobs <= 3 ids).
free_id() {
    local id r
    for id in "${ids[@]}"; do
        for r in "${!run_pids[@]}"; do
            [[ -n "${run_pids[$r]}" && -z "${rcs[$r]}" && "${id_of[$r]}" == "$id" ]] &&
                continue 2
        done
        echo "$id"
        return
    done
}

# sim_seconds BAG PERIOD: simulated time recorded so far = QuadState messages in the bag's
# metadata.yaml (rewritten at most once a second while recording, so it lags by about 1 s)
# times the control period (one state per period, the first at t = 0).
sim_seconds() {
    local meta="$1/metadata.yaml"
    [[ -f "$meta" ]] || { echo 0.0; return; }
    awk -v p="$2" '/^  - message_count:/ {n = $3}
        /^      type: quad_interfaces\/msg\/QuadState$/ {s = n}
        END {printf "%.1f\n", s * p}' "$meta" 2>/dev/null || echo 0.0
}

# group_ended G: status 0 once every run of group G has ended (no subprocess: checked every
# 0.1 s).
group_ended() {
    local r end=$((g_first[$1] + g_count[$1]))
    for ((r = g_first[$1]; r < end; r++)); do
        [[ -n "${rcs[$r]}" ]] || return 1
    done
    return 0
}

# group_line G: "[variant case] law STATE | ... | wall N s" of group G.
group_line() {
    local r law line="" end=$((g_first[$1] + g_count[$1]))
    for ((r = g_first[$1]; r < end; r++)); do
        law="${r_law[$r]}"
        if [[ -z "${run_pids[$r]}" ]]; then
            line+=" $law waiting |"
        elif [[ -z "${rcs[$r]}" ]]; then
            line+=" $law $(sim_seconds "${r_base[$r]}/$law" "${r_period[$r]}")/${r_total[$r]} s |"
        elif ((rcs[r] == 0)); then
            line+=" $law done $(sim_seconds "${r_base[$r]}/$law" "${r_period[$r]}")/${r_total[$r]} s"
            line+=" in ${walls[$r]} s |"
        else
            line+=" $law FAILED (exit ${rcs[$r]}) |"
        fi
    done
    echo "${g_label[$1]}${line%|}| wall $((${EPOCHREALTIME%[.,]*} - ${t_start%[.,]*})) s"
}

manifest="$out/runs.tsv"
printf '%s\n' "$command_line" >"$out/command.txt"
printf '# variant\tcase\tcontroller\tdomain_id\texit_code\twall_s\texpected_states\tcommand\n' \
    >"$manifest"
failed=()
n_runs=${#r_law[@]}
run_pids=() starts=() cmds=() rcs=() walls=() id_of=() g_shown=()
for ((r = 0; r < n_runs; r++)); do
    run_pids[r]="" starts[r]="" cmds[r]="" rcs[r]="" walls[r]="" id_of[r]=""
done
for g in "${!g_label[@]}"; do g_shown[g]=0; done
t_start=$EPOCHREALTIME
tty=0
[[ -t 2 ]] && tty=1
echo "run_comparison.sh: output in $out (domains ${ids[*]}, mode $mode," \
    "$n_runs runs, $jobs at a time)" >&2
for g in "${!g_label[@]}"; do
    echo "run_comparison.sh: ${g_label[$g]} ${controllers[*]}, ${r_total[${g_first[$g]}]} s" \
        "simulated each" >&2
done

next=0
active=0
last_print=-1
while :; do
    # Reap the runs that ended (checked every 0.1 s, so a slot is refilled at once).
    for ((r = 0; r < next; r++)); do
        [[ -n "${run_pids[$r]}" && -z "${rcs[$r]}" ]] || continue
        kill -0 "${run_pids[$r]}" 2>/dev/null && continue
        rc=0
        wait "${run_pids[$r]}" 2>/dev/null || rc=$?
        rcs[r]=$rc
        active=$((active - 1))
        walls[r]="$(awk -v a="${starts[$r]}" -v b="$EPOCHREALTIME" 'BEGIN {printf "%.1f", b - a}')"
        states="$(awk -v t="${r_total[$r]}" -v p="${r_period[$r]}" \
            'BEGIN {printf "%d", int(t / p + 0.5)}')"
        printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "${r_act[$r]}" "${r_case[$r]}" "${r_law[$r]}" \
            "${id_of[$r]}" "$rc" "${walls[$r]}" "$states" "${cmds[$r]% }" >>"$manifest"
        if ((rc != 0)); then
            failed+=("${r_act[$r]}/${r_case[$r]}/${r_law[$r]} (exit $rc, log: ${r_base[$r]}/${r_law[$r]}.log)")
        fi
    done
    while ((next < n_runs && active < jobs)); do
        id_of[next]="$(free_id)"
        run_cmd "$next"
        cmds[next]="$(printf '%q ' "${cmd[@]}")"
        (cd "$root" && exec "${cmd[@]}") >"${r_base[$next]}/${r_law[$next]}.log" 2>&1 \
            </dev/null &
        run_pids[next]=$!
        starts[next]="$EPOCHREALTIME"
        next=$((next + 1))
        active=$((active + 1))
    done
    # Progress: a group's last line once all its runs ended; the started groups' lines every
    # second on a terminal (one line, rewritten), every 5 s otherwise.
    now=${EPOCHREALTIME%[.,]*}
    shown=1
    started=()
    for g in "${!g_label[@]}"; do
        ((g_shown[g])) && continue
        shown=0
        [[ -n "${run_pids[${g_first[$g]}]}" ]] || continue
        if group_ended "$g"; then
            ((tty)) && printf '\r\033[K' >&2
            group_line "$g" >&2
            g_shown[g]=1
            last_print=-1
        else
            started+=("$g")
        fi
    done
    ((shown)) && break
    if ((${#started[@]})) && ((now != last_print)) &&
        ((tty || last_print < 0 || now - last_print >= 5)); then
        progress=""
        for g in "${started[@]}"; do progress+="${progress:+ || }$(group_line "$g")"; done
        if ((tty)); then printf '\r\033[K%s' "$progress" >&2; else echo "$progress" >&2; fi
        last_print=$now
    fi
    sleep 0.1
done
run_pids=()

echo "run_comparison.sh: analysing the bags" >&2
t_report=$EPOCHREALTIME
report_rc=0
loss_flag=()
[[ "$mode" == lockstep ]] && loss_flag=(--fail-on-loss)  # lockstep must record everything
python -m quad_control.analysis.comparison report "$out" --variant "${modes[0]}" \
    --started "$t_start" ${loss_flag[@]+"${loss_flag[@]}"} || report_rc=$?
wall="$(awk -v s="$t_script" -v a="$t_start" -v r="$t_report" -v b="$EPOCHREALTIME" \
    -v sim="$sim_total" 'BEGIN {printf "%.1f s (setup %.1f s, runs %.1f s, report %.1f s) for " \
        "%g s simulated: %.2f x the simulated time", b - s, a - s, r - a, b - r, sim, \
        (b - s) / (sim > 0 ? sim : 1)}')"
if ((report_rc == 2)); then
    echo "run_comparison.sh: the report could not be written (see above)" >&2
    failed+=("report")
elif ((report_rc != 0 && ${#failed[@]} == 0)); then
    failed+=("the runs the report names (e.g. lost messages)")
fi
echo "run_comparison.sh: total wall time ${wall}"
[[ -f "$out/report.md" ]] && echo "report: $out/report.md"
if ((${#failed[@]})); then
    echo "run_comparison.sh: failed: ${failed[*]}" >&2
    exit 1
fi
exit 0
