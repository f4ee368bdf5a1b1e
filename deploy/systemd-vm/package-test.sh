#!/usr/bin/env bash
# The Debian package under a real systemd: builds the .deb (deploy/package.sh --no-build: the
# release binaries must be built) or takes one, boots the systemd VM (run.sh) with it, vcan can0
# and the simulator, and runs guest-package.sh there: install, start, real time, operators,
# upgrade, watchdog, stop, restart limits, bad input, tunnel, remove and purge. Each check
# prints PASS or FAIL; any FAIL, or a VM that does not run, fails this script.
#
# Usage: deploy/systemd-vm/package-test.sh [--deb FILE] [--only REGEX]
#   --deb FILE    test this package instead of building one
#   --only REGEX  run only the checks whose names match (debugging: a partial run fails)
# Environment: as run.sh (CARGO_TARGET_DIR, SYSTEMD_VM_RESULTS, ...).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
say() { printf '[package-test] %s\n' "$*" >&2; }
die() { say "FAIL: $*"; exit 1; }

DEB=""
ONLY=()
while (( $# )); do
    case "$1" in
        --deb) DEB="$(realpath "$2")"; shift 2 ;;
        --only) ONLY=("$2"); shift 2 ;;
        *) die "usage: $0 [--deb FILE] [--only REGEX]" ;;
    esac
done
if [[ -z "$DEB" ]]; then
    [[ -x "$ROOT/deploy/package.sh" ]] \
        || die "deploy/package.sh is missing: there is no package to test (or pass --deb FILE)"
    DEB="$("$ROOT/deploy/package.sh" --no-build | tail -n 1)"
fi
[[ -f "$DEB" ]] || die "no package at '$DEB'"
say "package: $DEB"

FILES="$CARGO_TARGET_DIR/systemd-vm/package-files"
rm -rf "$FILES"
mkdir -p "$FILES/config"
cp "$DEB" "$FILES/balanced.deb"
# The upgrade: the same package with a bumped version and a changed shipped balanced.toml (the
# guest keeps its own edit). Built here, uncompressed: (de)compressing under emulation is slow.
rm -rf "$FILES/up"
dpkg-deb -R "$DEB" "$FILES/up"
sed -i 's/^Version: \(.*\)/Version: \1+vmtest1/' "$FILES/up/DEBIAN/control"
[[ -f "$FILES/up/etc/balanced/balanced.toml" ]] || die "the package ships no /etc/balanced/balanced.toml"
echo "# changed by the upgrade" >> "$FILES/up/etc/balanced/balanced.toml"
dpkg-deb -Znone --root-owner-group --build "$FILES/up" "$FILES/balanced-upgrade.deb" >/dev/null
rm -rf "$FILES/up"
# The simulator's configuration and the tunnel's templates, which the robot's package need not
# ship.
cp "$ROOT"/deploy/config/*.toml "$FILES/config/"
cp "$ROOT"/deploy/tunnel/make-certs.sh "$ROOT"/deploy/tunnel/robot.json5 "$ROOT"/deploy/tunnel/viewer.json5 "$FILES/"

export SYSTEMD_VM_RESULTS="${SYSTEMD_VM_RESULTS:-$CARGO_TARGET_DIR/systemd-vm/package-results}"
S0=$SECONDS
rc=0
"$ROOT/deploy/systemd-vm/run.sh" --files "$FILES" --timeout 840 "$ROOT/deploy/systemd-vm/guest-package.sh" "${ONLY[@]}" || rc=$?
OUT="$SYSTEMD_VM_RESULTS/out"
[[ -f "$OUT/guest.log" ]] && grep -E '^(PASS|FAIL) |passed, ' "$OUT/guest.log" >&2
say "figures:"
[[ -f "$SYSTEMD_VM_RESULTS/timings.txt" ]] && sed 's/^/  /' "$SYSTEMD_VM_RESULTS/timings.txt" >&2
[[ -f "$OUT/figures.txt" ]] && sed 's/^/  /' "$OUT/figures.txt" >&2
# From QEMU's start: the host's boot time to the guest script's start, plus the guest's time
# from there to Running (both on the guest's uptime clock).
if [[ -f "$OUT/figures.txt" && -f "$OUT/started-uptime" && -f "$SYSTEMD_VM_RESULTS/timings.txt" ]]; then
    boot="$(sed -n 's/^boot to multi-user.target (host clock): \([0-9.]*\) s/\1/p' "$SYSTEMD_VM_RESULTS/timings.txt")"
    up_run="$(sed -n 's/^guest uptime when Running: \([0-9.]*\) s/\1/p' "$OUT/figures.txt")"
    up_start="$(cat "$OUT/started-uptime")"
    [[ -n "$boot" && -n "$up_run" ]] && say "  QEMU start -> Running: $(awk -v b="$boot" -v r="$up_run" -v s="$up_start" 'BEGIN { printf "%.1f", b + r - s }') s"
fi
say "whole test: $((SECONDS - S0)) s"
(( rc == 0 )) || die "the package test failed (run.sh exit $rc; guest log: $OUT/guest.log)"
say "OK"
