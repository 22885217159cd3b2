#!/usr/bin/env bash
# The networked-simulation topology: one Linux network namespace per computer, joined by
# veth pairs through a bridge namespace (a switch), so the nodes talk over real TCP/TLS
# between separate network stacks, and links can be cut per host.
#
#   topology.sh up                 create the namespaces (idempotent)
#   topology.sh down               remove them (idempotent)
#   topology.sh status             list hosts, addresses, link states
#   topology.sh exec HOST CMD...   run CMD inside host HOST's namespace (torso, base, ...)
#   topology.sh cut HOST           take HOST's link down (from inside HOST)
#   topology.sh restore HOST       bring it back up
#
# Layout (defaults; every name and the subnet can be changed, see below):
#
#   hg-base     eth0 10.77.0.1/24 ──┐
#   hg-torso    eth0 10.77.0.2/24 ──┤
#   hg-monitor  eth0 10.77.0.3/24 ──┤ v-<host> ports of bridge br0 in namespace hg-br
#   hg-teleop   eth0 10.77.0.4/24 ──┤ (no address on the bridge, no route to the root
#   hg-sim      eth0 10.77.0.5/24 ──┤  namespace or any real network)
#   hg-rogue    eth0 10.77.0.9/24 ──┘  an unauthorised peer
#
# The addresses are the ones deploy/pki/gen-certs.sh puts in each role's certificate SANs.
# Each host namespace also has its own `lo` up. Nothing is created in the root namespace:
# veth pairs are created inside the bridge namespace and one end moved into the host's.
#
# Name resolution: each host gets /etc/netns/<namespace>/hosts (which `ip netns exec`
# bind-mounts over /etc/hosts) mapping `<host>` and `<host>.local` of every host to its
# address, so the deployed Zenoh configs (`tls/base.local:7447`) work unedited and the TLS
# names the peers verify are the real ones. `down` removes those directories.
#
# Environment:
#   HG_NETNS_PREFIX   namespace name prefix (default `hg-`); tests use unique prefixes so
#                     that several topologies coexist
#   HG_NETNS_SUBNET   first three octets (default `10.77.0`)
#   HG_NETNS_HOSTS    "name:octet ..." (default "base:1 torso:2 monitor:3 teleop:4 sim:5 rogue:9")
#
# Needs root (or CAP_NET_ADMIN + CAP_SYS_ADMIN) and iproute2.

set -euo pipefail

PREFIX="${HG_NETNS_PREFIX:-hg-}"
SUBNET="${HG_NETNS_SUBNET:-10.77.0}"
HOSTS="${HG_NETNS_HOSTS:-base:1 torso:2 monitor:3 teleop:4 sim:5 rogue:9}"
BR_NS="${PREFIX}br"

die() {
    echo "topology.sh: $*" >&2
    exit 1
}

need() {
    command -v ip >/dev/null || die "iproute2 (\`ip\`) is not installed"
    [ "$(id -u)" -eq 0 ] || die "must run as root (network namespaces need CAP_NET_ADMIN)"
}

ns_exists() {
    ip netns list | awk '{print $1}' | grep -qx -- "$1"
}

ensure_ns() {
    ns_exists "$1" || ip netns add "$1"
    ip -n "$1" link set lo up
}

host_ns() {
    echo "${PREFIX}$1"
}

up() {
    need
    ensure_ns "$BR_NS"
    if ! ip -n "$BR_NS" link show br0 >/dev/null 2>&1; then
        ip -n "$BR_NS" link add br0 type bridge
    fi
    # No STP, no forwarding delay: ports forward as soon as they are up.
    ip -n "$BR_NS" link set br0 type bridge stp_state 0 forward_delay 0 2>/dev/null || true
    ip -n "$BR_NS" link set br0 up
    local entry name octet ns
    for entry in $HOSTS; do
        name="${entry%%:*}"
        octet="${entry##*:}"
        ns="$(host_ns "$name")"
        ensure_ns "$ns"
        if ! ip -n "$ns" link show eth0 >/dev/null 2>&1; then
            # A half-made pair from an interrupted run: start over.
            ip -n "$BR_NS" link del "v-$name" 2>/dev/null || true
            ip -n "$BR_NS" link add "v-$name" type veth peer name eth0 netns "$ns"
        fi
        ip -n "$BR_NS" link set "v-$name" master br0
        ip -n "$BR_NS" link set "v-$name" up
        if ! ip -n "$ns" -4 addr show dev eth0 | grep -q "inet ${SUBNET}.${octet}/24"; then
            ip -n "$ns" addr flush dev eth0
            ip -n "$ns" addr add "${SUBNET}.${octet}/24" dev eth0
        fi
        ip -n "$ns" link set eth0 up
    done
    local hosts_file
    hosts_file="$(printf '127.0.0.1 localhost\n::1 localhost ip6-localhost\n'
        for entry in $HOSTS; do
            printf '%s.%s %s %s.local\n' "$SUBNET" "${entry##*:}" "${entry%%:*}" "${entry%%:*}"
        done)"
    for entry in $HOSTS; do
        ns="$(host_ns "${entry%%:*}")"
        mkdir -p "/etc/netns/$ns"
        printf '%s\n' "$hosts_file" >"/etc/netns/$ns/hosts"
    done
}

down() {
    need
    local entry ns
    for entry in $HOSTS; do
        ns="$(host_ns "${entry%%:*}")"
        if ns_exists "$ns"; then
            # Anything still running in there keeps the namespace's stack alive; the name
            # goes regardless.
            ip netns del "$ns"
        fi
        rm -rf "/etc/netns/$ns"
    done
    if ns_exists "$BR_NS"; then
        ip netns del "$BR_NS"
    fi
}

status() {
    local entry name ns
    for entry in $HOSTS; do
        name="${entry%%:*}"
        ns="$(host_ns "$name")"
        if ns_exists "$ns"; then
            printf '%-8s %-16s %s\n' "$name" "$ns" \
                "$(ip -n "$ns" -br addr show dev eth0 2>/dev/null | tr -s ' ')"
        else
            printf '%-8s %-16s absent\n' "$name" "$ns"
        fi
    done
}

cmd="${1:-}"
[ -n "$cmd" ] || die "usage: topology.sh up|down|status|exec HOST CMD...|cut HOST|restore HOST"
shift
case "$cmd" in
    up) up ;;
    down) down ;;
    status) status ;;
    exec)
        [ $# -ge 2 ] || die "usage: topology.sh exec HOST CMD..."
        need
        ns="$(host_ns "$1")"
        shift
        ns_exists "$ns" || die "no namespace $ns (run \`topology.sh up\` first)"
        exec ip netns exec "$ns" "$@"
        ;;
    cut | restore)
        [ $# -eq 1 ] || die "usage: topology.sh $cmd HOST"
        need
        ns="$(host_ns "$1")"
        ns_exists "$ns" || die "no namespace $ns"
        if [ "$cmd" = cut ]; then state=down; else state=up; fi
        ip -n "$ns" link set eth0 "$state"
        ;;
    *) die "unknown command \`$cmd\` (up|down|status|exec|cut|restore)" ;;
esac
