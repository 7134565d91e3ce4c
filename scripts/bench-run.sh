#!/usr/bin/env bash
# Lockstep throughput of `swarm run` (one process per robot, letter G shape
# scaled to N robots) next to the raw iceoryx2 fan-out baseline of the same N
# measured in the same invocation (`swarm-fanout`, variant `per`: one sense
# topic and event per process, one shared reply topic, exactly the runtime's
# wiring, with no robot work). Prints ticks/s of both, their ratio (target
# >= 0.80 at N = 200), the run's tick latency and its start-up time (target
# < 1 s for 200 robots).
# Usage: scripts/bench-run.sh [SIM_SECONDS] [N ...]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-5}
shift || true
sizes=${*:-10 50 100 200 400}
cargo build --release -q --workspace
printf '%5s %12s %12s %7s %10s %10s %10s %10s %7s\n' N run_ticks/s raw_ticks/s ratio p50_us p99_us startup_s misses checksum
for n in $sizes; do
  ticks=$(python3 -c "print(int($secs / 0.01))")
  raw=$(./target/release/swarm-fanout bench --n "$n" --ticks "$ticks" --variant per --json 2>/dev/null)
  run=$(./target/release/swarm run configs/paper/letter-g.toml --robots "$n" --duration "$secs" --json 2>/dev/null)
  python3 -c '
import json, sys
n = int(sys.argv[1]); raw = json.loads(sys.argv[2])["runs"][0]; run = json.loads(sys.argv[3])
r, b = run["ticks_per_s"], raw["ticks_per_s"]
lat = run["tick_latency_us"]
print("%5d %12.1f %12.1f %7.2f %10.0f %10.0f %10.3f %10d %s" % (n, r, b, r / b, lat["p50"], lat["p99"], run["startup_s"], run["deadline_misses"], run["checksum"][:7]))
' "$n" "$raw" "$run"
done
