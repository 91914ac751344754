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

# check_cpu_latency SCRIPT US: exit 2 with one line unless US is 0..2000000000 (us) and
# /dev/cpu_dma_latency (the kernel's PM QoS CPU latency request) can be written.
check_cpu_latency() {
    [[ "$2" =~ ^[0-9]{1,10}$ ]] && ((10#$2 <= 2000000000)) || {
        echo "$1: --cpu-latency: '$2' is not allowed; allowed 0..2000000000 us" >&2
        exit 2
    }
    [[ -w /dev/cpu_dma_latency ]] || {
        echo "$1: --cpu-latency: /dev/cpu_dma_latency cannot be written (needs root); allowed: omit --cpu-latency" >&2
        exit 2
    }
}

# hold_cpu_latency US: request a CPU latency of US microseconds until this shell exits (with
# 0 idle CPUs poll instead of halting). The request lives while a descriptor of the open
# device does: this shell's (CPU_LATENCY_FD) and its children's copies.
hold_cpu_latency() {
    exec {CPU_LATENCY_FD}>/dev/cpu_dma_latency
    printf '0x%08x' "$((10#$1))" >&"$CPU_LATENCY_FD"
}

# ensure_ros_env: source scripts/env.sh unless a ROS 2 environment is active already.
ensure_ros_env() {
    if [[ -z "${AMENT_PREFIX_PATH:-}" || -z "${VIRTUAL_ENV:-}${ROS_DISTRO:-}" ]]; then
        # shellcheck source=../env.sh
        . "$root/scripts/env.sh"
    fi
}

# export_ros_run_env ID: the environment every node of a run inherits (domain ID,
# localhost-only discovery and the suite's Fast DDS timing profile unless set, unbuffered
# Python output, one OpenBLAS thread unless set: the nodes' numpy works on arrays of a few
# numbers and gains nothing from parallel BLAS, while numpy's import starts a pool of one
# OpenBLAS thread per core in every process, which costs start-up CPU: docs/performance.md,
# The main job).
export_ros_run_env() {
    export ROS_DOMAIN_ID="$1"
    export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
    export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$root/config/dds/fastdds_timing.xml}"
    export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
    export PYTHONUNBUFFERED=1
}

# -- ROS domain locks ----------------------------------------------------------------------
# A ROS_DOMAIN_ID in use by a run is an exclusive flock on
# <temp dir>/quad-bstc-ros-domains/<id>.lock, the scheme of test/ros_testing.py
# (DomainIdAllocator), so scripts and test runs on one machine never share a domain. The lock
# is held by an open file description: it lives as long as any process holding it (the
# script, its nodes, which inherit the descriptor) and vanishes with them; nothing is ever
# left behind to clean up. A child script run with a domain its parent locked (run_comparison
# -> run_case.sh, pytest -> run_case.sh) accepts it: the kernel tells which process holds the
# lock (/proc/PID/fdinfo/FD "lock:" lines), and a lock held through a descriptor this process
# inherited, or by one of its ancestors, is this run's own. Nothing to pass down, no window
# in which the id is unlocked.
DOMAIN_ID_FIRST=1   # 0 is everyone's default domain: automatic picks stay off it
DOMAIN_ID_LAST=232  # highest id Fast DDS maps to valid UDP ports

# domain_lock_dir: the lock directory (Python's tempfile.gettempdir(), as the tests use).
domain_lock_dir() {
    local d
    for d in "${TMPDIR:-}" "${TEMP:-}" "${TMP:-}" /tmp /var/tmp /usr/tmp; do
        [[ -n "$d" && -d "$d" && -w "$d" ]] && { printf '%s/quad-bstc-ros-domains\n' "$d"; return; }
    done
    printf '%s/quad-bstc-ros-domains\n' "$PWD"
}

# _holds_lock PID FD FILE: true when descriptor FD of process PID is FILE and holds a flock.
_holds_lock() {
    [[ "$(readlink "/proc/$1/fd/$2" 2>/dev/null)" == "$3" ]] &&
        grep -q '^lock:.*FLOCK' "/proc/$1/fdinfo/$2" 2>/dev/null
}

# _lock_holders FILE: "pid (name)" of every process with a descriptor holding FILE's flock.
_lock_holders() {
    local fd pid out=()
    for fd in /proc/[0-9]*/fd/*; do
        pid="${fd#/proc/}"
        pid="${pid%%/*}"
        _holds_lock "$pid" "${fd##*/}" "$1" || continue
        out+=("$pid ($(tr -d '\n' <"/proc/$pid/comm" 2>/dev/null))")
    done
    ((${#out[@]})) && printf '%s, ' "${out[@]}" | sed 's/, $//'
}

# lock_domain SCRIPT ID: make domain ID this run's, or exit 2 with one line naming the holder.
# Sets DOMAIN_LOCK (own: locked here; inherited: through a descriptor of the parent's;
# ancestor: held by a parent process, e.g. the pytest that allocated it).
lock_domain() {
    local script="$1" id="$2" dir file fd pid holders
    dir="$(domain_lock_dir)"
    mkdir -p "$dir" 2>/dev/null || { echo "$script: cannot create the domain lock directory $dir" >&2; exit 1; }
    file="$(realpath "$dir")/$id.lock"  # as /proc/PID/fd shows it
    for fd in /proc/$$/fd/*; do
        if _holds_lock $$ "${fd##*/}" "$file"; then
            DOMAIN_LOCK=inherited
            return 0
        fi
    done
    exec {fd}>>"$file" || { echo "$script: cannot open the domain lock $file" >&2; exit 1; }
    if flock -n "$fd"; then
        DOMAIN_LOCK=own
        return 0
    fi
    exec {fd}>&-
    pid=$$
    while pid="$(awk '/^PPid:/ {print $2}' "/proc/$pid/status" 2>/dev/null)" &&
        [[ -n "$pid" && "$pid" != 0 ]]; do
        for fd in /proc/"$pid"/fd/*; do
            if _holds_lock "$pid" "${fd##*/}" "$file"; then
                DOMAIN_LOCK=ancestor
                return 0
            fi
        done
        [[ "$pid" == 1 ]] && break
    done
    holders="$(_lock_holders "$file")"
    echo "$script: --domain-id $id is in use by another run (lock $file held by" \
        "${holders:-another process}); omit --domain-id to take a free one" >&2
    exit 2
}

# lock_free_domain SCRIPT: lock the next free id in DOMAIN_ID_FIRST..LAST (search from a
# pid-derived start, as the tests do) -> LOCKED_DOMAIN; exit 1 with one line if none is free.
lock_free_domain() {
    local script="$1" dir span next id fd tries
    dir="$(domain_lock_dir)"
    mkdir -p "$dir" 2>/dev/null || { echo "$script: cannot create the domain lock directory $dir" >&2; exit 1; }
    span=$((DOMAIN_ID_LAST - DOMAIN_ID_FIRST + 1))
    next=$(($$ % span))
    for ((tries = 0; tries < span; tries++)); do
        id=$((DOMAIN_ID_FIRST + next))
        next=$(((next + 1) % span))
        [[ " ${LOCKED_DOMAINS[*]-} " == *" $id "* ]] && continue
        exec {fd}>>"$dir/$id.lock" || continue
        if flock -n "$fd"; then
            LOCKED_DOMAIN=$id
            LOCKED_DOMAINS+=("$id")
            return 0
        fi
        exec {fd}>&-
    done
    echo "$script: no free ROS domain id in $DOMAIN_ID_FIRST..$DOMAIN_ID_LAST" >&2
    exit 1
}
LOCKED_DOMAINS=()

# lock_run_domain SCRIPT ID: lock ID (lock_domain) when given, else a free one
# (lock_free_domain) -> LOCKED_DOMAIN either way.
lock_run_domain() {
    if [[ -n "$2" ]]; then
        lock_domain "$1" "$2"
        LOCKED_DOMAIN=$2
    else
        lock_free_domain "$1"
    fi
}

# check_out_dir SCRIPT OUT RECORD: refuse (exit 2, one line) an --out that cannot be used,
# before any node starts: OUT.logs must be creatable and writable and, when RECORD is 1, OUT
# must not exist or be an empty, writable directory (the recorder creates the bag there).
# Creates OUT.logs.
check_out_dir() {
    local script="$1" out="$2" record="$3" err probe
    if ! err="$(mkdir -p -- "$out.logs" 2>&1)"; then
        echo "$script: --out $out: cannot create $out.logs: ${err##*: }" >&2
        exit 2
    fi
    probe="$out.logs/.write-test.$$"
    if ! err="$( (: >"$probe") 2>&1)"; then
        echo "$script: --out $out: cannot write in $out.logs: ${err##*: }" >&2
        exit 2
    fi
    rm -f -- "$probe"
    ((record)) || return 0
    if [[ -e "$out" ]]; then
        if [[ ! -d "$out" ]] || [[ -n "$(ls -A -- "$out" 2>/dev/null)" ]]; then
            echo "$script: --out $out: exists and is not an empty directory, not overwriting" >&2
            exit 2
        fi
        probe="$out/.write-test.$$"
        if ! err="$( (: >"$probe") 2>&1)"; then
            echo "$script: --out $out: cannot write in it: ${err##*: }" >&2
            exit 2
        fi
        rm -f -- "$probe"
    fi
    return 0
}
