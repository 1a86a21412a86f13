#!/usr/bin/env bash
# The controller on "another host": two Linux network namespaces joined by a
# veth pair, so DDS between plant and controller crosses a real (virtual)
# Ethernet link instead of loopback or shared memory.
#
#   <name>-plant  10.200.0.1/24 on <name>-p   road_profile, plant, rms_metrics
#   <name>-ctrl   10.200.0.2/24 on <name>-c   pi_controller
#
# Usage (root, or CAP_NET_ADMIN + CAP_SYS_ADMIN; needs iproute2's `ip`):
#   scripts/netns_controller.sh up     [--name NAME]   create (idempotent: repairs a half setup)
#   scripts/netns_controller.sh down   [--name NAME]   remove (idempotent)
#   scripts/netns_controller.sh status [--name NAME]   addresses and veth byte counters
#   scripts/netns_controller.sh env plant|ctrl [--discovery multicast|unicast] [--domain ID]
#                                                      print the ROS env for one side
#   scripts/netns_controller.sh exec plant|ctrl [opts] -- CMD...
#                                                      run CMD in that namespace with that env
#   scripts/netns_controller.sh demo   [--name NAME] [--duration S] [--discovery ...] [--domain ID]
#                                      up, realtime loop plant<->controller over the link,
#                                      print the plant's timing stats, down (trap cleanup)
#
# Discovery across the link (docs/HIL.md):
#   multicast  ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (the ROS default): SPDP multicast
#              239.255.0.1 over the veth
#   unicast    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST + ROS_STATIC_PEERS=<the other side>:
#              no multicast needed on the wire (what a rig LAN with IGMP snooping wants)
# Both sides set FASTDDS_BUILTIN_TRANSPORTS=UDPv4: the namespaces share /dev/shm, and
# Fast DDS would otherwise move the samples through shared memory, not the link.
#
# Only the addresses of these namespaces (10.200.0.1/2) are used; nothing is routed
# to or from any other network.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
NAME=psr
DISCOVERY=unicast
DOMAIN="${ROS_DOMAIN_ID:-42}"
DURATION=5
PLANT_IP=10.200.0.1
CTRL_IP=10.200.0.2
PREFIX_LEN=24

die() { printf 'netns_controller: %s\n' "$*" >&2; exit 1; }
log() { printf '[netns_controller] %s\n' "$*" >&2; }

need_ip() {
    command -v ip >/dev/null 2>&1 \
        || die "'ip' not found: apt-get install -y iproute2"
    [ "$(id -u)" -eq 0 ] || die "must run as root (network namespaces need CAP_SYS_ADMIN)"
}

ns_plant() { printf '%s-plant' "$NAME"; }
ns_ctrl() { printf '%s-ctrl' "$NAME"; }
veth_plant() { printf '%s-p' "$NAME"; }
veth_ctrl() { printf '%s-c' "$NAME"; }

ns_exists() { ip netns list 2>/dev/null | awk '{print $1}' | grep -qx "$1"; }

up() {
    need_ip
    local np nc vp vc
    np="$(ns_plant)"; nc="$(ns_ctrl)"; vp="$(veth_plant)"; vc="$(veth_ctrl)"
    ns_exists "$np" || ip netns add "$np"
    ns_exists "$nc" || ip netns add "$nc"
    if ! ip -n "$np" link show "$vp" >/dev/null 2>&1 \
            || ! ip -n "$nc" link show "$vc" >/dev/null 2>&1; then
        # half a pair (an interrupted setup): start the link over
        ip -n "$np" link del "$vp" 2>/dev/null || true
        ip -n "$nc" link del "$vc" 2>/dev/null || true
        ip link del "$vp" 2>/dev/null || true
        ip link add "$vp" type veth peer name "$vc"
        ip link set "$vp" netns "$np"
        ip link set "$vc" netns "$nc"
    fi
    local side ns dev addr
    for side in plant ctrl; do
        if [ "$side" = plant ]; then ns="$np"; dev="$vp"; addr="$PLANT_IP"
        else ns="$nc"; dev="$vc"; addr="$CTRL_IP"; fi
        ip -n "$ns" link set lo up
        ip -n "$ns" addr replace "$addr/$PREFIX_LEN" dev "$dev"
        ip -n "$ns" link set "$dev" multicast on up
        # SPDP multicast leaves through the link (no default route in here)
        ip -n "$ns" route replace 224.0.0.0/4 dev "$dev"
    done
    log "up: $np ($PLANT_IP on $vp) <-> $nc ($CTRL_IP on $vc)"
}

down() {
    need_ip
    local ns
    for ns in "$(ns_plant)" "$(ns_ctrl)"; do
        if ns_exists "$ns"; then ip netns del "$ns"; fi
    done
    ip link del "$(veth_plant)" 2>/dev/null || true   # a pair never moved in
    log "down: $(ns_plant) $(ns_ctrl) removed"
}

status() {
    need_ip
    local side ns dev
    for side in plant ctrl; do
        if [ "$side" = plant ]; then ns="$(ns_plant)"; dev="$(veth_plant)"
        else ns="$(ns_ctrl)"; dev="$(veth_ctrl)"; fi
        if ! ns_exists "$ns"; then echo "$ns: absent"; continue; fi
        printf '%s: %s rx_bytes=%s tx_bytes=%s\n' "$ns" \
            "$(ip -n "$ns" -4 -o addr show dev "$dev" 2>/dev/null | awk '{print $4}')" \
            "$(ip netns exec "$ns" cat "/sys/class/net/$dev/statistics/rx_bytes" 2>/dev/null)" \
            "$(ip netns exec "$ns" cat "/sys/class/net/$dev/statistics/tx_bytes" 2>/dev/null)"
    done
}

# The ROS environment of one side, as NAME=VALUE lines.
side_env() {
    local side="$1" peer
    if [ "$side" = plant ]; then peer="$CTRL_IP"; else peer="$PLANT_IP"; fi
    printf 'ROS_DOMAIN_ID=%s\n' "$DOMAIN"
    printf 'RMW_IMPLEMENTATION=%s\n' "${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
    printf 'FASTDDS_BUILTIN_TRANSPORTS=UDPv4\n'
    case "$DISCOVERY" in
        multicast) printf 'ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET\nROS_STATIC_PEERS=\n' ;;
        unicast) printf 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST\nROS_STATIC_PEERS=%s\n' "$peer" ;;
        *) die "--discovery: '$DISCOVERY' is not multicast or unicast" ;;
    esac
}

run_in() {
    local side="$1"; shift
    local ns
    case "$side" in
        plant) ns="$(ns_plant)" ;;
        ctrl) ns="$(ns_ctrl)" ;;
        *) die "side: '$side' is not plant or ctrl" ;;
    esac
    ns_exists "$ns" || die "$ns does not exist: run '$0 up --name $NAME' first"
    local -a envs=()
    local line
    while IFS= read -r line; do envs+=("$line"); done < <(side_env "$side")
    # unset the host's discovery knobs that would override the side's own
    exec ip netns exec "$ns" env -u ROS_LOCALHOST_ONLY -u ROS_DISCOVERY_SERVER \
        -u FASTRTPS_DEFAULT_PROFILES_FILE -u FASTDDS_DEFAULT_PROFILES_FILE "${envs[@]}" "$@"
}

demo() {
    need_ip
    [ -f "$ROOT/install/setup.sh" ] || die "no colcon install: run 'make setup' first"
    local lib="$ROOT/install/pneumatic_suspension_ros/lib/pneumatic_suspension_ros"
    local cfg="$ROOT/config/rig_default.yaml"
    local work pids=()
    work="$(mktemp -d -t psr-netns-XXXXXX)"
    cleanup() {
        local pid
        for pid in "${pids[@]}"; do kill -INT -- "-$pid" 2>/dev/null || true; done
        sleep 1
        for pid in "${pids[@]}"; do kill -KILL -- "-$pid" 2>/dev/null || true; done
        down || true
    }
    trap cleanup EXIT
    trap 'exit 130' INT TERM
    up
    # shellcheck disable=SC1091
    set +u; . "$ROOT/scripts/env.sh" >/dev/null; set -u
    local common=(--ros-args --params-file "$cfg" -p "duration:=$DURATION" -p mode:=realtime)
    log "domain $DOMAIN, $DISCOVERY discovery, ${DURATION} s realtime; logs in $work"
    setsid "$0" exec ctrl --name "$NAME" --discovery "$DISCOVERY" --domain "$DOMAIN" -- \
        "$lib/pi_controller" "${common[@]}" >"$work/pi_controller.log" 2>&1 &
    pids+=("$!")
    setsid "$0" exec plant --name "$NAME" --discovery "$DISCOVERY" --domain "$DOMAIN" -- \
        "$lib/road_profile" "${common[@]}" >"$work/road_profile.log" 2>&1 &
    pids+=("$!")
    setsid "$0" exec plant --name "$NAME" --discovery "$DISCOVERY" --domain "$DOMAIN" -- \
        "$lib/rms_metrics" "${common[@]}" >"$work/rms_metrics.log" 2>&1 &
    pids+=("$!")
    "$0" exec plant --name "$NAME" --discovery "$DISCOVERY" --domain "$DOMAIN" -- \
        "$lib/plant" "${common[@]}" -p "stats_path:=$work/plant_stats.json" \
        >"$work/plant.log" 2>&1 || { tail -n 20 "$work/plant.log" >&2; die "plant failed"; }
    status
    cat "$work/plant_stats.json"
}

cmd="${1:-}"
[ -n "$cmd" ] || die "usage: $0 up|down|status|env|exec|demo [options] (see the header)"
shift
SIDE=
if [ "$cmd" = env ] || [ "$cmd" = exec ]; then
    SIDE="${1:-}"; [ -n "$SIDE" ] || die "$cmd: which side, plant or ctrl?"; shift
fi
while [ $# -gt 0 ]; do
    case "$1" in
        --name) NAME="$2"; shift 2 ;;
        --discovery) DISCOVERY="$2"; shift 2 ;;
        --domain) DOMAIN="$2"; shift 2 ;;
        --duration) DURATION="$2"; shift 2 ;;
        --) shift; break ;;
        *) die "unknown option '$1'" ;;
    esac
done
[[ "$NAME" =~ ^[a-z][a-z0-9]{0,12}$ ]] \
    || die "--name: '$NAME' must be 1-13 lowercase letters/digits (veth names are <= 15 chars)"
[[ "$DOMAIN" =~ ^[0-9]+$ ]] && [ "$DOMAIN" -le 232 ] || die "--domain: '$DOMAIN' is not 0..232"

case "$cmd" in
    up) up ;;
    down) down ;;
    status) status ;;
    env) side_env "$SIDE" ;;
    exec) [ $# -gt 0 ] || die "exec: no command after --"; run_in "$SIDE" "$@" ;;
    demo) demo ;;
    *) die "unknown command '$cmd'" ;;
esac
