#!/usr/bin/env bash
# Raw iceoryx2 fan-out baseline: one tick to N sleeping follower processes, one reply each.
#
#   bash scripts/bench-fanout.sh            # table for N = 10 50 100 200 400, all variants
#   REPEAT=1 NS="10 50" bash scripts/bench-fanout.sh
#   bash scripts/bench-fanout.sh --json     # one JSON object per N instead of the table
#
# Env: NS (list of N), REPEAT (runs per (variant, N); the median run is shown, default 3),
#      VARIANTS (default all = shared,per,keyed), EXTRA (more swarm-fanout bench options),
#      CARGO_TARGET_DIR (default /tmp/fanout-target, so the main build's lock is not blocked).
# Afterwards it checks that the runs left no /dev/shm objects, no root folders and no processes.
set -euo pipefail

cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/tmp/fanout-target}"
NS="${NS:-10 50 100 200 400}"
REPEAT="${REPEAT:-3}"
VARIANTS="${VARIANTS:-all}"
EXTRA="${EXTRA:-}"
JSON=""
if [[ "${1:-}" == "--json" ]]; then JSON="--json"; fi

cargo build --release -q -p swarm-fanout
BIN="$CARGO_TARGET_DIR/release/swarm-fanout"

PREFIX="sfob$$"
cleanup() {
    # only needed if a run crashed or was interrupted: remove whatever carries our prefix
    "$BIN" clean --prefix "$PREFIX" >/dev/null 2>&1 || true
}
trap cleanup EXIT

ticks_for() {
    case "$1" in
        10 | 50) echo 2000 ;;
        100 | 200) echo 1000 ;;
        *) echo 500 ;;
    esac
}

echo "# swarm-fanout: $(nproc) cores, $(uname -r), iceoryx2 0.10, repeat=$REPEAT (median run shown, ticks/s min..max)"
echo "# lcpu/fcpu = leader / mean follower CPU per tick (us); lwakes = leader sleeps per tick;"
echo "# lfds/ffds = open fds of leader / follower; stall = 100 ms stalls healed; left = leftovers"
header="--header"
[[ -n "$JSON" ]] && header=""
for n in $NS; do
    # shellcheck disable=SC2086
    "$BIN" bench --n "$n" --ticks "$(ticks_for "$n")" --repeat "$REPEAT" --variant "$VARIANTS" \
        --prefix "${PREFIX}_$n" $header $JSON $EXTRA
    header=""
done

# --- nothing may be left behind ---
status=0
shm_left=$(find /dev/shm -maxdepth 1 -name "${PREFIX}*" | wc -l)
dirs_left=$(find /tmp -maxdepth 1 -name "${PREFIX}*" | wc -l)
procs_left=$(pgrep -f -- "--prefix ${PREFIX}" | wc -l || true)
if [[ "$shm_left" -ne 0 || "$dirs_left" -ne 0 || "$procs_left" -ne 0 ]]; then
    echo "LEFT BEHIND: $shm_left /dev/shm objects, $dirs_left root folders, $procs_left processes" >&2
    status=1
else
    echo "# clean: no /dev/shm objects, no root folders, no processes left (prefix $PREFIX)"
fi
exit "$status"
