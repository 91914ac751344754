#!/usr/bin/env bash
# Several vehicles in ONE ROS domain, each a full graph (plant, controller, reference,
# disturbance, recorder) under its own namespace, recorded one bag per vehicle.
#
#   scripts/run_fleet.sh [--vehicle NS:CASE:LAW]... [--out DIR] [--mode lockstep|realtime]
#                        [--duration S] [--domain-id N] [--topics LIST] [--profile P]
#                        [--match-timeout S]
#
# Default vehicles: uav1:case1_climb:bstc and uav2:case1_climb:pid. Each vehicle is one
# scripts/run_case.sh run (all its checks: named peers, node watching, bag check) with
# --namespace NS on the fleet's domain (locked here, scripts/lib/common.sh; the runs inherit
# the lock); the first vehicle's plant is the one /clock source (--clock publish), the others
# publish none (--clock system). Topics are /NS/state, ...; odometry frames world ->
# NS/base_link (docs/multi_vehicle.md). Bags: DIR/NS (logs DIR/NS.log, DIR/NS.logs/); default
# DIR runs/fleet_<timestamp>. In lockstep each vehicle's bag holds the same messages as a
# single-vehicle run of its case and law. Output lines are prefixed "[NS] ". Exit code: 0
# all ok, 2 bad arguments or configuration, 1 a run failed (named; the others are stopped
# and their bags closed), 130/143 interrupted (every run stopped, nothing left behind).
# --duration, --topics, --profile, --match-timeout: passed to every run_case.sh.
set -euo pipefail
set -m  # every run in its own process group (scripts/lib/runs.sh)

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=lib/common.sh
. "$root/scripts/lib/common.sh"
# shellcheck source=lib/runs.sh
. "$root/scripts/lib/runs.sh"
usage() { usage_lines 5 7; }
die() {
    echo "run_fleet.sh: $*" >&2
    exit 2
}

vehicles=()
out=""
mode=lockstep
domain_id=""
common=()
while (($#)); do
    case "$1" in
        --vehicle) vehicles+=("${2:?--vehicle needs NS:CASE:LAW}"); shift 2 ;;
        --out) out="${2:?--out needs a directory}"; shift 2 ;;
        --mode) mode="${2:?--mode needs lockstep|realtime}"; common+=(--mode "$2"); shift 2 ;;
        --domain-id) domain_id="${2:?--domain-id needs a number}"; shift 2 ;;
        --duration | --topics | --profile | --match-timeout) common+=("$1" "${2:?$1 needs a value}"); shift 2 ;;
        -h | --help) usage ;;
        *) die "unknown option '$1'" ;;
    esac
done
((${#vehicles[@]})) || vehicles=(uav1:case1_climb:bstc uav2:case1_climb:pid)
declare -A seen=()
for v in "${vehicles[@]}"; do
    IFS=: read -r ns case_name law extra <<<"$v"
    [[ -n "$law" && -z "$extra" ]] || die "--vehicle: '$v' is not allowed; allowed NS:CASE:LAW"
    [[ "$ns" =~ ^[a-z][a-z0-9_]*$ ]] ||
        die "--vehicle: namespace '$ns' is not allowed; allowed [a-z][a-z0-9_]*"
    [[ -z "${seen[$ns]:-}" ]] || die "--vehicle: namespace '$ns' given twice; allowed once"
    seen[$ns]=1
done
case "$mode" in lockstep | realtime) ;; *)
    die "--mode: '$mode' is not allowed; allowed lockstep|realtime" ;;
esac
[[ -z "$domain_id" ]] || check_domain_id run_fleet.sh "$domain_id"

out="$(realpath -m "${out:-$root/runs/fleet_$(date +%Y%m%d-%H%M%S)}")"
err="$(mkdir -p -- "$out" 2>&1)" || die "--out $out: cannot create it: ${err##*: }"
for v in "${vehicles[@]}"; do
    [[ ! -e "$out/${v%%:*}" ]] || die "--out: $out already holds ${v%%:*}; choose a new folder"
done

lock_run_domain run_fleet.sh "$domain_id"
domain_id="$LOCKED_DOMAIN"
echo "domain: $domain_id"

trap stop_runs EXIT
trap 'echo "run_fleet.sh: interrupted; stopping the runs" >&2; exit 130' INT
trap 'echo "run_fleet.sh: terminated; stopping the runs" >&2; exit 143' TERM

clock=publish  # the first vehicle's plant: the fleet's one /clock source
for v in "${vehicles[@]}"; do
    IFS=: read -r ns case_name law <<<"$v"
    start_run "$ns" "$out/$ns.log" "$root/scripts/run_case.sh" "$case_name" "$law" \
        --namespace "$ns" --domain-id "$domain_id" --out "$out/$ns" --clock "$clock" \
        ${common[@]+"${common[@]}"}
    clock=system
done
rc=0
wait_runs run_fleet.sh || rc=$?
echo "fleet: $out (${#vehicles[@]} vehicles, domain $domain_id)"
exit "$rc"
