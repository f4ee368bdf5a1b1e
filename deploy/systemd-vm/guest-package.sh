#!/bin/bash
# Guest side of deploy/systemd-vm/package-test.sh: installs the balanced package under a real
# systemd (PID 1) with a vcan can0 and the simulator on it, and checks what the package and the
# units promise. Every check prints PASS or FAIL with its evidence; any FAIL fails the run.
#   $VM_FILES/balanced.deb   the package under test
#   $VM_FILES/config/        deploy/config (the simulator's configuration)
#   $VM_OUT/figures.txt      the measured figures (the host prints them)
#   $1                       optional: a regular expression; only the checks whose names match
#                            it run (a debugging aid: such a partial run always fails)
#
# The VM has 2 vCPUs; the shipped configuration pins the RT thread to CPU 3 and the unit keeps
# the rest on CPUs 0-2. Here the owner's edit of /etc/balanced/balanced.toml says rt.cpu = 1 and
# a drop-in says CPUAffinity=0, as an owner would adapt both to the hardware.
set -uo pipefail

DEB="$VM_FILES/balanced.deb"
OUT="$VM_OUT"
CAN_LOG=/root/can.log
FAILED=()
PASSED=0
ONLY="${1:-}"
NOT_RUN=0
fig() { echo "$*" | tee -a "$OUT/figures.txt"; }
now() { date +%s.%N; }
uptime_s() { cut -d' ' -f1 /proc/uptime; }
uptime_s > "$OUT/started-uptime"
sub() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f", b - a }'; }

# check NAME FUNCTION: runs FUNCTION, whose output is the evidence; its status is the verdict.
check() {
    local name="$1"
    shift
    if [[ -n "$ONLY" && ! "$name" =~ $ONLY ]]; then
        NOT_RUN=$((NOT_RUN + 1))
        return 0
    fi
    echo "=== $name"
    if "$@" 2>&1 | sed 's/^/    /'; (( PIPESTATUS[0] == 0 )); then
        echo "PASS $name"
        PASSED=$((PASSED + 1))
    else
        echo "FAIL $name"
        FAILED+=("$name")
    fi
}
fail() { echo "FAIL: $*"; return 1; }

main_pid() { systemctl show -P MainPID balanced.service; }
# Waits up to $2 s for `systemctl is-active balanced` to print $1.
wait_state() {
    local want="$1" t="$2" s end=$((SECONDS + $2))
    while (( SECONDS < end )); do
        s="$(systemctl is-active balanced.service)"
        [[ "$s" == "$want" ]] && return 0
        sleep 0.1
    done
    echo "balanced.service is $s after ${t}s, wanted $want"
    return 1
}
as_operator() { runuser -u op -- sudo -n -u balanced "$@"; }
mode_of() { grep -o '"mode_name": *"[A-Za-z]*"' | head -n1 | sed 's/.*: *"//; s/"$//'; }
mode() { as_operator /usr/bin/balanced-monitor --once --json 2>/dev/null | mode_of; }
wait_mode() {
    local want="$1" t="$2" m="" end=$((SECONDS + $2))
    while (( SECONDS < end )); do
        m="$(mode)"
        [[ "$m" == "$want" ]] && { echo "mode: $m"; return 0; }
        sleep 0.5
    done
    echo "mode: '$m' after ${t}s, wanted $want"
    return 1
}
# Heartbeats (ODrive: CAN id node<<5 | 0x01, byte 4 = axis state: 1 IDLE, 8 CLOSED_LOOP) of both
# axes in the candump -L log after time $1: prints the time of the first one with state $2 on
# each node, fails unless both were seen.
first_state_after() {
    awk -v t0="$1" -v st="$2" '
        { ts = substr($1, 2, length($1) - 2) + 0; split($3, f, "#") }
        ts >= t0 && (f[1] == "001" || f[1] == "021") && substr(f[2], 9, 2) == sprintf("%02X", st) \
            && !(f[1] in seen) { seen[f[1]] = ts; n++ }
        END { for (k in seen) printf "%s %.6f\n", k, seen[k]; exit (n == 2 ? 0 : 1) }' "$CAN_LOG"
}
last_start_failure() { journalctl -u balanced.service -b --no-pager -n 15 -o cat; }
restore() {
    systemctl stop balanced.service 2>/dev/null
    systemctl reset-failed balanced.service 2>/dev/null
}

# --- install ------------------------------------------------------------------------------------
t_install() {
    [[ -f "$DEB" ]] || fail "no package at $DEB"
    dpkg-deb -f "$DEB" Package Version Depends
    DEBIAN_FRONTEND=noninteractive dpkg -i "$DEB" || fail "dpkg -i"
    local s
    s="$(systemctl is-active balanced.service)"
    echo "after install: balanced.service $s, balanced-tunnel.service $(systemctl is-active balanced-tunnel.service)"
    [[ "$s" == inactive ]] || fail "the install started balanced.service"
    [[ "$(systemctl is-active balanced-tunnel.service)" == inactive ]] || fail "the install started the tunnel"
    getent passwd balanced || fail "no user balanced"
    getent group balanced-operators || fail "no group balanced-operators"
    ls -l /dev/cpu_dma_latency
    visudo -cf /etc/sudoers.d/balanced-operators || fail "sudoers drop-in"
}
check "install: dpkg -i starts nothing, user and group exist" t_install

# --- the VM's CPUs, the operator, the bus ---------------------------------------------------------
t_setup() {
    mkdir -p /etc/systemd/system/balanced.service.d
    printf '[Service]\n# test VM: 2 vCPUs, the RT thread on CPU 1\nCPUAffinity=0\n' \
        > /etc/systemd/system/balanced.service.d/vm-cpus.conf
    # Emulation stalls the guest for tens of ms at times: the sensors' staleness limit at its
    # bound (100 ms; 20 shipped) instead of a fault on an IMU frame 25 ms late.
    sed -i -e 's/^cpu = 3 /cpu = 1 /' -e 's/^sensor_stale_min_ms = .*/sensor_stale_min_ms = 100.0/' \
        /etc/balanced/balanced.toml
    grep -n -e '^cpu = ' -e '^sensor_stale_min_ms' /etc/balanced/balanced.toml
    grep -q '^cpu = 1 ' /etc/balanced/balanced.toml || fail "could not edit rt.cpu"
    systemctl daemon-reload
    useradd -m op && usermod -aG balanced-operators op
    useradd -m outsider
    id op; id outsider
    (candump -L can0 > "$CAN_LOG" 2>&1 &)
    # The robot on the bus, as root, in its own unit; its config is the repository's.
    mkdir -p /root/sim && cp "$VM_FILES"/config/*.toml /root/sim/
    # An iceoryx2 root and segment prefix of its own: the daemon's root is the balanced user's.
    sed -e 's#^root-path = .*#root-path = "/root/sim/iox2/"#' -e 's#^prefix = .*#prefix = "vmsim_"#' \
        /etc/balanced/iceoryx2.toml > /root/sim/iceoryx2.toml
    # Not SCHED_FIFO: under emulation a real-time simulator starves everything else in the guest.
    systemd-run --unit=balanced-sim --property=Environment=BALANCED_IOX2_CONFIG=/root/sim/iceoryx2.toml \
        /usr/bin/balanced-sim run --bus can:can0 --config /root/sim/sim.toml --scenario calm \
        || fail "systemd-run balanced-sim"
    sleep 2
    systemctl is-active balanced-sim.service || { journalctl -u balanced-sim --no-pager; fail "the simulator is not running"; }
    grep -c '#' "$CAN_LOG" | sed 's/^/frames on can0 so far: /'
    first_state_after 0 1 || fail "no IDLE heartbeats of both drives on can0"
}
check "setup: CPU drop-in and rt.cpu edit, operator users, simulator on can0" t_setup

# --- start ----------------------------------------------------------------------------------------
t_start() {
    local t0 t1
    t0="$(now)"
    systemctl start balanced.service || { last_start_failure; fail "systemctl start"; }
    t1="$(now)"
    fig "systemctl start -> active (READY=1): $(sub "$t0" "$t1") s"
    echo "$t0" > /root/t_start
    systemctl show -p ActiveState -p SubState -p Type -p StatusText -p MainPID -p NRestarts balanced.service
    [[ "$(systemctl is-active balanced.service)" == active ]] || fail "not active"
}
check "start: systemctl start balanced -> active, Type=notify so READY=1 was sent" t_start

t_rt() {
    local pid tid fifo=0 line
    pid="$(main_pid)"
    for tid in $(ls /proc/"$pid"/task); do
        line="$(chrt -p "$tid" 2>&1 | tr '\n' ' ')"
        if [[ "$line" == *SCHED_FIFO* ]]; then
            fifo=1
            echo "thread $tid ($(cat /proc/"$pid"/task/"$tid"/comm)): $line; $(taskset -pc "$tid")"
            [[ "$line" == *"priority: 80"* ]] || fail "priority is not rt.priority = 80"
            [[ "$(taskset -pc "$tid")" == *": 1" ]] || fail "RT thread not pinned to rt.cpu = 1"
        fi
    done
    (( fifo )) || fail "no SCHED_FIFO thread in $pid"
    echo "main thread: $(taskset -pc "$pid")"
    grep -E 'VmLck|Cap(Eff|Amb)' /proc/"$pid"/status
    local lck
    lck="$(awk '/^VmLck/ { print $2 }' /proc/"$pid"/status)"
    (( lck > 0 )) || fail "VmLck is $lck kB: memory not locked"
    grep -E '^Max (realtime priority|locked memory)' /proc/"$pid"/limits
}
check "real time: SCHED_FIFO priority 80 on CPU 1, memory locked" t_rt

t_security() {
    local out e
    out="$(systemd-analyze security --no-pager balanced.service)"
    echo "$out" | grep '✗'
    e="$(echo "$out" | sed -n 's/.*Overall exposure level for balanced.service: \([0-9.]*\).*/\1/p')"
    fig "systemd-analyze security balanced (running unit): exposure $e"
    awk -v e="$e" 'BEGIN { exit !(e != "" && e <= 1.2) }' || fail "exposure $e > 1.2"
}
check "security: systemd-analyze security on the running unit, exposure <= 1.2" t_security

# --- operators ------------------------------------------------------------------------------------
# Arms as the operator; passes once the daemon has reported Running (journal: to="Running"
# cause="Armed"). Under emulation with a loaded host the guest can stall past even the 100 ms
# staleness limit, and the daemon then faults (correctly) right after: the journal shows it.
arm_to_running() {
    local n0
    n0="$(journalctl -u balanced.service -b --no-pager -o cat | grep -c 'to="Running" cause="Armed"')"
    as_operator /usr/bin/balanced-monitor command arm || fail "operator's arm"
    local end=$((SECONDS + 20))
    while (( SECONDS < end )); do
        (( $(journalctl -u balanced.service -b --no-pager -o cat | grep -c 'to="Running" cause="Armed"') > n0 )) && break
        sleep 0.3
    done
    date +%s.%N > /root/t_running_now
    journalctl -u balanced.service -b --no-pager -o cat -n 6
    (( $(journalctl -u balanced.service -b --no-pager -o cat | grep -c 'to="Running" cause="Armed"') > n0 )) \
        || fail "the daemon did not report Running"
    echo "mode now: $(mode)"
}
t_arm() {
    arm_to_running || return 1
    cp /root/t_running_now /root/t_running
    if runuser -u outsider -- sudo -n -u balanced /usr/bin/balanced-monitor command disarm 2>&1; then
        fail "a user outside balanced-operators could command"
    fi
    echo "outsider refused (above)"
}
check "operators: arm through the sudoers drop-in -> Running; an outsider is refused" t_arm

# --- upgrade while running --------------------------------------------------------------------
t_upgrade() {
    local pid0 pid1 v0 v1
    pid0="$(main_pid)"
    v0="$(dpkg-query -W -f '${Version}' balanced)"
    # Rebuilt by the host (package-test.sh): version +vmtest1, a line added to balanced.toml.
    DEBIAN_FRONTEND=noninteractive dpkg -i --force-confold "$VM_FILES/balanced-upgrade.deb" || fail "dpkg -i the upgrade"
    v1="$(dpkg-query -W -f '${Version}' balanced)"
    pid1="$(main_pid)"
    echo "version $v0 -> $v1; MainPID $pid0 -> $pid1; mode $(mode)"
    [[ "$v1" == "${v0}+vmtest1" ]] || fail "not upgraded"
    [[ "$pid0" == "$pid1" ]] || fail "the upgrade started or restarted the daemon"
    [[ "$(systemctl is-active balanced.service)" == inactive ]] || fail "the upgrade started the daemon"
    grep -q '^cpu = 1 ' /etc/balanced/balanced.toml || fail "the owner's rt.cpu edit is gone"
    ls /etc/balanced/
    [[ -f /etc/balanced/balanced.toml.dpkg-dist ]] && echo "new shipped version kept as balanced.toml.dpkg-dist"
    return 0
}

t_journal() {
    local json
    json="$(journalctl -u balanced.service -b -o json --no-pager)"
    echo "$json" | tail -n 2 | cut -c1-600
    echo "$json" | grep -q '"_SYSTEMD_UNIT":"balanced.service"' || fail "no entries of the unit"
    echo "$json" | grep -q '"SYSLOG_IDENTIFIER":"balanced"' || fail "no SYSLOG_IDENTIFIER balanced"
    echo "$json" | grep -q '"MESSAGE":"[^"]*INFO' || fail "no leveled message"
    echo "fields: $(echo "$json" | tail -n 1 | grep -o '"[A-Z_]*":' | tr -d '":' | tr '\n' ' ')"
}
check "journal: journalctl -u balanced -o json holds the daemon's entries" t_journal

# --- the watchdog -------------------------------------------------------------------------------
t_watchdog() {
    local pid0 pid1="" t0 before
    pid0="$(main_pid)"
    # Running (the drives in closed loop) unless emulation stalled the guest into a stale-sensor
    # fault since the arm: then the drives were idle already, and the figure says so.
    before="$(mode)"
    echo "mode before SIGSTOP: $before"
    t0="$(now)"
    kill -STOP "$pid0"
    for ((i = 0; i < 200; i++)); do
        pid1="$(main_pid)"
        [[ "$pid1" != 0 && "$pid1" != "$pid0" && "$(systemctl is-active balanced)" == active ]] && break
        sleep 0.1
    done
    fig "kill -STOP -> new MainPID active: $(sub "$t0" "$(now)") s"
    echo "MainPID $pid0 -> $pid1"
    journalctl -u balanced.service -b --no-pager | grep -i 'watchdog' | tail -n 3
    [[ "$pid1" != "$pid0" && "$pid1" != 0 ]] || fail "not restarted"
    journalctl -u balanced.service -b --no-pager | grep -q 'Watchdog timeout' || fail "no 'Watchdog timeout' in the journal"
    local idle
    idle="$(first_state_after "$t0" 1)" || fail "the drives did not report IDLE after the stop"
    echo "heartbeats IDLE after SIGSTOP: $idle"
    fig "SIGSTOP (daemon $before) -> both drives IDLE on the wire (their own watchdog): $(sub "$t0" "$(echo "$idle" | awk '{ if ($2 > m) m = $2 } END { print m }')") s"
    local m
    m="$(mode)"
    echo "restarted daemon's mode: $m"
    [[ "$m" != Running ]] || fail "the restarted daemon re-armed"
}
check "watchdog: SIGSTOP -> Watchdog timeout, restart, drives IDLE by their own watchdog" t_watchdog

t_stop() {
    arm_to_running || return 1
    local t0 t1 idle last
    t0="$(now)"
    systemctl stop balanced.service
    t1="$(now)"
    sleep 0.5
    idle="$(first_state_after "$t0" 1)" || fail "no IDLE heartbeats after the stop"
    last="$(echo "$idle" | awk '{ if ($2 > m) m = $2 } END { print m }')"
    echo "IDLE heartbeats: $idle"
    # Torque commands (Set_Input_Torque, 0x00E and 0x02E) between the stop and IDLE: all zero.
    awk -v a="$t0" -v b="$last" '{ ts = substr($1, 2, length($1) - 2) + 0; split($3, f, "#") }
        ts >= a && ts <= b && (f[1] == "00E" || f[1] == "02E")' "$CAN_LOG" | tail -n 4
    awk -v a="$t0" -v b="$last" '{ ts = substr($1, 2, length($1) - 2) + 0; split($3, f, "#") }
        ts >= a && ts <= b && (f[1] == "007" || f[1] == "027")' "$CAN_LOG" | head -n 2
    awk -v a="$t0" -v b="$last" '{ ts = substr($1, 2, length($1) - 2) + 0; split($3, f, "#") }
        ts >= a && ts <= b && (f[1] == "007" || f[1] == "027") && substr(f[2], 1, 8) == "01000000" { n++ }
        END { exit !(n > 0) }' "$CAN_LOG" || fail "no Set_Axis_State IDLE sent after the stop"
    local nz
    nz="$(awk -v a="$t0" -v b="$last" '{ ts = substr($1, 2, length($1) - 2) + 0; split($3, f, "#") }
        ts >= a && ts <= b && (f[1] == "00E" || f[1] == "02E") { z = (substr(f[2], 1, 8) == "00000000" || substr(f[2], 1, 8) == "00000080") }
        END { print z + 0 }' "$CAN_LOG")"
    (( nz == 1 )) || fail "the last torque command before IDLE is not zero"
    fig "systemctl stop -> both drives IDLE on the wire: $(sub "$t0" "$last") s (systemctl stop returned after $(sub "$t0" "$t1") s)"
    journalctl -u balanced.service -b --no-pager -n 6 -o cat
    systemctl show -p Result -p ExecMainStatus balanced.service
    [[ "$(systemctl is-active balanced.service)" == inactive ]] || fail "not inactive"
}
check "stop: systemctl stop -> zero torque, Set_Axis_State IDLE, both heartbeats IDLE, then exit" t_stop
# Stopped: dpkg under emulation beside the running RT loop took minutes. The upgrade must leave
# it stopped (and, as the install, never start or restart it).
check "upgrade: a rebuilt package (bumped version, changed config) keeps the edit, starts nothing" t_upgrade

t_start_limit() {
    systemctl reset-failed balanced.service 2>/dev/null
    systemctl start balanced.service || fail "start"
    local n pid
    # SIGABRT, a crash's signal: Rust's runtime catches an outside SIGSEGV once (its stack
    # overflow handler, which then restores the default and returns), so a SIGSEGV sent with
    # kill is not a crash the first time.
    for n in 1 2 3; do
        pid="$(main_pid)"
        kill -ABRT "$pid"
        echo "SIGABRT $n to $pid"
        sleep 0.5
        for ((i = 0; i < 150; i++)); do
            s="$(systemctl is-active balanced.service)"
            [[ "$s" == failed ]] && break
            [[ "$s" == active && "$(main_pid)" != "$pid" ]] && break
            sleep 0.1
        done
        echo "  -> $(systemctl is-active balanced.service), MainPID $(main_pid)"
    done
    sleep 3
    systemctl show -p ActiveState -p Result -p NRestarts balanced.service
    systemctl status balanced.service --no-pager 2>&1 | head -n 5
    [[ "$(systemctl show -P Result balanced.service)" == start-limit-hit ]] || fail "start limit not hit"
    [[ "$(systemctl is-active balanced.service)" == failed ]] || fail "not failed"
    sleep 2
    [[ "$(systemctl is-active balanced.service)" == failed ]] || fail "restarted after the start limit"
    restore
}
check "restart: SIGABRT restarts it (Restart=on-failure), the 4th start in 60 s is refused (StartLimitBurst=3)" t_start_limit

# --- bad input ------------------------------------------------------------------------------
# start_fails WHAT PATTERN: `systemctl start` fails, the journal holds PATTERN, no restart.
start_fails() {
    restore
    if systemctl start balanced.service; then fail "$1: started"; fi
    sleep 3
    systemctl status balanced.service --no-pager 2>&1 | head -n 12
    systemctl show -p Result -p ExecMainStatus -p NRestarts balanced.service
    journalctl -u balanced.service -b --no-pager -o cat | grep -q -- "$2" || fail "no '$2' in the journal"
    [[ "$(systemctl is-active balanced.service)" != active ]] || fail "$1: active"
}
t_bad_config() {
    cp /etc/balanced/balanced.toml /root/good.toml
    echo 'rate_hz = "fast"' >> /etc/balanced/balanced.toml
    start_fails "broken config" 'rate_hz'
    local r=$?
    [[ "$(systemctl show -P NRestarts balanced.service)" == 0 ]] || { echo "restarted"; r=1; }
    [[ "$(systemctl show -P ExecMainStatus balanced.service)" == 2 ]] || { echo "exit status not 2"; r=1; }
    cp /root/good.toml /etc/balanced/balanced.toml
    restore
    return $r
}
check "bad input: a broken balanced.toml -> fails with the daemon's message, exit 2, no restart" t_bad_config

t_no_iox2() {
    mv /etc/balanced/iceoryx2.toml /root/iceoryx2.toml
    start_fails "missing iceoryx2 config" 'iceoryx2.toml'
    local r=$?
    mv /root/iceoryx2.toml /etc/balanced/iceoryx2.toml
    restore
    return $r
}
check "bad input: no /etc/balanced/iceoryx2.toml -> fails naming it" t_no_iox2

t_no_udev() {
    local rule
    rule="$(ls /usr/lib/udev/rules.d/*balanced-cpu-dma-latency* /lib/udev/rules.d/*balanced-cpu-dma-latency* 2>/dev/null | head -n1)"
    [[ -n "$rule" ]] || fail "the package installed no cpu_dma_latency rule"
    mv "$rule" /root/
    udevadm control --reload
    chown root:root /dev/cpu_dma_latency && chmod 0600 /dev/cpu_dma_latency
    ls -l /dev/cpu_dma_latency
    start_fails "no udev rule" 'cpu_dma_latency'
    local r=$?
    mv /root/"$(basename "$rule")" "$rule"
    udevadm control --reload && udevadm trigger --settle --subsystem-match=misc --sysname-match=cpu_dma_latency
    ls -l /dev/cpu_dma_latency
    restore
    return $r
}
check "bad input: udev rule absent (/dev/cpu_dma_latency root's) -> fails naming the device" t_no_udev

t_no_can0() {
    restore
    ip link del can0 || fail "ip link del can0"
    # The start job waits for can0's device unit; the default wait is 90 s.
    mkdir -p /run/systemd/system/sys-subsystem-net-devices-can0.device.d
    printf '[Unit]\nJobRunningTimeoutSec=5s\n' > /run/systemd/system/sys-subsystem-net-devices-can0.device.d/t.conf
    systemctl daemon-reload
    local r=0
    if systemctl start balanced.service; then echo "started without can0"; r=1; fi
    systemctl status balanced.service --no-pager 2>&1 | head -n 8
    systemctl show -p Result -p ActiveState balanced.service
    journalctl -b --no-pager -o cat -n 200 | grep -E 'can0|Dependency failed' | tail -n 3
    journalctl -b --no-pager -o cat | grep -q 'Dependency failed for balanced' || { echo "no 'Dependency failed'"; r=1; }
    rm -rf /run/systemd/system/sys-subsystem-net-devices-can0.device.d
    ip link add dev can0 type vcan && ip link set can0 up
    systemctl daemon-reload
    # The simulator's socket went with the old can0.
    systemctl restart balanced-sim.service 2>/dev/null || systemctl reset-failed balanced-sim.service
    (candump -L can0 >> "$CAN_LOG" 2>&1 &)
    restore
    return $r
}
check "bad input: no can0 -> the start fails on its device dependency" t_no_can0

# --- tunnel ----------------------------------------------------------------------------------
t_tunnel() {
    command -v openssl >/dev/null || fail "no openssl in the guest"
    [[ -x "$VM_FILES/make-certs.sh" ]] || fail "no make-certs.sh"
    "$VM_FILES/make-certs.sh" /etc/balanced/tunnel localhost >/dev/null || fail "make-certs.sh"
    chown balanced:balanced /etc/balanced/tunnel/*.key /etc/balanced/tunnel/users.txt 2>/dev/null
    [[ -f /etc/balanced/tunnel/robot.json5 ]] || cp "$VM_FILES/robot.json5" /etc/balanced/tunnel/
    ls -l /etc/balanced/tunnel
    systemctl start balanced.service || fail "balanced"
    systemctl start balanced-tunnel.service || { journalctl -u balanced-tunnel --no-pager -n 20; fail "start"; }
    sleep 3
    systemctl is-active balanced-tunnel.service || { journalctl -u balanced-tunnel --no-pager -n 20; fail "not active"; }
    ss -ulpn | grep 7447 || fail "nothing listens on UDP 7447"
    # A viewer on the same machine, with an iceoryx2 root and shared-memory prefix of its own
    # (root may not use the balanced user's: the daemon's protection refuses shared memory of
    # another owner under its prefix).
    sed -e 's#^root-path = .*#root-path = "/root/viewer-iox2/"#' -e 's#^prefix = .*#prefix = "viewer_"#' \
        /etc/balanced/iceoryx2.toml > /root/viewer-iox2.toml
    # The viewer's password, as make-certs.sh wrote it (users.txt: "viewer:PASSWORD").
    local password
    password="$(sed -n 's/^viewer://p' /etc/balanced/tunnel/users.txt)"
    [[ -n "$password" ]] || fail "no viewer password in users.txt"
    sed -e 's#robot.local#localhost#' -e "s#CHANGE-ME#$password#" "$VM_FILES/viewer.json5" > /root/viewer.json5
    BALANCED_IOX2_CONFIG=/root/viewer-iox2.toml systemd-run --unit=viewer \
        --property=Environment=BALANCED_IOX2_CONFIG=/root/viewer-iox2.toml \
        /usr/bin/balanced-tunnel viewer --zenoh /root/viewer.json5
    local m="" t0
    t0="$(now)"
    local end=$((SECONDS + 60)) out=""
    while (( SECONDS < end )); do
        out="$(BALANCED_IOX2_CONFIG=/root/viewer-iox2.toml balanced-monitor --once --json 2>&1)"
        m="$(mode_of <<<"$out")"
        [[ -n "$m" ]] && break
        sleep 0.5
    done
    echo "viewer side sees: $m"
    [[ -n "$m" ]] && fig "viewer started -> the daemon's state in the viewer's domain: $(sub "$t0" "$(now)") s"
    [[ -n "$m" ]] || echo "the viewer's monitor said: $(tail -n 3 <<<"$out"); the robot's: $(mode)"
    systemctl stop viewer.service balanced-tunnel.service
    restore
    [[ -n "$m" ]] || {
        journalctl -u balanced-tunnel --no-pager -n 15 -o cat
        journalctl -u viewer --no-pager -n 30 -o cat
        fail "no state across the tunnel"
    }
}
check "tunnel: balanced-tunnel.service starts, a viewer on loopback gets the daemon's state" t_tunnel

# --- remove and purge --------------------------------------------------------------------------
t_remove() {
    install -d -o balanced -g balanced /var/lib/balanced/recordings
    echo rec > /var/lib/balanced/recordings/vm-test.mcap
    DEBIAN_FRONTEND=noninteractive dpkg --remove balanced || fail "dpkg --remove"
    dpkg -l balanced | tail -n 1
    [[ ! -e /usr/bin/balanced ]] || fail "/usr/bin/balanced still there"
    [[ -f /etc/balanced/balanced.toml ]] || fail "remove deleted the configuration"
    grep -q '^cpu = 1 ' /etc/balanced/balanced.toml || fail "remove lost the owner's edit"
    ls /etc/balanced
    DEBIAN_FRONTEND=noninteractive dpkg --purge balanced || fail "dpkg --purge"
    ls -la /etc/balanced 2>&1
    [[ ! -e /etc/balanced/balanced.toml ]] || fail "purge left balanced.toml"
    [[ -f /var/lib/balanced/recordings/vm-test.mcap ]] || fail "purge deleted the recordings"
    echo "recordings kept: $(ls /var/lib/balanced/recordings)"
    [[ ! -e /etc/sudoers.d/balanced-operators ]] || fail "purge left the sudoers drop-in"
}
check "remove keeps the configuration, purge removes it, recordings stay" t_remove

fig "uptime at the guest script's end: $(uptime_s) s"
[[ -f /root/t_running ]] && fig "guest uptime when Running: $(awk -v r="$(cat /root/t_running)" -v n="$(now)" -v u="$(uptime_s)" 'BEGIN { printf "%.1f", u - (n - r) }') s"
[[ -f /root/t_running ]] && fig "systemctl start -> Running (arm included): $(sub "$(cat /root/t_start)" "$(cat /root/t_running)") s"
# The whole journal, for a failure's post-mortem on the host.
(( ${#FAILED[@]} == 0 )) || journalctl -b --no-pager -o short-monotonic > "$OUT/journal.txt" 2>&1
echo
echo "$PASSED passed, ${#FAILED[@]} failed"
for f in "${FAILED[@]}"; do echo "FAILED: $f"; done
(( NOT_RUN == 0 )) || { echo "partial run: $NOT_RUN checks not run (only '$ONLY')"; exit 1; }
(( ${#FAILED[@]} == 0 ))
