#!/usr/bin/env bash
# Every check the project has: formatting, lints, and the whole test suite in release mode.
# Installs nothing the machine lacks silently: what the tests need is installed here.
set -euo pipefail
cd "$(dirname "$0")/.."
# Each stage's heading says when it started, from the script's start: where the time goes.
stage() { printf '== %s  [%dm%02ds]\n' "$1" $((SECONDS / 60)) $((SECONDS % 60)); }
trap 'stage "done (exit $?)"' EXIT

# rustfmt and clippy come with the toolchain; add them where a minimal toolchain lacks them.
if ! cargo fmt --version >/dev/null 2>&1 || ! cargo clippy --version >/dev/null 2>&1; then
    rustup component add rustfmt clippy
fi

# systemd-analyze checks the unit files (the tests fail, never skip, without it).
if ! command -v systemd-analyze >/dev/null 2>&1; then
    echo "== installing systemd (for systemd-analyze)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends systemd >/dev/null
fi

# sudo and visudo: the operator tests go through the shipped sudoers drop-in with real sudo.
if ! command -v sudo >/dev/null 2>&1 || ! command -v visudo >/dev/null 2>&1; then
    echo "== installing sudo (for the operator tests)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends sudo >/dev/null
fi

# can-utils and cantools read the candump logs balanced-log exports (tests/tests/candump_tools.rs).
if ! command -v log2long >/dev/null 2>&1; then
    echo "== installing can-utils (for the candump export test)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends can-utils >/dev/null
fi
if ! python3 -c "import cantools" >/dev/null 2>&1; then
    echo "== installing cantools (for the candump export test)"
    python3 -m pip install --quiet --disable-pip-version-check "cantools>=39"
fi

# mcap-ros2-support, the MCAP project's ROS 2 CDR decoder, reads the recordings back as a
# third party (tests/tests/mcap_ros2.rs).
if ! python3 -c "import mcap_ros2.decoder, zstandard" >/dev/null 2>&1; then
    echo "== installing mcap-ros2-support (for the recording interoperability test)"
    python3 -m pip install --quiet --disable-pip-version-check "mcap>=1.2" "mcap-ros2-support>=0.5" zstandard
fi

# openssl makes the test CA and certificates of the remote-view tests (deploy/tunnel/make-certs.sh).
if ! command -v openssl >/dev/null 2>&1; then
    echo "== installing openssl (for the remote-view tests)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends openssl >/dev/null
fi

# The ROS 2 tests: a private network namespace (unshare, nsenter: util-linux; ip: iproute2) and
# the third-party DDS peer (Cyclone DDS and rosbags from PyPI).
if ! command -v nsenter >/dev/null 2>&1 || ! command -v unshare >/dev/null 2>&1 || ! command -v ip >/dev/null 2>&1; then
    echo "== installing util-linux and iproute2 (for the ROS 2 tests)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends util-linux iproute2 >/dev/null
fi
bash deploy/ros/install-peers.sh

stage "cargo fmt --check"
cargo fmt --all -- --check

stage "cargo clippy"
cargo clippy --workspace --all-targets --release --locked -- -D warnings

stage "architecture (crate graph, workspace manifests, file sizes, cargo doc)"
bash deploy/check-architecture.sh

stage "cargo build (every binary: the end-to-end tests run other packages' programs)"
# cargo test builds only the binaries of the packages that have tests of their own.
cargo build --workspace --release --locked --bins

stage "Debian package and source install (deploy/package-test.sh)"
bash deploy/package-test.sh

stage "cargo test"
cargo test --workspace --release --locked

stage "vcan tests (SocketCAN; natively or in a throwaway VM)"
bash deploy/vcan/run-tests.sh

stage "the package under a real systemd (systemd as PID 1 in a throwaway VM, vcan can0)"
bash deploy/systemd-vm/package-test.sh
