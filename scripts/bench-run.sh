#!/usr/bin/env bash
# Lockstep throughput of `swarm run` (one process per robot, letter G shape
# scaled to N robots) next to the raw iceoryx2 fan-out baseline of the same N
# measured in the same invocation (`swarm-fanout`, variant `per`: one sense
# topic and event per process, one shared reply topic, exactly the runtime's
# wiring, with no robot work). The two alternate, REPEAT times each, and the
# best of each is compared (the machine is shared: the best is the least
# disturbed). Prints ticks/s of both, their ratio (target >= 0.80 at
# N = 200), the run's tick latency and its start-up time (target < 1 s for
# 200 robots).
# Usage: scripts/bench-run.sh [SIM_SECONDS] [REPEAT] [N ...]
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-5}
repeat=${2:-3}
shift 2 || shift $# || true
sizes=${*:-10 50 100 200 400}
cargo build --release -q --workspace
printf '%5s %12s %12s %7s %10s %10s %10s %7s %8s\n' N run_ticks/s raw_ticks/s ratio p50_us p99_us startup_s misses checksum
for n in $sizes; do
  ticks=$(python3 -c "print(int($secs / 0.01))")
  raws=(); runs=()
  for _ in $(seq "$repeat"); do
    raws+=("$(./target/release/swarm-fanout bench --n "$n" --ticks "$ticks" --variant per --root-base /dev/shm --json 2>/dev/null)")
    runs+=("$(./target/release/swarm run configs/paper/letter-g.toml --robots "$n" --duration "$secs" --json 2>/dev/null)")
  done
  python3 - "$n" "${raws[@]}" "${runs[@]}" <<'PY'
import json, sys
n = int(sys.argv[1]); rest = sys.argv[2:]; k = len(rest) // 2
raw = max((json.loads(t)["runs"][0] for t in rest[:k]), key=lambda r: r["ticks_per_s"])
run = max((json.loads(t) for t in rest[k:]), key=lambda r: r["ticks_per_s"])
r, b = run["ticks_per_s"], raw["ticks_per_s"]
lat = run["tick_latency_us"]
print("%5d %12.1f %12.1f %7.2f %10.0f %10.0f %10.3f %7d %8s" % (n, r, b, r / b, lat["p50"], lat["p99"], run["startup_s"], run["deadline_misses"], run["checksum"][:7]))
PY
done
