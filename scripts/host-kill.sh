#!/usr/bin/env bash
# How long a run takes to know a host is gone: a scenario `host` kill of one of two local hosts
# (the triangle, 32 robots split three ways), from physics asking for the kill to physics knowing
# every robot of the host gone, all at once, when the host's liveliness token went (the event's
# `detection_s`).
#
#   bash scripts/host-kill.sh               # 5 realtime runs
#   RUNS=3 MODE=lockstep bash scripts/host-kill.sh
#
# Needs `cargo build --release` first. Each run starts its two `swarm host` daemons afresh (the
# scenario kills one), each in a process group and runtime root of its own, and removes them after
# with what the killed one left in /dev/shm (a daemon started again would sweep it).
set -euo pipefail

cd "$(dirname "$0")/.."
RUNS="${RUNS:-5}"
MODE="${MODE:-realtime}"
BIN="${CARGO_TARGET_DIR:-target}/release/swarm"
PORT_A="${PORT_A:-17491}"
PORT_B="${PORT_B:-17492}"
DIR="$(mktemp -d /tmp/hk.XXXXXX)" # short: a runtime root has at most 27 bytes
PGIDS=()
cleanup() {
    for g in "${PGIDS[@]}"; do
        kill -KILL -- "-$g" 2>/dev/null || true
        rm -f /dev/shm/sw"$g"x*
    done
    rm -rf "$DIR"
}
trap cleanup EXIT

echo 00112233445566778899aabbccddeeff >"$DIR/host.key"
chmod 600 "$DIR/host.key"
sed "s#\"../shapes#\"$PWD/configs/shapes#" configs/paper/triangle.toml >"$DIR/triangle.toml"
cat >>"$DIR/triangle.toml" <<EOF
[runtime]
deadline_ms = 5000.0
hosts = ["tcp/127.0.0.1:$PORT_A", "tcp/127.0.0.1:$PORT_B"]
host_key = "$DIR/host.key"
EOF
cat >"$DIR/kill.toml" <<EOF
[[event]]
at = 1.0
action = "host"
host = 2
fault = "kill"
EOF

start_host() { # port, runtime root: prints the daemon's pid (its process group) once it listens
    local fifo="$DIR/ready-$1"
    mkfifo "$fifo"
    SWARM_RUNTIME_DIR="$2" setsid "$BIN" host --listen "tcp/127.0.0.1:$1" --key "$DIR/host.key" \
        >"$fifo" 2>/dev/null &
    local pid=$!
    head -n1 "$fifo" >/dev/null
    rm -f "$fifo"
    echo "$pid"
}

for i in $(seq 1 "$RUNS"); do
    a=$(start_host "$PORT_A" "$DIR/iox-a-$i")
    b=$(start_host "$PORT_B" "$DIR/iox-b-$i")
    PGIDS+=("$a" "$b")
    SWARM_RUNTIME_DIR="$DIR/iox-run" "$BIN" run "$DIR/triangle.toml" --mode "$MODE" --duration 2 \
        --scenario "$DIR/kill.toml" --json --quiet --out "$DIR/run-$i" >"$DIR/run-$i.json" 2>"$DIR/run-$i.err"
    kill -KILL -- "-$a" "-$b" 2>/dev/null || true
    wait "$a" "$b" 2>/dev/null || true
done

python3 - "$DIR" "$RUNS" "$MODE" <<'EOF'
import json, statistics, sys
d, runs, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3]
det = []
for i in range(1, runs + 1):
    v = json.load(open(f"{d}/run-{i}.json"))
    e = v["events"][0]
    det.append(e["detection_s"] * 1e3)
    print(f"run {i}: {e['targets']} robots, all known gone {det[-1]:.1f} ms after the kill; "
          f"lost {v['robots_lost']}, killed {v['robots_killed']}, "
          f"alive at end {v['processes_alive_at_end']}, shm left {v['shm_objects_left']}")
print(f"{mode}, {runs} runs: kill -> every robot of the host known gone p50 {statistics.median(det):.1f} ms, "
      f"max {max(det):.1f} ms")
EOF
