#!/usr/bin/env bash
# Builds the programs the demo starts (balanced, balanced-sim, balanced-log) and the demo
# itself, nothing else of the workspace, then runs `balanced-demo` with the given arguments
# (--case line|circle, --seconds S, --out DIR, --bus shm|can:IFACE, --log-encoding cdr|json).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --bin balanced --bin balanced-sim --bin balanced-log --bin balanced-demo
exec "${CARGO_TARGET_DIR:-target}/release/balanced-demo" "$@"
