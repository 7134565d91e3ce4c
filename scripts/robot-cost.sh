#!/usr/bin/env bash
# What a robot here and a robot on a host cost physics, in one run that has both, and what a
# remote robot-tick costs the host's daemon: one local `swarm host`, letter G in lockstep with
# half the robots there, for 2 and then 6 simulated seconds. Prints each run's ticks/s,
# `robot_cost` (µs a robot-tick: here, on the host, and the host's in parts) and remote/local,
# then the daemon's CPU over the 6 s run less the 2 s run, over the extra remote robot-ticks.
#
#   bash scripts/robot-cost.sh              # 200 robots
#   N=1000 bash scripts/robot-cost.sh
#
# Needs `cargo build --release` first. The daemon runs in a process group and runtime root of its
# own under /dev/shm, with a key made for the run; both go when the script ends, however it ends.
set -euo pipefail

cd "$(dirname "$0")/.."
N="${N:-200}"
PORT="${PORT:-17788}"
BIN="${CARGO_TARGET_DIR:-target}/release/swarm"
DIR="$(mktemp -d /tmp/rc.XXXXXX)"
ROOT="/dev/shm/rc$$"
DAEMON=""
cleanup() {
    if [ -n "$DAEMON" ]; then
        kill -TERM -- "-$DAEMON" 2>/dev/null || true
        sleep 1
        kill -KILL -- "-$DAEMON" 2>/dev/null || true
    fi
    rm -rf "$DIR" "$ROOT"
}
trap cleanup EXIT

(umask 077 && head -c 16 /dev/urandom | od -An -tx1 | tr -d ' \n' > "$DIR/key")
sed "s#^shape = \"\(.*\)\"#shape = \"$PWD/configs/paper/\1\"#" configs/paper/letter-g.toml > "$DIR/lg.toml"
grep -q "^shape = \"/" "$DIR/lg.toml" || { echo "robot-cost: cannot place letter-g's shape" >&2; exit 2; }
mkdir -m 700 "$ROOT"
SWARM_RUNTIME_DIR="$ROOT" setsid "$BIN" host --listen "tcp/127.0.0.1:$PORT" --key "$DIR/key" \
    --max-robots $((N + 8)) > "$DIR/host.log" 2>&1 &
DAEMON=$!
sleep 1
kill -0 "$DAEMON" 2>/dev/null || { echo "robot-cost: the host did not start:" >&2; cat "$DIR/host.log" >&2; exit 1; }
cpu() { awk '{print $14 + $15}' "/proc/$DAEMON/stat"; }
for d in 2 6; do
    a=$(cpu)
    "$BIN" run "$DIR/lg.toml" --robots "$N" --mode lockstep --duration "$d" \
        --hosts "tcp/127.0.0.1:$PORT" --host-key "$DIR/key" --json --quiet > "$DIR/run-$d.json"
    b=$(cpu)
    echo "$((b - a))" > "$DIR/cpu-$d"
    python3 - "$DIR/run-$d.json" "$d" "$(cut -d' ' -f1 /proc/loadavg)" <<'EOF'
import json, sys
v = json.load(open(sys.argv[1]))
c = v.get("robot_cost")
if not c or not c.get("local_us"):
    sys.exit(f"robot-cost: the {sys.argv[2]} s run reported no robot cost (see {sys.argv[1]})")
parts = "/".join(f"{c[k]:.2f}" for k in ("remote_send_us", "remote_flush_us", "remote_gather_us", "remote_zenoh_us"))
print(f"{sys.argv[2]} s: {v['ticks_per_s']:.1f} ticks/s; a robot here {c['local_us']:.2f} µs, on the host "
      f"{c['remote_us']:.2f} (send/seal and hand/open and take/Zenoh {parts}); remote/local "
      f"{c['remote_us'] / c['local_us']:.3f}; checksum {v['checksum']}; load {sys.argv[3]}")
EOF
done
python3 - "$(cat "$DIR/cpu-2")" "$(cat "$DIR/cpu-6")" "$N" "$(getconf CLK_TCK)" <<'EOF'
import sys
c2, c6, n, hz = (int(x) for x in sys.argv[1:])
remote = n // 2  # one host: it takes N/(H+1) of the robots
extra = remote * 400  # 4 s more at letter G's dt = 0.01 s
print(f"the daemon: {(c6 - c2) * 1e6 / hz / extra:.1f} µs a remote robot-tick "
      f"(its CPU over the 6 s run less the 2 s run, over {extra} robot-ticks)")
EOF
