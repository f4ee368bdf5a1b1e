#!/usr/bin/env bash
# The packaging, really exercised (docs/install.md): builds the .deb from the built binaries
# (deploy/package.sh --no-build), checks what it holds (every program, unit, manual page and
# completion; the conffiles; the sudoers drop-in's 0440; maintainer scripts that start nothing),
# runs lintian on it and systemd-analyze verify on its units, then a source install into a
# scratch root (deploy/install.sh --root) and its uninstall, which must leave no file behind.
# Run by deploy/test.sh after the build; prints "N passed, N failed" and exits 1 on a failure.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
cd "$repo"

if ! command -v lintian >/dev/null 2>&1; then
    echo "== installing lintian"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -q >/dev/null
    apt-get install -y -q --no-install-recommends lintian >/dev/null
fi

passed=0 failed=0
check() { # DESCRIPTION COMMAND...: one named check
    local what=$1
    shift
    if out=$("$@" 2>&1); then
        passed=$((passed + 1))
    else
        failed=$((failed + 1))
        echo "FAILED: $what"
        [ -z "$out" ] || sed 's/^/    /' <<<"$out"
    fi
}
has() { grep -qxF -- "$1" <<<"$2" || { echo "missing: $1"; return 1; }; }
scratch=$(mktemp -d /tmp/balanced-package-test.XXXXXX)
trap 'rm -rf "$scratch"' EXIT

start=$(date +%s)
deb=$(deploy/package.sh --no-build | tail -n 1)
echo "== $deb ($(du -k "$deb" | cut -f1) KiB, built in $(($(date +%s) - start)) s)"

programs=(balanced balanced-monitor balanced-log balanced-replay balanced-identify balanced-tunnel balanced-sim balanced-ros)
listing=$(dpkg-deb -c "$deb")
files=$(awk '{print $6}' <<<"$listing" | sed 's#^\./#/#')
expect=()
for p in "${programs[@]}"; do
    expect+=("/usr/bin/$p" "/usr/share/man/man1/$p.1.gz" "/usr/share/bash-completion/completions/$p"
        "/usr/share/zsh/vendor-completions/_$p" "/usr/share/fish/vendor_completions.d/$p.fish")
done
expect+=(/usr/lib/systemd/system/balanced.service /usr/lib/systemd/system/balanced-tunnel.service
    /usr/lib/systemd/system/balanced-ros.service /usr/share/doc/balanced/ros2.md
    /usr/lib/sysusers.d/balanced.conf /usr/lib/tmpfiles.d/balanced.conf
    /usr/lib/udev/rules.d/60-balanced-cpu-dma-latency.rules /usr/lib/udev/rules.d/61-balanced-gamepad.rules
    /usr/share/man/man1/balanced-monitor-command.1.gz
    /usr/share/balanced/can/balanced.dbc /usr/share/doc/balanced/examples/network/80-can0.network
    /usr/share/doc/balanced/realtime.md /usr/share/doc/balanced/remote.md /usr/share/doc/balanced/copyright)
conffiles_expected="/etc/balanced/balanced.toml
/etc/balanced/iceoryx2.toml
/etc/balanced/robot.toml
/etc/balanced/ros-zenoh.json5
/etc/balanced/ros.toml
/etc/balanced/tunnel/robot.json5
/etc/sudoers.d/balanced-operators"
check_files() { local f; for f in "${expect[@]}"; do has "$f" "$files" || return 1; done; }
check "the package holds every program, unit, manual page and completion" check_files
check "the sudoers drop-in is root's, mode 0440" \
    grep -qE '^-r--r----- (root/root|0/0) .* \./etc/sudoers\.d/balanced-operators$' <<<"$listing"

dpkg-deb -e "$deb" "$scratch/control"
check "the conffiles are /etc/balanced's and the sudoers drop-in" \
    diff <(LC_ALL=C sort "$scratch/control/conffiles") <(LC_ALL=C sort <<<"$conffiles_expected")
check "Depends names the C library (\$auto)" grep -qE '^Depends:.*libc6' "$scratch/control/control"
never_start() {
    ! grep -nE '(systemctl|deb-systemd-invoke) +(--[a-z-]+ +)*(enable|start|restart|try-restart|reload-or-restart)|deb-systemd-helper|#DEBHELPER#' \
        "$scratch"/control/{postinst,prerm,postrm}
}
check "no maintainer script enables, starts or restarts a service" never_start
check "prerm stops the services (on remove)" \
    grep -qE '^ +deb-systemd-invoke stop balanced-ros.service balanced-tunnel.service balanced.service' "$scratch/control/prerm"

check "lintian finds no error" lintian --fail-on error "$deb"

dpkg-deb -x "$deb" "$scratch/root"
verify_units() {
    local dir="$scratch/units" unit out
    mkdir -p "$dir"
    for unit in balanced.service balanced-tunnel.service balanced-ros.service; do
        # verify insists that ExecStart's program exists: the packaged one, at its extracted path.
        sed "s#/usr/bin/#$scratch/root/usr/bin/#g" "$scratch/root/usr/lib/systemd/system/$unit" >"$dir/$unit"
    done
    out=$(systemd-analyze verify "$dir"/*.service 2>&1) || { echo "$out"; return 1; }
    if grep -E "balanced(-tunnel|-ros)?\.service|$dir" <<<"$out"; then return 1; fi
}
check "systemd-analyze verify accepts the packaged units" verify_units
check "the packaged units start /usr/bin's programs" \
    grep -qx 'ExecStart=/usr/bin/balanced run --config /etc/balanced/balanced.toml --bus can:can0' \
    "$scratch/root/usr/lib/systemd/system/balanced.service"

# The source install: the same files under its PREFIX, paths rewritten, and gone again.
sysroot="$scratch/sysroot"
check "install.sh --dry-run writes nothing" bash -c \
    "deploy/install.sh --no-build --dry-run --root '$sysroot' >'$scratch/dry.txt' && [ ! -e '$sysroot' ] &&
     grep -q '/etc/systemd/system/balanced.service' '$scratch/dry.txt'"
check "install.sh installs into a root" deploy/install.sh --no-build --root "$sysroot"
check "the installed unit starts PREFIX/bin's balanced" \
    grep -qx 'ExecStart=/usr/local/bin/balanced run --config /etc/balanced/balanced.toml --bus can:can0' \
    "$sysroot/etc/systemd/system/balanced.service"
check "the installed sudoers drop-in names PREFIX/bin and passes visudo" bash -c \
    "grep -q '/usr/local/bin/balanced-monitor' '$sysroot/etc/sudoers.d/balanced-operators' &&
     [ \"\$(stat -c %a '$sysroot/etc/sudoers.d/balanced-operators')\" = 440 ] &&
     visudo -cf '$sysroot/etc/sudoers.d/balanced-operators'"
same_count() { # as many files as the package's, less its copyright, changelog and lintian overrides
    local installed packaged
    installed=$(find "$sysroot" -type f | wc -l)
    packaged=$(find "$scratch/root" -type f ! -path '*/usr/share/doc/balanced/copyright' ! -path '*/changelog.Debian.gz' ! -path '*/lintian/*' | wc -l)
    [ "$installed" -eq "$packaged" ] || { echo "installed $installed files, the package has $packaged"; return 1; }
}
check "install.sh installs the package's files" same_count
check "a second install changes nothing" bash -c \
    "deploy/install.sh --no-build --root '$sysroot' | grep -c '^+ install' | grep -qx 0"
check "install.sh --uninstall leaves no file" bash -c \
    "deploy/install.sh --uninstall --root '$sysroot' >/dev/null && [ -z \"\$(find '$sysroot' -type f)\" ]"

echo "package test: $(($(date +%s) - start)) s"
echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
