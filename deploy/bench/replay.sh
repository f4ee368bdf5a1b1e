#!/usr/bin/env bash
# The recording's size by channel and the replay's time, for the demo's 40 s circle recorded in
# each encoding: the demo runs once per encoding, then `balanced replay` runs RUNS times on each
# recording (bit for bit with its configuration); the medians and ranges of its own timings
# (whole replay, of which reading the file) are printed.
#
# Usage: deploy/bench/replay.sh [RUNS] [ENCODINGS...]   (default: 7 cdr json)
set -euo pipefail
runs=${1:-7}
shift || true
if [ $# -gt 0 ]; then encodings=("$@"); else encodings=(cdr json); fi
root="$(cd "$(dirname "$0")/../.." && pwd)"
cargo build --release --locked --quiet --manifest-path "$root/Cargo.toml" \
    --bin balanced --bin balanced-sim --bin balanced-log --bin balanced-demo --bin balanced-replay
bin="${CARGO_TARGET_DIR:-$root/target}/release"
python3 -c "import mcap, zstandard" 2>/dev/null ||
    python3 -m pip install --quiet --disable-pip-version-check "mcap>=1.2" zstandard
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
median() { sort -g | awk '{v[NR]=$1} END {printf "median %.3f s (%.3f to %.3f, %d runs)", v[int((NR+1)/2)], v[1], v[NR], NR}'; }
for enc in "${encodings[@]}"; do
    "$bin/balanced-demo" --out "$dir/$enc" --log-encoding "$enc" > "$dir/$enc.demo" 2>&1 ||
        { cat "$dir/$enc.demo"; exit 1; }
    log="$dir/$enc/demo-circle.mcap"
    echo "== $enc"
    grep "tracking, last 10 s" "$dir/$enc.demo"
    python3 "$root/deploy/bench/log-size.py" "$log"
    : > "$dir/$enc.times"
    for _ in $(seq "$runs"); do
        "$bin/balanced-replay" "$log" > "$dir/$enc.replay" 2>&1 || { cat "$dir/$enc.replay"; exit 1; }
        grep -q "bit for bit" "$dir/$enc.replay" || { cat "$dir/$enc.replay"; exit 1; }
        sed -n 's/.* in \([0-9.]*\) s (reading \([0-9.]*\) s).*/\1 \2/p' "$dir/$enc.replay" >> "$dir/$enc.times"
    done
    head -1 "$dir/$enc.replay"
    echo "replay:  $(cut -d' ' -f1 "$dir/$enc.times" | median)"
    echo "reading: $(cut -d' ' -f2 "$dir/$enc.times" | median)"
done
