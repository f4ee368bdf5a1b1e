#!/usr/bin/env bash
# Regenerates tests/golden/replay-line.mcap, the recording whose replay must stay bit-identical
# (tests/tests/replay.rs): the demo's line case, one second of balancing recorded from the
# daemon's first period, packed by balanced-replay (the same channels without the simulator's
# ground truth and the loop statistics, zstd level 19) once it has replayed the recording bit
# for bit. Run it when a change to the controller's output is meant, and say so in the commit.
# It stays in JSON, the first encoding of recordings, so that it also proves those replay.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked --workspace --bins
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
target/release/balanced-demo --case line --seconds 1 --out "$dir" --log-encoding json
target/release/balanced-replay "$dir/demo-line.mcap"
target/release/balanced-replay "$dir/demo-line.mcap" --out "$dir/packed.mcap" \
    --figure "$dir/packed.png" --zstd-level 19
target/release/balanced-replay "$dir/packed.mcap"
install -D -m 0644 "$dir/packed.mcap" tests/golden/replay-line.mcap
ls -l tests/golden/replay-line.mcap
