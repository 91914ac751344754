#!/usr/bin/env bash
# The node graph split over two "hosts": two network namespaces joined by a veth pair.
#
#   scripts/netns_lockstep.sh CASE CONTROLLER --out DIR [--duration S] [--domain-id N]
#                             [--overlay NAME]... [--timing FILE]
#
# Host A (namespace quadA-<pid>, address QUAD_NETNS_ADDR_A, default 192.0.2.1) runs plant +
# recorder, host B (quadB-<pid>, QUAD_NETNS_ADDR_B, default 192.0.2.2) runs reference +
# disturbance + controller, each side one composed process (quad_control.composed
# --nodes). The addresses exist only on the veth pair inside the two namespaces (TEST-NET-1,
# RFC 5737: never routed). DDS is confined to the link by a Fast DDS XML profile per side
# (FASTRTPS_DEFAULT_PROFILES_FILE, ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so rmw does
# not override it): UDPv4 only (no shared memory, which would bypass the link), the veth
# address as the only interface, the other side's address as the only initial peer, unicast
# metatraffic (no multicast at all).
#
# Domain: a free ROS_DOMAIN_ID locked for the run (scripts/lib/common.sh; both hosts' processes
# inherit the lock) unless --domain-id N, refused (exit 2) when another live run holds N.
# Needs root (CAP_NET_ADMIN): exit 3 with one line otherwise. The namespaces (and with them
# the veth pair) are deleted on every exit path (trap). Prints the veth packet counters
# ("veth: a_tx=.. a_rx=.. b_tx=.. b_rx=..") and "bag: DIR". Exit code: host A's (0 ok,
# 1 runtime failure, 2 bad configuration), or 1 if host B failed.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck source=lib/common.sh
. "$root/scripts/lib/common.sh"
# shellcheck source=lib/netns.sh
. "$root/scripts/lib/netns.sh"
usage() { usage_lines 4 5; }
(($# >= 2)) || usage
case_name="$1"
law="$2"
shift 2
out=""
domain_id=""
common=()
timing=()
while (($#)); do
    case "$1" in
        --out) out="${2:?--out needs a directory}"; shift 2 ;;
        --domain-id) domain_id="${2:?--domain-id needs a number}"; shift 2 ;;
        --duration | --overlay) common+=("$1" "${2:?$1 needs a value}"); shift 2 ;;
        --timing) timing=(--timing "${2:?--timing needs a file}"); shift 2 ;;
        -h | --help) usage ;;
        *) echo "netns_lockstep.sh: unknown option '$1'" >&2; exit 2 ;;
    esac
done
[[ -n "$out" ]] || { echo "netns_lockstep.sh: --out: missing; allowed a bag directory" >&2; exit 2; }
[[ -z "$domain_id" ]] || check_domain_id netns_lockstep.sh "$domain_id"
if (($(id -u) != 0)); then
    echo "netns_lockstep.sh: needs root (network namespaces and a veth pair)" >&2
    exit 3
fi
ensure_ros_env
# The two hosts share one domain id: locked here (a free one unless --domain-id), so both
# run_composed.sh processes below accept it as their parent's, and no other graph on this
# machine takes it meanwhile (the veth link isolates the traffic; the lock keeps the rule).
lock_run_domain netns_lockstep.sh "$domain_id"
domain_id="$LOCKED_DOMAIN"

addr_a="${QUAD_NETNS_ADDR_A:-192.0.2.1}"
addr_b="${QUAD_NETNS_ADDR_B:-192.0.2.2}"
ns_a="quadA-$$"
ns_b="quadB-$$"
veth_a="qa$$"
veth_b="qb$$"
out="$(realpath -m "$out")"
log_dir="${out}.logs"
mkdir -p "$(dirname "$out")" "$log_dir"

pid_b=""
pid_a=""
cleanup() {
    local pid
    for pid in "$pid_a" "$pid_b"; do
        [[ -n "$pid" ]] && kill -0 "$pid" 2>/dev/null && kill -INT "$pid" 2>/dev/null
    done
    for pid in "$pid_a" "$pid_b"; do
        [[ -n "$pid" ]] || continue
        for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -KILL "$pid" 2>/dev/null || true
        wait "$pid" 2>/dev/null || true
    done
    netns_pair_down "$ns_a" "$ns_b"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

netns_pair_up "$ns_a" "$ns_b" "$veth_a" "$veth_b" "$addr_a" "$addr_b"

# The suite's Fast DDS timing (announcement and heartbeat periods), taken from its one file:
# the discovery_config element and the default data_writer profile.
timing_xml="$root/config/dds/fastdds_timing.xml"
discovery_timing="$(sed -n '/<discovery_config>/,/<\/discovery_config>/p' "$timing_xml")"
writer_timing="$(sed -n '/<data_writer /,/<\/data_writer>/p' "$timing_xml")"
[[ -n "$discovery_timing" && -n "$writer_timing" ]] || {
    echo "netns_lockstep.sh: $timing_xml: no discovery_config or data_writer element" >&2
    exit 2
}

# profile FILE OWN_ADDRESS PEER_ADDRESS: Fast DDS XML confining a participant to the link,
# with the suite's timing.
profile() {
    cat >"$1" <<XML
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>link_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>$2</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="link_only" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>link_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <defaultUnicastLocatorList>
          <locator><udpv4><address>$2</address></udpv4></locator>
        </defaultUnicastLocatorList>
        <builtin>
          <initialPeersList>
            <locator><udpv4><address>$3</address></udpv4></locator>
          </initialPeersList>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>$2</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
$discovery_timing
        </builtin>
      </rtps>
    </participant>
$writer_timing
  </profiles>
</dds>
XML
}
profile "$log_dir/fastdds_a.xml" "$addr_a" "$addr_b"
profile "$log_dir/fastdds_b.xml" "$addr_b" "$addr_a"

# on_host NS PROFILE ARGS...: run_composed.sh inside namespace NS with that DDS profile
# (exec: a background job's pid is then the node process itself, which takes SIGINT).
on_host() {
    local ns="$1" xml="$2"
    shift 2
    exec ip netns exec "$ns" env FASTRTPS_DEFAULT_PROFILES_FILE="$xml" \
        ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT ROS_LOG_DIR="$log_dir/ros" \
        "$root/scripts/run_composed.sh" "$case_name" "$law" --domain-id "$domain_id" \
        ${common[@]+"${common[@]}"} "$@"
}
on_host "$ns_b" "$log_dir/fastdds_b.xml" --nodes reference,disturbance,controller \
    --out "$out" >"$log_dir/host_b.log" 2>&1 &
pid_b=$!
on_host "$ns_a" "$log_dir/fastdds_a.xml" --nodes plant,recorder --out "$out" \
    ${timing[@]+"${timing[@]}"} > >(tee "$log_dir/host_a.log") 2>&1 &
pid_a=$!
rc=0
wait "$pid_a" || rc=$?
pid_a=""
kill -INT "$pid_b" 2>/dev/null || true
rc_b=0
for _ in $(seq 300); do kill -0 "$pid_b" 2>/dev/null || break; sleep 0.1; done
if kill -0 "$pid_b" 2>/dev/null; then
    echo "netns_lockstep.sh: host B did not stop after SIGINT; killing it" >&2
    kill -KILL "$pid_b" 2>/dev/null || true
fi
wait "$pid_b" || rc_b=$?
pid_b=""
if ((rc_b != 0)); then
    echo "netns_lockstep.sh: host B exited with $rc_b (log: $log_dir/host_b.log)" >&2
    ((rc == 0)) && rc=1
fi
stat() { ip netns exec "$1" cat "/sys/class/net/$2/statistics/$3"; }
counters() {
    echo "a_tx=$(stat "$ns_a" "$veth_a" tx_packets) a_rx=$(stat "$ns_a" "$veth_a" rx_packets)" \
        "b_tx=$(stat "$ns_b" "$veth_b" tx_packets) b_rx=$(stat "$ns_b" "$veth_b" rx_packets)" \
        "a_rx_multicast=$(stat "$ns_a" "$veth_a" multicast)"
}
# The four counters are read one after the other: a packet the kernel sends meanwhile (the
# link outlives the nodes) would show on one end only. Two equal readings in a row are a
# snapshot in which nothing moved (once, in CI, a_tx/b_rx differed by one packet).
reading="$(counters)"
for _ in $(seq 20); do
    again="$(counters)"
    [[ "$again" == "$reading" ]] && break
    reading="$again"
done
echo "veth: $reading"
exit "$rc"
