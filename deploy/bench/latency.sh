#!/usr/bin/env bash
# The latency table of docs/benchmarks.md: cyclictest, the daemon alone, the daemon with 8
# monitors and a logger, on the same CPU at the same priority and rate, in one run.
#
# Usage: deploy/bench/latency.sh [balanced-latency options], e.g. --seconds 60 --rounds 3
# Needs CAP_SYS_NICE and CAP_IPC_LOCK (root), as cyclictest does.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
if ! command -v cyclictest > /dev/null; then
    echo "installing rt-tests (cyclictest)" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -qq rt-tests > /dev/null 2>&1 || {
        apt-get update -qq > /dev/null
        apt-get install -y -qq rt-tests > /dev/null
    }
fi
cargo build --release --quiet --locked --manifest-path "$root/Cargo.toml" \
    -p daemon -p plant-sim -p monitor -p bench
exec "${CARGO_TARGET_DIR:-$root/target}/release/balanced-latency" "$@"
