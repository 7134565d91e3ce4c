#!/usr/bin/env bash
# Reproduces the paper's Fig. 3(b) statistics: 20 seeded trials of every
# paper case through `swarm trials`, one table row each.
# Usage: scripts/paper-table.sh [TRIALS]
set -euo pipefail
cd "$(dirname "$0")/.."
trials=${1:-20}
cargo build --release -q
printf '| case | robots | converged | convergence time s (min / median / max) | final entering %% (min) | coverage %% (median) | uniformity (median) | min distance m (min) | negotiation settled s (max) |\n'
printf '|---|---|---|---|---|---|---|---|---|\n'
for case in triangle ring starfish letter-r letter-g letter-g-own letter-g-mean-shift tie; do
  ./target/release/swarm trials "configs/paper/$case.toml" --trials "$trials" --json --quiet | python3 -c '
import json, sys
d = json.load(sys.stdin)
c = d["convergence_time_s"]
conv = "%.2f / %.2f / %.2f" % (c["min"], c["median"], c["max"]) if c else "-"
settled = [r["negotiation_settled_s"] for r in d["runs"]]
settled = "never" if None in settled else "%.2f" % max(settled)
print("| %s | %d | %d/%d | %s | %.1f | %.1f | %.3f | %.3f | %s |" % (
    sys.argv[1], d["robots"], d["converged"], d["trials"], conv,
    100 * d["entering_rate"]["min"], 100 * d["coverage_rate"]["median"],
    d["uniformity"]["median"], d["min_distance_m"]["min"], settled))
' "$case"
done
