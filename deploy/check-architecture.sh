#!/usr/bin/env bash
# Keeps the layout of docs/architecture.md: which crate may depend on which, shared dependencies
# and the Rust version declared once in the workspace, no source file over 600 lines outside
# tests, and documentation that builds without warnings. Exits non-zero naming what broke.
set -euo pipefail
cd "$(dirname "$0")/.."

fail=0
# Every crate in `crate`'s normal (non-dev) dependency tree, one name per line.
tree_of() { cargo tree --locked -p "$1" -e normal --prefix none | awk '{print $1}' | sort -u; }
# forbid CRATE DEP...: none of DEP may be in CRATE's dependency tree.
forbid() {
    local crate=$1 tree
    shift
    tree=$(tree_of "$crate")
    for dep in "$@"; do
        if grep -qx -- "$dep" <<<"$tree"; then
            echo "architecture: $crate depends on $dep (docs/architecture.md, \"May depend on\")"
            fail=1
        fi
    done
}

# The pure core: no files, no formats, no randomness, no IPC.
forbid control settings sim records figures os drivers ipc-types iceoryx2 toml csv rand rand_chacha rand_distr
# The daemon links neither the simulator, nor the baselines, nor plotting or logging formats.
forbid daemon sim plant-sim records figures monitor demo rand rand_chacha rand_distr plotters serde_json mcap schemars
# Clients draw and record without the simulator or the controller.
forbid monitor plant-sim sim control settings
# Drawing and the record shapes know the payloads, not the simulator or the controller.
forbid figures sim plant-sim control monitor
forbid records sim plant-sim control figures monitor
# The replay runs the daemon's loop on a recording, not the simulator.
forbid replay sim plant-sim demo rand_chacha rand_distr
# Identification fits recordings; the simulator only makes its test data (a dev-dependency).
forbid identify sim plant-sim daemon rand_chacha rand_distr

# Zenoh (the network) is the tunnel's alone, and the tunnel reaches neither the loop nor the drives.
for crate in control settings sim os ipc-types records figures drivers daemon plant-sim monitor replay identify demo bench; do
    forbid "$crate" zenoh iceoryx2-link iceoryx2-link-tunnel iceoryx2-integrations-zenoh-link-carrier
done
forbid tunnel control settings drivers daemon sim plant-sim
# ROS 2 is the bridge's alone: a client of the daemon's services, never the loop or the drives.
forbid ros-bridge control settings drivers daemon sim plant-sim monitor
for crate in control settings sim os ipc-types records figures drivers daemon plant-sim monitor replay identify demo bench tunnel; do
    forbid "$crate" ros2-client rustdds hiroz hiroz-msgs
done
forbid ros-bridge iceoryx2-link iceoryx2-link-tunnel iceoryx2-integrations-zenoh-link-carrier

python3 deploy/check-workspace.py || fail=1

echo "== cargo doc (warnings are errors)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --release --locked --quiet || fail=1

if [ "$fail" -ne 0 ]; then
    echo "architecture check failed"
    exit 1
fi
echo "architecture check: ok"
