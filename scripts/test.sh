#!/usr/bin/env bash
# The test suite: what CI runs (.ci/run) and what the README tells you to run.
# One release build serves the binaries the end-to-end tests spawn.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --all-targets
cargo test --release --workspace --doc
cargo nextest run --release --workspace --no-fail-fast
