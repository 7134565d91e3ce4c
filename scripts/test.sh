#!/usr/bin/env bash
# The test suite: what CI runs (.ci/run) and what the README tells you to run.
# One release build serves the binaries the end-to-end tests spawn.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --all-targets
if command -v python3 >/dev/null 2>&1; then
  python3 scripts/module-cycles.py
else
  echo "module-cycles: skipped (no python3)"
fi
cargo test --release --workspace --doc
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --release --workspace --no-fail-fast
else
  # Without cargo-nextest (`cargo install cargo-nextest --locked`, as .ci/run
  # does): plain cargo test, one test at a time, since the end-to-end tests
  # each start a whole swarm of processes on a shared machine.
  echo "cargo-nextest not found: running cargo test instead"
  cargo test --release --workspace --no-fail-fast -- --test-threads=1
fi
