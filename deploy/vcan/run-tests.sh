#!/usr/bin/env bash
# Runs the SocketCAN (vcan0) tests for real: the `drivers` crate's, the closed loop, and one
# controller per bus; and, as they need a kernel module this host may lack too, the gamepad
# teleoperation test (a virtual gamepad through /dev/uinput).
#
# Natively where the kernel has vcan (`modprobe vcan` works), otherwise inside a throwaway VM
# (virtme-ng + QEMU) that boots the distribution kernel and sees this file system read-only.
# Exits non-zero when a test fails AND when the tests could not run at all: no result, no
# "test result: ok" line, or zero tests run. A skip never looks green.
#
# Usage: deploy/vcan/run-tests.sh [--bench]
#   --bench   also run the vcan latency benchmark and the loop's latency harness over vcan0
#             (information only, no pass/fail)
# Environment:
#   CARGO_TARGET_DIR       build directory (default: <repo>/target)
#   BALANCED_VCAN_FORCE_VM=1  use the VM even if the host has vcan
#   BALANCED_VCAN_KVM=1    let the VM use KVM (default off: KVM hangs on some shared hosts)
#   BALANCED_VCAN_NO_INSTALL=1  never apt-get/pip install missing VM tooling
#   BALANCED_LATENCY_ARGS  balanced-latency's options with --bench (default "--seconds 10
#                          --monitors 0"), e.g. "--seconds 20 --rounds 2 --monitors 0
#                          --baseline DIR-OF-AN-OLDER-BUILD"
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$ROOT"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
WITH_BENCH=0
[[ "${1:-}" == "--bench" ]] && WITH_BENCH=1

say() { printf '[vcan] %s\n' "$*" >&2; }
die() { say "FAIL: $*"; exit 1; }

# Prints the executable of the given cargo artifact kind/name from --message-format=json.
executable_of() {
    python3 -c '
import json, sys
name = sys.argv[1]
for line in sys.stdin:
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") == "compiler-artifact" and m.get("target", {}).get("name") == name \
            and m.get("executable"):
        print(m["executable"])
' "$1"
}

say "building test binaries"
# The whole workspace, as deploy/test.sh builds it (same features, so nothing is rebuilt after
# it): the closed loop over vcan0 needs the daemon's and the simulator's binaries next to it.
ARTIFACTS="$(cargo test --release --workspace --no-run --message-format=json)"
TEST_BIN="$(executable_of vcan <<<"$ARTIFACTS")"
[[ -x "$TEST_BIN" ]] || die "could not find the vcan test executable"
E2E_BIN="$(executable_of vcan_closed_loop <<<"$ARTIFACTS")"
[[ -x "$E2E_BIN" ]] || die "could not find the vcan closed-loop test executable"
ONE_BIN="$(executable_of one_controller <<<"$ARTIFACTS")"
[[ -x "$ONE_BIN" ]] || die "could not find the one-controller test executable"
PAD_BIN="$(executable_of teleop_gamepad <<<"$ARTIFACTS")"
[[ -x "$PAD_BIN" ]] || die "could not find the gamepad teleop test executable"
BENCH_BIN=""
IO_BIN=""
LATENCY_BIN=""
if (( WITH_BENCH )); then
    BENCH_BIN="$(cargo bench -p drivers --bench vcan_latency --no-run --message-format=json \
        | executable_of vcan_latency)"
    [[ -x "$BENCH_BIN" ]] || die "could not find the vcan latency benchmark executable"
    IO_BIN="$(cargo bench -p drivers --bench period_io --no-run --message-format=json \
        | executable_of period_io)"
    [[ -x "$IO_BIN" ]] || die "could not find the period I/O benchmark executable"
    # The loop's harness needs cyclictest (from the host's file system, which the VM sees).
    if ! command -v cyclictest >/dev/null; then
        say "installing rt-tests (cyclictest)"
        export DEBIAN_FRONTEND=noninteractive
        apt-get install -y -qq rt-tests >/dev/null 2>&1 || {
            apt-get update -qq >/dev/null
            apt-get install -y -qq rt-tests >/dev/null
        }
    fi
    cargo build --release --locked -q -p daemon -p plant-sim -p monitor -p bench
    LATENCY_BIN="$CARGO_TARGET_DIR/release/balanced-latency"
fi

RES="$CARGO_TARGET_DIR/vcan-results"
rm -rf "$RES"
mkdir -p "$RES"

# The commands that run where vcan0 exists (host or guest). They record the test exit status
# in a file, because the VM's own exit status does not carry it.
cat > "$RES/guest.sh" <<GUEST
#!/bin/sh
RES="$RES"
if ! ip link show vcan0 >/dev/null 2>&1; then
    modprobe vcan || { echo "modprobe vcan failed" > "\$RES/setup.err"; exit 1; }
    ip link add dev vcan0 type vcan || { echo "ip link add failed" > "\$RES/setup.err"; exit 1; }
fi
ip link set up vcan0 || { echo "ip link set up failed" > "\$RES/setup.err"; exit 1; }
"$TEST_BIN" --ignored --test-threads=1 > "\$RES/test.log" 2>&1
echo \$? > "\$RES/status"
"$E2E_BIN" --ignored --test-threads=1 --nocapture > "\$RES/e2e.log" 2>&1
echo \$? > "\$RES/e2e.status"
"$ONE_BIN" --ignored --test-threads=1 --nocapture > "\$RES/one.log" 2>&1
echo \$? > "\$RES/one.status"
# The gamepad test's virtual gamepad: uinput makes it, evdev gives it a /dev/input node. A
# module that does not load leaves /dev/uinput missing, and the test fails saying so.
{ modprobe uinput; modprobe evdev; } > "\$RES/pad.log" 2>&1
"$PAD_BIN" --ignored --test-threads=1 --nocapture >> "\$RES/pad.log" 2>&1
echo \$? > "\$RES/pad.status"
if [ -n "$BENCH_BIN" ]; then
    "$BENCH_BIN" > "\$RES/bench.log" 2>&1 || echo "benchmark failed: \$?" >> "\$RES/bench.log"
    "$IO_BIN" >> "\$RES/bench.log" 2>&1 || echo "period I/O benchmark failed: \$?" >> "\$RES/bench.log"
    "$LATENCY_BIN" --can vcan0 ${BALANCED_LATENCY_ARGS:---seconds 10 --monitors 0} \
        > "\$RES/latency.log" 2>&1 || echo "latency harness failed: \$?" >> "\$RES/latency.log"
fi
exit 0
GUEST
chmod +x "$RES/guest.sh"

native_vcan() {
    [[ "${BALANCED_VCAN_FORCE_VM:-0}" == 1 ]] && return 1
    ip link show vcan0 >/dev/null 2>&1 && return 0
    modprobe vcan >/dev/null 2>&1
}

if native_vcan; then
    say "host kernel has vcan: running natively"
    sh "$RES/guest.sh"
else
    say "host kernel has no vcan: running inside a throwaway VM"
    KERNEL="$(ls -1 /boot/vmlinuz-*-amd64 2>/dev/null | sort -V | tail -n1 || true)"
    if [[ -z "$KERNEL" ]] || ! command -v qemu-system-x86_64 >/dev/null || ! command -v vng >/dev/null \
            || ! command -v busybox >/dev/null; then
        [[ "${BALANCED_VCAN_NO_INSTALL:-0}" == 1 ]] && die "VM tooling missing and installs disabled"
        [[ "$(id -u)" == 0 ]] || die "VM tooling missing (qemu-system-x86, linux-image-amd64, busybox-static, virtme-ng); run as root to install"
        say "installing VM tooling"
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -q >/dev/null
        apt-get install -y -q qemu-system-x86 linux-image-amd64 busybox-static >/dev/null
        command -v vng >/dev/null || pip install -q virtme-ng
        KERNEL="$(ls -1 /boot/vmlinuz-*-amd64 | sort -V | tail -n1)"
    fi
    KVM_OPT=(--disable-kvm)
    [[ "${BALANCED_VCAN_KVM:-0}" == 1 ]] && KVM_OPT=()
    say "booting $KERNEL (emulated CPU: slow, no timing assertions)"
    # The VM's own status is not trusted; the status file decides.
    # The VM's console goes to a file: QEMU reopens its standard output and would truncate a
    # log the caller is writing.
    vng "${KVM_OPT[@]}" --memory 2G --cpus 2 -r "$KERNEL" --rwdir "$RES" \
        --exec "sh $RES/guest.sh" </dev/null >"$RES/vm.log" 2>&1 || {
        say "vng exited with $?; its last lines:"
        tail -n 20 "$RES/vm.log" >&2
    }
fi

[[ -f "$RES/setup.err" ]] && die "vcan setup failed: $(cat "$RES/setup.err")"
[[ -f "$RES/test.log" ]] || die "the tests did not run (no test log)"
tail -n 25 "$RES/test.log"
[[ -f "$RES/bench.log" ]] && { say "vcan latency (information only):"; cat "$RES/bench.log"; }
[[ -f "$RES/latency.log" ]] && { say "the loop over vcan0 (information only):"; grep -v '^  ' "$RES/latency.log"; }
[[ -f "$RES/status" ]] || die "the tests did not finish (no status file)"
STATUS="$(cat "$RES/status")"
[[ "$STATUS" == 0 ]] || die "vcan tests failed (exit status $STATUS)"
grep -q '^test result: ok\.' "$RES/test.log" || die "no 'test result: ok' line"
PASSED="$(sed -n 's/^test result: ok\. \([0-9]*\) passed.*/\1/p' "$RES/test.log" | tail -n1)"
[[ "${PASSED:-0}" -gt 0 ]] || die "zero tests ran"
say "OK: $PASSED vcan tests passed"

# One end-to-end test executable's result: it ran, finished and passed its one test.
check_e2e() { # <file stem> <what>
    [[ -f "$RES/$1.log" ]] || die "$2 did not run (no log)"
    say "$2:"
    tail -n 25 "$RES/$1.log"
    [[ -f "$RES/$1.status" ]] || die "$2 did not finish (no status file)"
    [[ "$(cat "$RES/$1.status")" == 0 ]] || die "$2 failed"
    grep -q '^test result: ok\. 1 passed' "$RES/$1.log" || die "$2 did not pass"
    say "OK: $2 passed"
}
check_e2e e2e "closed loop over vcan0"
check_e2e one "one controller per bus over vcan0"
check_e2e pad "gamepad teleoperation through /dev/uinput"
