# shellcheck shell=bash
# Two network namespaces joined by a veth pair, standing in for two hosts on one machine
# (scripts/netns_lockstep.sh, test/netns_testing.py). Needs root (CAP_NET_ADMIN) and
# iproute2.

# netns_pair_up NS_A NS_B VETH_A VETH_B ADDR_A ADDR_B: create both namespaces, the veth pair
# (VETH_A in NS_A with ADDR_A/30, VETH_B in NS_B with ADDR_B/30), bring lo and the pair up
# and wait (<= 5 s) for the carrier on both ends; exit 1 with one line if it never comes.
netns_pair_up() {
    local ns_a="$1" ns_b="$2" veth_a="$3" veth_b="$4" addr_a="$5" addr_b="$6"
    ip netns add "$ns_a"
    ip netns add "$ns_b"
    ip link add "$veth_a" netns "$ns_a" type veth peer name "$veth_b" netns "$ns_b"
    ip -n "$ns_a" addr add "$addr_a/30" dev "$veth_a"
    ip -n "$ns_b" addr add "$addr_b/30" dev "$veth_b"
    local side
    for side in "$ns_a:$veth_a" "$ns_b:$veth_b"; do
        ip -n "${side%%:*}" link set lo up
        ip -n "${side%%:*}" link set "${side#*:}" up
    done
    # The veth carrier comes up asynchronously after both ends are set up. Fast DDS drops a
    # whitelisted interface that is not yet running ("All whitelist interfaces were filtered
    # out") and the participant then never discovers its peer, so wait for LOWER_UP on both
    # ends.
    for _ in $(seq 100); do
        _link_running "$ns_a" "$veth_a" && _link_running "$ns_b" "$veth_b" && return 0
        sleep 0.05
    done
    echo "netns_pair_up: veth pair $veth_a/$veth_b has no carrier after 5 s" >&2
    exit 1
}

_link_running() { ip -n "$1" link show dev "$2" | grep -q 'LOWER_UP'; }

# netns_pair_down NS_A NS_B: delete both namespaces (and with them the veth pair); no error
# if they are already gone.
netns_pair_down() {
    ip netns del "$1" 2>/dev/null || true
    ip netns del "$2" 2>/dev/null || true
}
