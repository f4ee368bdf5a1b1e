#!/usr/bin/env bash
# Boots a throwaway Debian bookworm VM with systemd as PID 1 and runs one guest script in it.
#
# The image (a raw ext4 file system built by mmdebstrap + mke2fs, with its own Debian kernel,
# initrd and modules) is built once and cached; the VM boots it with QEMU under software
# emulation (TCG), writes go to a throwaway overlay (snapshot=on), so every run starts from the
# same image. Once multi-user.target is reached, the guest unit vm-run.service runs the guest
# script, stores its output and exit status in the results directory on the host (9p), and
# powers the VM off.
#
# Exits non-zero when the VM did not boot to multi-user.target, the guest script did not run or
# did not finish, or it exited non-zero. A skip never looks green.
#
# Usage: deploy/systemd-vm/run.sh [--files DIR] [--timeout SEC] GUEST_SCRIPT [ARG...]
#   GUEST_SCRIPT  run as root by bash inside the guest, from /vm/in; ARGs are passed to it
#   --files DIR   host directory seen read-only in the guest at /vm/files (e.g. a .deb to install)
#   --timeout SEC whole VM run, boot included (default 900); past it the VM is killed: failure
# In the guest the script sees VM_FILES=/vm/files and VM_OUT=/vm/out (files it writes there
# show up in RESULTS/out/ on the host).
# Environment:
#   CARGO_TARGET_DIR        cache root (default: <repo>/target); cache in $CARGO_TARGET_DIR/systemd-vm
#   SYSTEMD_VM_RESULTS      results directory (default: $CARGO_TARGET_DIR/systemd-vm/results)
#   SYSTEMD_VM_REBUILD=1    rebuild the image even if the cached one is current
#   SYSTEMD_VM_NO_INSTALL=1 never apt-get install missing host tooling
#   SYSTEMD_VM_KVM=1        use KVM (default off: /dev/kvm hangs on some shared hosts)
#   SYSTEMD_VM_APPEND       more kernel command line (e.g. systemd.log_level=debug)
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
CACHE="$CARGO_TARGET_DIR/systemd-vm"
RES="${SYSTEMD_VM_RESULTS:-$CACHE/results}"

say() { printf '[systemd-vm] %s\n' "$*" >&2; }
die() { say "FAIL: $*"; exit 1; }
now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

FILES_DIR=""
TIMEOUT=900
while (( $# )); do
    case "$1" in
        --files) FILES_DIR="$(cd "$2" && pwd)"; shift 2 ;;
        --timeout) TIMEOUT="$2"; shift 2 ;;
        -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        --) shift; break ;;
        -*) die "unknown option $1" ;;
        *) break ;;
    esac
done
(( $# >= 1 )) || die "usage: $0 [--files DIR] [--timeout SEC] GUEST_SCRIPT [ARG...]"
GUEST_SCRIPT="$1"
shift
[[ -f "$GUEST_SCRIPT" ]] || die "no guest script $GUEST_SCRIPT"

T_START="$(now)"

# ---------------------------------------------------------------------------------------------
# The image recipe. Any change to what follows up to "end of the image recipe" (packages, masked
# units, guest files) changes the image's key, and the next run rebuilds the image.
SUITE=bookworm
PACKAGES=(
    systemd systemd-sysv udev dbus kmod iproute2 can-utils sudo procps openssl
    linux-image-amd64
)
# Units that cost boot time and do nothing for a test VM.
MASKED=(
    apt-daily.timer apt-daily-upgrade.timer dpkg-db-backup.timer e2scrub_all.timer
    e2scrub_reap.service fstrim.timer systemd-tmpfiles-clean.timer man-db.timer
    systemd-timesyncd.service getty@tty1.service serial-getty@ttyS0.service
    console-getty.service getty.target systemd-firstboot.service
    systemd-networkd-wait-online.service systemd-pstore.service
    systemd-journal-catalog-update.service systemd-update-utmp.service
    systemd-update-utmp-runlevel.service systemd-logind.service
    modprobe@dm_mod.service modprobe@loop.service modprobe@fuse.service modprobe@drm.service
    modprobe@efi_pstore.service dev-hugepages.mount sys-kernel-debug.mount
    sys-kernel-tracing.mount sys-kernel-config.mount sys-fs-fuse-connections.mount
)
# Kernel modules left out of the image (graphics, sound, radio, media...): smaller image, faster
# build, and fewer modules for udev to load at boot (slow under emulation). CAN (net/can,
# drivers/net/can), 9p, virtio, ext4 and the generic crypto they use stay.
MODULE_EXCLUDES=(
    drivers/gpu drivers/media drivers/net/wireless drivers/infiniband drivers/staging
    drivers/bluetooth drivers/iio drivers/input/touchscreen drivers/isdn drivers/hid
    drivers/scsi drivers/ata drivers/usb sound net/wireless net/mac80211 net/bluetooth
    drivers/watchdog drivers/i2c drivers/mfd drivers/input/misc drivers/edac drivers/hwmon
    drivers/platform drivers/cpufreq drivers/thermal drivers/gpio drivers/char/ipmi
    drivers/char/tpm arch/x86/crypto
)

# Writes the guest-side configuration into the root file system $1.
write_guest_files() {
    local r="$1"
    echo balanced-vm > "$r/etc/hostname"
    printf '127.0.0.1 localhost\n127.0.1.1 balanced-vm\n::1 localhost ip6-localhost\n' > "$r/etc/hosts"
    # A fixed machine id: with an empty one every boot would be a "first boot" (presets applied).
    echo 0b0a1a9ced0000000000000000000001 > "$r/etc/machine-id"
    mkdir -p "$r/vm/in" "$r/vm/out" "$r/vm/files"
    cat > "$r/etc/fstab" <<'EOF'
/dev/vda   /         ext4  rw,noatime,errors=remount-ro                         0 1
vmin       /vm/in    9p    trans=virtio,version=9p2000.L,msize=262144,ro,nofail  0 0
vmfiles    /vm/files 9p    trans=virtio,version=9p2000.L,msize=262144,ro,nofail  0 0
vmout      /vm/out   9p    trans=virtio,version=9p2000.L,msize=262144,rw        0 0
EOF
    # can0 as a virtual CAN interface, up, before anything that waits for its device unit.
    cat > "$r/etc/systemd/system/vcan-can0.service" <<'EOF'
[Unit]
Description=Virtual CAN interface can0 (test VM)
DefaultDependencies=no
After=systemd-modules-load.service systemd-udevd.service
Before=network-pre.target multi-user.target
Wants=network-pre.target

[Service]
Type=oneshot
RemainAfterExit=yes
ExecStart=/sbin/modprobe vcan
ExecStart=/bin/sh -c 'ip link show can0 >/dev/null 2>&1 || ip link add dev can0 type vcan'
ExecStart=/sbin/ip link set can0 up

[Install]
WantedBy=multi-user.target
EOF
    # Runs the guest script once multi-user.target is reached (Type=exec, so that the system
    # counts as "running" while the script runs), then powers off.
    cat > "$r/etc/systemd/system/vm-run.service" <<'EOF'
[Unit]
Description=Run the test VM's guest script and power off
After=multi-user.target
RequiresMountsFor=/vm/in /vm/out

[Service]
Type=exec
ExecStart=/usr/local/sbin/vm-run
StandardOutput=journal+console
StandardError=journal+console
TimeoutStartSec=infinity

[Install]
WantedBy=multi-user.target
EOF
    cat > "$r/usr/local/sbin/vm-run" <<'EOF'
#!/bin/bash
# Guest side of deploy/systemd-vm/run.sh. The host reads /vm/out: started, status, guest.log.
set -u
OUT=/vm/out
echo "vm-run: multi-user.target reached; system $(systemctl is-system-running --wait 2>&1)" \
    | tee "$OUT/system-state"
date +%s.%N > "$OUT/started"
uname -r > "$OUT/kernel"
ARGS=()
[ -f /vm/in/args ] && mapfile -d '' ARGS < /vm/in/args
echo "vm-run: running the guest script"
( cd /vm/in && VM_FILES=/vm/files VM_OUT=$OUT bash /vm/in/guest.sh "${ARGS[@]}" ) 2>&1 \
    | tee "$OUT/guest.log"
rc=${PIPESTATUS[0]}
echo "vm-run: guest script exited with $rc"
systemctl --failed --no-legend --no-pager > "$OUT/failed-units.txt" 2>&1
# After the guest script: systemd-analyze takes seconds under emulation.
{ systemd-analyze time; echo; systemd-analyze critical-chain --no-pager; echo;
  systemd-analyze blame --no-pager | head -n 25; } > "$OUT/systemd-analyze.txt" 2>&1
journalctl -b --no-pager -o short-monotonic > "$OUT/journal.txt" 2>&1
echo "$rc" > "$OUT/status.tmp" && mv "$OUT/status.tmp" "$OUT/status"
sync
systemctl poweroff --no-block
EOF
    chmod 0755 "$r/usr/local/sbin/vm-run"
    # A boot that ends in emergency or rescue mode would wait for a root password on the console
    # forever: print what failed and power off instead (the host then reports "did not boot").
    local u
    for u in emergency rescue; do
        mkdir -p "$r/etc/systemd/system/$u.service.d"
        cat > "$r/etc/systemd/system/$u.service.d/vm.conf" <<'EOF'
[Service]
ExecStart=
ExecStart=/bin/sh -c 'echo "vm: boot failed, entered %N"; systemctl --failed --no-pager; journalctl -b -p warning --no-pager | tail -n 60; systemctl poweroff --force'
Environment=SYSTEMD_COLORS=0
StandardInput=null
StandardOutput=tty
TTYPath=/dev/console
EOF
    done
    mkdir -p "$r/etc/systemd/journald.conf.d"
    printf '[Journal]\nStorage=volatile\n' > "$r/etc/systemd/journald.conf.d/vm.conf"
}

# The initrd needs just what mounts the root file system (virtio disk, ext4).
write_initramfs_config() {
    local r="$1"
    mkdir -p "$r/etc/initramfs-tools/conf.d" "$r/etc/initramfs-tools/hooks"
    printf 'MODULES=list\nCOMPRESS=zstd\n' > "$r/etc/initramfs-tools/conf.d/vm.conf"
    cat > "$r/etc/initramfs-tools/hooks/vm-modules" <<'EOF'
#!/bin/sh
case "$1" in prereqs) exit 0 ;; esac
. /usr/share/initramfs-tools/hook-functions
manual_add_modules virtio_pci virtio_blk ext4
EOF
    chmod 0755 "$r/etc/initramfs-tools/hooks/vm-modules"
}
# end of the image recipe
# ---------------------------------------------------------------------------------------------

KEY="$( { echo "$SUITE"; printf '%s\n' "${PACKAGES[@]}" "${MASKED[@]}" "${MODULE_EXCLUDES[@]}";
          declare -f write_guest_files write_initramfs_config; } | sha256sum | cut -c1-16)"
IMAGE="$CACHE/image-$KEY"

# --- host tooling ----------------------------------------------------------------------------
ensure_tools() {
    local missing=()
    command -v mmdebstrap >/dev/null || missing+=(mmdebstrap)
    command -v qemu-system-x86_64 >/dev/null || missing+=(qemu-system-x86)
    command -v mke2fs >/dev/null || missing+=(e2fsprogs)
    (( ${#missing[@]} )) || return 0
    [[ "${SYSTEMD_VM_NO_INSTALL:-0}" == 1 ]] && die "missing host tooling (${missing[*]}), installs disabled"
    [[ "$(id -u)" == 0 ]] || die "missing host tooling (${missing[*]}); run as root to install"
    say "installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    nice -n 10 apt-get update -q >/dev/null
    local extra=()
    # A newer qemu-utils (e.g. a backport) Breaks the distribution's qemu-system-common: take
    # the distribution's qemu-utils along with it.
    if [[ " ${missing[*]} " == *" qemu-system-x86 "* ]] \
            && ! apt-get install -s -q qemu-system-x86 >/dev/null 2>&1; then
        local codename
        codename="$(. /etc/os-release && echo "$VERSION_CODENAME")"
        say "qemu-system-x86 conflicts with the installed qemu-utils: installing qemu-utils/$codename with it"
        extra=(--allow-downgrades "qemu-utils/$codename")
    fi
    nice -n 10 apt-get install -y -q --no-install-recommends "${extra[@]}" "${missing[@]}" >/dev/null
}

# --- the image -------------------------------------------------------------------------------
build_image() {
    local tmp="$CACHE/build.$$"
    rm -rf "$tmp"
    mkdir -p "$tmp"
    trap 'rm -rf "$tmp"' EXIT
    local rootfs="$tmp/rootfs"
    write_initramfs_config "$tmp/pre"
    local mirror=()
    # The host's own Debian sources (deb822), if any; mmdebstrap's default otherwise.
    [[ -f /etc/apt/sources.list.d/debian.sources ]] && mirror=(/etc/apt/sources.list.d/debian.sources)
    local excl=() d
    for d in "${MODULE_EXCLUDES[@]}"; do excl+=(--dpkgopt="path-exclude=/lib/modules/*/kernel/$d/*"); done
    local inc
    inc="$(IFS=,; echo "${PACKAGES[*]}")"
    say "building the image with mmdebstrap ($SUITE, $inc)"
    nice -n 10 mmdebstrap --variant=minbase --mode=root --include="$inc" \
        --aptopt='Acquire::Retries "3"' \
        --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-include=/usr/share/doc/*/copyright' \
        --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/locale/*' \
        "${excl[@]}" \
        --essential-hook="cp -a '$tmp/pre/etc/initramfs-tools' \"\$1/etc/\"" \
        --customize-hook='chroot "$1" systemctl set-default multi-user.target' \
        "$SUITE" "$rootfs" "${mirror[@]}" >"$tmp/mmdebstrap.log" 2>&1 \
        || { tail -n 30 "$tmp/mmdebstrap.log" >&2; die "mmdebstrap failed"; }
    write_guest_files "$rootfs"
    chroot "$rootfs" systemctl enable vcan-can0.service vm-run.service >/dev/null 2>&1
    chroot "$rootfs" systemctl mask "${MASKED[@]}" >/dev/null 2>&1
    local vmlinuz initrd
    vmlinuz="$(ls -1 "$rootfs"/boot/vmlinuz-* | sort -V | tail -n1)"
    initrd="$(ls -1 "$rootfs"/boot/initrd.img-* | sort -V | tail -n1)"
    [[ -f "$vmlinuz" && -f "$initrd" ]] || die "no kernel or initrd in the image"
    cp "$vmlinuz" "$tmp/vmlinuz"
    cp "$initrd" "$tmp/initrd.img"
    basename "$vmlinuz" | sed 's/^vmlinuz-//' > "$tmp/kernel-version"
    # Room for what a test installs; the file is sparse, and the VM's writes go to an overlay.
    local mib
    mib=$(( $(du -sm "$rootfs" | cut -f1) + 1024 ))
    nice -n 10 mke2fs -q -t ext4 -L balanced-vm -d "$rootfs" "$tmp/root.img" "${mib}M"
    rm -rf "$rootfs"
    mv "$tmp/mmdebstrap.log" "$tmp/build.log"
    rm -rf "$tmp/pre"
    # Only the current image is kept.
    find "$CACHE" -maxdepth 1 -name 'image-*' -exec rm -rf {} +
    mv "$tmp" "$IMAGE"
    trap - EXIT
}

ensure_tools
mkdir -p "$CACHE"
# One build at a time per cache (a second run waits for the first one's build).
exec 9>"$CACHE/lock"
flock 9
T_BUILD0="$(now)"
if [[ "${SYSTEMD_VM_REBUILD:-0}" == 1 || ! -f "$IMAGE/root.img" ]]; then
    [[ "$(id -u)" == 0 ]] || die "building the image needs root"
    build_image
    BUILD_KIND=cold
else
    BUILD_KIND=cached
fi
T_BUILD1="$(now)"
flock -u 9
say "image $IMAGE ($BUILD_KIND, $(elapsed "$T_BUILD0" "$T_BUILD1") s), kernel $(cat "$IMAGE/kernel-version")"

# --- the run ---------------------------------------------------------------------------------
rm -rf "$RES"
mkdir -p "$RES/in" "$RES/out"
cp "$GUEST_SCRIPT" "$RES/in/guest.sh"
(( $# )) && printf '%s\0' "$@" > "$RES/in/args"
if [[ -z "$FILES_DIR" ]]; then
    FILES_DIR="$RES/files"
    mkdir -p "$FILES_DIR"
fi

ACCEL=(-accel tcg,thread=multi -cpu max)
[[ "${SYSTEMD_VM_KVM:-0}" == 1 ]] && ACCEL=(-accel kvm -cpu host)
QEMU=(
    qemu-system-x86_64 "${ACCEL[@]}" -machine pc -smp 2 -m 2G
    -nodefaults -no-user-config -display none -no-reboot -nic none
    -kernel "$IMAGE/vmlinuz" -initrd "$IMAGE/initrd.img"
    -append "root=/dev/vda rw console=ttyS0 panic=-1 quiet mitigations=off systemd.show_status=auto ${SYSTEMD_VM_APPEND:-}"
    -drive "file=$IMAGE/root.img,format=raw,if=virtio,snapshot=on,cache=unsafe"
    -device virtio-rng-pci
    -virtfs "local,path=$RES/in,mount_tag=vmin,security_model=none,readonly=on,id=vmin"
    -virtfs "local,path=$FILES_DIR,mount_tag=vmfiles,security_model=none,readonly=on,id=vmfiles"
    -virtfs "local,path=$RES/out,mount_tag=vmout,security_model=none,id=vmout"
    -serial "file:$RES/console.log"
)
say "booting (2 vCPUs, 2 GiB, ${ACCEL[1]}); console: $RES/console.log"
T_BOOT0="$(now)"
S_BOOT0=$SECONDS
nice -n 10 "${QEMU[@]}" </dev/null >"$RES/qemu.log" 2>&1 &
QPID=$!
trap 'kill "$QPID" 2>/dev/null || true' EXIT
T_UP=""
TIMED_OUT=0
while kill -0 "$QPID" 2>/dev/null; do
    [[ -z "$T_UP" && -f "$RES/out/started" ]] && { T_UP="$(now)"; say "multi-user.target reached after $(elapsed "$T_BOOT0" "$T_UP") s"; }
    if (( SECONDS - S_BOOT0 > TIMEOUT )); then
        TIMED_OUT=1
        kill "$QPID" 2>/dev/null || true
        break
    fi
    sleep 0.5
done
QRC=0
wait "$QPID" || QRC=$?
trap - EXIT
T_END="$(now)"
[[ -z "$T_UP" && -f "$RES/out/started" ]] && T_UP="$T_END"

{
    echo "image: $BUILD_KIND $(elapsed "$T_BUILD0" "$T_BUILD1") s"
    [[ -n "$T_UP" ]] && echo "boot to multi-user.target (host clock): $(elapsed "$T_BOOT0" "$T_UP") s"
    echo "VM run (boot, guest script, power-off): $(elapsed "$T_BOOT0" "$T_END") s"
    echo "whole run: $(elapsed "$T_START" "$T_END") s"
} > "$RES/timings.txt"
cat "$RES/timings.txt" >&2
[[ -s "$RES/out/systemd-analyze.txt" ]] && head -n 1 "$RES/out/systemd-analyze.txt" >&2

show_console() { say "last console lines:"; tail -n 40 "$RES/console.log" >&2 || true; }
(( TIMED_OUT )) && { show_console; die "timed out after $TIMEOUT s"; }
(( QRC == 0 )) || { cat "$RES/qemu.log" >&2; show_console; die "qemu exited with $QRC"; }
[[ -f "$RES/out/started" ]] || { show_console; die "the VM did not boot to multi-user.target"; }
[[ -f "$RES/out/status" ]] || { show_console; die "the guest script did not run or did not finish"; }
STATUS="$(cat "$RES/out/status")"
[[ -s "$RES/out/failed-units.txt" ]] && { say "failed units in the guest:"; cat "$RES/out/failed-units.txt" >&2; }
[[ "$STATUS" == 0 ]] || { say "guest script output (last lines):"; tail -n 30 "$RES/out/guest.log" >&2; die "the guest script exited with $STATUS"; }
say "OK: the guest script passed (output: $RES/out/guest.log)"
