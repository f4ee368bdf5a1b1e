#!/usr/bin/env bash
# The controller under timing faults (docs/compensated-surface.md §9), measured: both paper cases
# on the compensated surface in real time (simulator, daemon and logger via balanced-demo, shm
# bus) on a quiet machine and beside stress-ng, RUNS times each, and the offline simulator's
# figures for the same cases under the matching timing presets (seeds 1-5: the study's spread).
# Prints one line per run: x_e, y_e, δ_e RMS of the last 10 s and the daemon's overruns and late
# periods. Installs stress-ng when it is missing.
#
# With --no-rt the real-time runs go without CAP_SYS_NICE (setpriv drops it from the bounding
# set): the daemon warns and runs at normal priority, as where SCHED_FIFO is not permitted, and
# the load reaches its periods. Root keeps SCHED_FIFO otherwise, and the load hardly does.
#
#   deploy/bench/timing-faults.sh [--runs N] [--seconds S] [--cases line,circle] [--no-rt]
set -euo pipefail
cd "$(dirname "$0")/../.."
runs=3 seconds=30 cases=line,circle launch=()
while [ $# -gt 0 ]; do
    case "$1" in
        --runs) runs=$2; shift 2 ;;
        --seconds) seconds=$2; shift 2 ;;
        --cases) cases=$2; shift 2 ;;
        --no-rt) launch=(setpriv --bounding-set=-sys_nice --inh-caps=-sys_nice); shift ;;
        *) echo "usage: $0 [--runs N] [--seconds S] [--cases line,circle] [--no-rt]" >&2; exit 2 ;;
    esac
done
if ! command -v stress-ng >/dev/null 2>&1; then
    echo "== installing stress-ng (the load beside the loop)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends stress-ng >/dev/null
fi
cargo build --release --locked --workspace --bins
bin=${CARGO_TARGET_DIR:-target}/release
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
# The shipped configuration with the compensated surface.
cp deploy/config/*.toml "$work/"
sed -i 's/^surface = "paper"/surface = "compensated"/' "$work/paper.toml"
grep -q '^surface = "compensated"' "$work/paper.toml"

offline() { # case timing seed
    "$bin/balanced-sim" offline --case "$1" --config "$work/paper.toml" --duration "$seconds" \
        --timing "$2" --timing-seed "$3" --no-figures --out "$work/offline" >/dev/null
    python3 -c 'import json,sys; m=json.load(open(sys.argv[1])); print("x_e %.4f  y_e %.4f  δ_e %.4f" % (m["x_e_rms_last10"], m["y_e_rms_last10"], m["delta_e_rms_last10"]))' \
        "$work/offline/metrics.json"
}

realtime() { # case load
    local out="$work/demo" stress=
    rm -rf "$out"
    if [ "$2" = loaded ]; then
        stress-ng --cpu 2 --io 1 --vm 1 --vm-bytes 256M --timeout $((seconds + 60))s --quiet &
        stress=$!
        sleep 2
    fi
    "${launch[@]}" "$bin/balanced-demo" --case "$1" --seconds "$seconds" --config-dir "$work" --out "$out" \
        >"$work/demo.out" 2>&1 || { tail -20 "$work/demo.out"; exit 1; }
    [ -n "$stress" ] && { kill "$stress" 2>/dev/null; wait "$stress" 2>/dev/null || true; }
    local line stats
    line=$(grep "tracking, last 10 s" "$work/demo.out" | sed 's/.*last 10 s: //')
    stats=$(grep -o 'cycles=[0-9]* overruns=[0-9]* late_periods=[0-9]* clamped_steps=[0-9]*' "$out/daemon.log" | tail -1)
    grep -q "control thread is real-time" "$out/daemon.log" || stats="$stats (normal priority)"
    echo "$line  $stats"
}

IFS=, read -r -a case_list <<<"$cases"
for case in "${case_list[@]}"; do
    for timing in quiet loaded; do
        for seed in 1 2 3 4 5; do
            echo "$case offline --timing $timing --timing-seed $seed: $(offline "$case" "$timing" "$seed")"
            [ "$timing" = quiet ] && break
        done
    done
    for load in quiet loaded; do
        for run in $(seq 1 "$runs"); do
            echo "$case real time, $load, run $run: $(realtime "$case" "$load")"
        done
    done
done
