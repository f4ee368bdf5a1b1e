#!/bin/bash
# Guest script of deploy/systemd-vm/run.sh: checks that the VM is a real systemd system with
# what balanced.service needs. Runs as root inside the guest; exits non-zero on the first
# failed check.
#   deploy/systemd-vm/run.sh deploy/systemd-vm/smoke.sh
set -euo pipefail

n=0
ok() { n=$((n + 1)); echo "ok $n - $*"; }
fail() { echo "not ok - $*"; exit 1; }

comm="$(cat /proc/1/comm)"
[[ "$comm" == systemd ]] || fail "PID 1 is '$comm', not systemd"
ok "PID 1 is systemd ($(systemctl --version | head -n 1))"

state="$(systemctl is-system-running --wait || true)"
case "$state" in
    running) ok "system state: running" ;;
    degraded) systemctl --failed --no-pager; ok "system state: degraded (failed units above)" ;;
    *) systemctl --failed --no-pager || true; fail "system state: $state" ;;
esac

link="$(ip -details link show can0)" || fail "no can0"
echo "$link"
[[ "$link" == *" vcan "* ]] || fail "can0 is not a vcan"
[[ "$link" =~ [\<,]UP[,\>] ]] || fail "can0 is not up"
systemctl is-active --quiet sys-subsystem-net-devices-can0.device || fail "no device unit for can0"
ok "can0 is a vcan, up, with its device unit"

# A frame through can0 (can-utils).
candump -n 1 -T 3000 can0 > /tmp/candump.txt &
sleep 0.5
cansend can0 123#DEADBEEF
wait $! || fail "candump saw no frame"
grep -q 'DE AD BE EF' /tmp/candump.txt || fail "candump saw: $(cat /tmp/candump.txt)"
ok "a frame sent on can0 is received"

systemd-run --quiet --unit=x --wait true || fail "systemd-run --wait true"
ok "systemd-run --unit=x --wait true"

# A unit that, like balanced.service, requires can0's device unit and is Type=notify.
systemd-run --quiet --unit=notify-probe -p Type=notify -p NotifyAccess=all \
    -p Requires=sys-subsystem-net-devices-can0.device -p After=sys-subsystem-net-devices-can0.device \
    /bin/sh -c 'systemd-notify --ready; exec sleep 300' \
    || fail "transient Type=notify service did not start"
[[ "$(systemctl show -P Type notify-probe.service)" == notify ]] || fail "notify-probe is not Type=notify"
systemctl is-active --quiet notify-probe.service || fail "notify-probe is not active"
ok "Type=notify transient service started (it requires can0's device unit)"
systemctl stop notify-probe.service
ok "and stopped"

chrt -f 10 true || fail "chrt -f 10 true"
ok "SCHED_FIFO can be set (chrt -f 10 true)"
systemd-run --quiet --wait -p LimitRTPRIO=99 -p CPUSchedulingPolicy=fifo -p CPUSchedulingPriority=20 \
    /bin/sh -c 'chrt -p $$$$ | grep -q SCHED_FIFO' || fail "SCHED_FIFO in a service"
ok "SCHED_FIFO in a service (CPUSchedulingPolicy=fifo)"

tag="smoke-$$-$RANDOM"
logger -t "$tag" "hello from the guest"
sleep 0.5
journalctl -b --no-pager -t "$tag" | grep -q 'hello from the guest' || fail "journalctl does not show a logged line"
journalctl -b --no-pager -u x.service | grep -q . || fail "journalctl -u x.service shows nothing"
ok "journalctl works"

ls -la "$VM_FILES" > /dev/null || fail "no $VM_FILES"
ok "host files visible at $VM_FILES ($(ls -A "$VM_FILES" | wc -l) entries)"
echo written-in-guest > "$VM_OUT/smoke-marker"
ok "results directory writable at $VM_OUT"

echo "$n passed, 0 failed"
