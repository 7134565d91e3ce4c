#!/usr/bin/env bash
# Throughput of the in-process executor (`swarm sim`): robot-ticks per second
# on one core for n = 32, 200 and 1000 robots, best of 3 runs, with the ratio
# to the target of 1e6 robot-ticks/s (letter-g, n = 200), so that compute never
# bounds the multi-process runtime. The figure includes the per-tick metrics.
# Usage: scripts/bench-sim.sh [SIM_SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-10}
cargo build --release -q
target=1000000
printf '%-10s %6s %8s %10s %16s %8s\n' config robots ticks wall_s robot_ticks_per_s vs_1e6
for spec in "triangle 32" "letter-g 200" "letter-g 1000"; do
  set -- $spec
  best=""
  for _ in 1 2 3; do
    out=$(./target/release/swarm sim "configs/paper/$1.toml" --robots "$2" --duration "$secs" --json --quiet)
    best=$(python3 -c '
import json, sys
d = json.loads(sys.argv[1]); prev = sys.argv[2]
w = d["wall_s"]
if prev and float(prev.split()[2]) <= w: print(prev)
else: print(d["robots"], d["ticks"], w)
' "$out" "$best")
  done
  python3 -c '
import sys
name, n, ticks, wall, target = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
rate = n * ticks / wall
print("%-10s %6d %8d %10.3f %16.0f %8.2f" % (name, n, ticks, wall, rate, rate / target))
' "$1" $best "$target"
done
