#!/usr/bin/env bash
# The real topology on one machine, TLS on: network namespaces for base, torso, monitor, sim
# (and rogue), a throwaway PKI, and the real nodes as processes in their hosts with the
# deployed secured Zenoh configs, unedited:
#
#   sim     handguide node sim --realtime   (deploy/netns/nodes/sim.toml, scenario below)
#   torso   handguide node arm + node guide  (deploy/netns/nodes/{arm,guide}.toml)
#   base    handguide node base              (deploy/netns/nodes/base.toml)
#   monitor handguide tool watch             (CN=monitor, read-only; JSON lines)
#
#   sudo deploy/netns/run-stack.sh [SECONDS] [SCENARIO]     (default 20 s, the walk)
#
# Then it checks, from the watcher's JSON lines, that the robot walked forward and straight
# (base odometry x increased, |yaw| small) and prints the simulator's summary. Logs and the
# watcher's lines stay in $HG_RUN_DIR (default: a new /tmp/hg-run.XXXX). The namespaces are
# removed on exit (also on Ctrl-C). HANDGUIDE_BIN: the binary (default
# target/debug/handguide; build it first: cargo build --bin handguide).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
SECONDS_RUN="${1:-20}"
SCENARIO="${2:-deploy/netns/scenarios/walk.toml}"
BIN="${HANDGUIDE_BIN:-${CARGO_TARGET_DIR:-$ROOT/target}/debug/handguide}"
RUN="${HG_RUN_DIR:-$(mktemp -d /tmp/hg-run.XXXX)}"
export HG_NETNS_PREFIX="${HG_NETNS_PREFIX:-hg-}"
TOPO="$ROOT/deploy/netns/topology.sh"

[ -x "$BIN" ] || { echo "run-stack: no binary at $BIN (cargo build --bin handguide)" >&2; exit 1; }
[ "$(id -u)" -eq 0 ] || { echo "run-stack: must run as root" >&2; exit 1; }

PIDS=()
cleanup() {
    for p in "${PIDS[@]}"; do kill -INT "$p" 2>/dev/null || true; done
    sleep 1
    for p in "${PIDS[@]}"; do kill -KILL "$p" 2>/dev/null || true; done
    "$TOPO" down
    rm -rf "$RUN/pki"
}
trap cleanup EXIT

"$TOPO" up
deploy/pki/gen-certs.sh "$RUN/pki" >/dev/null
export HANDGUIDE_PKI_DIR="$RUN/pki" RUST_LOG="${RUST_LOG:-warn}"

start() { # HOST NAME ARGS...
    local host="$1" name="$2"
    shift 2
    ip netns exec "${HG_NETNS_PREFIX}$host" nice -n -10 "$BIN" "$@" \
        >"$RUN/$name.out" 2>"$RUN/$name.err" &
    PIDS+=($!)
}

start base base node base --config deploy/netns/nodes/base.toml
for _ in $(seq 100); do
    ip netns exec "${HG_NETNS_PREFIX}base" ss -Htln "sport = :7447" | grep -q . && break
    sleep 0.1
done
# The torso dials the simulator too: its CAN bus is a network link here (on the robot it is
# local), and a link learnt only by gossip does not come back after a cut.
TORSO_CONNECT=(--connect tls/base.local:7447 --connect tls/sim.local:7448)
start torso arm node arm --config deploy/netns/nodes/arm.toml "${TORSO_CONNECT[@]}"
start torso guide node guide --config deploy/netns/nodes/guide.toml "${TORSO_CONNECT[@]}"
start monitor watch tool watch --zenoh-config deploy/zenoh/secure/monitor.json5
sleep 2
start sim sim node sim --config deploy/netns/nodes/sim.toml --realtime \
    --scenario "$SCENARIO" --summary "$RUN/summary.json"
echo "run-stack: running for $SECONDS_RUN s; logs in $RUN"
sleep "$SECONDS_RUN"
kill -INT "${PIDS[-1]}" 2>/dev/null || true # the sim first: it writes its summary
sleep 2

python3 - "$RUN" <<'PY'
import json, sys
run = sys.argv[1]
states, cmds = [], 0
for line in open(f"{run}/watch.out"):
    if not line.startswith("{"):
        continue
    v = json.loads(line)
    if v.get("kind") == "state":
        states.append(v)
    elif v.get("kind") == "cmd":
        cmds += 1
moving = [s for s in states if s["speed_cmd_max"] > 0.02]
if not moving:
    print(f"run-stack: FAIL: the base never moved ({len(states)} states, {cmds} commands)")
    sys.exit(1)
x0, x1, yaw = moving[0]["x_m"], states[-1]["x_m"], states[-1]["yaw_rad"]
print(f"run-stack: {len(states)} base states, {cmds} guide commands heard by the monitor; "
      f"odometry x {x0:.3f} -> {x1:.3f} m, yaw {yaw:+.4f} rad")
try:
    s = json.load(open(f"{run}/summary.json"))
    print(f"run-stack: sim truth: final pose {s['final_pose']}, path {s['path_length_m']:.3f} m")
except OSError:
    print("run-stack: no sim summary")
ok = x1 - x0 > 0.05 and abs(yaw) < 0.1
print("run-stack: OK: forward and straight" if ok else "run-stack: FAIL: not forward and straight")
sys.exit(0 if ok else 1)
PY
