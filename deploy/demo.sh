#!/usr/bin/env bash
# Builds every binary the demo starts (balanced, balanced-sim, balanced-log) and the demo
# itself, then runs `balanced-demo` with the given arguments (--case line|circle, --seconds S,
# --out DIR, --bus shm|can:IFACE).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --bins
exec "${CARGO_TARGET_DIR:-target}/release/balanced-demo" "$@"
